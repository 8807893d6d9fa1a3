"""Bench time for the drivers: a real monotonic clock, or any peer implementing :class:`Clock`.

Drivers never call ``time.sleep`` or ``bus.recv`` directly: they ask their clock, so that a simulated
bench can run on a virtual clock (faster than real time) through exactly the same driver code.
"""

from __future__ import annotations

import time
from typing import Protocol, runtime_checkable

import can


@runtime_checkable
class Clock(Protocol):
    """Source of bench time (s since the bench started) and of blocking waits."""

    def now(self) -> float:
        """Bench time (s)."""
        ...

    def sleep(self, duration_s: float) -> None:
        """Let ``duration_s`` of bench time pass."""
        ...

    def recv(self, bus: can.BusABC, timeout_s: float) -> can.Message | None:
        """The next frame of ``bus``, waiting at most ``timeout_s`` of bench time (None on timeout)."""
        ...


class MonotonicClock:
    """Real time: ``time.monotonic`` since construction; waits block the calling thread."""

    def __init__(self) -> None:
        self._t0 = time.monotonic()

    def now(self) -> float:
        return time.monotonic() - self._t0

    def sleep(self, duration_s: float) -> None:
        if duration_s > 0:
            time.sleep(duration_s)

    def recv(self, bus: can.BusABC, timeout_s: float) -> can.Message | None:
        return bus.recv(timeout=max(0.0, timeout_s))
