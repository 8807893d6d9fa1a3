"""Recorder throughput: raw CAN FD frames plus decoded sample blocks into a chunked, compressed MCAP file.

Workload: 90 000 CAN FD frames of 64 bytes (four sensor nodes, 8 accel+gyro samples per frame) with
their decoded sample blocks, written in 10 ms batches, as a session would.  Figures in frames/s,
against baselines measured in the same run:

- the naive recorder: the same ``mcap`` writer with one MCAP message per frame;
- a plain file receiving the same payload bytes (the disk/OS ceiling, for scale);
- the saturated bus (1 Mbit/s classic CAN: about 9 000 frames/s; DESIGN.md §4), the figure a
  recorder must beat with margin (target 10×, the issue's decode-and-record margin).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import can
import numpy as np
from mcap.writer import Writer

from bench.recording import SessionRecorder, read_recording
from bench.recording.schemas import encode_frames, encode_samples
from benchmarks.framework import BenchmarkResult, best_time, rate_ratio
from drivers.samples import SampleBlock

N_FRAMES = 90_000
SENSORS = 4
SAMPLES_PER_FRAME = 8
BATCH_FRAMES = 900  # 10 ms at 90 000 frames/s
SATURATED_BUS_FRAMES_PER_S = 9_000.0


def _workload() -> list[tuple[list[can.Message], list[SampleBlock]]]:
    rng = np.random.default_rng(0)
    batches = []
    counters = [0] * SENSORS
    t = 0.0
    for lo in range(0, N_FRAMES, BATCH_FRAMES):
        frames = []
        for i in range(BATCH_FRAMES):
            k = lo + i
            t = k / 90_000.0
            frames.append(can.Message(timestamp=t, arbitration_id=0x400 + k % SENSORS, is_extended_id=False,
                                      is_fd=True, bitrate_switch=True, data=rng.bytes(64), channel="can0"))
        blocks = []
        per_sensor = BATCH_FRAMES // SENSORS * SAMPLES_PER_FRAME
        for s in range(SENSORS):
            c = np.arange(counters[s], counters[s] + per_sensor)
            counters[s] += per_sensor
            blocks.append(SampleBlock(sensor=f"node{s}", counter=c, time_s=c / 2000.0,
                                      accel=np.round(rng.standard_normal((per_sensor, 3)) / 4.8e-3) * 4.8e-3,
                                      gyro=np.round(rng.standard_normal((per_sensor, 3)) / 1e-3) * 1e-3))
        batches.append((frames, blocks))
    return batches


def run() -> list[BenchmarkResult]:
    batches = _workload()
    n_samples = sum(len(b) for _, blocks in batches for b in blocks)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"

        def record() -> None:
            with SessionRecorder(path, metadata={"isobench.kind": "benchmark"}) as rec:
                for frames, blocks in batches:
                    rec.write_can_frames(frames)
                    for b in blocks:
                        rec.write_samples(b)

        t_ours = best_time(record, repeat=3)
        back = read_recording(path)
        lost = N_FRAMES - back.frame_count
        got_samples = sum(s.counter.size for s in back.sensors.values())
        size = path.stat().st_size

        # naive: one MCAP message per frame (same writer, same compression); a subset, scaled as a rate
        subset = [m for frames, _ in batches[:20] for m in frames]

        def naive() -> None:
            with open(path, "wb") as f:
                w = Writer(f)
                w.start()
                sid = w.register_schema("frame", "", b"")
                cid = w.register_channel("/can/frames", "isobench-frame", sid)
                for m in subset:
                    ns = int(m.timestamp * 1e9)
                    w.add_message(cid, ns, encode_frames([m]), ns)
                w.finish()

        t_naive = best_time(naive, repeat=3) * N_FRAMES / len(subset)

        # plain file: the same payload bytes, no framing, no compression
        payloads = [encode_frames(frames) for frames, _ in batches] + [
            encode_samples(b) for _, blocks in batches for b in blocks]

        def plain() -> None:
            with open(path, "wb") as f:
                for p in payloads:
                    f.write(p)
                f.flush()
                os.fsync(f.fileno())

        t_plain = best_time(plain, repeat=3)

    rate = N_FRAMES / t_ours
    note = (f"{N_FRAMES} FD frames + {n_samples} samples in {t_ours:.3f} s, {size / 1e6:.1f} MB zstd; "
            f"read back: {lost} frames lost, {n_samples - got_samples} samples lost")
    return [
        rate_ratio("recorder frames+blocks vs saturated bus", rate, SATURATED_BUS_FRAMES_PER_S, "frames/s", 10.0,
                   note=note + "; baseline: 1 Mbit/s classic bus, ~9 000 frames/s (DESIGN.md §4)"),
        rate_ratio("recorder frames+blocks vs one MCAP message per frame", rate, N_FRAMES / t_naive, "frames/s",
                   None, note="baseline: same mcap writer, one message per frame (naive)"),
        rate_ratio("recorder frames+blocks vs plain file write of the payload bytes", rate, N_FRAMES / t_plain,
                   "frames/s", None, note="baseline: the disk ceiling (no MCAP framing, no compression)"),
    ]
