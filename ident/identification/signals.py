"""Sampled sensor signals as the estimators take them (arrays only, no file formats)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ident.errors import InputError
from ident.kinematics import Sensor
from ident.linalg import FloatArray


@dataclass(frozen=True)
class SensorSamples:
    """Samples of one sensor node.

    Attributes
    ----------
    sensor : Sensor
        Geometry (platform, position, orientation, which parts fitted).
    time_s : (n,) array
        Sample times (s), increasing; samples lost to frame loss are simply absent.
    accel : (n, 3) array or None
        Specific force in sensor axes (m/s²).
    gyro : (n, 3) array or None
        Angular rate in sensor axes (rad/s).
    lost : int
        Number of samples lost (information only).
    """

    sensor: Sensor
    time_s: FloatArray
    accel: FloatArray | None
    gyro: FloatArray | None
    lost: int = 0

    def channels(self) -> FloatArray:
        """Channel matrix (n, n_channels): accel x y z then gyro x y z (those fitted)."""
        parts = []
        if self.sensor.accel:
            if self.accel is None:
                raise InputError(f"sensor {self.sensor.name}: accelerometer declared but no accel samples")
            parts.append(np.asarray(self.accel, float))
        if self.sensor.gyro:
            if self.gyro is None:
                raise InputError(f"sensor {self.sensor.name}: gyro declared but no gyro samples")
            parts.append(np.asarray(self.gyro, float))
        return np.hstack(parts)


def split_platforms(samples: Sequence[SensorSamples]) -> tuple[list[SensorSamples], list[SensorSamples]]:
    """(base sensors, payload sensors); raises :class:`InputError` when a side has none."""
    base = [s for s in samples if s.sensor.platform == "base"]
    payload = [s for s in samples if s.sensor.platform == "payload"]
    if not base:
        raise InputError("sensors: no base-platform sensor")
    if not payload:
        raise InputError("sensors: no payload-platform sensor")
    return base, payload
