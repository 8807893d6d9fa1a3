"""Mass properties of the isolated body and its 6×6 mass matrices."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ident.errors import InputError
from ident.kinematics.frames import skew
from ident.linalg import FloatArray


@dataclass(frozen=True)
class MassProperties:
    """Rigid body carried by the payload platform.

    Attributes
    ----------
    mass : float
        m (kg).
    com : (3,) array
        Centre of mass c in frame P (m).
    inertia_com : (3, 3) array
        Inertia tensor I_c about the centre of mass, P axes (kg·m²).  Off-diagonal entries are the
        tensor's entries as given (the paper's Ixy, Ixz, Iyz are taken as I[0,1], I[0,2], I[1,2]).
    """

    mass: float
    com: FloatArray
    inertia_com: FloatArray

    def __post_init__(self) -> None:
        com = np.asarray(self.com, dtype=float)
        inertia = np.asarray(self.inertia_com, dtype=float)
        if not self.mass > 0:
            raise InputError(f"mass.mass_kg: must be positive, got {self.mass}")
        if com.shape != (3,):
            raise InputError(f"mass.com_m: expected 3 numbers, got shape {com.shape}")
        if inertia.shape != (3, 3) or not np.allclose(inertia, inertia.T):
            raise InputError("mass.inertia_kg_m2: must be a symmetric 3×3 tensor")
        if np.any(np.linalg.eigvalsh(inertia) <= 0):
            raise InputError("mass.inertia_kg_m2: the tensor is not positive definite")
        object.__setattr__(self, "com", com)
        object.__setattr__(self, "inertia_com", inertia)

    def inertia_about(self, point: FloatArray) -> FloatArray:
        """Inertia tensor about ``point`` (P frame, m) by the parallel-axis theorem (kg·m²)."""
        d = self.com - np.asarray(point, dtype=float)
        return self.inertia_com + self.mass * (float(d @ d) * np.eye(3) - np.outer(d, d))

    def mass_matrix(self, point: FloatArray) -> FloatArray:
        """Physically consistent 6×6 mass matrix for twists written about ``point`` (P frame, m).

        M_r = [[m I, −m S(d)], [m S(d), I_r]] with d = c − r.  About the payload centre this is the
        design's M_P (M[Tx, Ry] = +m e); about the centre of mass it is diag(m I, I_c).
        """
        d = self.com - np.asarray(point, dtype=float)
        m = self.mass
        return np.block([[m * np.eye(3), -m * skew(d)], [m * skew(d), self.inertia_about(point)]])

    def paper_mass_matrix(self) -> FloatArray:
        """The mass matrix exactly as the paper prints it: [[m I, m S(c)], [m S(c)ᵀ, I_O]].

        I_O is the inertia about the payload centre.  M[Tx, Ry] = −m e, the opposite sign to the
        consistent matrix (DESIGN.md §2, formulation ``paper``).
        """
        m, s = self.mass, skew(self.com)
        return np.block([[m * np.eye(3), m * s], [m * s.T, self.inertia_about(np.zeros(3))]])
