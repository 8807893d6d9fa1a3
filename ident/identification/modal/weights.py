"""Least-squares weights for the modal fits: noise level estimated from the data, or relative error."""

from __future__ import annotations

import numpy as np

from ident.identification.frf.types import MeasuredFRF
from ident.linalg import FloatArray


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
