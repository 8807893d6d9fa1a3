"""Wind load case: drag with a sinusoidal gust acting along −X at a stated point."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ident.dynamics.stepping import simulate_lti
from ident.errors import InputError
from ident.linalg import FloatArray
from ident.model.formulation import SystemMatrices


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


@dataclass(frozen=True)
class WindResponse:
    """Static and transient payload response to the wind case.

    Attributes
    ----------
    formulation : str
    time_s : (n_time,) array
    drag_n : (n_time,) array
        Drag magnitude F(t) (N), acting along −X.
    displacement : (n_time, 6) array
        Payload twist q(t) about the model's reference point (m, rad), starting from rest.
    static : (6,) array
        Static deflection K⁻¹ w under the drag at mean airspeed (m, rad).
    peak : (6,) array
        Largest |q| over the simulation (m, rad).
    steady_amplitude : (6,) array
        Half peak-to-peak of q over the last gust period (m, rad).
    wrench_per_newton : (6,) array
        Generalised force per newton of drag (N, N·m).
    """

    formulation: str
    time_s: FloatArray
    drag_n: FloatArray
    displacement: FloatArray
    static: FloatArray
    peak: FloatArray
    steady_amplitude: FloatArray
    wrench_per_newton: FloatArray


def drag_wrench_per_newton(case: WindCase, reference_point: FloatArray) -> FloatArray:
    """Generalised force (6,) of a unit drag along −X through ``case.application_point_m``.

    [F; (a − r) × F] with F = [−1, 0, 0], about ``reference_point`` (P frame, m).
    """
    force = np.array([-1.0, 0.0, 0.0])
    arm = case.application_point_m - np.asarray(reference_point, dtype=float)
    return np.concatenate([force, np.cross(arm, force)])


def wind_response(matrices: SystemMatrices, case: WindCase) -> WindResponse:
    """Drag with gust on the payload, base fixed: M q̈ + C q̇ + K q = w(t), from rest.

    Raises
    ------
    GeometricallyUnstable
        When some DOF is unconstrained.
    """
    matrices.require_constrained()
    n = int(round(case.duration_s / case.time_step_s)) + 1
    t = np.arange(n) * case.time_step_s
    drag = case.drag(t)
    unit = drag_wrench_per_newton(case, matrices.reference_point)
    b = np.vstack([np.zeros((6, 6)), np.linalg.inv(matrices.mass)])
    x = simulate_lti(matrices.state_matrix(), b, drag[:, None] * unit[None, :], case.time_step_s)
    q = x[:, :6]
    static = np.linalg.solve(matrices.stiffness, unit * case.mean_drag())
    if case.gust_frequency_hz > 0:
        last = t >= t[-1] - 1.0 / case.gust_frequency_hz
    else:
        last = t >= t[-1] - 0.1 * case.duration_s
    window = q[last]
    return WindResponse(formulation=matrices.formulation, time_s=t, drag_n=drag, displacement=q,
                        static=static, peak=np.abs(q).max(axis=0),
                        steady_amplitude=0.5 * (window.max(axis=0) - window.min(axis=0)),
                        wrench_per_newton=unit)
