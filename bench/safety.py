"""The bench's safety supervisor: owned by the bench, not by the procedure or the caller.

It sits on the :class:`~drivers.can.network.CanNetwork` itself:

- as a **send guard**, it decodes every shaker / stage command frame before it leaves and refuses
  (:class:`SafetyRefusal`) any setpoint beyond the bench configuration's limits — frequency band, peak
  acceleration and peak displacement over the whole commanded band, angle and angular rate, device
  abort limits looser than the bench's — and any new drive after a trip;
- as a **poll hook**, it watches every device's heartbeat (lost after ``heartbeat_loss_periods``
  periods), the measured drive amplitudes against the abort limits and the devices' ABORT alarms,
  and on any of them ramps every drive down (``STOP`` with the configured ramp) and records why.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import can

from bench.config import BenchConfig
from bench.errors import BenchError
from drivers.can.device import Alarm, DeviceClient
from drivers.can.errors import CanError
from drivers.can.network import CanNetwork
from ident.kinematics.frames import G0

#: (bench time (s), kind, message) → None
EventSink = Callable[[float, str, str], None]

DRIVE_COMMANDS = ("SINE_SWEEP", "STEPPED_SINE", "RANDOM")
ALWAYS_ALLOWED = ("PING", "ENABLE", "DISABLE", "STOP", "ABORT", "CLEAR_ALARM")


class SafetyRefusal(BenchError):
    """A command refused by the safety supervisor (nothing was sent)."""


@dataclass(frozen=True)
class Trip:
    """Why and when the supervisor ramped the drives down."""

    time_s: float
    device: str
    reason: str


def shaker_peaks(unit: str, amplitude: float, f_lo_hz: float, f_hi_hz: float) -> tuple[float, float]:
    """Peak acceleration (g) and displacement (mm) of a sine at ``amplitude`` anywhere in [f_lo, f_hi].

    For a constant acceleration amplitude the displacement is largest at the lowest frequency; for a
    constant displacement the acceleration is largest at the highest.
    """
    if unit == "G":
        return amplitude, amplitude * G0 / (2 * math.pi * f_lo_hz) ** 2 * 1e3
    return amplitude * 1e-3 * (2 * math.pi * f_hi_hz) ** 2 / G0, amplitude


def stage_peaks(amplitude_deg: float, f_hi_hz: float) -> tuple[float, float]:
    """Peak angle (deg) and angular rate (deg/s) of an oscillation at ``amplitude_deg`` up to ``f_hi``."""
    return amplitude_deg, 2 * math.pi * f_hi_hz * amplitude_deg


class SafetySupervisor:
    """Guards the bench's commands and watches its devices.

    Parameters
    ----------
    config : BenchConfig
    network : CanNetwork
    drives : mapping
        ``"shaker"`` / ``"stage"`` → their clients (ramped down on a trip).
    watched : mapping
        Every device whose heartbeat is supervised (drives and sensor nodes), name → client.
    on_event : callable, optional
        Receives ``(time_s, kind, message)`` for refusals and trips (the session records them).
    """

    def __init__(self, config: BenchConfig, network: CanNetwork, drives: Mapping[str, DeviceClient],
                 watched: Mapping[str, DeviceClient], on_event: EventSink | None = None) -> None:
        self.config = config
        self.network = network
        self.drives = dict(drives)
        self.watched = dict(watched)
        self.on_event = on_event
        #: Latest time after a device's last heartbeat at which a lost heartbeat must have been acted on (s).
        self.max_reaction_s = 0.285
        self.trips: list[Trip] = []
        self.refusals: list[str] = []
        self.armed_at: float | None = None
        self._shaker_id = network.codec.frame_id("SHAKER_CMD")
        self._stage_id = network.codec.frame_id("STAGE_CMD")
        self._installed = False
        for client in {id(c): c for c in (*self.drives.values(), *self.watched.values())}.values():
            client.add_alarm_listener(self._on_alarm)
        self._pending_alarms: list[Alarm] = []

    # ------------------------------------------------------------------ wiring
    def install(self) -> None:
        """Put the guard and the watchdog on the network (once)."""
        if not self._installed:
            self.network.add_guard(self.check_frame)
            self.network.add_poll_hook(self.watch)
            self._installed = True

    def arm(self, now: float | None = None) -> None:
        """Start watching heartbeats (missing ones count from now)."""
        self.armed_at = self.network.clock.now() if now is None else now

    def disarm(self) -> None:
        """Stop watching heartbeats (e.g. while shutting down)."""
        self.armed_at = None

    @property
    def tripped(self) -> bool:
        return bool(self.trips)

    def _event(self, now: float, kind: str, message: str) -> None:
        if self.on_event is not None:
            self.on_event(now, kind, message)

    # ------------------------------------------------------------------ guard
    def _refuse(self, device: str, command: str, why: str) -> SafetyRefusal:
        msg = f"safety: {device} {command} refused: {why}"
        self.refusals.append(msg)
        self._event(self.network.clock.now(), "safety-refusal", msg)
        return SafetyRefusal(msg)

    def check_frame(self, message: can.Message) -> None:
        """Send guard: raise :class:`SafetyRefusal` for a command beyond the limits."""
        if message.arbitration_id == self._shaker_id:
            device = "shaker"
        elif message.arbitration_id == self._stage_id:
            device = "stage"
        else:
            return
        try:
            s = self.network.codec.decode(message).signals
        except CanError as exc:
            raise self._refuse(device, "frame", f"undecodable ({exc})") from None
        command = str(s["Command"])
        if command in ALWAYS_ALLOWED:
            return
        if command in DRIVE_COMMANDS and self.tripped:
            raise self._refuse(device, command, f"bench tripped ({self.trips[0].reason})")
        why = self._shaker_violation(command, s) if device == "shaker" else self._stage_violation(command, s)
        if why:
            raise self._refuse(device, command, why)

    @staticmethod
    def _finite(s: dict[str, Any], *keys: str) -> str | None:
        for k in keys:
            v = float(s[k])
            if not math.isfinite(v):
                return f"{k} is not finite"
        return None

    def _band(self, s: dict[str, Any], lo: float, hi: float) -> str | None:
        for k in ("FreqStart", "FreqEnd"):
            f = float(s[k])
            if not lo <= f <= hi:
                return f"{k} {f:g} Hz outside {lo:g}-{hi:g} Hz"
        return None

    def _shaker_violation(self, command: str, s: dict[str, Any]) -> str | None:
        cfg = self.config.shaker
        if cfg is None:
            return "this bench has no shaker"
        lim = cfg.limits
        bad = self._finite(s, "FreqStart", "FreqEnd", "Rate", "Amplitude", "AbortAccel", "AbortDisplacement",
                           "PsdFreq", "PsdLevel")
        if bad:
            return bad
        if command == "SET_ABORT_LIMITS":
            if not 0 < float(s["AbortAccel"]) <= cfg.abort_acceleration_g:
                return f"abort acceleration {float(s['AbortAccel']):g} g beyond {cfg.abort_acceleration_g:g} g"
            if not 0 < float(s["AbortDisplacement"]) <= cfg.abort_displacement_mm:
                return (f"abort displacement {float(s['AbortDisplacement']):g} mm beyond "
                        f"{cfg.abort_displacement_mm:g} mm")
            return None
        if command == "PSD_POINT":
            f = float(s["PsdFreq"])
            if not lim.frequency_min_hz <= f <= lim.frequency_max_hz:
                return f"PSD frequency {f:g} Hz outside {lim.frequency_min_hz:g}-{lim.frequency_max_hz:g} Hz"
            if float(s["PsdLevel"]) < 0:
                return "negative PSD level"
            return None
        if command not in DRIVE_COMMANDS:
            return f"unknown command {command}"
        axis = "T" + str(s["Axis"]).lower()
        if axis not in cfg.axes:
            return f"axis {axis} not enabled on this bench"
        bad = self._band(s, lim.frequency_min_hz, lim.frequency_max_hz)
        if bad:
            return bad
        amp = float(s["Amplitude"])
        unit = str(s["Unit"])
        if not amp > 0:
            return f"amplitude {amp:g} must be positive"
        f_lo, f_hi = sorted((float(s["FreqStart"]), float(s["FreqEnd"])))
        if command == "RANDOM":
            if unit != "G":
                return "random amplitude must be in g rms"
            peak = 3.0 * amp
            if peak > lim.acceleration_g:
                return f"random 3-sigma peak {peak:g} g beyond {lim.acceleration_g:g} g"
            return None
        if unit not in ("G", "MM"):
            return f"amplitude unit {unit} (expected G or MM)"
        if not float(s["Rate"]) > 0 and command == "SINE_SWEEP":
            return "sweep rate must be positive"
        acc, disp = shaker_peaks(unit, amp, f_lo, f_hi)
        if acc > lim.acceleration_g:
            return f"peak acceleration {acc:.4g} g beyond {lim.acceleration_g:g} g"
        if disp > lim.displacement_mm:
            return f"peak displacement {disp:.4g} mm beyond {lim.displacement_mm:g} mm"
        return None

    def _stage_violation(self, command: str, s: dict[str, Any]) -> str | None:
        cfg = self.config.stage
        if cfg is None:
            return "this bench has no rotary stage"
        lim = cfg.limits
        bad = self._finite(s, "FreqStart", "FreqEnd", "Rate", "Amplitude", "AbortAngle", "AbortRate")
        if bad:
            return bad
        if command == "SET_ABORT_LIMITS":
            if not 0 < float(s["AbortAngle"]) <= cfg.abort_angle_deg:
                return f"abort angle {float(s['AbortAngle']):g} deg beyond {cfg.abort_angle_deg:g} deg"
            if not 0 < float(s["AbortRate"]) <= cfg.abort_rate_deg_s:
                return f"abort rate {float(s['AbortRate']):g} deg/s beyond {cfg.abort_rate_deg_s:g} deg/s"
            return None
        if command not in ("SINE_SWEEP", "STEPPED_SINE"):
            return f"command {command} not supported by the stage"
        axis = "R" + str(s["Axis"]).lower()
        if axis not in cfg.axes:
            return f"axis {axis} not enabled on this bench"
        bad = self._band(s, lim.frequency_min_hz, lim.frequency_max_hz)
        if bad:
            return bad
        if str(s["Unit"]) != "DEG":
            return "stage amplitude must be in deg"
        amp = float(s["Amplitude"])
        if not amp > 0:
            return f"amplitude {amp:g} must be positive"
        ang, rate = stage_peaks(amp, max(float(s["FreqStart"]), float(s["FreqEnd"])))
        if ang > lim.angle_deg:
            return f"angle {ang:.4g} deg beyond {lim.angle_deg:g} deg"
        if rate > lim.rate_deg_s:
            return f"peak rate {rate:.4g} deg/s beyond {lim.rate_deg_s:g} deg/s"
        return None

    # ------------------------------------------------------------------ watchdog
    def _on_alarm(self, alarm: Alarm) -> None:
        self._pending_alarms.append(alarm)

    def watch(self, now: float) -> None:
        """Poll hook: heartbeats, abort limits, alarms → :meth:`trip`."""
        alarms, self._pending_alarms = self._pending_alarms, []
        for a in alarms:
            self._event(now, "alarm", f"{a.device}: {a.code} {'raised' if a.active else 'cleared'} "
                                      f"(value {a.value:g}, limit {a.limit:g}, {a.severity})")
            if a.active and a.severity == "ABORT":
                self.trip(now, a.device, f"{a.device} alarm {a.code} (value {a.value:g}, limit {a.limit:g})")
        if self.armed_at is not None:
            limit = self.config.timing.heartbeat_loss_periods
            first_deadline = float("inf")
            for name, client in self.watched.items():
                last = client.last_heartbeat_s
                ref = self.armed_at if last is None or last < self.armed_at else last
                age = now - ref
                allowed = limit * client.heartbeat_period_s
                if age > allowed:
                    self.trip(now, name, f"{name} heartbeat lost ({age * 1e3:.0f} ms without one)")
                else:
                    first_deadline = min(first_deadline, ref + max(allowed, self.max_reaction_s))
            wake = getattr(self.network.clock, "request_wakeup", None)
            if wake is not None and first_deadline < float("inf"):
                # a simulated clock advancing in large steps must look again before the ramp-down is due:
                # at the latest max_reaction_s after the last heartbeat (hence after the loss began)
                wake(first_deadline, "safety")
        self._check_abort_limits(now)

    def _check_abort_limits(self, now: float) -> None:
        sh = self.drives.get("shaker")
        if sh is not None and sh.status and self.config.shaker is not None:
            cfg = self.config.shaker
            acc = abs(float(sh.status.get("control_accel_g", 0.0)))
            disp = abs(float(sh.status.get("displacement_mm", 0.0)))
            if acc > cfg.abort_acceleration_g:
                self.trip(now, "shaker", f"shaker acceleration {acc:.3g} g beyond abort {cfg.abort_acceleration_g:g} g")
            if disp > cfg.abort_displacement_mm:
                self.trip(now, "shaker",
                          f"shaker displacement {disp:.3g} mm beyond abort {cfg.abort_displacement_mm:g} mm")
        st = self.drives.get("stage")
        if st is not None and st.status and self.config.stage is not None:
            cfg2 = self.config.stage
            ang = max(abs(float(st.status.get(k, 0.0))) for k in ("angle_x_deg", "angle_y_deg", "angle_z_deg"))
            rate = abs(float(st.status.get("rate_deg_s", 0.0)))
            if ang > cfg2.abort_angle_deg:
                self.trip(now, "stage", f"stage angle {ang:.3g} deg beyond abort {cfg2.abort_angle_deg:g} deg")
            if rate > cfg2.abort_rate_deg_s:
                self.trip(now, "stage", f"stage rate {rate:.3g} deg/s beyond abort {cfg2.abort_rate_deg_s:g} deg/s")

    def trip(self, now: float, device: str, reason: str) -> None:
        """Ramp every drive down and record ``reason`` (each device trips once until :meth:`reset`)."""
        if any(t.device == device for t in self.trips):
            return
        self.trips.append(Trip(now, device, reason))
        self._event(now, "safety-trip", f"ramp-down: {reason}")
        for name, client in self.drives.items():
            try:
                client.send_nowait("STOP", guarded=False, RampTime=self.config.safety.ramp_down_s)
            except CanError as exc:
                self._event(now, "safety-error", f"{name}: ramp-down command failed ({exc})")

    def reset(self) -> None:
        """Forget the trips (after the operator cleared their cause)."""
        self.trips.clear()
