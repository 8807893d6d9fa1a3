"""Writing PX4 ULogs through pyulog: a real log copied with one more IMU topic instance.

Simulated flights whose base motion comes from a real ULog keep that log whole (every topic, the
dropouts, the parameters) and add the simulated payload IMU as another multi-instance of an IMU topic
(``sensor_combined`` instance 1 by default), so the result reads like an onboard log of the airframe
plus a payload IMU.  pyulog's :meth:`ULog.write_ulog` writes it (pure Python, some 10⁵ messages per
second).
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from drivers.mavlink.errors import TelemetryConfigError, TelemetryError
from drivers.onboard.mapping import PX4_COMBINED_ACCEL, PX4_COMBINED_GYRO
from drivers.onboard.quiet import captured_output


def add_imu_instance(template: str | Path, target: str | Path, time_s: ArrayLike, accel: ArrayLike,
                     gyro: ArrayLike, topic: str = "sensor_combined", instance: int = 1,
                     accel_fields: tuple[str, str, str] = PX4_COMBINED_ACCEL,
                     gyro_fields: tuple[str, str, str] = PX4_COMBINED_GYRO) -> int:
    """Copy the ULog ``template`` to ``target`` with IMU samples added as ``topic`` multi-instance ``instance``.

    Parameters
    ----------
    template, target
        The real log and the file written.
    time_s : (n,) array
        Sample times, s since the template's first message (its header timestamp), as
        :func:`~drivers.onboard.ulog.read_ulog` gives them; written as µs ``timestamp``.
    accel, gyro : (n, 3) arrays
        Specific force (m/s²) and angular rate (rad/s) along the sensor's x, y, z, written to
        ``accel_fields`` / ``gyro_fields`` (float32).  Every other field of the topic is 0 (for
        ``sensor_combined``: the accelerometer's relative timestamp 0 = sampled with the gyro).

    Returns
    -------
    int
        Messages of the added instance.

    Raises
    ------
    TelemetryError
        The template cannot be read or the target written.
    TelemetryConfigError
        The template has no ``topic`` to copy the format from, already has that instance, or the topic
        lacks a field.
    """
    from pyulog import ULog, ULogException

    t = np.asarray(time_s, dtype=np.float64)
    a = np.asarray(accel, dtype=np.float64)
    g = np.asarray(gyro, dtype=np.float64)
    if t.ndim != 1 or a.shape != (t.size, 3) or g.shape != (t.size, 3):
        raise TelemetryConfigError(f"ULog instance: expected (n,) times and (n, 3) accel and gyro, got "
                                   f"{t.shape}, {a.shape}, {g.shape}")
    if t.size and (not np.all(np.isfinite(t)) or t.min() < 0):
        raise TelemetryConfigError("ULog instance: times must be finite and not before the log's start")
    try:
        with captured_output():
            ulog = ULog(str(template))
    except (ULogException, OSError, ValueError) as exc:
        raise TelemetryError(f"{template}: not a readable PX4 ULog ({exc})") from None
    same = [d for d in ulog.data_list if d.name == topic]
    if not same:
        raise TelemetryConfigError(f"{template}: no {topic} topic to take the message format from")
    if any(d.multi_id == instance for d in same):
        raise TelemetryConfigError(f"{template}: already has {topic}[{instance}]")
    model = min(same, key=lambda d: d.multi_id)
    types = {f.field_name: ULog._UNPACK_TYPES[f.type_str][2] for f in model.field_data}
    for f in (*accel_fields, *gyro_fields):
        if f not in types:
            raise TelemetryConfigError(f"{template}: topic {topic} has no field {f!r}")
    new = copy.copy(model)
    new.multi_id = instance
    new.msg_id = max(d.msg_id for d in ulog.data_list) + 1
    new.data = {name: np.zeros(t.size, dtype=dt) for name, dt in types.items()}
    new.data["timestamp"] = (int(ulog.start_timestamp) + np.rint(t * 1e6)).astype(np.uint64)
    for i in range(3):
        new.data[accel_fields[i]] = a[:, i].astype(types[accel_fields[i]])
        new.data[gyro_fields[i]] = g[:, i].astype(types[gyro_fields[i]])
    ulog.data_list.append(new)
    try:
        with Path(target).open("wb") as fh:
            ulog.write_ulog(fh)
    except OSError as exc:
        raise TelemetryError(f"{target}: cannot write ULog ({exc.strerror})") from None
    return int(t.size)
