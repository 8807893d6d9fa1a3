"""Frame helpers of small rigid-body motion: g₀, the cross-product matrix, twists moved between points.

A twist X = [x, θ] (m, rad; or its rate or acceleration, the maps are linear) describes the small motion
of a rigid body about a point.  About another point of the same body, offset d from the first, it is
[x + θ × d, θ].  Arrays of twists are (…, 6), DOF order Tx Ty Tz Rx Ry Rz.

The model's reference point r is given in the payload frame P; at rest it lies at B + h e_z + r, with B
the base platform centre and h the platform separation (docs/contracts.md).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ident.linalg import FloatArray

#: Standard gravity (m/s²).
G0 = 9.80665
#: Unit vertical e_z (platform axes; gravity acts along −e_z).
E_Z = np.array([0.0, 0.0, 1.0])

Twist = np.ndarray[Any, Any]


def skew(v: ArrayLike) -> FloatArray:
    """Cross-product matrix S(v) (3, 3): ``skew(v) @ x == np.cross(v, x)``; for row vectors a (n, 3),
    ``a @ skew(v) == np.cross(a, v)``.

    Parameters
    ----------
    v : (3,) array
    """
    x, y, z = (float(a) for a in np.asarray(v, dtype=float).reshape(3))
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def shift_twist(twist: ArrayLike, offset_m: ArrayLike) -> FloatArray:
    """Small-motion twists (…, 6) about point a rewritten about point b: [x + θ × (b − a), θ].

    Parameters
    ----------
    twist : (..., 6) array
        [x (m), θ (rad)] about a, or their rates / accelerations.
    offset_m : (3,) array
        b − a (m), in the body's axes.
    """
    tw = np.asarray(twist, dtype=float)
    out = tw.copy()
    out[..., :3] += tw[..., 3:] @ skew(offset_m)  # θ × d, row-wise
    return out


def shift_matrix(from_point: ArrayLike, to_point: ArrayLike) -> FloatArray:
    """(6, 6) matrix T with twist_about_to = T @ twist_about_from (column form of :func:`shift_twist`)."""
    d = np.asarray(to_point, float) - np.asarray(from_point, float)
    t = np.eye(6)
    t[:3, 3:] = -skew(d)
    return t


def reference_offset(height_m: float, reference_point_m: ArrayLike | None = None) -> FloatArray:
    """Position of the model's reference point about the base platform centre B at rest: h e_z + r (m)."""
    ref = np.zeros(3) if reference_point_m is None else np.asarray(reference_point_m, dtype=float)
    return np.asarray(height_m * E_Z + ref)


def base_centre_to_reference(x_b: ArrayLike, height_m: float,
                             reference_point_m: ArrayLike | None = None) -> FloatArray:
    """Base twist about B (…, 6) → about the model's reference point (B + h e_z + r at rest)."""
    return shift_twist(x_b, reference_offset(height_m, reference_point_m))


def base_twist_about_centre(p: ArrayLike, height_m: float,
                            reference_point_m: ArrayLike | None = None) -> FloatArray:
    """Model base input p (…, 6), about the reference point → base twist about B."""
    return shift_twist(p, -reference_offset(height_m, reference_point_m))


def reference_to_platform_centre(q: ArrayLike, reference_point_m: ArrayLike) -> FloatArray:
    """Payload twist (…, 6) about the reference point (``reference_point_m`` in P) → about the payload centre."""
    return shift_twist(q, -np.asarray(reference_point_m, dtype=float))
