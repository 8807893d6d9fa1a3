"""The simulated sensor nodes: a :class:`~bench.sim.sensors.SimulatedSensor` on the bus, and the batch
encoder of their streaming frames.

The sensor samples its platform on its own clock all the time; while streaming, the node numbers its
samples from the last ``RESET_COUNTER`` and buffers them; the bench takes the buffered frames of all
nodes (:meth:`SimSensorNode.take`) and encodes them together (:func:`encode_stream_frames`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import can
import numpy as np
from numpy.typing import NDArray

from bench.config import SensorConfig
from bench.sim.devices.device import OK, CommandHandler, Reply, SimDevice
from bench.sim.sensors import SensorSpec, SimulatedSensor
from drivers.can.stream_codec import StreamCodec
from ident.kinematics.frames import G0

if TYPE_CHECKING:
    from bench.sim.devices.bench import SimulatedBench

FloatArray = NDArray[np.floating[Any]]

#: A frame leaves the node this long after its last sample (s).
SEND_DELAY_S = 5e-5


@dataclass(frozen=True)
class NodeFrames:
    """Streaming frames of one node, ready to encode (F frames of S sample slots).

    Attributes
    ----------
    counter : (F,) int64 array
        Counter of each frame's first sample.
    timestamp_us : (F,) int64 array
        Node clock at each frame's first sample (µs).
    accel : (F, S, 3) array
        Specific force (m/s²): frame, sample slot, sensor axis; unused slots are 0.
    gyro : (F, S, 3) array or None
        Angular rate (rad/s), for gyro nodes.
    nsamples : (F,) int64 array
        Valid samples per frame.
    send_time_s : (F,) array
        Bench time at which each frame is sent.
    """

    counter: NDArray[np.int64]
    timestamp_us: NDArray[np.int64]
    accel: FloatArray
    gyro: FloatArray | None
    nsamples: NDArray[np.int64]
    send_time_s: FloatArray

    @property
    def count(self) -> int:
        """Number of frames F."""
        return int(self.counter.size)


class SimSensorNode(SimDevice):
    """A simulated accelerometer (and gyro) node: a :class:`~bench.sim.sensors.SimulatedSensor` on the bus.

    The sensor samples its platform on its own clock all the time; while streaming, the node numbers
    its samples from the last ``RESET_COUNTER`` and sends them in streaming frames stamped with its
    own clock.
    """

    command_frame = "SENSOR_CMD"

    def __init__(self, bench: SimulatedBench, cfg: SensorConfig, seed: int) -> None:
        super().__init__(bench, cfg.name)
        self.cfg = cfg
        n = cfg.node
        self.ack_frame, self.heartbeat_frame = f"SENSOR_ACK_{n}", f"SENSOR_HEARTBEAT_{n}"
        self.status_frame, self.alarm_frame = f"SENSOR_STATUS_{n}", f"SENSOR_ALARM_{n}"
        self.sync_frame = f"SENSOR_SYNC_{n}"
        self.stream = StreamCodec.for_node(n, cfg.gyro, bench.codec.db)
        self.spf = self.stream.samples_per_frame
        self.fs = cfg.sample_rate_hz
        self.period_us = 1e6 / self.fs
        half_band = math.sqrt(self.fs / 2.0)
        acc_fs = min(cfg.accel_range_g * G0, self.stream.accel_range)
        gyr_fs = min(math.radians(cfg.gyro_range_deg_s), self.stream.gyro_range or math.inf)
        self.sensor = SimulatedSensor(SensorSpec(
            name=cfg.name, platform="payload" if cfg.platform == "payload" else "base",
            position_m=np.asarray(cfg.position_m, dtype=np.float64),
            orientation=np.asarray(cfg.orientation, dtype=np.float64),
            sample_rate_hz=self.fs, accel=True, gyro=cfg.gyro,
            accel_noise_density=cfg.accel_noise_m_s2 / half_band, gyro_noise_density=cfg.gyro_noise_rad_s / half_band,
            accel_bias=np.asarray(cfg.accel_bias_m_s2, dtype=np.float64),
            gyro_bias=np.asarray(cfg.gyro_bias_rad_s, dtype=np.float64),
            accel_lsb=self.stream.accel_scale, gyro_lsb=self.stream.gyro_scale or 0.0,
            accel_full_scale=acc_fs, gyro_full_scale=gyr_fs, clock_ppm=cfg.clock_ppm, seed=seed))
        # largest readings after quantisation: a sample at these values is saturated
        self.accel_range = math.floor(acc_fs / self.stream.accel_scale) * self.stream.accel_scale
        gl = self.stream.gyro_scale or 0.0
        self.gyro_range = math.floor(gyr_fs / gl) * gl if gl and math.isfinite(gyr_fs) else gyr_fs
        self.streaming = False
        self.stream_from_s = math.inf   # bench time from which samples are streamed
        self.reset_k = 0                # sample index that carries counter 0
        self._reset_pending = False
        self._clear()
        self.frames_sent = 0
        self.flags_latched = 0
        self._next_status = 0.0
        self._last_sat_alarm = -math.inf
        self.status_period_s = 1.0

    def clock_s(self, t: float) -> float:
        """The node's clock at bench time ``t`` (s): the clock that stamps its samples."""
        return self.sensor.node_clock_at(t)

    def wants_heartbeat(self, t: float) -> bool:
        return not self.streaming  # a streaming node's frames are its heartbeat

    def heartbeat_state(self, t: float) -> str:
        return "STREAMING" if self.streaming else "IDLE"

    def on_command(self, msg: can.Message, t: float) -> None:
        if len(msg.data) >= 3 and msg.data[2] == self.cfg.node:   # Target (byte 2)
            super().on_command(msg, t)

    # ------------------------------------------------------------------ command handlers
    def reset_counter(self, s: dict[str, Any], t: float) -> Reply:
        """``RESET_COUNTER``: the next sample streamed carries counter 0."""
        self._reset_pending = True
        self._clear()
        return OK

    def start_stream(self, s: dict[str, Any], t: float) -> Reply:
        """``START_STREAM``: stream the samples taken from now on."""
        if not self.streaming:
            self.stream_from_s = t
        self.streaming = True
        return OK

    def stop_stream(self, s: dict[str, Any], t: float) -> Reply:
        """``STOP_STREAM``: send what is buffered (the rest as one short frame) and stop."""
        if self.streaming and self._c.size:
            self.bench.flush_partial(self)
        self.streaming = False
        self.stream_from_s = math.inf
        return OK

    handlers: ClassVar[dict[str, CommandHandler]] = {
        "PING": SimDevice.ping, "RESET_COUNTER": reset_counter, "START_STREAM": start_stream,
        "STOP_STREAM": stop_stream}

    # ------------------------------------------------------------------ samples
    def _clear(self) -> None:
        self._c: NDArray[np.int64] = np.zeros(0, dtype=np.int64)
        self._tau: FloatArray = np.zeros(0)
        self._tb: FloatArray = np.zeros(0)
        self._a: FloatArray = np.zeros((0, 3))
        self._g: FloatArray = np.zeros((0, 3))

    def sample(self, motion: Any) -> None:
        """Let the sensor sample ``motion`` (platform motion on the plant grid); keep what is streamed."""
        block = self.sensor.sample(motion)
        if not self.streaming or len(block) == 0:
            return
        tb = self.sensor.bench_time_of(block.counter)
        keep = tb > self.stream_from_s
        if self._reset_pending and keep.any():
            self.reset_k = int(block.counter[np.argmax(keep)])
            self._reset_pending = False
        keep &= block.counter >= self.reset_k
        if not keep.all():
            if not keep.any():
                return
            sel = np.flatnonzero(keep)
        else:
            sel = slice(None)  # type: ignore[assignment]
        assert block.accel is not None
        self._c = np.concatenate([self._c, block.counter[sel] - self.reset_k])
        self._tau = np.concatenate([self._tau, block.time_s[sel]])
        self._tb = np.concatenate([self._tb, tb[sel]])
        self._a = np.vstack([self._a, block.accel[sel]])
        if block.gyro is not None:
            self._g = np.vstack([self._g, block.gyro[sel]])

    def take(self, partial: bool = False) -> NodeFrames | None:
        """Remove the buffered full frames (or everything, as one short frame, when ``partial``).

        Returns None when there is nothing to send.
        """
        s = self.spf
        n = self._c.size if partial else (self._c.size // s) * s
        if n == 0:
            return None
        per = n if partial else s
        nf = n // per
        acc = np.zeros((nf, s, 3))
        acc[:, :per] = self._a[:n].reshape(nf, per, 3)
        gy = None
        if self.cfg.gyro:
            gy = np.zeros((nf, s, 3))
            gy[:, :per] = self._g[:n].reshape(nf, per, 3)
        first = np.arange(nf) * per
        out = NodeFrames(counter=self._c[first], timestamp_us=np.rint(self._tau[first] * 1e6).astype(np.int64),
                         accel=acc, gyro=gy, nsamples=np.full(nf, per, dtype=np.int64),
                         send_time_s=self._tb[first + per - 1] + SEND_DELAY_S)   # sent just after its last sample
        self._c, self._tau, self._tb, self._a = self._c[n:], self._tau[n:], self._tb[n:], self._a[n:]
        if self.cfg.gyro:
            self._g = self._g[n:]
        return out

    def note_flags(self, flags: NDArray[np.int64], t_frames: FloatArray) -> None:
        """Count frames sent with saturation ``flags``; raise a (rate-limited) saturation alarm."""
        self.frames_sent += flags.size
        f = int(np.bitwise_or.reduce(flags)) if flags.size else 0
        self.flags_latched |= f
        if f and t_frames[-1] - self._last_sat_alarm > 1.0:
            self._last_sat_alarm = float(t_frames[-1])
            self.send(float(t_frames[-1]), self.alarm_frame, {
                "Timestamp": int(t_frames[-1] * 1e6) & 0xFFFFFFFF, "Code": "SENSOR_SATURATION",
                "Severity": "WARNING", "Axis": "X", "Active": 1, "Value": self.accel_range / G0,
                "Limit": self.accel_range / G0})

    def periodic(self, t0: float, t1: float) -> None:
        """Send the heartbeats and the 1 Hz status frames due in (t0, t1]."""
        self.heartbeats(t0, t1)
        while self._next_status <= t1 + 1e-12:
            tk = self._next_status
            self._next_status += self.status_period_s
            self.send(tk, self.status_frame, {"Timestamp": self.clock_us(tk),
                                              "State": "STREAMING" if self.streaming else "IDLE",
                                              "Flags": self.flags_latched, "Temperature": 25,
                                              "SampleRate": self.fs, "FramesSent": self.frames_sent & 0xFFFFFFFF})
            self.flags_latched = 0


@dataclass(frozen=True)
class EncodedFrames:
    """One node's streaming frames as CAN messages.

    Attributes
    ----------
    node : SimSensorNode
    messages : list of can.Message
        In counter order, stamped with their send time.
    flags : (F,) int64 array
        Saturation bits of each frame (0-2 accel x, y, z; 3-5 gyro x, y, z).
    send_time_s : (F,) array
        Bench send time of each frame (s).
    """

    node: SimSensorNode
    messages: list[can.Message]
    flags: NDArray[np.int64]
    send_time_s: FloatArray


def encode_stream_frames(parts: Sequence[tuple[SimSensorNode, NodeFrames]]) -> list[EncodedFrames]:
    """Encode the frames of nodes sharing one frame layout (all with gyro, or all without) in one call.

    The saturation flags are set where a valid sample reaches the node's quantised range.
    """
    if not parts:
        return []
    codec = parts[0][0].stream
    frames = [f for _, f in parts]
    acc = np.concatenate([f.accel for f in frames])
    gyro = np.concatenate([f.gyro for f in frames if f.gyro is not None]) if frames[0].gyro is not None else None
    ns = np.concatenate([f.nsamples for f in frames])
    t_send = np.concatenate([f.send_time_s for f in frames])
    period = np.concatenate([np.full(f.count, node.period_us) for node, f in parts])
    rng_a = np.concatenate([np.full(f.count, node.accel_range) for node, f in parts])
    valid = np.arange(codec.samples_per_frame)[None, :] < ns[:, None]
    sat = ((np.abs(acc) >= rng_a[:, None, None] * (1 - 1e-9)) & valid[:, :, None]).any(axis=1)
    flags = sat @ np.array([1, 2, 4])
    if gyro is not None:
        rng_g = np.concatenate([np.full(f.count, node.gyro_range) for node, f in parts])
        sat_g = ((np.abs(gyro) >= rng_g[:, None, None] * (1 - 1e-9)) & valid[:, :, None]).any(axis=1)
        flags = flags | (sat_g @ np.array([8, 16, 32]))
    data = codec.encode(np.concatenate([f.counter for f in frames]), np.concatenate([f.timestamp_us for f in frames]),
                        period, acc, gyro, nsamples=ns, flags=flags)
    raw = data.tobytes()
    L = codec.length
    ts = t_send.tolist()
    Message = can.Message
    out = []
    i = 0
    for node, f in parts:
        fid = node.stream.frame_id
        nf = f.count
        msgs = [Message(arbitration_id=fid, data=raw[j * L:(j + 1) * L], is_fd=True, bitrate_switch=True,
                        is_extended_id=False, timestamp=ts[j]) for j in range(i, i + nf)]
        out.append(EncodedFrames(node, msgs, flags[i:i + nf], t_send[i:i + nf]))
        i += nf
    return out
