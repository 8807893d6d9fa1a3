"""Exceptions of the CAN drivers: one class per way a device or the bus can fail.

All derive from :class:`drivers.errors.DriverError`, so ``isobench`` reports them on one line.
"""

from __future__ import annotations

from drivers.errors import DriverError


class CanError(DriverError):
    """A CAN protocol or bus failure."""


class BusError(CanError):
    """The bus could not be opened, or a frame could not be sent."""


class ProtocolError(CanError):
    """A frame does not match the DBC (unknown id, bad length, undecodable signal)."""


class InvalidSetpoint(CanError):
    """A command's parameters are malformed (not a limit question: e.g. a negative frequency)."""


class CommandTimeout(CanError):
    """A command was not acknowledged in time (after the configured retries).

    Attributes
    ----------
    device, command : str
    seq : int
        Sequence number of the last attempt.
    timeout_s : float
    """

    def __init__(self, device: str, command: str, seq: int, timeout_s: float, attempts: int) -> None:
        super().__init__(f"{device}: no acknowledgement of {command} (seq {seq}) within {timeout_s * 1e3:.0f} ms "
                         f"after {attempts} attempt{'s' if attempts != 1 else ''}")
        self.device, self.command, self.seq, self.timeout_s = device, command, seq, timeout_s


class CommandRejected(CanError):
    """A device answered a command with a NACK.

    Attributes
    ----------
    device, command : str
    reason : str
        The DBC's reason code name (e.g. ``OUT_OF_RANGE``, ``NOT_ENABLED``).
    detail : float
        The offending value or limit the device reported (0 when not applicable).
    """

    def __init__(self, device: str, command: str, seq: int, reason: str, detail: float) -> None:
        extra = f" (detail {detail:g})" if detail else ""
        super().__init__(f"{device}: {command} (seq {seq}) rejected: {reason}{extra}")
        self.device, self.command, self.seq, self.reason, self.detail = device, command, seq, reason, detail


class HeartbeatLost(CanError):
    """A device's heartbeat stopped for longer than the allowed number of periods."""

    def __init__(self, device: str, age_s: float, period_s: float) -> None:
        super().__init__(f"{device}: heartbeat lost (none for {age_s * 1e3:.0f} ms, period {period_s * 1e3:.0f} ms)")
        self.device, self.age_s, self.period_s = device, age_s, period_s


class DeviceAlarm(CanError):
    """A device raised an alarm of severity ABORT."""

    def __init__(self, device: str, code: str, value: float, limit: float) -> None:
        super().__init__(f"{device}: alarm {code} (value {value:g}, limit {limit:g})")
        self.device, self.code, self.value, self.limit = device, code, value, limit


class DeviceClosed(CanError):
    """A client was used after :meth:`close`."""
