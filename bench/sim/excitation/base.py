"""Excitation basics: controller states, the base-motion record, the amplitude envelope, the common
interface of the drives' excitations, and the axis/unit check (see :mod:`bench.sim.excitation`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bench.errors import BenchError
from ident.dof import DOF_NAMES, ROTATIONS, TRANSLATIONS

FloatArray = NDArray[np.float64]
Unit = Literal["g", "mm", "deg"]
UNITS: tuple[str, ...] = ("g", "mm", "deg")

#: Controller states, indexed by ``BaseMotion.state_code``.
STATES: tuple[str, ...] = ("idle", "ramp-up", "sweep", "settle", "dwell", "ramp-down", "done", "abort", "random")
STATE_CODES = {name: i for i, name in enumerate(STATES)}



class ExcitationError(BenchError):
    """An excitation that cannot be generated (bad axis, unit, range, rate); one line naming the field."""



# ============================================================================ output
@dataclass(frozen=True)
class BaseMotion:
    """Base motion of one axis at given instants, with the controller's status.

    Attributes
    ----------
    axis : str
        Tx, Ty, Tz (translation of the base, m) or Rx, Ry, Rz (rotation about the stage centre, rad).
    time_s : (n,) array
    displacement, velocity, acceleration : (n,) arrays
        Along / about ``axis`` (m, m/s, m/s² or rad, rad/s, rad/s²).
    frequency_hz : (n,) array
        Instantaneous drive frequency φ̇/2π (NaN for random).
    amplitude : (n,) array
        Drive amplitude in the reference unit (g, mm, deg; RMS g for random), ramps included.
    phase_rad : (n,) array
        Drive phase φ (NaN for random).
    state_code : (n,) uint8 array
        Index into :data:`STATES`.
    unit : str
    jerk : (n,) array or None
        Third derivative (m/s³ or rad/s³), exact like the others.
    """

    axis: str
    time_s: FloatArray
    displacement: FloatArray
    velocity: FloatArray
    acceleration: FloatArray
    frequency_hz: FloatArray
    amplitude: FloatArray
    phase_rad: FloatArray
    state_code: NDArray[np.uint8]
    unit: str
    jerk: FloatArray | None = None

    def _twist(self, values: FloatArray, stage_centre_m: ArrayLike | None) -> FloatArray:
        out = np.zeros((values.size, 6))
        j = DOF_NAMES.index(self.axis)
        out[:, j] = values
        if j >= 3 and stage_centre_m is not None:
            # rotation about an axis through c: the point B moves by θ × (B − c) = −θ × c
            out[:, :3] = -np.cross(out[:, 3:], np.asarray(stage_centre_m, dtype=float))
        return out

    def twist(self, stage_centre_m: ArrayLike | None = None) -> FloatArray:
        """Base twist about B, (n, 6) (m, rad); rotations about the stage centre c (frame B, default B)."""
        return self._twist(self.displacement, stage_centre_m)

    def twist_rate(self, stage_centre_m: ArrayLike | None = None) -> FloatArray:
        """Base twist rate about B, (n, 6)."""
        return self._twist(self.velocity, stage_centre_m)

    def twist_accel(self, stage_centre_m: ArrayLike | None = None) -> FloatArray:
        """Base twist acceleration about B, (n, 6)."""
        return self._twist(self.acceleration, stage_centre_m)

    def twist_jerk(self, stage_centre_m: ArrayLike | None = None) -> FloatArray:
        """Base twist jerk (third derivative) about B, (n, 6); lets sensors interpolate to 4th order."""
        jerk = np.zeros_like(self.acceleration) if self.jerk is None else self.jerk
        return self._twist(jerk, stage_centre_m)

    @property
    def states(self) -> list[str]:
        """State names per instant."""
        return [STATES[c] for c in self.state_code]



# ============================================================================ envelope
Deriv = tuple[FloatArray, FloatArray, FloatArray, FloatArray]  # a value and its first three derivatives


def raised_cosine(x: FloatArray) -> Deriv:
    """s(x) = (1 − cos πx)/2 on [0, 1] (0 before, 1 after) and its first three derivatives in x."""
    xc = np.clip(x, 0.0, 1.0)
    inside = (x > 0) & (x < 1)
    s = 0.5 * (1 - np.cos(np.pi * xc))
    sin, cos = np.sin(np.pi * xc), np.cos(np.pi * xc)
    ds = np.where(inside, 0.5 * np.pi * sin, 0.0)
    dds = np.where(inside, 0.5 * np.pi**2 * cos, 0.0)
    ddds = np.where(inside, -0.5 * np.pi**3 * sin, 0.0)
    return s, ds, dds, ddds


def derivative_product(a: Deriv, b: Deriv) -> Deriv:
    """(a·b) and its derivatives (Leibniz)."""
    return (a[0] * b[0], a[1] * b[0] + a[0] * b[1], a[2] * b[0] + 2 * a[1] * b[1] + a[0] * b[2],
            a[3] * b[0] + 3 * a[2] * b[1] + 3 * a[1] * b[2] + a[0] * b[3])


@dataclass(frozen=True)
class Envelope:
    """Amplitude envelope E(t) ∈ [0, 1] with its derivatives.

    Raised-cosine ramp-up over [0, ramp_up_s), 1, raised-cosine ramp-down from ramp_down_start_s over
    ramp_down_s; after an abort at abort_s: abort_level · (1 − s((t − abort_s)/abort_ramp_s)), where
    abort_level is E just before the abort (so E is continuous).
    """

    ramp_up_s: float
    ramp_down_start_s: float
    ramp_down_s: float
    abort_s: float = math.inf
    abort_ramp_s: float = 0.0
    abort_level: float = 0.0

    @staticmethod
    def _down(t: FloatArray, start: float, length: float) -> Deriv:
        z = np.zeros_like(t)
        if length <= 0:
            return np.where(t < start, 1.0, 0.0), z, z, z
        s, ds, dds, ddds = raised_cosine((t - start) / length)
        return 1 - s, -ds / length, -dds / length**2, -ddds / length**3

    def evaluate(self, t: FloatArray) -> Deriv:
        """E and its first three time derivatives at ``t``."""
        if t.size and t[0] >= self.ramp_up_s and t[-1] < min(self.ramp_down_start_s, self.abort_s) \
                and np.all(np.diff(t) >= 0):
            z = np.zeros_like(t)
            return np.ones_like(t), z, z, z  # flat part (the usual block)
        if self.ramp_up_s > 0:
            r = self.ramp_up_s
            s, ds, dds, ddds = raised_cosine(t / r)
            up: Deriv = (s, ds / r, dds / r**2, ddds / r**3)
        else:
            z = np.zeros_like(t)
            up = (np.where(t >= 0, 1.0, 0.0), z, z, z)
        env = derivative_product(up, self._down(t, self.ramp_down_start_s, self.ramp_down_s))
        if math.isfinite(self.abort_s):
            ab = self._down(t, self.abort_s, self.abort_ramp_s)
            after = t >= self.abort_s
            lv = self.abort_level
            env = (np.where(after, lv * ab[0], env[0]), np.where(after, lv * ab[1], env[1]),
                   np.where(after, lv * ab[2], env[2]), np.where(after, lv * ab[3], env[3]))
        return env

    def aborted(self, t_abort_s: float, ramp_s: float) -> Envelope:
        """This envelope up to ``t_abort_s``, then a ramp from its level there down to zero."""
        level = float(self.evaluate(np.array([t_abort_s]))[0][0]) if t_abort_s < self.abort_s else 0.0
        return replace(self, abort_s=t_abort_s, abort_ramp_s=ramp_s, abort_level=level)



def check_axis_unit(axis: str, unit: str) -> None:
    if axis not in DOF_NAMES:
        raise ExcitationError(f"axis {axis!r}: expected one of {', '.join(DOF_NAMES)}")
    if axis in TRANSLATIONS and unit not in ("g", "mm"):
        raise ExcitationError(f"amplitude unit {unit!r} for axis {axis}: translations take g or mm")
    if axis in ROTATIONS and unit != "deg":
        raise ExcitationError(f"amplitude unit {unit!r} for axis {axis}: rotations take deg")



# ============================================================================ excitations
@dataclass(frozen=True)
class Excitation:
    """Common interface; use :class:`SineSweep`, :class:`SteppedSine` or :class:`RandomExcitation`."""

    axis: str

    @property
    def duration_s(self) -> float:  # pragma: no cover - abstract
        raise NotImplementedError

    def motion(self, time_s: ArrayLike) -> BaseMotion:  # pragma: no cover - abstract
        raise NotImplementedError

    def ramp_down(self, t_abort_s: float, duration_s: float = 0.5) -> Excitation:  # pragma: no cover
        raise NotImplementedError

    def status_at(self, time_s: float) -> dict[str, object]:
        """Controller status at one instant: frequency_hz, amplitude, unit, axis, state."""
        m = self.motion(np.array([float(time_s)]))
        return {"frequency_hz": float(m.frequency_hz[0]), "amplitude": float(m.amplitude[0]),
                "unit": m.unit, "axis": self.axis, "state": STATES[int(m.state_code[0])]}

    def to_json(self) -> dict[str, object]:  # pragma: no cover - abstract
        raise NotImplementedError


