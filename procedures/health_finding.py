"""The finding a health report leads with: state, leg, severity with its interval, onset — in one sentence.

A replay's JSON summary (``docs/contracts.md``, ``health replay --json``) says the final state and its
events.  When its ``final`` (or the onset event) carries ``"stiffness_fraction"`` and
``"stiffness_interval"`` the severity is the diagnosis's own.  Otherwise it is read from the in-flight
stiffness track (:class:`ident.health.tracks.FrequencyTracks`): the median of the named leg's per-window
estimates over the last :data:`TRACK_WINDOWS` windows lying wholly after the onset, and as interval the range
(smallest to largest) of those estimates — the spread of the window estimates, not a confidence interval of
the median; the finding says which of the two it is.  The hypothesis bank's own fraction (e.g. the 50 %
"degraded" hypothesis) is never given as a severity: it is a hypothesis, not an estimate.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from ident.health.tracks import FrequencyTracks

TRACK_WINDOWS = 5
"""Windows of the stiffness track a track-based severity is taken over (the last ones after the onset)."""

_STATE_WORD = {"intact": "intact", "leg_broken": "broken", "leg_degraded": "degraded", "leg_degrading": "degrading",
               "unknown": "unknown"}
_RANK = {"leg_broken": 0, "leg_degraded": 1, "leg_degrading": 2, "unknown": 4, "intact": 5}
"""Order of the fleet page, worst first (other leg-naming states between degrading and unknown)."""


def fraction_text(v: float | None) -> str:
    """A stiffness fraction with two decimals (a true minus sign when an estimate comes out below 0); "—" for
    None or NaN."""
    if v is None or not math.isfinite(v):
        return "—"
    return f"{v:.2f}".replace("-", "\u2212")


def interval_text(lo: float | None, hi: float | None) -> str:
    """``0.52–0.68``, or ``−0.03 to −0.01`` when an end is negative; "—" when an end is missing."""
    if lo is None or hi is None:
        return "—"
    sep = "\u2013" if lo >= 0 and hi >= 0 else " to "
    return f"{fraction_text(lo)}{sep}{fraction_text(hi)}"


def state_rank(state: str) -> int:
    """Place of a final state on the fleet page, worst first (0 broken … 5 intact)."""
    return _RANK.get(state, 3)


def state_word(state: str) -> str:
    """Plain word of a state: ``leg_broken`` → ``broken``, ``leg_degraded`` → ``degraded`` …"""
    return _STATE_WORD.get(state, state.removeprefix("leg_").replace("_", " "))


@dataclass(frozen=True)
class Severity:
    """How stiff the named leg still is.

    Attributes
    ----------
    fraction : float
        Stiffness as a fraction of nominal (0 broken, 1 intact).
    interval : (float, float) or None
        Low and high end (fractions of nominal); None when the source gave none.
    source : {"diagnosis", "track"}
        The replay's ``stiffness_fraction`` / ``stiffness_interval``, or the stiffness track.
    basis : str
        One plain sentence saying where the figures come from.
    """

    fraction: float
    interval: tuple[float, float] | None
    source: str
    basis: str

    def text(self) -> str:
        """``0.60 of nominal (0.52–0.68)``."""
        iv = f" ({interval_text(*self.interval)})" if self.interval is not None else " (no interval)"
        return f"{fraction_text(self.fraction)} of nominal{iv}"


@dataclass(frozen=True)
class LegTrack:
    """One leg's stiffness on the track at the end of the flight (see :func:`track_at_end`).

    Attributes
    ----------
    leg : int
        Leg number (from 1).
    median, low, high : float
        Median, smallest and largest window estimate (fractions of nominal).
    windows : int
        Window estimates used.
    t_first_s, t_last_s : float
        Centres of the first and last window used (s since the log's first message).
    smoothed_end : float
        The Kalman-smoothed track at the last window (NaN when not defined).
    """

    leg: int
    median: float
    low: float
    high: float
    windows: int
    t_first_s: float
    t_last_s: float
    smoothed_end: float


def track_at_end(tracks: FrequencyTracks, after_s: float | None, window_s: float,
                 last: int = TRACK_WINDOWS) -> list[LegTrack]:
    """Every leg's stiffness over the last ``last`` identified windows lying wholly after ``after_s``.

    A window centred at t covers t − window_s/2 … t + window_s/2; it is used when it starts at or after
    ``after_s`` (None: every window) and that leg's estimate is finite.  When no window starts after
    ``after_s``, the windows centred after it are used instead (they overlap the onset).

    Parameters
    ----------
    tracks
        The flight's tracks (``leg_fraction`` is (windows, legs)).
    after_s
        Onset of the state being measured (s since the log's first message), or None.
    window_s
        Length of the track windows (s).
    last
        At most this many windows per leg, the latest.

    Returns
    -------
    list of LegTrack
        One per leg that has at least one usable window, in leg order.
    """
    out = []
    starts = tracks.time_s - window_s / 2
    for i in range(tracks.leg_fraction.shape[1]):
        col = tracks.leg_fraction[:, i]
        finite = np.isfinite(col)
        idx = np.flatnonzero(finite if after_s is None else finite & (starts >= after_s - 1e-9))
        if idx.size == 0 and after_s is not None:
            idx = np.flatnonzero(finite & (tracks.time_s >= after_s))
        if idx.size == 0:
            continue
        idx = idx[-last:]
        vals = col[idx]
        smooth = tracks.leg_fraction_smoothed[:, i]
        good = np.flatnonzero(np.isfinite(smooth))
        out.append(LegTrack(leg=i + 1, median=float(np.median(vals)), low=float(vals.min()), high=float(vals.max()),
                            windows=int(idx.size), t_first_s=float(tracks.time_s[idx[0]]),
                            t_last_s=float(tracks.time_s[idx[-1]]),
                            smoothed_end=float(smooth[good[-1]]) if good.size else math.nan))
    return out


@dataclass(frozen=True)
class Finding:
    """What a flight's report says first.

    Attributes
    ----------
    state : str
        Final state (``intact``, ``leg_broken``, ``leg_degraded``, ``unknown``, …).
    leg : int or None
    probability : float or None
        Posterior probability of the final state after the last block.
    onset_s : float or None
        Time of the event that began the final state (s since the log's first message).
    first_named_s : float or None
        Earlier time at which an event first named this leg (e.g. "degrading" before "degraded"), else None.
    severity : Severity or None
        None when intact or unknown, or when nothing estimates it.
    headline : str
        The finding in one sentence, e.g. ``Leg 7 degraded: stiffness 0.60 of nominal (0.52–0.68), from t = 8.30 s``.
    detail : str
        Probability and where the severity comes from.
    """

    state: str
    leg: int | None
    probability: float | None
    onset_s: float | None
    first_named_s: float | None
    severity: Severity | None
    headline: str
    detail: str

    @property
    def rank(self) -> tuple[int, float]:
        """Sort key, worst first: broken, degraded, degrading, other leg states, unknown, intact; then the
        lower stiffness first."""
        sev = self.severity.fraction if self.severity is not None else math.inf
        return state_rank(self.state), sev

    def to_json(self) -> dict[str, Any]:
        """``{"state", "leg", "probability", "onset_s", "first_named_s", "stiffness_fraction",
        "stiffness_interval", "severity_source", "severity_basis", "headline", "detail"}``."""
        s = self.severity
        return {"state": self.state, "leg": self.leg, "probability": self.probability, "onset_s": self.onset_s,
                "first_named_s": self.first_named_s,
                "stiffness_fraction": None if s is None else round(s.fraction, 4),
                "stiffness_interval": None if s is None or s.interval is None else [round(v, 4) for v in s.interval],
                "severity_source": None if s is None else s.source, "severity_basis": None if s is None else s.basis,
                "headline": self.headline, "detail": self.detail}

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> Finding:
        """The inverse of :meth:`to_json`."""
        sev = None
        if d.get("stiffness_fraction") is not None:
            iv = d.get("stiffness_interval")
            sev = Severity(float(d["stiffness_fraction"]), None if iv is None else (float(iv[0]), float(iv[1])),
                           str(d["severity_source"]), str(d["severity_basis"]))
        return cls(state=str(d["state"]), leg=d.get("leg"), probability=d.get("probability"),
                   onset_s=d.get("onset_s"), first_named_s=d.get("first_named_s"), severity=sev,
                   headline=str(d["headline"]), detail=str(d["detail"]))


def _onset(events: Sequence[Mapping[str, Any]], state: str, leg: int | None) -> tuple[int | None, int | None]:
    """Indices of the event that began the final run of (state, leg) and of the first event of the trailing
    run naming ``leg`` with any fault state."""
    i = len(events)
    while i > 0 and events[i - 1].get("state") == state and events[i - 1].get("leg") == leg:
        i -= 1
    onset = i if i < len(events) else None
    j = i
    while j > 0 and events[j - 1].get("leg") == leg and events[j - 1].get("state") not in ("intact", "unknown"):
        j -= 1
    return onset, (j if onset is not None and j < onset else None)


def _finite(v: Any) -> float | None:
    return float(v) if isinstance(v, int | float) and math.isfinite(float(v)) else None


def reported_stiffness(d: Mapping[str, Any]) -> tuple[float | None, tuple[float, float] | None]:
    """(``stiffness_fraction``, ``stiffness_interval``) of a JSON event or ``final`` object, each None when
    absent or not finite numbers."""
    iv = d.get("stiffness_interval")
    interval = None
    if isinstance(iv, list | tuple) and len(iv) == 2:
        lo, hi = _finite(iv[0]), _finite(iv[1])
        if lo is not None and hi is not None:
            interval = (lo, hi)
    return _finite(d.get("stiffness_fraction")), interval


def _reported_severity(d: Mapping[str, Any], where: str) -> Severity | None:
    frac, interval = reported_stiffness(d)
    if frac is None:
        return None
    return Severity(frac, interval, "diagnosis", f"stiffness estimated by the diagnosis ({where})")


def finding_of(summary: Mapping[str, Any], tracks: FrequencyTracks | None = None, window_s: float = 4.0) -> Finding:
    """The finding of one replay.

    Parameters
    ----------
    summary
        The replay's JSON summary (``FlightAnalysis.to_json()``: ``final``, ``events``, ``finding``).
    tracks
        Its stiffness tracks, for the severity when the summary carries none.
    window_s
        Length of the track windows (s; ``[tracks] window_s`` of the flight file).
    """
    final = summary.get("final") or {"state": "unknown", "leg": None}
    state, leg = str(final.get("state", "unknown")), final.get("leg")
    prob = final.get("probability")
    events = list(summary.get("events") or [])
    if state == "unknown" or (state != "intact" and leg is None):
        return Finding(state, leg, prob, None, None, None, str(summary.get("finding", "unknown")),
                       "nothing could be decided from this log")
    p_text = f"probability {prob:.3f} at the end of the flight" if prob is not None else "probability not stated"
    if state == "intact":
        detail = p_text
        if tracks is not None:
            legs = track_at_end(tracks, None, window_s)
            if legs:
                low = min(legs, key=lambda t: t.median)
                detail += (f"; on the stiffness track every leg is at "
                           f"{interval_text(low.median, max(t.median for t in legs))} of nominal at the end "
                           f"(lowest: leg {low.leg})")
        head = "Isolator intact" + (" at the end of the flight" if events else "")
        return Finding(state, None, prob, None, None, None, head, detail)
    i_on, i_first = _onset(events, state, leg)
    onset = None if i_on is None else float(events[i_on]["t_s"])
    first = None if i_first is None else float(events[i_first]["t_s"])
    sev = _reported_severity(final, "at the end of the flight")
    if sev is None and i_on is not None:
        sev = _reported_severity(events[i_on], f"at t = {onset:.2f} s")
    if sev is None and tracks is not None:
        row = next((t for t in track_at_end(tracks, onset, window_s) if t.leg == leg), None)
        if row is not None:
            sev = Severity(row.median, (row.low, row.high), "track",
                           f"from the stiffness track: median of the last {row.windows} window estimate"
                           f"{'s' if row.windows != 1 else ''} ({row.t_first_s:.1f}–{row.t_last_s:.1f} s), "
                           "interval = their range; the diagnosis gave no stiffness estimate")
    when = f", from t = {onset:.2f} s" if onset is not None else ""
    word = state_word(state)
    if sev is not None:
        head = f"Leg {leg} {word}: stiffness {sev.text()}{when}"
        detail = f"{p_text}; {sev.basis}"
    else:
        head = f"Leg {leg} {word}{when}"
        detail = f"{p_text}; no stiffness estimate (the diagnosis gave none and no stiffness track covers it)"
    if first is not None and i_first is not None:
        detail += f"; leg {leg} first named at t = {first:.2f} s ({state_word(str(events[i_first]['state']))})"
    return Finding(state, leg, prob, onset, first, sev, head, detail)
