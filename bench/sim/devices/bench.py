"""The simulated bench: its devices on one python-can virtual channel, the plant they move, the clock.

:class:`SimulatedBench` is advanced with :meth:`SimulatedBench.advance_to` — by a
:class:`~bench.sim.clock.VirtualClock` (fast runs) or a :class:`~bench.sim.clock.RealTimeRunner`
(rehearsals); the code path is the same.  Each step answers the commands received, moves the plant on
its grid under the drives' base motion, lets every sensor node sample its platform, and sends every
frame due in time order.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import can
import numpy as np

from bench.config import BenchConfig
from bench.faults import DeviceFault, Fault, FrameFault, SensorFault, TimedFault
from bench.sim.devices.device import SimDevice
from bench.sim.devices.drives import SimDrive, SimShaker, SimStage
from bench.sim.devices.frame_faults import FrameFaultInjector
from bench.sim.devices.sender import BusSender, FrameSender, SenderBus
from bench.sim.devices.sensor_node import NodeFrames, SimSensorNode, encode_stream_frames
from bench.sim.plant import IsolatorPlant
from bench.sim.sensors import base_platform_motion
from drivers.can.errors import ProtocolError
from drivers.can.protocol import Codec
from ident.errors import InputError
from ident.model.formulation import system_matrices
from ident.model.isolator import Isolator


@dataclass(frozen=True)
class SimTruth:
    """What the simulation really did (stored in the recording's ``sim`` metadata).

    Attributes
    ----------
    formulation : str
        The stiffness formulation of the plant.
    leg_stiffness, leg_damping : list of float
        Effective per-leg stiffness (N/m) and damping (N s/m), leg faults applied.
    faults : list of str
        Specs of every fault injected.
    seed : int
    plant_rate_hz : float
    """

    formulation: str
    leg_stiffness: list[float]
    leg_damping: list[float]
    faults: list[str]
    seed: int
    plant_rate_hz: float

    def as_json(self) -> dict[str, Any]:
        return {"formulation": self.formulation, "leg_stiffness": self.leg_stiffness,
                "leg_damping": self.leg_damping, "faults": self.faults, "seed": self.seed,
                "plant_rate_hz": self.plant_rate_hz}


class SimulatedBench:
    """The simulated devices of a bench, answering on a python-can virtual bus.

    Parameters
    ----------
    config : BenchConfig
        The bench (its ``bus.channel`` names the virtual channel; the interface must be ``virtual``).
    isolator : Isolator
        The isolator simulated, leg faults already applied (:func:`bench.faults.apply_leg_faults`).
    faults : sequence of Fault
        Device, frame and sensor faults to inject (leg faults are ignored here).
    seed : int
        Seed of every random choice (noise, frame faults, random drive).
    channel : str, optional
        Virtual channel (default the configuration's).
    host_watchdog : bool
        Devices stop their drive when the host heartbeat (once seen) stops for 0.5 s.
    bus : can.BusABC, optional
        Send and receive through this open bus instead of the virtual ``channel`` (devices in their own
        process, :mod:`bench.sim.serve`); the bench owns it and shuts it down on :meth:`close`.
    """

    def __init__(self, config: BenchConfig, isolator: Isolator, faults: Sequence[Fault] = (), seed: int = 0,
                 channel: str | None = None, host_watchdog: bool = True, bus: can.BusABC | None = None) -> None:
        self.config = config
        self.isolator = isolator
        self.faults = list(faults)
        self.seed = int(seed)
        self.codec = Codec()
        self.host_watchdog = host_watchdog
        rng = np.random.default_rng(seed)
        self.frame_faults = FrameFaultInjector([f for f in self.faults if isinstance(f, FrameFault)],
                                               np.random.default_rng(rng.integers(2**63)))
        self.channel = channel or config.bus.channel
        sm = system_matrices(isolator, config.sim.formulation)
        self.matrices = sm
        self.plant = IsolatorPlant(sm, 1.0 / config.sim.plant_rate_hz, height_m=isolator.layout.height)
        self.stage_centre = config.stage.centre_m if config.stage is not None else np.zeros(3)
        self.shaker = SimShaker(self) if config.shaker is not None else None
        self.stage = SimStage(self) if config.stage is not None else None
        self.drives: list[SimDrive] = [d for d in (self.shaker, self.stage) if d is not None]
        self.nodes = [SimSensorNode(self, s, int(rng.integers(2**31))) for s in config.sensors]
        self.devices: dict[str, SimDevice] = {d.name: d for d in (*self.drives, *self.nodes)}
        self.t = 0.0
        self.events: list[tuple[float, str]] = []
        self._out: list[can.Message] = []
        self._over_travel = sorted(f.time_s for f in self.faults if isinstance(f, TimedFault))
        self._apply_device_faults()
        self._routes: dict[int, list[SimDevice]] = {}
        for d in self.devices.values():
            self._routes.setdefault(self.codec.frame_id(d.command_frame), []).append(d)
        self._host_hb_id = self.codec.frame_id("HOST_HEARTBEAT")
        #: ``(frame, now) -> bench time`` at which a received frame reached the devices (None: when read).
        self.receipt_time: Callable[[can.Message, float], float] | None = None
        # connect last: a bench refused above (a fault naming no device) leaves no bus open
        self.bus: FrameSender = BusSender(bus) if bus is not None else \
            SenderBus(channel=self.channel, preserve_timestamps=True, protocol=can.CanProtocol.CAN_FD)
        self.closed = False

    def _apply_device_faults(self) -> None:
        for f in self.faults:
            if isinstance(f, DeviceFault):
                dev = self.devices.get(f.device)
                if dev is None:
                    raise InputError(f"fault {f.spec!r}: no device called {f.device!r} on bench "
                                     f"{self.config.name} (devices: {', '.join(self.devices)})")
                if f.kind == "silent":
                    dev.silent_from = f.time_s
                else:
                    dev.no_heartbeat_from = f.time_s
            elif isinstance(f, SensorFault):
                node = next((n for n in self.nodes if n.name == f.sensor), None)
                if node is None:
                    raise InputError(f"fault {f.spec!r}: no sensor called {f.sensor!r}")
                node.sensor.force_saturation(True)

    # ------------------------------------------------------------------ truth
    def truth(self) -> SimTruth:
        """What was simulated: the isolator's effective legs, the faults, the seed."""
        iso = self.isolator
        return SimTruth(self.config.sim.formulation, iso.effective_stiffness().tolist(),
                        iso.effective_damping().tolist(), [f.spec for f in self.faults], self.seed,
                        self.config.sim.plant_rate_hz)

    def log(self, t: float, message: str) -> None:
        """Note a device event at bench time ``t``."""
        self.events.append((t, message))

    # ------------------------------------------------------------------ output
    def emit(self, msg: can.Message) -> None:
        """Queue a frame to be sent at the end of the present step."""
        self._out.append(msg)

    def emit_stream(self, node: SimSensorNode, msg: can.Message) -> None:
        """Queue a streaming frame of ``node``, through the frame faults."""
        # a streaming node's frames are its heartbeat: no-heartbeat stops them too
        if node.silent(msg.timestamp) or msg.timestamp >= node.no_heartbeat_from:
            return
        self.frame_faults.apply(msg, self._out)

    def _flush(self, t: float) -> None:
        self.frame_faults.release(t, self._out)
        if not self._out:
            return
        out = sorted(self._out, key=lambda m: m.timestamp)
        self._out = []
        self.bus.send_many(out)

    # ------------------------------------------------------------------ stepping
    def _receive(self, t: float, t_next: float | None = None) -> None:
        """Take the frames received; commands act at ``t``.

        A host heartbeat counts from when it reached the device: with :attr:`receipt_time` (a served
        bench, whose frames wait in its socket while the process is busy) the bench time it came in,
        within (``t``, ``t_next``]; the drives' watchdog is checked up to each heartbeat in turn, so a
        step that covers a stall neither invents nor hides a silence of the host.
        """
        while True:
            m = self.bus.recv(0.0)
            if m is None:
                return
            if m.arbitration_id == self._host_hb_id:
                th = t
                if self.receipt_time is not None and t_next is not None:
                    th = min(t_next, max(t, self.receipt_time(m, t_next)))
                    for drive in self.drives:
                        drive.watch_host(t, th)
                counter = self._host_heartbeat_counter(m)
                for d in self.devices.values():
                    d.on_host_heartbeat(th, counter)
                continue
            for d in self._routes.get(m.arbitration_id, ()):
                d.on_command(m, t)

    def _host_heartbeat_counter(self, m: can.Message) -> int | None:
        """The ``Counter`` of a ``HOST_HEARTBEAT`` frame (None when it cannot be read)."""
        try:
            return int(self.codec.decode(m).signals["Counter"])
        except (ProtocolError, KeyError, TypeError, ValueError):
            return None

    def advance_to(self, t: float) -> None:
        """Simulate up to bench time ``t`` (s): answer commands, move the plant, send every frame due."""
        if self.closed or t <= self.t:
            return
        t0 = self.t
        self._receive(t0, t)
        for ot in self._over_travel:
            if t0 <= ot < t:
                drive = next((d for d in self.drives if d.running(ot)), self.shaker or self.stage)
                if drive is not None:
                    lim = drive.abort_limits[1] if drive.abort_limits else 0.0
                    drive.raise_alarm(ot, "OVER_TRAVEL", "ABORT", lim * 1.05 if lim else 1.0, lim)
        for d in self.drives:
            d.watch_host(t0, t)
        self._step_plant(t)
        for d in self.drives:
            d.periodic(t0, t)
        for n in self.nodes:
            n.periodic(t0, t)
        self.t = t
        self._flush(t)

    def _step_plant(self, t: float) -> None:
        plant = self.plant
        dt = plant.dt
        k_end = int(math.floor(t / dt + 1e-9))
        n = k_end - plant.steps
        if n <= 0:
            return
        grid_t = (plant.steps + 1 + np.arange(n)) * dt
        xb = np.zeros((n, 6))
        vb = np.zeros((n, 6))
        ab = np.zeros((n, 6))
        jb = np.zeros((n, 6))
        for d in self.drives:
            mot = d.base_motion(grid_t)
            if mot is not None:
                xb += mot.twist
                vb += mot.rate
                ab += mot.accel
                jb += mot.jerk
                d.check_limits(float(grid_t[-1]), grid_t, mot)
        resp = plant.advance(plant.base_input(xb), plant.base_input(vb), plant.base_input(ab))
        pay = plant.payload_about_centre(resp)
        assert pay.jerk is not None
        base = base_platform_motion(grid_t, xb, vb, ab, jb)
        for node in self.nodes:
            node.sample(pay if node.cfg.platform == "payload" else base)
        self._send_stream_frames(self.nodes, partial=False)

    def flush_partial(self, node: SimSensorNode) -> None:
        """Send what ``node`` has buffered as full frames, then the rest as one short frame."""
        self._send_stream_frames([node], partial=False)
        self._send_stream_frames([node], partial=True)

    def _send_stream_frames(self, nodes: Sequence[SimSensorNode], partial: bool) -> None:
        """Take the buffered frames of ``nodes`` and queue them, one vectorised encode per frame layout."""
        for gyro in (False, True):
            parts: list[tuple[SimSensorNode, NodeFrames]] = []
            for node in nodes:
                if node.cfg.gyro == gyro and (frames := node.take(partial)) is not None:
                    parts.append((node, frames))
            for enc in encode_stream_frames(parts):
                node = enc.node
                ts = enc.send_time_s
                if self.frame_faults or ts[-1] >= min(node.silent_from, node.no_heartbeat_from):
                    for m in enc.messages:
                        self.emit_stream(node, m)
                else:
                    self._out.extend(enc.messages)
                node.note_flags(enc.flags, ts)

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        """Disconnect from the virtual bus (idempotent)."""
        if self.closed:
            return
        self.closed = True
        self.bus.shutdown()

    def __enter__(self) -> SimulatedBench:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
