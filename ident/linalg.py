"""Small linear-algebra helpers shared by the model modules."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.floating[Any]]
ComplexArray = NDArray[np.complexfloating[Any, Any]]


def rotation_z(angle_rad: float) -> FloatArray:
    """Rotation matrix (3, 3) about +Z by ``angle_rad`` (counter-clockwise seen from +Z)."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
