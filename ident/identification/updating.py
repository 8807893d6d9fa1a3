"""Model updating: each leg's stiffness and damping fitted to a measured transmissibility matrix.

Parameters are log-ratios to the nominal leg values, x = [ln(k_i/k_i⁰) …, ln(c_i/c_i⁰) …], bounded to
[ln 10⁻³, ln 3], and fitted by ``scipy.optimize.least_squares`` (trust-region reflective within the
bounds, analytic Jacobian, Jacobian-scaled parameters).  Residuals are, for every measured element and
line, the log-magnitude and phase differences ln|Ĥ'/H'| and arg(Ĥ'/H') of the
regularised Ĥ' = Ĥ + ε_j e^{i arg H}, H' = H + ε_j e^{i arg H}, ε_j = 1 % of the largest |H| in input
column j: exact log-magnitude/phase residuals for the significant elements, absolute errors over ε_j
for elements that are zero by symmetry (pure noise), which therefore do not drive the fit.

Verdict per leg (thresholds fixed here and reported with the result):

* ``broken``    k/k⁰ < 0.10 (the leg carries less than a tenth of its stiffness);
* ``degraded``  0.10 ≤ k/k⁰ < 0.90, by (1 − k/k⁰)·100 %;
* ``nominal``   k/k⁰ ≥ 0.90 (stiffer-than-nominal legs are nominal).

Identifiability: the singular values of the weighted Jacobian at the solution, the parameter
correlation matrix from (JᵀJ)⁻¹, and the list of strongly correlated parameter pairs (|ρ| > 0.9), e.g.
mirror-image legs when only a subset of the matrix is measured.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from threadpoolctl import threadpool_limits

from ident.dof import DOF_NAMES
from ident.errors import InputError
from ident.identification.frf.types import MeasuredFRF
from ident.identification.json_values import nan_to_none
from ident.kinematics import shift_matrix
from ident.linalg import FloatArray
from ident.model.formulation import DEFAULT_FORMULATION, system_matrices
from ident.model.isolator import Isolator

BROKEN_BELOW = 0.10
DEGRADED_BELOW = 0.90
LOG_BOUNDS = (float(np.log(1e-3)), float(np.log(3.0)))


@dataclass(frozen=True)
class LegVerdict:
    """Updated properties and condition of one leg.

    Attributes
    ----------
    leg : int
        Leg number (from 1).
    stiffness_ratio, damping_ratio_to_nominal : float
        k/k⁰ and c/c⁰.
    stiffness_ratio_std, damping_ratio_std : float
        Standard deviations from the Gauss–Newton covariance; ``damping_ratio_std`` is NaN when the
        dampers were not fitted (c/c⁰ is then the assumed 1, not a measurement).
    state : {"nominal", "degraded", "broken"}
    degradation_percent : float
        (1 − k/k⁰)·100, 0 for a nominal leg.
    """

    leg: int
    stiffness_ratio: float
    damping_ratio_to_nominal: float
    stiffness_ratio_std: float
    damping_ratio_std: float
    state: str
    degradation_percent: float

    def to_json(self) -> dict[str, object]:
        """Plain dict (unknown numbers as None)."""
        return nan_to_none({"leg": self.leg, "stiffness_ratio": self.stiffness_ratio,
                            "damping_ratio_to_nominal": self.damping_ratio_to_nominal, "state": self.state,
                            "stiffness_ratio_std": self.stiffness_ratio_std,
                            "damping_ratio_std": self.damping_ratio_std,
                            "degradation_percent": self.degradation_percent})


@dataclass(frozen=True)
class Identifiability:
    """Local identifiability of the leg parameters at the solution.

    Attributes
    ----------
    singular_values : (n_par,) array
        Of the weighted Jacobian, descending.
    condition : float
        Largest / smallest singular value.
    correlation : (n_par, n_par) array
        Parameter correlation matrix.
    parameter_names : tuple of str
        ``"k1" … "kn", "c1" … "cn"``.
    correlated_pairs : tuple of (str, str, float)
        Pairs with |ρ| > 0.9.
    """

    singular_values: FloatArray
    condition: float
    correlation: FloatArray
    parameter_names: tuple[str, ...]
    correlated_pairs: tuple[tuple[str, str, float], ...]


@dataclass(frozen=True)
class UpdateResult:
    """Result of :func:`update_legs`.

    Attributes
    ----------
    legs : tuple of LegVerdict
    updated : Isolator
        The isolator with the fitted leg properties.
    formulation : str
    identifiability : Identifiability
    residual_rms : float
        RMS of the weighted residual at the solution (natural-log units ≈ relative error).
    thresholds : dict
        ``{"broken_below": 0.1, "degraded_below": 0.9}``.
    """

    legs: tuple[LegVerdict, ...]
    updated: Isolator
    formulation: str
    identifiability: Identifiability
    residual_rms: float
    thresholds: dict[str, float]

    def to_json(self) -> dict[str, object]:
        """``{"legs": [...], ...}`` (unknown numbers as None)."""
        ident = self.identifiability
        return nan_to_none({"legs": [leg.to_json() for leg in self.legs], "formulation": self.formulation,
                            "residual_rms": self.residual_rms, "thresholds": self.thresholds,
                            "identifiability": {"condition": ident.condition,
                                                "singular_values": ident.singular_values.tolist(),
                                                "correlated_pairs": [list(p) for p in ident.correlated_pairs]}})


def leg_state(ratio: float) -> str:
    """Verdict for a stiffness ratio k/k⁰ (thresholds :data:`BROKEN_BELOW`, :data:`DEGRADED_BELOW`)."""
    return "broken" if ratio < BROKEN_BELOW else "degraded" if ratio < DEGRADED_BELOW else "nominal"


def _model_and_jacobian(isolator: Isolator, k: FloatArray, c: FloatArray, formulation: str, freqs: FloatArray,
                        out_idx: list[int], in_idx: list[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Model H (f, out, in) and its derivatives with respect to each leg's k_i and c_i.

    With A = −ω²M + iωC + K and N = iωC + K, H = A⁻¹N and a leg enters both through the rank-one
    j_i j_iᵀ (j_i its Jacobian row): ∂H/∂k_i = (A⁻¹ j_i)(j_iᵀ (I − H)), ∂H/∂c_i = iω ∂H/∂k_i.
    Both twists are about the payload centre (the paper formulation's CoM model is moved there).
    Returns H, dH/dk (f, out, in, n) and dH/dc (same).
    """
    iso = isolator.with_leg_properties(np.maximum(k, 1e-9), c)
    sm = system_matrices(iso, formulation)
    w = 2 * np.pi * np.asarray(freqs, float)[:, None, None]
    num = 1j * w * sm.damping + sm.stiffness
    a = -(w**2) * sm.mass + num
    h = np.linalg.solve(a, num)
    jac = sm.jacobian  # (n, 6)
    u = np.linalg.solve(a, np.broadcast_to(jac.T, (w.shape[0],) + jac.T.shape))  # (f, 6, n)
    v = np.einsum("nk,fkj->fnj", jac, np.eye(6)[None] - h)  # (f, n, 6)
    ref = sm.reference_point
    if np.any(ref):  # model written about the CoM (paper): move both twists to the payload centre
        to_p, to_ref = shift_matrix(ref, np.zeros(3)), shift_matrix(np.zeros(3), ref)
        h = np.asarray(to_p[None] @ h @ to_ref[None], complex)
        u = to_p[None] @ u
        v = v @ to_ref[None]
    dk = np.einsum("fin,fnj->fijn", u[:, out_idx], v[:, :, in_idx])
    dc = 1j * w[..., None] * dk
    return h[:, out_idx][:, :, in_idx], dk, dc


def update_legs(frf: MeasuredFRF, isolator: Isolator, formulation: str = DEFAULT_FORMULATION,
                band_hz: tuple[float, float] | None = None, fit_damping: bool = True) -> UpdateResult:
    """Fit every leg's stiffness and damping to ``frf``.

    Parameters
    ----------
    frf
        Measured transmissibility (any subset of outputs/inputs), base and payload twists about the
        payload centre P0 (the paper formulation's model, written about the CoM, is moved there).
        Masked elements (``frf.valid``) add nothing to the residual; lines with none kept are dropped.
    isolator
        Nominal isolator (its leg values are the reference of the ratios; its mass properties and
        geometry are taken as known).
    formulation
        ``"rigid-body"`` or ``"paper"``.
    band_hz
        Fit band (Hz).
    fit_damping
        Also fit the dampers (otherwise they stay nominal).
    """
    data = (frf.band(*band_hz) if band_hz is not None else frf).kept_lines()  # masked lines feed nothing
    if data.kind != "transmissibility":
        raise InputError("update: a transmissibility (base-to-payload) FRF matrix is needed")
    n = isolator.n_legs
    k0 = isolator.stiffness.copy()  # nominal values, whatever condition the given isolator is in
    c0 = isolator.damping.copy()
    out_idx = [DOF_NAMES.index(d) for d in data.outputs]
    in_idx = [DOF_NAMES.index(d) for d in data.inputs]
    freqs = data.frequencies_hz
    h = data.matrix
    mag = np.abs(h)
    eps = 0.01 * mag.max(axis=(0, 1), keepdims=True)
    unit = np.where(mag > 0, h / np.where(mag > 0, mag, 1.0), 1.0)
    floor = eps * unit  # ε_j with the measured phase
    h_reg = h + floor
    keep = data.mask.astype(float)  # masked elements (low coherence, lost lines): residual 0
    norm = 1.0 / np.sqrt(max(int(np.count_nonzero(keep)), 1))
    nominal = Isolator(isolator.layout, k0, c0, isolator.mass, None, isolator.name)

    def params(x: FloatArray) -> tuple[FloatArray, FloatArray]:
        k = k0 * np.exp(x[:n])
        c = c0 * np.exp(x[n:]) if fit_damping else c0
        return k, c

    cache: dict[bytes, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def evaluate(x: FloatArray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Model and derivatives at x; ``least_squares`` asks for the residual and Jacobian at one x."""
        key = x.tobytes()
        if key not in cache:
            cache.clear()
            k, c = params(x)
            cache[key] = _model_and_jacobian(nominal, k, c, formulation, freqs, out_idx, in_idx)
        return cache[key]

    def fun(x: FloatArray) -> FloatArray:
        model, _, _ = evaluate(x)
        r = np.log((model + floor) / h_reg) * norm * keep  # ln|·| + i arg(·)
        return np.concatenate([r.real.ravel(), r.imag.ravel()])

    def jacobian(x: FloatArray) -> FloatArray:
        k, c = params(x)
        model, dk, dc = evaluate(x)
        rel = [dk * k[None, None, None, :]]  # d/d ln k
        if fit_damping:
            rel.append(dc * c[None, None, None, :])
        d = np.concatenate(rel, axis=3) * (norm * keep / (model + floor))[..., None]
        d = d.reshape(-1, d.shape[3])
        return np.vstack([d.real, d.imag])

    n_par = 2 * n if fit_damping else n
    x0 = np.zeros(n_par)
    # One BLAS thread: the factorisations of this tall, 16-column Jacobian gain nothing from threads,
    # whose hand-offs cost several times the work on a loaded machine.
    with threadpool_limits(limits=1, user_api="blas"):
        sol = least_squares(fun, x0, jacobian, bounds=LOG_BOUNDS, method="trf", x_scale="jac")
    k, c = params(sol.x)
    jac = sol.jac
    sv = np.linalg.svd(jac, compute_uv=False)
    dof_res = max(2 * int(np.count_nonzero(keep)) - n_par, 1)
    cov = np.linalg.pinv(jac.T @ jac) * float(sol.fun @ sol.fun) / dof_res
    sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sd, sd)
    names = tuple([f"k{i + 1}" for i in range(n)] + ([f"c{i + 1}" for i in range(n)] if fit_damping else []))
    pairs = tuple((names[a], names[b], float(corr[a, b])) for a in range(n_par) for b in range(a + 1, n_par)
                  if abs(corr[a, b]) > 0.9)
    ident = Identifiability(sv, float(sv[0] / max(sv[-1], 1e-300)), corr, names, pairs)
    legs = []
    for i in range(n):
        ratio = float(k[i] / k0[i])
        c_ratio = float(c[i] / c0[i]) if fit_damping else 1.0
        state = leg_state(ratio)
        legs.append(LegVerdict(
            leg=i + 1, stiffness_ratio=ratio, damping_ratio_to_nominal=c_ratio,
            stiffness_ratio_std=float(ratio * sd[i]), damping_ratio_std=float(c_ratio * sd[n + i]) if fit_damping
            else float("nan"), state=state, degradation_percent=0.0 if state == "nominal" else (1 - ratio) * 100))
    updated = Isolator(nominal.layout, k, c, nominal.mass, None, nominal.name)
    rms = float(np.sqrt(np.sum((sol.fun / norm) ** 2) / max(2 * np.count_nonzero(keep), 1)))
    return UpdateResult(tuple(legs), updated, formulation, ident, rms,
                        {"broken_below": BROKEN_BELOW, "degraded_below": DEGRADED_BELOW})
