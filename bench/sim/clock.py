"""Bench time for simulated runs: a virtual clock (as fast as the computer goes) and a real-time pacer.

Both drive the simulated devices through the same call, ``advance_to(t)``: the virtual clock calls it
whenever the drivers wait for bench time to pass, the real-time runner calls it from a thread as
wall-clock time goes by.  The drivers only ever see a :class:`drivers.can.clock.Clock`.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import can

from drivers.can.clock import MonotonicClock

#: advance_to(bench time (s)) of a simulated device set
Ticker = Callable[[float], None]


class VirtualClock:
    """Bench time that advances only when someone waits.

    Parameters
    ----------
    max_step_s : float
        Longest single advance (s): the granularity of the simulation's frame batches.
    """

    def __init__(self, max_step_s: float = 0.02) -> None:
        if not max_step_s > 0:
            raise ValueError("max_step_s must be positive")
        self.max_step_s = float(max_step_s)
        self._t = 0.0
        self._tickers: list[Ticker] = []
        self._wakeups: dict[str, float] = {}

    def add_ticker(self, ticker: Ticker) -> None:
        """Call ``ticker(t)`` every time the clock advances to ``t``."""
        self._tickers.append(ticker)

    def now(self) -> float:
        return self._t

    def request_wakeup(self, t: float, key: str = "") -> None:
        """Make sure waits stop at bench time ``t`` rather than jump past it (a watchdog's deadline).

        One request per ``key``: a new request replaces the previous one of the same key.
        """
        self._wakeups[key] = t

    def _next_stop(self, end: float) -> float:
        nxt = min(end, self._t + self.max_step_s)
        for t in self._wakeups.values():
            if self._t < t < nxt:
                nxt = t
        return nxt

    def advance_to(self, t: float) -> None:
        """Set the time to ``t`` (never backwards) and let every ticker catch up."""
        if t <= self._t:
            return
        self._t = t
        for tick in self._tickers:
            tick(t)

    def sleep(self, duration_s: float) -> None:
        end = self._t + max(0.0, duration_s)
        while self._t < end:
            self.advance_to(self._next_stop(end))

    def recv(self, bus: can.BusABC, timeout_s: float) -> can.Message | None:
        msg = bus.recv(0.0)
        if msg is not None:
            return msg
        end = self._t + max(0.0, timeout_s)
        while self._t < end:
            self.advance_to(self._next_stop(end))
            msg = bus.recv(0.0)
            if msg is not None:
                return msg
        return None


class RealTimeRunner:
    """Advance simulated devices with wall-clock time from a background thread (rehearsal mode).

    Parameters
    ----------
    ticker : callable
        ``advance_to(t)`` of the simulated devices.
    clock : MonotonicClock, optional
        The clock the drivers use (shared, so both sides agree on bench time).
    period_s : float
        How often the devices are advanced (s).
    """

    def __init__(self, ticker: Ticker, clock: MonotonicClock | None = None, period_s: float = 0.002) -> None:
        self.ticker = ticker
        self.clock = clock or MonotonicClock()
        self.period_s = period_s
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                self.ticker(self.clock.now())
                time.sleep(self.period_s)
        except BaseException as exc:  # reported by stop(); the thread must not die silently
            self.error = exc

    def start(self) -> RealTimeRunner:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="isobench-sim", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the thread (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None

    def __enter__(self) -> RealTimeRunner:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
