"""Minimal little-endian CDR (XCDR1, as ROS 2 writes it) for the recording's two binary schemas.

Only what the schemas in :mod:`bench.recording.schemas` use: ``string``, ``uint32``, ``bool``,
``string[]`` and sequences of ``int64``, ``float64``, ``uint32``, ``uint8``.  Alignment is relative
to the end of the 4-byte encapsulation header (kind 0x0001, CDR little endian), each primitive
aligned to its own size — the layout Foxglove's ``@foxglove/cdr`` reader expects — so the channels
open and plot in Foxglove while whole numpy arrays are written and read without a Python loop.
"""

from __future__ import annotations

import struct

import numpy as np
from numpy.typing import NDArray

HEADER = b"\x00\x01\x00\x00"  # CDR_LE encapsulation


class CdrWriter:
    """Append fields in declaration order; :meth:`bytes` returns header + body."""

    def __init__(self) -> None:
        self._parts: list[bytes] = [HEADER]
        self._size = 0  # body bytes so far

    def _align(self, size: int) -> None:
        pad = (-self._size) % size
        if pad:
            self._parts.append(b"\x00" * pad)
            self._size += pad

    def _put(self, data: bytes) -> None:
        self._parts.append(data)
        self._size += len(data)

    def uint32(self, value: int) -> None:
        self._align(4)
        self._put(struct.pack("<I", value))

    def boolean(self, value: bool) -> None:
        self._put(b"\x01" if value else b"\x00")

    def string(self, value: str) -> None:
        raw = value.encode("utf-8") + b"\x00"
        self.uint32(len(raw))
        self._put(raw)

    def string_sequence(self, values: list[str]) -> None:
        self.uint32(len(values))
        for v in values:
            self.string(v)

    def sequence(self, array: NDArray[np.generic], dtype: str) -> None:
        """A sequence of primitives; ``dtype`` is the little-endian numpy type ('<f8', '<i8', '<u4', 'u1')."""
        a = np.ascontiguousarray(array, dtype=dtype)
        self.uint32(a.size)
        if a.size:
            self._align(a.itemsize)
            self._put(a.tobytes())

    def bytes(self) -> bytes:
        return b"".join(self._parts)


class CdrReader:
    """Read fields in declaration order from a CDR_LE buffer (raises ``ValueError`` when short or bad)."""

    def __init__(self, data: bytes | memoryview) -> None:
        self._data = memoryview(data)
        if len(self._data) < 4 or bytes(self._data[:2]) != b"\x00\x01":
            raise ValueError("not a little-endian CDR buffer")
        self._off = 4

    def _align(self, size: int) -> None:
        self._off += (-(self._off - 4)) % size

    def _take(self, n: int) -> memoryview:
        if self._off + n > len(self._data):
            raise ValueError("CDR buffer ends early")
        out = self._data[self._off:self._off + n]
        self._off += n
        return out

    def uint32(self) -> int:
        self._align(4)
        return int(struct.unpack("<I", self._take(4))[0])

    def boolean(self) -> bool:
        return bool(self._take(1)[0])

    def string(self) -> str:
        n = self.uint32()
        raw = bytes(self._take(n))
        return raw[:-1].decode("utf-8") if n else ""

    def string_sequence(self) -> list[str]:
        return [self.string() for _ in range(self.uint32())]

    def sequence(self, dtype: str) -> NDArray[np.generic]:
        n = self.uint32()
        dt = np.dtype(dtype)
        if n == 0:
            return np.zeros(0, dtype=dt.newbyteorder("=") if dt.itemsize > 1 else dt)
        self._align(dt.itemsize)
        raw = self._take(n * dt.itemsize)
        return np.frombuffer(raw, dtype=dt).astype(dt.newbyteorder("="), copy=True)
