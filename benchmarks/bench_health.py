"""Health replay: throughput against flight time and against pymavlink, ten intact hours.

* replay throughput: a simulated flight (``ISOBENCH_REPLAY_FLIGHT_S``, default one hour; two 200 Hz
  HIGHRES_IMU streams, ≈ 119 MB) written as a real tlog and replayed by the whole ``isobench health replay
  --json`` process, start-up included — flight time / wall time, target ≥ 300 (the best of
  ``ISOBENCH_REPLAY_REPEAT`` runs, default 2, after a warm-up run).
* the same replay's CPU time (user + system of the whole process, its threads included) per flight hour, which
  depends less on what else the machine runs than the wall time; the note gives the load average.
* the same replay against a plain pymavlink ``recv_match(type="HIGHRES_IMU")`` loop over the same tlog, also
  a whole process (start-up included) that only decodes the samples, measured in the same run — target ≥ 3.
* false alarms: ten hours of simulated intact flights (60 × 10 min, ``ISOBENCH_INTACT_FLIGHTS``; two worker
  processes, array path) — the figure is the number of alarms, which must be 0.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from benchmarks.framework import BenchmarkResult, rate_ratio, time_ratio

REPO = Path(__file__).resolve().parent.parent
INTACT_FLIGHTS = int(os.environ.get("ISOBENCH_INTACT_FLIGHTS", "60"))  # 10-minute flights (default ten hours)
INTACT_FLIGHT_S = 600.0


PYMAVLINK_LOOP = """
import sys
from pymavlink import mavutil
conn = mavutil.mavlink_connection(sys.argv[1], robust_parsing=True)
n = 0
while conn.recv_match(type="HIGHRES_IMU") is not None:
    n += 1
print(n)
"""


def replay_flight_s() -> float:
    """Length of the replayed flight (``ISOBENCH_REPLAY_FLIGHT_S``, default 3600 s)."""
    return float(os.environ.get("ISOBENCH_REPLAY_FLIGHT_S", "3600"))


def _whole_process(cmd: list[str]) -> tuple[float, str]:
    """(wall s, stdout) of a whole Python process run from the repository."""
    wall, _, out = whole_process_cpu(cmd)
    return wall, out


def whole_process_cpu(cmd: list[str]) -> tuple[float, float, str]:
    """(wall s, CPU s = user + system of the process and every process it waited for, stdout) of ``cmd``
    run from the repository."""
    import resource

    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    done = subprocess.run(cmd, env=env, cwd=REPO, check=True, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, done.stdout


def load_note() -> str:
    """The 1, 5 and 15 min load averages and the cores, as text (what else the machine was doing)."""
    la = os.getloadavg()
    return f"load average {la[0]:.2f} / {la[1]:.2f} / {la[2]:.2f} on {os.cpu_count()} cores"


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
    from procedures.flight_file import load_flight

    flight = load_flight()
    results: list[BenchmarkResult] = []
    flight_s = replay_flight_s()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "flight.tlog"
        write_flight_tlog(simulate_flight(flight.spec, FlightSimConfig(duration_s=flight_s, seed=42)), path)
        mb = path.stat().st_size / 1e6
        replay = [sys.executable, "-m", "procedures.cli", "health", "replay", "--json", "--quiet", str(path)]
        _whole_process(replay)  # warm the page cache and the bytecode
        runs = [whole_process_cpu(replay) for _ in range(max(1, int(os.environ.get("ISOBENCH_REPLAY_REPEAT", "2"))))]
        t_replay, cpu_replay, printed = min(runs)
        load = load_note()
        samples = sum(s["samples"] for s in json.loads(printed)["flights"][0]["streams"].values())
        t_py, n_py = _whole_process([sys.executable, "-c", PYMAVLINK_LOOP, str(path)])
        hours = flight_s / 3600
        results.append(rate_ratio(f"health replay throughput ({hours:g} h flight, whole process)",
                                  flight_s / t_replay, 1.0, "× flight time", 300.0,
                                  note=f"isobench health replay --json: {t_replay:.1f} s wall for {flight_s:.0f} s "
                                       f"of flight ({mb:.0f} MB tlog, {samples} IMU samples), start-up included, "
                                       f"best of {len(runs)}; {load}"))
        results.append(BenchmarkResult(
            name=f"health replay CPU time per flight hour ({hours:g} h flight, whole process)",
            figure=cpu_replay / hours, baseline=3600.0 / 300.0, unit="CPU s per flight hour",
            ratio=(3600.0 / 300.0) / (cpu_replay / hours), target_ratio=None, higher_is_better=False,
            note=f"user + system CPU of the replay run above ({cpu_replay:.1f} s, its threads included); baseline = "
                 "the wall time per flight hour that 300× flight time allows, for comparison; less sensitive to "
                 f"other jobs than the wall time; {load}"))
        results.append(time_ratio("health replay vs a pymavlink recv_match loop (same tlog, whole processes)",
                                  t_replay, t_py, 3.0,
                                  note=f"pymavlink recv_match(type='HIGHRES_IMU') loop {t_py:.1f} s for "
                                       f"{n_py.strip()} messages (decoding only); the replay reads, checks, "
                                       "aligns and diagnoses"))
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
