"""Peak picking on the complex mode indicator function: the cross-check of the fitted modes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import median_filter
from scipy.signal import find_peaks

from ident.identification.frf.types import MeasuredFRF
from ident.linalg import FloatArray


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
