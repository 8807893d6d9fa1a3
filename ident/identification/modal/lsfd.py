"""LSFD: residues for given poles, and the refinement of the poles with the residues eliminated.

Shapes
    Least squares in the frequency domain: H(ω) = Σ_k R_k/(iω − λ_k) + R_k*/(iω − λ_k*) + UR + LR/(iω)²
    with one full residue matrix R_k (n_out × n_in) per distinct pole, a real upper residual UR and
    lower residual LR per element (:func:`lsfd`).
Pole refinement
    Weighted nonlinear least squares on the poles, the residues eliminated for each trial set
    (variable projection, :func:`refine_poles`, ``scipy.optimize.least_squares``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from ident.identification.frf.types import MeasuredFRF
from ident.identification.modal.weights import default_weights
from ident.linalg import ComplexArray, FloatArray


@dataclass(frozen=True)
class LsfdFit:
    """Residues and residual terms of an LSFD fit.

    Attributes
    ----------
    eigenvalues : (k,) complex array
        Distinct poles used (rad/s).
    residues : (k, n_out, n_in) complex arrays
    upper, lower : (n_out, n_in) arrays
        Real upper residual UR and lower residual LR (coefficient of 1/(iω)²).
    residue_std : (k, n_out, n_in) array
        Standard deviation of each residue from the LS covariance (|Re| and |Im| combined).
    """

    eigenvalues: ComplexArray
    residues: ComplexArray
    upper: FloatArray
    lower: FloatArray
    residue_std: FloatArray

    def synthesize(self, frequencies_hz: FloatArray) -> ComplexArray:
        """Synthesized FRFs (n_freq, n_out, n_in)."""
        s = 2j * np.pi * np.asarray(frequencies_hz, float)
        out = self.upper[None] + self.lower[None] / (s**2)[:, None, None]
        for lam, r in zip(self.eigenvalues, self.residues, strict=True):
            out = out + r[None] / (s - lam)[:, None, None] + np.conj(r)[None] / (s - np.conj(lam))[:, None, None]
        return np.asarray(out)


def _design_matrix(s: ComplexArray, lam: ComplexArray, *, upper: bool, lower: bool) -> ComplexArray:
    """LSFD basis (n_freq, n_col): per pole 1/(s−λ) + 1/(s−λ̄) and i(1/(s−λ) − 1/(s−λ̄)) (real and imaginary
    residue parts), then the upper (constant) and lower (1/s²) residual terms when asked."""
    cols = []
    for lk in lam:
        a = 1.0 / (s - lk)
        b = 1.0 / (s - np.conj(lk))
        cols += [a + b, 1j * (a - b)]
    if upper:
        cols.append(np.ones_like(s))
    if lower:
        cols.append(1.0 / s**2)
    return np.column_stack(cols)


def lsfd(frf: MeasuredFRF, eigenvalues: ComplexArray, lower: bool = True, upper: bool = True) -> LsfdFit:
    """Least-squares residues for given poles (one full residue matrix per distinct pole).

    Masked elements (``frf.valid`` False) are left out of their element's least squares.
    """
    lam = np.asarray(eigenvalues, complex)
    design = _design_matrix(2j * np.pi * frf.frequencies_hz, lam, upper=upper, lower=lower)
    a_full = np.vstack([design.real, design.imag])
    nf, no, ni = frf.matrix.shape
    rhs = frf.matrix.reshape(nf, no * ni)
    b_real = np.vstack([rhs.real, rhs.imag])
    keep = np.vstack([frf.mask.reshape(nf, -1)] * 2)  # (2nf, n_el)
    coef = np.zeros((a_full.shape[1], no * ni))
    sigma2 = np.zeros(no * ni)
    cov_diag = np.full((a_full.shape[1], no * ni), np.nan)
    patterns, which = np.unique(keep.T, axis=0, return_inverse=True)  # one solve per distinct set of lines
    for pi, rows in enumerate(patterns):
        cols = np.flatnonzero(which.ravel() == pi)
        a_real = a_full[rows]
        if a_real.shape[0] < a_real.shape[1]:
            continue  # too few kept lines: residues left at 0, spread unknown
        scale = np.linalg.norm(a_real, axis=0)
        c, *_ = np.linalg.lstsq(a_real / scale, b_real[rows][:, cols], rcond=None)
        coef[:, cols] = c / scale[:, None]
        resid = b_real[rows][:, cols] - a_real @ coef[:, cols]
        sigma2[cols] = (resid**2).sum(axis=0) / max(a_real.shape[0] - a_real.shape[1], 1)
        cov_diag[:, cols] = np.diag(np.linalg.pinv(a_real.T @ a_real))[:, None]
    k = lam.size
    res = (coef[0: 2 * k: 2] + 1j * coef[1: 2 * k: 2]).reshape(k, no, ni)
    res_std = np.sqrt((cov_diag[0:2 * k:2] + cov_diag[1:2 * k:2]) * sigma2[None]).reshape(k, no, ni)
    pos = 2 * k
    ur = coef[pos].reshape(no, ni) if upper else np.zeros((no, ni))
    pos += int(upper)
    lr = coef[pos].reshape(no, ni) if lower else np.zeros((no, ni))
    return LsfdFit(lam, res, ur, lr, res_std)


@dataclass(frozen=True)
class RefinedPoles:
    """Poles after the weighted nonlinear least-squares refinement.

    Attributes
    ----------
    eigenvalues : (k,) complex array
    std_real, std_imag : (k,) arrays
        Standard deviations of Re λ and Im λ from the Gauss–Newton covariance (rad/s).
    fit : LsfdFit
    cost : float
        Weighted residual sum of squares / 2.
    """

    eigenvalues: ComplexArray
    std_real: FloatArray
    std_imag: FloatArray
    fit: LsfdFit
    cost: float


def _weighted_lsfd(frf: MeasuredFRF, lam: ComplexArray, w: FloatArray, residuals: bool = True
                   ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Weighted residues (per element) → (coef (n_el, n_col), residual (2 n_freq, n_el), design)."""
    design = _design_matrix(2j * np.pi * frf.frequencies_hz, lam, upper=residuals, lower=residuals)
    a_real = np.vstack([design.real, design.imag])  # (2nf, ncol)
    nf, no, ni = frf.matrix.shape
    rhs = frf.matrix.reshape(nf, no * ni)
    b_real = np.vstack([rhs.real, rhs.imag])
    ww = np.vstack([w.reshape(nf, -1), w.reshape(nf, -1)])  # (2nf, n_el)
    aw = ww.T[:, :, None] * a_real[None]  # (n_el, 2nf, ncol)
    bw = (ww * b_real).T  # (n_el, 2nf)
    scale = np.linalg.norm(a_real, axis=0)
    aws = aw / scale
    gram = np.einsum("eki,ekj->eij", aws, aws) + 1e-12 * np.eye(a_real.shape[1])
    coef = np.linalg.solve(gram, np.einsum("eki,ek->ei", aws, bw)[:, :, None])[:, :, 0] / scale
    resid = bw - np.einsum("eki,ei->ek", aw, coef)
    return coef, resid.T, a_real


def refine_poles(frf: MeasuredFRF, eigenvalues: ComplexArray, weights: FloatArray | None = None
                 ) -> RefinedPoles:
    """Weighted nonlinear least squares on the poles with the residues eliminated (variable projection).

    Minimises Σ |w (H − Ĥ)|² over the distinct poles, Ĥ the LSFD model (full residue matrices,
    upper and lower residuals) fitted for each trial set of poles.  Parameters: log(−Re λ) and
    log(Im λ).  The pole covariance is σ² (JᵀJ)⁻¹ with σ² the residual variance.  Masked elements
    (``frf.valid`` False) have weight 0.
    """
    w = (default_weights(frf) if weights is None else np.asarray(weights, float)) * frf.mask
    lam0 = np.asarray(eigenvalues, complex)
    x0 = np.concatenate([np.log(-lam0.real), np.log(lam0.imag)])
    k = lam0.size

    def to_lam(x: FloatArray) -> ComplexArray:
        return np.asarray(-np.exp(x[:k]) + 1j * np.exp(x[k:]), complex)

    def fun(x: FloatArray) -> FloatArray:
        return _weighted_lsfd(frf, to_lam(x), w)[1].ravel()

    sol = least_squares(fun, x0, method="lm", x_scale="jac")
    lam = to_lam(sol.x)
    n_res = sol.fun.size
    n_par = sol.x.size + _weighted_lsfd(frf, lam, w)[0].size
    sigma2 = float(sol.fun @ sol.fun) / max(n_res - n_par, 1)
    try:
        cov = np.linalg.inv(sol.jac.T @ sol.jac) * sigma2
        sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    except np.linalg.LinAlgError:  # pragma: no cover
        sd = np.full(2 * k, np.nan)
    std_re = np.exp(sol.x[:k]) * sd[:k]
    std_im = np.exp(sol.x[k:]) * sd[k:]
    return RefinedPoles(lam, std_re, std_im, lsfd(frf, lam), float(sol.cost))
