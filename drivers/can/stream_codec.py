"""Vectorised codec of the sensor streaming frames, built from the DBC's signal definitions.

Per-frame cantools decoding costs tens of microseconds; a recorder must keep up with ten times a
saturated bus.  :class:`StreamCodec` reads start bit, length, sign, scale and offset of every signal of a
``SENSOR_ACC_n`` / ``SENSOR_IMU_n`` message from the cantools database and decodes (or encodes) a whole
batch of frames, an ``(N, 64)`` byte array, with a handful of numpy operations.  Tests check it against
cantools frame by frame.
"""

from __future__ import annotations

import binascii
import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from cantools.database.can import Message as DbcMessage
from numpy.typing import ArrayLike, NDArray

from drivers.can.errors import ProtocolError
from drivers.can.protocol import CRC_BYTES, load_database, sensor_frame_name

HEADER = ("Counter", "Timestamp", "NSamples", "Flags", "Period")
_SAMPLE_RE = re.compile(r"^(Acc|Gyr)([XYZ])_(\d+)$")


def _crc_table() -> NDArray[np.uint32]:
    table = np.zeros(256, dtype=np.uint32)
    for i in range(256):
        crc = i << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
        table[i] = crc & 0xFFFF
    return table


_CRC_TABLE = _crc_table()


#: Below this many frames a per-frame C loop (binascii) beats the column-wise table lookup.
_CRC_VECTOR_MIN = 256


def crc16_batch(data: NDArray[np.uint8], nbytes: int = CRC_BYTES) -> NDArray[np.uint32]:
    """CRC-16/CCITT-FALSE of the first ``nbytes`` bytes of every row of ``data`` (N, L) → (N,)."""
    if data.shape[0] < _CRC_VECTOR_MIN:
        raw = np.ascontiguousarray(data[:, :nbytes]).tobytes()
        return np.array([binascii.crc_hqx(raw[i:i + nbytes], 0xFFFF) for i in range(0, len(raw), nbytes)],
                        dtype=np.uint32).reshape(data.shape[0])
    cols = np.ascontiguousarray(data[:, :nbytes].T).astype(np.uint32)
    crc = np.full(data.shape[0], 0xFFFF, dtype=np.uint32)
    for col in cols:
        crc = ((crc << 8) & 0xFFFF) ^ _CRC_TABLE[(crc >> 8) ^ col]
    return crc


class _FieldGroup:
    """Little-endian integer signals extracted / packed together (one fancy-indexing pass per byte)."""

    def __init__(self, names: Sequence[str], message: DbcMessage) -> None:
        sigs = [message.get_signal_by_name(n) for n in names]
        for s in sigs:
            if s.byte_order != "little_endian" or s.is_float:
                raise ProtocolError(f"frame {message.name}: signal {s.name} is not a little-endian integer")
        self.names = tuple(names)
        start = np.array([s.start for s in sigs])
        self.length = np.array([s.length for s in sigs])
        self.byte0 = start // 8
        self.shift = (start % 8).astype(np.uint64)
        self.nbytes = int(np.max((start % 8 + self.length + 7) // 8))
        self.mask = ((np.uint64(1) << self.length.astype(np.uint64)) - np.uint64(1)).astype(np.uint64)
        self.signed = np.array([s.is_signed for s in sigs])
        self.scale = np.array([float(s.scale) for s in sigs])
        self.offset = np.array([float(s.offset) for s in sigs])
        self.aligned = bool(np.all(start % 8 == 0) and np.all(self.length % 8 == 0))
        # fast path: consecutive 16-bit little-endian signals of one signedness → a numpy view
        self.view: tuple[int, int, str] | None = None
        if (self.aligned and np.all(self.length == 16) and np.all(np.diff(self.byte0) == 2)
                and (self.signed.all() or not self.signed.any())):
            self.view = (int(self.byte0[0]), int(self.byte0[0]) + 2 * len(sigs), "<i2" if self.signed[0] else "<u2")
        self.lo = np.where(self.signed, -(2 ** (self.length - 1)), 0).astype(np.int64)
        self.hi = np.where(self.signed, 2 ** (self.length - 1) - 1, 2 ** self.length - 1).astype(np.int64)

    def raw(self, data: NDArray[np.uint8]) -> NDArray[np.int64]:
        """Raw integer values (N, k); ``data`` must be padded by ``nbytes`` zero bytes."""
        if self.view is not None:
            a, b, dt = self.view
            return np.ascontiguousarray(data[:, a:b]).view(dt).astype(np.int64)
        acc = data[:, self.byte0].astype(np.uint64)
        for j in range(1, self.nbytes):
            acc |= data[:, self.byte0 + j].astype(np.uint64) << np.uint64(8 * j)
        acc = (acc >> self.shift) & self.mask
        out = acc.astype(np.int64)
        if self.signed.any():
            half = (np.int64(1) << (self.length - 1).astype(np.int64))
            neg = self.signed & (out >= half)
            out = np.where(neg, out - (half << 1), out)
        return out

    def physical(self, data: NDArray[np.uint8]) -> NDArray[np.float64]:
        """Physical values (N, k)."""
        return self.raw(data) * self.scale + self.offset

    def to_raw(self, values: NDArray[np.float64]) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
        """Physical → raw (rounded, clipped to the signal's range) and where clipping happened."""
        r = np.rint((values - self.offset) / self.scale)
        clipped = (r < self.lo) | (r > self.hi)
        return np.clip(r, self.lo, self.hi).astype(np.int64), clipped

    def pack(self, raw: NDArray[np.int64], out: NDArray[np.uint8]) -> None:
        """Write raw values (N, k) into ``out`` (N, L) (byte-aligned signals only)."""
        if not self.aligned:
            raise ProtocolError("packing needs byte-aligned signals")
        if self.view is not None:
            a, b, dt = self.view
            out[:, a:b] = raw.astype(dt).view(np.uint8).reshape(raw.shape[0], b - a)
            return
        u = raw.astype(np.int64) & self.mask.astype(np.int64)
        nb = self.length // 8
        for j in range(self.nbytes):
            sel = np.flatnonzero(nb > j)
            out[:, self.byte0[sel] + j] = ((u[:, sel] >> (8 * j)) & 0xFF).astype(np.uint8)


@dataclass(frozen=True)
class StreamFrames:
    """A decoded batch of streaming frames of one node (wire values, not yet unwrapped).

    Attributes
    ----------
    counter : (N,) int64
        Sample counter of each frame's first sample (mod 2**32).
    timestamp_us : (N,) int64
        Node clock at the first sample (µs, mod 2**32).
    nsamples : (N,) int64
        Valid samples per frame.
    flags : (N,) int64
        Saturation bits (0-2 accel x, y, z; 3-5 gyro x, y, z).
    period_us : (N,) float64
        Sample period on the node clock (µs).
    accel : (N, S, 3) float64
        Specific force (m/s²), frame, sample-in-frame, sensor axis.
    gyro : (N, S, 3) float64 or None
        Angular rate (rad/s).
    crc_ok : (N,) bool
        Whether the frame's CRC matched.
    """

    counter: NDArray[np.int64]
    timestamp_us: NDArray[np.int64]
    nsamples: NDArray[np.int64]
    flags: NDArray[np.int64]
    period_us: NDArray[np.float64]
    accel: NDArray[np.float64]
    gyro: NDArray[np.float64] | None
    crc_ok: NDArray[np.bool_]


class StreamCodec:
    """Batch codec of one streaming message (``SENSOR_ACC_n`` or ``SENSOR_IMU_n``).

    Parameters
    ----------
    message : cantools Message
        The DBC message; its signals must be ``Counter, Timestamp, NSamples, Flags, Period``,
        ``AccX_i … AccZ_i`` (and ``GyrX_i …`` for IMU nodes) and ``Crc``.
    """

    def __init__(self, message: DbcMessage) -> None:
        self.message = message
        self.name = message.name
        self.frame_id = int(message.frame_id)
        self.length = int(message.length)
        names = {s.name for s in message.signals}
        missing = [h for h in (*HEADER, "Crc") if h not in names]
        if missing:
            raise ProtocolError(f"frame {message.name}: not a streaming frame (missing {', '.join(missing)})")
        acc: dict[int, dict[str, str]] = {}
        gyr: dict[int, dict[str, str]] = {}
        for s in message.signals:
            m = _SAMPLE_RE.match(s.name)
            if m:
                (acc if m.group(1) == "Acc" else gyr).setdefault(int(m.group(3)), {})[m.group(2)] = s.name
        self.samples_per_frame = len(acc)
        if self.samples_per_frame == 0 or sorted(acc) != list(range(self.samples_per_frame)):
            raise ProtocolError(f"frame {message.name}: accelerometer samples are not numbered 0..n-1")
        self.has_gyro = bool(gyr)
        if self.has_gyro and sorted(gyr) != sorted(acc):
            raise ProtocolError(f"frame {message.name}: gyro samples do not match the accelerometer samples")
        self._header = _FieldGroup(HEADER, message)
        self._crc = _FieldGroup(("Crc",), message)
        self._acc = _FieldGroup([acc[i][a] for i in range(self.samples_per_frame) for a in "XYZ"], message)
        self._gyr = (_FieldGroup([gyr[i][a] for i in range(self.samples_per_frame) for a in "XYZ"], message)
                     if self.has_gyro else None)
        self._pad = max(g.nbytes for g in (self._header, self._crc, self._acc, self._gyr) if g is not None)
        self.accel_scale = float(self._acc.scale[0])
        self.gyro_scale = float(self._gyr.scale[0]) if self._gyr is not None else None
        self.accel_range = float(self._acc.hi[0] * self._acc.scale[0])
        self.gyro_range = float(self._gyr.hi[0] * self._gyr.scale[0]) if self._gyr is not None else None

    @classmethod
    def for_node(cls, node: int, gyro: bool, database: object | None = None) -> StreamCodec:
        """Codec of sensor node ``node`` (1-based); ``gyro`` selects ``SENSOR_IMU_n`` over ``SENSOR_ACC_n``."""
        db = database or load_database()
        name = sensor_frame_name("IMU" if gyro else "ACC", node)
        return cls(db.get_message_by_name(name))  # type: ignore[attr-defined]

    # ------------------------------------------------------------------ decode
    def as_array(self, payloads: Sequence[bytes | bytearray]) -> NDArray[np.uint8]:
        """Frame payloads → (N, length) uint8 (short payloads padded with zeros, long ones cut)."""
        n = len(payloads)
        if n and all(len(p) == self.length for p in payloads):
            return np.frombuffer(b"".join(payloads), dtype=np.uint8).reshape(n, self.length)
        out = np.zeros((n, self.length), dtype=np.uint8)
        for i, p in enumerate(payloads):
            b = bytes(p[: self.length])
            out[i, : len(b)] = np.frombuffer(b, dtype=np.uint8)
        return out

    def decode(self, data: ArrayLike) -> StreamFrames:
        """Decode a batch of frames, ``data`` (N, 64) uint8 → :class:`StreamFrames`."""
        arr = np.asarray(data, dtype=np.uint8)
        if arr.ndim != 2 or arr.shape[1] != self.length:
            raise ProtocolError(f"frame {self.name}: expected (N, {self.length}) bytes, got {arr.shape}")
        n = arr.shape[0]
        padded = np.zeros((n, self.length + self._pad), dtype=np.uint8)
        padded[:, : self.length] = arr
        head = self._header.raw(padded)
        crc = self._crc.raw(padded)[:, 0]
        s = self.samples_per_frame
        accel = self._acc.physical(padded).reshape(n, s, 3)
        gyro = self._gyr.physical(padded).reshape(n, s, 3) if self._gyr is not None else None
        return StreamFrames(counter=head[:, 0], timestamp_us=head[:, 1], nsamples=head[:, 2], flags=head[:, 3],
                            period_us=head[:, 4] * self._header.scale[4] + self._header.offset[4],
                            accel=accel, gyro=gyro, crc_ok=crc16_batch(arr) == crc)

    # ------------------------------------------------------------------ encode
    def encode(self, counter: ArrayLike, timestamp_us: ArrayLike, period_us: float | ArrayLike,
               accel: ArrayLike, gyro: ArrayLike | None = None, nsamples: ArrayLike | None = None,
               flags: ArrayLike | None = None) -> NDArray[np.uint8]:
        """Encode N frames → (N, 64) uint8 with the CRC filled in.

        Parameters
        ----------
        counter, timestamp_us : (N,) integers
            First-sample counter and node time (µs); taken mod 2**32.
        period_us : float or (N,)
            Sample period on the node clock (µs).
        accel : (N, S, 3) float
            m/s²; values beyond the wire range are clipped and flagged.
        gyro : (N, S, 3) float, optional
            rad/s (IMU nodes only).
        nsamples : (N,) int, optional
            Valid samples per frame (default S).
        flags : (N,) int, optional
            Saturation bits set by the sensor itself; wire clipping adds its own.
        """
        c = np.asarray(counter, dtype=np.int64) & 0xFFFFFFFF
        n = c.size
        s = self.samples_per_frame
        a = np.asarray(accel, dtype=float).reshape(n, s * 3)
        out = np.zeros((n, self.length), dtype=np.uint8)
        fl = np.zeros(n, dtype=np.int64) if flags is None else np.asarray(flags, dtype=np.int64).copy()
        raw_a, clip_a = self._acc.to_raw(a)
        self._acc.pack(raw_a, out)
        fl |= (clip_a.reshape(n, s, 3).any(axis=1) * np.array([1, 2, 4])).sum(axis=1)
        if self._gyr is not None:
            if gyro is None:
                raise ProtocolError(f"frame {self.name}: gyro samples required")
            raw_g, clip_g = self._gyr.to_raw(np.asarray(gyro, dtype=float).reshape(n, s * 3))
            self._gyr.pack(raw_g, out)
            fl |= (clip_g.reshape(n, s, 3).any(axis=1) * np.array([8, 16, 32])).sum(axis=1)
        ns = np.full(n, s, dtype=np.int64) if nsamples is None else np.asarray(nsamples, dtype=np.int64)
        per = np.broadcast_to(np.asarray(period_us, dtype=float), (n,))
        head = np.column_stack([
            c, np.asarray(timestamp_us, dtype=np.int64) & 0xFFFFFFFF, ns, fl & 0xFF,
            np.clip(np.rint(per / self._header.scale[4]), 0, 0xFFFF).astype(np.int64),
        ])
        self._header.pack(head, out)
        self._crc.pack(crc16_batch(out).astype(np.int64)[:, None], out)
        return out
