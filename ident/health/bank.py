"""A bank of leg-condition hypotheses, each a steady-state Kalman filter (filterpy) of its model.

Each hypothesis (intact, leg i broken, leg i degraded to a fraction) is the relative-coordinate model
of :mod:`ident.health.model` at the IMU rate, x[k+1] = Φ x[k] + B0 u[k] + B1 u[k+1] + w, with
measurements y[k] = H x[k] + v (the payload's translational acceleration and the relative angular rate).
The filter of each hypothesis is a :class:`filterpy.kalman.KalmanFilter` whose covariance is at its
steady state (the discrete Riccati solution, checked with one filterpy predict/update).  Applying that
steady-state filter to a whole record is a linear time-invariant recursion, which
:func:`innovations` runs for all samples at once; :func:`reference_innovations` runs filterpy's own
predict/update loop sample by sample (slow; used to check the fast path).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from filterpy.kalman import KalmanFilter
from scipy.linalg import solve_discrete_are, solve_triangular
from scipy.signal import lfilter

from ident.dynamics.discretise import foh_discretise
from ident.dynamics.stepping import run_recursion
from ident.errors import InputError
from ident.health.model import relative_model
from ident.linalg import FloatArray
from ident.model.formulation import system_matrices
from ident.model.isolator import Isolator

State = Literal["intact", "leg_broken", "leg_degraded", "leg_degrading"]


@dataclass(frozen=True)
class Hypothesis:
    """One leg condition.

    Attributes
    ----------
    state : {"intact", "leg_broken", "leg_degraded", "leg_degrading"}
        ``leg_degrading`` is a leg slightly below its nominal stiffness (the degrading-fraction
        hypotheses, 0.85 by default), ``leg_degraded`` one well below it (0.5 by default).
    leg : int or None
        Leg number (from 1), None when intact.
    fraction : float
        Stiffness fraction of that leg (1 intact, 0 broken).
    """

    state: State
    leg: int | None
    fraction: float

    @property
    def label(self) -> str:
        """Short label, e.g. ``intact``, ``broken 3``, ``50% 3``."""
        if self.state == "intact":
            return "intact"
        if self.state == "leg_broken":
            return f"broken {self.leg}"
        return f"{self.fraction:.0%} {self.leg}"


def hypothesis_set(n_legs: int, degraded_fraction: float | None = 0.5,
                   degrading_fraction: float | None = None) -> tuple[Hypothesis, ...]:
    """Intact, each leg broken, each leg degraded to ``degraded_fraction`` and each leg degrading to
    ``degrading_fraction`` (either family left out when None)."""
    out = [Hypothesis("intact", None, 1.0)]
    out += [Hypothesis("leg_broken", i, 0.0) for i in range(1, n_legs + 1)]
    for name, frac, state in (("degraded_fraction", degraded_fraction, "leg_degraded"),
                              ("degrading_fraction", degrading_fraction, "leg_degrading")):
        if frac is None:
            continue
        if not 0 < frac < 1:
            raise InputError(f"{name}: must lie strictly between 0 and 1, got {frac}")
        out += [Hypothesis(state, i, frac) for i in range(1, n_legs + 1)]  # type: ignore[arg-type]
    if degraded_fraction is not None and degrading_fraction is not None and not degraded_fraction < degrading_fraction:
        raise InputError(f"degrading_fraction {degrading_fraction}: must be above degraded_fraction "
                         f"{degraded_fraction}")
    return tuple(out)


@dataclass(frozen=True)
class NoiseModel:
    """Noise assumed by every filter of the bank.

    Attributes
    ----------
    input_sigma : (6,) array
        Standard deviation of the error of the measured base input p̈ (m/s², rad/s²) per sample.
    output_sigma : (6,) array
        Standard deviation of the measurement error of y (m/s², rad/s) per sample.
    """

    input_sigma: FloatArray
    output_sigma: FloatArray


@dataclass(frozen=True)
class SteadyFilter:
    """The steady-state Kalman filter of one hypothesis.

    Attributes
    ----------
    hypothesis : Hypothesis
    kf : filterpy.kalman.KalmanFilter
        The filter (F = Φ, B = I on the drive B0 u[k] + B1 u[k+1], H, Q, R; P at steady state).
    phi, b0, b1, h : arrays
        Model matrices (12×12, 12×6, 12×6, 6×12).
    gain : (12, 6) array
        Steady-state Kalman gain.
    s_chol : (6, 6) array
        Lower Cholesky factor of the innovation covariance S.
    log_det_s : float
    """

    hypothesis: Hypothesis
    kf: KalmanFilter
    phi: FloatArray
    b0: FloatArray
    b1: FloatArray
    h: FloatArray
    gain: FloatArray
    s_chol: FloatArray
    log_det_s: float


def measurement_matrix(accel_output: FloatArray) -> FloatArray:
    """H (6, 12): translational rows of q̈ = accel_output x, then the relative angular rate ż_r."""
    h = np.zeros((6, 12))
    h[:3] = accel_output[:3]
    h[3:, 9:] = np.eye(3)
    return h


def steady_filter(isolator: Isolator, hyp: Hypothesis, formulation: str, dt: float,
                  noise: NoiseModel) -> SteadyFilter:
    """Build the steady-state filter of ``hyp`` for samples ``dt`` (s) apart.

    Raises
    ------
    ident.errors.GeometricallyUnstable
        When the hypothesis leaves a DOF unconstrained (e.g. a broken leg of a six-leg layout).
    """
    cond = isolator if hyp.leg is None else isolator.with_degraded_leg(hyp.leg, hyp.fraction)
    sm = system_matrices(cond, formulation)
    sm.require_constrained()
    rm = relative_model(sm)
    dm = foh_discretise(rm.a, rm.b, dt)
    h = measurement_matrix(rm.accel_output)
    bsum = dm.b0 + dm.b1
    q = bsum @ np.diag(np.asarray(noise.input_sigma, float) ** 2) @ bsum.T
    q = 0.5 * (q + q.T) + 1e-18 * np.eye(12)
    r = np.diag(np.asarray(noise.output_sigma, float) ** 2)
    p_prior = solve_discrete_are(dm.phi.T, h.T, q, r)
    kf = KalmanFilter(dim_x=12, dim_z=6, dim_u=12)
    kf.F = dm.phi
    kf.B = np.eye(12)
    kf.H = h
    kf.Q = q
    kf.R = r
    kf.P = p_prior.copy()
    kf.update(np.zeros(6))  # posterior covariance and the steady-state gain
    kf.predict(u=np.zeros(12))  # back to the prior: unchanged at the steady state
    if not np.allclose(kf.P, p_prior, rtol=1e-6, atol=1e-12 * float(np.abs(p_prior).max())):
        raise RuntimeError(f"hypothesis {hyp.label}: Riccati solution is not a filterpy fixed point")
    s = h @ p_prior @ h.T + r
    gain = p_prior @ h.T @ np.linalg.inv(s)
    chol = np.linalg.cholesky(0.5 * (s + s.T))
    return SteadyFilter(hypothesis=hyp, kf=kf, phi=dm.phi, b0=dm.b0, b1=dm.b1, h=h, gain=gain, s_chol=chol,
                        log_det_s=float(2 * np.log(np.diag(chol)).sum()))


def innovations(filt: SteadyFilter, u: FloatArray, y: FloatArray) -> FloatArray:
    """Innovations of the steady-state filter over a whole record, starting from x̂ = 0.

    Parameters
    ----------
    u : (n, 6) array
        Base input p̈ per sample.
    y : (n, 6) array
        Measurements per sample.

    Returns
    -------
    (n, 6) array
        e[k] = y[k] − H x̂⁻[k].
    """
    n = u.shape[0]
    if n < 2:
        return y.copy()
    ftilde = filt.phi @ (np.eye(12) - filt.gain @ filt.h)
    mix = np.hstack([filt.phi @ filt.gain, filt.b0, filt.b1])  # drive = mix @ [y_k; u_k; u_{k+1}]
    drive = mix[:, :6] @ y[:-1].T + mix[:, 6:12] @ u[:-1].T + mix[:, 12:] @ u[1:].T
    states, last = run_recursion(ftilde, drive)
    xs = np.hstack([states, last[:, None]])
    return y - (filt.h @ xs).T


def _loglik_from_squares(r2: FloatArray, log_det_s: float, dof: float | None) -> FloatArray:
    """Log-likelihood from squared whitened innovations r² (Gaussian, or Student t with ``dof``)."""
    m = 6
    if dof is None:
        return -0.5 * (r2 + log_det_s + m * np.log(2 * np.pi))
    from scipy.special import gammaln

    const = gammaln((dof + m) / 2) - gammaln(dof / 2) - 0.5 * m * np.log(dof * np.pi)
    return const - 0.5 * log_det_s - 0.5 * (dof + m) * np.log1p(r2 / dof)


def log_likelihoods(filt: SteadyFilter, e: FloatArray, dof: float | None = None) -> FloatArray:
    """Log-likelihood of each innovation e (n, 6): N(0, S), or a multivariate Student t with scale S and
    ``dof`` degrees of freedom (heavy tails: a transient after lost samples weighs little); returns (n,)."""
    w = solve_triangular(filt.s_chol, e.T, lower=True)
    return _loglik_from_squares(np.einsum("ij,ij->j", w, w), filt.log_det_s, dof)


def stacked_regressors(u: FloatArray, y: FloatArray) -> FloatArray:
    """[y[k]; u[k]; u[k+1]] for k = 0 … n−2, shape (18, n−1), shared by every filter of a bank."""
    return np.ascontiguousarray(np.hstack([y[:-1], u[:-1], u[1:]]).T)


def fast_log_likelihoods(filt: SteadyFilter, u: FloatArray, y: FloatArray,
                         regressors: FloatArray | None = None, dof: float | None = None) -> FloatArray:
    """:func:`log_likelihoods` of :func:`innovations`, fused for speed (:func:`fast_innovations`)."""
    return log_likelihoods(filt, fast_innovations(filt, u, y, regressors), dof)


def fast_innovations(filt: SteadyFilter, u: FloatArray, y: FloatArray,
                     regressors: FloatArray | None = None) -> FloatArray:
    """:func:`innovations` in modal form (n, 6): the same values, faster.

    The predictor x̂⁻[k+1] = F̃ x̂⁻[k] + [ΦK, B0, B1] [y[k]; u[k]; u[k+1]] is diagonalised
    (F̃ = V Λ V⁻¹); only one mode of each complex-conjugate pair is filtered.
    """
    n = u.shape[0]
    if n < 2:
        return y.copy()
    ftilde = filt.phi @ (np.eye(12) - filt.gain @ filt.h)
    mix = np.hstack([filt.phi @ filt.gain, filt.b0, filt.b1])
    lam, vec = np.linalg.eig(ftilde)
    keep = np.flatnonzero(lam.imag >= -1e-12 * np.abs(lam))
    pair = lam[keep].imag > 1e-12 * np.abs(lam[keep])
    proj = np.linalg.inv(vec)[keep] @ mix  # (m, 18) complex
    m = keep.size
    w = stacked_regressors(u, y) if regressors is None else regressors
    dr = np.vstack([proj.real, proj.imag]) @ w  # (2m, n−1)
    etas = np.empty((m, n), dtype=complex)
    etas[:, 0] = 0.0
    etas[:, 1:] = dr[:m] + 1j * dr[m:]
    for row in range(m):
        etas[row] = lfilter([1.0], [1.0, -lam[keep[row]]], etas[row])
    out_map = filt.h @ (vec[:, keep] * np.where(pair, 2.0, 1.0)[None, :])  # (6, m) complex
    pred = np.hstack([out_map.real, -out_map.imag]) @ np.vstack([etas.real, etas.imag])
    return y - pred.T


def reference_innovations(filt: SteadyFilter, u: FloatArray, y: FloatArray) -> FloatArray:
    """The same innovations from filterpy's predict/update loop, sample by sample (slow)."""
    kf = KalmanFilter(dim_x=12, dim_z=6, dim_u=12)
    kf.F, kf.B, kf.H, kf.Q, kf.R = filt.phi, np.eye(12), filt.h, filt.kf.Q, filt.kf.R
    kf.P = filt.kf.P.copy()
    kf.x = np.zeros(12)
    out = np.zeros_like(y)
    for k in range(u.shape[0]):
        kf.update(y[k])
        out[k] = np.ravel(kf.y)
        if k + 1 < u.shape[0]:
            kf.predict(u=filt.b0 @ u[k] + filt.b1 @ u[k + 1])
    return out


