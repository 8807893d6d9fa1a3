"""The data-quality verdict of a telemetry analysis: enough good data to decide, or "unknown" and why.

Every ``health replay`` / ``fleet`` / ``live`` analysis carries one :class:`DataQuality`.  Below any of the
thresholds here the diagnosis is not run (replay) or not believed (live): the finding is
``"unknown: insufficient data (<reasons>)"``, the final state ``"unknown"`` and the exit code 3, never
"intact" or a leg verdict.  The thresholds are documented in ``docs/health.md``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from drivers.mavlink import TelemetryLog
from drivers.onboard import OnboardCounts

MAX_CRC_FAILURE_FRACTION = 0.10
"""CRC failures over frames found: above this the link (or file) is too damaged to trust what passed."""
MAX_SAMPLE_LOSS_FRACTION = 0.10
"""Samples missing per stream, against the expected rate (or the stream's own gaps when no rate is stated)."""
MAX_RATE_DRIFT_FRACTION = 0.02
"""Relative difference between a stream's estimated rate and the flight file's ``[telemetry] rate_hz``."""
INSUFFICIENT = "unknown: insufficient data"


@dataclass(frozen=True)
class StreamQuality:
    """Quality figures of one IMU stream.

    Attributes
    ----------
    samples : int
        Samples kept (after duplicates and non-finite values were dropped).
    span_s : float
        Time from the first to the last sample (s).
    rate_hz : float
        Estimated rate (median step), NaN with fewer than two samples.
    expected_samples : int
        Samples the span should hold: at the expected rate, or samples plus those lost in gaps.
    loss_fraction : float
        ``1 − samples / expected_samples`` (0 when nothing was expected).
    rate_drift_fraction : float or None
        ``|rate_hz / expected − 1|``; None when no expected rate applies.
    """

    samples: int
    span_s: float
    rate_hz: float
    expected_samples: int
    loss_fraction: float
    rate_drift_fraction: float | None

    def to_json(self) -> dict[str, Any]:
        """Plain dict (non-finite numbers as null)."""
        return {"samples": self.samples, "span_s": round(self.span_s, 6),
                "rate_hz": round(self.rate_hz, 3) if np.isfinite(self.rate_hz) else None,
                "expected_samples": self.expected_samples, "loss_fraction": round(self.loss_fraction, 6),
                "rate_drift_fraction": None if self.rate_drift_fraction is None
                else round(self.rate_drift_fraction, 6)}


@dataclass(frozen=True)
class DataQuality:
    """Whether an analysis had enough good data, with the figures and the reasons when it had not.

    Attributes
    ----------
    sufficient : bool
    reasons : tuple of str
        Plain phrases, one per failed check (empty when sufficient).
    frames, crc_failures : int
    crc_failure_fraction : float
    expected_rate_hz : float or None
    streams : dict of role → StreamQuality
    signing_rejected : int or None
        Frames of the system rejected by the signing check (unsigned, badly signed, replayed); None without a key.
    """

    sufficient: bool
    reasons: tuple[str, ...]
    frames: int
    crc_failures: int
    crc_failure_fraction: float
    expected_rate_hz: float | None
    streams: dict[str, StreamQuality] = field(default_factory=dict)
    signing_rejected: int | None = None

    @property
    def finding(self) -> str:
        """``"unknown: insufficient data (…)"`` (only meaningful when not sufficient)."""
        return f"{INSUFFICIENT} ({'; '.join(self.reasons)})"

    def to_json(self) -> dict[str, Any]:
        """The ``data_quality`` object of the JSON outputs (``docs/contracts.md``)."""
        return {"verdict": "sufficient" if self.sufficient else "insufficient", "reasons": list(self.reasons),
                "frames": self.frames, "crc_failures": self.crc_failures,
                "crc_failure_fraction": round(self.crc_failure_fraction, 6),
                "expected_rate_hz": self.expected_rate_hz,
                "streams": {r: s.to_json() for r, s in self.streams.items()},
                "signing_rejected": self.signing_rejected,
                "thresholds": {"max_crc_failure_fraction": MAX_CRC_FAILURE_FRACTION,
                               "max_sample_loss_fraction": MAX_SAMPLE_LOSS_FRACTION,
                               "max_rate_drift_fraction": MAX_RATE_DRIFT_FRACTION}}


@dataclass(frozen=True)
class StreamFigures:
    """Raw figures of one stream, as a replay or a live session has them (see :class:`StreamQuality`)."""

    samples: int
    span_s: float
    rate_hz: float
    lost_in_gaps: int


def stream_quality(fig: StreamFigures, expected_rate_hz: float | None) -> StreamQuality:
    """Loss and rate drift of one stream against ``expected_rate_hz`` (None: against its own gaps)."""
    if expected_rate_hz:
        expected = int(round(fig.span_s * expected_rate_hz)) + 1 if fig.samples else 0
        drift = abs(fig.rate_hz / expected_rate_hz - 1) if np.isfinite(fig.rate_hz) else None
    else:
        expected = fig.samples + fig.lost_in_gaps
        drift = None
    loss = max(0.0, 1.0 - fig.samples / expected) if expected else 0.0
    return StreamQuality(samples=fig.samples, span_s=fig.span_s, rate_hz=fig.rate_hz, expected_samples=expected,
                         loss_fraction=loss, rate_drift_fraction=drift)


def assess(frames: int, crc_failures: int, streams: Mapping[str, StreamFigures], expected_rate_hz: float | None,
           signing: Mapping[str, int] | None = None, missing: tuple[str, ...] = ()) -> DataQuality:
    """The data-quality verdict from counts and per-stream figures.

    Parameters
    ----------
    frames, crc_failures
        Frames found and frames whose CRC failed.
    streams
        Figures of the streams the analysis uses, by role.
    expected_rate_hz
        The rate the streams should have (Hz); None skips the drift check and measures loss by gaps.
    signing
        Signing counts (``accepted``, ``unsigned``, ``bad_signature``, ``replayed``) when a key is configured.
    missing
        Roles without a single sample.
    """
    reasons: list[str] = []
    if missing:
        reasons.append(f"no {'/'.join(missing)} IMU samples")
    crc_frac = crc_failures / frames if frames else 0.0
    if crc_frac > MAX_CRC_FAILURE_FRACTION:
        reasons.append(f"{crc_failures} CRC failures in {frames} frames ({crc_frac:.1%} > "
                       f"{MAX_CRC_FAILURE_FRACTION:.0%})")
    rejected = None
    if signing is not None:
        rejected = sum(int(signing.get(k, 0)) for k in ("unsigned", "bad_signature", "replayed"))
        if int(signing.get("accepted", 0)) == 0:
            reasons.append(f"no correctly signed frame ({rejected} rejected)")
    qs = {role: stream_quality(fig, expected_rate_hz) for role, fig in streams.items()}
    for role, q in qs.items():
        if q.loss_fraction > MAX_SAMPLE_LOSS_FRACTION:
            reasons.append(f"{q.loss_fraction:.0%} of {role} IMU samples lost (> {MAX_SAMPLE_LOSS_FRACTION:.0%})")
        if q.rate_drift_fraction is not None and q.rate_drift_fraction > MAX_RATE_DRIFT_FRACTION:
            reasons.append(f"{role} IMU rate estimated at {q.rate_hz:.4g} Hz instead of {expected_rate_hz:g}")
    return DataQuality(sufficient=not reasons, reasons=tuple(reasons), frames=frames, crc_failures=crc_failures,
                       crc_failure_fraction=crc_frac, expected_rate_hz=expected_rate_hz, streams=qs,
                       signing_rejected=rejected)


def log_quality(log: TelemetryLog, roles: tuple[str, ...], expected_rate_hz: float | None) -> DataQuality:
    """The verdict of a read log (tlog, ULog or DataFlash).

    The flight file's expected rate is the telemetry's: onboard logs (:class:`drivers.onboard.OnboardCounts`)
    carry their own, higher rates, so for them loss is measured by each stream's gaps and drift is not checked.
    """
    rate = None if isinstance(log.counts, OnboardCounts) else expected_rate_hz
    figs = {}
    for role in roles:
        s = log.streams.get(role)
        if s is None or len(s) == 0:
            continue
        figs[role] = StreamFigures(samples=len(s), span_s=float(s.time_s[-1] - s.time_s[0]), rate_hz=s.rate_hz,
                                   lost_in_gaps=s.lost)
    c = log.counts
    return assess(c.frames, c.crc_failures, figs, rate, c.signing, log.missing(roles))
