"""Reference drive amplitudes: ``0.5g``, ``2mm``, ``1deg`` and amplitude-against-frequency profiles."""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from bench.sim.excitation.base import UNITS, ExcitationError, FloatArray

# ============================================================================ amplitude
_AMPLITUDE_RE = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(g|mm|deg)\s*$")


def parse_amplitude(text: str) -> tuple[float, str]:
    """``"0.5g"``, ``"2mm"``, ``"1deg"`` → (value, unit); raises :class:`ExcitationError` naming the text."""
    m = _AMPLITUDE_RE.match(str(text))
    if not m:
        raise ExcitationError(f"amplitude {text!r}: expected a positive number with unit g, mm or deg, e.g. 0.5g")
    value = float(m.group(1))
    if not value > 0:
        raise ExcitationError(f"amplitude {text!r}: must be positive")
    return value, m.group(2)


@dataclass(frozen=True)
class AmplitudeProfile:
    """Reference drive amplitude against frequency.

    Attributes
    ----------
    unit : {"g", "mm", "deg"}
        g: acceleration amplitude; mm: displacement amplitude; deg: rotation amplitude.
    frequencies_hz : (k,) array
        Breakpoints (Hz), strictly increasing; a single point means a constant.
    values : (k,) array
        Amplitude at the breakpoints (in ``unit``), positive.  Log-log interpolation between
        breakpoints, flat outside.
    """

    unit: str
    frequencies_hz: FloatArray
    values: FloatArray

    def __post_init__(self) -> None:
        f = np.atleast_1d(np.asarray(self.frequencies_hz, dtype=float))
        v = np.atleast_1d(np.asarray(self.values, dtype=float))
        if self.unit not in UNITS:
            raise ExcitationError(f"amplitude unit {self.unit!r}: expected g, mm or deg")
        if f.shape != v.shape or f.ndim != 1 or f.size == 0:
            raise ExcitationError("amplitude profile: frequencies and values need the same length ≥ 1")
        if np.any(f <= 0) or np.any(np.diff(f) <= 0):
            raise ExcitationError("amplitude profile: frequencies must be positive and strictly increasing")
        if np.any(v <= 0) or not np.all(np.isfinite(v)):
            raise ExcitationError("amplitude profile: values must be positive")
        object.__setattr__(self, "frequencies_hz", f)
        object.__setattr__(self, "values", v)

    @classmethod
    def constant(cls, value: float, unit: str) -> AmplitudeProfile:
        """The same amplitude at every frequency."""
        return cls(unit=unit, frequencies_hz=np.array([1.0]), values=np.array([float(value)]))

    @classmethod
    def parse(cls, text: str) -> AmplitudeProfile:
        """A constant profile from ``"0.5g"`` etc."""
        value, unit = parse_amplitude(text)
        return cls.constant(value, unit)

    def value_and_slope(self, f_hz: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Amplitude A(f) (``unit``) and log-log slope d ln A / d ln f at ``f_hz``."""
        f = np.asarray(f_hz, dtype=float)
        fb, vb = self.frequencies_hz, self.values
        if fb.size == 1:
            return np.full_like(f, vb[0]), np.zeros_like(f)
        lf, lfb, lvb = np.log(np.maximum(f, 1e-300)), np.log(fb), np.log(vb)
        value = np.exp(np.interp(lf, lfb, lvb))
        seg = np.clip(np.searchsorted(fb, f, side="right") - 1, 0, fb.size - 2)
        slope = (lvb[seg + 1] - lvb[seg]) / (lfb[seg + 1] - lfb[seg])
        slope = np.where((f < fb[0]) | (f >= fb[-1]), 0.0, slope)
        return value, slope

    def to_json(self) -> dict[str, object]:
        return {"unit": self.unit, "frequencies_hz": self.frequencies_hz.tolist(), "values": self.values.tolist()}

