"""Sinusoidal drives: the log or linear sine sweep and the stepped sine (closed-form frequency and phase,
exact derivatives, raised-cosine ramps)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bench.sim.excitation.amplitude import AmplitudeProfile
from bench.sim.excitation.base import (
    STATE_CODES,
    BaseMotion,
    Deriv,
    Envelope,
    Excitation,
    ExcitationError,
    FloatArray,
    check_axis_unit,
    derivative_product,
    raised_cosine,
)
from ident.kinematics.frames import G0


@dataclass(frozen=True)
class FrequencySegment:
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
            s, ds, dds, ddds = raised_cosine(x)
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



@dataclass(frozen=True)
class SineProgramme(Excitation):
    """Sinusoidal drive following a list of frequency segments, with an amplitude envelope."""

    profile: AmplitudeProfile = field(default_factory=lambda: AmplitudeProfile.constant(1.0, "mm"))
    segments: tuple[FrequencySegment, ...] = ()
    envelope: Envelope = field(default_factory=lambda: Envelope(0.0, math.inf, 0.0))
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
            code[:] = STATE_CODES[seg.state]
        else:
            f, fd, fdd, fddd, ph = (np.zeros_like(t) for _ in range(5))
            for i in np.unique(idx):
                seg = self.segments[int(i)]
                sel = idx == i
                (f[sel], fd[sel], fdd[sel], fddd[sel]), ph[sel] = seg.evaluate(t[sel] - seg.t0)
                code[sel] = STATE_CODES[seg.state]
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
            a, ad, add, addd = derivative_product(env_on, gt)
        w, wd, wdd = 2 * np.pi * f, 2 * np.pi * fd, 2 * np.pi * fdd
        s, c = np.sin(ph), np.cos(ph)
        disp = a * s
        vel = ad * s + a * w * c
        acc = (add - a * w**2) * s + (2 * ad * w + a * wd) * c
        jerk = (addd - 3 * ad * w**2 - 3 * a * w * wd) * s + (3 * add * w - a * w**3 + 3 * ad * wd + a * wdd) * c
        if self.aborted_at_s is not None:
            code[t >= self.aborted_at_s] = STATE_CODES["abort"]
        code[t >= self.total_s] = STATE_CODES["done"]
        code[t < 0] = STATE_CODES["idle"]
        return BaseMotion(axis=self.axis, time_s=t, displacement=disp, velocity=vel, acceleration=acc,
                          frequency_hz=np.where(active, f, 0.0), amplitude=e * ref, phase_rad=ph,
                          state_code=code, unit=unit, jerk=jerk)

    def ramp_down(self, t_abort_s: float, duration_s: float = 0.5) -> SineProgramme:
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
class SineSweep(SineProgramme):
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
        check_axis_unit(axis, prof.unit)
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
        segs: list[FrequencySegment] = []
        t, ph = 0.0, 0.0
        for seg in (FrequencySegment("hold", 0.0, ramp_s, from_hz, from_hz, 0.0, 0.0, "ramp-up"),
                    FrequencySegment(kind, 0.0, t_sweep, from_hz, to_hz, rate, 0.0, "sweep"),
                    FrequencySegment("hold", 0.0, ramp_s, to_hz, to_hz, 0.0, 0.0, "ramp-down")):
            if seg.duration <= 0:
                continue
            seg = replace(seg, t0=t, phase0=ph)
            segs.append(seg)
            t, ph = t + seg.duration, seg.end_phase
        total = t
        return cls(axis=axis, profile=prof, segments=tuple(segs),
                   envelope=Envelope(ramp_s, total - ramp_s, ramp_s), total_s=total, from_hz=float(from_hz),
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
class SteppedSine(SineProgramme):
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
        check_axis_unit(axis, prof.unit)
        freqs = tuple(float(f) for f in np.atleast_1d(np.asarray(frequencies_hz, dtype=float)))
        if not freqs or any(not (f > 0 and math.isfinite(f)) for f in freqs):
            raise ExcitationError("stepped sine frequencies: need at least one positive frequency")
        if dwell_s <= 0 or settle_s < 0 or transition_s < 0 or ramp_s < 0:
            raise ExcitationError("stepped sine: dwell_s must be > 0; settle_s, transition_s, ramp_s ≥ 0")
        if transition_s > settle_s:
            raise ExcitationError(f"stepped sine transition_s {transition_s} s: must not exceed settle_s {settle_s} s")
        plan: list[FrequencySegment] = []
        if ramp_s > 0:
            plan.append(FrequencySegment("hold", 0, ramp_s, freqs[0], freqs[0], 0, 0, "ramp-up"))
        for i, f in enumerate(freqs):
            settle = settle_s
            if i > 0 and transition_s > 0 and freqs[i - 1] != f:
                plan.append(FrequencySegment("transition", 0, transition_s, freqs[i - 1], f, 0, 0, "settle"))
                settle = settle_s - transition_s
            if settle > 0:
                plan.append(FrequencySegment("hold", 0, settle, f, f, 0, 0, "settle"))
            plan.append(FrequencySegment("hold", 0, dwell_s, f, f, 0, 0, "dwell"))
        if ramp_s > 0:
            plan.append(FrequencySegment("hold", 0, ramp_s, freqs[-1], freqs[-1], 0, 0, "ramp-down"))
        segs: list[FrequencySegment] = []
        t, ph = 0.0, 0.0
        for seg in plan:
            seg = replace(seg, t0=t, phase0=ph)
            segs.append(seg)
            t, ph = t + seg.duration, seg.end_phase
        return cls(axis=axis, profile=prof, segments=tuple(segs),
                   envelope=Envelope(ramp_s, t - ramp_s, ramp_s), total_s=t, frequencies=freqs,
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


