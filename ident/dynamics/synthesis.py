"""Time signals with a given one-sided PSD: random-phase multisines on an FFT grid.

A record of n samples, dt apart, is a sum of sinusoids at the FFT bins f_k = k / (n dt),

    x(t) = Σ_k A_k cos(2π f_k t + φ_k),

synthesised by one inverse real FFT.  For a one-sided PSD S (unit²/Hz) the amplitude of each bin is
A_k = √(2 S(f_k) Δf), Δf = 1 / (n dt), so the record's mean square is the PSD's integral on the grid;
the phases are independent and uniform, which makes the record Gaussian to a good approximation
(many independent lines) and periodic with its length.  Derivatives and integrals of any order are
exact: bin k is multiplied by (i 2π f_k)^order (no DC line, so integrals have zero mean).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike

from ident.linalg import FloatArray


def multisine(amplitude: ArrayLike, phase_rad: ArrayLike, n: int, dt: float,
              orders: Sequence[int] = (0,)) -> list[FloatArray]:
    """Σ_k A_k cos(ω_k t + φ_k) at t = i·dt (i < n) over the FFT bins ω_k = 2π k / (n dt), and derivatives.

    Parameters
    ----------
    amplitude, phase_rad : (n // 2 + 1, ...) arrays
        Line amplitude (signed) and phase per bin of ``numpy.fft.rfftfreq(n, dt)``; trailing axes are
        separate signals.  The DC and (n even) Nyquist bins are ignored.
    n : int
        Samples.
    dt : float
        Sample interval (s).
    orders : sequence of int
        Time-derivative orders to return: 0 the signal, 1 its rate, −1 its integral, …

    Returns
    -------
    list of (n, ...) arrays
        One per order.
    """
    freqs = np.fft.rfftfreq(n, dt)
    amp = np.asarray(amplitude, dtype=float)
    if amp.shape[0] != freqs.size:
        raise ValueError(f"amplitude needs {freqs.size} bins for n = {n}, got {amp.shape[0]}")
    spec = amp * np.exp(1j * np.asarray(phase_rad, dtype=float)) * (n / 2.0)
    spec[0] = 0.0
    if n % 2 == 0:
        spec[-1] = 0.0
    jw = (2j * np.pi * freqs).reshape((-1,) + (1,) * (spec.ndim - 1))
    jw[0] = 1.0
    return [np.fft.irfft(spec * jw ** int(k), n=n, axis=0) for k in orders]


def psd_amplitudes(psd_values: ArrayLike, df: float) -> FloatArray:
    """Line amplitudes √(2 S Δf) of one-sided PSD values S (unit²/Hz) on a grid of step ``df`` (Hz)."""
    return np.sqrt(2.0 * np.asarray(psd_values, dtype=float) * df)


def random_phase_signal(psd: Callable[[FloatArray], FloatArray], n: int, dt: float, rng: np.random.Generator,
                        orders: Sequence[int] = (0,), n_signals: int | None = None,
                        f_max_hz: float | None = None) -> list[FloatArray]:
    """Random-phase record(s) of the one-sided PSD ``psd`` and its derivatives (module docstring).

    Parameters
    ----------
    psd
        One-sided PSD (unit²/Hz) at given frequencies (Hz), e.g. ``AccelerationPSD.evaluate_si``.
    n, dt
        Samples and sample interval (s).
    rng
        Source of the phases (uniform on [0, 2π), one draw per bin and signal).
    orders
        Derivative orders returned (see :func:`multisine`).
    n_signals
        Independent signals (trailing axis), or None for one signal of shape (n,).
    f_max_hz
        Lines above this frequency are left out (Hz).

    Returns
    -------
    list of (n,) or (n, n_signals) arrays
        One per order.
    """
    freqs = np.fft.rfftfreq(n, dt)
    s = np.array(psd(freqs), dtype=float)
    if f_max_hz is not None:
        s[freqs > f_max_hz] = 0.0
    amp = psd_amplitudes(s, 1.0 / (n * dt))
    shape = (freqs.size,) if n_signals is None else (freqs.size, n_signals)
    phase = 2 * np.pi * rng.random(shape)
    return multisine(amp if n_signals is None else amp[:, None], phase, n, dt, orders)
