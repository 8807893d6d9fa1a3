"""IMU messages decoded from MAVLink frames, vectorised, with pymavlink's message definitions.

The wire layout of the configured message (field order, types, CRC extra) is taken from pymavlink's
dialect; payloads that MAVLink 2 truncated (trailing zero bytes) are zero-extended before decoding.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

from drivers.mavlink.errors import TelemetryConfigError
from drivers.mavlink.framing import FrameIndex, window_rows


@dataclass(frozen=True)
class ImuMessageSpec:
    """Which message carries the IMU samples and how its fields map to SI quantities.

    Attributes
    ----------
    message : str
        MAVLink message name (default HIGHRES_IMU).
    time_field : str
        Sample time field; ``time_scale_s`` converts it to seconds (µs → 1e-6).
    accel_fields, gyro_fields : tuple of 3 str
        Fields of the specific force along the sensor's x, y, z (m/s² after ``accel_scale``) and of
        the angular rate (rad/s after ``gyro_scale``).
    id_field : str or None
        Field telling several IMUs of one component apart (``id`` of HIGHRES_IMU), or None.
    """

    message: str = "HIGHRES_IMU"
    time_field: str = "time_usec"
    time_scale_s: float = 1e-6
    accel_fields: tuple[str, str, str] = ("xacc", "yacc", "zacc")
    accel_scale: float = 1.0
    gyro_fields: tuple[str, str, str] = ("xgyro", "ygyro", "zgyro")
    gyro_scale: float = 1.0
    id_field: str | None = "id"

    def layout(self) -> MessageLayout:
        """The message's wire layout from pymavlink (raises when the message or a field is unknown)."""
        lay = message_layout(self.message)
        for name in (self.time_field, *self.accel_fields, *self.gyro_fields,
                     *((self.id_field,) if self.id_field else ())):
            if name not in lay.dtype.names:  # type: ignore[operator]
                raise TelemetryConfigError(f"message {self.message}: has no field {name!r}")
        return lay


@dataclass(frozen=True)
class MessageLayout:
    """Wire layout of one message: id, CRC extra, full payload length, numpy dtype of the payload."""

    name: str
    msgid: int
    crc_extra: int
    length: int
    dtype: np.dtype[Any] = field(repr=False)


@lru_cache(maxsize=32)
def message_layout(name: str) -> MessageLayout:
    """Layout of message ``name`` (e.g. ``"HIGHRES_IMU"``) from pymavlink's ardupilotmega dialect."""
    from pymavlink.dialects.v20 import ardupilotmega as dialect

    cls = getattr(dialect, f"MAVLink_{name.lower()}_message", None)
    if cls is None:
        raise TelemetryConfigError(f"message {name!r}: not a MAVLink message pymavlink knows")
    fmt = cls.unpacker.format
    if isinstance(fmt, bytes | bytearray):
        fmt = fmt.decode()
    codes = {"Q": "<u8", "q": "<i8", "I": "<u4", "i": "<i4", "H": "<u2", "h": "<i2", "B": "u1",
             "b": "i1", "f": "<f4", "d": "<f8", "c": "S1", "s": "S1"}
    fields: list[tuple[str, str] | tuple[str, str, tuple[int]]] = []
    body = fmt.lstrip("<")
    i = 0
    for fname, alen in zip(cls.ordered_fieldnames, cls.array_lengths, strict=True):
        count = ""
        while body[i].isdigit():
            count += body[i]
            i += 1
        code = body[i]
        i += 1
        n = int(count) if count else 1
        if code == "s":
            fields.append((fname, f"S{n}"))
        elif n > 1 or alen:
            fields.append((fname, codes[code], (n,)))
        else:
            fields.append((fname, codes[code]))
    dtype = np.dtype(fields)
    return MessageLayout(name=name, msgid=int(cls.id), crc_extra=int(cls.crc_extra), length=dtype.itemsize,
                         dtype=dtype)


def _zero_past(out: NDArray[np.uint8], valid: NDArray[np.int64]) -> None:
    """Zero the bytes of each row of ``out`` (frames, bytes) from column ``valid[i]`` on, in place.

    Rows are handled by distinct ``valid`` value (a few in practice), so only the bytes to clear are touched.
    """
    short = np.flatnonzero(valid < out.shape[1])
    if short.size == 0:
        return
    cut = np.maximum(valid[short], 0)
    for v in np.flatnonzero(np.bincount(cut)).tolist():
        out[short[cut == v], v:] = 0


def decode_fields(index: FrameIndex, rows: NDArray[np.int64], layout: MessageLayout,
                  names: Sequence[str]) -> NDArray[Any]:
    """Fields ``names`` of the payloads of frames ``rows`` of ``index``, as ``layout.dtype`` decodes them.

    Payloads that MAVLink 2 truncated (trailing zero bytes) are zero-extended.  Only the payload bytes from the
    first to the last of these fields are read, so this is the cheap way to look at a few fields of many
    frames.

    Returns
    -------
    (len(rows),) structured array
        With the named fields (each of its type in ``layout.dtype``) and no others.
    """
    fields = layout.dtype.fields
    assert fields is not None
    wanted = list(dict.fromkeys(names))
    lo = min(fields[f][1] for f in wanted)
    hi = max(fields[f][1] + fields[f][0].itemsize for f in wanted)
    part = np.dtype({"names": wanted, "formats": [fields[f][0] for f in wanted],
                     "offsets": [fields[f][1] - lo for f in wanted], "itemsize": hi - lo})
    n = rows.size
    if n == 0:
        return np.zeros(0, dtype=part)
    raw = np.frombuffer(index.buffer, dtype=np.uint8)
    out = window_rows(raw, index.start[rows] + index.header_len[rows] + lo, hi - lo)
    _zero_past(out, index.payload_len[rows] - lo)
    return out.view(part).reshape(n)
