"""The simulated drive controllers: the shaker (Tx, Ty, Tz) and the rotary stage (Rx, Ry, Rz).

A drive turns its commands into an :class:`~bench.sim.excitation.Excitation` of the base, reports
its state in status frames (full rate while driving, a tenth of it at rest), checks its own abort
limits on the plant grid and raises alarms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from bench.sim.devices.device import OK, CommandHandler, Reply, SimDevice
from bench.sim.excitation import (
    STATES,
    AmplitudeProfile,
    BaseMotion,
    Excitation,
    RandomExcitation,
    SineSweep,
    SteppedSine,
    step_frequencies,
)
from ident.kinematics.frames import G0
from ident.model.psd import AccelerationPSD

if TYPE_CHECKING:
    from bench.sim.devices.bench import SimulatedBench

FloatArray = NDArray[np.floating[Any]]

#: excitation state → DBC state
_STATE = {"idle": "READY", "ramp-up": "RAMP_UP", "sweep": "RUNNING", "settle": "RUNNING", "dwell": "RUNNING",
          "random": "RUNNING", "ramp-down": "RAMP_DOWN", "abort": "RAMP_DOWN", "done": "DONE"}

#: A device stops its drive when the host heartbeat is missing this long (s).
HOST_WATCHDOG_S = 0.5
#: Ramp-down time of an abort (s).
ABORT_RAMP_S = 0.05


@dataclass(frozen=True, slots=True)
class BaseTwists:
    """A drive's base motion about the reference point B on the plant grid.

    Attributes
    ----------
    twist, rate, accel, jerk : (n, 6) arrays
        Displacement (m, rad), velocity, acceleration and jerk; axis 0 the plant-grid instants, axis 1
        Tx, Ty, Tz, Rx, Ry, Rz.
    """

    twist: FloatArray
    rate: FloatArray
    accel: FloatArray
    jerk: FloatArray


def _take_motion(m: BaseMotion, idx: NDArray[np.intp]) -> BaseMotion:
    """The instants ``idx`` of a base motion."""
    changes: dict[str, Any] = {f.name: getattr(m, f.name)[idx] for f in fields(m)
                               if isinstance(getattr(m, f.name), np.ndarray)}
    return replace(m, **changes)


class SimDrive(SimDevice):
    """A controller that moves the base along / about one axis at a time."""

    axes: tuple[str, ...] = ()
    units: tuple[str, ...] = ()
    freq_range_hz = (0.1, 3000.0)
    max_amplitude: ClassVar[dict[str, float]] = {}
    dof_prefix = "T"
    #: The ``SET_ABORT_LIMITS`` signals of this drive (first: the one checked on the plant grid).
    abort_keys: tuple[str, str] = ("", "")

    def __init__(self, bench: SimulatedBench, name: str) -> None:
        super().__init__(bench, name)
        self.enabled = False
        self.fault = False
        self.exc: Excitation | None = None
        self.t_start = 0.0
        self.active_seq = 0
        self.abort_limits: tuple[float, float] | None = None
        self.status_period_s = 1.0 / bench.config.timing.status_rate_hz
        self._next_status = 0.0
        self.ramp_down_requested_s: float | None = None
        self.last_status: dict[str, Any] = {}
        self._grid_motion: tuple[float, BaseMotion] | None = None

    # ------------------------------------------------------------------ state
    def exc_state(self, t: float) -> str:
        if self.exc is None:
            return "idle"
        code = self.exc.motion(np.array([t - self.t_start])).state_code[0]
        return STATES[int(code)]

    def running(self, t: float) -> bool:
        """Whether an excitation is under way at bench time ``t``."""
        return self.exc is not None and t - self.t_start < self.exc.duration_s

    def state(self, t: float) -> str:
        if self.fault:
            return "FAULT"
        if not self.enabled:
            return "DISABLED"
        return _STATE[self.exc_state(t)] if self.exc is not None else "READY"

    def heartbeat_state(self, t: float) -> str:
        if self.last_status and not self.fault and self.enabled:
            return str(self.last_status["State"])
        return self.state(t)

    def ramp_down(self, t: float, ramp_s: float) -> None:
        """Controlled ramp-down of the present excitation from bench time ``t``."""
        if self.exc is not None and self.running(t):
            self.exc = self.exc.ramp_down(t - self.t_start, max(ramp_s, 1e-3))
            if self.ramp_down_requested_s is None:
                self.ramp_down_requested_s = t

    def raise_alarm(self, t: float, code: str, severity: str, value: float, limit: float) -> None:
        """Send an alarm frame; an ``ABORT`` one faults the drive and ramps it down."""
        axis = self.exc.axis[1].upper() if self.exc is not None else "X"
        self.send(t, self.alarm_frame, {"Timestamp": int(t * 1e6) & 0xFFFFFFFF, "Code": code,
                                        "Severity": severity, "Axis": axis, "Active": 1, "Value": value,
                                        "Limit": limit})
        self.bench.log(t, f"{self.name}: alarm {code} ({severity}) value {value:g} limit {limit:g}")
        if severity == "ABORT":
            self.fault = True
            self.ramp_down(t, ABORT_RAMP_S)

    # ------------------------------------------------------------------ command handlers
    def _axis(self, s: dict[str, Any]) -> str:
        return self.dof_prefix + str(s["Axis"]).lower()

    def _refuse_start(self, t: float) -> Reply | None:
        """Why no drive may start now (an active alarm, not enabled, already running), or None."""
        if self.fault:
            return Reply("ALARM_ACTIVE")
        if not self.enabled:
            return Reply("NOT_ENABLED")
        if self.running(t):
            return Reply("BUSY")
        return None

    def _check_start(self, s: dict[str, Any], t: float) -> Reply | None:
        refused = self._refuse_start(t)
        if refused is not None:
            return refused
        if str(s["Axis"]) not in ("X", "Y", "Z") or self._axis(s) not in self.axes:
            return Reply("BAD_AXIS")
        for k in ("FreqStart", "FreqEnd"):
            f = float(s[k])
            if not (self.freq_range_hz[0] <= f <= self.freq_range_hz[1]):
                return Reply("OUT_OF_RANGE", f)
        unit = str(s["Unit"])
        if unit not in self.units:
            return Reply("BAD_UNIT")
        amp = float(s["Amplitude"])
        if not (0 < amp <= self.max_amplitude[unit]) or not math.isfinite(amp):
            return Reply("OUT_OF_RANGE", amp)
        return None

    def _profile(self, s: dict[str, Any]) -> AmplitudeProfile:
        return AmplitudeProfile.constant(float(s["Amplitude"]), str(s["Unit"]).lower())

    def _start(self, exc: Excitation, s: dict[str, Any], t: float) -> Reply:
        # random excitations are defined on the plant grid: start on a grid instant
        dt = self.bench.plant.dt
        self.t_start = math.ceil(t / dt - 1e-9) * dt
        self.exc = exc
        self.active_seq = int(s["Seq"])
        self.ramp_down_requested_s = None
        self.bench.log(t, f"{self.name}: start {str(s['Command']).lower()} on {exc.axis} "
                          f"({exc.duration_s:.1f} s)")
        return OK

    def enable(self, s: dict[str, Any], t: float) -> Reply:
        """``ENABLE``: power the drive (refused while an alarm is active)."""
        if self.fault:
            return Reply("ALARM_ACTIVE")
        self.enabled = True
        return OK

    def disable(self, s: dict[str, Any], t: float) -> Reply:
        """``DISABLE``: power down (refused while driving)."""
        if self.running(t):
            return Reply("BUSY")
        self.enabled = False
        return OK

    def clear_alarm(self, s: dict[str, Any], t: float) -> Reply:
        """``CLEAR_ALARM``: leave FAULT for DISABLED."""
        self.fault = False
        self.enabled = False
        return OK

    def stop(self, s: dict[str, Any], t: float) -> Reply:
        """``STOP``: ramp down over the frame's ``RampTime`` (the abort ramp when not positive)."""
        ramp = float(s["RampTime"])
        self.ramp_down(t, ramp if ramp > 0 else ABORT_RAMP_S)
        return OK

    def abort(self, s: dict[str, Any], t: float) -> Reply:
        """``ABORT``: ramp down over :data:`ABORT_RAMP_S`."""
        self.ramp_down(t, ABORT_RAMP_S)
        return OK

    def set_abort_limits(self, s: dict[str, Any], t: float) -> Reply:
        """``SET_ABORT_LIMITS``: the device-side limits (:attr:`abort_keys`), both positive and finite."""
        a, b = (float(s[k]) for k in self.abort_keys)
        if not (a > 0 and b > 0 and math.isfinite(a) and math.isfinite(b)):
            return Reply("BAD_PARAMETER")
        self.abort_limits = (a, b)
        return OK

    def sine_sweep(self, s: dict[str, Any], t: float) -> Reply:
        """``SINE_SWEEP``: a log or linear sweep at ``Rate`` octaves per minute."""
        bad = self._check_start(s, t)
        if bad:
            return bad
        f0, f1, rate = float(s["FreqStart"]), float(s["FreqEnd"]), float(s["Rate"])
        if not rate > 0:
            return Reply("BAD_PARAMETER", rate)
        ramp = max(float(s["RampTime"]), 0.0)
        axis = self._axis(s)
        if str(s["Spacing"]) == "LOG":
            exc: Excitation = SineSweep.create(axis, f0, f1, self._profile(s), sweep="log",
                                               rate_oct_per_min=rate, ramp_s=ramp)
        else:
            duration = 60.0 * abs(math.log2(f1 / f0)) / rate
            hz_per_s = abs(f1 - f0) / duration if duration > 0 else 1.0
            exc = SineSweep.create(axis, f0, f1, self._profile(s), sweep="linear", rate_hz_per_s=hz_per_s,
                                   ramp_s=ramp)
        return self._start(exc, s, t)

    def stepped_sine(self, s: dict[str, Any], t: float) -> Reply:
        """``STEPPED_SINE``: ``StepsPerOctave`` dwells of ``Dwell`` s after ``Settle`` s each."""
        bad = self._check_start(s, t)
        if bad:
            return bad
        f0, f1, spo = float(s["FreqStart"]), float(s["FreqEnd"]), float(s["StepsPerOctave"])
        dwell, settle = float(s["Dwell"]), float(s["Settle"])
        if not (spo > 0 and dwell > 0 and settle >= 0):
            return Reply("BAD_PARAMETER")
        freqs = step_frequencies(f0, f1, spo)
        exc = SteppedSine.create(self._axis(s), freqs, self._profile(s), settle_s=settle, dwell_s=dwell,
                                 transition_s=min(0.2, settle), ramp_s=max(float(s["RampTime"]), 0.0))
        return self._start(exc, s, t)

    handlers: ClassVar[dict[str, CommandHandler]] = {
        "PING": SimDevice.ping, "ENABLE": enable, "DISABLE": disable, "CLEAR_ALARM": clear_alarm,
        "STOP": stop, "ABORT": abort, "SET_ABORT_LIMITS": set_abort_limits, "SINE_SWEEP": sine_sweep,
        "STEPPED_SINE": stepped_sine,
    }

    # ------------------------------------------------------------------ motion
    def base_motion(self, times: FloatArray) -> BaseTwists | None:
        """Base motion about B at plant-grid ``times`` (None when at rest)."""
        if self.exc is None or times.size == 0 or times[0] - self.t_start >= self.exc.duration_s:
            return None
        m = self.exc.motion(times - self.t_start)
        self._grid_motion = (float(times[0]), m)
        c = self.bench.stage_centre
        return BaseTwists(m.twist(c), m.twist_rate(c), m.twist_accel(c), m.twist_jerk(c))

    # ------------------------------------------------------------------ periodic
    def status_signals(self, t: float, m: Any, i: int) -> dict[str, Any]:
        """The status frame's signals at bench time ``t`` (instant ``i`` of motion ``m``, None at rest)."""
        raise NotImplementedError

    def periodic(self, t0: float, t1: float) -> None:
        """Send the heartbeats and status frames due in (t0, t1]."""
        self.heartbeats(t0, t1)
        times = []
        while self._next_status <= t1 + 1e-12:
            times.append(self._next_status)
            # full status rate while driving, a tenth of it at rest
            driving = self.exc is not None and self._next_status - self.t_start < self.exc.duration_s + 0.5
            self._next_status += self.status_period_s if driving else 10 * self.status_period_s
        if not times:
            return
        ts = np.array(times)
        m = None
        if self.exc is not None:
            grid = self._grid_motion
            if grid is not None:
                # status instants lie on the plant grid: reuse the motion computed for the plant
                idx = np.rint((ts - grid[0]) / self.bench.plant.dt).astype(np.intp)
                if idx.min() >= 0 and idx.max() < grid[1].time_s.size and \
                        np.allclose(grid[1].time_s[idx] + self.t_start, ts, atol=1e-9):
                    m = _take_motion(grid[1], idx)
            if m is None:
                m = self.exc.motion(ts - self.t_start)
        for i, tk in enumerate(times):
            self.last_status = self.status_signals(tk, m, i)
            self.send(tk, self.status_frame, self.last_status)

    def watch_host(self, t0: float, t1: float) -> None:
        """The host watchdog over the step (t0, t1]: a drive running when the host heartbeat (once seen) has
        been silent for :data:`HOST_WATCHDOG_S` raises ``HOST_HEARTBEAT_LOST`` and ramps down at that instant
        (a device's timer fires at its deadline, not at the end of the simulation step)."""
        hb = self.host_heartbeat_s
        if not self.bench.host_watchdog or hb is None or self.fault:
            return
        t_fire = max(hb + HOST_WATCHDOG_S, t0)
        if t_fire <= t1 and self.running(t_fire):
            self.raise_alarm(t_fire, "HOST_HEARTBEAT_LOST", "ABORT", t_fire - hb, HOST_WATCHDOG_S)

    def _common_status(self, t: float, m: Any, i: int) -> tuple[dict[str, Any], float, float]:
        if self.fault:
            state = "FAULT"
        elif not self.enabled:
            state = "DISABLED"
        elif m is None:
            state = "READY"
        else:
            state = _STATE[STATES[int(m.state_code[i])]]
        if m is None:
            f = amp = 0.0
            progress = 0.0
            axis = "X"
        else:
            f = float(m.frequency_hz[i])
            f = 0.0 if not math.isfinite(f) else f
            amp = float(m.amplitude[i])
            progress = min(1.0, max(0.0, (t - self.t_start) / self.exc.duration_s)) if self.exc else 0.0
            axis = self.exc.axis[1].upper() if self.exc else "X"
        ref = float(self.exc.profile.values[0]) if isinstance(self.exc, SineSweep | SteppedSine) else \
            (self.exc.rms_g if isinstance(self.exc, RandomExcitation) else 1.0)
        level = amp / ref if ref > 0 else 0.0
        sig = {"Timestamp": self.clock_us(t), "State": state, "Axis": axis,
               "Profile": self.profile_name(), "ActiveSeq": self.active_seq, "FrequencyHz": f, "Amplitude": amp,
               "DriveLevel": level, "Progress": progress}
        return sig, f, amp

    def profile_name(self) -> str:
        """The DBC ``Profile`` of the present excitation."""
        if isinstance(self.exc, SineSweep):
            return "SINE_SWEEP"
        if isinstance(self.exc, SteppedSine):
            return "STEPPED_SINE"
        if isinstance(self.exc, RandomExcitation):
            return "RANDOM"
        return "NONE"

    def check_limits(self, t: float, grid_t: FloatArray, motion: BaseTwists) -> None:
        """Device-side abort limits (checked on the plant grid)."""


class SimShaker(SimDrive):
    """The simulated shaker controller (Tx, Ty, Tz)."""

    command_frame, ack_frame = "SHAKER_CMD", "SHAKER_ACK"
    heartbeat_frame, status_frame, alarm_frame = "SHAKER_HEARTBEAT", "SHAKER_STATUS", "SHAKER_ALARM"
    sync_frame = "SHAKER_SYNC"
    units = ("G", "MM")
    freq_range_hz = (0.1, 3000.0)
    max_amplitude: ClassVar[dict[str, float]] = {"G": 50.0, "MM": 50.0}
    abort_keys = ("AbortAccel", "AbortDisplacement")
    dof_prefix = "T"

    def __init__(self, bench: SimulatedBench) -> None:
        super().__init__(bench, "shaker")
        self.axes = bench.config.shaker.axes if bench.config.shaker else ()
        self._psd: dict[int, tuple[float, float]] = {}

    def psd_point(self, s: dict[str, Any], t: float) -> Reply:
        """``PSD_POINT``: breakpoint ``PsdIndex`` of ``PsdCount`` of the random drive's PSD (0 starts anew)."""
        idx, n = int(s["PsdIndex"]), int(s["PsdCount"])
        if idx >= n:
            return Reply("BAD_PARAMETER", float(idx))
        if idx == 0:
            self._psd = {}
        self._psd[idx] = (float(s["PsdFreq"]), float(s["PsdLevel"]))
        return OK

    def random_drive(self, s: dict[str, Any], t: float) -> Reply:
        """``RANDOM``: random drive of ``Duration`` s shaped by the PSD points received."""
        refused = self._refuse_start(t)
        if refused is not None:
            return refused
        n = int(s["PsdCount"])
        if n < 2 or sorted(self._psd) != list(range(n)):
            return Reply("PSD_INCOMPLETE", float(len(self._psd)))
        axis = "T" + str(s["Axis"]).lower()
        if axis not in self.axes:
            return Reply("BAD_AXIS")
        f = np.array([self._psd[i][0] for i in range(n)])
        lv = np.array([self._psd[i][1] for i in range(n)])
        psd = AccelerationPSD(f, lv, axes=(axis,))
        exc = RandomExcitation.create(axis, psd, float(s["Duration"]), self.bench.plant.dt,
                                      ramp_s=max(float(s["RampTime"]), 0.0), seed=self.bench.seed)
        return self._start(exc, s, t)

    handlers: ClassVar[dict[str, CommandHandler]] = {
        **SimDrive.handlers, "PSD_POINT": psd_point, "RANDOM": random_drive}

    def status_signals(self, t: float, m: Any, i: int) -> dict[str, Any]:
        sig, f, amp = self._common_status(t, m, i)
        if m is None:
            acc_g = disp = 0.0
        else:
            unit = m.unit
            acc_g = amp if unit == "g" else amp * 1e-3 * (2 * math.pi * f) ** 2 / G0
            disp = float(m.displacement[i]) * 1e3
        sig.update(ControlAccel=acc_g, Displacement=disp)
        return sig

    def check_limits(self, t: float, grid_t: FloatArray, motion: BaseTwists) -> None:
        if self.abort_limits is None or self.fault:
            return
        acc_lim, disp_lim = self.abort_limits
        acc = float(np.abs(motion.accel[:, :3]).max()) / G0
        disp = float(np.abs(motion.twist[:, :3]).max()) * 1e3
        if disp > disp_lim:
            self.raise_alarm(t, "OVER_TRAVEL", "ABORT", disp, disp_lim)
        elif acc > acc_lim:
            self.raise_alarm(t, "OVER_ACCELERATION", "ABORT", acc, acc_lim)


class SimStage(SimDrive):
    """The simulated tri-axial rotary stage (Rx, Ry, Rz)."""

    command_frame, ack_frame = "STAGE_CMD", "STAGE_ACK"
    heartbeat_frame, status_frame, alarm_frame = "STAGE_HEARTBEAT", "STAGE_STATUS", "STAGE_ALARM"
    sync_frame = "STAGE_SYNC"
    units = ("DEG",)
    freq_range_hz = (0.01, 50.0)
    max_amplitude: ClassVar[dict[str, float]] = {"DEG": 15.0}
    abort_keys = ("AbortAngle", "AbortRate")
    dof_prefix = "R"

    def __init__(self, bench: SimulatedBench) -> None:
        super().__init__(bench, "stage")
        self.axes = bench.config.stage.axes if bench.config.stage else ()

    def status_signals(self, t: float, m: Any, i: int) -> dict[str, Any]:
        sig, _, _ = self._common_status(t, m, i)
        angles = [0.0, 0.0, 0.0]
        rate = 0.0
        if m is not None and self.exc is not None:
            j = "xyz".index(self.exc.axis[1])
            angles[j] = math.degrees(float(m.displacement[i]))
            rate = math.degrees(float(m.velocity[i]))
        sig.update(AngleX=angles[0], AngleY=angles[1], AngleZ=angles[2], Rate=rate)
        return sig

    def check_limits(self, t: float, grid_t: FloatArray, motion: BaseTwists) -> None:
        if self.abort_limits is None or self.fault:
            return
        ang_lim, _ = self.abort_limits
        ang = math.degrees(float(np.abs(motion.twist[:, 3:]).max()))
        if ang > ang_lim:
            self.raise_alarm(t, "OVER_ANGLE", "ABORT", ang, ang_lim)
