"""Wind load case: drag with a sinusoidal gust acting along −X at a stated point."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ident.errors import InputError
from ident.linalg import FloatArray


@dataclass(frozen=True)
class WindCase:
    """Drag F = ½ ρ C_d A V², V = airspeed + gust · sin(2π f_gust t), acting along −X.

    Attributes
    ----------
    air_density_kg_m3, airspeed_m_s, gust_amplitude_m_s, gust_frequency_hz
    drag_coefficient : float
        C_d (–).
    frontal_area_m2 : float
        A (m²).
    application_point_m : (3,) array
        Point of application in frame P (m).
    duration_s, time_step_s : float
        Transient simulation length and step (s).
    """

    air_density_kg_m3: float
    airspeed_m_s: float
    gust_amplitude_m_s: float
    gust_frequency_hz: float
    drag_coefficient: float
    frontal_area_m2: float
    application_point_m: FloatArray
    duration_s: float = 10.0
    time_step_s: float = 0.001

    def __post_init__(self) -> None:
        for field in ("air_density_kg_m3", "drag_coefficient", "frontal_area_m2", "duration_s", "time_step_s"):
            if not getattr(self, field) > 0:
                raise InputError(f"wind.{field}: must be positive")
        if self.time_step_s >= self.duration_s:
            raise InputError("wind.time_step_s: must be smaller than wind.duration_s")
        point = np.asarray(self.application_point_m, dtype=float)
        if point.shape != (3,):
            raise InputError("wind.application_point_m: expected 3 numbers")
        object.__setattr__(self, "application_point_m", point)

    def airspeed(self, time_s: FloatArray) -> FloatArray:
        """V(t) (m/s), same shape as ``time_s``."""
        t = np.asarray(time_s, dtype=float)
        return self.airspeed_m_s + self.gust_amplitude_m_s * np.sin(2 * np.pi * self.gust_frequency_hz * t)

    def drag(self, time_s: FloatArray) -> FloatArray:
        """Drag magnitude F(t) (N), same shape as ``time_s``."""
        v = self.airspeed(time_s)
        return 0.5 * self.air_density_kg_m3 * self.drag_coefficient * self.frontal_area_m2 * v * np.abs(v)

    def mean_drag(self) -> float:
        """Drag at the mean airspeed, ½ ρ C_d A V̄² (N)."""
        v = self.airspeed_m_s
        return 0.5 * self.air_density_kg_m3 * self.drag_coefficient * self.frontal_area_m2 * v * v
