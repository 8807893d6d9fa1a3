"""A bench session: one excitation, run on the bench (real or simulated) and recorded into one MCAP.

The session builds the bus, the device clients and the bench's safety supervisor from the bench
configuration, records every raw CAN frame, every decoded sample block, the devices' status, every
command and every event (:class:`bench.recording.SessionRecorder`), with the bench configuration,
the isolator, the excitation, the faults and — when simulated — the simulated truth as metadata.

Simulated and real benches run the same code: the simulator only provides the devices on a virtual
bus and, for fast runs, the virtual clock.
"""

from __future__ import annotations

import json
import math
import sys
import time
import uuid
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import IO, Any

from tqdm import tqdm

from bench.config import BenchConfig
from bench.errors import BenchError, SessionAborted, SessionInterrupted
from bench.faults import BENCH, Fault, apply_leg_faults, check_faults
from bench.interrupts import InterruptGuard
from bench.recording import SessionRecorder
from bench.recording.quality import MAX_LOST_SAMPLE_FRACTION
from bench.safety import EventSink, SafetyRefusal, SafetySupervisor
from bench.sim.clock import RealTimeRunner, VirtualClock
from bench.sim.devices import SimulatedBench
from drivers.can.bus import open_bus
from drivers.can.clock import Clock, MonotonicClock
from drivers.can.device import DeviceClient, HostHeartbeat
from drivers.can.errors import BusError, CanError, CommandTimeout, DeviceAlarm, DeviceClosed, HeartbeatLost
from drivers.can.network import CanNetwork
from drivers.can.protocol import Amplitude, dbc_path
from drivers.can.shaker import ShakerController
from drivers.can.stage import RotaryStage
from drivers.can.stream import SensorNode, SensorStream
from ident.errors import GeometricallyUnstable
from ident.model.isolator_file import IsolatorSpec, load_isolator

KINDS = ("sweep", "stepped", "random")
TRANSLATIONS = ("Tx", "Ty", "Tz")
ROTATIONS = ("Rx", "Ry", "Rz")
#: Exit codes (procedures.cli): 0 done, 3 aborted.
EXIT_OK, EXIT_ABORTED = 0, 3
#: The progress bar is drawn at least this many times per run, spread over its bench time.
PROGRESS_STEPS_PER_RUN = 20


class SessionError(BenchError):
    """A session that cannot be run as asked (bad excitation, missing device)."""


@dataclass(frozen=True)
class ExcitationRequest:
    """What to run.

    Attributes
    ----------
    axis : str
        ``Tx``, ``Ty``, ``Tz`` (shaker) or ``Rx``, ``Ry``, ``Rz`` (rotary stage).
    kind : str
        ``sweep``, ``stepped`` or ``random``.
    from_hz, to_hz : float
    rate_oct_per_min : float
        Sweep rate (sweeps).
    amplitude : Amplitude
        g or mm for translations, deg for rotations (sine); g rms scale of the isolator's PSD for random.
    spacing : str
        ``log`` or ``linear`` (sweeps).
    steps_per_octave, dwell_s, settle_s : float
        Stepped sine.
    duration_s : float
        Random.
    ramp_s : float
        Drive ramp-up and ramp-down time (s).
    """

    axis: str
    kind: str = "sweep"
    from_hz: float = 1.0
    to_hz: float = 100.0
    rate_oct_per_min: float = 2.0
    amplitude: Amplitude = field(default_factory=lambda: Amplitude(0.05, "g"))
    spacing: str = "log"
    steps_per_octave: float = 6.0
    dwell_s: float = 1.0
    settle_s: float = 0.5
    duration_s: float = 10.0
    ramp_s: float = 0.5

    def __post_init__(self) -> None:
        if self.axis not in (*TRANSLATIONS, *ROTATIONS):
            raise SessionError(f"axis {self.axis!r}: expected one of {', '.join(TRANSLATIONS + ROTATIONS)}")
        if self.kind not in KINDS:
            raise SessionError(f"excitation kind {self.kind!r}: expected one of {', '.join(KINDS)}")
        if self.axis in ROTATIONS and self.amplitude.unit != "deg":
            raise SessionError(f"amplitude {self.amplitude}: rotations ({self.axis}) take deg")
        if self.axis in TRANSLATIONS and self.amplitude.unit == "deg":
            raise SessionError(f"amplitude {self.amplitude}: translations ({self.axis}) take g or mm")
        if self.kind == "random" and (self.axis in ROTATIONS or self.amplitude.unit != "g"):
            raise SessionError("random excitation: translations only, amplitude in g (rms)")
        for name in ("from_hz", "to_hz", "rate_oct_per_min", "steps_per_octave", "dwell_s", "duration_s"):
            v = getattr(self, name)
            if not (v > 0 and math.isfinite(v)):
                raise SessionError(f"{name.replace('_', ' ')} {v!r}: must be positive")
        if self.settle_s < 0 or self.ramp_s < 0:
            raise SessionError("settle and ramp times must be ≥ 0")

    @property
    def device(self) -> str:
        return "shaker" if self.axis in TRANSLATIONS else "stage"

    def expected_duration_s(self) -> float:
        """How long the drive runs (s), ramps included."""
        octaves = abs(math.log2(self.to_hz / self.from_hz))
        if self.kind == "sweep":
            return 60.0 * octaves / self.rate_oct_per_min + 2 * self.ramp_s
        if self.kind == "stepped":
            steps = max(1, math.ceil(octaves * self.steps_per_octave - 1e-9)) + 1
            return steps * (self.dwell_s + self.settle_s) + 2 * self.ramp_s
        return self.duration_s

    def to_json(self) -> dict[str, Any]:
        """The recording's ``excitation`` metadata (docs/contracts.md)."""
        return {"axis": self.axis, "kind": self.kind, "from_hz": self.from_hz, "to_hz": self.to_hz,
                "rate_oct_per_min": self.rate_oct_per_min if self.kind == "sweep" else None,
                "amplitude": self.amplitude.value, "unit": self.amplitude.unit, "spacing": self.spacing,
                "steps_per_octave": self.steps_per_octave if self.kind == "stepped" else None,
                "dwell_s": self.dwell_s if self.kind == "stepped" else None,
                "settle_s": self.settle_s if self.kind == "stepped" else None,
                "duration_s": self.expected_duration_s(), "ramp_s": self.ramp_s}


@dataclass(frozen=True)
class SessionResult:
    """How a session went.

    Attributes
    ----------
    output : str
        Recording written.
    aborted : bool
        The safety supervisor (or an error) ended the run early.
    reason : str or None
        Why, when aborted.
    bench_duration_s, wall_duration_s : float
        Bench time covered and wall time taken (s).
    frames : int
        Raw CAN frames recorded.
    samples : dict
        Sensor → samples recorded.
    lost_samples, corrupt_frames, duplicate_frames, late_frames : dict
        Sensor → counts from the stream decoder.
    events : list of (time_s, kind, message)
    insufficient : str or None
        Why the recorded data are insufficient for an analysis (a sensor without samples, or losing more
        than :data:`bench.recording.quality.MAX_LOST_SAMPLE_FRACTION` of them); None when usable.
    """

    output: str
    aborted: bool
    reason: str | None
    bench_duration_s: float
    wall_duration_s: float
    frames: int
    samples: dict[str, int]
    lost_samples: dict[str, int]
    corrupt_frames: dict[str, int]
    duplicate_frames: dict[str, int]
    late_frames: dict[str, int]
    events: list[tuple[float, str, str]]
    insufficient: str | None = None

    @property
    def exit_code(self) -> int:
        """0 when the excitation ran to its end and recorded usable data, 3 when aborted or when what was
        recorded is insufficient (:attr:`insufficient`)."""
        return EXIT_ABORTED if self.aborted or self.insufficient else EXIT_OK

    @property
    def speedup(self) -> float:
        """Bench time per wall time."""
        return self.bench_duration_s / self.wall_duration_s if self.wall_duration_s > 0 else float("inf")


def progress_postfix(status: dict[str, Any]) -> str:
    """The progress bar's drive frequency and level from a drive's latest status.

    The shaker's level is the acceleration amplitude its controller measures (``control_accel_g``, g);
    the stage's the angle amplitude it reports driving (``amplitude``, deg) — its ``rate_deg_s`` and
    angles are instantaneous values, not a level.  E.g. ``"6.61 Hz, 0.2 g"``.
    """
    f = float(status.get("frequency_hz", 0.0))
    if "control_accel_g" in status:
        return f"{f:.2f} Hz, {abs(float(status['control_accel_g'])):.3g} g"
    return f"{f:.2f} Hz, {abs(float(status.get('amplitude', 0.0))):.3g} deg"


#: Errors that are a device's fault, not the user's: the run ends as aborted (exit code 3).
DEVICE_FAULTS: tuple[type[BaseException], ...] = (HeartbeatLost, DeviceAlarm, CommandTimeout, DeviceClosed, BusError)


def _insufficient(samples: dict[str, int], lost: dict[str, int], corrupt: dict[str, int]) -> str | None:
    """Why the recorded samples cannot be analysed (None when they can); thresholds of
    :mod:`bench.recording.quality`."""
    empty = [k for k, n in samples.items() if n == 0]
    if not samples or len(empty) == len(samples):
        bad = sum(corrupt.values())
        return "no samples recorded" + (f" ({bad} corrupt frames)" if bad else "")
    if empty:
        return f"no samples from {', '.join(empty)}"
    for k, n in samples.items():
        if lost.get(k, 0) > MAX_LOST_SAMPLE_FRACTION * (n + lost.get(k, 0)):
            return (f"{k} lost {lost[k] / (n + lost[k]):.0%} of its samples "
                    f"(limit {MAX_LOST_SAMPLE_FRACTION:.0%})")
    return None


class BenchSession:
    """Runs excitations on one bench.

    Parameters
    ----------
    config : BenchConfig
    simulate : bool
        Run against simulated devices on a private virtual channel.
    isolator : IsolatorSpec, optional
        The isolator on the bench (default: the bench file's ``sim.isolator`` or the paper's).
    faults : sequence of Fault
        Faults injected in the simulation (leg faults change the simulated isolator); each must apply to
        :data:`bench.faults.BENCH` and name a leg the isolator has.
    seed : int
        Seed of the simulation.
    realtime : bool
        Simulated devices paced by the wall clock (rehearsal) instead of the virtual clock.
    progress : bool or None
        Show a tqdm progress bar on stderr (None: only when stderr is a terminal).
    max_step_s : float
        Longest simulation step of the virtual clock (s).
    """

    def __init__(self, config: BenchConfig, *, simulate: bool = True, isolator: IsolatorSpec | None = None,
                 faults: Sequence[Fault] = (), seed: int = 0, realtime: bool = False,
                 progress: bool | None = None, max_step_s: float = 0.3) -> None:
        self.config = config
        self.simulate = simulate
        self.isolator = isolator or load_isolator(config.sim.isolator)
        self.faults = list(faults)
        self.seed = int(seed)
        self.realtime = realtime
        self.progress = progress
        self.max_step_s = max_step_s
        if not simulate and self.faults:
            raise SessionError("faults can only be injected into a simulated bench (--sim)")
        check_faults(self.faults, BENCH, self.isolator.isolator.n_legs)
        if not simulate and config.bus.interface == "virtual":
            raise SessionError(f"{config.source}: bus interface 'virtual' has no devices: run with --sim")

    # ------------------------------------------------------------------ metadata
    def _metadata(self, request: ExcitationRequest, sim: SimulatedBench | None) -> dict[str, Any]:
        iso_text = ""
        src = getattr(self.isolator, "source", None)
        if src and Path(str(src)).is_file():
            iso_text = Path(str(src)).read_text(encoding="utf-8")
        meta: dict[str, Any] = {
            "isobench.kind": "bench-session", "bench_config": self.config.text, "isolator": iso_text,
            "excitation": json.dumps(request.to_json()), "faults": json.dumps([f.spec for f in self.faults]),
            "sensors": json.dumps([s.as_json() for s in self.config.sensors]),
            "bench_name": self.config.name, "simulated": "true" if sim is not None else "false",
        }
        if sim is not None:
            meta["sim"] = json.dumps(sim.truth().as_json())
        return meta

    # ------------------------------------------------------------------ run
    def run(self, request: ExcitationRequest, output: str | Path | IO[bytes], timeout_s: float | None = None
            ) -> SessionResult:
        """Run ``request`` and record it into ``output`` (path or binary stream).

        Raises
        ------
        SessionError, BenchError, DriverError
            One line; whatever was recorded up to then is kept.
        SessionInterrupted
            SIGINT or SIGTERM came (:mod:`bench.interrupts`): the drives were ramped down and the
            recording closed with an ``interrupted`` event before it is raised.
        """
        guard = InterruptGuard()
        with guard:
            result = self._run_guarded(request, output, timeout_s, guard)
        if guard.received is not None:  # came after the last poll of the bus (while closing): the run is complete
            raise SessionInterrupted(guard.received, f"interrupted ({guard.received}) as the run ended; "
                                                     f"recording {output} complete")
        return result

    def _run_guarded(self, request: ExcitationRequest, output: str | Path | IO[bytes], timeout_s: float | None,
                     guard: InterruptGuard) -> SessionResult:
        cfg = self.config
        if request.device == "shaker" and (cfg.shaker is None or request.axis not in cfg.shaker.axes):
            raise SessionError(f"{cfg.source}: axis {request.axis} is not available on this bench (no shaker axis)")
        if request.device == "stage" and (cfg.stage is None or request.axis not in cfg.stage.axes):
            raise SessionError(f"{cfg.source}: axis {request.axis} is not available on this bench (no stage axis)")
        wall0 = time.perf_counter()
        sim: SimulatedBench | None = None
        runner: RealTimeRunner | None = None
        clock: Clock
        bus_cfg = cfg.bus
        if self.simulate:
            bus_cfg = replace(cfg.bus, interface="virtual", channel=f"{cfg.bus.channel}-{uuid.uuid4().hex[:12]}")
            isolator = apply_leg_faults(self.isolator.isolator, self.faults)
            try:
                sim = SimulatedBench(cfg, isolator, self.faults, seed=self.seed, channel=bus_cfg.channel)
            except GeometricallyUnstable as exc:  # nothing opened, nothing recorded
                raise SessionAborted(f"aborted: the simulated unit cannot stand ({exc}); nothing was run") from None
            if self.realtime:
                mclock = MonotonicClock()
                clock = mclock
                runner = RealTimeRunner(sim.advance_to, mclock)
            else:
                vclock = VirtualClock(self.max_step_s)
                vclock.add_ticker(sim.advance_to)
                clock = vclock
        else:
            clock = MonotonicClock()
        attachments = {"bench.toml": cfg.text, "isobench.dbc": dbc_path().read_text(encoding="utf-8")}
        meta = self._metadata(request, sim)
        if meta["isolator"]:
            attachments["isolator.toml"] = meta["isolator"]
        events: list[tuple[float, str, str]] = []
        recorder = SessionRecorder(output, metadata=meta, attachments=attachments)
        bus = None
        network = None
        try:
            bus = open_bus(bus_cfg)
            network = CanNetwork(bus, clock, owns_bus=True, rebase_timestamps=sim is None)
            if runner is not None:
                runner.start()
            result = self._run(request, network, recorder, events, sim, timeout_s, wall0, str(output), guard)
        except BaseException as exc:
            t = network.clock.now() if network is not None else 0.0
            message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            device_fault = isinstance(exc, DEVICE_FAULTS)
            intr = exc if isinstance(exc, SessionInterrupted) else None
            if intr is None or not intr.recorded:
                try:
                    recorder.write_event(t, "error" if intr is None else "interrupted", message)
                    recorder.add_metadata("isobench.session", {
                        "aborted": True, "refused": isinstance(exc, SafetyRefusal), "reason": message,
                        "interrupted": intr.signal_name if intr is not None else "", "bench_duration_s": t})
                except Exception:
                    pass
            if device_fault:
                raise SessionAborted(f"aborted: device fault: {message}") from exc
            if intr is not None:
                raise SessionInterrupted(intr.signal_name, f"interrupted ({intr.signal_name}): drives stopped; "
                                                           f"recording {output} kept ({t:.1f} s of bench time)"
                                         ) from None
            raise
        finally:
            if runner is not None:
                runner.stop()
            if network is not None:
                network.close()
            elif bus is not None:
                bus.shutdown()
            recorder.close()
            if sim is not None:
                sim.close()
        return result

    def _run(self, request: ExcitationRequest, network: CanNetwork, recorder: SessionRecorder,
             events: list[tuple[float, str, str]], sim: SimulatedBench | None, timeout_s: float | None,
             wall0: float, output: str, guard: InterruptGuard) -> SessionResult:
        cfg = self.config
        tm = cfg.timing

        def event(t: float, kind: str, message: str) -> None:
            events.append((t, kind, message))
            recorder.write_event(t, kind, message)

        network.add_tap(recorder.write_can_frames)
        kw: dict[str, Any] = {"ack_timeout_s": tm.ack_timeout_s, "retries": tm.retries,
                              "heartbeat_period_s": tm.heartbeat_period_s}
        drives: dict[str, DeviceClient] = {}
        shaker = ShakerController(network, **kw) if cfg.shaker is not None else None
        stage = RotaryStage(network, **kw) if cfg.stage is not None else None
        if shaker is not None:
            drives["shaker"] = shaker
        if stage is not None:
            drives["stage"] = stage
        stream = SensorStream(network, [SensorNode(s.name, s.node, s.gyro) for s in cfg.sensors],
                              keep_blocks=False, **kw)
        stream.add_block_listener(recorder.write_samples)
        for client in (*drives.values(), *stream.nodes.values()):
            client.add_status_listener(recorder.write_status)
            client.add_command_listener(recorder.write_command)
        watched: dict[str, DeviceClient] = {**drives, **stream.nodes}
        supervisor = SafetySupervisor(cfg, network, drives, watched, on_event=event)
        supervisor.install()
        host_hb = HostHeartbeat(network, tm.heartbeat_period_s)
        if isinstance(network.clock, VirtualClock):
            network.add_poll_hook(host_hb.tick)
        else:  # real time: its own thread, so neither recording nor progress nor the GIL's turns delay it
            host_hb.start()
        network.add_poll_hook(guard.check)  # SIGINT / SIGTERM surface here, between frames
        drive = drives[request.device]
        try:
            return self._excite(request, network, recorder, events, drives, stream, supervisor, timeout_s, wall0,
                                output, sim is not None)
        except SessionInterrupted as exc:
            guard.hold()
            self._stop_interrupted(exc, network, recorder, event, drives, drive, stream, supervisor)
            raise
        finally:
            host_hb.stop()

    def _stop_interrupted(self, exc: SessionInterrupted, network: CanNetwork, recorder: SessionRecorder,
                          event: EventSink, drives: dict[str, DeviceClient], drive: DeviceClient,
                          stream: SensorStream, supervisor: SafetySupervisor) -> None:
        """Ramp every drive down, stop the streams, record why: the run was interrupted by ``exc``."""
        clock, ramp = network.clock, self.config.safety.ramp_down_s
        event(clock.now(), "interrupted", f"{exc}: every drive ramps down over {ramp:g} s")
        for name, d in drives.items():
            try:
                d.send_nowait("STOP", guarded=False, RampTime=ramp)
            except CanError as err:
                event(clock.now(), "error", f"{name}: STOP after the interrupt failed ({err})")
        try:
            network.wait_until(lambda: all(d.status.get("state") not in ("RAMP_UP", "RUNNING", "RAMP_DOWN")
                                           for d in drives.values()), max(1.0, 5 * ramp), poll_s=0.02)
            supervisor.disarm()
            stream.stop()
            network.run_for(0.02)
            drive.command("DISABLE")
        except (CanError, BenchError) as err:
            event(clock.now(), "error", f"shutdown after the interrupt: {str(err).splitlines()[0]}")
        stream.flush()
        t = clock.now()
        states = {name: str(d.status.get("state", d.heartbeat_state)) for name, d in drives.items()}
        event(t, "session-end", f"interrupted ({exc.signal_name}); drives: "
                                + ", ".join(f"{k} {v}" for k, v in states.items()))
        stats = stream.stats
        recorder.add_metadata("isobench.session", {
            "aborted": True, "refused": False, "reason": str(exc), "interrupted": exc.signal_name,
            "bench_duration_s": t, "insufficient": "", "stream_stats": {k: v.as_dict() for k, v in stats.items()}})
        exc.recorded = True

    def _excite(self, request: ExcitationRequest, network: CanNetwork, recorder: SessionRecorder,
                events: list[tuple[float, str, str]], drives: dict[str, DeviceClient], stream: SensorStream,
                supervisor: SafetySupervisor,
                timeout_s: float | None, wall0: float, output: str, simulated: bool) -> SessionResult:
        """Start the drive of ``request``, follow it to its end (or an abort), stop and summarise."""
        cfg, tm, clock = self.config, self.config.timing, network.clock

        def event(t: float, kind: str, message: str) -> None:
            events.append((t, kind, message))
            recorder.write_event(t, kind, message)

        shaker = drives.get("shaker")
        stage = drives.get("stage")
        assert shaker is None or isinstance(shaker, ShakerController)
        assert stage is None or isinstance(stage, RotaryStage)
        watched: dict[str, DeviceClient] = {**drives, **stream.nodes}
        drive = drives[request.device]

        event(clock.now(), "session-start",
              f"{request.kind} {request.axis} {request.from_hz:g}-{request.to_hz:g} Hz {request.amplitude} "
              f"on bench {cfg.name}" + (" (simulated)" if simulated else ""))
        # devices alive?
        for client in watched.values():
            client.wait_heartbeat(max(1.0, 10 * tm.heartbeat_period_s))
        supervisor.arm()
        # device-side abort limits no looser than the bench's
        if shaker is not None and cfg.shaker is not None:
            shaker.set_abort_limits(cfg.shaker.abort_acceleration_g, cfg.shaker.abort_displacement_mm)
        if stage is not None and cfg.stage is not None:
            stage.set_abort_limits(cfg.stage.abort_angle_deg, cfg.stage.abort_rate_deg_s)
        drive.command("ENABLE")
        stream.start(reset_counters=True)
        network.run_for(0.05)
        reason: str | None = None
        try:
            if not supervisor.tripped:
                self._start(request, shaker, stage)
        except SafetyRefusal:
            if not supervisor.tripped:  # a command beyond the bench's limits: the caller's input
                raise
        if supervisor.tripped:  # a device fell silent (or alarmed) before the drive started: an abort, not a refusal
            reason = supervisor.trips[0].reason
        expected = request.expected_duration_s()
        deadline = clock.now() + (timeout_s if timeout_s is not None else expected * 1.5 + 5.0)
        show = self.progress if self.progress is not None else sys.stderr.isatty()
        t_start = clock.now()
        bar = tqdm(total=round(expected, 1), unit="s", desc=f"{request.kind} {request.axis}", disable=not show,
                   file=sys.stderr, leave=False,
                   bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} s [{elapsed}<{remaining}{postfix}]")
        # a virtual clock jumps to the next frame or watchdog deadline; in real time, look at least every 20 ms
        poll_s = self.max_step_s if isinstance(clock, VirtualClock) else 0.02
        # the bar is drawn a few times a second of wall time, not at every poll, and at least every 1/20 of
        # the run's bench time: a virtual clock can run a whole sweep in under a second of wall time
        drawn_wall, drawn_bench = -math.inf, -math.inf  # wall time (s) and bench time (s) of the last drawing
        bench_step_s = expected / PROGRESS_STEPS_PER_RUN
        try:
            started = False
            while reason is None:
                network.poll(poll_s)
                if show and (time.monotonic() - drawn_wall >= 0.1 or clock.now() - drawn_bench >= bench_step_s):
                    drawn_wall, drawn_bench = time.monotonic(), clock.now()
                    bar.n = round(min(expected, clock.now() - t_start), 1)
                    if drive.status:
                        bar.set_postfix_str(progress_postfix(drive.status), refresh=False)
                    bar.refresh()
                state = drive.status.get("state") if drive.status else None
                if state in ("RAMP_UP", "RUNNING", "RAMP_DOWN"):
                    started = True
                if supervisor.tripped:
                    reason = supervisor.trips[0].reason
                    break
                if started and state in ("DONE", "READY"):
                    break
                if state == "FAULT":
                    reason = f"{drive.device} in FAULT"
                    break
                if clock.now() > deadline:
                    reason = f"{drive.device} did not finish within {deadline - t_start:.0f} s"
                    event(clock.now(), "timeout", reason)
                    drive.send_nowait("STOP", guarded=False, RampTime=cfg.safety.ramp_down_s)
                    break
        finally:
            bar.close()
        if reason is not None:
            # let the ramp-down happen (and be recorded)
            network.wait_until(lambda: drive.status.get("state") not in ("RAMP_UP", "RUNNING", "RAMP_DOWN"),
                               max(1.0, 5 * cfg.safety.ramp_down_s), poll_s=0.05)
            event(clock.now(), "aborted", reason)
        else:
            event(clock.now(), "excitation-done", f"{request.kind} {request.axis} finished")
        supervisor.disarm()
        try:
            stream.stop()
            network.run_for(0.02)
            if not supervisor.tripped or reason is None:
                drive.command("DISABLE")
        except CanError as exc:
            if reason is None:
                raise
            event(clock.now(), "error", f"shutdown after abort: {exc}")
        stream.flush()
        event(clock.now(), "session-end", "aborted" if reason else "complete")
        stats = stream.stats
        wall = time.perf_counter() - wall0
        insufficient = _insufficient({k: v.samples for k, v in stats.items()},
                                     {k: v.lost_samples for k, v in stats.items()},
                                     {k: v.corrupt_frames for k, v in stats.items()})
        if insufficient:
            event(clock.now(), "insufficient", insufficient)
        recorder.add_metadata("isobench.session", {
            "aborted": reason is not None, "reason": reason or "", "interrupted": "", "bench_duration_s": clock.now(),
            "insufficient": insufficient or "", "stream_stats": {k: v.as_dict() for k, v in stats.items()}})
        return SessionResult(
            output=output, aborted=reason is not None, reason=reason, bench_duration_s=clock.now(),
            wall_duration_s=wall, frames=recorder.frames_written,
            samples={k: v.samples for k, v in stats.items()},
            lost_samples={k: v.lost_samples for k, v in stats.items()},
            corrupt_frames={k: v.corrupt_frames for k, v in stats.items()},
            duplicate_frames={k: v.duplicate_frames for k, v in stats.items()},
            late_frames={k: v.late_frames for k, v in stats.items()}, events=events, insufficient=insufficient)

    def _start(self, r: ExcitationRequest, shaker: ShakerController | None, stage: RotaryStage | None) -> None:
        drive = shaker if r.device == "shaker" else stage
        assert drive is not None
        if r.kind == "sweep":
            drive.sine_sweep(r.axis, r.from_hz, r.to_hz, r.rate_oct_per_min, r.amplitude, spacing=r.spacing,
                             ramp_s=r.ramp_s)
        elif r.kind == "stepped":
            drive.stepped_sine(r.axis, r.from_hz, r.to_hz, r.steps_per_octave, r.amplitude, r.dwell_s,
                               r.settle_s, r.ramp_s)
        elif not isinstance(drive, ShakerController):
            raise SessionError("random excitation: translations only")
        else:
            psd = self.isolator.random_vibration
            if psd is None:
                raise SessionError("random: the isolator file has no [random_vibration] PSD")
            f = [float(x) for x in psd.frequencies_hz]
            lv = [float(x) * r.amplitude.value ** 2 for x in psd.psd_g2_per_hz]
            keep = [i for i, fi in enumerate(f) if r.from_hz <= fi <= r.to_hz]
            if len(keep) < 2:
                raise SessionError(f"random: fewer than 2 PSD breakpoints within {r.from_hz:g}-{r.to_hz:g} Hz")
            drive.random(r.axis, [f[i] for i in keep], [lv[i] for i in keep], r.duration_s, r.ramp_s)
