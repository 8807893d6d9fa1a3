"""Client of the tri-axial rotary stage controller (Rx, Ry, Rz): sinusoidal oscillation sweeps in degrees."""

from __future__ import annotations

from typing import Any

from drivers.can.device import Ack
from drivers.can.drive import DriveController
from drivers.can.errors import InvalidSetpoint
from drivers.can.network import CanNetwork
from drivers.can.protocol import Amplitude, parse_amplitude
from drivers.can.shaker import _finite_positive, axis_code, stepped_fields, sweep_fields

AXIS_NAMES = {"X": "X", "Y": "Y", "Z": "Z", "RX": "X", "RY": "Y", "RZ": "Z"}


class RotaryStage(DriveController):
    """The rotary stage on the bench bus (one axis oscillates at a time).

    Notes
    -----
    Status fields (recorded as device ``"stage"``): ``state``, ``axis`` (``Rx``/``Ry``/``Rz``),
    ``profile``, ``frequency_hz``, ``amplitude`` (deg), ``angle_x_deg``, ``angle_y_deg``,
    ``angle_z_deg``, ``rate_deg_s``, ``drive_level``, ``progress``, ``device_time_s``.
    """

    def __init__(self, network: CanNetwork, ack_timeout_s: float = 0.1, retries: int = 2,
                 heartbeat_period_s: float = 0.05) -> None:
        super().__init__(network, "stage", command_frame="STAGE_CMD", ack_frame="STAGE_ACK",
                         status_frame="STAGE_STATUS", heartbeat_frame="STAGE_HEARTBEAT",
                         alarm_frame="STAGE_ALARM", ack_timeout_s=ack_timeout_s, retries=retries,
                         heartbeat_period_s=heartbeat_period_s)

    def status_fields(self, signals: dict[str, Any]) -> dict[str, Any]:
        return {"state": signals["State"], "axis": "R" + str(signals["Axis"]).lower(), "profile": signals["Profile"],
                "frequency_hz": signals["FrequencyHz"], "amplitude": signals["Amplitude"],
                "angle_x_deg": signals["AngleX"], "angle_y_deg": signals["AngleY"],
                "angle_z_deg": signals["AngleZ"], "rate_deg_s": signals["Rate"],
                "drive_level": signals["DriveLevel"], "progress": signals["Progress"],
                "device_time_s": signals["Timestamp"] * 1e-6}

    @staticmethod
    def _degrees(amplitude: Amplitude | str | float) -> float:
        if isinstance(amplitude, int | float):
            amplitude = Amplitude(float(amplitude), "deg")
        a = parse_amplitude(amplitude) if isinstance(amplitude, str) else amplitude
        if a.unit != "deg":
            raise InvalidSetpoint(f"stage: amplitude {a} must be in deg")
        return a.value



    def set_abort_limits(self, angle_deg: float, rate_deg_s: float) -> Ack:
        """Device-side abort limits: angle (deg peak) and angular rate (deg/s peak)."""
        return self.command("SET_ABORT_LIMITS", AbortAngle=_finite_positive(self.device, "abort angle", angle_deg),
                            AbortRate=_finite_positive(self.device, "abort rate", rate_deg_s))

    def sine_sweep(self, axis: str, start_hz: float, stop_hz: float, rate_oct_per_min: float,
                   amplitude_deg: Amplitude | str | float, spacing: str = "log", ramp_s: float = 0.5) -> Ack:
        """Start a sinusoidal oscillation sweep about ``axis`` (``Rx``/``Ry``/``Rz``), amplitude in degrees."""
        fields = sweep_fields(self.device, start_hz, stop_hz, rate_oct_per_min, spacing, ramp_s)
        return self.command("SINE_SWEEP", Axis=axis_code(axis, AXIS_NAMES, self.device), Unit="DEG",
                            Amplitude=self._degrees(amplitude_deg), **fields)

    def stepped_sine(self, axis: str, start_hz: float, stop_hz: float, steps_per_octave: float,
                     amplitude_deg: Amplitude | str | float, dwell_s: float, settle_s: float = 0.5,
                     ramp_s: float = 0.5) -> Ack:
        """Start a stepped sinusoidal oscillation about ``axis``."""
        fields = stepped_fields(self.device, start_hz, stop_hz, steps_per_octave, dwell_s, settle_s, ramp_s)
        return self.command("STEPPED_SINE", Axis=axis_code(axis, AXIS_NAMES, self.device), Unit="DEG",
                            Amplitude=self._degrees(amplitude_deg), **fields)

