"""The lab's everyday bench commands: status, stop, monitor — on the bench file's bus, real or served.

Each opens the bench bus as a host (:class:`drivers.can.network.CanNetwork` in real time, interface
timestamps rebased to bench time) beside whatever else is on it (another host running a sweep, say):

- :func:`bench_status` pings every device (protocol version, state, alarms, heartbeat age) and
  measures the bus over a short listening window (frames per second, estimated load, error frames,
  undecodable frames, the interface's bus state).
- :func:`bench_stop` brings every drive to rest: ``STOP`` over the bench's ramp-down time, ``ABORT`` when
  a drive does not acknowledge, whoever started it.
- :class:`BenchMonitor` reports the per-sensor RMS level (the dynamic part of the acceleration, g) and
  the drives' state and frequency a few times a second, optionally recording everything it hears.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np

from bench.config import BenchConfig
from bench.recording import SessionRecorder
from drivers.can.bus import open_bus
from drivers.can.clock import MonotonicClock
from drivers.can.device import Alarm, DeviceClient
from drivers.can.errors import CanError
from drivers.can.network import CanNetwork
from drivers.can.protocol import dbc_path
from drivers.can.shaker import ShakerController
from drivers.can.stage import RotaryStage
from drivers.can.stream import SensorNode, SensorStream
from drivers.samples import SampleBlock

G = 9.80665
#: Drive states in which the drive moves.
MOVING = ("RAMP_UP", "RUNNING", "RAMP_DOWN")
#: Bits of a CAN FD frame outside its data field, without stuff bits: arbitration phase (SOF, 11-bit id,
#: RRS, IDE, FDF, res, BRS) and end (CRC delimiter, ACK, EOF, intermission) at the nominal rate …
_NOMINAL_BITS = 17 + 14
#: … and the data phase's control and checksum (ESI, DLC, stuff count, CRC-17/21) at the data rate.
_DATA_OVERHEAD_BITS = 5 + 4 + 21


def frame_time_s(msg: can.Message, bitrate: float, data_bitrate: float) -> float:
    """Time ``msg`` occupies the bus (s), stuff bits left out (a lower bound within ~10 %)."""
    data_bits = _DATA_OVERHEAD_BITS + 8 * len(msg.data)
    if msg.is_fd and msg.bitrate_switch:
        return _NOMINAL_BITS / bitrate + data_bits / data_bitrate
    return (_NOMINAL_BITS + data_bits) / bitrate


def open_host(config: BenchConfig) -> CanNetwork:
    """The bench bus as a host in real time (frames stamped with bench time on receipt)."""
    return CanNetwork(open_bus(config.bus), MonotonicClock(), owns_bus=True, rebase_timestamps=True)


def _clients(config: BenchConfig, network: CanNetwork) -> tuple[dict[str, DeviceClient], SensorStream]:
    tm = config.timing
    kw: dict[str, Any] = {"ack_timeout_s": tm.ack_timeout_s, "retries": tm.retries,
                          "heartbeat_period_s": tm.heartbeat_period_s}
    drives: dict[str, DeviceClient] = {}
    if config.shaker is not None:
        drives["shaker"] = ShakerController(network, **kw)
    if config.stage is not None:
        drives["stage"] = RotaryStage(network, **kw)
    stream = SensorStream(network, [SensorNode(s.name, s.node, s.gyro) for s in config.sensors],
                          keep_blocks=False, **kw)
    return drives, stream


class BusMeter:
    """A network tap counting the frames on the bus (received, and this host's own), their bus time, error frames."""

    def __init__(self, network: CanNetwork, bitrate: float, data_bitrate: float) -> None:
        self.network = network
        self.bitrate, self.data_bitrate = float(bitrate), float(data_bitrate)
        self.frames = 0
        self.busy_s = 0.0
        self.error_frames = 0
        self.t0 = network.clock.now()
        network.add_tap(self._tap)

    def _tap(self, frames: Sequence[can.Message]) -> None:
        for m in frames:
            self.frames += 1
            self.busy_s += frame_time_s(m, self.bitrate, self.data_bitrate)
            self.error_frames += bool(m.is_error_frame)

    def reading(self) -> dict[str, float]:
        """Frames per second, load (fraction of the bus time), error frames since the start."""
        span = max(1e-9, self.network.clock.now() - self.t0)
        return {"window_s": span, "frames_per_s": self.frames / span, "load": self.busy_s / span,
                "error_frames": float(self.error_frames)}


@dataclass
class DeviceStatus:
    """What one device answered.

    Attributes
    ----------
    name : str
    answered : bool
        It acknowledged a ``PING``.
    protocol_version : float or None
        The ``Detail`` of its ``PING`` acknowledgement.
    state : str or None
        From its heartbeat (drives: their status frame's state when fresher).
    alarms : list of str
        Alarm frames heard while listening (``CODE (SEVERITY)``).
    heartbeat_age_s : float or None
        Bench time since its last heartbeat (s); None when none came.
    decode_errors : int
        Frames of the device that could not be decoded.
    error : str or None
        Why it did not answer.
    """

    name: str
    answered: bool
    protocol_version: float | None
    state: str | None
    alarms: list[str]
    heartbeat_age_s: float | None
    decode_errors: int
    error: str | None = None


@dataclass
class StatusReport:
    """``bench status``: every device and the bus."""

    bench: str
    bus: str
    host_protocol_version: float
    devices: list[DeviceStatus]
    bus_reading: dict[str, float] = field(default_factory=dict)
    bus_state: str = ""

    @property
    def all_answered(self) -> bool:
        return all(d.answered for d in self.devices)

    def as_json(self) -> dict[str, Any]:
        return {"bench": self.bench, "bus": self.bus, "host_protocol_version": self.host_protocol_version,
                "all_answered": self.all_answered, "bus_state": self.bus_state, **self.bus_reading,
                "devices": {d.name: {k: v for k, v in d.__dict__.items() if k != "name"} for d in self.devices}}

    def text(self) -> str:
        r = self.bus_reading
        lines = [f"bench {self.bench} on {self.bus}: {r.get('frames_per_s', 0):.0f} frames/s, "
                 f"load {100 * r.get('load', 0):.1f} %, {int(r.get('error_frames', 0))} error frames"
                 + (f", bus state {self.bus_state}" if self.bus_state else "")]
        for d in self.devices:
            if not d.answered:
                lines.append(f"  {d.name:10s} NO ANSWER ({d.error})")
                continue
            age = "-" if d.heartbeat_age_s is None else f"{1e3 * d.heartbeat_age_s:.0f} ms"
            lines.append(f"  {d.name:10s} protocol {d.protocol_version:g}  {d.state or '?':9s} heartbeat {age}"
                         + (f"  alarms: {', '.join(d.alarms)}" if d.alarms else "")
                         + (f"  {d.decode_errors} undecodable frames" if d.decode_errors else ""))
        return "\n".join(lines)


def bench_status(config: BenchConfig, listen_s: float | None = None) -> StatusReport:
    """Ping every device of ``config`` and measure its bus (``listen_s``: default 5 heartbeat periods)."""
    listen = listen_s if listen_s is not None else max(0.25, 5 * config.timing.heartbeat_period_s)
    network = open_host(config)
    try:
        meter = BusMeter(network, config.bus.bitrate, config.bus.data_bitrate)
        drives, stream = _clients(config, network)
        clients = {**drives, **stream.nodes}
        alarms: dict[str, list[str]] = {name: [] for name in clients}
        for name, c in clients.items():
            c.add_alarm_listener(_alarm_collector(alarms[name]))
        network.run_for(listen)
        out = []
        for name, c in clients.items():
            try:
                ack = c.ping()
            except CanError as exc:
                out.append(DeviceStatus(name, False, None, c.heartbeat_state, alarms[name], _age(c), c.decode_errors,
                                        str(exc).splitlines()[0]))
                continue
            state = c.heartbeat_state
            if c.status and c.status_time_s is not None and name in drives:
                state = str(c.status.get("state", state))
            out.append(DeviceStatus(name, True, ack.detail, state, alarms[name], _age(c), c.decode_errors))
        state = getattr(network.bus, "state", None)
        return StatusReport(config.name, f"{config.bus.interface}:{config.bus.channel}", network.codec.protocol_version,
                            out, meter.reading(), getattr(state, "name", "") if state is not None else "")
    finally:
        network.close()


def _alarm_collector(into: list[str]) -> Callable[[Alarm], None]:
    def collect(alarm: Alarm) -> None:
        into.append(f"{alarm.code} ({alarm.severity})")
    return collect


def _age(c: DeviceClient) -> float | None:
    a = c.heartbeat_age()
    return None if math.isinf(a) else a


@dataclass(frozen=True)
class StopResult:
    """``bench stop``: per drive, the command that was acknowledged (None: none was) and its final state."""

    drives: dict[str, tuple[str | None, str | None]]

    @property
    def all_acknowledged(self) -> bool:
        return all(cmd is not None for cmd, _ in self.drives.values())

    def text(self) -> str:
        return "\n".join(f"{name}: {cmd + ' acknowledged' if cmd else 'NO ACKNOWLEDGEMENT'}, state {state or '?'}"
                         for name, (cmd, state) in self.drives.items())


def bench_stop(config: BenchConfig) -> StopResult:
    """Every drive to rest now: ``STOP`` over the bench's ramp-down time, ``ABORT`` if a drive does not answer."""
    network = open_host(config)
    try:
        drives, _ = _clients(config, network)
        ramp = config.safety.ramp_down_s
        done: dict[str, tuple[str | None, str | None]] = {}
        for name, d in drives.items():
            cmd: str | None = None
            for command, fields in (("STOP", {"RampTime": ramp}), ("ABORT", {})):
                try:
                    d.command(command, **fields)
                except CanError:
                    continue
                cmd = command
                break
            done[name] = (cmd, None)
        # wait for the ramps to end (status frames say so)
        network.wait_until(lambda: all(str(d.status.get("state")) not in MOVING for d in drives.values()),
                           ramp + 1.0, poll_s=0.02)
        return StopResult({name: (cmd, str(drives[name].status.get("state", drives[name].heartbeat_state)))
                           for name, (cmd, _) in done.items()})
    finally:
        network.close()


class BenchMonitor:
    """Live levels of a bench: per-sensor RMS (g, the dynamic part) and drive state, every ``interval_s``.

    Sensor nodes that are not streaming are started (without resetting their counters, so another
    host's session is not disturbed) and stopped again at the end; nodes already streaming are left alone.

    Parameters
    ----------
    config : BenchConfig
    interval_s : float
        Refresh period (s).
    record : path, optional
        Record every frame, sample block and status heard into this MCAP.
    """

    def __init__(self, config: BenchConfig, interval_s: float = 0.25, record: str | Path | None = None) -> None:
        self.config = config
        self.interval_s = float(interval_s)
        self.network = open_host(config)
        self.recorder: SessionRecorder | None = None
        try:
            self.drives, self.stream = _clients(config, self.network)
            if record is not None:
                meta = {"isobench.kind": "bench-monitor", "bench_config": config.text, "bench_name": config.name,
                        "sensors": json.dumps([s.as_json() for s in config.sensors]), "simulated": "false"}
                self.recorder = SessionRecorder(record, metadata=meta, attachments={
                    "bench.toml": config.text, "isobench.dbc": dbc_path().read_text(encoding="utf-8")})
                self.network.add_tap(self.recorder.write_can_frames)
                self.stream.add_block_listener(self.recorder.write_samples)
                for c in (*self.drives.values(), *self.stream.nodes.values()):
                    c.add_status_listener(self.recorder.write_status)
                    c.add_command_listener(self.recorder.write_command)
        except BaseException:
            self.close()
            raise
        self._window: dict[str, list[np.ndarray]] = {s.name: [] for s in config.sensors}
        self.stream.add_block_listener(self._on_block)
        self._started: list[str] = []

    def _on_block(self, block: SampleBlock) -> None:
        if block.accel is not None and block.sensor in self._window:
            self._window[block.sensor].append(block.accel)

    def _start_streams(self) -> None:
        """Start the nodes that are silent after a short listen."""
        self.network.run_for(max(0.1, 3 * self.config.timing.heartbeat_period_s))
        streaming = {name for name, st in self.stream.stats.items() if st.samples > 0}
        for s in self.config.sensors:
            if s.name not in streaming:
                self.stream.nodes[s.name].command("START_STREAM")
                self._started.append(s.name)

    def reading(self) -> dict[str, Any]:
        """The levels since the previous reading."""
        sensors: dict[str, Any] = {}
        for name, parts in self._window.items():
            if parts:
                a = np.concatenate(parts)
                rms = np.sqrt(np.mean((a - a.mean(axis=0)) ** 2, axis=0)) / G
                sensors[name] = {"rms_g": [round(float(v), 6) for v in rms], "samples": int(a.shape[0])}
            else:
                sensors[name] = {"rms_g": None, "samples": 0}
            parts.clear()
        drives = {}
        for name, d in self.drives.items():
            st = d.status
            drives[name] = {"state": str(st.get("state", d.heartbeat_state)) if st or d.heartbeat_state else None,
                            "frequency_hz": float(st.get("frequency_hz", 0.0)) if st else None,
                            "amplitude": float(st.get("amplitude", 0.0)) if st else None}
        lost = {name: st.lost_samples for name, st in self.stream.stats.items()}
        return {"time_s": round(self.network.clock.now(), 4), "sensors": sensors, "drives": drives,
                "lost_samples": lost}

    def readings(self, duration_s: float | None = None) -> Iterator[dict[str, Any]]:
        """Readings every :attr:`interval_s` for ``duration_s`` (None: until the caller stops iterating)."""
        self._start_streams()
        end = math.inf if duration_s is None else self.network.clock.now() + duration_s
        while self.network.clock.now() < end:
            self.network.run_for(min(self.interval_s, max(0.0, end - self.network.clock.now())))
            yield self.reading()

    def close(self) -> None:
        """Stop the nodes this monitor started, close the recording and the bus (idempotent)."""
        try:
            for name in self._started if hasattr(self, "_started") else ():
                try:
                    self.stream.nodes[name].command("STOP_STREAM")
                except CanError:
                    pass
            if hasattr(self, "stream"):
                self.stream.flush()
        finally:
            self._started = []
            if self.recorder is not None:
                self.recorder.close()
                self.recorder = None
            self.network.close()


def format_reading(reading: dict[str, Any]) -> list[str]:
    """Terminal lines of one monitor reading."""
    lines = []
    for name, d in reading["drives"].items():
        f = d["frequency_hz"]
        lines.append(f"{name:10s} {d['state'] or '?':9s}" + (f" {f:8.2f} Hz  amplitude {d['amplitude']:.3g}"
                                                            if f is not None else ""))
    for name, s in reading["sensors"].items():
        rms = s["rms_g"]
        lines.append(f"{name:10s} " + ("  ".join(f"{ax} {v:8.4f} g" for ax, v in zip("xyz", rms, strict=True))
                                       if rms is not None else "no samples"))
    return lines


def run_monitor(monitor: BenchMonitor, duration_s: float | None, emit: Callable[[dict[str, Any]], None]) -> None:
    """Feed readings to ``emit`` until ``duration_s`` passed or Ctrl-C; always closes the monitor."""
    try:
        for reading in monitor.readings(duration_s):
            emit(reading)
    except KeyboardInterrupt:
        pass
    finally:
        monitor.close()
