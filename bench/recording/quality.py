"""The data-quality verdict of a recording: what was lost, and whether what is left can be analysed.

Thresholds (docs/recording.md): a recording is ``insufficient`` when no sensor has samples, a described
sensor has none, damaged stretches cover more than :data:`MAX_LOST_TIME_FRACTION` of its time span (or a
damaged stretch's time range is unknown), or a sensor lost more than :data:`MAX_LOST_SAMPLE_FRACTION` of
its samples; it is ``degraded`` when anything at all was lost (damage, truncation, lost samples) and
``good`` otherwise.  Analyses refuse an ``insufficient`` recording (:class:`bench.errors.InsufficientData`,
exit code 3) and carry a ``degraded`` one's reasons along.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from bench.recording.mcap_salvage import Damage

#: Largest share of a recording's time span lost in damaged chunks that still allows an analysis.
MAX_LOST_TIME_FRACTION = 0.10
#: Largest share of one sensor's samples lost (decoder-counted) that still allows an analysis.
MAX_LOST_SAMPLE_FRACTION = 0.10


@dataclass(frozen=True)
class DataQuality:
    """What a recording lost and the verdict on it.

    Attributes
    ----------
    verdict : {"good", "degraded", "insufficient"}
    reasons : tuple of str
        One short phrase per loss (empty when good).
    truncated : bool
        The file was cut short (no footer).
    lost_bytes : int
        Bytes of the incomplete tail.
    corrupt_chunks : int
        Damaged chunks skipped.
    damage : tuple of Damage
        Every damaged stretch, with the time range it lost.
    lost_time_s : float
        Time (s) covered by the damaged stretches, inside the recording's span.
    span_s : float
        Recording time span (s).
    lost_samples : dict of str to int
        Decoder-counted lost samples per sensor.
    samples : dict of str to int
        Samples read per sensor.
    """

    verdict: str
    reasons: tuple[str, ...]
    truncated: bool
    lost_bytes: int
    corrupt_chunks: int
    damage: tuple[Damage, ...]
    lost_time_s: float
    span_s: float
    lost_samples: dict[str, int]
    samples: dict[str, int]

    @property
    def sufficient(self) -> bool:
        """Whether an analysis may use the recording."""
        return self.verdict != "insufficient"

    @property
    def lost_ranges_s(self) -> list[tuple[float, float]]:
        """Lost (start, end) time ranges (s), NaN when unknown."""
        return [(d.start_s, d.end_s) for d in self.damage]

    def why(self) -> str:
        """The reasons on one line ("" when good)."""
        return "; ".join(self.reasons)

    def to_json(self) -> dict[str, Any]:
        """Plain JSON-able form (unknown times as None)."""
        def fin(x: float) -> float | None:
            return x if math.isfinite(x) else None

        return {"verdict": self.verdict, "reasons": list(self.reasons), "truncated": self.truncated,
                "incomplete_bytes": self.lost_bytes, "corrupt_chunks": self.corrupt_chunks,
                "lost_time_s": self.lost_time_s, "span_s": self.span_s,
                "lost_ranges": [{"offset": d.offset, "bytes": d.length, "what": d.what, "reason": d.reason,
                                 "start_s": fin(d.start_s), "end_s": fin(d.end_s), "range_from": d.range_from}
                                for d in self.damage],
                "lost_samples": dict(self.lost_samples), "samples": dict(self.samples)}


def assess(damage: tuple[Damage, ...], truncated: bool, lost_bytes: int, start_s: float, end_s: float,
           samples: dict[str, int], lost_samples: dict[str, int], summary_damaged: bool = False,
           session: dict[str, str] | None = None) -> DataQuality:
    """The verdict from what the reader found (see the module docstring for the thresholds).

    Parameters
    ----------
    damage : tuple of Damage
    truncated : bool
    lost_bytes : int
    start_s, end_s : float
        First and last message time of the intact data (s; NaN without messages).
    samples, lost_samples : dict of str to int
        Per sensor: samples read, samples the decoder found missing.
    summary_damaged : bool
        The summary section or footer is damaged (no data lost: the linear scan read them).
    session : dict of str to str, optional
        The recording's ``isobench.session`` metadata: a run refused by the safety supervisor, or one whose
        recorder judged its samples insufficient, is insufficient; an aborted run is degraded.
    """
    reasons: list[str] = []
    bad: list[str] = []
    finite_span = math.isfinite(start_s) and math.isfinite(end_s)
    lo = min([start_s] + [d.start_s for d in damage if math.isfinite(d.start_s)]) if finite_span else math.nan
    hi = max([end_s] + [d.end_s for d in damage if math.isfinite(d.end_s)]) if finite_span else math.nan
    span = hi - lo if finite_span else 0.0
    lost = _union_s([(d.start_s, min(d.end_s, hi)) for d in damage
                     if math.isfinite(d.start_s) and not math.isnan(d.end_s)])
    chunks = sum(1 for d in damage if d.what == "chunk")
    if damage:
        reasons.append(f"{len(damage)} damaged stretch(es) skipped ({chunks} chunk(s)), {lost:.3g} s lost")
        if any(not math.isfinite(d.start_s) for d in damage):
            bad.append("a damaged stretch's time range is unknown")
        elif span > 0 and lost > MAX_LOST_TIME_FRACTION * span:
            bad.append(f"{lost / span:.0%} of the {span:.3g} s span lost in damaged chunks "
                       f"(limit {MAX_LOST_TIME_FRACTION:.0%})")
    sess = session or {}
    why = sess.get("reason", "")
    if sess.get("refused") == "true":
        bad.append(f"the run was refused ({why})")
    elif sess.get("aborted") == "true":
        reasons.append(f"the run was aborted ({why})")
    if sess.get("insufficient"):
        bad.append(f"the recorder found its samples insufficient ({sess['insufficient']})")
    if summary_damaged:
        reasons.append("summary or footer damaged (data read by a linear scan)")
    if truncated:
        reasons.append(f"file cut short ({lost_bytes} bytes incomplete)")
    if not samples or not any(samples.values()):
        bad.append("no sensor samples")
    else:
        empty = [s for s, n in samples.items() if n == 0]
        if empty:
            bad.append(f"no samples from {', '.join(empty)}")
    for s, n_lost in lost_samples.items():
        if n_lost:
            total = n_lost + samples.get(s, 0)
            reasons.append(f"{s}: {n_lost} samples lost")
            if n_lost > MAX_LOST_SAMPLE_FRACTION * total:
                bad.append(f"{s} lost {n_lost / total:.0%} of its samples (limit {MAX_LOST_SAMPLE_FRACTION:.0%})")
    verdict = "insufficient" if bad else "degraded" if reasons else "good"
    return DataQuality(verdict=verdict, reasons=tuple(bad + reasons), truncated=truncated, lost_bytes=lost_bytes,
                       corrupt_chunks=chunks, damage=damage, lost_time_s=lost, span_s=span,
                       lost_samples=dict(lost_samples), samples=dict(samples))


def _union_s(ranges: list[tuple[float, float]]) -> float:
    """Total length (s) of the union of (start, end) ranges."""
    total, cur_a, cur_b = 0.0, math.nan, math.nan
    for a, b in sorted(r for r in ranges if r[1] > r[0]):
        if math.isnan(cur_a) or a > cur_b:
            if not math.isnan(cur_a):
                total += cur_b - cur_a
            cur_a, cur_b = a, b
        else:
            cur_b = max(cur_b, b)
    return total + (cur_b - cur_a if not math.isnan(cur_a) else 0.0)
