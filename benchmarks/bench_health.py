"""Health replay: speed against flight time, MAVLink reading against pymavlink, ten intact hours.

* replay speed: a simulated 5-minute flight written as a real tlog, replayed in full (reading, alignment,
  hypothesis bank, frequency tracks; no plots) — flight time / replay time, target ≥ 300.
* MAVLink reading: :func:`drivers.mavlink.read_tlog` against a plain pymavlink ``recv_msg`` loop over the
  same file (both decode every HIGHRES_IMU sample) — target ≥ 1.
* false alarms: ten hours of simulated intact flights (60 × 10 min, two worker processes, array path) —
  the figure is the number of alarms, which must be 0.
"""

from __future__ import annotations

import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from benchmarks.framework import BenchmarkResult, best_time, rate_ratio, time_ratio

FLIGHT_S = 300.0
INTACT_FLIGHTS = 60
INTACT_FLIGHT_S = 600.0


def _pymavlink_loop(path: Path) -> int:
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(path), robust_parsing=True)
    n = 0
    while True:
        msg = conn.recv_msg()
        if msg is None:
            return n
        if msg.get_type() == "HIGHRES_IMU":
            n += 1


def _intact_alarms(seed: int) -> tuple[int, float]:
    from bench.sim.flight import FlightSimConfig, simulate_flight
    from procedures.flight_file import load_flight
    from procedures.flight_replay import diagnose_arrays

    flight = load_flight()
    sim = simulate_flight(flight.spec, FlightSimConfig(duration_s=INTACT_FLIGHT_S, seed=90_000 + seed))
    result, _ = diagnose_arrays(sim, flight)
    return result.alarms, float(result.posterior[:, 1:].max())


def run() -> list[BenchmarkResult]:
    from bench.sim.flight import FlightSimConfig, simulate_flight, write_flight_tlog
    from drivers.mavlink import read_tlog
    from procedures.flight_file import load_flight
    from procedures.flight_replay import replay_file

    flight = load_flight()
    results: list[BenchmarkResult] = []
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "flight.tlog"
        write_flight_tlog(simulate_flight(flight.spec, FlightSimConfig(duration_s=FLIGHT_S, seed=42)), path)
        replay_file(path, flight)  # warm-up: imports and the hypothesis bank
        t_replay = best_time(lambda: replay_file(path, flight), repeat=3)
        results.append(rate_ratio("health replay speed (5-min flight, full diagnosis + tracks)",
                                  FLIGHT_S / t_replay, 1.0, "× flight time", 300.0,
                                  note=f"replay {t_replay:.3f} s for {FLIGHT_S:.0f} s of flight"))
        n_ours = sum(len(s) for s in read_tlog(path, flight.selection).streams.values())
        t_ours = best_time(lambda: read_tlog(path, flight.selection), repeat=3)
        t0 = time.perf_counter()
        n_py = _pymavlink_loop(path)
        t_py = time.perf_counter() - t0
        results.append(time_ratio("MAVLink reading vs pymavlink recv_msg loop (same tlog)", t_ours, t_py, 1.0,
                                  note=f"{n_ours} IMU samples decoded (pymavlink: {n_py} HIGHRES_IMU), "
                                       f"{path.stat().st_size / 1e6:.1f} MB"))
    workers = max(1, min(2, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 2))
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers) as pool:
        out = list(pool.map(_intact_alarms, range(INTACT_FLIGHTS)))
    wall = time.perf_counter() - t0
    alarms = sum(a for a, _ in out)
    worst = max(p for _, p in out)
    hours = INTACT_FLIGHTS * INTACT_FLIGHT_S / 3600
    results.append(BenchmarkResult(name="false alarms over ten intact hours (must be 0)", figure=float(alarms),
                      baseline=0.0, unit="alarms", ratio=1.0 if alarms == 0 else 0.0, target_ratio=1.0,
                      higher_is_better=False,
                      note=f"{hours:.0f} simulated hours in {INTACT_FLIGHTS} flights, {wall:.1f} s wall on "
                           f"{workers} processes; largest fault probability {worst:.2e}; baseline = alarms allowed, "
                           "ratio 1 = no alarm"))
    return results
