"""Modal parameters from a measured FRF matrix: pLSCF (PolyMAX) poles, LSFD shapes, peak picking.

Poles
    Poly-reference least-squares complex frequency-domain estimator, right matrix-fraction model
    H_o(ω) = β_o(z) α(z)⁻¹ per output row with real matrix coefficients on the z-domain basis
    z = e^{iωΔt}, Δt = 1/(2 f_max); the normal equations are reduced to the denominator (β
    eliminated), the highest coefficient is fixed to I, and the poles are the eigenvalues of the
    companion matrix (λ = ln z / Δt, participation vectors from its eigenvectors).  Every order
    p_min … p_max is solved from one set of normal equations (leading sub-blocks).  Poly-reference
    means an m-fold repeated pole appears as m poles with independent participation vectors.
Selection
    :mod:`ident.identification.stabilization` labels the poles and selects physical ones.
Shapes
    Least squares in the frequency domain: H(ω) = Σ_k R_k/(iω − λ_k) + R_k*/(iω − λ_k*) + UR + LR/(iω)²
    with one full residue matrix R_k (n_out × n_in) per distinct pole, a real upper residual UR and
    lower residual LR per element.  The mode shapes are the leading left singular vectors of R_k
    (m of them for an m-fold pole), scaled so that the dominant DOF's entry is 1.
Uncertainty
    Spread (standard deviation) of frequency, damping and shape over the stable orders: the LSFD is
    repeated with each order's poles.
Cross-check
    Peak picking on the complex mode indicator function with half-power damping.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.signal import find_peaks

from ident.dof import DOF_NAMES
from ident.errors import InputError
from ident.identification.frf import MeasuredFRF
from ident.identification.stabilization import (
    OrderPoles,
    PoleCluster,
    StabilizationDiagram,
    label_stability,
    select_physical_poles,
)
from ident.linalg import ComplexArray, FloatArray

# ------------------------------------------------------------------------------------------ pLSCF


def plscf(frf: MeasuredFRF, orders: Sequence[int], weights: FloatArray | None = None) -> list[OrderPoles]:
    """pLSCF poles for each model order.

    Parameters
    ----------
    frf
        Measured FRFs (n_freq, n_out, n_in); all lines are used.
    orders
        Polynomial orders p (each gives p·n_in poles).
    weights : (n_freq, n_out) array, optional
        Per-line, per-output weights (e.g. 1/σ); default 1.

    Returns
    -------
    list of OrderPoles (upper half plane, 0 < ω_d), one per order.
    """
    h = frf.matrix
    nf, no, ni = h.shape
    pmax = int(max(orders))
    if min(orders) < 1:
        raise InputError("pLSCF: orders must be ≥ 1")
    if nf < pmax + 2:
        raise InputError(f"pLSCF: {nf} frequency lines are too few for order {pmax}")
    f = frf.frequencies_hz
    dt = 1.0 / (2.0 * float(f.max()))
    omega = 2 * np.pi * f
    basis = np.exp(1j * omega[:, None] * dt * np.arange(pmax + 1)[None, :])  # (nf, p+1)
    w = np.ones((nf, no)) if weights is None else np.asarray(weights, float)
    n_a = (pmax + 1) * ni
    rr = np.empty((no, pmax + 1, pmax + 1))
    ss = np.empty((no, pmax + 1, n_a))
    tt = np.empty((no, n_a, n_a))
    for o in range(no):
        x = w[:, o, None] * basis
        y = -(x[:, :, None] * h[:, o, None, :]).reshape(nf, n_a)
        rr[o] = np.real(np.conj(x).T @ x)
        ss[o] = np.real(np.conj(x).T @ y)
        tt[o] = np.real(np.conj(y).T @ y)
    out: list[OrderPoles] = []
    for p in orders:
        na = (p + 1) * ni
        mm = np.zeros((na, na))
        for o in range(no):
            r = rr[o, : p + 1, : p + 1]
            s = ss[o, : p + 1, :na]
            mm += tt[o, :na, :na] - s.T @ np.linalg.solve(r, s)
        a_low = -np.linalg.solve(mm[: p * ni, : p * ni], mm[: p * ni, p * ni:])  # (p·ni, ni)
        comp = np.zeros((p * ni, p * ni))
        if p > 1:
            comp[: (p - 1) * ni, ni:] = np.eye((p - 1) * ni)
        comp[(p - 1) * ni:, :] = -np.hstack([a_low[r * ni:(r + 1) * ni] for r in range(p)])
        zs, vecs = np.linalg.eig(comp)
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = np.log(zs.astype(complex)) / dt
        keep = np.isfinite(lam) & (lam.imag > 1e-9)
        part = vecs[:ni, keep].T
        part = part / np.maximum(np.linalg.norm(part, axis=1, keepdims=True), 1e-300)
        lam_k = lam[keep]
        order_idx = np.argsort(lam_k.imag)
        out.append(OrderPoles(int(p), lam_k[order_idx], part[order_idx]))
    return out


def stabilization_diagram(frf: MeasuredFRF, max_order: int = 24, min_order: int = 2,
                          freq_tol: float = 0.01, damping_tol: float = 0.05, mac_tol: float = 0.95,
                          weights: FloatArray | None = None) -> StabilizationDiagram:
    """pLSCF over orders ``min_order`` … ``max_order`` with stability labels."""
    orders = plscf(frf, list(range(min_order, max_order + 1)), weights)
    labels = label_stability(orders, freq_tol, damping_tol, mac_tol)
    band = (float(frf.frequencies_hz.min()), float(frf.frequencies_hz.max()))
    return StabilizationDiagram(tuple(orders), tuple(labels), band, freq_tol, damping_tol, mac_tol)


# ------------------------------------------------------------------------------------------ LSFD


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


def lsfd(frf: MeasuredFRF, eigenvalues: ComplexArray, lower: bool = True, upper: bool = True) -> LsfdFit:
    """Least-squares residues for given poles (one full residue matrix per distinct pole)."""
    lam = np.asarray(eigenvalues, complex)
    s = 2j * np.pi * frf.frequencies_hz
    cols = []
    for lk in lam:
        a = 1.0 / (s - lk)
        b = 1.0 / (s - np.conj(lk))
        cols += [a + b, 1j * (a - b)]
    if upper:
        cols.append(np.ones_like(s))
    if lower:
        cols.append(1.0 / s**2)
    design = np.column_stack(cols)
    a_real = np.vstack([design.real, design.imag])
    nf, no, ni = frf.matrix.shape
    rhs = frf.matrix.reshape(nf, no * ni)
    b_real = np.vstack([rhs.real, rhs.imag])
    scale = np.linalg.norm(a_real, axis=0)
    coef, *_ = np.linalg.lstsq(a_real / scale, b_real, rcond=None)
    coef = coef / scale[:, None]
    resid = b_real - a_real @ coef
    dof = max(a_real.shape[0] - a_real.shape[1], 1)
    sigma2 = (resid**2).sum(axis=0) / dof
    cov_diag = np.diag(np.linalg.pinv(a_real.T @ a_real))
    k = lam.size
    res = (coef[0: 2 * k: 2] + 1j * coef[1: 2 * k: 2]).reshape(k, no, ni)
    res_std = np.sqrt((cov_diag[0:2 * k:2, None] + cov_diag[1:2 * k:2, None]) * sigma2[None]).reshape(k, no, ni)
    pos = 2 * k
    ur = coef[pos].reshape(no, ni) if upper else np.zeros((no, ni))
    pos += int(upper)
    lr = coef[pos].reshape(no, ni) if lower else np.zeros((no, ni))
    return LsfdFit(lam, res, ur, lr, res_std)


def noise_sigma(frf: MeasuredFRF, window: int = 41) -> FloatArray:
    """Per-element, per-line noise standard deviation estimated from the data themselves.

    The second difference d_k = H_k − (H_{k−1} + H_{k+1})/2 of a smooth FRF on dense lines is noise
    (variance 1.5 σ²); its power averaged over ``window`` neighbouring lines gives σ(f).

    Returns
    -------
    (n_freq, n_out, n_in) array
    """
    h = frf.matrix
    d = np.zeros(h.shape, complex)
    d[1:-1] = h[1:-1] - 0.5 * (h[:-2] + h[2:])
    d[0], d[-1] = d[1], d[-2]
    p = np.abs(d) ** 2 / 1.5
    kernel = np.ones(window) / window
    pad = window // 2
    padded = np.concatenate([np.repeat(p[:1], pad, axis=0), p, np.repeat(p[-1:], pad, axis=0)])
    smooth = np.apply_along_axis(lambda v: np.convolve(v, kernel, mode="valid"), 0, padded)
    return np.asarray(np.sqrt(smooth), float)


def default_weights(frf: MeasuredFRF, floor: float = 1e-2) -> FloatArray:
    """Per-element least-squares weights (n_freq, n_out, n_in).

    * With at least 200 lines: 1/σ(f) from :func:`noise_sigma` (near maximum-likelihood), σ bounded
      below by 10⁻⁴ of the element's column level.
    * Otherwise relative-error weighting 1/max(|H|, floor·max_j), max_j the largest |H| in input
      column j, so elements far below their column's level (zero by symmetry, or pure noise) are
      weighted as absolute errors at ``floor`` of the column level; when coherence is known the weights
      are multiplied by √(γ²/(1 − γ²)) (noise ∝ |H|√((1 − γ²)/γ²)), bounded to a 10⁴ dynamic range.
    """
    mag = np.abs(frf.matrix)
    col = mag.max(axis=(0, 1), keepdims=True)
    if frf.matrix.shape[0] >= 200:
        sigma = np.maximum(noise_sigma(frf), 1e-4 * col)
        w = 1.0 / sigma
        return np.asarray(w / np.median(w), float)
    w = 1.0 / np.maximum(mag, floor * col)
    if frf.coherence is not None:
        coh = np.clip(np.nan_to_num(frf.coherence, nan=0.0), 0.0, 1.0 - 1e-8)
        snr = np.sqrt(coh / (1.0 - coh))
        snr = np.clip(snr, float(snr.max()) * 1e-4, None)
        w = w * snr / float(np.median(snr))
    return np.asarray(w, float)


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
    s = 2j * np.pi * frf.frequencies_hz
    cols = []
    for lk in lam:
        a = 1.0 / (s - lk)
        b = 1.0 / (s - np.conj(lk))
        cols += [a + b, 1j * (a - b)]
    if residuals:
        cols += [np.ones_like(s), 1.0 / s**2]
    design = np.column_stack(cols)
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
    log(Im λ).  The pole covariance is σ² (JᵀJ)⁻¹ with σ² the residual variance.
    """
    from scipy.optimize import least_squares

    w = default_weights(frf) if weights is None else np.asarray(weights, float)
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


# ------------------------------------------------------------------------------------------ modes


@dataclass(frozen=True)
class IdentifiedMode:
    """One identified mode.

    Attributes
    ----------
    dof : str
        Dominant DOF of the shape (unique within an estimate; Hungarian assignment).
    damped_hz, undamped_hz : float
        f_d = Im λ/2π and f_n = |λ|/2π (Hz).
    damping_ratio : float
        ζ = −Re λ/|λ|.
    eigenvalue : complex
        λ (rad/s).
    shape : (n_out,) complex array
        Mode shape over the output DOFs, dominant entry 1.
    std_damped_hz, std_undamped_hz, std_damping : float
        Standard deviation over the stable orders.
    std_shape : (n_out,) array
        Standard deviation of |shape| entries over the stable orders.
    multiplicity : int
        Number of coincident poles in its cluster (2 for a repeated pair).
    n_orders : int
        Orders in which the pole was stable.
    """

    dof: str
    damped_hz: float
    undamped_hz: float
    damping_ratio: float
    eigenvalue: complex
    shape: ComplexArray
    std_damped_hz: float
    std_undamped_hz: float
    std_damping: float
    std_shape: FloatArray
    multiplicity: int
    n_orders: int

    def to_json(self) -> dict[str, object]:
        """Plain dict (shape as magnitudes signed by the real part's sign relative to the dominant)."""
        return {"dof": self.dof, "damped_hz": self.damped_hz, "undamped_hz": self.undamped_hz,
                "damping_ratio": self.damping_ratio, "shape": real_shape(self.shape).tolist(),
                "std_damped_hz": self.std_damped_hz, "std_damping": self.std_damping,
                "multiplicity": self.multiplicity}


def real_shape(shape: ComplexArray) -> FloatArray:
    """Real-valued normal-mode approximation: |ψ_j| signed by cos of its phase relative to the dominant."""
    dom = int(np.argmax(np.abs(shape)))
    rel = shape / shape[dom]
    return np.asarray(np.abs(rel) * np.sign(np.where(np.abs(rel.real) > 0, rel.real, 1.0)), float)


@dataclass(frozen=True)
class PeakEstimate:
    """Peak-picking cross-check.

    Attributes
    ----------
    frequency_hz : float
        Peak of a CMIF curve (Hz).
    damping_ratio : float
        Half-power estimate (f2 − f1)/(2 f_peak); NaN when a half-power point lies outside the band.
    curve : int
        Which singular value curve (0 = largest).
    """

    frequency_hz: float
    damping_ratio: float
    curve: int


@dataclass(frozen=True)
class ModalEstimate:
    """Result of :func:`estimate_modes`.

    Attributes
    ----------
    modes : tuple of IdentifiedMode
        Ascending in damped frequency.
    diagram : StabilizationDiagram
    clusters : tuple of PoleCluster
    fit : LsfdFit
        The LSFD fit at the representative poles.
    frf : MeasuredFRF
        The data (band-limited) the estimate was made from.
    peaks : tuple of PeakEstimate
    """

    modes: tuple[IdentifiedMode, ...]
    diagram: StabilizationDiagram
    clusters: tuple[PoleCluster, ...]
    fit: LsfdFit
    frf: MeasuredFRF
    peaks: tuple[PeakEstimate, ...]
    structured: SecondOrderFit | None = None

    def by_dof(self, dof: str) -> IdentifiedMode:
        """The mode labelled ``dof``."""
        for m in self.modes:
            if m.dof == dof:
                return m
        raise KeyError(dof)

    def synthesized(self) -> ComplexArray:
        """Synthesis on the data's lines (n_freq, n_out, n_in): structured model if fitted, else LSFD."""
        if self.structured is not None:
            return self.structured.synthesize(self.frf.frequencies_hz)
        return self.fit.synthesize(self.frf.frequencies_hz)

    def to_json(self) -> dict[str, object]:
        """``{"modes": [...]}`` ascending."""
        return {"modes": [m.to_json() for m in self.modes]}


def _groups_for_lsfd(lams: ComplexArray, merge: float) -> list[list[int]]:
    """Indices of poles merged for the LSFD (|Δλ| < merge·|Re λ|), in ascending ω_d."""
    order = np.argsort(lams.imag)
    groups: list[list[int]] = []
    for i in order:
        if groups and abs(lams[i] - lams[groups[-1][0]]) < merge * abs(lams[i].real):
            groups[-1].append(int(i))
        else:
            groups.append([int(i)])
    return groups


def _shapes_from_participation(res: ComplexArray, parts: Sequence[ComplexArray]) -> list[ComplexArray]:
    """Shapes of the poles of one LSFD group from its residue matrix and their participation vectors.

    For a rank-one residue R = ψ lᵀ, ψ ∝ R l̄: projecting on the participation vector keeps only the
    inputs that excite the mode (a missed or out-of-band mode that leaks into other residues then
    hardly shows).  For m > 1 coincident poles the DOF-aligned basis of span{R l̄_i} is used, paired
    with the poles by overlap.
    """
    cand = []
    for v in parts:
        a, b = res @ np.conj(v), res @ v
        cand.append(a if np.linalg.norm(a) >= np.linalg.norm(b) else b)
    if len(parts) == 1:
        return [_normalise(cand[0])]
    span, _ = np.linalg.qr(np.column_stack(cand))
    proj = span @ np.conj(span).T
    chosen = sorted(np.argsort(-np.real(np.diag(proj)))[: len(parts)].tolist())
    basis = [proj[:, j] for j in chosen]
    cost = np.array([[abs(np.vdot(c, b)) / (np.linalg.norm(c) * np.linalg.norm(b) + 1e-300) for b in basis]
                     for c in cand])
    rows, cols = linear_sum_assignment(-cost)
    out: list[ComplexArray] = [np.zeros(0, complex)] * len(parts)
    for r, c in zip(rows, cols, strict=True):
        out[r] = _normalise(basis[c])
    return out


def _normalise(shape: ComplexArray) -> ComplexArray:
    return shape / shape[int(np.argmax(np.abs(shape)))]


def _assign_labels(shapes: list[ComplexArray], outputs: Sequence[str],
                   weights: FloatArray | None) -> list[str]:
    w = np.ones(len(outputs)) if weights is None else np.asarray(weights, float)
    share = np.array([np.abs(s) ** 2 * w / np.sum(np.abs(s) ** 2 * w) for s in shapes])
    labels = [""] * len(shapes)
    if len(shapes) <= len(outputs):
        rows, cols = linear_sum_assignment(-share)
        for r, c in zip(rows, cols, strict=True):
            labels[r] = outputs[c]
    else:
        labels = [outputs[int(np.argmax(s))] for s in share]
    return labels


def estimate_modes(frf: MeasuredFRF, *, band_hz: tuple[float, float] | None = None, max_order: int = 20,
                   min_order: int = 2, min_fraction: float = 0.5, label_weights: FloatArray | None = None,
                   merge: float = 0.1, freq_tol: float = 0.01, damping_tol: float = 0.05,
                   mac_tol: float = 0.95, refine: bool = True) -> ModalEstimate:
    """Identify the modes in ``frf``.

    Parameters
    ----------
    frf
        Measured FRF matrix (transmissibility).
    band_hz
        Analysis band (Hz); default all lines.
    max_order, min_order
        pLSCF order range.
    min_fraction
        A physical pole must be stable in at least this fraction of the orders.
    label_weights : (n_out,) array
        DOF weights for the dominant-DOF labelling (e.g. the mass-matrix diagonal); default equal.
    merge
        Poles closer than ``merge``·|Re λ| share one residue matrix in the LSFD (repeated poles).
    freq_tol, damping_tol, mac_tol
        Stability tolerances.
    refine
        Refine the selected poles by weighted nonlinear least squares (:func:`refine_poles`).
    """
    data = frf.band(*band_hz) if band_hz is not None else frf
    norms = np.linalg.norm(data.matrix, axis=2)
    row_w = 1.0 / np.maximum(norms, 1e-3 * float(norms.max()))
    diagram = stabilization_diagram(data, max_order, min_order, freq_tol, damping_tol, mac_tol, row_w)
    clusters = select_physical_poles(diagram, min_fraction)
    if not clusters:
        raise InputError("modal: no stable pole found in the band")
    lams = np.concatenate([c.eigenvalues for c in clusters])
    parts = [p for c in clusters for p in c.participation]
    full = data.matrix.shape[1:] == (6, 6) and data.outputs == DOF_NAMES and data.inputs == DOF_NAMES
    if refine and full:
        return _structured_estimate(data, diagram, clusters, label_weights)
    groups = _groups_for_lsfd(lams, merge)
    lo_hz, hi_hz = float(data.frequencies_hz.min()), float(data.frequencies_hz.max())
    # Refine the distinct poles; drop those that leave the band, exceed critical damping or merge.
    while True:
        distinct = np.array([np.mean(lams[g]) for g in groups])
        refined = refine_poles(data, distinct) if refine else None
        new = refined.eigenvalues if refined is not None else distinct
        fd = new.imag / (2 * np.pi)
        zeta = -new.real / np.abs(new)
        bad = [gi for gi in range(len(groups)) if not (lo_hz <= fd[gi] <= hi_hz and 0 < zeta[gi] < 1)]
        for a in range(len(groups)):
            for b in range(a + 1, len(groups)):
                if a not in bad and b not in bad and abs(new[a] - new[b]) < merge * abs(new[a].real):
                    bad.append(b)
        if not bad:
            break
        groups = [g for gi, g in enumerate(groups) if gi not in bad]
        if not groups:
            raise InputError("modal: no physical pole left after refinement")
    std_re = refined.std_real if refined is not None else np.zeros(len(groups))
    std_im = refined.std_imag if refined is not None else np.zeros(len(groups))
    fit = lsfd(data, new)
    pole_of = np.empty(lams.size, int)
    for gi, g in enumerate(groups):
        pole_of[g] = gi
    kept = [i for g in groups for i in g]
    shapes_all: list[ComplexArray] = []
    for gi, g in enumerate(groups):
        shapes_all += _shapes_from_participation(fit.residues[gi], [parts[i] for i in g])
    labels = _assign_labels(shapes_all, data.outputs, label_weights)
    cluster_of = np.concatenate([[ci] * c.multiplicity for ci, c in enumerate(clusters)])
    modes = []
    for k, i in enumerate(kept):
        gi = pole_of[i]
        lam = complex(new[gi])
        wn = abs(lam)
        # First-order propagation of the pole covariance to f_d, f_n and ζ.
        d_fn = np.hypot(lam.real * std_re[gi], lam.imag * std_im[gi]) / wn / (2 * np.pi)
        d_z = np.hypot((lam.imag**2 / wn**3) * std_re[gi], (lam.real * lam.imag / wn**3) * std_im[gi])
        c = clusters[int(cluster_of[i])]
        modes.append(IdentifiedMode(
            dof=labels[k], damped_hz=lam.imag / (2 * np.pi), undamped_hz=wn / (2 * np.pi),
            damping_ratio=-lam.real / wn, eigenvalue=lam, shape=shapes_all[k],
            std_damped_hz=float(std_im[gi] / (2 * np.pi)), std_undamped_hz=float(d_fn),
            std_damping=float(d_z), std_shape=_shape_spread(data, groups, c, shapes_all[k]),
            multiplicity=len(groups[gi]), n_orders=c.n_orders))
    modes.sort(key=lambda m: m.damped_hz)
    return ModalEstimate(tuple(modes), diagram, tuple(clusters), fit, data, tuple(peak_picking(data)))


def _structured_estimate(data: MeasuredFRF, diagram: StabilizationDiagram, clusters: list[PoleCluster],
                         label_weights: FloatArray | None) -> ModalEstimate:
    """Modes from the structured second-order refinement, cross-checked against the pLSCF clusters."""
    so = second_order_fit(data)
    lam = so.eigenvalues
    shapes = [_normalise(so.shapes[:, k]) for k in range(lam.size)]
    labels = _assign_labels(shapes, data.outputs, label_weights)
    plscf_poles = np.concatenate([c.eigenvalues for c in clusters])
    n_orders = [c.n_orders for c in clusters for _ in range(c.multiplicity)]
    modes = []
    fit = lsfd(data, lam)
    for k in range(lam.size):
        lk = complex(lam[k])
        wn = abs(lk)
        dist = np.abs(plscf_poles - lk) / wn
        j = int(np.argmin(dist))
        d_fn = np.hypot(lk.real * so.std_real[k], lk.imag * so.std_imag[k]) / wn / (2 * np.pi)
        d_z = np.hypot((lk.imag**2 / wn**3) * so.std_real[k], (lk.real * lk.imag / wn**3) * so.std_imag[k])
        modes.append(IdentifiedMode(
            dof=labels[k], damped_hz=lk.imag / (2 * np.pi), undamped_hz=wn / (2 * np.pi),
            damping_ratio=-lk.real / wn, eigenvalue=lk, shape=shapes[k],
            std_damped_hz=float(so.std_imag[k] / (2 * np.pi)), std_undamped_hz=float(d_fn),
            std_damping=float(d_z), std_shape=np.zeros(6),
            multiplicity=int(np.count_nonzero(np.abs(lam - lk) < 0.1 * abs(lk.real))),
            n_orders=n_orders[j] if dist[j] < 0.05 else 0))
    modes.sort(key=lambda m: m.damped_hz)
    return ModalEstimate(tuple(modes), diagram, tuple(clusters), fit, data, tuple(peak_picking(data)),
                         structured=so)


def _shape_spread(frf: MeasuredFRF, groups: list[list[int]], cluster: PoleCluster,
                  shape: ComplexArray) -> FloatArray:
    """Spread of |shape| entries when the LSFD is repeated at each stable order's pole of the cluster."""
    mags = []
    for lam_o in cluster.per_order.values():
        fit = lsfd(frf, np.array([np.mean(lam_o)]), lower=True, upper=True)
        u = np.linalg.svd(fit.residues[0])[0]
        best = max(range(min(u.shape[1], len(lam_o))), key=lambda j: abs(np.vdot(u[:, j], shape)))
        mags.append(np.abs(_normalise(u[:, best])))
    return np.std(np.array(mags), axis=0) if len(mags) > 1 else np.zeros(shape.size)


# ------------------------------------------------------------------------------------ peak picking


def cmif(frf: MeasuredFRF) -> FloatArray:
    """Complex mode indicator function: singular values of H per line, (n_freq, min(n_out, n_in))."""
    return np.asarray(np.linalg.svd(frf.matrix, compute_uv=False), float)


def peak_picking(frf: MeasuredFRF, prominence_db: float = 3.0) -> list[PeakEstimate]:
    """Peaks of the CMIF curves with half-power damping (cross-check of the pLSCF result).

    Each singular-value curve, smoothed by a running median over 1 % of the lines (noise on dense
    lines), is searched for local maxima with at least ``prominence_db`` prominence; the half-power
    points are where the curve falls to peak/√2 on each side (linear interpolation).  Peaks within
    2 % of a stronger curve's peak are dropped.
    """
    from scipy.ndimage import median_filter

    sv = cmif(frf)
    win = max(frf.frequencies_hz.size // 100, 1) | 1
    if win > 1:
        sv = median_filter(sv, size=(win, 1), mode="nearest")
    f = frf.frequencies_hz
    out: list[PeakEstimate] = []
    for c in range(sv.shape[1]):
        curve = sv[:, c]
        db = 20 * np.log10(np.maximum(curve, 1e-300))
        idx, _ = find_peaks(db, prominence=prominence_db)
        for i in idx:
            if any(abs(p.frequency_hz - f[i]) < 0.02 * f[i] for p in out):
                continue
            half = curve[i] / np.sqrt(2)
            left = np.flatnonzero(curve[:i] < half)
            right = np.flatnonzero(curve[i:] < half)
            zeta = float("nan")
            if left.size and right.size:
                a = left[-1]
                b = i + right[0]
                f1 = np.interp(half, [curve[a], curve[a + 1]], [f[a], f[a + 1]])
                f2 = np.interp(half, [curve[b], curve[b - 1]], [f[b], f[b - 1]])
                zeta = float((f2 - f1) / (2 * f[i]))
            out.append(PeakEstimate(float(f[i]), zeta, c))
    out.sort(key=lambda p: p.frequency_hz)
    return out


def dof_names() -> tuple[str, ...]:
    """DOF order used for outputs and inputs."""
    return DOF_NAMES


# ------------------------------------------------------------------------- structured refinement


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
