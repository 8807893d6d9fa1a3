"""CAN receive path and simulated bench throughput.

1. **Decode and record** — frames as a saturated CAN FD bus would deliver them (sensor streaming
   frames of the simulated bench's four nodes, plus status / heartbeat frames) pass through the bench's
   receive path: python-can ``recv`` on a virtual bus, :class:`~drivers.can.network.CanNetwork`
   dispatch, :class:`~drivers.can.stream.SensorStream` (vectorised decoder, counter unwrapping, loss
   detection) and :class:`~bench.recording.SessionRecorder` (every raw frame and every sample block into
   a zstd MCAP).  Figure: frames per second on one core.  Baseline: the physical limit the design names,
   about **9 000 frames/s** for a saturated 1 Mbit/s bus (a CAN FD bus at 1/5 Mbit/s carries about
   7 300 frames/s of 64 bytes) — a fixed figure, not a measurement; target 10× (≥ 90 000 frames/s),
   with no frame lost.  A second result sets the same path against a plain per-frame cantools decode
   loop (``Database.decode_message`` on every frame, nothing recorded), measured in the same run.
2. **Simulated sweep** — a Tx sine sweep 1→100 Hz at 2 oct/min (the command's default, 200 s) on the
   simulated bench (plant, sensor nodes, devices on the virtual bus, drivers, safety supervisor,
   recorder) on the virtual clock.
   Figure: bench seconds per wall second; baseline: real time (1 s/s); target 50×.
"""

from __future__ import annotations

import io
import time
import uuid

import can
import numpy as np

from bench.config import load_bench_config
from bench.recording import SessionRecorder
from bench.session import BenchSession, ExcitationRequest
from benchmarks.framework import BenchmarkResult, rate_ratio
from drivers.can import CanNetwork, Codec, StreamCodec, load_database
from drivers.can.protocol import parse_amplitude
from drivers.can.stream import SensorNode, SensorStream
from procedures.cli_bench import DEFAULT_BENCH

SATURATED_BUS_FRAMES_PER_S = 9000.0
N_FRAMES = 120_000
#: The default sweep rate of ``isobench bench sweep`` (octaves per minute): a 200 s sweep.
SWEEP_RATE = 2.0


def _frames(n: int) -> tuple[list[can.Message], list[SensorNode]]:
    """``n`` frames in bus order: the sim bench's four streams (interleaved) and ~2 % status frames."""
    cfg = load_bench_config(DEFAULT_BENCH)
    nodes = [SensorNode(s.name, s.node, s.gyro) for s in cfg.sensors]
    codec = Codec()
    rng = np.random.default_rng(0)
    per_node = n // len(nodes)
    out: list[tuple[float, can.Message]] = []
    for node in nodes:
        sc = StreamCodec.for_node(node.node, node.gyro)
        s = sc.samples_per_frame
        acc = rng.normal(0.0, 2.0, (per_node, s, 3)) + np.array([0, 0, 9.80665])
        gy = rng.normal(0.0, 0.1, (per_node, s, 3)) if node.gyro else None
        k = np.arange(per_node) * s
        data = sc.encode(k, k * 1000, 1000.0, acc, gy).tobytes()
        L = sc.length
        for i in range(per_node):
            t = (k[i] + s) * 1e-3
            out.append((t, can.Message(arbitration_id=sc.frame_id, data=data[i * L:(i + 1) * L], is_fd=True,
                                       bitrate_switch=True, is_extended_id=False, timestamp=t)))
    t_end = out[-1][0]
    for t in np.arange(0, t_end, 0.02):
        out.append((float(t), codec.encode("SHAKER_STATUS", {"State": "RUNNING", "FrequencyHz": 10.0,
                                                              "Amplitude": 0.5}, timestamp=float(t))))
    out.sort(key=lambda x: x[0])
    return [m for _, m in out], nodes


def _decode_and_record(frames: list[can.Message], nodes: list[SensorNode]) -> tuple[float, int, int, int]:
    """Time the receive path; returns (seconds, frames recorded, samples delivered, samples lost)."""
    channel = f"bench-can-{uuid.uuid4().hex[:8]}"
    tx = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    rx = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    for m in frames:
        tx.send(m)
    net = CanNetwork(rx, owns_bus=True)
    stream = SensorStream(net, nodes, keep_blocks=False)
    sink = io.BytesIO()
    rec = SessionRecorder(sink, metadata={"bench_config": ""})
    net.add_tap(rec.write_can_frames)
    stream.add_block_listener(rec.write_samples)
    t0 = time.perf_counter()
    while net.poll(0.0):
        pass
    stream.flush()
    rec.close()
    dt = time.perf_counter() - t0
    tx.shutdown()
    net.close()
    stats = stream.stats.values()
    return dt, rec.frames_written, sum(s.samples for s in stats), sum(s.lost_samples for s in stats)


def _cantools_loop(frames: list[can.Message]) -> float:
    db = load_database()
    t0 = time.perf_counter()
    for m in frames:
        db.decode_message(m.arbitration_id, bytes(m.data))
    return time.perf_counter() - t0


def run() -> list[BenchmarkResult]:
    frames, nodes = _frames(N_FRAMES)
    expected_samples = sum(StreamCodec.for_node(n.node, n.gyro).samples_per_frame * (N_FRAMES // len(nodes))
                           for n in nodes)
    best = float("inf")
    for _ in range(3):
        dt, recorded, samples, lost = _decode_and_record(frames, nodes)
        if recorded != len(frames) or samples != expected_samples or lost:
            raise AssertionError(f"frames lost: recorded {recorded}/{len(frames)}, samples {samples}/"
                                 f"{expected_samples}, lost {lost}")
        best = min(best, dt)
    rate = len(frames) / best
    sub = frames[:20_000]
    t_ct = min(_cantools_loop(sub) for _ in range(2))
    rate_ct = len(sub) / t_ct
    results = [
        rate_ratio("CAN FD decode-and-record (recv + dispatch + stream decode + MCAP)", rate,
                   SATURATED_BUS_FRAMES_PER_S, "frames/s", 10.0,
                   note=f"{len(frames)} frames, none lost; baseline = saturated-bus figure 9 000 frames/s "
                        "(fixed, DESIGN.md §4)"),
        rate_ratio("CAN FD decode-and-record vs per-frame cantools decode (no recording)", rate, rate_ct,
                   "frames/s", None, note="baseline measured in the same run: Database.decode_message per frame"),
    ]
    cfg = load_bench_config(DEFAULT_BENCH)
    best_wall, best_cpu = float("inf"), float("inf")
    for _ in range(2):
        session = BenchSession(cfg, simulate=True, progress=False)
        t0, c0 = time.perf_counter(), time.process_time()
        res = session.run(ExcitationRequest("Tx", "sweep", 1.0, 100.0, SWEEP_RATE, parse_amplitude("0.05g")),
                          io.BytesIO())
        best_wall = min(best_wall, time.perf_counter() - t0)
        best_cpu = min(best_cpu, time.process_time() - c0)
    results.append(rate_ratio(f"simulated Tx sweep 1-100 Hz, {SWEEP_RATE:g} oct/min (bench s per wall s)",
                              res.bench_duration_s / best_wall, 1.0, "s/s", 50.0,
                              note=f"{res.bench_duration_s:.1f} s of bench time in {best_wall:.2f} s wall "
                                   f"({best_cpu:.2f} s CPU: {res.bench_duration_s / best_cpu:.0f}x), "
                                   f"{res.frames} frames recorded; baseline = real time"))
    return results
