"""Modal analysis of the isolator model: damped and undamped frequencies, damping, labelled shapes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from ident.dof import DOF_NAMES
from ident.linalg import ComplexArray, FloatArray
from ident.model.formulation import Formulation, Reference, SystemMatrices


@dataclass(frozen=True)
class Mode:
    """One mode of M q̈ + C q̇ + K q = 0.

    Attributes
    ----------
    dof : str
        Dominant DOF (by kinetic-energy share), unique within a :class:`ModalResult`.
    damped_hz : float
        f_d = ω_d / 2π (Hz), 0 for an overdamped mode.
    undamped_hz : float
        f_n = |λ| / 2π (Hz).
    damping_ratio : float
        ζ = −σ / |λ|.
    eigenvalue : complex
        λ = σ + jω_d (rad/s); for an overdamped mode the geometric mean pair is summarised.
    shape : (6,) complex array
        Displacement part of the eigenvector, scaled so that the dominant DOF's entry is 1.
    """

    dof: str
    damped_hz: float
    undamped_hz: float
    damping_ratio: float
    eigenvalue: complex
    shape: ComplexArray


@dataclass(frozen=True)
class ModalResult:
    """All six modes of one model, ascending in damped frequency.

    Attributes
    ----------
    formulation, reference
        Which model produced them.
    modes : tuple of Mode
    """

    formulation: Formulation
    reference: Reference
    modes: tuple[Mode, ...]

    def by_dof(self, dof: str) -> Mode:
        """The mode labelled ``dof``."""
        for m in self.modes:
            if m.dof == dof:
                return m
        raise KeyError(dof)

    def damped_hz(self) -> FloatArray:
        """Damped frequencies (6,) in DOF order Tx … Rz (Hz)."""
        return np.array([self.by_dof(d).damped_hz for d in DOF_NAMES])

    def shapes(self) -> ComplexArray:
        """Mode shapes (6 DOF, 6 modes) with modes in DOF-label order Tx … Rz."""
        return np.column_stack([self.by_dof(d).shape for d in DOF_NAMES])


def _energy_share(shape: ComplexArray, mass: FloatArray) -> FloatArray:
    w = np.abs(shape) ** 2 * np.diag(mass)
    return w / w.sum()


def _align_degenerate(shapes: list[ComplexArray], mass: FloatArray) -> list[ComplexArray]:
    """Replace the basis of a repeated-eigenvalue subspace by the DOF-aligned basis within it."""
    phi = np.column_stack(shapes)
    gram = phi.conj().T @ mass @ phi
    proj = phi @ np.linalg.solve(gram, phi.conj().T @ mass)  # M-orthogonal projector onto span(phi)
    participation = np.real(np.einsum("ij,ij->j", mass.conj(), proj)) / np.diag(mass)
    chosen = np.argsort(-participation)[: len(shapes)]
    return [proj[:, j] for j in sorted(chosen)]


def modal_analysis(matrices: SystemMatrices, cluster_tol: float = 1e-7) -> ModalResult:
    """Modes of the free system, labelled by dominant DOF.

    Eigenvalues λ = σ ± jω_d of the state matrix; f_d = ω_d/2π, f_n = |λ|/2π, ζ = −σ/|λ|.  Labels are
    assigned one per DOF by maximising the total kinetic-energy share (Hungarian assignment); within
    a repeated eigenvalue the DOF-aligned basis is used.

    Raises
    ------
    GeometricallyUnstable
        When some DOF is unconstrained (e.g. a six-leg layout with a broken leg).
    """
    matrices.require_constrained()
    lam, vec = np.linalg.eig(matrices.state_matrix())
    scale = float(np.abs(lam).max())
    osc = np.flatnonzero(lam.imag > 1e-9 * scale)
    real = np.flatnonzero(np.abs(lam.imag) <= 1e-9 * scale)
    entries: list[tuple[complex, ComplexArray, float, float, float]] = []
    for k in osc:
        wn = abs(lam[k])
        entries.append((complex(lam[k]), vec[:6, k], lam[k].imag / (2 * np.pi), wn / (2 * np.pi),
                        -lam[k].real / wn))
    if real.size:
        # Overdamped modes: pair real eigenvalues whose displacement shapes are most alike.
        rl = list(real[np.argsort(lam[real].real)])
        while len(rl) >= 2:
            a = rl.pop(0)
            va = vec[:6, a] / np.linalg.norm(vec[:6, a])
            sims = [abs(np.vdot(va, vec[:6, b] / np.linalg.norm(vec[:6, b]))) for b in rl]
            b = rl.pop(int(np.argmax(sims)))
            l1, l2 = lam[a].real, lam[b].real
            wn = float(np.sqrt(l1 * l2))
            entries.append((complex(-wn, 0.0), vec[:6, a], 0.0, wn / (2 * np.pi), -(l1 + l2) / (2 * wn)))
    entries.sort(key=lambda e: (e[3], e[2]))
    shapes = [e[1] for e in entries]
    # DOF-aligned bases inside clusters of (numerically) repeated eigenvalues.
    i = 0
    while i < len(entries):
        j = i + 1
        while j < len(entries) and abs(entries[j][0] - entries[i][0]) <= cluster_tol * scale:
            j += 1
        if j - i > 1:
            shapes[i:j] = _align_degenerate(shapes[i:j], matrices.mass)
        i = j
    share = np.array([_energy_share(s, matrices.mass) for s in shapes])  # (mode, dof)
    rows, cols = linear_sum_assignment(-share)
    label = dict(zip(rows.tolist(), cols.tolist(), strict=True))
    modes = []
    for idx, (lam_k, _, fd, fn, zeta) in enumerate(entries):
        dof = label[idx]
        s = shapes[idx] / shapes[idx][dof]
        modes.append(Mode(dof=DOF_NAMES[dof], damped_hz=float(fd), undamped_hz=float(fn),
                          damping_ratio=float(zeta), eigenvalue=lam_k, shape=np.asarray(s, complex)))
    modes.sort(key=lambda m: (m.damped_hz, m.undamped_hz))
    return ModalResult(formulation=matrices.formulation, reference=matrices.reference, modes=tuple(modes))
