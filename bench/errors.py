"""Exceptions raised by the bench.  Every user-facing failure derives from :class:`BenchError`."""

from __future__ import annotations


class BenchError(Exception):
    """A bench configuration, session or recording failure; the message is one line."""


class RecordingError(BenchError):
    """An MCAP file that cannot be read, or is not an isobench recording; the message names the file."""


class InsufficientData(BenchError):
    """Data too damaged or too sparse to decide (exit code 3: "unknown: insufficient data (why)")."""
