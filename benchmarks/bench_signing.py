"""Authenticated telemetry: the cost of MAVLink 2 signature checking, measured in the same run.

One simulated 5-minute flight is written signed (every frame MAVLink 2 signed).  The same file is replayed
twice per measurement, once by a monitor holding the key (every frame's signature and timestamp checked,
only accepted frames used) and once without it (signatures ignored, every frame believed):

* full replay (reading, alignment, hypothesis bank, frequency tracks; as ``health replay``);
* reading alone (:func:`drivers.mavlink.read_tlog`: framing, CRC, signatures, IMU decoding).

Figure = time with checking, baseline = time without; the ratio is baseline / figure.  The issue's goal,
replay throughput with checking at most 1.5× costlier, is a ratio ≥ 1 / 1.5 on the full replay; reading
alone is the stricter view (one ``hashlib`` SHA-256 per frame, about 1 µs, against about 3–4 µs of
vectorised framing, CRC and decoding per frame) and is stated without a target.
"""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

from benchmarks.framework import BenchmarkResult, best_time, time_ratio

FLIGHT_S = 300.0
SECRET = bytes(range(7, 39))
GOAL_COST = 1.5


def run() -> list[BenchmarkResult]:
    from bench.sim.flight import FlightSimConfig, simulate_flight, write_flight_tlog
    from drivers.mavlink import read_tlog
    from drivers.mavlink.signing import SigningKey
    from procedures.flight_file import load_flight
    from procedures.flight_replay import replay_file

    plain = load_flight()
    key = SigningKey(SECRET)
    signed = dataclasses.replace(plain, selection=dataclasses.replace(plain.selection, signing=key))
    results: list[BenchmarkResult] = []
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "signed.tlog"
        frames = write_flight_tlog(simulate_flight(plain.spec, FlightSimConfig(duration_s=FLIGHT_S, seed=42)), path,
                                   signing=key)
        buf = path.read_bytes()
        checked = read_tlog(buf, signed.selection)
        assert checked.counts.signing is not None and checked.counts.signing["bad_signature"] == 0
        for flight in (plain, signed):
            replay_file(path, flight)  # warm-up: imports and the hypothesis bank
        t_plain = best_time(lambda: replay_file(path, plain), repeat=3)
        t_signed = best_time(lambda: replay_file(path, signed), repeat=3)
        results.append(time_ratio(
            "health replay with signature checking vs without (same signed 5-min tlog)", t_signed, t_plain,
            1 / GOAL_COST, note=f"cost ×{t_signed / t_plain:.3f} (goal ≤ ×{GOAL_COST:g}); {frames} frames, "
                                f"{t_signed:.3f} s vs {t_plain:.3f} s"))
        r_plain = best_time(lambda: read_tlog(buf, plain.selection), repeat=5)
        r_signed = best_time(lambda: read_tlog(buf, signed.selection), repeat=5)
        per_frame_us = (r_signed - r_plain) / frames * 1e6
        results.append(time_ratio(  # the stricter view, stated without a target: the goal is on the replay
            "tlog reading alone with signature checking vs without (same signed 5-min tlog)", r_signed, r_plain,
            None, note=f"cost ×{r_signed / r_plain:.3f} (goal ≤ ×{GOAL_COST:g}); "
                                f"{frames / r_signed / 1e6:.2f} M frames/s checked, {per_frame_us:.2f} µs per frame "
                                f"added; {len(buf) / 1e6:.1f} MB"))
    return results
