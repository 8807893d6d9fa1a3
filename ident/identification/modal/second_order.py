"""The structured second-order fit of a full 6×6 transmissibility (D0 = M⁻¹K, D1 = M⁻¹C).

H(s) = (s² I + D1 s + D0)⁻¹ (D1 s + D0), the exact structure of M q̈ + C (q̇ − ṗ) + K (q − p) = 0
whatever M, C and K are; the poles and shapes are those of the fitted D0, D1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse.linalg import LinearOperator
from threadpoolctl import threadpool_limits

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


class _WeightedResidual:
    """r(x) = w (Ĥ(x) − H) as a real vector [Re; Im], and its Jacobian as a linear operator.

    x = [D0 (row-major), D1 (row-major)] (72,); Ĥ = A⁻¹ N with A = s² I + N, N = D1 s + D0.  The
    derivatives dĤ/dD0[a,b] = A⁻¹[:, a] G[b, :] and dĤ/dD1[a,b] = s A⁻¹[:, a] G[b, :], G = I − Ĥ,
    are applied per line (J v and Jᵀ u) without forming J, whose (2·n_freq·36, 72) size would make
    each trust-region step's factorisation the dominant cost.  The model at the last x is cached:
    ``least_squares`` asks for the residual and the Jacobian at the same point.
    """

    def __init__(self, h: ComplexArray, s: ComplexArray, w: FloatArray) -> None:
        self.h, self.s, self.w = h, s, w
        self._key = b""
        self._ainv = self._g = self._r = np.empty(0, complex)

    def _update(self, x: FloatArray) -> None:
        key = np.asarray(x, float).tobytes()
        if key == self._key:
            return
        d0, d1 = x[:36].reshape(6, 6), x[36:].reshape(6, 6)
        num = d1[None] * self.s[:, None, None] + d0[None]
        ainv = np.linalg.inv((self.s**2)[:, None, None] * np.eye(6)[None] + num)
        hh = ainv @ num
        self._key, self._ainv, self._g, self._r = key, ainv, np.eye(6)[None] - hh, self.w * (hh - self.h)

    def residual(self, x: FloatArray) -> FloatArray:
        """(2·n_freq·36,) real residual."""
        self._update(x)
        r = self._r.ravel()
        return np.concatenate([r.real, r.imag])

    def jacobian(self, x: FloatArray) -> LinearOperator:
        """(2·n_freq·36, 72) Jacobian at x, as matrix-free products."""
        self._update(x)
        ainv, g, s, w = self._ainv, self._g, self.s, self.w
        ainv_h, g_h = np.conj(np.swapaxes(ainv, 1, 2)), np.conj(np.swapaxes(g, 1, 2))
        nf = s.size

        def matvec(v: FloatArray) -> FloatArray:
            v = np.asarray(v, float).ravel()
            p = v[:36].reshape(6, 6)[None] + s[:, None, None] * v[36:].reshape(6, 6)[None]
            d = (w * (ainv @ p @ g)).ravel()
            return np.concatenate([d.real, d.imag])

        def rmatvec(u: FloatArray) -> FloatArray:
            u = np.asarray(u, float).ravel()
            m = u.size // 2
            t = ainv_h @ (w * (u[:m] + 1j * u[m:]).reshape(nf, 6, 6)) @ g_h
            return np.concatenate([np.real(t.sum(axis=0)).ravel(),
                                   np.real(np.einsum("f,fab->ab", np.conj(s), t)).ravel()])

        return LinearOperator((2 * self.h.size, 72), matvec=matvec, rmatvec=rmatvec, dtype=float)


def _gauss_newton_hessian(jac: LinearOperator) -> FloatArray:
    """JᵀJ (n_par, n_par) from the operator's products with the unit vectors."""
    eye = np.eye(jac.shape[1])
    return np.column_stack([jac.rmatvec(jac.matvec(e)) for e in eye])


def second_order_fit(frf: MeasuredFRF, weights: FloatArray | None = None) -> SecondOrderFit:
    """Fit D0, D1 to a full 6×6 transmissibility: linear start, then weighted nonlinear least squares.

    The linear start solves −ω² H = (iω D1 + D0)(I − H) in least squares; the refinement
    minimises Σ |w (H − Ĥ)|² over the 72 entries of D0 and D1 (w from
    :func:`~ident.identification.modal.weights.default_weights`) with ``scipy.optimize.least_squares``
    (trust-region reflective, matrix-free Jacobian).  The pole covariance is the Gauss–Newton
    σ² (JᵀJ)⁻¹, σ² the residual variance, propagated through numerical derivatives of the poles.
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
    whole = frf.mask.all(axis=(1, 2))
    if np.count_nonzero(whole) >= 4:  # the linear start from the lines with no masked element
        wl = wl * whole
    a = (lhs * wl[:, None, None]).reshape(-1, 2 * n)
    b = (rhs * wl[:, None, None]).reshape(-1, n)
    x, *_ = np.linalg.lstsq(np.vstack([a.real, a.imag]), np.vstack([b.real, b.imag]), rcond=None)
    d0, d1 = x[:n].T, x[n:].T
    w = (default_weights(frf) if weights is None else np.asarray(weights, float)) * frf.mask  # masked: weight 0
    problem = _WeightedResidual(h, s, w)
    x0 = np.concatenate([d0.ravel(), d1.ravel()])
    # Parameters scaled by the Jacobian's column norms at the start (D0 ~ ω², D1 ~ ω).  LSMR's
    # tolerances are tight (1e-12): looser ones stop the outer iteration ~1e-7 (relative) short in
    # the poles, tight ones reach the dense solver's optimum to ~1e-9.
    scale = 1.0 / np.maximum(np.sqrt(np.diag(_gauss_newton_hessian(problem.jacobian(x0)))), 1e-300)
    # One BLAS thread: LSMR's vector products are short, and threads' hand-offs cost more than they give.
    with threadpool_limits(limits=1, user_api="blas"):
        sol = least_squares(problem.residual, x0, problem.jacobian, method="trf", tr_solver="lsmr",
                            x_scale=scale, tr_options={"atol": 1e-12, "btol": 1e-12})
    x = sol.x
    d0, d1 = x[:36].reshape(n, n), x[36:].reshape(n, n)
    hess = _gauss_newton_hessian(problem.jacobian(x))
    lam, shapes = _second_order_poles(d0, d1)
    # Pole covariance: numerical derivative of the poles w.r.t. the parameters, propagated.
    sigma2 = 2 * float(sol.cost) / max(sol.fun.size - x.size, 1)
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
