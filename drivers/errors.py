"""Exceptions raised by the drivers.  Every user-facing failure derives from :class:`DriverError`."""

from __future__ import annotations


class DriverError(Exception):
    """A device, bus or telemetry failure; the message is one line naming the device, frame or file."""
