"""Names and order of the six generalised coordinates q = [δx, δy, δz, θx, θy, θz] (m, rad)."""

from __future__ import annotations

DOF_NAMES: tuple[str, ...] = ("Tx", "Ty", "Tz", "Rx", "Ry", "Rz")
TRANSLATIONS: tuple[str, ...] = DOF_NAMES[:3]
ROTATIONS: tuple[str, ...] = DOF_NAMES[3:]


def dof_index(name: str) -> int:
    """Index (0..5) of a DOF given by name, case-insensitive; raises ``ValueError`` naming it."""
    for i, n in enumerate(DOF_NAMES):
        if n.lower() == name.strip().lower():
            return i
    raise ValueError(f"unknown DOF {name!r}: expected one of {', '.join(DOF_NAMES)}")
