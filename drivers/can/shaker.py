"""Client of the electrodynamic shaker controller (Tx, Ty, Tz): sine sweep, stepped sine, random."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from drivers.can.device import Ack
from drivers.can.drive import DriveController
from drivers.can.errors import InvalidSetpoint
from drivers.can.network import CanNetwork
from drivers.can.protocol import Amplitude, parse_amplitude

AXIS_NAMES = {"X": "X", "Y": "Y", "Z": "Z", "TX": "X", "TY": "Y", "TZ": "Z"}
SPACINGS = ("log", "linear")


def axis_code(axis: str, allowed: dict[str, str], device: str) -> str:
    """Map ``Tx``/``X`` (any case) to the DBC's axis name."""
    code = allowed.get(axis.upper())
    if code is None:
        raise InvalidSetpoint(f"{device}: axis {axis!r} not driven by this device")
    return code


def _finite_positive(device: str, name: str, value: float) -> float:
    v = float(value)
    if not (v > 0 and math.isfinite(v)):
        raise InvalidSetpoint(f"{device}: {name} must be positive and finite, got {value!r}")
    return v


def sweep_fields(device: str, start_hz: float, stop_hz: float, rate_oct_per_min: float, spacing: str,
                 ramp_s: float) -> dict[str, Any]:
    """Validated signals of a sine sweep command."""
    if spacing not in SPACINGS:
        raise InvalidSetpoint(f"{device}: sweep spacing {spacing!r}: expected log or linear")
    f0 = _finite_positive(device, "start frequency", start_hz)
    f1 = _finite_positive(device, "stop frequency", stop_hz)
    rate = _finite_positive(device, "sweep rate", rate_oct_per_min)
    if ramp_s < 0 or not math.isfinite(ramp_s):
        raise InvalidSetpoint(f"{device}: ramp time must be ≥ 0, got {ramp_s!r}")
    return {"FreqStart": f0, "FreqEnd": f1, "Rate": rate, "Spacing": spacing.upper(), "RampTime": float(ramp_s)}


def stepped_fields(device: str, start_hz: float, stop_hz: float, steps_per_octave: float, dwell_s: float,
                   settle_s: float, ramp_s: float) -> dict[str, Any]:
    """Validated signals of a stepped-sine command."""
    f0 = _finite_positive(device, "start frequency", start_hz)
    f1 = _finite_positive(device, "stop frequency", stop_hz)
    steps = _finite_positive(device, "steps per octave", steps_per_octave)
    dwell = _finite_positive(device, "dwell", dwell_s)
    if settle_s < 0 or ramp_s < 0 or not (math.isfinite(settle_s) and math.isfinite(ramp_s)):
        raise InvalidSetpoint(f"{device}: settle and ramp times must be ≥ 0")
    return {"FreqStart": f0, "FreqEnd": f1, "StepsPerOctave": steps, "Dwell": dwell, "Settle": float(settle_s),
            "RampTime": float(ramp_s)}


def psd_rms(frequencies_hz: Sequence[float], levels: Sequence[float]) -> float:
    """RMS of a breakpoint PSD interpolated log-log between its points (√(g²/Hz · Hz) → g)."""
    total = 0.0
    for (fa, la), (fb, lb) in zip(zip(frequencies_hz, levels, strict=True),
                                  zip(frequencies_hz[1:], levels[1:], strict=True), strict=False):
        if la <= 0 or lb <= 0:
            total += 0.5 * (la + lb) * (fb - fa)
            continue
        b = math.log(lb / la) / math.log(fb / fa)
        total += la * fa * math.log(fb / fa) if abs(b + 1) < 1e-12 else la * fa / (b + 1) * ((fb / fa) ** (b + 1) - 1)
    return math.sqrt(max(total, 0.0))


class ShakerController(DriveController):
    """The shaker controller on the bench bus.

    Parameters
    ----------
    network : CanNetwork
    ack_timeout_s, retries, heartbeat_period_s
        See :class:`~drivers.can.device.DeviceClient`.

    Notes
    -----
    Status fields (recorded as device ``"shaker"``): ``state``, ``axis`` (``Tx``/``Ty``/``Tz``),
    ``profile``, ``frequency_hz`` (instantaneous drive frequency), ``amplitude`` (drive amplitude in the
    command's unit), ``control_accel_g``, ``displacement_mm``, ``drive_level`` (0-1), ``progress`` (0-1),
    ``device_time_s``.
    """

    def __init__(self, network: CanNetwork, ack_timeout_s: float = 0.1, retries: int = 2,
                 heartbeat_period_s: float = 0.05) -> None:
        super().__init__(network, "shaker", command_frame="SHAKER_CMD", ack_frame="SHAKER_ACK",
                         status_frame="SHAKER_STATUS", heartbeat_frame="SHAKER_HEARTBEAT",
                         alarm_frame="SHAKER_ALARM", ack_timeout_s=ack_timeout_s, retries=retries,
                         heartbeat_period_s=heartbeat_period_s)

    def status_fields(self, signals: dict[str, Any]) -> dict[str, Any]:
        return {"state": signals["State"], "axis": "T" + str(signals["Axis"]).lower(), "profile": signals["Profile"],
                "frequency_hz": signals["FrequencyHz"], "amplitude": signals["Amplitude"],
                "control_accel_g": signals["ControlAccel"], "displacement_mm": signals["Displacement"],
                "drive_level": signals["DriveLevel"], "progress": signals["Progress"],
                "device_time_s": signals["Timestamp"] * 1e-6}

    @staticmethod
    def _amplitude(amplitude: Amplitude | str) -> Amplitude:
        a = parse_amplitude(amplitude) if isinstance(amplitude, str) else amplitude
        if a.unit not in ("g", "mm"):
            raise InvalidSetpoint(f"shaker: amplitude {a} must be in g or mm")
        return a



    def set_abort_limits(self, accel_g: float, displacement_mm: float) -> Ack:
        """Device-side abort limits: control acceleration (g peak) and table displacement (mm peak)."""
        return self.command("SET_ABORT_LIMITS",
                            AbortAccel=_finite_positive(self.device, "abort acceleration", accel_g),
                            AbortDisplacement=_finite_positive(self.device, "abort displacement", displacement_mm))

    def sine_sweep(self, axis: str, start_hz: float, stop_hz: float, rate_oct_per_min: float,
                   amplitude: Amplitude | str, spacing: str = "log", ramp_s: float = 0.5) -> Ack:
        """Start a sine sweep.

        Parameters
        ----------
        axis : str
            ``Tx``, ``Ty``, ``Tz`` (or ``X``, ``Y``, ``Z``).
        start_hz, stop_hz : float
            Sweep from / to (Hz); downward sweeps allowed.
        rate_oct_per_min : float
            Sweep rate (octaves per minute).  ``spacing="linear"`` keeps the duration of the log sweep
            of that rate, with the frequency linear in time.
        amplitude : Amplitude or str
            Peak drive amplitude in g or mm (``"0.5g"``, ``"2mm"``).
        ramp_s : float
            Amplitude ramp-up time at the start (s).
        """
        a = self._amplitude(amplitude)
        fields = sweep_fields(self.device, start_hz, stop_hz, rate_oct_per_min, spacing, ramp_s)
        return self.command("SINE_SWEEP", Axis=axis_code(axis, AXIS_NAMES, self.device), Unit=a.dbc_unit,
                            Amplitude=a.value, **fields)

    def stepped_sine(self, axis: str, start_hz: float, stop_hz: float, steps_per_octave: float,
                     amplitude: Amplitude | str, dwell_s: float, settle_s: float = 0.5, ramp_s: float = 0.5) -> Ack:
        """Start a stepped sine: ``steps_per_octave`` frequencies per octave, each settled then dwelt on."""
        a = self._amplitude(amplitude)
        fields = stepped_fields(self.device, start_hz, stop_hz, steps_per_octave, dwell_s, settle_s, ramp_s)
        return self.command("STEPPED_SINE", Axis=axis_code(axis, AXIS_NAMES, self.device), Unit=a.dbc_unit,
                            Amplitude=a.value, **fields)

    def random(self, axis: str, frequencies_hz: Sequence[float], psd_g2_per_hz: Sequence[float],
               duration_s: float, ramp_s: float = 1.0) -> Ack:
        """Upload a breakpoint acceleration PSD (g²/Hz) and start a random run of ``duration_s``."""
        f = [float(x) for x in frequencies_hz]
        p = [float(x) for x in psd_g2_per_hz]
        if len(f) != len(p) or not 2 <= len(f) <= 255:
            raise InvalidSetpoint("shaker: PSD needs 2-255 breakpoints with one level each")
        if any(not (b > a > 0) for a, b in zip(f, f[1:], strict=False)):
            raise InvalidSetpoint("shaker: PSD frequencies must be positive and increasing")
        if any(not (x >= 0 and math.isfinite(x)) for x in p):
            raise InvalidSetpoint("shaker: PSD levels must be ≥ 0 and finite")
        code = axis_code(axis, AXIS_NAMES, self.device)
        for i, (fi, pi) in enumerate(zip(f, p, strict=True)):
            self.command("PSD_POINT", PsdIndex=i, PsdCount=len(f), PsdFreq=fi, PsdLevel=pi)
        return self.command("RANDOM", Axis=code, Unit="G", Amplitude=psd_rms(f, p), PsdCount=len(f),
                            FreqStart=f[0], FreqEnd=f[-1],
                            Duration=_finite_positive(self.device, "duration", duration_s), RampTime=float(ramp_s))

