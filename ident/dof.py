"""Names and order of the six generalised coordinates q = [δx, δy, δz, θx, θy, θz] (m, rad)."""

from __future__ import annotations

DOF_NAMES: tuple[str, ...] = ("Tx", "Ty", "Tz", "Rx", "Ry", "Rz")
TRANSLATIONS: tuple[str, ...] = DOF_NAMES[:3]
ROTATIONS: tuple[str, ...] = DOF_NAMES[3:]

