"""Base-to-payload transmissibility H(ω) = (−ω² M + iω C + K)⁻¹ (iω C + K), evaluated in bulk."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ident.dof import DOF_NAMES
from ident.linalg import ComplexArray, FloatArray
from ident.model.formulation import Formulation, Reference, SystemMatrices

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


def _modal_sum(lam: ComplexArray, vec: ComplexArray, r0: ComplexArray, r1: ComplexArray,
               f: FloatArray) -> ComplexArray:
    """Σ_k L_k (R0_k + iω R1_k) / (iω − λ_k) for a real system, in real arithmetic.

    Poles of a real system are real or come in conjugate pairs with conjugate residues X_k.  A pair
    λ = σ ± iω_d contributes (g + g̃) Re X + i (g − g̃) Im X with g + g̃ = 2(iω − σ)/D and
    i(g − g̃) = −2ω_d/D, D = |λ|² − ω² − 2iωσ; a real pole contributes X/(iω − λ).  Every term is a
    frequency weight times a real 6×6 matrix, so the sum is one real matrix product of the stacked
    real and imaginary weights, (2·n_freq, n_terms) @ (n_terms, 36).
    """
    scale = float(np.abs(lam).max())
    upper = np.flatnonzero(lam.imag > 1e-12 * scale)
    real = np.flatnonzero(np.abs(lam.imag) <= 1e-12 * scale)
    left = vec[:6]

    def residues(r: ComplexArray, idx: NDArray[np.intp]) -> ComplexArray:
        # X[k, o*6 + i] = left[o, k] R[k, i]
        return (left.T[idx, :, None] * r[idx, None, :]).reshape(idx.size, 36)

    coeff = np.vstack([np.vstack([x_u.real, x_u.imag, x_r.real])
                       for x_u, x_r in ((residues(r, upper), residues(r, real)) for r in (r0, r1))])
    out = np.empty((f.size, 36), dtype=np.complex128)
    # Blocks of frequencies small enough that every temporary stays in cache.
    for start in range(0, f.size, _BLOCK):
        stop = min(start + _BLOCK, f.size)
        weights = _pole_weights(2 * np.pi * f[start:stop, None], lam[upper], lam[real].real)
        stacked = weights @ coeff  # (2 n_block, 36): real parts, then imaginary parts
        n = stop - start
        out[start:stop].real = stacked[:n]
        out[start:stop].imag = stacked[n:]
    return out.reshape(f.size, 6, 6)


_BLOCK = 2048


def _pole_weights(w: FloatArray, poles: ComplexArray, real_poles: FloatArray) -> FloatArray:
    """Stacked real and imaginary parts (2 n_freq, 2 n_terms) of the modal weights at ω = ``w`` (n, 1)."""
    n_f, n_u, n_r = w.shape[0], poles.size, real_poles.size
    n_terms = 2 * n_u + n_r
    weights = np.empty((2 * n_f, 2 * n_terms))
    wr, wi = weights[:n_f], weights[n_f:]
    sigma, omega_d = poles.real[None, :], poles.imag[None, :]
    a = (np.abs(poles) ** 2)[None, :] - w * w
    b = 2.0 * w * sigma
    den = a * a + b * b
    inv_re, inv_im = a / den, b / den  # 1/D = (a + ib)/(a² + b²) with D = a − ib
    wr[:, :n_u] = 2.0 * (-sigma * inv_re - w * inv_im)  # g + g̃ = 2(iω − σ)/D
    wi[:, :n_u] = 2.0 * (w * inv_re - sigma * inv_im)
    wr[:, n_u : 2 * n_u] = -2.0 * omega_d * inv_re  # i(g − g̃) = −2ω_d/D
    wi[:, n_u : 2 * n_u] = -2.0 * omega_d * inv_im
    if n_r:
        lr = real_poles[None, :]
        den_r = lr * lr + w * w
        wr[:, 2 * n_u : n_terms] = -lr / den_r  # 1/(iω − λ) = (−λ − iω)/(λ² + ω²)
        wi[:, 2 * n_u : n_terms] = -w / den_r
    # the iω R1 terms: iω (x + iy) = −ω y + iω x
    wr[:, n_terms:] = -w * wi[:, :n_terms]
    wi[:, n_terms:] = w * wr[:, :n_terms]
    return weights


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
        h = _modal_sum(lam, vec, w_inv @ b0, w_inv @ b1, f)
    return FrequencyResponse(frequencies_hz=f, matrix=h, formulation=matrices.formulation,
                             reference=matrices.reference, label=label)
