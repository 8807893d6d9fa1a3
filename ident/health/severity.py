"""Severity of a named leg: its stiffness fraction, estimated from a likelihood profile over k ∈ [0, 1].

Once the hypothesis bank has named a leg, the same innovations are computed for a grid of models of that
leg (:data:`GRID`: k = 0 is the broken leg — no spring, no damper —, 0 < k < 1 the leg keeping k of its
stiffness with its damper, k = 1 the intact isolator), each a steady-state Kalman filter like the bank's.
Their block log-likelihoods, summed over the blocks since the change point (the block after which the
named hypothesis's cumulative evidence against "intact" last stood at its minimum, the maximum-likelihood
onset of a step change) and at most :data:`MAX_WINDOW_S` back, tempered as the bank's evidence is, give a
1-D log-likelihood profile ℓ(k).  The estimate is its maximum (cubic-spline interpolation between grid points)
and the interval is the likelihood-ratio interval {k : ℓ(k) ≥ ℓ_max − χ²₁(0.95)/2 = ℓ_max − 1.92}, each side
widened in quadrature by the model's residual error :data:`MODEL_ERROR` (:func:`with_model_error`), so that a
long window's interval does not shrink below what the model can tell.

Which leg is named (mirror twins included) is the bank's decision, on all six base and six payload DOFs;
the profile only measures how much stiffness that leg has left.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import CubicSpline
from threadpoolctl import threadpool_limits

from ident.errors import GeometricallyUnstable
from ident.health.bank import (
    Hypothesis,
    NoiseModel,
    StackedForms,
    SteadyFilter,
    bank_evidence,
    stacked_forms,
    steady_filter,
)
from ident.linalg import FloatArray
from ident.model.isolator import Isolator

GRID = np.round(np.linspace(0.0, 1.0, 21), 4)
"""Stiffness fractions of the profile (0 = broken leg, 1 = intact)."""
LR_HALF_WIDTH = 1.92
"""χ²₁(0.95) / 2: the tempered log-likelihood drop that bounds the 95 % likelihood-ratio interval (nats)."""
MODEL_ERROR = 0.01
"""Residual error of the fraction from the model itself (the hold near the band's top, the base gyro's noise),
as measured on flights with a real airframe's vibration (docs/health.md § Severity): −0.007 … −0.009 median
at 200 / 100 Hz on ``sample_px4_events.ulg``, at most 0.007 on ``sample.ulg``.  Added in quadrature to each
side of the likelihood-ratio interval."""
MAX_WINDOW_S = 300.0
"""The profile uses at most this much of the flight before the time it describes (s): a slow change is
followed rather than averaged over the whole flight."""


@dataclass(frozen=True)
class Severity:
    """Estimated stiffness fraction of one leg.

    Attributes
    ----------
    leg : int
    fraction : float
        Estimated stiffness fraction (0 broken … 1 intact).
    interval : (2,) tuple of float
        95 % likelihood-ratio interval (lo, hi) widened by the model error (:func:`with_model_error`),
        within [0, 1].
    onset_s : float
        Start of the evidence used (the change point, s on the input's time base).
    evidence_blocks : int
        Blocks that carried evidence (not gated) in the profile.
    """

    leg: int
    fraction: float
    interval: tuple[float, float]
    onset_s: float
    evidence_blocks: int


def profile_estimate(profile: FloatArray, grid: FloatArray = GRID) -> tuple[float, float, float]:
    """Maximum and 95 % likelihood-ratio interval of a tempered log-likelihood profile over ``grid``.

    The profile is interpolated between grid points by a cubic spline (scipy ``CubicSpline``, exact for a
    quadratic profile) evaluated every 0.001; the interval is the stretch around the maximum where it stays
    within :data:`LR_HALF_WIDTH` of it.

    Parameters
    ----------
    profile : (g,) array
        Tempered log-likelihood at each grid fraction (NaN: no model there).
    grid : (g,) array
        Increasing fractions.

    Returns
    -------
    (fraction, lo, hi)
    """
    ok = np.isfinite(profile)
    g, p = np.asarray(grid, float)[ok], np.asarray(profile, float)[ok]
    if g.size < 3:
        i = int(np.argmax(p))
        return float(g[i]), float(g[0]), float(g[-1])
    fine = np.linspace(g[0], g[-1], int(round((g[-1] - g[0]) / 0.001)) + 1)
    val = CubicSpline(g, p)(fine)
    i = int(np.argmax(val))
    inside = val >= val[i] - LR_HALF_WIDTH
    lo = i
    while lo > 0 and inside[lo - 1]:
        lo -= 1
    hi = i
    while hi < fine.size - 1 and inside[hi + 1]:
        hi += 1
    return float(fine[i]), float(fine[lo]), float(fine[hi])


def with_model_error(fraction: float, lo: float, hi: float, model_error: float = MODEL_ERROR,
                     ) -> tuple[float, float]:
    """The interval (lo, hi) around ``fraction`` with ``model_error`` added in quadrature to each side,
    clipped to [0, 1]."""
    lo2 = fraction - float(np.hypot(fraction - lo, model_error))
    hi2 = fraction + float(np.hypot(hi - fraction, model_error))
    return max(lo2, 0.0), min(hi2, 1.0)


def change_point(ratio: FloatArray) -> int:
    """Index of the first block after the maximum-likelihood step change of a per-block log-likelihood
    ratio (named hypothesis against intact): one past the argmin of its cumulative sum (0 if at the start)."""
    if ratio.size == 0:
        return 0
    c = np.concatenate([[0.0], np.cumsum(ratio)])
    return int(np.argmin(c[:-1]))  # the last block is always counted


class SeverityGrid:
    """The profile's filters for each leg, built when a leg is first named (cached per leg).

    Parameters
    ----------
    isolator
        The intact isolator.
    formulation, dt, noise
        As the hypothesis bank's.
    intact : SteadyFilter
        The bank's intact filter (k = 1).
    broken : dict of int to SteadyFilter
        The bank's broken-leg filters (k = 0), where the bank has them.
    """

    def __init__(self, isolator: Isolator, formulation: str, dt: float, noise: NoiseModel, intact: SteadyFilter,
                 broken: dict[int, SteadyFilter]) -> None:
        self.isolator = isolator
        self.formulation = formulation
        self.dt = dt
        self.noise = noise
        self.intact = intact
        self.broken = broken
        self._legs: dict[int, list[SteadyFilter | None]] = {}
        self._stacked: dict[int, StackedForms] = {}

    def filters(self, leg: int) -> list[SteadyFilter | None]:
        """One filter per :data:`GRID` fraction for ``leg`` (None where the model is geometrically unstable)."""
        hit = self._legs.get(leg)
        if hit is not None:
            return hit
        out: list[SteadyFilter | None] = []
        for k in GRID:
            if k >= 1.0:
                out.append(self.intact)
            elif k <= 0.0:
                out.append(self.broken.get(leg))
            else:
                try:
                    out.append(steady_filter(self.isolator, Hypothesis("leg_degraded", leg, float(k)), self.formulation,
                                             self.dt, self.noise))
                except GeometricallyUnstable:
                    out.append(None)
        self._legs[leg] = out
        return out

    def sample_loglik(self, leg: int, u: FloatArray, y: FloatArray, dof: float | None) -> FloatArray:
        """(n, g) log-likelihood of every sample under each grid model of ``leg`` (NaN where none); the grid's
        filters run as one stacked bank (:func:`ident.health.bank.bank_evidence`)."""
        fl = self.filters(leg)
        out = np.full((u.shape[0], len(fl)), np.nan)
        kept = [j for j, f in enumerate(fl) if f is not None]
        filters = [f for f in fl if f is not None]
        if not filters:
            return out
        stacked = self._stacked.get(leg)
        if stacked is None:
            stacked = self._stacked[leg] = stacked_forms(filters)
        with threadpool_limits(limits=1, user_api="blas"):
            out[:, kept] = bank_evidence(filters, u, y, dof, separation=False, stacked=stacked)[0]
        return out


def block_profile(sample_ll: FloatArray, mask: NDArray[np.bool_], per_block: int) -> FloatArray:
    """(b, g) sums of the counted samples' grid log-likelihoods over whole blocks."""
    b = sample_ll.shape[0] // per_block
    ll = np.where(mask[:b * per_block, None], sample_ll[:b * per_block], 0.0)
    return ll.reshape(b, per_block, -1).sum(axis=1)
