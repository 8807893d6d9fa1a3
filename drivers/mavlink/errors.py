"""Telemetry errors (subclasses of :class:`drivers.errors.DriverError`)."""

from __future__ import annotations

from drivers.errors import DriverError


class TelemetryError(DriverError):
    """A telemetry file or link cannot be used; the message names it."""


class TelemetryConfigError(TelemetryError):
    """A telemetry selection names a message, field or address that does not exist."""
