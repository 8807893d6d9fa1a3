"""The data-quality verdict of an FRF: how many lines carry a measurement, and which band was excited.

Thresholds (docs/identification.md, "FRF data quality"):

* kept lines — a line is kept when every input column holds at least one element that is not masked
  (random excitation: coherence γ² at or above the threshold, default
  :data:`~ident.identification.frf.welch.DEFAULT_COHERENCE_THRESHOLD`; sine: a block the recording did
  not lose).  Fewer than :data:`MIN_KEPT_FRACTION` of the lines in the analysis band kept:
  ``insufficient``.
* excited band — sine: the band the drive covered (recorded frequency trace) inside the commanded one;
  random: the lines where an input's auto-spectrum reaches :data:`EXCITED_PSD_FLOOR` of its 95th
  percentile in the band.  Less than :data:`MIN_EXCITED_FRACTION` of the commanded band (log frequency
  for sine, lines for random): ``insufficient``.
* otherwise ``degraded`` when any line is masked or the excited band is short of the commanded band by
  more than 2 %, ``good`` when not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ident.identification.frf.types import MeasuredFRF
from ident.linalg import FloatArray

#: Smallest share of the analysis band's lines that must be kept (not masked) for an analysis.
MIN_KEPT_FRACTION = 0.5
#: Smallest share of the commanded band that the excitation must have covered.
MIN_EXCITED_FRACTION = 0.25
#: A random run's line is excited when an input's auto-spectrum is at least this share of its 95th
#: percentile over the band (−20 dB).
EXCITED_PSD_FLOOR = 0.01


@dataclass(frozen=True)
class FRFQuality:
    """Data-quality verdict of one FRF.

    Attributes
    ----------
    verdict : {"good", "degraded", "insufficient"}
    reasons : tuple of str
        Limits crossed first, then what was lost without crossing one.
    n_lines : int
        Lines in the analysis band.
    kept_fraction : float
        Share of those lines kept (every input column with an unmasked element).
    coherence_threshold : float or None
        γ² used for masking (random excitation), None otherwise.
    excited_band_hz : (lo, hi) or None
        Band the excitation covered (Hz); None when not known.
    commanded_band_hz : (lo, hi) or None
        Band the run was commanded over (Hz).
    excited_fraction : float
        Share of the commanded band excited (NaN when not known).
    """

    verdict: str
    reasons: tuple[str, ...]
    n_lines: int
    kept_fraction: float
    coherence_threshold: float | None
    excited_band_hz: tuple[float, float] | None
    commanded_band_hz: tuple[float, float] | None
    excited_fraction: float

    @property
    def sufficient(self) -> bool:
        """Whether an analysis may use the FRF."""
        return self.verdict != "insufficient"

    def why(self) -> str:
        """The reasons on one line."""
        return "; ".join(self.reasons)

    def to_json(self) -> dict[str, Any]:
        """Plain JSON-able form (unknown numbers as None)."""
        def fin(x: float) -> float | None:
            return float(x) if math.isfinite(x) else None

        return {"verdict": self.verdict, "reasons": list(self.reasons), "n_lines": self.n_lines,
                "kept_fraction": fin(self.kept_fraction), "coherence_threshold": self.coherence_threshold,
                "excited_band_hz": None if self.excited_band_hz is None else list(self.excited_band_hz),
                "commanded_band_hz": None if self.commanded_band_hz is None else list(self.commanded_band_hz),
                "excited_fraction": fin(self.excited_fraction)}


def kept_line_mask(frf: MeasuredFRF) -> np.ndarray:
    """(n_freq,) bool: lines where every input column holds at least one unmasked element."""
    return np.asarray(np.all(np.any(frf.mask, axis=1), axis=1), bool)


def random_excited_band(frequencies_hz: FloatArray, input_psd: FloatArray) -> tuple[tuple[float, float] | None, float]:
    """Excited band of a random run and the share of lines excited.

    Parameters
    ----------
    frequencies_hz : (n_freq,) array
    input_psd : (n_freq, n_in) array
        Auto-spectrum of each input.

    Returns
    -------
    ((lo, hi) or None, fraction): the lowest and highest excited line (Hz) and the share of lines
    where at least one input reaches :data:`EXCITED_PSD_FLOOR` of its 95th percentile.
    """
    psd = np.asarray(input_psd, float)
    top = np.nanpercentile(psd, 95, axis=0)
    excited = np.any(psd >= EXCITED_PSD_FLOOR * top[None, :], axis=1) & np.all(np.isfinite(psd), axis=1)
    if not excited.any():
        return None, 0.0
    f = np.asarray(frequencies_hz, float)[excited]
    return (float(f.min()), float(f.max())), float(np.count_nonzero(excited) / excited.size)


def sine_excited_fraction(excited_hz: tuple[float, float] | None, commanded_hz: tuple[float, float] | None) -> float:
    """Share (log frequency) of the commanded band that the drive covered; NaN when not known."""
    if excited_hz is None or commanded_hz is None or not (0 < commanded_hz[0] < commanded_hz[1]):
        return math.nan
    lo, hi = max(excited_hz[0], commanded_hz[0]), min(excited_hz[1], commanded_hz[1])
    if hi <= lo:
        return 0.0
    return math.log(hi / lo) / math.log(commanded_hz[1] / commanded_hz[0])


def assess_frf(frf: MeasuredFRF, *, excited_band_hz: tuple[float, float] | None = None,
               commanded_band_hz: tuple[float, float] | None = None, excited_fraction: float = math.nan,
               source: str = "FRF") -> FRFQuality:
    """The verdict (see the module docstring for the thresholds).

    Parameters
    ----------
    frf
        The FRF over its analysis band, with its mask.
    excited_band_hz, commanded_band_hz
        What the excitation covered and what it was commanded to (Hz).
    excited_fraction
        Share of the commanded band excited (:func:`sine_excited_fraction`, :func:`random_excited_band`).
    source
        Named in the reasons.
    """
    kept = kept_line_mask(frf)
    n = int(kept.size)
    frac = float(np.count_nonzero(kept) / n) if n else 0.0
    bad: list[str] = []
    notes: list[str] = []
    thr = frf.coherence_threshold
    what = f"coherence γ² ≥ {thr:g}" if thr is not None else "a measurement"
    if frac < MIN_KEPT_FRACTION:
        bad.append(f"{source}: only {frac:.0%} of the {n} lines have {what} (limit {MIN_KEPT_FRACTION:.0%})")
    elif frac < 1.0:
        notes.append(f"{source}: {n - int(np.count_nonzero(kept))} of {n} lines masked (no {what})")
    if math.isfinite(excited_fraction):
        band = "" if excited_band_hz is None else f" ({excited_band_hz[0]:.4g}–{excited_band_hz[1]:.4g} Hz)"
        if excited_fraction < MIN_EXCITED_FRACTION:
            bad.append(f"{source}: only {excited_fraction:.0%} of the commanded band excited{band} "
                       f"(limit {MIN_EXCITED_FRACTION:.0%})")
        elif excited_fraction < 0.98:
            notes.append(f"{source}: {excited_fraction:.0%} of the commanded band excited{band}")
    verdict = "insufficient" if bad else "degraded" if notes else "good"
    return FRFQuality(verdict, tuple(bad + notes), n, frac, thr, excited_band_hz, commanded_band_hz,
                      float(excited_fraction))
