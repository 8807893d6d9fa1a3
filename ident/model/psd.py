"""Acceleration power spectral densities given as breakpoints (test-standard tables)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from ident.errors import InputError
from ident.kinematics.frames import G0
from ident.linalg import FloatArray

Interpolation = Literal["log-log", "linear"]


@dataclass(frozen=True)
class AccelerationPSD:
    """One-sided acceleration PSD defined by breakpoints, zero outside them.

    Attributes
    ----------
    frequencies_hz : (k,) array
        Breakpoint frequencies, strictly increasing (Hz).
    psd_g2_per_hz : (k,) array
        PSD at the breakpoints (g²/Hz).
    interpolation : {"log-log", "linear"}
        Between breakpoints: straight lines on log-log axes (the test standards' convention, default)
        or on linear axes.
    axes : tuple of str
        Base DOFs excited, simultaneously and uncorrelated, each with this PSD.
    """

    frequencies_hz: FloatArray
    psd_g2_per_hz: FloatArray
    interpolation: Interpolation = "log-log"
    axes: tuple[str, ...] = ("Tx", "Ty", "Tz")

    def __post_init__(self) -> None:
        f = np.asarray(self.frequencies_hz, dtype=float)
        s = np.asarray(self.psd_g2_per_hz, dtype=float)
        if f.ndim != 1 or f.size < 2 or s.shape != f.shape:
            raise InputError("random_vibration: frequencies_hz and psd_g2_per_hz need the same length ≥ 2")
        if np.any(np.diff(f) <= 0) or f[0] <= 0:
            raise InputError("random_vibration.frequencies_hz: must be positive and strictly increasing")
        if np.any(s <= 0):
            raise InputError("random_vibration.psd_g2_per_hz: every value must be positive")
        if self.interpolation not in ("log-log", "linear"):
            raise InputError(f"random_vibration.interpolation: expected log-log or linear, got {self.interpolation!r}")
        object.__setattr__(self, "frequencies_hz", f)
        object.__setattr__(self, "psd_g2_per_hz", s)

    def evaluate_g2_per_hz(self, frequencies_hz: FloatArray) -> FloatArray:
        """PSD at ``frequencies_hz`` (g²/Hz), zero outside the breakpoints; same shape as the input."""
        f = np.asarray(frequencies_hz, dtype=float)
        inside = (f >= self.frequencies_hz[0]) & (f <= self.frequencies_hz[-1])
        out = np.zeros_like(f)
        if self.interpolation == "linear":
            out[inside] = np.interp(f[inside], self.frequencies_hz, self.psd_g2_per_hz)
        else:
            out[inside] = np.exp(np.interp(np.log(f[inside]), np.log(self.frequencies_hz),
                                           np.log(self.psd_g2_per_hz)))
        return out

    def evaluate_si(self, frequencies_hz: FloatArray) -> FloatArray:
        """PSD in (m/s²)²/Hz at ``frequencies_hz``."""
        return self.evaluate_g2_per_hz(frequencies_hz) * G0**2

    def rms_g(self) -> float:
        """Overall RMS (g), integrated exactly segment by segment for the chosen interpolation."""
        f, s = self.frequencies_hz, self.psd_g2_per_hz
        total = 0.0
        for f1, f2, s1, s2 in zip(f[:-1], f[1:], s[:-1], s[1:], strict=True):
            if self.interpolation == "linear":
                total += 0.5 * (s1 + s2) * (f2 - f1)
                continue
            b = np.log(s2 / s1) / np.log(f2 / f1)
            if abs(b + 1.0) < 1e-12:
                total += s1 * f1 * np.log(f2 / f1)
            else:
                total += s1 * f1 / (b + 1.0) * ((f2 / f1) ** (b + 1.0) - 1.0)
        return float(np.sqrt(total))
