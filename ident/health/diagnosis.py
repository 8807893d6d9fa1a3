"""Diagnosis of one flight: hypothesis probabilities over time and the state changes they imply."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from threadpoolctl import threadpool_limits

from ident.errors import GeometricallyUnstable, InputError
from ident.health.bank import (
    Hypothesis,
    NoiseModel,
    StackedForms,
    SteadyFilter,
    bank_block_evidence,
    bank_evidence,
    hypothesis_set,
    stacked_forms,
    steady_filter,
)
from ident.health.motion import EDGE_SAMPLES, MotionChannels
from ident.health.posterior import SwitchingPrior, forward
from ident.health.severity import (
    MAX_WINDOW_S,
    Severity,
    SeverityGrid,
    block_profile,
    change_point,
    profile_estimate,
    with_model_error,
)
from ident.linalg import FloatArray
from ident.model.isolator import Isolator


def default_noise() -> NoiseModel:
    """Noise of the default IMUs after the band-pass (150 µg/√Hz, 0.005 °/s/√Hz, ±32 g / ±2000 °/s LSBs),
    inflated to cover interpolation, anti-alias residue and discretisation error."""
    return NoiseModel(input_sigma=np.array([0.03, 0.03, 0.03, 0.15, 0.15, 0.15]),
                      output_sigma=np.array([0.03, 0.03, 0.03, 0.0015, 0.0015, 0.0015]))


CHUNK_S = 1800  # a long flight's evidence is computed in pieces of this length (s)
CHUNK_LEAD_S = 10.0  # each piece's filters start this much earlier (s)


@dataclass(frozen=True)
class HealthConfig:
    """Settings of the diagnosis.

    Attributes
    ----------
    formulation : str
        Model formulation of every hypothesis ("rigid-body" default).
    degraded_fraction : float or None
        Stiffness fraction of the degraded-leg hypotheses, state ``leg_degraded`` (None: none).
    degrading_fraction : float or None
        Stiffness fraction of the degrading-leg hypotheses, state ``leg_degrading`` (None: none); above
        ``degraded_fraction``.
    block_s : float
        Length of the evidence blocks (s); probabilities are reported once per block.
    band_hz : (2,) tuple
        Pre-filter band (Hz).
    noise : NoiseModel
    prior : SwitchingPrior
    settle_s : float
        Evidence ignored after the start of the data (s), while the filters settle.
    gap_settle_s : float
        Evidence ignored after a bridged gap (s).
    robust_dof : float or None
        Degrees of freedom of the Student-t innovation likelihood (None: Gaussian).  Heavy tails keep the
        transient that a lost sample leaves in every filter from deciding between hypotheses.
    min_separation : float
        Excitation gate: a block's evidence for a fault hypothesis counts only when that hypothesis's
        one-step predictions differ from the intact filter's by at least this much over the block,
        Σ_k ‖L₀⁻¹ (ŷ_j[k] − ŷ₀[k])‖² (squared whitened prediction difference, S₀ = L₀L₀ᵀ the intact
        filter's innovation covariance; twice the block log-likelihood ratio one would expect if the
        hypothesis were true).  Below it the block carries no evidence for that hypothesis against intact
        (its log-likelihood is set to intact's); a quiet block gated for every hypothesis leaves the
        state as it was.  0: no gate.
    """

    formulation: str = "rigid-body"
    degraded_fraction: float | None = 0.5
    degrading_fraction: float | None = 0.85
    block_s: float = 0.25
    band_hz: tuple[float, float] = (2.0, 40.0)
    noise: NoiseModel = field(default_factory=default_noise)
    prior: SwitchingPrior = field(default_factory=SwitchingPrior)
    settle_s: float = 1.0
    gap_settle_s: float = 0.05
    robust_dof: float | None = 4.0
    min_separation: float = 2.5


@dataclass(frozen=True)
class HealthEvent:
    """A change of the most probable hypothesis.

    Attributes
    ----------
    t_s : float
        End of the block where it changed (s, on the time base of the input).
    state : str
    leg : int or None
    probability : float
        Posterior probability of the new hypothesis then.
    severity : Severity or None
        The named leg's estimated stiffness fraction then (None when intact).
    """

    t_s: float
    state: str
    leg: int | None
    probability: float
    severity: Severity | None = None

    def to_json(self) -> dict[str, object]:
        """``{"t_s", "state", "leg", "probability", "stiffness_fraction", "stiffness_interval"}``."""
        return {"t_s": round(self.t_s, 4), "state": self.state, "leg": self.leg,
                "probability": round(self.probability, 6), **severity_json(self.severity)}


def severity_json(sev: Severity | None) -> dict[str, object]:
    """``{"stiffness_fraction": f | None, "stiffness_interval": [lo, hi] | None}`` (3 decimals)."""
    if sev is None:
        return {"stiffness_fraction": None, "stiffness_interval": None}
    return {"stiffness_fraction": round(sev.fraction, 3),
            "stiffness_interval": [round(sev.interval[0], 3), round(sev.interval[1], 3)]}


@dataclass(frozen=True)
class HealthResult:
    """Hypothesis probabilities over one flight.

    Attributes
    ----------
    hypotheses : tuple of Hypothesis
    block_time_s : (b,) array
        End time of each block.
    posterior : (b, h) array
        Probability of each hypothesis after each block.
    block_loglik : (b, h) array
        Each block's (untempered) log-likelihood under each hypothesis, after the excitation gate.
    events : tuple of HealthEvent
    gated : (b, h) bool array
        Blocks and hypotheses whose evidence the excitation gate removed (column 0, intact, never).
    severity : Severity or None
        The final state's leg and estimated stiffness fraction (None when intact).
    """

    hypotheses: tuple[Hypothesis, ...]
    block_time_s: FloatArray
    posterior: FloatArray
    block_loglik: FloatArray
    events: tuple[HealthEvent, ...]
    gated: NDArray[np.bool_] = field(default_factory=lambda: np.zeros((0, 0), bool))
    severity: Severity | None = None

    @property
    def final(self) -> Hypothesis:
        """Most probable hypothesis after the last block (intact when there was no evidence)."""
        if self.posterior.shape[0] == 0:
            return self.hypotheses[0]
        return self.hypotheses[int(np.argmax(self.posterior[-1]))]

    @property
    def alarms(self) -> int:
        """Events naming a fault."""
        return sum(1 for e in self.events if e.state != "intact")


class HypothesisBank:
    """The steady-state filters of every hypothesis for one isolator, sample interval and noise model.

    Hypotheses that leave the isolator geometrically unstable (a broken leg of a six-leg layout: the
    payload is no longer held, so no linear model describes it) are left out and listed in ``unstable``.
    """

    def __init__(self, isolator: Isolator, config: HealthConfig, dt: float) -> None:
        self.config = config
        self.dt = dt
        kept: list[Hypothesis] = []
        filters: list[SteadyFilter] = []
        unstable: list[Hypothesis] = []
        for h in hypothesis_set(isolator.n_legs, config.degraded_fraction, config.degrading_fraction):
            try:
                filters.append(steady_filter(isolator, h, config.formulation, dt, config.noise))
            except GeometricallyUnstable:
                if h.state == "intact":
                    raise
                unstable.append(h)
                continue
            kept.append(h)
        self.hypotheses: tuple[Hypothesis, ...] = tuple(kept)
        self.filters: tuple[SteadyFilter, ...] = tuple(filters)
        self.unstable: tuple[Hypothesis, ...] = tuple(unstable)
        broken = {h.leg: f for h, f in zip(kept, filters, strict=True) if h.state == "leg_broken" and h.leg}
        self.severity = SeverityGrid(isolator, config.formulation, dt, config.noise, filters[0], broken)
        self._stacked: StackedForms | None = None

    @property
    def stacked(self) -> StackedForms:
        """The filters' stacked modal forms (built on first use)."""
        if self._stacked is None:
            self._stacked = stacked_forms(self.filters)
        return self._stacked

    def sample_loglik(self, motion: MotionChannels) -> FloatArray:
        """(n, h) log-likelihood of every sample under every hypothesis."""
        return self.sample_evidence(motion)[0]

    def sample_evidence(self, motion: MotionChannels) -> tuple[FloatArray, FloatArray]:
        """(n, h) log-likelihood of every sample under every hypothesis, and (n, h) the squared whitened
        difference ‖L₀⁻¹ (ŷ_j − ŷ₀)‖² between each filter's one-step prediction and the intact filter's."""
        # small matrices times long sample arrays: BLAS threads cost more than they gain
        with threadpool_limits(limits=1, user_api="blas"):
            return bank_evidence(self.filters, motion.base_input, motion.payload_output, self.config.robust_dof,
                                 stacked=self.stacked)


def evidence_mask(valid: NDArray[np.bool_], rate_hz: float, settle_s: float,
                  gap_settle_s: float = 0.1) -> NDArray[np.bool_]:
    """Samples whose evidence counts: valid, ``settle_s`` after the start and ``gap_settle_s`` after a gap."""
    n = valid.size
    settle = int(round(settle_s * rate_hz))
    gap_settle = max(int(round(gap_settle_s * rate_hz)), 1)
    bad = ~valid
    bad_idx = np.flatnonzero(bad)
    mask = valid.copy()
    mask[:min(settle, n)] = False
    if bad_idx.size:
        spread = np.zeros(n + 1, dtype=np.int64)
        np.add.at(spread, bad_idx, 1)
        np.add.at(spread, np.minimum(bad_idx + gap_settle, n), -1)
        mask &= np.cumsum(spread[:n]) == 0
    return mask


def block_sums(loglik: FloatArray, mask: NDArray[np.bool_], per_block: int) -> tuple[FloatArray, int]:
    """Sum the counted samples' log-likelihoods over whole blocks; returns (b, h) and b·per_block used."""
    b = loglik.shape[0] // per_block
    used = b * per_block
    ll = np.where(mask[:used, None], loglik[:used], 0.0)
    return ll.reshape(b, per_block, -1).sum(axis=1), used


def gate_evidence(blocks: FloatArray, separation: FloatArray, min_separation: float,
                  ) -> tuple[FloatArray, NDArray[np.bool_]]:
    """The excitation gate (:class:`HealthConfig` ``min_separation``) on block log-likelihoods.

    Parameters
    ----------
    blocks, separation : (b, h) arrays
        Block log-likelihoods and block sums of the squared whitened prediction differences.

    Returns
    -------
    gated_blocks : (b, h) array
        ``blocks`` with every gated hypothesis's value replaced by intact's (column 0).
    gated : (b, h) bool array
    """
    gated = separation < min_separation
    gated[:, 0] = False
    return np.where(gated, blocks[:, :1], blocks), gated


def events_from_posterior(hyps: tuple[Hypothesis, ...], times: FloatArray, posterior: FloatArray,
                          previous: int = 0) -> tuple[HealthEvent, ...]:
    """An event at each block where the most probable hypothesis differs from the block before."""
    return tuple(e for _, e in _indexed_events(hyps, times, posterior, previous))


def _indexed_events(hyps: tuple[Hypothesis, ...], times: FloatArray, posterior: FloatArray,
                    previous: int = 0) -> list[tuple[int, HealthEvent]]:
    if posterior.shape[0] == 0:
        return []
    best = np.argmax(posterior, axis=1)
    prev = np.concatenate([[previous], best[:-1]])
    out = []
    for i in np.flatnonzero(best != prev):
        h = hyps[int(best[i])]
        out.append((int(i), HealthEvent(t_s=float(times[i]), state=h.state, leg=h.leg,
                                        probability=float(posterior[i, best[i]]))))
    return out


MAX_SEVERITY_EVENTS = 50
"""Fault events of one analysis that get a severity estimate (the final state always does)."""


def leg_severity(bank: HypothesisBank, motion: MotionChannels, mask: NDArray[np.bool_], per_block: int,
                 blocks: FloatArray, gated: NDArray[np.bool_], hyp: int, last: int, times: FloatArray,
                 first_sample: int = 0) -> Severity:
    """Stiffness fraction of hypothesis ``hyp``'s leg from the blocks up to ``last`` (:mod:`ident.health.severity`).

    Parameters
    ----------
    motion
        The channels whose samples ``first_sample + b·per_block …`` make block b.
    mask : (n,) bool array
        Samples whose evidence counts.
    blocks, gated : (b, h) arrays
        Gated block log-likelihoods and the gate.
    hyp, last
        Named hypothesis and the last block to use.
    times : (b,) array
        Block end times.
    """
    cfg = bank.config
    leg = bank.hypotheses[hyp].leg
    assert leg is not None
    cap = max(last + 1 - int(round(MAX_WINDOW_S / cfg.block_s)), 0)
    c = cap + change_point(blocks[cap:last + 1, hyp] - blocks[cap:last + 1, 0])
    s0, s1 = first_sample + c * per_block, first_sample + (last + 1) * per_block
    a0 = max(s0 - int(round(max(cfg.settle_s, 1.0) / motion.dt)), 0)  # the grid filters settle first
    u, y = motion.base_input[a0:s1], motion.payload_output[a0:s1]
    ll = bank.severity.sample_loglik(leg, u, y, cfg.robust_dof)[s0 - a0:]
    prof_blocks = block_profile(ll, mask[s0:s1], per_block)
    keep = ~gated[c:last + 1, hyp]
    onset = float(times[c - 1]) if c > 0 else float(motion.time_s[max(s0 - 1, 0)])
    if not keep.any():
        return Severity(leg=leg, fraction=float(bank.hypotheses[hyp].fraction), interval=(0.0, 1.0), onset_s=onset,
                        evidence_blocks=0)
    profile = cfg.prior.tempering * prof_blocks[keep].sum(axis=0)
    est, lo, hi = profile_estimate(profile)
    return Severity(leg=leg, fraction=est, interval=with_model_error(est, lo, hi), onset_s=onset,
                    evidence_blocks=int(keep.sum()))


def diagnose(motion: MotionChannels, isolator: Isolator, config: HealthConfig | None = None,
             bank: HypothesisBank | None = None, threads: int = 1) -> HealthResult:
    """Probabilities of every leg hypothesis over a flight, each fault event's and the final severity.

    Parameters
    ----------
    motion
        Band-passed model input and measurements (:func:`ident.health.motion.motion_channels`).
    isolator
        The intact isolator.
    config
        Diagnosis settings.
    bank
        A prebuilt bank for the same isolator, settings and sample rate (built when omitted).
    threads
        Threads that compute the pieces of a long flight's evidence (:data:`CHUNK_S` each) at the same time;
        the pieces and so the result are the same for any number.
    """
    cfg = config or HealthConfig()
    if motion.time_s.size < 2:
        raise InputError("health: fewer than two aligned samples")
    bank = bank or HypothesisBank(isolator, cfg, motion.dt)
    if abs(bank.dt - motion.dt) > 1e-6 * motion.dt:
        raise InputError(f"health: bank built for {1 / bank.dt:g} Hz, data at {1 / motion.dt:g} Hz")
    rate = 1.0 / motion.dt
    per_block = max(int(round(cfg.block_s * rate)), 1)
    mask = evidence_mask(motion.valid, rate, cfg.settle_s, cfg.gap_settle_s)
    n = motion.time_s.size
    chunk = max(int(CHUNK_S * rate) // per_block, 1) * per_block
    lead = int(round(CHUNK_LEAD_S * rate))
    _ = bank.stacked  # built once, before any thread uses it

    def piece_blocks(s0: int) -> tuple[FloatArray, FloatArray]:
        # long flights in pieces (bounded memory); each piece's filters start CHUNK_LEAD_S early so that
        # they have settled where its evidence begins
        a0 = max(s0 - lead, 0)
        sl = slice(a0, min(s0 + chunk, n))
        return bank_block_evidence(bank.filters, motion.base_input[sl], motion.payload_output[sl], mask[sl],
                                   s0 - a0, per_block, cfg.robust_dof, stacked=bank.stacked)

    starts = range(0, n, chunk)
    # small matrices times long sample arrays: BLAS threads cost more than they gain; the limit is set once
    # here (threadpoolctl is not meant to be entered from several threads at once)
    with threadpool_limits(limits=1, user_api="blas"):
        if threads > 1 and len(starts) > 1:
            from concurrent.futures import ThreadPoolExecutor

            with ThreadPoolExecutor(max_workers=min(threads, len(starts))) as pool:
                done = list(pool.map(piece_blocks, starts))
        else:
            done = [piece_blocks(s0) for s0 in starts]
    parts = [d[0] for d in done]
    seps = [d[1] for d in done]
    raw = np.vstack(parts)
    used = raw.shape[0] * per_block
    blocks, gated = gate_evidence(raw, np.vstack(seps), cfg.min_separation)
    times = motion.time_s[per_block - 1:used:per_block] if used else np.zeros(0)
    post, _ = forward(blocks, cfg.prior)
    events = []
    for k, (i, ev) in enumerate(_indexed_events(bank.hypotheses, times, post)):
        if ev.leg is not None and k < MAX_SEVERITY_EVENTS:
            sev = leg_severity(bank, motion, mask, per_block, blocks, gated, int(np.argmax(post[i])), i, times)
            ev = dataclasses.replace(ev, severity=sev)
        events.append(ev)
    severity = None
    if post.shape[0] and bank.hypotheses[int(np.argmax(post[-1]))].leg is not None:
        severity = leg_severity(bank, motion, mask, per_block, blocks, gated, int(np.argmax(post[-1])),
                                post.shape[0] - 1, times)
    return HealthResult(hypotheses=bank.hypotheses, block_time_s=times, posterior=post, block_loglik=blocks,
                        events=tuple(events), gated=gated, severity=severity)


class HealthMonitor:
    """Streaming diagnosis: evidence accumulates block by block over successive trailing windows.

    Each :meth:`update` gets the band-passed channels of a trailing window of data (which may overlap the
    previous one); its blocks are placed on an absolute grid (``origin_s`` + i · block), and only complete
    blocks later than those already counted, at least ``settle_s`` after the window's start (the filters
    restart from zero on each window) and ending more than :data:`ident.health.motion.EDGE_SAMPLES` samples
    before its end (where the input's FIR filters fall back), add evidence, through the same excitation gate
    as :func:`diagnose`.
    A fault event's severity, and :attr:`severity`, come from the blocks of the current window.

    Parameters
    ----------
    bank
        Hypothesis bank at the data's sample rate.
    origin_s
        Time of the block grid's origin (s).
    """

    def __init__(self, bank: HypothesisBank, origin_s: float = 0.0) -> None:
        self.bank = bank
        self.config = bank.config
        self.origin_s = origin_s
        self.last_block = -1
        self.log_alpha: FloatArray | None = None
        self.best_index = 0
        self.times: list[float] = []
        self.posterior: list[FloatArray] = []
        self._last: tuple[MotionChannels, FloatArray, FloatArray, int, float] | None = None
        self._severity: Severity | None = None

    @property
    def severity(self) -> Severity | None:
        """The most probable hypothesis's leg and stiffness fraction from the last window (None when intact);
        computed when first asked for after an update."""
        if self._last is not None:
            self._severity = self._window_severity(*self._last)
            self._last = None
        return self._severity

    @property
    def best(self) -> Hypothesis | None:
        """Most probable hypothesis so far (None before any evidence)."""
        return self.bank.hypotheses[self.best_index] if self.posterior else None

    def update(self, motion: MotionChannels) -> tuple[HealthEvent, ...]:
        """Add the evidence of the new complete blocks in ``motion``; returns the state changes."""
        cfg = self.config
        t = motion.time_s
        if t.size < 2:
            return ()
        ll, sep = self.bank.sample_evidence(motion)
        mask = evidence_mask(motion.valid, 1.0 / motion.dt, cfg.settle_s, cfg.gap_settle_s)
        idx = np.floor((t - self.origin_s) / cfg.block_s + 1e-9).astype(np.int64)
        first_ok = t[0] + cfg.settle_s
        per_block = max(int(round(cfg.block_s / motion.dt)), 1)
        blocks: list[FloatArray] = []
        seps: list[FloatArray] = []
        ends: list[float] = []
        done = self.last_block
        # the last index may be partial; and the last EDGE_SAMPLES of a window carry the FIR filters' end
        # fallback (ident.health.motion), so a block reaching into them waits for the next window
        end = int(idx[max(t.size - 1 - EDGE_SAMPLES, 0)])
        for b in range(max(self.last_block + 1, int(idx[0])), end):
            sel = idx == b
            if not sel.any():
                continue
            if self.origin_s + b * cfg.block_s < first_ok:
                continue
            count = int(sel.sum())
            if count < per_block // 2:
                continue
            blocks.append(np.where(mask[sel, None], ll[sel], 0.0).sum(axis=0))
            seps.append(np.where(mask[sel, None], sep[sel], 0.0).sum(axis=0))
            ends.append(float(t[sel][-1]))
            done = b
        if not blocks:
            return ()
        gb, _ = gate_evidence(np.array(blocks), np.array(seps), cfg.min_separation)
        post, self.log_alpha = forward(gb, cfg.prior, self.log_alpha)
        self.last_block = done
        found = _indexed_events(self.bank.hypotheses, np.array(ends), post, previous=self.best_index)
        self.best_index = int(np.argmax(post[-1]))
        self.times += ends
        self.posterior += list(post)
        best = self.bank.hypotheses[self.best_index]
        events = []
        for i, ev in found:
            if ev.leg is not None:
                ev = dataclasses.replace(ev, severity=self._window_severity(motion, ll, sep, int(np.argmax(post[i])),
                                                                            ev.t_s))
            events.append(ev)
        self._severity = None
        self._last = None if best.leg is None else (motion, ll, sep, self.best_index, ends[-1])
        return tuple(events)

    def _window_severity(self, motion: MotionChannels, ll: FloatArray, sep: FloatArray, hyp: int,
                         until_s: float) -> Severity:
        """Severity of ``hyp``'s leg from the window's whole blocks (after its settling) up to ``until_s``;
        ``ll``, ``sep`` are the window's :meth:`HypothesisBank.sample_evidence`."""
        cfg = self.config
        per_block = max(int(round(cfg.block_s / motion.dt)), 1)
        start = int(round(cfg.settle_s / motion.dt))
        stop = int(np.searchsorted(motion.time_s, until_s + 1e-9))
        nb = max((stop - start) // per_block, 1)
        start = max(stop - nb * per_block, 0)
        full = evidence_mask(motion.valid, 1.0 / motion.dt, 0.0, cfg.gap_settle_s)
        raw, _ = block_sums(ll[start:stop], full[start:stop], per_block)
        sp, _ = block_sums(sep[start:stop], full[start:stop], per_block)
        gb, gated = gate_evidence(raw, sp, cfg.min_separation)
        times = motion.time_s[start:stop][per_block - 1:raw.shape[0] * per_block:per_block]
        return leg_severity(self.bank, motion, full, per_block, gb, gated, hyp, raw.shape[0] - 1, times,
                            first_sample=start)
