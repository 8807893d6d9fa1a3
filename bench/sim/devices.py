"""Simulated bench devices: shaker, rotary stage and sensor nodes on a python-can virtual bus.

They are peers of the real devices: they answer the host's frames with exactly the frames of
``isobench.dbc`` (ACK / NACK with sequence numbers, status, heartbeats, alarms, streaming frames), so
the drivers run unchanged against them.  The base moves as the controllers command it
(:mod:`bench.sim.excitation`), the payload answers through the isolator model
(:class:`bench.sim.plant.IsolatorPlant`), and each sensor node samples its platform on its own
clock with noise, bias, saturation and the wire's quantisation.

:class:`SimulatedBench` is advanced with :meth:`SimulatedBench.advance_to` — by a
:class:`~bench.sim.clock.VirtualClock` (fast runs) or a :class:`~bench.sim.clock.RealTimeRunner`
(rehearsals); the code path is the same.  Faults (:mod:`bench.faults`) change the devices' behaviour.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace
from typing import Any

import can
import numpy as np
from can.interfaces.virtual import VirtualBus
from numpy.typing import NDArray

from bench.config import G0, BenchConfig, SensorConfig
from bench.faults import DeviceFault, Fault, FrameFault, SensorFault, TimedFault
from bench.sim.excitation import (
    STATES,
    AmplitudeProfile,
    BaseMotion,
    Excitation,
    ExcitationError,
    RandomExcitation,
    SineSweep,
    SteppedSine,
    step_frequencies,
)
from bench.sim.plant import IsolatorPlant
from bench.sim.sensors import SensorSpec, SimulatedSensor, base_platform_motion
from drivers.can.protocol import Codec
from drivers.can.stream_codec import StreamCodec
from ident.errors import InputError
from ident.model.formulation import system_matrices
from ident.model.isolator import Isolator
from ident.model.psd import AccelerationPSD

FloatArray = NDArray[np.floating[Any]]

#: excitation state → DBC state
_STATE = {"idle": "READY", "ramp-up": "RAMP_UP", "sweep": "RUNNING", "settle": "RUNNING", "dwell": "RUNNING",
          "random": "RUNNING", "ramp-down": "RAMP_DOWN", "abort": "RAMP_DOWN", "done": "DONE"}

#: Reaction time of a simulated device to a command (s).
COMMAND_LATENCY_S = 2e-4
#: A device stops its drive when the host heartbeat is missing this long (s).
HOST_WATCHDOG_S = 0.5
ABORT_RAMP_S = 0.05


def _take_motion(m: BaseMotion, idx: NDArray[np.intp]) -> BaseMotion:
    """The instants ``idx`` of a base motion."""
    changes: dict[str, Any] = {f.name: getattr(m, f.name)[idx] for f in fields(m)
                               if isinstance(getattr(m, f.name), np.ndarray)}
    return replace(m, **changes)


class _SenderBus(VirtualBus):
    """The devices' end of the virtual channel: hands each frame to the other ends without copying it.

    python-can's :class:`~can.interfaces.virtual.VirtualBus` deep-copies every frame for every receiver;
    the simulated devices never touch a frame after sending it, so the copy is skipped.  Receivers are
    ordinary ``can.Bus(interface="virtual")`` instances on the same channel.
    """

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._check_if_open()
        msg.channel = self.channel_id
        msg.is_rx = True
        for bus_queue in self.channel:
            if bus_queue is not self.queue:
                bus_queue.put(msg, block=True, timeout=timeout)

    def send_many(self, msgs: Sequence[can.Message]) -> None:
        """Send frames in order, handing them to each receiver's queue in one locked step."""
        self._check_if_open()
        for msg in msgs:
            msg.channel = self.channel_id
            msg.is_rx = True
        for bus_queue in self.channel:
            if bus_queue is self.queue:
                continue
            if bus_queue.maxsize > 0:   # bounded receiver: let the queue apply its policy frame by frame
                for msg in msgs:
                    bus_queue.put(msg)
                continue
            with bus_queue.not_empty:   # the queue's own lock (queue.Queue): same effect as n put() calls
                bus_queue.queue.extend(msgs)
                bus_queue.unfinished_tasks += len(msgs)
                bus_queue.not_empty.notify(len(msgs))


class _Device:
    """Common behaviour: command answers with sequence-number dedupe, heartbeats, status, silence."""

    command_frame = ""
    ack_frame = ""
    heartbeat_frame = ""
    status_frame = ""
    alarm_frame = ""

    def __init__(self, bench: SimulatedBench, name: str) -> None:
        self.bench = bench
        self.name = name
        self.codec = bench.codec
        self.heartbeat_period_s = bench.config.timing.heartbeat_period_s
        self.silent_from = math.inf
        self.no_heartbeat_from = math.inf
        self._last: tuple[int, bytes, dict[str, Any]] | None = None
        self._hb_counter = 0
        self._next_hb = 0.0
        self.host_heartbeat_s: float | None = None
        #: Every command frame this device accepted for execution: (bench time, signals).
        self.received: list[tuple[float, dict[str, Any]]] = []

    def silent(self, t: float) -> bool:
        return t >= self.silent_from

    def send(self, t: float, name: str, signals: dict[str, Any]) -> None:
        if not self.silent(t):
            self.bench.emit(self.codec.encode(name, signals, timestamp=t))

    # ------------------------------------------------------------------ commands
    def on_command(self, msg: can.Message, t: float) -> None:
        # a silent device has lost its transmitter: it still obeys what it receives but answers nothing
        try:
            s = self.codec.decode(msg).signals
        except Exception:
            return  # a real device ignores a frame it cannot read; the host times out
        data = bytes(msg.data)
        seq = int(s["Seq"])
        if self._last is not None and self._last[0] == seq and self._last[1] == data:
            self.send(t + COMMAND_LATENCY_S, self.ack_frame, self._last[2])  # retry: answer again, once executed
            return
        self.received.append((t, s))
        try:
            reason, detail = self.execute(str(s["Command"]), s, t)
        except (ExcitationError, InputError, ValueError) as exc:
            reason, detail = "BAD_PARAMETER", 0.0
            self.bench.log(t, f"{self.name}: {exc}")
        ack = {"Seq": seq, "Command": int(self.codec.message(self.command_frame)
                                          .get_signal_by_name("Command").conversion.choice_to_number(s["Command"]))
               if isinstance(s["Command"], str) else int(s["Command"]),
               "Result": "ACK" if reason == "NONE" else "NACK", "Reason": reason, "Detail": float(detail)}
        self._last = (seq, data, ack)
        self.send(t + COMMAND_LATENCY_S, self.ack_frame, ack)

    def execute(self, command: str, s: dict[str, Any], t: float) -> tuple[str, float]:
        raise NotImplementedError

    def on_host_heartbeat(self, t: float) -> None:
        self.host_heartbeat_s = t

    # ------------------------------------------------------------------ periodic
    def heartbeat_state(self, t: float) -> str:
        return "READY"

    def heartbeats(self, t0: float, t1: float) -> None:
        p = self.heartbeat_period_s
        while self._next_hb <= t1:
            tk = self._next_hb
            self._next_hb += p
            if tk < self.no_heartbeat_from and self.wants_heartbeat(tk):
                self._hb_counter = (self._hb_counter + 1) % 256
                self.send(tk, self.heartbeat_frame, {"State": self.heartbeat_state(tk), "Counter": self._hb_counter,
                                                     "Uptime": int(tk * 1e3) & 0xFFFFFFFF})

    def wants_heartbeat(self, t: float) -> bool:
        return True


# ============================================================================ drives
class _Drive(_Device):
    """A controller that moves the base along / about one axis at a time."""

    axes: tuple[str, ...] = ()
    units: tuple[str, ...] = ()
    freq_range_hz = (0.1, 3000.0)
    max_amplitude: dict[str, float] = {}
    dof_prefix = "T"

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
        axis = self.exc.axis[1].upper() if self.exc is not None else "X"
        self.send(t, self.alarm_frame, {"Timestamp": int(t * 1e6) & 0xFFFFFFFF, "Code": code,
                                        "Severity": severity, "Axis": axis, "Active": 1, "Value": value,
                                        "Limit": limit})
        self.bench.log(t, f"{self.name}: alarm {code} ({severity}) value {value:g} limit {limit:g}")
        if severity == "ABORT":
            self.fault = True
            self.ramp_down(t, ABORT_RAMP_S)

    # ------------------------------------------------------------------ commands
    def _check_start(self, s: dict[str, Any], t: float) -> tuple[str, float] | None:
        if self.fault:
            return "ALARM_ACTIVE", 0.0
        if not self.enabled:
            return "NOT_ENABLED", 0.0
        if self.running(t):
            return "BUSY", 0.0
        if str(s["Axis"]) not in ("X", "Y", "Z") or self.dof_prefix + str(s["Axis"]).lower() not in self.axes:
            return "BAD_AXIS", 0.0
        for k in ("FreqStart", "FreqEnd"):
            f = float(s[k])
            if not (self.freq_range_hz[0] <= f <= self.freq_range_hz[1]):
                return "OUT_OF_RANGE", f
        unit = str(s["Unit"])
        if unit not in self.units:
            return "BAD_UNIT", 0.0
        amp = float(s["Amplitude"])
        if not (0 < amp <= self.max_amplitude[unit]) or not math.isfinite(amp):
            return "OUT_OF_RANGE", amp
        return None

    def _profile(self, s: dict[str, Any]) -> AmplitudeProfile:
        return AmplitudeProfile.constant(float(s["Amplitude"]), str(s["Unit"]).lower())

    def _start(self, exc: Excitation, s: dict[str, Any], t: float) -> tuple[str, float]:
        # random excitations are defined on the plant grid: start on a grid instant
        dt = self.bench.plant.dt
        self.t_start = math.ceil(t / dt - 1e-9) * dt
        self.exc = exc
        self.active_seq = int(s["Seq"])
        self.ramp_down_requested_s = None
        self.bench.log(t, f"{self.name}: start {str(s['Command']).lower()} on {exc.axis} "
                          f"({exc.duration_s:.1f} s)")
        return "NONE", 0.0

    def execute(self, command: str, s: dict[str, Any], t: float) -> tuple[str, float]:
        axis = self.dof_prefix + str(s["Axis"]).lower()
        if command == "PING":
            return "NONE", 0.0
        if command == "ENABLE":
            if self.fault:
                return "ALARM_ACTIVE", 0.0
            self.enabled = True
            return "NONE", 0.0
        if command == "DISABLE":
            if self.running(t):
                return "BUSY", 0.0
            self.enabled = False
            return "NONE", 0.0
        if command == "CLEAR_ALARM":
            self.fault = False
            self.enabled = False
            return "NONE", 0.0
        if command in ("STOP", "ABORT"):
            ramp = float(s["RampTime"]) if command == "STOP" else ABORT_RAMP_S
            self.ramp_down(t, ramp if ramp > 0 else ABORT_RAMP_S)
            return "NONE", 0.0
        if command == "SET_ABORT_LIMITS":
            a, b = (float(s[k]) for k in self.abort_keys)
            if not (a > 0 and b > 0 and math.isfinite(a) and math.isfinite(b)):
                return "BAD_PARAMETER", 0.0
            self.abort_limits = (a, b)
            return "NONE", 0.0
        if command == "SINE_SWEEP":
            bad = self._check_start(s, t)
            if bad:
                return bad
            f0, f1, rate = float(s["FreqStart"]), float(s["FreqEnd"]), float(s["Rate"])
            if not rate > 0:
                return "BAD_PARAMETER", rate
            ramp = max(float(s["RampTime"]), 0.0)
            if str(s["Spacing"]) == "LOG":
                exc: Excitation = SineSweep.create(axis, f0, f1, self._profile(s), sweep="log",
                                                   rate_oct_per_min=rate, ramp_s=ramp)
            else:
                duration = 60.0 * abs(math.log2(f1 / f0)) / rate
                hz_per_s = abs(f1 - f0) / duration if duration > 0 else 1.0
                exc = SineSweep.create(axis, f0, f1, self._profile(s), sweep="linear", rate_hz_per_s=hz_per_s,
                                       ramp_s=ramp)
            return self._start(exc, s, t)
        if command == "STEPPED_SINE":
            bad = self._check_start(s, t)
            if bad:
                return bad
            f0, f1, spo = float(s["FreqStart"]), float(s["FreqEnd"]), float(s["StepsPerOctave"])
            dwell, settle = float(s["Dwell"]), float(s["Settle"])
            if not (spo > 0 and dwell > 0 and settle >= 0):
                return "BAD_PARAMETER", 0.0
            freqs = step_frequencies(f0, f1, spo)
            exc = SteppedSine.create(axis, freqs, self._profile(s), settle_s=settle, dwell_s=dwell,
                                     transition_s=min(0.2, settle), ramp_s=max(float(s["RampTime"]), 0.0))
            return self._start(exc, s, t)
        return self.execute_more(command, s, t)

    abort_keys: tuple[str, str] = ("", "")

    def execute_more(self, command: str, s: dict[str, Any], t: float) -> tuple[str, float]:
        return "UNKNOWN_COMMAND", 0.0

    # ------------------------------------------------------------------ motion
    def base_motion(self, times: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray] | None:
        """Base twist, rate, acceleration and jerk about B at plant-grid ``times`` (None when at rest)."""
        if self.exc is None or times.size == 0 or times[0] - self.t_start >= self.exc.duration_s:
            return None
        m = self.exc.motion(times - self.t_start)
        self._grid_motion = (float(times[0]), m)
        c = self.bench.stage_centre
        return m.twist(c), m.twist_rate(c), m.twist_accel(c), m.twist_jerk(c)

    # ------------------------------------------------------------------ periodic
    def status_signals(self, t: float, m: Any, i: int) -> dict[str, Any]:
        raise NotImplementedError

    def periodic(self, t0: float, t1: float) -> None:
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
        if self.bench.host_watchdog and self.host_heartbeat_s is not None and self.running(t1) \
                and t1 - self.host_heartbeat_s > HOST_WATCHDOG_S and not self.fault:
            self.raise_alarm(t1, "HOST_HEARTBEAT_LOST", "ABORT", t1 - self.host_heartbeat_s, HOST_WATCHDOG_S)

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
        sig = {"Timestamp": int(round(t * 1e6)) & 0xFFFFFFFF, "State": state, "Axis": axis,
               "Profile": self.profile_name(), "ActiveSeq": self.active_seq, "FrequencyHz": f, "Amplitude": amp,
               "DriveLevel": level, "Progress": progress}
        return sig, f, amp

    def profile_name(self) -> str:
        if isinstance(self.exc, SineSweep):
            return "SINE_SWEEP"
        if isinstance(self.exc, SteppedSine):
            return "STEPPED_SINE"
        if isinstance(self.exc, RandomExcitation):
            return "RANDOM"
        return "NONE"

    def check_limits(self, t: float, grid_t: FloatArray, x: FloatArray | None, a: FloatArray | None) -> None:
        """Device-side abort limits (checked on the plant grid)."""


class SimShaker(_Drive):
    """The simulated shaker controller (Tx, Ty, Tz)."""

    command_frame, ack_frame = "SHAKER_CMD", "SHAKER_ACK"
    heartbeat_frame, status_frame, alarm_frame = "SHAKER_HEARTBEAT", "SHAKER_STATUS", "SHAKER_ALARM"
    units = ("G", "MM")
    freq_range_hz = (0.1, 3000.0)
    max_amplitude = {"G": 50.0, "MM": 50.0}
    abort_keys = ("AbortAccel", "AbortDisplacement")
    dof_prefix = "T"

    def __init__(self, bench: SimulatedBench) -> None:
        super().__init__(bench, "shaker")
        self.axes = bench.config.shaker.axes if bench.config.shaker else ()
        self._psd: dict[int, tuple[float, float]] = {}

    def execute_more(self, command: str, s: dict[str, Any], t: float) -> tuple[str, float]:
        if command == "PSD_POINT":
            idx, n = int(s["PsdIndex"]), int(s["PsdCount"])
            if idx >= n:
                return "BAD_PARAMETER", float(idx)
            if idx == 0:
                self._psd = {}
            self._psd[idx] = (float(s["PsdFreq"]), float(s["PsdLevel"]))
            return "NONE", 0.0
        if command == "RANDOM":
            if self.fault:
                return "ALARM_ACTIVE", 0.0
            if not self.enabled:
                return "NOT_ENABLED", 0.0
            if self.running(t):
                return "BUSY", 0.0
            n = int(s["PsdCount"])
            if n < 2 or sorted(self._psd) != list(range(n)):
                return "PSD_INCOMPLETE", float(len(self._psd))
            axis = "T" + str(s["Axis"]).lower()
            if axis not in self.axes:
                return "BAD_AXIS", 0.0
            f = np.array([self._psd[i][0] for i in range(n)])
            lv = np.array([self._psd[i][1] for i in range(n)])
            psd = AccelerationPSD(f, lv, axes=(axis,))
            exc = RandomExcitation.create(axis, psd, float(s["Duration"]), self.bench.plant.dt,
                                          ramp_s=max(float(s["RampTime"]), 0.0), seed=self.bench.seed)
            return self._start(exc, s, t)
        return "UNKNOWN_COMMAND", 0.0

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

    def check_limits(self, t: float, grid_t: FloatArray, x: FloatArray | None, a: FloatArray | None) -> None:
        if self.abort_limits is None or x is None or a is None or self.fault:
            return
        acc_lim, disp_lim = self.abort_limits
        acc = float(np.abs(a[:, :3]).max()) / G0
        disp = float(np.abs(x[:, :3]).max()) * 1e3
        if disp > disp_lim:
            self.raise_alarm(t, "OVER_TRAVEL", "ABORT", disp, disp_lim)
        elif acc > acc_lim:
            self.raise_alarm(t, "OVER_ACCELERATION", "ABORT", acc, acc_lim)


class SimStage(_Drive):
    """The simulated tri-axial rotary stage (Rx, Ry, Rz)."""

    command_frame, ack_frame = "STAGE_CMD", "STAGE_ACK"
    heartbeat_frame, status_frame, alarm_frame = "STAGE_HEARTBEAT", "STAGE_STATUS", "STAGE_ALARM"
    units = ("DEG",)
    freq_range_hz = (0.01, 50.0)
    max_amplitude = {"DEG": 15.0}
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

    def check_limits(self, t: float, grid_t: FloatArray, x: FloatArray | None, a: FloatArray | None) -> None:
        if self.abort_limits is None or x is None or self.fault:
            return
        ang_lim, _ = self.abort_limits
        ang = math.degrees(float(np.abs(x[:, 3:]).max()))
        if ang > ang_lim:
            self.raise_alarm(t, "OVER_ANGLE", "ABORT", ang, ang_lim)


# ============================================================================ sensor nodes
class SimSensorNode(_Device):
    """A simulated accelerometer (and gyro) node: a :class:`~bench.sim.sensors.SimulatedSensor` on the bus.

    The sensor samples its platform on its own clock all the time; while streaming, the node numbers
    its samples from the last ``RESET_COUNTER`` and sends them in streaming frames stamped with its
    own clock.  The bench encodes the frames of all nodes together (:meth:`SimulatedBench._encode_frames`).
    """

    command_frame = "SENSOR_CMD"

    def __init__(self, bench: SimulatedBench, cfg: SensorConfig, seed: int) -> None:
        super().__init__(bench, cfg.name)
        self.cfg = cfg
        n = cfg.node
        self.ack_frame, self.heartbeat_frame = f"SENSOR_ACK_{n}", f"SENSOR_HEARTBEAT_{n}"
        self.status_frame, self.alarm_frame = f"SENSOR_STATUS_{n}", f"SENSOR_ALARM_{n}"
        self.stream = StreamCodec.for_node(n, cfg.gyro, bench.codec.db)
        self.spf = self.stream.samples_per_frame
        self.fs = cfg.sample_rate_hz
        self.period_us = 1e6 / self.fs
        half_band = math.sqrt(self.fs / 2.0)
        acc_fs = min(cfg.accel_range_g * G0, self.stream.accel_range)
        gyr_fs = min(math.radians(cfg.gyro_range_deg_s), self.stream.gyro_range or math.inf)
        self.sensor = SimulatedSensor(SensorSpec(
            name=cfg.name, platform="payload" if cfg.platform == "payload" else "base",
            position_m=np.asarray(cfg.position_m, dtype=np.float64),
            orientation=np.asarray(cfg.orientation, dtype=np.float64),
            sample_rate_hz=self.fs, accel=True, gyro=cfg.gyro,
            accel_noise_density=cfg.accel_noise_m_s2 / half_band, gyro_noise_density=cfg.gyro_noise_rad_s / half_band,
            accel_bias=np.asarray(cfg.accel_bias_m_s2, dtype=np.float64),
            gyro_bias=np.asarray(cfg.gyro_bias_rad_s, dtype=np.float64),
            accel_lsb=self.stream.accel_scale, gyro_lsb=self.stream.gyro_scale or 0.0,
            accel_full_scale=acc_fs, gyro_full_scale=gyr_fs, clock_ppm=cfg.clock_ppm, seed=seed))
        # largest readings after quantisation: a sample at these values is saturated
        self.accel_range = math.floor(acc_fs / self.stream.accel_scale) * self.stream.accel_scale
        gl = self.stream.gyro_scale or 0.0
        self.gyro_range = math.floor(gyr_fs / gl) * gl if gl and math.isfinite(gyr_fs) else gyr_fs
        self.streaming = False
        self.stream_from_s = math.inf   # bench time from which samples are streamed
        self.reset_k = 0                # sample index that carries counter 0
        self._reset_pending = False
        self._c: NDArray[np.int64] = np.zeros(0, dtype=np.int64)
        self._tau: FloatArray = np.zeros(0)
        self._tb: FloatArray = np.zeros(0)
        self._a: FloatArray = np.zeros((0, 3))
        self._g: FloatArray = np.zeros((0, 3))
        self.frames_sent = 0
        self.flags_latched = 0
        self._next_status = 0.0
        self._last_sat_alarm = -math.inf
        self.status_period_s = 1.0

    def wants_heartbeat(self, t: float) -> bool:
        return not self.streaming  # a streaming node's frames are its heartbeat

    def heartbeat_state(self, t: float) -> str:
        return "STREAMING" if self.streaming else "IDLE"

    def on_command(self, msg: can.Message, t: float) -> None:
        if len(msg.data) >= 3 and msg.data[2] == self.cfg.node:   # Target (byte 2)
            super().on_command(msg, t)

    def execute(self, command: str, s: dict[str, Any], t: float) -> tuple[str, float]:
        if command == "PING":
            return "NONE", 0.0
        if command == "RESET_COUNTER":
            self._reset_pending = True   # the next sample streamed carries counter 0
            self._clear()
            return "NONE", 0.0
        if command == "START_STREAM":
            if not self.streaming:
                self.stream_from_s = t
            self.streaming = True
            return "NONE", 0.0
        if command == "STOP_STREAM":
            if self.streaming and self._c.size:
                self.bench.flush_partial(self)
            self.streaming = False
            self.stream_from_s = math.inf
            return "NONE", 0.0
        return "UNKNOWN_COMMAND", 0.0

    def _clear(self) -> None:
        self._c = np.zeros(0, dtype=np.int64)
        self._tau = np.zeros(0)
        self._tb = np.zeros(0)
        self._a = np.zeros((0, 3))
        self._g = np.zeros((0, 3))

    def sample(self, motion: Any) -> None:
        """Let the sensor sample ``motion`` (platform motion on the plant grid); keep what is streamed."""
        block = self.sensor.sample(motion)
        if not self.streaming or len(block) == 0:
            return
        tb = self.sensor.bench_time_of(block.counter)
        keep = tb > self.stream_from_s
        if self._reset_pending and keep.any():
            self.reset_k = int(block.counter[np.argmax(keep)])
            self._reset_pending = False
        keep &= block.counter >= self.reset_k
        if not keep.all():
            if not keep.any():
                return
            sel = np.flatnonzero(keep)
        else:
            sel = slice(None)  # type: ignore[assignment]
        assert block.accel is not None
        self._c = np.concatenate([self._c, block.counter[sel] - self.reset_k])
        self._tau = np.concatenate([self._tau, block.time_s[sel]])
        self._tb = np.concatenate([self._tb, tb[sel]])
        self._a = np.vstack([self._a, block.accel[sel]])
        if block.gyro is not None:
            self._g = np.vstack([self._g, block.gyro[sel]])

    def take(self, partial: bool = False) -> tuple[Any, ...] | None:
        """Remove the buffered full frames (or everything, as one short frame, when ``partial``).

        Returns (first counters (F,), node timestamps µs (F,), accel (F, S, 3), gyro or None,
        nsamples (F,), bench send times (F,)) or None.
        """
        s = self.spf
        n = self._c.size if partial else (self._c.size // s) * s
        if n == 0:
            return None
        per = n if partial else s
        nf = n // per
        acc = np.zeros((nf, s, 3))
        acc[:, :per] = self._a[:n].reshape(nf, per, 3)
        gy = None
        if self.cfg.gyro:
            gy = np.zeros((nf, s, 3))
            gy[:, :per] = self._g[:n].reshape(nf, per, 3)
        first = np.arange(nf) * per
        tau_us = np.rint(self._tau[first] * 1e6).astype(np.int64)
        t_send = self._tb[first + per - 1] + 5e-5   # sent just after its last sample
        out = (self._c[first], tau_us, acc, gy, np.full(nf, per), t_send)
        self._c, self._tau, self._tb, self._a = self._c[n:], self._tau[n:], self._tb[n:], self._a[n:]
        if self.cfg.gyro:
            self._g = self._g[n:]
        return out

    def note_flags(self, flags: NDArray[np.int64], t_frames: FloatArray) -> None:
        self.frames_sent += flags.size
        f = int(np.bitwise_or.reduce(flags)) if flags.size else 0
        self.flags_latched |= f
        if f and t_frames[-1] - self._last_sat_alarm > 1.0:
            self._last_sat_alarm = float(t_frames[-1])
            self.send(float(t_frames[-1]), self.alarm_frame, {
                "Timestamp": int(t_frames[-1] * 1e6) & 0xFFFFFFFF, "Code": "SENSOR_SATURATION",
                "Severity": "WARNING", "Axis": "X", "Active": 1, "Value": self.accel_range / G0,
                "Limit": self.accel_range / G0})

    def periodic(self, t0: float, t1: float) -> None:
        self.heartbeats(t0, t1)
        while self._next_status <= t1 + 1e-12:
            tk = self._next_status
            self._next_status += self.status_period_s
            self.send(tk, self.status_frame, {"Timestamp": int(round(float(self.sensor.node_time_of(0) + tk)
                                                                     * 1e6)) & 0xFFFFFFFF,
                                              "State": "STREAMING" if self.streaming else "IDLE",
                                              "Flags": self.flags_latched, "Temperature": 25,
                                              "SampleRate": self.fs, "FramesSent": self.frames_sent & 0xFFFFFFFF})
            self.flags_latched = 0


# ============================================================================ the bench
@dataclass(frozen=True)
class SimTruth:
    """What the simulation really did (stored in the recording's ``sim`` metadata)."""

    formulation: str
    leg_stiffness: list[float]
    leg_damping: list[float]
    faults: list[str]
    seed: int
    plant_rate_hz: float

    def as_json(self) -> dict[str, Any]:
        return {"formulation": self.formulation, "leg_stiffness": self.leg_stiffness,
                "leg_damping": self.leg_damping, "faults": self.faults, "seed": self.seed,
                "plant_rate_hz": self.plant_rate_hz}


class SimulatedBench:
    """The simulated devices of a bench, answering on a python-can virtual bus.

    Parameters
    ----------
    config : BenchConfig
        The bench (its ``bus.channel`` names the virtual channel; the interface must be ``virtual``).
    isolator : Isolator
        The isolator simulated, leg faults already applied (:func:`bench.faults.apply_leg_faults`).
    faults : sequence of Fault
        Device, frame and sensor faults to inject (leg faults are ignored here).
    seed : int
        Seed of every random choice (noise, frame faults, random drive).
    channel : str, optional
        Virtual channel (default the configuration's).
    host_watchdog : bool
        Devices stop their drive when the host heartbeat (once seen) stops for 0.5 s.
    """

    def __init__(self, config: BenchConfig, isolator: Isolator, faults: Sequence[Fault] = (), seed: int = 0,
                 channel: str | None = None, host_watchdog: bool = True) -> None:
        self.config = config
        self.isolator = isolator
        self.faults = list(faults)
        self.seed = int(seed)
        self.codec = Codec()
        self.host_watchdog = host_watchdog
        rng = np.random.default_rng(seed)
        self.rng = np.random.default_rng(rng.integers(2**63))
        self.channel = channel or config.bus.channel
        self.bus = _SenderBus(channel=self.channel, preserve_timestamps=True, protocol=can.CanProtocol.CAN_FD)
        sm = system_matrices(isolator, config.sim.formulation)
        self.matrices = sm
        self.plant = IsolatorPlant(sm, 1.0 / config.sim.plant_rate_hz, height_m=isolator.layout.height)
        self.stage_centre = config.stage.centre_m if config.stage is not None else np.zeros(3)
        self.shaker = SimShaker(self) if config.shaker is not None else None
        self.stage = SimStage(self) if config.stage is not None else None
        self.drives: list[_Drive] = [d for d in (self.shaker, self.stage) if d is not None]
        self.nodes = [SimSensorNode(self, s, int(rng.integers(2**31))) for s in config.sensors]
        self.devices: dict[str, _Device] = {d.name: d for d in (*self.drives, *self.nodes)}
        self.t = 0.0
        self.events: list[tuple[float, str]] = []
        self._out: list[can.Message] = []
        self._delayed: list[tuple[float, int, can.Message]] = []
        self._delay_seq = 0
        self.frame_faults = [f for f in self.faults if isinstance(f, FrameFault)]
        self._over_travel = sorted(f.time_s for f in self.faults if isinstance(f, TimedFault))
        for f in self.faults:
            if isinstance(f, DeviceFault):
                dev = self.devices.get(f.device)
                if dev is None:
                    raise InputError(f"fault {f.spec!r}: no device called {f.device!r} on bench {config.name} "
                                     f"(devices: {', '.join(self.devices)})")
                if f.kind == "silent":
                    dev.silent_from = f.time_s
                else:
                    dev.no_heartbeat_from = f.time_s
            elif isinstance(f, SensorFault):
                node = next((n for n in self.nodes if n.name == f.sensor), None)
                if node is None:
                    raise InputError(f"fault {f.spec!r}: no sensor called {f.sensor!r}")
                node.sensor.force_saturation(True)
        self._routes: dict[int, list[_Device]] = {}
        for d in self.devices.values():
            self._routes.setdefault(self.codec.frame_id(d.command_frame), []).append(d)
        self._host_hb_id = self.codec.frame_id("HOST_HEARTBEAT")
        self.frames_dropped = self.frames_duplicated = self.frames_delayed = self.frames_corrupted = 0
        self.closed = False

    # ------------------------------------------------------------------ truth
    def truth(self) -> SimTruth:
        iso = self.isolator
        return SimTruth(self.config.sim.formulation, iso.effective_stiffness().tolist(),
                        iso.effective_damping().tolist(), [f.spec for f in self.faults], self.seed,
                        self.config.sim.plant_rate_hz)

    def log(self, t: float, message: str) -> None:
        self.events.append((t, message))

    # ------------------------------------------------------------------ output
    def emit(self, msg: can.Message) -> None:
        self._out.append(msg)

    def emit_stream(self, node: SimSensorNode, msg: can.Message) -> None:
        # a streaming node's frames are its heartbeat: no-heartbeat stops them too
        if node.silent(msg.timestamp) or msg.timestamp >= node.no_heartbeat_from:
            return
        for f in self.frame_faults:
            if self.rng.random() >= f.probability:
                continue
            if f.kind == "drop-frames":
                self.frames_dropped += 1
                return
            if f.kind == "duplicate-frames":
                self.frames_duplicated += 1
                self._out.append(can.Message(arbitration_id=msg.arbitration_id, data=bytes(msg.data), is_fd=True,
                                             bitrate_switch=True, is_extended_id=False,
                                             timestamp=msg.timestamp + 1e-5))
            elif f.kind == "delay-frames":
                self.frames_delayed += 1
                msg.timestamp += f.delay_s
                self._delay_seq += 1
                heapq.heappush(self._delayed, (msg.timestamp, self._delay_seq, msg))
                return
            elif f.kind == "corrupt-frames":
                self.frames_corrupted += 1
                data = bytearray(msg.data)
                bit = int(self.rng.integers(len(data) * 8))
                data[bit // 8] ^= 1 << (bit % 8)
                msg.data = data
        self._out.append(msg)

    def _flush(self, t: float) -> None:
        while self._delayed and self._delayed[0][0] <= t:
            self._out.append(heapq.heappop(self._delayed)[2])
        if not self._out:
            return
        out = sorted(self._out, key=lambda m: m.timestamp)
        self._out = []
        self.bus.send_many(out)

    # ------------------------------------------------------------------ stepping
    def _receive(self, t: float) -> None:
        while True:
            m = self.bus.recv(0.0)
            if m is None:
                return
            if m.arbitration_id == self._host_hb_id:
                for d in self.devices.values():
                    d.on_host_heartbeat(t)
                continue
            for d in self._routes.get(m.arbitration_id, ()):
                d.on_command(m, t)

    def advance_to(self, t: float) -> None:
        """Simulate up to bench time ``t`` (s): answer commands, move the plant, send every frame due."""
        if self.closed or t <= self.t:
            return
        t0 = self.t
        self._receive(t0)
        for ot in self._over_travel:
            if t0 <= ot < t:
                drive = next((d for d in self.drives if d.running(ot)), self.shaker or self.stage)
                if drive is not None:
                    lim = drive.abort_limits[1] if drive.abort_limits else 0.0
                    drive.raise_alarm(ot, "OVER_TRAVEL", "ABORT", lim * 1.05 if lim else 1.0, lim)
        self._step_plant(t)
        for d in self.drives:
            d.periodic(t0, t)
        for n in self.nodes:
            n.periodic(t0, t)
        self.t = t
        self._flush(t)

    def _step_plant(self, t: float) -> None:
        plant = self.plant
        dt = plant.dt
        k_end = int(math.floor(t / dt + 1e-9))
        n = k_end - plant.steps
        if n <= 0:
            return
        grid_t = (plant.steps + 1 + np.arange(n)) * dt
        xb = np.zeros((n, 6))
        vb = np.zeros((n, 6))
        ab = np.zeros((n, 6))
        jb = np.zeros((n, 6))
        for d in self.drives:
            mot = d.base_motion(grid_t)
            if mot is not None:
                xb += mot[0]
                vb += mot[1]
                ab += mot[2]
                jb += mot[3]
                d.check_limits(float(grid_t[-1]), grid_t, mot[0], mot[2])
        resp = plant.advance(plant.base_input(xb), plant.base_input(vb), plant.base_input(ab))
        pay = plant.payload_about_centre(resp)
        assert pay.jerk is not None
        base = base_platform_motion(grid_t, xb, vb, ab, jb)
        for node in self.nodes:
            node.sample(pay if node.cfg.platform == "payload" else base)
        self._encode_frames(self.nodes, partial=False)

    def flush_partial(self, node: SimSensorNode) -> None:
        """Send what ``node`` has buffered as full frames, then the rest as one short frame."""
        self._encode_frames([node], partial=False)
        self._encode_frames([node], partial=True)

    def _encode_frames(self, nodes: Sequence[SimSensorNode], partial: bool) -> None:
        """Encode the buffered frames of ``nodes``, one vectorised call per frame layout."""
        for gyro in (False, True):
            parts = []
            for node in nodes:
                if node.cfg.gyro != gyro:
                    continue
                got = node.take(partial)
                if got is not None:
                    parts.append((node, got))
            if not parts:
                continue
            codec = parts[0][0].stream
            counter = np.concatenate([p[1][0] for p in parts])
            tau = np.concatenate([p[1][1] for p in parts])
            acc = np.concatenate([p[1][2] for p in parts])
            gy = np.concatenate([p[1][3] for p in parts]) if gyro else None
            ns = np.concatenate([p[1][4] for p in parts])
            t_send = np.concatenate([p[1][5] for p in parts])
            period = np.concatenate([np.full(p[1][0].size, p[0].period_us) for p in parts])
            rng_a = np.concatenate([np.full(p[1][0].size, p[0].accel_range) for p in parts])
            valid = np.arange(codec.samples_per_frame)[None, :] < ns[:, None]
            sat = ((np.abs(acc) >= rng_a[:, None, None] * (1 - 1e-9)) & valid[:, :, None]).any(axis=1)
            flags = sat @ np.array([1, 2, 4])
            if gy is not None:
                rng_g = np.concatenate([np.full(p[1][0].size, p[0].gyro_range) for p in parts])
                sat_g = ((np.abs(gy) >= rng_g[:, None, None] * (1 - 1e-9)) & valid[:, :, None]).any(axis=1)
                flags = flags | (sat_g @ np.array([8, 16, 32]))
            data = codec.encode(counter, tau, period, acc, gy, nsamples=ns, flags=flags)
            raw = data.tobytes()
            L = codec.length
            ts = t_send.tolist()
            i = 0
            Message = can.Message
            for node, got in parts:
                fid = node.stream.frame_id
                nf = got[0].size
                msgs = [Message(arbitration_id=fid, data=raw[j * L:(j + 1) * L], is_fd=True, bitrate_switch=True,
                                is_extended_id=False, timestamp=ts[j]) for j in range(i, i + nf)]
                if self.frame_faults or ts[i + nf - 1] >= min(node.silent_from, node.no_heartbeat_from):
                    for m in msgs:
                        self.emit_stream(node, m)
                else:
                    self._out.extend(msgs)
                node.note_flags(flags[i:i + nf], t_send[i:i + nf])
                i += nf

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        """Disconnect from the virtual bus (idempotent)."""
        if self.closed:
            return
        self.closed = True
        self.bus.shutdown()

    def __enter__(self) -> SimulatedBench:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
