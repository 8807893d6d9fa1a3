"""PX4 ULog files read through pyulog into the same IMU streams a .tlog gives.

Times are seconds since the log's first message: the ULog header timestamp (the logger's start, µs on
the vehicle's clock), which precedes every data message.  There is one clock, so each stream's
``log_time_s`` equals its ``time_s`` (clock offset 0).  Streams carry ``component_id`` 1 (the autopilot
that wrote the log) and ``imu_id`` = the accelerometer topic's multi-instance.
"""

from __future__ import annotations

import difflib
import io
from collections.abc import Sequence
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
from numpy.typing import NDArray

from drivers.mavlink.errors import TelemetryConfigError, TelemetryError
from drivers.mavlink.streams import ImuStream, build_stream
from drivers.mavlink.tlog import TelemetryLog
from drivers.onboard.counts import onboard_counts
from drivers.onboard.mapping import OnboardImu, SensorSource, check_streams
from drivers.onboard.pairing import pair_by_time
from drivers.onboard.quiet import captured_output

AUTOPILOT_COMPONENT = 1  # MAV_COMP_ID_AUTOPILOT1: the onboard logger's component
PX4_INVALID_RELATIVE = -(2**31)  # PX4's RELATIVE_TIMESTAMP_INVALID


def default_px4_streams() -> tuple[OnboardImu, ...]:
    """``sensor_combined`` instance 0 = base, instance 1 = payload (DESIGN.md §6's id 0 / id 1 convention)."""
    return (OnboardImu.px4_sensor_combined("base", 0), OnboardImu.px4_sensor_combined("payload", 1))


def _vectors(data: dict[str, NDArray[Any]], src: SensorSource, start_us: int,
             where: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(times (n,) s since ``start_us``, values (n, 3) SI) of one source in one ULog dataset."""
    for f in (src.time_field, *src.fields, *((src.time_offset_field,) if src.time_offset_field else ())):
        if f not in data:
            near = difflib.get_close_matches(f, list(data), n=1)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            raise TelemetryConfigError(f"{where}: topic {src.label} has no field {f!r}{hint}")
    raw = data[src.time_field].astype(np.int64)
    keep = np.ones(raw.size, dtype=bool)
    if src.time_offset_field:
        rel = data[src.time_offset_field].astype(np.int64)
        keep = rel != PX4_INVALID_RELATIVE
        raw = raw + np.where(keep, rel, 0)
    zero = int(round(start_us * 1e-6 / src.time_scale_s))
    t = (raw - zero).astype(np.float64) * src.time_scale_s
    v = np.column_stack([data[f].astype(np.float64) for f in src.fields]) * src.scale
    return t[keep], v[keep]


def _stream(datasets: dict[tuple[str, int], dict[str, NDArray[Any]]], imu: OnboardImu, start_us: int,
            where: str) -> ImuStream | None:
    acc_data = datasets.get((imu.accel.topic, imu.accel.instance))
    gyr_data = datasets.get((imu.gyro.topic, imu.gyro.instance))
    if acc_data is None or gyr_data is None:
        return None
    t_a, acc = _vectors(acc_data, imu.accel, start_us, where)
    t_g, gyr = _vectors(gyr_data, imu.gyro, start_us, where)
    if imu.combined or (acc_data is gyr_data and np.array_equal(t_a, t_g)):
        t = t_a
    else:
        t, acc, gyr = pair_by_time(t_a, acc, t_g, gyr)
    return build_stream(imu.name, AUTOPILOT_COMPONENT, imu.accel.instance, t, t, acc, gyr)


def read_ulog(source: str | Path | bytes, streams: Sequence[OnboardImu] | None = None) -> TelemetryLog:
    """Read the IMU streams of a PX4 ULog (file path or its bytes).

    Parameters
    ----------
    source
        The .ulg file, or its content.
    streams
        What to read (default :func:`default_px4_streams`); only the topics they name are parsed.

    Returns
    -------
    TelemetryLog
        ``counts`` is an :class:`~drivers.onboard.counts.OnboardCounts`; ``start_unix_s`` is NaN (the
        header time is the vehicle's clock); ``duration_s`` runs from the header time to the last
        timestamp pyulog saw.  A stream whose topic instance is absent is left out (as in a tlog).

    Raises
    ------
    TelemetryError
        The file cannot be read or is not a ULog (one line naming it).
    TelemetryConfigError
        A mapped topic lacks a field (one line naming the topic and field).
    """
    imus = check_streams(default_px4_streams() if streams is None else streams)
    topics = sorted({s.accel.topic for s in imus} | {s.gyro.topic for s in imus})
    if isinstance(source, bytes | bytearray):
        name, size = "<bytes>", len(source)
        handle: BinaryIO = io.BytesIO(bytes(source))
    else:
        name = str(source)
        try:
            size = Path(source).stat().st_size
            handle = Path(source).open("rb")
        except FileNotFoundError:
            raise TelemetryError(f"{name}: no such log file") from None
        except OSError as exc:
            raise TelemetryError(f"{name}: cannot read ({exc.strerror})") from None
    from pyulog import ULog, ULogException

    try:
        with captured_output(), handle:  # pyulog prints warnings on stdout
            ulog = ULog(handle, topics)
    except ULogException as exc:
        raise TelemetryError(f"{name}: not a readable PX4 ULog ({exc})") from None
    except (OSError, ValueError, IndexError, KeyError) as exc:
        raise TelemetryError(f"{name}: cannot parse as PX4 ULog ({exc})") from None
    start_us = int(ulog.start_timestamp)
    datasets = {(d.name, int(d.multi_id)): d.data for d in ulog.data_list}
    sources = {f"{n}[{i}]": int(next(iter(d.values())).size) for (n, i), d in sorted(datasets.items())}
    out: dict[str, ImuStream] = {}
    for imu in imus:
        s = _stream(datasets, imu, start_us, name)
        if s is not None and len(s):
            out[imu.name] = s
    dropouts = ulog.dropouts
    counts = onboard_counts("ulog", sum(sources.values()), size, sources, dropouts=len(dropouts),
                            dropout_s=sum(int(d.duration) for d in dropouts) * 1e-3,
                            corrupt=bool(ulog.file_corruption))
    duration = max(int(ulog.last_timestamp) - start_us, 0) * 1e-6
    return TelemetryLog(source=name, start_unix_s=float("nan"), duration_s=duration, counts=counts, streams=out)
