"""Base-motion generators of the simulated shaker and rotary-stage controllers.

Each generator gives, at any instants, the base displacement, velocity and acceleration along or
about one axis, with the controller's status (instantaneous drive frequency and amplitude, state).

Amplitude regulation
    The reference amplitude is given in g (acceleration), mm (displacement) or deg (rotation), as a
    constant or as breakpoints against frequency (log-log interpolation, flat outside).  The
    controller regulates the drive so that the base moves with the reference amplitude at the
    instantaneous frequency: displacement amplitude D(f) = A(f)·g0/(2πf)² for g, A(f) for mm / deg.
Exactness
    Instantaneous frequency and phase are closed forms (log sweep f = f0·2^{r t/60}, r in octaves per
    minute; linear sweep; raised-cosine frequency transitions for stepped sine) and velocity and
    acceleration are the exact time derivatives of the displacement, envelope terms included
    (p = a(t) sin φ(t): ṗ = ȧ sin φ + a φ̇ cos φ, p̈ = (ä − a φ̇²) sin φ + (2 ȧ φ̇ + a φ̈) cos φ).
Ramps
    Start and stop ramps are raised cosines of the amplitude at the start / end frequency;
    :meth:`Excitation.ramp_down` is the controlled ramp-down on abort (amplitude to zero along a raised
    cosine from its level at the abort, the frequency programme carrying on smoothly meanwhile).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bench.errors import BenchError
from ident.dof import DOF_NAMES, ROTATIONS, TRANSLATIONS
from ident.dynamics.synthesis import random_phase_signal
from ident.kinematics.frames import G0
from ident.model.psd import AccelerationPSD

FloatArray = NDArray[np.float64]
Unit = Literal["g", "mm", "deg"]
UNITS: tuple[str, ...] = ("g", "mm", "deg")

#: Controller states, indexed by ``BaseMotion.state_code``.
STATES: tuple[str, ...] = ("idle", "ramp-up", "sweep", "settle", "dwell", "ramp-down", "done", "abort", "random")
_STATE = {name: i for i, name in enumerate(STATES)}


class ExcitationError(BenchError):
    """An excitation that cannot be generated (bad axis, unit, range, rate); one line naming the field."""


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


def _raised_cosine(x: FloatArray) -> Deriv:
    """s(x) = (1 − cos πx)/2 on [0, 1] (0 before, 1 after) and its first three derivatives in x."""
    xc = np.clip(x, 0.0, 1.0)
    inside = (x > 0) & (x < 1)
    s = 0.5 * (1 - np.cos(np.pi * xc))
    sin, cos = np.sin(np.pi * xc), np.cos(np.pi * xc)
    ds = np.where(inside, 0.5 * np.pi * sin, 0.0)
    dds = np.where(inside, 0.5 * np.pi**2 * cos, 0.0)
    ddds = np.where(inside, -0.5 * np.pi**3 * sin, 0.0)
    return s, ds, dds, ddds


def _product(a: Deriv, b: Deriv) -> Deriv:
    """(a·b) and its derivatives (Leibniz)."""
    return (a[0] * b[0], a[1] * b[0] + a[0] * b[1], a[2] * b[0] + 2 * a[1] * b[1] + a[0] * b[2],
            a[3] * b[0] + 3 * a[2] * b[1] + 3 * a[1] * b[2] + a[0] * b[3])


@dataclass(frozen=True)
class _Envelope:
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
        s, ds, dds, ddds = _raised_cosine((t - start) / length)
        return 1 - s, -ds / length, -dds / length**2, -ddds / length**3

    def evaluate(self, t: FloatArray) -> Deriv:
        """E and its first three time derivatives at ``t``."""
        if t.size and t[0] >= self.ramp_up_s and t[-1] < min(self.ramp_down_start_s, self.abort_s) \
                and np.all(np.diff(t) >= 0):
            z = np.zeros_like(t)
            return np.ones_like(t), z, z, z  # flat part (the usual block)
        if self.ramp_up_s > 0:
            r = self.ramp_up_s
            s, ds, dds, ddds = _raised_cosine(t / r)
            up: Deriv = (s, ds / r, dds / r**2, ddds / r**3)
        else:
            z = np.zeros_like(t)
            up = (np.where(t >= 0, 1.0, 0.0), z, z, z)
        env = _product(up, self._down(t, self.ramp_down_start_s, self.ramp_down_s))
        if math.isfinite(self.abort_s):
            ab = self._down(t, self.abort_s, self.abort_ramp_s)
            after = t >= self.abort_s
            lv = self.abort_level
            env = (np.where(after, lv * ab[0], env[0]), np.where(after, lv * ab[1], env[1]),
                   np.where(after, lv * ab[2], env[2]), np.where(after, lv * ab[3], env[3]))
        return env

    def aborted(self, t_abort_s: float, ramp_s: float) -> _Envelope:
        """This envelope up to ``t_abort_s``, then a ramp from its level there down to zero."""
        level = float(self.evaluate(np.array([t_abort_s]))[0][0]) if t_abort_s < self.abort_s else 0.0
        return replace(self, abort_s=t_abort_s, abort_ramp_s=ramp_s, abort_level=level)


# ============================================================================ frequency segments
@dataclass(frozen=True)
class _Segment:
    """One piece of the frequency programme on [t0, t0 + duration), phase φ0 at t0.

    kind: "hold" (f_a), "log" (f = f_a 2^{k' τ}, k = rate·ln2/60 in 1/s), "linear" (f_a + rate τ),
    "transition" (raised cosine from f_a to f_b over the duration).
    """

    kind: str
    t0: float
    duration: float
    f_a: float
    f_b: float
    rate: float
    phase0: float
    state: str

    def evaluate(self, tau: FloatArray) -> tuple[Deriv, FloatArray]:
        """(f, ḟ, f̈, f⃛) (Hz, Hz/s, …) and φ (rad) at local times τ = t − t0."""
        two_pi = 2 * np.pi
        z = np.zeros_like(tau)
        if self.kind == "hold":
            return (np.full_like(tau, self.f_a), z, z, z), self.phase0 + two_pi * self.f_a * tau
        if self.kind == "log":
            k = self.rate  # 1/s, signed
            f = self.f_a * np.exp(k * tau)
            phase = self.phase0 + two_pi * self.f_a * np.expm1(k * tau) / k
            return (f, k * f, k * k * f, k**3 * f), phase
        if self.kind == "linear":
            r = self.rate
            f = self.f_a + r * tau
            return (f, np.full_like(tau, r), z, z), self.phase0 + two_pi * (self.f_a * tau + 0.5 * r * tau**2)
        if self.kind == "transition":
            T = self.duration
            x = tau / T
            s, ds, dds, ddds = _raised_cosine(x)
            df = self.f_b - self.f_a
            f = self.f_a + df * s
            # ∫ s dτ = T (x/2 − sin(πx)/(2π)) on [0, 1]
            integral = T * (0.5 * x - np.sin(np.pi * x) / (2 * np.pi))
            return ((f, df * ds / T, df * dds / T**2, df * ddds / T**3),
                    self.phase0 + two_pi * (self.f_a * tau + df * integral))
        raise AssertionError(self.kind)

    @property
    def end_phase(self) -> float:
        return float(self.evaluate(np.array([self.duration]))[1][0])

    @property
    def end_frequency(self) -> float:
        return float(self.evaluate(np.array([self.duration]))[0][0][0])


def _check_axis_unit(axis: str, unit: str) -> None:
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


@dataclass(frozen=True)
class _SineProgramme(Excitation):
    """Sinusoidal drive following a list of frequency segments, with an amplitude envelope."""

    profile: AmplitudeProfile = field(default_factory=lambda: AmplitudeProfile.constant(1.0, "mm"))
    segments: tuple[_Segment, ...] = ()
    envelope: _Envelope = field(default_factory=lambda: _Envelope(0.0, math.inf, 0.0))
    aborted_at_s: float | None = None
    total_s: float = 0.0

    @property
    def duration_s(self) -> float:
        """Time until the drive is back at rest (s)."""
        return self.total_s

    def _segment_index(self, t: FloatArray) -> NDArray[np.intp]:
        starts = np.array([s.t0 for s in self.segments])
        return np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(self.segments) - 1)

    def motion(self, time_s: ArrayLike) -> BaseMotion:
        """Base motion at ``time_s`` (s, any instants; zero before 0 and after :attr:`duration_s`)."""
        t = np.atleast_1d(np.asarray(time_s, dtype=float))
        code = np.zeros(t.size, dtype=np.uint8)
        idx = self._segment_index(t)
        if t.size and int(idx[0]) == int(idx[-1]):  # the usual case: one block inside one segment
            seg = self.segments[int(idx[0])]
            (f, fd, fdd, fddd), ph = seg.evaluate(t - seg.t0)
            code[:] = _STATE[seg.state]
        else:
            f, fd, fdd, fddd, ph = (np.zeros_like(t) for _ in range(5))
            for i in np.unique(idx):
                seg = self.segments[int(i)]
                sel = idx == i
                (f[sel], fd[sel], fdd[sel], fddd[sel]), ph[sel] = seg.evaluate(t[sel] - seg.t0)
                code[sel] = _STATE[seg.state]
        # displacement amplitude G(f) = c f^m, m = slope (−2 for g); chain rule through f(t)
        ref, slope = self.profile.value_and_slope(f)
        unit = self.profile.unit
        if unit == "g":
            g = ref * G0 / (2 * np.pi * f) ** 2
            m = slope - 2.0
        elif unit == "mm":
            g, m = ref * 1e-3, slope
        else:
            g, m = np.deg2rad(ref), slope
        g1 = m * g / f  # dG/df, d²G/df², d³G/df³ of G = c f^m
        g2 = (m - 1) * g1 / f
        g3 = (m - 2) * g2 / f
        gt: Deriv = (g, g1 * fd, g2 * fd**2 + g1 * fdd, g3 * fd**3 + 3 * g2 * fd * fdd + g1 * fddd)
        env = self.envelope.evaluate(t)
        active = (t >= 0) & (t < self.total_s)
        flat = not env[1].any() and bool(np.all(env[0] == 1.0))
        if flat and active.all():  # the usual block: full level, no ramp
            e = env[0]
            a, ad, add, addd = gt
        else:
            e = np.where(active, env[0], 0.0)
            env_on: Deriv = (e, np.where(active, env[1], 0.0), np.where(active, env[2], 0.0),
                             np.where(active, env[3], 0.0))
            a, ad, add, addd = _product(env_on, gt)
        w, wd, wdd = 2 * np.pi * f, 2 * np.pi * fd, 2 * np.pi * fdd
        s, c = np.sin(ph), np.cos(ph)
        disp = a * s
        vel = ad * s + a * w * c
        acc = (add - a * w**2) * s + (2 * ad * w + a * wd) * c
        jerk = (addd - 3 * ad * w**2 - 3 * a * w * wd) * s + (3 * add * w - a * w**3 + 3 * ad * wd + a * wdd) * c
        if self.aborted_at_s is not None:
            code[t >= self.aborted_at_s] = _STATE["abort"]
        code[t >= self.total_s] = _STATE["done"]
        code[t < 0] = _STATE["idle"]
        return BaseMotion(axis=self.axis, time_s=t, displacement=disp, velocity=vel, acceleration=acc,
                          frequency_hz=np.where(active, f, 0.0), amplitude=e * ref, phase_rad=ph,
                          state_code=code, unit=unit, jerk=jerk)

    def ramp_down(self, t_abort_s: float, duration_s: float = 0.5) -> _SineProgramme:
        """Controlled ramp-down from ``t_abort_s``: amplitude to zero over ``duration_s`` (raised cosine).

        Identical to this excitation before ``t_abort_s``; the frequency programme carries on during
        the ramp (so displacement and velocity stay continuous: no jump in frequency or amplitude
        slope), and the ramp is shortened if the programme would end first.
        """
        t_a = max(float(t_abort_s), 0.0)
        if t_a >= self.total_s:
            return self
        ramp = min(float(duration_s), self.total_s - t_a)
        return replace(self, envelope=self.envelope.aborted(t_a, ramp), aborted_at_s=t_a, total_s=t_a + ramp)


@dataclass(frozen=True)
class SineSweep(_SineProgramme):
    """Swept sine, logarithmic (rate in octaves per minute) or linear (rate in Hz/s).

    Build with :meth:`create`.  Timeline: ramp-up at ``from_hz``, sweep, ramp-down at ``to_hz``.
    """

    from_hz: float = 1.0
    to_hz: float = 100.0
    sweep: str = "log"
    rate: float = 1.0
    ramp_s: float = 1.0

    @classmethod
    def create(cls, axis: str, from_hz: float, to_hz: float, amplitude: AmplitudeProfile | str, *,
               sweep: Literal["log", "linear"] = "log", rate_oct_per_min: float | None = None,
               rate_hz_per_s: float | None = None, ramp_s: float = 1.0) -> SineSweep:
        """A sweep from ``from_hz`` to ``to_hz`` (up or down).

        Parameters
        ----------
        axis : str
            Tx, Ty, Tz, Rx, Ry, Rz.
        from_hz, to_hz : float
            Start and end frequency (Hz), positive.
        amplitude : AmplitudeProfile or str
            Reference amplitude (``"0.5g"``, ``"2mm"``, ``"1deg"`` or a profile).
        sweep : {"log", "linear"}
        rate_oct_per_min : float
            Log sweep rate (octaves per minute), positive.
        rate_hz_per_s : float
            Linear sweep rate (Hz/s), positive.
        ramp_s : float
            Start and stop ramp durations (s).
        """
        prof = AmplitudeProfile.parse(amplitude) if isinstance(amplitude, str) else amplitude
        _check_axis_unit(axis, prof.unit)
        if not (from_hz > 0 and to_hz > 0 and math.isfinite(from_hz) and math.isfinite(to_hz)):
            raise ExcitationError(f"sweep range {from_hz!r}..{to_hz!r} Hz: frequencies must be positive")
        if ramp_s < 0:
            raise ExcitationError(f"ramp_s {ramp_s!r}: must be ≥ 0")
        direction = 1.0 if to_hz >= from_hz else -1.0
        if sweep == "log":
            if rate_oct_per_min is None or not rate_oct_per_min > 0:
                raise ExcitationError(f"sweep rate {rate_oct_per_min!r} oct/min: must be positive")
            k = direction * rate_oct_per_min * math.log(2.0) / 60.0
            t_sweep = math.log(to_hz / from_hz) / k if to_hz != from_hz else 0.0
            rate, kind, rate_store = k, "log", float(rate_oct_per_min)
        elif sweep == "linear":
            if rate_hz_per_s is None or not rate_hz_per_s > 0:
                raise ExcitationError(f"sweep rate {rate_hz_per_s!r} Hz/s: must be positive")
            rate = direction * rate_hz_per_s
            t_sweep = (to_hz - from_hz) / rate
            kind, rate_store = "linear", float(rate_hz_per_s)
        else:
            raise ExcitationError(f"sweep {sweep!r}: expected log or linear")
        segs: list[_Segment] = []
        t, ph = 0.0, 0.0
        for seg in (_Segment("hold", 0.0, ramp_s, from_hz, from_hz, 0.0, 0.0, "ramp-up"),
                    _Segment(kind, 0.0, t_sweep, from_hz, to_hz, rate, 0.0, "sweep"),
                    _Segment("hold", 0.0, ramp_s, to_hz, to_hz, 0.0, 0.0, "ramp-down")):
            if seg.duration <= 0:
                continue
            seg = replace(seg, t0=t, phase0=ph)
            segs.append(seg)
            t, ph = t + seg.duration, seg.end_phase
        total = t
        return cls(axis=axis, profile=prof, segments=tuple(segs),
                   envelope=_Envelope(ramp_s, total - ramp_s, ramp_s), total_s=total, from_hz=float(from_hz),
                   to_hz=float(to_hz), sweep=sweep, rate=rate_store, ramp_s=float(ramp_s))

    def frequency_at(self, time_s: ArrayLike) -> FloatArray:
        """Instantaneous drive frequency (Hz) at ``time_s``."""
        return self.motion(time_s).frequency_hz

    def to_json(self) -> dict[str, object]:
        """The ``excitation`` metadata of docs/contracts.md."""
        return {"axis": self.axis, "kind": "sweep", "sweep": self.sweep, "from_hz": self.from_hz,
                "to_hz": self.to_hz,
                "rate_oct_per_min": self.rate if self.sweep == "log" else None,
                "rate_hz_per_s": self.rate if self.sweep == "linear" else None,
                "amplitude": float(self.profile.values[0]) if self.profile.values.size == 1
                else self.profile.to_json(), "unit": self.profile.unit, "ramp_s": self.ramp_s,
                "duration_s": self.total_s, "aborted_at_s": self.aborted_at_s}


@dataclass(frozen=True)
class SteppedSine(_SineProgramme):
    """Stepped sine: dwell at each frequency after a settle time; smooth frequency transitions.

    Build with :meth:`create`.
    """

    frequencies: tuple[float, ...] = ()
    settle_s: float = 1.0
    dwell_s: float = 2.0
    transition_s: float = 0.2
    ramp_s: float = 1.0

    @classmethod
    def create(cls, axis: str, frequencies_hz: ArrayLike, amplitude: AmplitudeProfile | str, *,
               settle_s: float = 1.0, dwell_s: float = 2.0, transition_s: float = 0.2,
               ramp_s: float = 1.0) -> SteppedSine:
        """Steps at ``frequencies_hz`` (see :func:`step_frequencies`).

        Each step: a raised-cosine frequency transition from the previous step (``transition_s``,
        counted in the settle time), settle (``settle_s``, state "settle"), dwell (``dwell_s``,
        state "dwell").  Ramp-up at the first frequency, ramp-down at the last.
        """
        prof = AmplitudeProfile.parse(amplitude) if isinstance(amplitude, str) else amplitude
        _check_axis_unit(axis, prof.unit)
        freqs = tuple(float(f) for f in np.atleast_1d(np.asarray(frequencies_hz, dtype=float)))
        if not freqs or any(not (f > 0 and math.isfinite(f)) for f in freqs):
            raise ExcitationError("stepped sine frequencies: need at least one positive frequency")
        if dwell_s <= 0 or settle_s < 0 or transition_s < 0 or ramp_s < 0:
            raise ExcitationError("stepped sine: dwell_s must be > 0; settle_s, transition_s, ramp_s ≥ 0")
        if transition_s > settle_s:
            raise ExcitationError(f"stepped sine transition_s {transition_s} s: must not exceed settle_s {settle_s} s")
        plan: list[_Segment] = []
        if ramp_s > 0:
            plan.append(_Segment("hold", 0, ramp_s, freqs[0], freqs[0], 0, 0, "ramp-up"))
        for i, f in enumerate(freqs):
            settle = settle_s
            if i > 0 and transition_s > 0 and freqs[i - 1] != f:
                plan.append(_Segment("transition", 0, transition_s, freqs[i - 1], f, 0, 0, "settle"))
                settle = settle_s - transition_s
            if settle > 0:
                plan.append(_Segment("hold", 0, settle, f, f, 0, 0, "settle"))
            plan.append(_Segment("hold", 0, dwell_s, f, f, 0, 0, "dwell"))
        if ramp_s > 0:
            plan.append(_Segment("hold", 0, ramp_s, freqs[-1], freqs[-1], 0, 0, "ramp-down"))
        segs: list[_Segment] = []
        t, ph = 0.0, 0.0
        for seg in plan:
            seg = replace(seg, t0=t, phase0=ph)
            segs.append(seg)
            t, ph = t + seg.duration, seg.end_phase
        return cls(axis=axis, profile=prof, segments=tuple(segs),
                   envelope=_Envelope(ramp_s, t - ramp_s, ramp_s), total_s=t, frequencies=freqs,
                   settle_s=float(settle_s), dwell_s=float(dwell_s), transition_s=float(transition_s),
                   ramp_s=float(ramp_s))

    def dwell_windows(self) -> list[tuple[float, float, float]]:
        """(frequency_hz, start_s, end_s) of every dwell."""
        return [(s.f_a, s.t0, s.t0 + s.duration) for s in self.segments if s.state == "dwell"]

    def to_json(self) -> dict[str, object]:
        """The ``excitation`` metadata of docs/contracts.md."""
        return {"axis": self.axis, "kind": "stepped", "from_hz": self.frequencies[0],
                "to_hz": self.frequencies[-1], "frequencies_hz": list(self.frequencies),
                "rate_oct_per_min": None, "settle_s": self.settle_s, "dwell_s": self.dwell_s,
                "transition_s": self.transition_s,
                "amplitude": float(self.profile.values[0]) if self.profile.values.size == 1
                else self.profile.to_json(), "unit": self.profile.unit, "ramp_s": self.ramp_s,
                "duration_s": self.total_s, "aborted_at_s": self.aborted_at_s}


def step_frequencies(from_hz: float, to_hz: float, steps_per_octave: float) -> FloatArray:
    """Log-spaced step frequencies from ``from_hz`` to ``to_hz`` inclusive (Hz)."""
    if not (from_hz > 0 and to_hz > 0 and steps_per_octave > 0):
        raise ExcitationError("stepped sine: from_hz, to_hz and steps_per_octave must be positive")
    n = max(1, int(math.ceil(abs(math.log2(to_hz / from_hz)) * steps_per_octave - 1e-9)))
    return np.geomspace(from_hz, to_hz, n + 1)


@dataclass(frozen=True)
class RandomExcitation(Excitation):
    """Gaussian random base acceleration with a given PSD along one translation axis.

    The signal is synthesised once on a time grid (:func:`ident.dynamics.synthesis.random_phase_signal`:
    inverse FFT with random phases, periodic with the record length), so velocity and displacement are
    its exact integrals (division by iω, no DC).
    Evaluate it on that grid: instants k·dt.

    Build with :meth:`create`.
    """

    psd: AccelerationPSD | None = None
    dt: float = 1e-3
    scale: float = 1.0
    ramp_s: float = 1.0
    seed: int = 0
    total_s: float = 0.0
    _acc: FloatArray = field(default_factory=lambda: np.zeros(1), repr=False)
    _vel: FloatArray = field(default_factory=lambda: np.zeros(1), repr=False)
    _disp: FloatArray = field(default_factory=lambda: np.zeros(1), repr=False)
    _jerk: FloatArray = field(default_factory=lambda: np.zeros(1), repr=False)
    envelope: _Envelope = field(default_factory=lambda: _Envelope(0.0, math.inf, 0.0))
    aborted_at_s: float | None = None

    @classmethod
    def create(cls, axis: str, psd: AccelerationPSD, duration_s: float, dt: float, *, scale: float = 1.0,
               ramp_s: float = 1.0, seed: int = 0) -> RandomExcitation:
        """Random drive of ``duration_s`` (ramps included) on the grid ``dt``.

        Parameters
        ----------
        axis : {"Tx", "Ty", "Tz"}
        psd : AccelerationPSD
            One-sided acceleration PSD (g²/Hz); content above 0.45/dt is dropped.
        scale : float
            Amplitude factor applied to the PSD's acceleration (1 = the table's level).
        """
        if axis not in TRANSLATIONS:
            raise ExcitationError(f"axis {axis!r}: random excitation is for translations Tx, Ty, Tz")
        if not (duration_s > 2 * ramp_s and dt > 0 and scale > 0):
            raise ExcitationError("random excitation: need duration_s > 2·ramp_s, dt > 0, scale > 0")
        n = int(math.ceil(duration_s / dt))
        n += n % 2
        rng = np.random.default_rng(seed)
        disp, vel, acc, jerk = (np.asarray(x, dtype=np.float64) for x in random_phase_signal(
            lambda f: psd.evaluate_si(f) * scale**2, n, dt, rng, orders=(-2, -1, 0, 1), f_max_hz=0.45 / dt))
        return cls(axis=axis, psd=psd, dt=float(dt), scale=float(scale), ramp_s=float(ramp_s), seed=int(seed),
                   total_s=n * dt, _acc=acc, _vel=vel, _disp=disp, _jerk=jerk,
                   envelope=_Envelope(ramp_s, n * dt - ramp_s, ramp_s))

    @property
    def duration_s(self) -> float:
        return self.total_s

    @property
    def rms_g(self) -> float:
        """RMS of the synthesised acceleration at full level (g)."""
        return float(np.sqrt(np.mean(self._acc**2)) / G0)

    def motion(self, time_s: ArrayLike) -> BaseMotion:
        """Base motion at grid instants ``time_s`` = k·dt (zero outside [0, duration_s)).

        Raises
        ------
        ExcitationError
            When an instant is off the grid (by more than 10⁻⁶ dt).
        """
        t = np.atleast_1d(np.asarray(time_s, dtype=float))
        k = np.rint(t / self.dt)
        if np.any(np.abs(t - k * self.dt) > 1e-6 * self.dt):
            raise ExcitationError(f"random excitation: instants must lie on its grid dt = {self.dt} s")
        active = (t >= 0) & (t < self.total_s)
        ki = np.where(active, k, 0).astype(np.intp) % self._acc.size
        x, v, a, j = self._disp[ki], self._vel[ki], self._acc[ki], self._jerk[ki]
        env = self.envelope.evaluate(t)
        e, ed, edd, eddd = (np.where(active, env[0], 0.0), np.where(active, env[1], 0.0),
                            np.where(active, env[2], 0.0), np.where(active, env[3], 0.0))
        code = np.full(t.size, _STATE["random"], dtype=np.uint8)
        code[t < self.envelope.ramp_up_s] = _STATE["ramp-up"]
        code[t >= self.envelope.ramp_down_start_s] = _STATE["ramp-down"]
        if self.aborted_at_s is not None:
            code[t >= self.aborted_at_s] = _STATE["abort"]
        code[t >= self.total_s] = _STATE["done"]
        code[t < 0] = _STATE["idle"]
        nan = np.full_like(t, np.nan)
        return BaseMotion(axis=self.axis, time_s=t, displacement=e * x, velocity=ed * x + e * v,
                          acceleration=edd * x + 2 * ed * v + e * a, frequency_hz=nan,
                          amplitude=e * self.rms_g, phase_rad=nan, state_code=code, unit="g",
                          jerk=eddd * x + 3 * edd * v + 3 * ed * a + e * j)

    def ramp_down(self, t_abort_s: float, duration_s: float = 0.5) -> RandomExcitation:
        """Controlled ramp-down from ``t_abort_s`` over ``duration_s``; unchanged before."""
        t_a = max(float(t_abort_s), 0.0)
        if t_a >= self.total_s:
            return self
        env = self.envelope.aborted(t_a, duration_s)
        return replace(self, envelope=env, aborted_at_s=t_a, total_s=min(self.total_s, t_a + duration_s))

    def to_json(self) -> dict[str, object]:
        """The ``excitation`` metadata of docs/contracts.md."""
        assert self.psd is not None
        return {"axis": self.axis, "kind": "random", "from_hz": float(self.psd.frequencies_hz[0]),
                "to_hz": float(self.psd.frequencies_hz[-1]), "rate_oct_per_min": None,
                "amplitude": self.scale, "unit": "g", "rms_g": self.rms_g,
                "psd": {"frequencies_hz": self.psd.frequencies_hz.tolist(),
                        "psd_g2_per_hz": self.psd.psd_g2_per_hz.tolist(),
                        "interpolation": self.psd.interpolation},
                "ramp_s": self.ramp_s, "seed": self.seed, "duration_s": self.total_s,
                "aborted_at_s": self.aborted_at_s}
