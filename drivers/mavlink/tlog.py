"""Reading telemetry logs (.tlog): every frame counted, the selected IMU streams decoded."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from drivers.mavlink.errors import TelemetryConfigError, TelemetryError
from drivers.mavlink.framing import FrameIndex, check_crc, crc_extra_table, scan_tlog
from drivers.mavlink.imu import ImuMessageSpec, MessageLayout, decode_fields
from drivers.mavlink.signing import SigningKey, SigningState, check_signatures
from drivers.mavlink.streams import ImuStream, build_stream

DECODE_CHUNK = 500_000  # IMU frames decoded at once


@dataclass(frozen=True)
class StreamSource:
    """Where one IMU stream comes from: component id and IMU id (the message's id field)."""

    component_id: int
    imu_id: int = 0


def _default_streams() -> dict[str, StreamSource]:
    return {"base": StreamSource(154, 0), "payload": StreamSource(154, 1)}


@dataclass(frozen=True)
class TelemetrySelection:
    """What to decode: accepted system id, the IMU message and the streams wanted by role.

    The default is DESIGN.md §6: system 1, component 154 (MAV_COMP_ID_GIMBAL), HIGHRES_IMU id 0 = base,
    id 1 = payload.  With a ``signing`` key only correctly signed frames of the system are believed
    (:mod:`drivers.mavlink.signing`).
    """

    system_id: int = 1
    message: ImuMessageSpec = field(default_factory=ImuMessageSpec)
    streams: Mapping[str, StreamSource] = field(default_factory=_default_streams)
    signing: SigningKey | None = None


@dataclass(frozen=True)
class TelemetryCounts:
    """What a log contained.

    Attributes
    ----------
    frames : int
        Frames found (any CRC state).
    bytes : int
        Size of the input.
    bad_bytes : int
        Bytes skipped outside any frame (garbage, a cut final record).
    crc_failures : int
        Frames whose CRC did not match (skipped).
    unknown_messages : int
        Frames with a message id the dialect does not define (CRC not checkable; skipped).
    foreign_system : int
        Valid frames from a system id other than the accepted one (skipped).
    mavlink1, mavlink2 : int
        Valid frames by framing version.
    truncated : bool
        Whether the input ended inside a record.
    sources : dict
        ``"sys/comp MESSAGE" → count`` over valid frames.
    signing : dict or None
        With a signing key: frames of the system ``accepted``, and rejected as ``unsigned``,
        ``bad_signature`` or ``replayed`` (see :func:`drivers.mavlink.signing.check_signatures`).
    """

    frames: int
    bytes: int
    bad_bytes: int
    crc_failures: int
    unknown_messages: int
    foreign_system: int
    mavlink1: int
    mavlink2: int
    truncated: bool
    sources: dict[str, int]
    signing: dict[str, int] | None = None

    def to_json(self) -> dict[str, object]:
        """Plain dict for JSON output."""
        return {"frames": self.frames, "bytes": self.bytes, "bad_bytes": self.bad_bytes,
                "crc_failures": self.crc_failures, "unknown_messages": self.unknown_messages,
                "foreign_system": self.foreign_system, "mavlink1": self.mavlink1, "mavlink2": self.mavlink2,
                "truncated": self.truncated, "sources": dict(self.sources),
                "signing": None if self.signing is None else dict(self.signing)}


@dataclass(frozen=True)
class TelemetryLog:
    """A read log.

    Attributes
    ----------
    source : str
    start_unix_s : float
        tlog timestamp of the first frame (s since 1970); NaN when the log holds no frame.
    duration_s : float
        Last minus first tlog timestamp (s).
    counts : TelemetryCounts
    streams : dict of str to ImuStream
        The selected streams that had at least one valid sample.
    """

    source: str
    start_unix_s: float
    duration_s: float
    counts: TelemetryCounts
    streams: dict[str, ImuStream]

    def missing(self, roles: tuple[str, ...]) -> tuple[str, ...]:
        """Roles among ``roles`` without a single sample."""
        return tuple(r for r in roles if r not in self.streams or len(self.streams[r]) == 0)


def _message_names(ids: NDArray[np.int64]) -> dict[int, str]:
    from pymavlink.dialects.v20 import ardupilotmega as dialect

    out = {}
    for mid in np.unique(ids):
        cls = dialect.mavlink_map.get(int(mid))
        out[int(mid)] = cls.msgname if cls is not None else f"MSG{int(mid)}"
    return out


def _decode_imu(index: FrameIndex, rows: NDArray[np.int64], spec: ImuMessageSpec, layout: MessageLayout,
                t0_us: int) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
                                     NDArray[np.float64]]:
    """Samples of IMU frames ``rows`` (arrival order), in DECODE_CHUNK pieces (bounded memory).

    Returns
    -------
    time_s : (n,) array
        Sample time (s, the message's clock).
    log_time_s : (n,) array
        Receive time (s since ``t0_us``, µs since 1970).
    accel, gyro : (n, 3) arrays
        Specific force (m/s²) and angular rate (rad/s) along the sensor's x, y, z.
    """
    n = rows.size
    lt = (index.log_time_us[rows] - t0_us).astype(np.float64) * 1e-6
    t = np.empty(n)
    acc = np.empty((n, 3))
    gyr = np.empty((n, 3))
    for c0 in range(0, n, DECODE_CHUNK):
        sl = slice(c0, c0 + DECODE_CHUNK)
        rec = decode_fields(index, rows[sl], layout, (spec.time_field, *spec.accel_fields, *spec.gyro_fields))
        np.multiply(rec[spec.time_field].astype(np.float64), spec.time_scale_s, out=t[sl])
        _scaled(rec, spec.accel_fields, spec.accel_scale, acc[sl])
        _scaled(rec, spec.gyro_fields, spec.gyro_scale, gyr[sl])
    return t, lt, acc, gyr


def _scaled(rec: NDArray[Any], names: tuple[str, ...], scale: float, out: NDArray[np.float64]) -> None:
    """``out[:, i] = rec[names[i]]`` as float64 times ``scale``, for a C-contiguous structured ``rec``.

    Fields of one type that follow each other (x, y, z of a message) are converted as one (n, 3) block.
    """
    fields = rec.dtype.fields
    assert fields is not None
    ftype, first = fields[names[0]][:2]
    size = ftype.itemsize
    if not ftype.shape and all(fields[f][0] == ftype and fields[f][1] == first + i * size
                               for i, f in enumerate(names)):
        out[...] = np.ndarray((rec.size, len(names)), dtype=ftype, buffer=rec.view(np.uint8), offset=first,
                              strides=(rec.dtype.itemsize, size))
        np.multiply(out, scale, out=out)
        return
    for i, f in enumerate(names):
        np.multiply(rec[f].astype(np.float64), scale, out=out[:, i])


def decode_index(index: FrameIndex, selection: TelemetrySelection, source: str,
                 signing_state: SigningState | None = None) -> TelemetryLog:
    """Counts and selected IMU streams of an already framed buffer.

    ``signing_state`` carries the signing timestamp rule across calls (live links); None starts afresh.
    """
    spec = selection.message
    layout = spec.layout()
    table = crc_extra_table()
    if layout.msgid >= table.size or table[layout.msgid] != layout.crc_extra:
        raise TelemetryConfigError(f"message {spec.message}: CRC extra differs from the dialect table")
    valid, known = check_crc(index)
    crc_fail = int((known & ~valid).sum())
    own = valid & (index.sysid == selection.system_id)
    foreign = int((valid & ~own).sum())
    signing = None
    if selection.signing is not None:
        check = check_signatures(index, own, selection.signing, signing_state)
        own, signing = check.accepted, check.to_json()
    pairs = index.sysid << 32  # system, component and message id in disjoint bits
    pairs |= index.compid << 24
    pairs |= index.msgid
    if not valid.all():
        pairs = pairs[valid]
    uniq, cnt = np.unique(pairs, return_counts=True)
    names = _message_names(uniq & 0xFFFFFF)
    sources = {f"{int(p >> 32)}/{int((p >> 24) & 0xFF)} {names[int(p & 0xFFFFFF)]}": int(c)
               for p, c in zip(uniq, cnt, strict=True)}
    stamps = index.log_time_us
    t0 = int(stamps[0]) if stamps.size else 0
    streams: dict[str, ImuStream] = {}
    imu_rows = np.flatnonzero(own & (index.msgid == layout.msgid))
    if imu_rows.size:
        comp = index.compid[imu_rows]
        ids = np.zeros(imu_rows.size, np.int64)
        if spec.id_field:
            for c0 in range(0, imu_rows.size, DECODE_CHUNK):  # bounded memory for long logs
                sl = slice(c0, c0 + DECODE_CHUNK)
                ids[sl] = decode_fields(index, imu_rows[sl], layout, [spec.id_field])[spec.id_field]
        for role, src in selection.streams.items():
            rows = imu_rows[(comp == src.component_id) & (ids == src.imu_id)]
            if rows.size:  # only the frames of wanted streams are decoded
                t, lt, acc, gyr = _decode_imu(index, rows, spec, layout, t0)
                streams[role] = build_stream(role, src.component_id, src.imu_id, t, lt, acc, gyr)
    counts = TelemetryCounts(
        frames=len(index), bytes=len(index.buffer), bad_bytes=index.bad_bytes, crc_failures=crc_fail,
        unknown_messages=int((~known).sum()), foreign_system=foreign,
        mavlink1=int((valid & (index.version == 1)).sum()), mavlink2=int((valid & (index.version == 2)).sum()),
        truncated=index.truncated, sources=sources, signing=signing)
    duration = float(stamps[-1] - stamps[0]) * 1e-6 if stamps.size else 0.0
    return TelemetryLog(source=source, start_unix_s=t0 * 1e-6 if stamps.size else float("nan"),
                        duration_s=duration, counts=counts, streams=streams)


def read_tlog(source: str | Path | bytes, selection: TelemetrySelection | None = None) -> TelemetryLog:
    """Read a .tlog file (or its bytes) as far as it goes.

    Bad bytes, CRC failures, unknown messages and frames from other systems are skipped and counted;
    duplicated and out-of-order IMU samples are handled and gaps reported per stream (see
    :class:`~drivers.mavlink.streams.ImuStream`).

    Raises
    ------
    TelemetryError
        When the file cannot be opened (one line naming it).
    """
    sel = selection or TelemetrySelection()
    if isinstance(source, bytes | bytearray):
        buf, name = bytes(source), "<bytes>"
    else:
        name = str(source)
        try:
            buf = Path(source).read_bytes()
        except FileNotFoundError:
            raise TelemetryError(f"{name}: no such telemetry log") from None
        except IsADirectoryError:
            raise TelemetryError(f"{name}: is a directory, expected a .tlog file") from None
        except OSError as exc:
            raise TelemetryError(f"{name}: cannot read ({exc.strerror})") from None
    return decode_index(scan_tlog(buf), sel, name)
