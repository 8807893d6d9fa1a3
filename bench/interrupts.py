"""SIGINT and SIGTERM during a bench run: noted, then acted on where the run can stop in order.

A signal that raised wherever it landed could cut the recorder in the middle of a chunk or leave a
drive running.  :class:`InterruptGuard` turns both signals into a flag while a run holds the bus;
the run's poll hook (:meth:`InterruptGuard.check`) raises :class:`~bench.errors.SessionInterrupted`
at the next poll of the bus — between frames, never inside a write — and the run then ramps its
drives down, closes its recording and re-raises.  While it does (:meth:`InterruptGuard.hold`), a
second signal raises at once: the operator insists.  A signal ignored when the run starts (a job
started in the background of a shell has SIGINT ignored) stays ignored; off the main thread no
handler can be installed and the guard does nothing.
"""

from __future__ import annotations

import signal
import threading
from types import FrameType, TracebackType
from typing import Any

from bench.errors import SessionInterrupted

#: The signals a bench run stops on in order.
SIGNALS: tuple[signal.Signals, ...] = (signal.SIGINT, signal.SIGTERM)


class InterruptGuard:
    """Context manager: SIGINT / SIGTERM become :attr:`received`, raised by :meth:`check`."""

    def __init__(self) -> None:
        #: Name of the first signal received (``SIGINT`` / ``SIGTERM``), None while none came.
        self.received: str | None = None
        self._holding = False
        self._previous: dict[signal.Signals, Any] = {}

    def __enter__(self) -> InterruptGuard:
        if threading.current_thread() is threading.main_thread():
            for s in SIGNALS:
                if signal.getsignal(s) is not signal.SIG_IGN:
                    self._previous[s] = signal.signal(s, self._on_signal)
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        previous, self._previous = self._previous, {}
        for s, handler in previous.items():
            signal.signal(s, handler)

    def _on_signal(self, signum: int, frame: FrameType | None) -> None:
        name = signal.Signals(signum).name
        if self.received is not None and self._holding:
            raise SessionInterrupted(name, f"interrupted again ({name}): stopped without waiting for the drives")
        if self.received is None:
            self.received = name

    def check(self, now: float = 0.0) -> None:
        """Poll hook: raise :class:`SessionInterrupted` once a signal came (not while :meth:`hold` is on)."""
        if self.received is not None and not self._holding:
            raise SessionInterrupted(self.received)

    def hold(self) -> None:
        """The run is stopping in order: :meth:`check` no longer raises, a second signal raises at once."""
        self._holding = True
