"""Sensor node streams: streaming frames → :class:`drivers.samples.SampleBlock` per sensor.

Each node stamps its frames with the counter of their first sample and its own clock.  The stream
unwraps both (they are 32-bit on the wire), puts frames back in counter order within a small reorder
window, and cuts a new block wherever samples are missing: a lost frame is detected and counted
(``SampleBlock.lost_before``), never interpolated.  Duplicated, late (arrived after their place was
passed) and corrupt frames (bad CRC, length or header) are counted and dropped.  Nothing in the
receive path raises because of a frame's content; an exception of a block listener propagates (see
:mod:`drivers.can.network`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass

import can
import numpy as np
from numpy.typing import NDArray

from drivers.can.device import Ack, DeviceClient
from drivers.can.errors import ProtocolError
from drivers.can.network import CanNetwork
from drivers.can.protocol import MAX_SENSOR_NODES
from drivers.can.stream_codec import StreamCodec
from drivers.samples import SampleBlock

#: Frames remembered per node to tell a duplicate from a late frame.
RECENT_FRAMES = 512
_WRAP = 1 << 32
_HALF = 1 << 31


@dataclass(frozen=True)
class SensorNode:
    """A sensor node of the bench.

    Attributes
    ----------
    name : str
        Sensor name (as in the bench configuration and the recordings).
    node : int
        Node number on the bus (1 … 8).
    gyro : bool
        Whether the node carries a gyro (streams ``SENSOR_IMU_n`` instead of ``SENSOR_ACC_n``).
    """

    name: str
    node: int
    gyro: bool = False


@dataclass
class StreamStats:
    """Counters of one sensor's stream.

    Attributes
    ----------
    frames : int
        Frames accepted.
    samples : int
        Samples delivered in blocks.
    lost_samples, lost_frames : int
        Samples (frames) missing in the counter sequence.
    duplicate_frames, late_frames, corrupt_frames : int
        Frames dropped: seen before; arrived after their place was passed; bad CRC / length / header.
    """

    frames: int = 0
    samples: int = 0
    lost_samples: int = 0
    lost_frames: int = 0
    duplicate_frames: int = 0
    late_frames: int = 0
    corrupt_frames: int = 0

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


class _NodeStream:
    """Reassembly state of one node."""

    def __init__(self, sensor: SensorNode, codec: StreamCodec, reorder_frames: int) -> None:
        self.sensor = sensor
        self.codec = codec
        self.spf = codec.samples_per_frame
        self.hold = max(0, int(reorder_frames)) * self.spf
        self.stats = StreamStats()
        self.ref_counter: int | None = None
        self.ref_time: int | None = None
        self.next_expected: int | None = None
        self.recent: NDArray[np.int64] = np.zeros(0, dtype=np.int64)   # first counters of recent frames
        self._pend: list[tuple[NDArray[np.int64], ...]] = []
        self._pend_f: list[tuple[NDArray[np.float64], NDArray[np.float64] | None]] = []

    def expect(self, counter: int) -> None:
        """The next sample expected has counter ``counter`` (after a counter reset)."""
        self.next_expected = counter
        self.ref_counter = counter
        self.ref_time = None

    def ingest(self, payloads: list[bytes | bytearray]) -> None:
        good = [p for p in payloads if len(p) == self.codec.length]
        self.stats.corrupt_frames += len(payloads) - len(good)
        if not good:
            return
        f = self.codec.decode(self.codec.as_array(good))
        ok = f.crc_ok & (f.nsamples >= 1) & (f.nsamples <= self.spf) & (f.period_us > 0)
        bad = int(ok.size - np.count_nonzero(ok))
        if bad:
            self.stats.corrupt_frames += bad
            sel = np.flatnonzero(ok)
            if sel.size == 0:
                return
            c, ts, ns, per = f.counter[sel], f.timestamp_us[sel], f.nsamples[sel], f.period_us[sel]
            acc = f.accel[sel]
            gyr = f.gyro[sel] if f.gyro is not None else None
        else:
            c, ts, ns, per, acc, gyr = f.counter, f.timestamp_us, f.nsamples, f.period_us, f.accel, f.gyro
        if self.ref_counter is None:
            self.ref_counter = int(c[0])
        if self.ref_time is None:
            self.ref_time = int(ts[0])
        uc = self.ref_counter + ((c - self.ref_counter + _HALF) % _WRAP) - _HALF
        ut = self.ref_time + ((ts - self.ref_time + _HALF) % _WRAP) - _HALF
        self.ref_counter = max(self.ref_counter, int(uc.max()))
        self.ref_time = max(self.ref_time, int(ut.max()))
        self._pend.append((uc, ut, ns, np.zeros_like(uc)))
        self._pend_f.append((np.concatenate([per[:, None], acc.reshape(acc.shape[0], -1)], axis=1),
                             None if gyr is None else gyr.reshape(gyr.shape[0], -1)))

    def emit(self, final: bool = False) -> list[SampleBlock]:
        if not self._pend:
            return []
        if len(self._pend) == 1:
            uc, ut, ns, _ = self._pend[0]
            fa, fg = self._pend_f[0]
        else:
            uc = np.concatenate([p[0] for p in self._pend])
            ut = np.concatenate([p[1] for p in self._pend])
            ns = np.concatenate([p[2] for p in self._pend])
            fa = np.concatenate([p[0] for p in self._pend_f])
            fg = None if self._pend_f[0][1] is None else np.concatenate(
                [p[1] for p in self._pend_f if p[1] is not None])
        self._pend.clear()
        self._pend_f.clear()
        # order by counter; drop exact repeats inside the batch
        if uc.size > 1 and bool(np.any(uc[1:] < uc[:-1])):
            order = np.argsort(uc, kind="stable")
            uc, ut, ns, fa = uc[order], ut[order], ns[order], fa[order]
            fg = fg[order] if fg is not None else None
        keep = np.ones(uc.size, dtype=bool)
        keep[1:] = uc[1:] != uc[:-1]
        self.stats.duplicate_frames += int(uc.size - np.count_nonzero(keep))
        # frames whose place was already passed
        if self.next_expected is not None:
            old = keep & (uc < self.next_expected)
            if old.any():
                seen = np.isin(uc[old], self.recent)
                self.stats.duplicate_frames += int(np.count_nonzero(seen))
                self.stats.late_frames += int(seen.size - np.count_nonzero(seen))
                keep &= ~old
        # deliver the frames that continue the stream without a gap; after a gap, hold frames back until
        # the missing one arrives or ``hold`` samples have come after them (then the gap is a loss)
        ready = keep.copy()
        kept = np.flatnonzero(keep)
        if not final and self.hold and kept.size:
            u = uc[kept]
            e = u + ns[kept]
            start = self.next_expected if self.next_expected is not None else int(u[0])
            cont = np.empty(u.size, dtype=bool)
            cont[0] = u[0] == start
            cont[1:] = u[1:] == e[:-1]
            chain = u.size if cont.all() else int(np.argmin(cont))
            ok = u <= int(u[-1]) - self.hold
            ok[:chain] = True
            ready[kept[~ok]] = False
        if (keep & ~ready).any():
            held = keep & ~ready
            self._pend.append((uc[held], ut[held], ns[held], np.zeros(int(held.sum()), dtype=np.int64)))
            self._pend_f.append((fa[held], fg[held] if fg is not None else None))
        sel = np.flatnonzero(ready)
        if sel.size == 0:
            return []
        uc, ut, ns, fa = uc[sel], ut[sel], ns[sel], fa[sel]
        fg = fg[sel] if fg is not None else None
        self.recent = np.concatenate([self.recent, uc])[-RECENT_FRAMES:]
        self.stats.frames += int(sel.size)
        # contiguous runs: frame k+1 must start where frame k ended
        ends = uc + ns
        breaks = np.flatnonzero(uc[1:] != ends[:-1]) + 1
        blocks = []
        for run in np.split(np.arange(uc.size), breaks):
            blocks.append(self._block(uc[run], ut[run], ns[run], fa[run], fg[run] if fg is not None else None))
        return blocks

    def _block(self, uc: NDArray[np.int64], ut: NDArray[np.int64], ns: NDArray[np.int64],
               fa: NDArray[np.float64], fg: NDArray[np.float64] | None) -> SampleBlock:
        spf = self.spf
        lost = 0
        first = int(uc[0])
        if self.next_expected is not None and first > self.next_expected:
            lost = first - self.next_expected
        self.stats.lost_samples += lost
        self.stats.lost_frames += -(-lost // spf)
        idx = np.arange(spf)
        valid = idx[None, :] < ns[:, None]  # (F, S)
        period = fa[:, 0]
        counter = (uc[:, None] + idx[None, :])[valid]
        time_s = ((ut[:, None] + idx[None, :] * period[:, None]) * 1e-6)[valid]
        accel = fa[:, 1:].reshape(-1, spf, 3)[valid]
        gyro = fg.reshape(-1, spf, 3)[valid] if fg is not None else None
        self.next_expected = int(uc[-1] + ns[-1])
        self.stats.samples += int(counter.size)
        return SampleBlock(sensor=self.sensor.name, counter=counter.astype(np.int64), time_s=time_s,
                           accel=accel, gyro=gyro, lost_before=lost)


class SensorStream:
    """Streams of a set of sensor nodes on one network.

    Parameters
    ----------
    network : CanNetwork
    sensors : sequence of SensorNode
    reorder_frames : int
        Frames held back per node to put late frames back in order (0: deliver at once).
    ack_timeout_s, retries, heartbeat_period_s
        For the nodes' commands and heartbeats (see :class:`~drivers.can.device.DeviceClient`).
    keep_blocks : bool
        Buffer delivered blocks for :meth:`read` (otherwise only listeners get them).

    Attributes
    ----------
    nodes : dict
        Sensor name → :class:`~drivers.can.device.DeviceClient` of the node (commands, heartbeat, alarms).
    """

    def __init__(self, network: CanNetwork, sensors: Sequence[SensorNode], reorder_frames: int = 4,
                 ack_timeout_s: float = 0.1, retries: int = 2, heartbeat_period_s: float = 0.05,
                 keep_blocks: bool = True) -> None:
        self.network = network
        self.sensors = tuple(sensors)
        names = [s.name for s in self.sensors]
        numbers = [s.node for s in self.sensors]
        if len(set(names)) != len(names) or len(set(numbers)) != len(numbers):
            raise ValueError("sensor names and node numbers must be unique")
        if any(not 1 <= n <= MAX_SENSOR_NODES for n in numbers):
            raise ValueError(f"sensor node numbers must be 1..{MAX_SENSOR_NODES}")
        db = network.codec.db
        self._by_id: dict[int, _NodeStream] = {}
        self._by_name: dict[str, _NodeStream] = {}
        for s in self.sensors:
            ns = _NodeStream(s, StreamCodec.for_node(s.node, s.gyro, db), reorder_frames)
            self._by_id[ns.codec.frame_id] = ns
            self._by_name[s.name] = ns
        self.nodes: dict[str, DeviceClient] = {
            s.name: DeviceClient(network, s.name, command_frame="SENSOR_CMD", ack_frame=f"SENSOR_ACK_{s.node}",
                                 status_frame=f"SENSOR_STATUS_{s.node}", heartbeat_frame=f"SENSOR_HEARTBEAT_{s.node}",
                                 alarm_frame=f"SENSOR_ALARM_{s.node}", fixed={"Target": s.node},
                                 ack_timeout_s=ack_timeout_s, retries=retries, heartbeat_period_s=heartbeat_period_s)
            for s in self.sensors}
        self.keep_blocks = keep_blocks
        self._blocks: list[SampleBlock] = []
        self._listeners: list[Callable[[SampleBlock], None]] = []
        #: Batches of frames the stream codec refused (ProtocolError), counted as corrupt frames too.
        self.receive_errors = 0
        self.closed = False
        self._token = network.subscribe(self._by_id, self._on_frames)

    @property
    def stats(self) -> dict[str, StreamStats]:
        """Sensor name → its counters."""
        return {name: ns.stats for name, ns in self._by_name.items()}

    def samples_per_frame(self, sensor: str) -> int:
        """Samples carried by one streaming frame of ``sensor``."""
        return self._by_name[sensor].spf

    def add_block_listener(self, fn: Callable[[SampleBlock], None]) -> None:
        """Call ``fn(block)`` for every block delivered."""
        self._listeners.append(fn)

    # ------------------------------------------------------------------ commands
    def start(self, reset_counters: bool = True) -> list[Ack]:
        """Start every node streaming (after resetting its sample counter to 0, expected from then on)."""
        acks = []
        for s in self.sensors:
            node = self.nodes[s.name]
            if reset_counters:
                acks.append(node.command("RESET_COUNTER"))
                self._by_name[s.name].expect(0)
            acks.append(node.command("START_STREAM"))
        return acks

    def stop(self) -> list[Ack]:
        """Stop every node streaming."""
        return [self.nodes[s.name].command("STOP_STREAM") for s in self.sensors]

    # ------------------------------------------------------------------ receive path
    def _on_frames(self, frames: list[can.Message], now: float) -> None:
        by_node = self._group(frames)
        for fid, (_, last) in by_node.items():   # a streaming node's frames are its heartbeat
            ns = self._by_id.get(fid)
            if ns is not None:
                self.nodes[ns.sensor.name].note_alive(self.network.frame_time(last))
        self._deliver(self._ingest_grouped(by_node))

    @staticmethod
    def _group(frames: Iterable[can.Message]) -> dict[int, tuple[list[bytes | bytearray], can.Message]]:
        """Payloads by frame id, in arrival order, with the last frame of each id."""
        by_node: dict[int, list[bytes | bytearray]] = {}
        last: dict[int, can.Message] = {}
        for m in frames:
            fid = m.arbitration_id
            lst = by_node.get(fid)
            if lst is None:
                by_node[fid] = lst = []
            lst.append(m.data)
            last[fid] = m
        return {fid: (lst, last[fid]) for fid, lst in by_node.items()}

    def _ingest(self, frames: Iterable[can.Message]) -> list[SampleBlock]:
        return self._ingest_grouped(self._group(frames))

    def _ingest_grouped(self, grouped: dict[int, tuple[list[bytes | bytearray], can.Message]]
                        ) -> list[SampleBlock]:
        by_node = {fid: v[0] for fid, v in grouped.items()}
        out: list[SampleBlock] = []
        for fid, payloads in by_node.items():
            ns = self._by_id.get(fid)
            if ns is None:
                continue
            try:
                ns.ingest(payloads)
            except ProtocolError:  # the stream codec refused the batch: count and drop it
                self.receive_errors += 1
                ns.stats.corrupt_frames += len(payloads)
                continue
            out.extend(ns.emit())
        return out

    def _deliver(self, blocks: list[SampleBlock]) -> None:
        if self.keep_blocks:
            self._blocks.extend(blocks)
        for b in blocks:
            for fn in self._listeners:
                fn(b)

    def feed(self, frames: Iterable[can.Message]) -> list[SampleBlock]:
        """Decode frames given directly (e.g. replayed from a recording); returns the blocks delivered."""
        blocks = self._ingest(frames)
        self._deliver(blocks)
        return blocks

    def flush(self) -> list[SampleBlock]:
        """Deliver every frame still held in the reorder window."""
        blocks: list[SampleBlock] = []
        for ns in self._by_name.values():
            blocks.extend(ns.emit(final=True))
        self._deliver(blocks)
        return blocks

    def read(self) -> list[SampleBlock]:
        """Blocks delivered since the last call (needs ``keep_blocks``)."""
        out, self._blocks = self._blocks, []
        return out

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        """Unsubscribe (idempotent)."""
        if self.closed:
            return
        self.closed = True
        for node in self.nodes.values():
            node.close()
        if not self.network.closed:
            self.network.unsubscribe(self._token)

    def __enter__(self) -> SensorStream:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def decode_stream_frames(frames: Iterable[can.Message], sensors: Sequence[SensorNode], reorder_frames: int = 4,
                         database: object | None = None) -> list[SampleBlock]:
    """Decode recorded streaming frames (e.g. a recording's raw frames) into blocks, without a bus.

    Frames of other ids are ignored.  Same reassembly as :class:`SensorStream` (counter unwrapping,
    reordering, loss detection); the blocks' samples do not depend on how the frames are batched.
    """
    from drivers.can.protocol import load_database

    db = database or load_database()
    streams: dict[int, _NodeStream] = {}
    for s in sensors:
        codec = StreamCodec.for_node(s.node, s.gyro, db)
        streams[codec.frame_id] = _NodeStream(s, codec, reorder_frames)
    by_id: dict[int, list[bytes | bytearray]] = {}
    for m in frames:
        if m.arbitration_id in streams:
            by_id.setdefault(m.arbitration_id, []).append(m.data)
    out: list[SampleBlock] = []
    for fid, payloads in by_id.items():
        ns = streams[fid]
        for lo in range(0, len(payloads), 4096):
            ns.ingest(payloads[lo:lo + 4096])
            out.extend(ns.emit())
        out.extend(ns.emit(final=True))
    return out
