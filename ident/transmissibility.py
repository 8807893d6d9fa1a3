"""Base-to-payload transmissibility H(ω) = (−ω² M + iω C + K)⁻¹ (iω C + K), evaluated in bulk."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ident.dof import DOF_NAMES
from ident.formulation import Formulation, Reference, SystemMatrices
from ident.linalg import ComplexArray, FloatArray

PAPER_BAND_RAD_S: tuple[float, float] = (1.0, 3162.0)


def paper_band_hz(n: int = 2000) -> FloatArray:
    """The paper's analysis band, 1 to 3162 rad/s (0.159 to 503.25 Hz), log spaced, (n,) in Hz."""
    lo, hi = PAPER_BAND_RAD_S
    return np.logspace(np.log10(lo), np.log10(hi), n) / (2 * np.pi)


@dataclass(frozen=True)
class FrequencyResponse:
    """A 6×6 frequency response matrix over a frequency axis.

    Attributes
    ----------
    frequencies_hz : (n_freq,) array
    matrix : (n_freq, 6 outputs, 6 inputs) complex array
        Column j is the payload response to unit base motion in DOF j (Tx … Rz).
    formulation, reference
        Model that produced it (or ``"measured"`` for estimates).
    label : str
        Free text for legends, e.g. ``"intact"`` or ``"leg 6 broken"``.
    """

    frequencies_hz: FloatArray
    matrix: ComplexArray
    formulation: Formulation | str
    reference: Reference | str
    label: str = ""

    def magnitude_db(self) -> FloatArray:
        """20 log10 |H|, shape (n_freq, 6, 6) (dB)."""
        with np.errstate(divide="ignore"):
            return 20.0 * np.log10(np.abs(self.matrix))

    def element(self, output: str, input: str) -> ComplexArray:
        """H[:, output, input] by DOF names, shape (n_freq,)."""
        return self.matrix[:, DOF_NAMES.index(output), DOF_NAMES.index(input)]


def transmissibility_direct(matrices: SystemMatrices, frequencies_hz: FloatArray) -> ComplexArray:
    """H by one batched linear solve per frequency; reference for :func:`transmissibility_response`.

    Returns
    -------
    (n_freq, 6, 6) complex array
    """
    w = 2 * np.pi * np.asarray(frequencies_hz, dtype=float)[:, None, None]
    m, k, c = matrices.mass, matrices.stiffness, matrices.damping
    rhs = 1j * w * c + k
    return np.linalg.solve(-(w**2) * m + rhs, rhs)


def transmissibility_response(
    matrices: SystemMatrices, frequencies_hz: FloatArray, label: str = ""
) -> FrequencyResponse:
    """Transmissibility matrix H(ω) of the model at many frequencies at once.

    Uses the eigen-decomposition of the 12-state system, x = [q, q̇]:
    H(ω) = L diag(1/(iω − λ_k)) (R0 + iω R1) with L the displacement rows of the eigenvectors and
    R0 = V⁻¹ [0; M⁻¹K], R1 = V⁻¹ [0; M⁻¹C], so the cost per frequency is a few small products.
    Falls back to batched solves when the eigenvector basis is ill-conditioned (defective system).

    Parameters
    ----------
    matrices
        The model.
    frequencies_hz : (n_freq,) array
        Evaluation frequencies (Hz).

    Raises
    ------
    GeometricallyUnstable
        When some DOF is unconstrained.
    """
    matrices.require_constrained()
    f = np.asarray(frequencies_hz, dtype=float)
    lam, vec = np.linalg.eig(matrices.state_matrix())
    if np.linalg.cond(vec) > 1e8:
        h = transmissibility_direct(matrices, f)
    else:
        w_inv = np.linalg.inv(vec)
        b0 = np.vstack([np.zeros((6, 6)), np.linalg.solve(matrices.mass, matrices.stiffness)])
        b1 = np.vstack([np.zeros((6, 6)), np.linalg.solve(matrices.mass, matrices.damping)])
        left = vec[:6]  # (6 outputs, 12 modes)
        # Residues per mode, flattened over (output, input): X[k, o*6 + i] = left[o, k] R[k, i].
        x0 = (left.T[:, :, None] * (w_inv @ b0)[:, None, :]).reshape(12, 36)
        x1 = (left.T[:, :, None] * (w_inv @ b1)[:, None, :]).reshape(12, 36)
        jw = 2j * np.pi * f
        g = 1.0 / (jw[:, None] - lam[None, :])  # (n_freq, 12)
        h = (np.hstack([g, jw[:, None] * g]) @ np.vstack([x0, x1])).reshape(f.size, 6, 6)
    return FrequencyResponse(frequencies_hz=f, matrix=h, formulation=matrices.formulation,
                             reference=matrices.reference, label=label)
