"""The simulated bench as its own process: its devices on the bench file's python-can bus, in real time.

``isobench sim serve`` runs a :class:`BenchServer`: the shaker, the rotary stage and the sensor nodes
of the bench file (:class:`~bench.sim.devices.SimulatedBench`, the same frames, faults and plant as
in-process) sending and receiving through an ordinary python-can bus — the ``remote`` bridge across
processes, or a real interface — paced by the wall clock.  The host side talks to it exactly as to
hardware.  When told to stop, every drive ramps down over the bench's ramp-down time before the bus is
closed, and :meth:`BenchServer.serve` returns a :class:`ServeSummary` with the device-side counters.
"""

from __future__ import annotations

import math
import threading
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import can

from bench.config import BenchConfig
from bench.faults import BENCH, Fault, apply_leg_faults, check_faults
from bench.sim.devices import SimulatedBench
from bench.sim.devices.drives import HOST_WATCHDOG_S
from bench.sim.devices.sender import BusSender
from drivers.can.bus import BUS_ERRORS, describe_bus_error, open_bus
from drivers.can.clock import MonotonicClock
from drivers.can.errors import BusError
from ident.model.isolator_file import IsolatorSpec

#: How often the devices are advanced (s): the granularity of their answers and of their frame batches.
STEP_S = 0.002


@dataclass(frozen=True)
class DriveSummary:
    """What one simulated drive saw of the host.

    Attributes
    ----------
    last_host_heartbeat_s : float or None
        Device time of the last host heartbeat received (s).
    ramp_down_s : float or None
        Device time of the first ramp-down (STOP, ABORT, alarm or watchdog) of the last excitation (s).
    alarms : list of str
        Alarms raised (``"time_s code"``).
    """

    last_host_heartbeat_s: float | None
    ramp_down_s: float | None
    alarms: list[str]

    def as_json(self) -> dict[str, Any]:
        return {"last_host_heartbeat_s": self.last_host_heartbeat_s, "ramp_down_s": self.ramp_down_s,
                "alarms": self.alarms}


@dataclass(frozen=True)
class ServeSummary:
    """How a served simulation went (device-side view).

    Attributes
    ----------
    duration_s : float
        Device time served (s).
    frames_sent : dict
        DBC frame name → frames the devices sent.
    drives : dict
        Drive name → :class:`DriveSummary`.
    events : list of (time_s, message)
        Device events (commands started, alarms, refusals).
    host_watchdog_s : float
        The devices' host-heartbeat watchdog (s).
    error : str or None
        Why serving ended early (the bus failed), one line.
    """

    duration_s: float
    frames_sent: dict[str, int]
    drives: dict[str, DriveSummary]
    events: list[tuple[float, str]]
    host_watchdog_s: float
    error: str | None

    def as_json(self) -> dict[str, Any]:
        return {"duration_s": self.duration_s, "frames_sent": self.frames_sent,
                "frames_total": sum(self.frames_sent.values()),
                "drives": {k: v.as_json() for k, v in self.drives.items()},
                "events": [[t, m] for t, m in self.events], "host_watchdog_s": self.host_watchdog_s,
                "error": self.error}

    def text(self) -> str:
        """A few lines for the terminal."""
        lines = [f"served {self.duration_s:.1f} s: {sum(self.frames_sent.values())} frames sent"]
        for name, d in self.drives.items():
            lines.append(f"  {name}: last host heartbeat {_fmt(d.last_host_heartbeat_s)}, "
                         f"ramp-down {_fmt(d.ramp_down_s)}" + (f", alarms: {'; '.join(d.alarms)}" if d.alarms else ""))
        if self.error:
            lines.append(f"  stopped: {self.error}")
        return "\n".join(lines)


def _fmt(t: float | None) -> str:
    return "-" if t is None else f"{t:.3f} s"


class ReceiptClock:
    """When a received frame reached the devices, in their bench time, from the interface's timestamp.

    The devices read their bus between steps; while the process is busy (a long plant step, other jobs
    on the computer) frames wait in its socket, and a firmware's receive interrupt would have seen them
    long before.  The interface stamps each frame on its own clock (the bridge: the server's wall clock
    when it relayed the frame); the offset to bench time is the smallest (read time − stamp) seen — the
    least-delayed frame — so a mapped time is never later than the frame could have arrived.
    """

    def __init__(self) -> None:
        self.offset_s = float("inf")

    def __call__(self, msg: can.Message, now: float) -> float:
        """Bench time (s) ``msg`` arrived, read at bench time ``now`` (never later than ``now``)."""
        ts = float(msg.timestamp)
        if not math.isfinite(ts) or ts <= 0.0:
            return now
        lag = now - ts
        if lag < self.offset_s:
            self.offset_s = lag
        return min(now, ts + self.offset_s)


class BenchServer:
    """Simulated devices of a bench on its configured bus, in real time.

    Parameters
    ----------
    config : BenchConfig
        The bench (its ``[bus]`` table names the interface and channel the devices use).
    isolator : IsolatorSpec
        The isolator on the simulated bench.
    faults : sequence of Fault
        Faults injected (scope :data:`bench.faults.BENCH`).
    seed : int
        Seed of the simulation.
    step_s : float
        Wall-clock period of the devices' steps (s).

    Raises
    ------
    BusError
        The bus cannot be opened (one line).
    """

    def __init__(self, config: BenchConfig, isolator: IsolatorSpec, faults: Sequence[Fault] = (), seed: int = 0,
                 step_s: float = STEP_S) -> None:
        check_faults(list(faults), BENCH, isolator.isolator.n_legs)
        self.config = config
        self.step_s = float(step_s)
        bus = open_bus(config.bus)
        try:
            self.sim = SimulatedBench(config, apply_leg_faults(isolator.isolator, list(faults)), faults, seed=seed,
                                      bus=bus)
        except BaseException:
            bus.shutdown()
            raise
        assert isinstance(self.sim.bus, BusSender)
        self.sender: BusSender = self.sim.bus
        self.clock = MonotonicClock()
        self.receipt = ReceiptClock()
        self.sim.receipt_time = self.receipt

    @property
    def where(self) -> str:
        """``interface:channel`` of the bus served."""
        return f"{self.config.bus.interface}:{self.config.bus.channel}"

    def _run_until(self, done: threading.Event | None, until_s: float | None) -> None:
        sim, clock = self.sim, self.clock
        while True:
            now = clock.now()
            sim.advance_to(now)
            if done is not None and done.is_set():
                return
            if until_s is not None and now >= until_s:
                return
            (done or threading.Event()).wait(self.step_s)

    def serve(self, stop: threading.Event) -> ServeSummary:
        """Run the devices until ``stop`` is set (or the bus fails), ramp every drive down, close the bus."""
        error: str | None = None
        try:
            self._run_until(stop, None)
            t = self.clock.now()
            ramp = self.config.safety.ramp_down_s
            for d in self.sim.drives:
                d.ramp_down(t, ramp)
            # the ramp-down and its status frames go out before the bus closes
            self._run_until(None, t + ramp + 0.1)
        except BUS_ERRORS as exc:
            error = f"bus {self.where}: {describe_bus_error(exc, self.sender.bus)}"
        except BusError as exc:
            error = str(exc)
        finally:
            self.sim.close()
        return self.summary(error)

    def summary(self, error: str | None = None) -> ServeSummary:
        """The device-side counters so far."""
        codec = self.sim.codec
        names: Counter[str] = Counter()
        for fid, n in self.sender.sent.items():
            msg = codec.by_id(fid)
            names[msg.name if msg is not None else f"0x{fid:03X}"] += n
        drives = {}
        for d in self.sim.drives:
            alarms = [f"{t:.3f} {m.split('alarm ', 1)[1]}" for t, m in self.sim.events
                      if m.startswith(f"{d.name}: alarm ")]
            drives[d.name] = DriveSummary(d.host_heartbeat_s, d.ramp_down_requested_s, alarms)
        return ServeSummary(self.sim.t, dict(sorted(names.items())), drives, list(self.sim.events),
                            HOST_WATCHDOG_S, error)
