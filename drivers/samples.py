"""Decoded accelerometer / gyro samples: the unit that streams, recordings and analysis exchange."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class SampleBlock:
    """Consecutive samples of one sensor node, decoded from its streaming frames.

    Attributes
    ----------
    sensor : str
        Sensor node name (as in the bench configuration).
    counter : (n,) int64 array
        Sample counter of each sample as sent by the node (unwrapped: monotonically increasing).
    time_s : (n,) float64 array
        Node timestamp of each sample (s, the node's own clock).
    accel : (n, 3) float64 array or None
        Specific force along the sensor's x, y, z axes (m/s²).
    gyro : (n, 3) float64 array or None
        Angular rate about the sensor's x, y, z axes (rad/s), where a gyro is fitted.
    lost_before : int
        Samples missing between the previous block of this sensor and this one (detected from the
        counter; never interpolated).
    """

    sensor: str
    counter: NDArray[np.int64]
    time_s: NDArray[np.float64]
    accel: NDArray[np.float64] | None
    gyro: NDArray[np.float64] | None
    lost_before: int = 0

    def __len__(self) -> int:
        return int(self.counter.size)
