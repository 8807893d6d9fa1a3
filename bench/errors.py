"""Exceptions raised by the bench.  Every user-facing failure derives from :class:`BenchError`."""

from __future__ import annotations


class BenchError(Exception):
    """A bench configuration, session or recording failure; the message is one line."""


class RecordingError(BenchError):
    """An MCAP file that cannot be read, or is not an isobench recording; the message names the file."""


class Undecided(BenchError):
    """Ended without a verdict (exit code 3): aborted, unstable, or data insufficient to decide."""


class SessionAborted(Undecided):
    """A bench run aborted by a device fault or by a unit that cannot stand; the message says why."""


class InsufficientData(Undecided):
    """Data too damaged or too sparse to decide (exit code 3: "unknown: insufficient data (why)")."""


class SessionInterrupted(KeyboardInterrupt):
    """A bench run ended by SIGINT or SIGTERM: its drives were stopped and its recording closed.

    A :class:`KeyboardInterrupt`, so whoever already handles Ctrl-C (a campaign, the command line)
    handles it; the message is one line (``interrupted (SIGTERM): …``).

    Parameters
    ----------
    signal_name : str
        ``SIGINT`` or ``SIGTERM``.
    message : str
        The whole one-line message (default ``interrupted (SIGNAL)``).
    """

    def __init__(self, signal_name: str, message: str | None = None) -> None:
        self.signal_name = signal_name
        self.recorded = False
        super().__init__(message or f"interrupted ({signal_name})")
