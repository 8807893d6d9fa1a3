"""System matrices M, K, C and the Jacobian J in the two formulations of DESIGN.md §2.

``paper``
    The published computation, literally: J about the centre of mass, M as the paper prints it.
``rigid-body``
    J and M written about the same reference point (the payload platform centre by default, or the
    centre of mass); physically consistent, and the default for analysis and acceptance.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, cast

import numpy as np

from ident.dof import DOF_NAMES
from ident.errors import GeometricallyUnstable, InputError
from ident.linalg import FloatArray
from ident.model.choices import DEFAULT_FORMULATION, FORMULATIONS, Formulation
from ident.model.geometry import LegLayout
from ident.model.isolator import Isolator

Reference = Literal["payload-centre", "com", "point"]


def check_formulation(name: str) -> Formulation:
    """Validate a formulation name; raises :class:`InputError` naming it."""
    if name not in FORMULATIONS:
        raise InputError(f"formulation: expected one of {', '.join(FORMULATIONS)}, got {name!r}")
    return cast(Formulation, name)


def jacobian(layout: LegLayout, reference_point: FloatArray) -> FloatArray:
    """Leg Jacobian about ``reference_point``.

    Row i is [s_iᵀ, ((p_i − r) × s_i)ᵀ]: leg i's extension rate per unit twist of the payload
    written about r (P frame, m).

    Returns
    -------
    (n_legs, 6) array
    """
    s = layout.unit_vectors()
    arm = layout.payload_points - np.asarray(reference_point, dtype=float)
    return np.hstack([s, np.cross(arm, s)])


@dataclass(frozen=True)
class SystemMatrices:
    """Linear model M q̈ + C (q̇ − ṗ) + K (q − p) = 0 of one isolator in one formulation.

    Attributes
    ----------
    formulation : {"paper", "rigid-body"}
    reference : {"payload-centre", "com"}
        Point the twists q and p are written about.
    reference_point : (3,) array
        That point in frame P (m).
    mass, stiffness, damping : (6, 6) arrays
        M (kg, kg·m, kg·m²), K (N/m …), C (N·s/m …), DOF order Tx Ty Tz Rx Ry Rz.
    jacobian : (n_legs, 6) array
        J used for K and C.
    leg_stiffness, leg_damping : (n_legs,) arrays
        Effective per-leg k_i (N/m) and c_i (N·s/m) in the isolator's present condition.
    """

    formulation: Formulation
    reference: Reference
    reference_point: FloatArray
    mass: FloatArray
    stiffness: FloatArray
    damping: FloatArray
    jacobian: FloatArray
    leg_stiffness: FloatArray
    leg_damping: FloatArray

    def unconstrained_dofs(self, tol: float = 1e-9) -> tuple[str, ...]:
        """DOFs taking part in a motion that no remaining leg resists (empty when K is regular).

        The null space of the Jacobian rows of legs that still carry stiffness is computed by SVD; a
        DOF is named when its component in a null vector exceeds 10 % of that vector's largest.
        """
        active = self.jacobian[self.leg_stiffness > 0]
        if active.shape[0] == 0:
            return DOF_NAMES
        _, sv, vt = np.linalg.svd(active)
        sv_full = np.zeros(6)
        sv_full[: sv.size] = sv
        null = vt[sv_full <= tol * max(float(sv_full.max()), 1.0)]
        names: list[str] = []
        for v in null:
            big = np.abs(v) >= 0.1 * np.abs(v).max()
            names += [DOF_NAMES[j] for j in np.flatnonzero(big) if DOF_NAMES[j] not in names]
        return tuple(sorted(names, key=DOF_NAMES.index))

    def require_constrained(self) -> None:
        """Raise :class:`GeometricallyUnstable` when some DOF is left unconstrained."""
        free = self.unconstrained_dofs()
        if free:
            raise GeometricallyUnstable(free)

    def state_matrix(self) -> FloatArray:
        """State matrix (12, 12) of x = [q, q̇] for the free system M q̈ + C q̇ + K q = 0."""
        minv_k = np.linalg.solve(self.mass, self.stiffness)
        minv_c = np.linalg.solve(self.mass, self.damping)
        return np.block([[np.zeros((6, 6)), np.eye(6)], [-minv_k, -minv_c]])


def system_matrices(
    isolator: Isolator,
    formulation: str = DEFAULT_FORMULATION,
    reference: Reference = "payload-centre",
    point: FloatArray | None = None,
) -> SystemMatrices:
    """Build M, K, C and J for ``isolator``.

    Parameters
    ----------
    isolator
        The isolator in its present condition (broken and degraded legs included).
    formulation
        ``"paper"`` (J about the CoM, M as printed; ``reference`` is ignored and is the CoM) or
        ``"rigid-body"`` (J and M about ``reference``).
    reference
        ``"payload-centre"`` (default), ``"com"``, or ``"point"`` (then ``point`` is required), for
        the rigid-body formulation.
    point : (3,) array, optional
        Reference point in frame P (m) when ``reference == "point"``.
    """
    form = check_formulation(formulation)
    com = isolator.mass.com
    if form == "paper":
        ref: Reference = "com"
        point = com
        mass = isolator.mass.paper_mass_matrix()
    else:
        if reference not in ("payload-centre", "com", "point"):
            raise InputError(f"reference: expected payload-centre, com or point, got {reference!r}")
        if reference == "point" and point is None:
            raise InputError("reference: 'point' needs the point's coordinates")
        ref = reference
        if reference != "point":
            point = com if reference == "com" else np.zeros(3)
        assert point is not None
        point = np.asarray(point, dtype=float)
        mass = isolator.mass.mass_matrix(point)
    jac = jacobian(isolator.layout, point)
    k_legs = isolator.effective_stiffness()
    c_legs = isolator.effective_damping()
    return SystemMatrices(
        formulation=form,
        reference=ref,
        reference_point=np.array(point, dtype=float),
        mass=mass,
        stiffness=jac.T @ (k_legs[:, None] * jac),
        damping=jac.T @ (c_legs[:, None] * jac),
        jacobian=jac,
        leg_stiffness=k_legs,
        leg_damping=c_legs,
    )


def geometry_matrix(isolator: Isolator, formulation: str = DEFAULT_FORMULATION,
                    reference: Reference = "payload-centre") -> FloatArray:
    """A = JᵀJ (6, 6) of the intact layout in the given formulation (paper: about the CoM)."""
    jac = system_matrices(isolator, formulation, reference).jacobian
    return jac.T @ jac
