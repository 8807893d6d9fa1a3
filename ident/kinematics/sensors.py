"""The sensor model: what an accelerometer and a gyro on a moving platform read (docs/contracts.md).

A sensor at r (m, platform axes, about the platform centre) with orientation R (columns: the sensor's
axes in platform axes) on a platform moving with the small twist X = [x, θ] about its centre reads

* accelerometer (specific force, m/s²): f = Rᵀ (ẍ + θ̈ × r + g0 e_z − g0 (θ × e_z)),
* gyro (rad/s): ω = Rᵀ θ̇.

The tilt term −g0 θ × e_z is gravity seen in the tilted platform axes.  Everything that simulates or
inverts a sensor uses :func:`accelerometer_matrices` / :func:`specific_force` / :func:`angular_rate`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from ident.errors import InputError
from ident.kinematics.frames import E_Z, G0, skew
from ident.linalg import FloatArray

Platform = Literal["base", "payload"]


class AccelerometerMatrices(NamedTuple):
    """Column form of the accelerometer reading f = linear ẍ + angular θ̈ + tilt θ + gravity.

    Attributes
    ----------
    linear, angular, tilt : (3, 3) arrays
        Rᵀ, −Rᵀ S(r) and g0 Rᵀ S(e_z).
    gravity : (3,) array
        g0 Rᵀ e_z (the reading at rest, m/s²).
    """

    linear: FloatArray
    angular: FloatArray
    tilt: FloatArray
    gravity: FloatArray


def accelerometer_matrices(position_m: ArrayLike, orientation: ArrayLike) -> AccelerometerMatrices:
    """The accelerometer model of a sensor at ``position_m`` (3,) with axes ``orientation`` (3, 3)."""
    rt = np.asarray(orientation, dtype=float).T
    return AccelerometerMatrices(linear=rt.copy(), angular=-rt @ skew(position_m), tilt=G0 * rt @ skew(E_Z),
                                 gravity=G0 * rt @ E_Z)


def specific_force(position_m: ArrayLike, orientation: ArrayLike, twist: ArrayLike,
                   accel: ArrayLike) -> FloatArray:
    """Ideal accelerometer readings (n, 3) in sensor axes, without errors.

    Parameters
    ----------
    position_m : (3,) array
        Sensor position about the platform centre (m).
    orientation : (3, 3) array
        Sensor axes in platform axes (columns).
    twist, accel : (n, 6) arrays
        Platform twist [x, θ] and its second derivative about the centre.
    """
    m = accelerometer_matrices(position_m, orientation)
    tw = np.atleast_2d(np.asarray(twist, dtype=float))
    ac = np.atleast_2d(np.asarray(accel, dtype=float))
    return np.asarray(ac[:, :3] @ m.linear.T + ac[:, 3:] @ m.angular.T + tw[:, 3:] @ m.tilt.T + m.gravity)


def angular_rate(orientation: ArrayLike, rate: ArrayLike) -> FloatArray:
    """Ideal gyro readings (n, 3) in sensor axes: Rᵀ θ̇ for platform twist rates ``rate`` (n, 6)."""
    return np.asarray(np.atleast_2d(np.asarray(rate, dtype=float))[:, 3:] @ np.asarray(orientation, dtype=float))


@dataclass(frozen=True)
class Sensor:
    """Geometry of one sensor node (as the identification sees it).

    Attributes
    ----------
    name : str
    platform : {"base", "payload"}
    position_m : (3,) array
        Position in platform axes about the platform centre (m).
    orientation : (3, 3) array
        Columns are the sensor's x, y, z axes written in platform axes.
    accel, gyro : bool
        Which parts are fitted.
    accel_noise, gyro_noise : float
        Noise standard deviations used as least-squares weights (m/s², rad/s).
    """

    name: str
    platform: Platform
    position_m: FloatArray
    orientation: FloatArray = field(default_factory=lambda: np.eye(3))
    accel: bool = True
    gyro: bool = False
    accel_noise: float = 1e-2
    gyro_noise: float = 1e-3

    def __post_init__(self) -> None:
        pos = np.asarray(self.position_m, dtype=float)
        rot = np.asarray(self.orientation, dtype=float)
        if pos.shape != (3,):
            raise InputError(f"sensor {self.name}: position_m needs 3 values")
        if rot.shape != (3, 3) or not np.allclose(rot.T @ rot, np.eye(3), atol=1e-6):
            raise InputError(f"sensor {self.name}: orientation must be a 3×3 rotation matrix")
        if self.platform not in ("base", "payload"):
            raise InputError(f"sensor {self.name}: platform must be base or payload, got {self.platform!r}")
        if not (self.accel or self.gyro):
            raise InputError(f"sensor {self.name}: neither accel nor gyro fitted")
        object.__setattr__(self, "position_m", pos)
        object.__setattr__(self, "orientation", rot)

    @property
    def n_channels(self) -> int:
        """Number of scalar channels: 3 per accelerometer, 3 per gyro (accel first)."""
        return 3 * (int(self.accel) + int(self.gyro))
