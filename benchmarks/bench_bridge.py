"""The bench across the python-can-remote bridge: command latency and heartbeat jitter against the bench file.

``isobench sim serve`` runs in its own process on a local bridge, the sensor nodes streaming (the bench's
~800 frames/s); this process is the host.  Measured in the same run:

- command → acknowledgement latency of ``PING`` to the shaker (median, 99th percentile), against the
  bench file's ``ack_timeout_s``;
- the period jitter of the shaker's heartbeats as received (99th percentile of |period − nominal|),
  against the bench file's heartbeat period;
- the bridge's own frame throughput (one client sending 64-byte CAN FD frames as fast as it can, another
  receiving them all) as the baseline of the bench's frame rate.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

import can
import numpy as np

from bench.config import load_bench_config
from bench.sim.bridge import LocalBridge
from benchmarks.framework import BenchmarkResult
from drivers.can.shaker import ShakerController
from drivers.can.stream import SensorNode, SensorStream
from procedures.bench_commands import open_host

SIM_BENCH = Path(__file__).resolve().parent.parent / "procedures" / "benches" / "sim.toml"
PINGS = 300
HEARTBEAT_S = 5.0
THROUGHPUT_FRAMES = 5000


def bridge_throughput(url: str, frames: int = THROUGHPUT_FRAMES) -> float:
    """Frames per second relayed from one client to another (every frame received)."""
    tx = can.Bus(interface="remote", channel=url, fd=True)
    rx = can.Bus(interface="remote", channel=url, fd=True)
    try:
        msg = can.Message(arbitration_id=0x201, data=bytes(64), is_fd=True, bitrate_switch=True, is_extended_id=False)
        t0 = time.perf_counter()
        got = 0
        for _ in range(frames):
            tx.send(msg)
            while rx.recv(0.0) is not None:
                got += 1
        while got < frames and rx.recv(2.0) is not None:
            got += 1
        elapsed = time.perf_counter() - t0
        if got != frames:
            raise RuntimeError(f"bridge lost frames: {frames - got} of {frames}")
        return frames / elapsed
    finally:
        tx.shutdown()
        rx.shutdown()


def run() -> list[BenchmarkResult]:
    cfg0 = load_bench_config(SIM_BENCH)
    tm = cfg0.timing
    with tempfile.TemporaryDirectory() as tmp, LocalBridge(log=Path(tmp) / "bridge.log") as bridge:
        bench = bridge.bench_file(SIM_BENCH, Path(tmp) / "bench.toml")
        cfg = load_bench_config(bench)
        served = subprocess.Popen([sys.executable, "-m", "procedures.cli", "sim", "serve", "--bench", str(bench)],
                                  stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        try:
            assert served.stdout is not None
            served.stdout.readline()
            network = open_host(cfg)
            try:
                shaker = ShakerController(network, ack_timeout_s=tm.ack_timeout_s, retries=tm.retries,
                                          heartbeat_period_s=tm.heartbeat_period_s)
                stream = SensorStream(network, [SensorNode(s.name, s.node, s.gyro) for s in cfg.sensors],
                                      keep_blocks=False, ack_timeout_s=tm.ack_timeout_s, retries=tm.retries)
                shaker.wait_heartbeat(5.0)
                stream.start()
                beats: list[float] = []
                token = network.subscribe([network.codec.frame_id("SHAKER_HEARTBEAT")],
                                          lambda frames, now: beats.extend(network.frame_time(m) for m in frames))
                t_frames0, n0 = network.clock.now(), network.frames_received
                network.run_for(HEARTBEAT_S, poll_s=0.002)
                bench_rate = (network.frames_received - n0) / (network.clock.now() - t_frames0)
                network.unsubscribe(token)
                latencies = []
                for _ in range(PINGS):
                    t0 = network.clock.now()
                    ack = shaker.ping()
                    latencies.append(ack.time_s - t0)
                    network.run_for(0.005, poll_s=0.002)
                stream.stop()
            finally:
                network.close()
            throughput = bridge_throughput(bridge.url)
        finally:
            served.terminate()
            served.wait(20)
    lat = np.array(latencies)
    med, p99 = float(np.median(lat)), float(np.percentile(lat, 99))
    periods = np.diff(np.array(beats))
    dev = np.abs(periods - tm.heartbeat_period_s)
    jitter = float(np.percentile(dev, 99))
    return [
        BenchmarkResult("bridge: PING → ACK latency, 99th percentile", p99 * 1e3, tm.ack_timeout_s * 1e3, "ms",
                        tm.ack_timeout_s / p99, None, False,
                        f"median {med * 1e3:.2f} ms over {PINGS} pings with the nodes streaming "
                        f"({bench_rate:.0f} frames/s); baseline: the bench's ack_timeout_s"),
        BenchmarkResult("bridge: heartbeat period jitter, 99th percentile", jitter * 1e3,
                        tm.heartbeat_period_s * 1e3, "ms", tm.heartbeat_period_s / max(jitter, 1e-9), None, False,
                        f"{periods.size} shaker heartbeat periods, mean {periods.mean() * 1e3:.2f} ms, "
                        f"max |dev| {dev.max() * 1e3:.2f} ms; baseline: the nominal period"),
        BenchmarkResult("bridge: frame throughput vs the bench's frame rate", throughput, bench_rate, "frames/s",
                        throughput / bench_rate, None, True,
                        f"{THROUGHPUT_FRAMES} 64-byte CAN FD frames client to client, none lost; baseline: the "
                        "served bench's frames/s while streaming, measured in the same run"),
    ]
