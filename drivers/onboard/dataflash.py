"""ArduPilot DataFlash (.bin) logs read through pymavlink's ``DFReader_binary`` into IMU streams.

pymavlink parses the FMT / UNIT / MULT / FMTU records and indexes every record by type (its compiled
indexer); the records of the mapped types are then decoded in bulk with numpy from the same bytes,
field by field as ``DFReader`` would (scaled format characters divided by 100 or 1e7).  pymavlink's
wall-clock search (GPS week / ms, a pass over the whole log in Python when there is no GPS) is skipped:
times come from ``TimeUS`` (µs since boot) and are seconds since the log's first timestamped record.
Each stream's ``log_time_s`` is its records' ``TimeUS``, ``time_s`` its sample time (``TimeUS`` for
``IMU``, ``SampleUS`` for ``ACC`` / ``GYR``); ``component_id`` is 1 (the autopilot) and ``imu_id`` the
accelerometer's instance.
"""

from __future__ import annotations

import contextlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from drivers.mavlink.errors import TelemetryConfigError, TelemetryError
from drivers.mavlink.streams import ImuStream, build_stream
from drivers.mavlink.tlog import TelemetryLog
from drivers.onboard.counts import OnboardCounts, onboard_counts
from drivers.onboard.dataflash_format import FMT_TYPE, HEAD, record_dtype, scale_of
from drivers.onboard.mapping import OnboardImu, SensorSource, check_streams
from drivers.onboard.pairing import pair_by_time
from drivers.onboard.quiet import captured_output
from drivers.onboard.ulog import AUTOPILOT_COMPONENT

TIME_COLUMN = "TimeUS"


def default_ardupilot_streams() -> tuple[OnboardImu, ...]:
    """``IMU`` instance 0 = base, instance 1 = payload (DESIGN.md §6's id 0 / id 1 convention)."""
    return (OnboardImu.ardupilot_imu("base", 0), OnboardImu.ardupilot_imu("payload", 1))


def _index(path: str) -> Any:
    """pymavlink's ``DFReader_binary`` on ``path`` without its clock search."""
    from pymavlink.DFReader import DFReader_binary

    class _Indexed(DFReader_binary):
        def init_clock(self) -> None:  # TimeUS is used as it is
            self._rewind(keep_messages=True)

    return _Indexed(path)


@dataclass(frozen=True)
class _Table:
    """Decoded records of one type: structured array and per-column format characters."""

    rows: NDArray[Any]
    chars: dict[str, str]

    def column(self, name: str) -> NDArray[np.float64]:
        v = self.rows[name]
        scale = scale_of(self.chars[name])
        if scale is None:
            return v.astype(np.float64)
        return v.astype(np.float64) / (1.0 / scale)  # as DFReader: divide by 100 / 1e7 (more exact)

    def integer(self, name: str) -> NDArray[np.int64]:
        return self.rows[name].astype(np.int64)


class _Log:
    """The indexed log: record offsets by type, decoded on demand from one view of the file."""

    def __init__(self, reader: Any, raw: NDArray[np.uint8], name: str) -> None:
        self.reader, self.raw, self.name = reader, raw, name
        self._tables: dict[tuple[int, tuple[str, int] | None], _Table] = {}
        self._offsets: dict[int, NDArray[np.int64]] = {}

    def dtype(self, type_id: int) -> np.dtype[Any]:
        fmt = self.reader.formats[type_id]
        where = f"{self.name}: DataFlash format {fmt.name}"
        try:
            dt = record_dtype(fmt.format, tuple(fmt.columns), where)
        except TelemetryConfigError as exc:
            raise TelemetryError(str(exc)) from None
        if dt.itemsize + 3 != fmt.len:
            raise TelemetryError(f"{where}: FMT says {fmt.len} bytes, its format packs {dt.itemsize + 3}")
        return dt

    def offsets(self, type_id: int) -> NDArray[np.int64]:
        """Offsets of the complete records of ``type_id``."""
        if type_id not in self._offsets:
            offs = np.asarray(self.reader.offsets[type_id], dtype=np.int64)
            self._offsets[type_id] = offs[offs + self.reader.formats[type_id].len <= self.raw.size]
        return self._offsets[type_id]

    def _gather(self, offs: NDArray[np.int64], dt: np.dtype[Any]) -> NDArray[Any]:
        """Records (bodies at ``offs``, header skipped) decoded as ``dt``."""
        if not offs.size:
            return np.zeros(0, dtype=dt)
        body = np.lib.stride_tricks.sliding_window_view(self.raw, dt.itemsize)[offs + 3]  # a copy
        return np.ascontiguousarray(body).view(dt).reshape(-1)

    def table(self, type_id: int, instance: tuple[str, int] | None = None) -> _Table:
        """Records of ``type_id`` (only those whose column ``instance[0]`` equals ``instance[1]``)."""
        key = (type_id, instance)
        if key not in self._tables:
            dt = self.dtype(type_id)
            offs = self.offsets(type_id)
            if instance is not None:
                code, pos = dt.fields[instance[0]][:2]  # type: ignore[index]
                field = np.dtype(code)
                col = self._gather(offs + pos, field)
                offs = offs[col == instance[1]]
            fmt = self.reader.formats[type_id]
            self._tables[key] = _Table(self._gather(offs, dt), dict(zip(fmt.columns, fmt.format, strict=True)))
        return self._tables[key]

    def time_at(self, type_id: int, offset: int) -> int:
        dt = self.dtype(type_id)
        code, pos = dt.fields[TIME_COLUMN][:2]  # type: ignore[index]
        return int(np.frombuffer(self.raw, dtype=code, count=1, offset=offset + 3 + pos)[0])

    def time_span_us(self) -> tuple[int, int] | None:
        """``TimeUS`` of the first and of the last timestamped record (file order)."""
        first: tuple[int, int] | None = None
        last: tuple[int, int] | None = None
        for tid, fmt in self.reader.formats.items():
            if tid == FMT_TYPE or TIME_COLUMN not in fmt.columns:
                continue
            offs = self.offsets(tid)
            if offs.size:
                if first is None or offs[0] < first[0]:
                    first = (int(offs[0]), tid)
                if last is None or offs[-1] > last[0]:
                    last = (int(offs[-1]), tid)
        if first is None or last is None:
            return None
        return self.time_at(first[1], first[0]), self.time_at(last[1], last[0])

    def select(self, src: SensorSource) -> _Table | None:
        """The records of ``src`` (its instance only), or None when the log has none of that message."""
        ids = self.reader.name_to_id
        tid = ids.get(src.topic)
        if tid is not None and src.instance_field and src.instance_field in self.reader.formats[tid].columns:
            return self.table(tid, (src.instance_field, src.instance))
        # old logs: IMU, IMU2, IMU3 (ACC1, ACC2, …) with no instance column
        names = ([src.topic] if src.instance == 0 else []) + [f"{src.topic}{src.instance + 1}"]
        for n in names:
            if n in ids:
                return self.table(ids[n])
        return None

    def vectors(self, src: SensorSource, t0_us: int) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                                             NDArray[np.float64]] | None:
        """(sample time s, log time s, values (n, 3)) of ``src``, or None when absent."""
        tab = self.select(src)
        if tab is None:
            return None
        for f in (src.time_field, *src.fields):
            if f not in tab.chars:
                raise TelemetryConfigError(f"{self.name}: DataFlash message {src.topic} has no column {f!r} "
                                           f"(columns: {', '.join(tab.chars)})")
        zero = int(round(t0_us * 1e-6 / src.time_scale_s))
        t = (tab.integer(src.time_field) - zero).astype(np.float64) * src.time_scale_s
        lt = (tab.integer(TIME_COLUMN) - t0_us).astype(np.float64) * 1e-6 if TIME_COLUMN in tab.chars else t
        v = np.empty((t.size, 3))
        for i, f in enumerate(src.fields):
            v[:, i] = tab.column(f)
        if src.scale != 1.0:
            v *= src.scale
        return t, lt, v


def _stream(log: _Log, imu: OnboardImu, t0_us: int) -> ImuStream | None:
    a = log.vectors(imu.accel, t0_us)
    g = log.vectors(imu.gyro, t0_us)
    if a is None or g is None:
        return None
    if imu.combined:
        t, lt, acc, gyr = a[0], a[1], a[2], g[2]
    else:
        t, acc, gyr = pair_by_time(a[0], a[2], g[0], g[2])
        lt = t  # records of two types: no single write time; sample times stand for it
    return build_stream(imu.name, AUTOPILOT_COMPONENT, imu.accel.instance, t, lt, acc, gyr)


def read_dataflash(source: str | Path, streams: Sequence[OnboardImu] | None = None) -> TelemetryLog:
    """Read the IMU streams of an ArduPilot DataFlash log (.bin).

    Parameters
    ----------
    source
        The log file.
    streams
        What to read (default :func:`default_ardupilot_streams`).

    Returns
    -------
    TelemetryLog
        ``counts`` is an :class:`~drivers.onboard.counts.OnboardCounts`; ``start_unix_s`` is NaN (no
        GPS time is looked for); ``duration_s`` is the last minus the first ``TimeUS``.  A stream whose
        message or instance is absent is left out.

    Raises
    ------
    TelemetryError
        The file cannot be read, is empty or has a FMT record inconsistent with its format (one line).
    TelemetryConfigError
        A mapped message lacks a column.
    """
    imus = check_streams(default_ardupilot_streams() if streams is None else streams)
    name = str(source)
    p = Path(source)
    try:
        size = p.stat().st_size
        if p.is_dir():
            raise TelemetryError(f"{name}: is a directory, expected a DataFlash log")
        if size == 0:
            raise TelemetryError(f"{name}: empty file, not a DataFlash log")
    except FileNotFoundError:
        raise TelemetryError(f"{name}: no such log file") from None
    try:
        with captured_output():  # DFReader reports each skipped byte; keep it off the caller's output
            reader = _index(name)
    except OSError as exc:
        raise TelemetryError(f"{name}: cannot read ({exc.strerror})") from None
    except Exception as exc:  # pymavlink raises bare Exceptions on bad FMT records
        raise TelemetryError(f"{name}: not a readable DataFlash log ({exc})") from None
    try:
        return _read(reader, imus, name, size)
    finally:
        with contextlib.suppress(BufferError):  # a view kept alive by a traceback: the mmap closes when freed
            reader.close()


def _read(reader: Any, imus: tuple[OnboardImu, ...], name: str, size: int) -> TelemetryLog:
    log = _Log(reader, np.frombuffer(reader.data_map, dtype=np.uint8), name)
    try:
        span = log.time_span_us()
        t0 = span[0] if span else 0
        out: dict[str, ImuStream] = {}
        for imu in imus:
            s = _stream(log, imu, t0)
            if s is not None and len(s):
                out[imu.name] = s
        counts = _counts(log, size)
        duration = (span[1] - span[0]) * 1e-6 if span else 0.0
        return TelemetryLog(source=name, start_unix_s=float("nan"), duration_s=duration, counts=counts,
                            streams=out)
    finally:
        log.raw = np.zeros(0, dtype=np.uint8)  # no view of the mmap may outlive the reader


def _counts(log: _Log, size: int) -> OnboardCounts:
    reader = log.reader
    sources: dict[str, int] = {}
    good = unknown = 0
    truncated = False
    for tid, offs in enumerate(reader.offsets):
        if not offs:
            continue
        fmt = reader.formats.get(tid)
        if fmt is None:
            unknown += len(offs)
            continue
        complete = log.offsets(tid).size
        truncated = truncated or complete < len(offs)
        sources[fmt.name] = sources.get(fmt.name, 0) + complete
        good += complete * fmt.len
    records = sum(sources.values())
    last = max((o[-1] for o in reader.offsets if o), default=0)
    end = last + reader.formats[int(log.raw[last + 2])].len if records and last + 3 <= size else 0
    stop = reader.data_map.find(HEAD, end) if end + 3 <= size else -1
    if 0 <= stop <= size - 3 and int(log.raw[stop + 2]) not in reader.formats:
        unknown += 1  # pymavlink's indexer stops at a record type no FMT defined: the rest is bad bytes
    bad = size - good
    tail = size - last if records else size
    return onboard_counts("dataflash", records, size, dict(sorted(sources.items())), bad_bytes=bad, unknown=unknown,
                          truncated=truncated, corrupt=bad > (tail if truncated else 0))
