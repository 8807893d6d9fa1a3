"""What the shaker controller and the rotary stage controller share: the drive's life cycle."""

from __future__ import annotations

from collections.abc import Sequence

from drivers.can.device import Ack, DeviceClient


class DriveController(DeviceClient):
    """A device that drives the bench: enable, run, ramp down, abort, clear alarms, report its state.

    The commands are the same frames for the shaker and the stage (the DBC's common drive commands);
    subclasses add their excitations.
    """

    def enable(self) -> Ack:
        """Close the amplifier interlock / power the axes (state READY)."""
        return self.command("ENABLE")

    def disable(self) -> Ack:
        """Open the interlock / remove axis power (state DISABLED)."""
        return self.command("DISABLE")

    def stop(self, ramp_s: float = 0.5) -> Ack:
        """Controlled ramp-down of the drive over ``ramp_s`` (state RAMP_DOWN, then READY)."""
        return self.command("STOP", RampTime=float(ramp_s))

    def abort(self) -> Ack:
        """Fastest safe ramp-down (the controller's own minimum ramp)."""
        return self.command("ABORT")

    def clear_alarm(self) -> Ack:
        """Acknowledge latched alarms (FAULT → DISABLED)."""
        return self.command("CLEAR_ALARM")

    @property
    def state(self) -> str | None:
        """Last reported state (``READY``, ``RUNNING``, ``RAMP_DOWN``, ``DONE``, ``FAULT`` …)."""
        return self.status.get("state", self.heartbeat_state)

    def wait_state(self, states: Sequence[str], timeout_s: float) -> bool:
        """Poll until the reported state is one of ``states``; returns whether it happened in time."""
        return self.network.wait_until(lambda: self.state in states, timeout_s, poll_s=0.01)
