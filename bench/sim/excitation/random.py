"""Gaussian random base acceleration with a given PSD, synthesised once on a time grid."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike

from bench.sim.excitation.base import STATE_CODES, BaseMotion, Envelope, Excitation, ExcitationError, FloatArray
from ident.dof import TRANSLATIONS
from ident.dynamics.synthesis import random_phase_signal
from ident.kinematics.frames import G0
from ident.model.psd import AccelerationPSD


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
    envelope: Envelope = field(default_factory=lambda: Envelope(0.0, math.inf, 0.0))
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
                   envelope=Envelope(ramp_s, n * dt - ramp_s, ramp_s))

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
        code = np.full(t.size, STATE_CODES["random"], dtype=np.uint8)
        code[t < self.envelope.ramp_up_s] = STATE_CODES["ramp-up"]
        code[t >= self.envelope.ramp_down_start_s] = STATE_CODES["ramp-down"]
        if self.aborted_at_s is not None:
            code[t >= self.aborted_at_s] = STATE_CODES["abort"]
        code[t >= self.total_s] = STATE_CODES["done"]
        code[t < 0] = STATE_CODES["idle"]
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

