"""The structured second-order fit of a full 6×6 transmissibility (D0 = M⁻¹K, D1 = M⁻¹C).

H(s) = (s² I + D1 s + D0)⁻¹ (D1 s + D0), the exact structure of M q̈ + C (q̇ − ṗ) + K (q − p) = 0
whatever M, C and K are; the poles and shapes are those of the fitted D0, D1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ident.dof import DOF_NAMES
from ident.errors import InputError
from ident.identification.frf.types import MeasuredFRF
from ident.identification.modal.weights import default_weights
from ident.linalg import ComplexArray, FloatArray


@dataclass(frozen=True)
class SecondOrderFit:
    """Base-excited second-order model fitted to a full 6×6 transmissibility.

    H(s) = (s² I + D1 s + D0)⁻¹ (D1 s + D0) with D1 = M⁻¹C, D0 = M⁻¹K (real 6×6): the exact
    structure of M q̈ + C (q̇ − ṗ) + K (q − p) = 0, whatever M, C and K are.

    Attributes
    ----------
    d0, d1 : (6, 6) arrays
    eigenvalues : (6,) complex array
        Upper-half-plane poles (rad/s), ascending ω_d.
    shapes : (6, 6) complex array
        Displacement part of the eigenvectors (columns, same order).
    std_real, std_imag : (6,) arrays
        Gauss–Newton standard deviations of Re λ, Im λ (rad/s).
    """

    d0: FloatArray
    d1: FloatArray
    eigenvalues: ComplexArray
    shapes: ComplexArray
    std_real: FloatArray
    std_imag: FloatArray

    def synthesize(self, frequencies_hz: FloatArray) -> ComplexArray:
        """Model transmissibility (n_freq, 6, 6)."""
        return _second_order_h(self.d0, self.d1, 2j * np.pi * np.asarray(frequencies_hz, float))


def _second_order_h(d0: FloatArray, d1: FloatArray, s: ComplexArray) -> ComplexArray:
    num = d1[None] * s[:, None, None] + d0[None]
    den = (s**2)[:, None, None] * np.eye(d0.shape[0])[None] + num
    return np.asarray(np.linalg.solve(den, num))


def _second_order_poles(d0: FloatArray, d1: FloatArray) -> tuple[ComplexArray, ComplexArray]:
    n = d0.shape[0]
    a = np.block([[np.zeros((n, n)), np.eye(n)], [-d0, -d1]])
    lam, vec = np.linalg.eig(a)
    keep = np.flatnonzero(lam.imag > 0)
    keep = keep[np.argsort(lam[keep].imag)]
    return lam[keep], vec[:n, keep]


def _levenberg_marquardt(d0: FloatArray, d1: FloatArray, h: ComplexArray, s: ComplexArray, w: FloatArray,
                         max_iter: int = 100) -> tuple[FloatArray, FloatArray, FloatArray, float, int]:
    """Weighted LM on D0, D1 with the analytic Jacobian, normal equations formed in closed form.

    r = w (Ĥ − H) with Ĥ = A⁻¹ N, A = s² I + N, N = D1 s + D0; dĤ/dD0[a,b] = A⁻¹[:, a] G[b, :]
    and dĤ/dD1[a,b] = s A⁻¹[:, a] G[b, :] with G = I − Ĥ.  Re(JᴴJ) and Re(Jᴴr) are contracted by
    einsum without forming J.  Returns D0, D1, the Gauss–Newton Hessian Re(JᴴJ) (72, 72), the cost
    Σ|r|²/2 and the number of real residuals.
    """
    n = d0.shape[0]
    w2 = w**2
    s_pow = [np.ones_like(s), s, np.abs(s) ** 2]

    def evaluate(a0: FloatArray, a1: FloatArray) -> tuple[ComplexArray, ComplexArray, float]:
        num = a1[None] * s[:, None, None] + a0[None]
        den = (s**2)[:, None, None] * np.eye(n)[None] + num
        ainv = np.linalg.inv(den)
        hh = ainv @ num
        r = w * (hh - h)
        return ainv, hh, float(np.sum(np.abs(r) ** 2) / 2)

    def normal(ainv: ComplexArray, hh: ComplexArray) -> tuple[FloatArray, FloatArray]:
        g = np.eye(n)[None] - hh
        r = w * (hh - h)
        jtj = np.empty((2 * n * n, 2 * n * n))
        blocks = {}
        for k, sp in enumerate(s_pow):
            t = np.einsum("fij,fia,fic->facj", w2 * sp[:, None, None], np.conj(ainv), ainv)
            blocks[k] = np.einsum("facj,fbj,fdj->abcd", t, np.conj(g), g).reshape(n * n, n * n)
        # Block (D1, D0) carries conj(s): its real part uses conj of block with s.
        jtj[: n * n, : n * n] = np.real(blocks[0])
        jtj[: n * n, n * n:] = np.real(blocks[1])
        jtj[n * n:, n * n:] = np.real(blocks[2])
        jtj[n * n:, : n * n] = jtj[: n * n, n * n:].T
        jr0 = np.einsum("fia,fbj,fij->ab", np.conj(ainv), np.conj(g), w * r)
        jr1 = np.einsum("fia,fbj,fij->ab", np.conj(ainv) * np.conj(s)[:, None, None], np.conj(g), w * r)
        return jtj, np.concatenate([np.real(jr0).ravel(), np.real(jr1).ravel()])

    ainv, hh, cost = evaluate(d0, d1)
    mu = 1e-3
    jtj, grad = normal(ainv, hh)
    for _ in range(max_iter):
        damp = jtj + mu * np.diag(np.diag(jtj))
        step = -np.linalg.solve(damp, grad)
        n0, n1 = d0 + step[: n * n].reshape(n, n), d1 + step[n * n:].reshape(n, n)
        ainv_n, hh_n, cost_n = evaluate(n0, n1)
        if np.isfinite(cost_n) and cost_n < cost:
            converged = (cost - cost_n) < 1e-12 * cost
            d0, d1, ainv, hh, cost = n0, n1, ainv_n, hh_n, cost_n
            jtj, grad = normal(ainv, hh)
            mu = max(mu / 3, 1e-12)
            if converged:
                break
        else:
            mu *= 4
            if mu > 1e12:
                break
    return d0, d1, jtj, cost, 2 * h.size


def second_order_fit(frf: MeasuredFRF, weights: FloatArray | None = None) -> SecondOrderFit:
    """Fit D0, D1 to a full 6×6 transmissibility: linear start, then weighted nonlinear least squares.

    The linear start solves −ω² H = (iω D1 + D0)(I − H) in least squares; the refinement
    minimises Σ |w (H − Ĥ)|² over the 72 entries (w from :func:`default_weights`).
    """

    if frf.matrix.shape[1:] != (6, 6) or frf.outputs != DOF_NAMES or frf.inputs != DOF_NAMES:
        raise InputError("modal: the structured fit needs the full 6×6 transmissibility")
    h = frf.matrix
    s = 2j * np.pi * frf.frequencies_hz
    n = 6
    g = np.eye(n)[None] - h  # (f, 6, 6)
    # Row form: (s² H)ᵀ = (I − H)ᵀ [s D1ᵀ + D0ᵀ]  → unknown X = [D0ᵀ; D1ᵀ] (12, 6)
    lhs = np.concatenate([np.swapaxes(g, 1, 2), s[:, None, None] * np.swapaxes(g, 1, 2)], axis=2)  # (f, 6, 12)
    rhs = (s**2)[:, None, None] * np.swapaxes(h, 1, 2)
    wl = 1.0 / np.maximum(np.abs(s), 1e-9) ** 2
    a = (lhs * wl[:, None, None]).reshape(-1, 2 * n)
    b = (rhs * wl[:, None, None]).reshape(-1, n)
    x, *_ = np.linalg.lstsq(np.vstack([a.real, a.imag]), np.vstack([b.real, b.imag]), rcond=None)
    d0, d1 = x[:n].T, x[n:].T
    w = default_weights(frf) if weights is None else np.asarray(weights, float)
    d0, d1, hess, cost, n_res = _levenberg_marquardt(d0, d1, h, s, w)
    lam, shapes = _second_order_poles(d0, d1)
    # Pole covariance: numerical derivative of the poles w.r.t. the parameters, propagated.
    x = np.concatenate([d0.ravel(), d1.ravel()])
    sigma2 = 2 * cost / max(n_res - x.size, 1)
    try:
        cov = np.linalg.pinv(hess) * sigma2
        dl = np.empty((lam.size, x.size), complex)
        for j in range(x.size):
            step = 1e-6 * max(abs(x[j]), 1.0)
            xp = x.copy()
            xp[j] += step
            lp, _ = _second_order_poles(xp[:36].reshape(n, n), xp[36:].reshape(n, n))
            idx = [int(np.argmin(np.abs(lp - lk))) for lk in lam]
            dl[:, j] = (lp[idx] - lam) / step
        std_re = np.sqrt(np.clip(np.einsum("kj,jl,kl->k", dl.real, cov, dl.real), 0, None))
        std_im = np.sqrt(np.clip(np.einsum("kj,jl,kl->k", dl.imag, cov, dl.imag), 0, None))
    except np.linalg.LinAlgError:  # pragma: no cover
        std_re = std_im = np.full(lam.size, np.nan)
    return SecondOrderFit(d0, d1, lam, shapes, std_re, std_im)
