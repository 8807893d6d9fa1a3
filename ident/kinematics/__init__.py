"""Rigid-body kinematics of the two platforms: frames, the sensor model, least-squares platform motion.

* :mod:`ident.kinematics.frames` — g₀, the cross-product matrix, twists moved between points.
* :mod:`ident.kinematics.sensors` — what an accelerometer (specific force) and a gyro read.
* :mod:`ident.kinematics.platform` — a platform's 6-DOF motion from its sensors (least squares).

The names below are the package's public interface.
"""

from ident.kinematics.frames import (
    E_Z,
    G0,
    base_centre_to_reference,
    base_twist_about_centre,
    reference_offset,
    reference_to_platform_centre,
    shift_matrix,
    shift_twist,
    skew,
)
from ident.kinematics.platform import PlatformKinematics, observation_matrix, unseen_dofs
from ident.kinematics.sensors import (
    AccelerometerMatrices,
    Platform,
    Sensor,
    accelerometer_matrices,
    angular_rate,
    specific_force,
)

__all__ = [
    "E_Z", "G0", "AccelerometerMatrices", "Platform", "PlatformKinematics", "Sensor", "accelerometer_matrices",
    "angular_rate", "base_centre_to_reference", "base_twist_about_centre", "observation_matrix",
    "reference_offset", "reference_to_platform_centre", "shift_matrix", "shift_twist", "skew",
    "specific_force", "unseen_dofs",
]
