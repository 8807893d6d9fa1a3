"""Health detection on flights whose base motion comes from the real PX4 ULogs in ``../shared/data/ulog/``.

For each real log and each IMU rate (200, 100, 50 Hz), ``ISOBENCH_REAL_FLIGHT_CASES`` seeded cases (40 by
default, the issue's figure).  Case k takes a 40 s stretch of the log's airframe IMU (its start drawn from
the seed within the log's first :data:`START_MAX_S`; the whole log less 0.5 s when it is shorter) as the
base platform's motion
(:func:`bench.sim.flight_base.base_motion_from_airframe`), the payload's answer from the bench plant,
and flies it three times:

* a broken leg (leg drawn from the seed) from t = 3 s: named correctly when the final state is that leg
  broken; the delay is the time of the first event naming it, less 3 s;
* a leg at 60 % stiffness from t = 3 s: named correctly when the final state is that leg degraded; its
  estimated fraction is the final severity's ``stiffness_fraction`` (the likelihood profile of
  :mod:`ident.health.severity`), and its interval is checked for covering 0.6;
* intact: a false alarm is any event other than "intact".

The figures are the fractions of correct cases (target ≥ 0.95), the median and largest delays, the
fraction of 60 % estimates within ±0.1, and the false alarms over the total intact flight time.
Diagnosis through the array path (:func:`procedures.flight_replay.diagnose_arrays`, the same analysis as
a replay of the written log), on two worker processes.
"""

from __future__ import annotations

import os
import time
from concurrent.futures import ProcessPoolExecutor
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.framework import BenchmarkResult

RATES = (200.0, 100.0, 50.0)
FLIGHT_S = 40.0  # at most: a flight is the log's length less 0.5 s when the log is shorter (31 s → 30.6 s)
FAULT_S = 3.0  # sample.ulg's vehicle flies only from log time ≈ 2 s to ≈ 7 s, on the ground after
START_MAX_S = 0.5  # so every stretch starts within this of the log's start and the fault comes in flight
LOGS = ("sample.ulg", "sample_px4_events.ulg")
ULOG_DIR = Path(__file__).resolve().parents[2] / "shared" / "data" / "ulog"


def cases() -> int:
    """Seeded cases per log and rate (``ISOBENCH_REAL_FLIGHT_CASES``, default 40)."""
    return int(os.environ.get("ISOBENCH_REAL_FLIGHT_CASES", "40"))


@lru_cache(maxsize=4)
def _airframe(path: str) -> Any:
    from drivers.onboard import airframe_motion_from_log

    return airframe_motion_from_log(path, 600.0)


def flight_length(log_s: float) -> float:
    """Flight length (s) on a log of ``log_s`` seconds: :data:`FLIGHT_S`, or the log less 0.5 s."""
    return float(min(FLIGHT_S, np.floor((log_s - 0.5) * 10) / 10))


def fly_case(path: str, rate_hz: float, seed: int) -> dict[str, Any]:
    """One seeded case (three flights) on the log ``path`` at ``rate_hz``: what each one found."""
    from bench.faults import LegFault
    from bench.sim.flight import FlightSimConfig, ImuModel, simulate_flight
    from bench.sim.flight_base import base_motion_from_airframe
    from procedures.flight_file import load_flight
    from procedures.flight_replay import diagnose_arrays

    flight = load_flight()
    motion = _airframe(path)
    rng = np.random.default_rng([seed, 0x5EA1])
    flight_s = flight_length(motion.duration_s)
    n = int(round(flight_s * 600.0)) + 1
    start = float(rng.uniform(0.0, min(START_MAX_S, max(0.0, motion.duration_s - flight_s - 0.1))))
    base = base_motion_from_airframe(motion, n, start_s=start)
    leg_b, leg_d = int(rng.integers(1, 9)), int(rng.integers(1, 9))
    imu = ImuModel(rate_hz=rate_hz)
    out: dict[str, Any] = {"start_s": start}
    for name, faults in (("broken", (LegFault.stiffness_fault(leg_b, 0.0, FAULT_S),)),
                         ("degraded", (LegFault.stiffness_fault(leg_d, 0.6, FAULT_S),)), ("intact", ())):
        cfg = FlightSimConfig(duration_s=flight_s, faults=faults, seed=seed, base_imu=imu, payload_imu=imu,
                              clock_ppm=0.0)
        sim = simulate_flight(flight.spec, cfg, base=base)
        result, _ = diagnose_arrays(sim, flight)
        fin = result.final
        if name == "broken":
            hit = next((e.t_s for e in result.events if e.state == "leg_broken" and e.leg == leg_b), None)
            out["broken_ok"] = fin.state == "leg_broken" and fin.leg == leg_b
            out["broken_delay_s"] = None if hit is None else hit - FAULT_S
        elif name == "degraded":
            out["degraded_ok"] = fin.state == "leg_degraded" and fin.leg == leg_d
            sev = result.severity
            ok = sev is not None and sev.leg == leg_d
            out["fraction"] = sev.fraction if ok and sev is not None else float("nan")
            out["covered"] = bool(ok and sev is not None and sev.interval[0] <= 0.6 <= sev.interval[1])
            out["interval"] = [float(v) for v in sev.interval] if ok and sev is not None else [float("nan")] * 2
        else:
            out["false_alarms"] = sum(1 for e in result.events if e.state != "intact")
            out["intact_s"] = flight_s
    return out


def study(n_cases: int, workers: int = 2) -> dict[tuple[str, float], list[dict[str, Any]]]:
    """Every case of every available log and rate."""
    jobs = [(str(ULOG_DIR / name), rate, seed) for name in LOGS if (ULOG_DIR / name).exists()
            for rate in RATES for seed in range(n_cases)]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        res = list(pool.map(fly_case, *zip(*jobs, strict=True)))
    out: dict[tuple[str, float], list[dict[str, Any]]] = {}
    for (path, rate, _), r in zip(jobs, res, strict=True):
        out.setdefault((Path(path).name, rate), []).append(r)
    return out


def summarise(rows: list[dict[str, Any]]) -> dict[str, float]:
    """Fractions, delays and false alarms of one log and rate."""
    delays = np.array([r["broken_delay_s"] for r in rows if r["broken_delay_s"] is not None], float)
    frac = np.array([r["fraction"] for r in rows], float)
    width = np.array([r["interval"][1] - r["interval"][0] for r in rows], float)
    return {"cases": float(len(rows)), "broken_ok": float(np.mean([r["broken_ok"] for r in rows])),
            "delay_median_s": float(np.median(delays)) if delays.size else float("nan"),
            "delay_max_s": float(delays.max()) if delays.size else float("nan"),
            "degraded_ok": float(np.mean([r["degraded_ok"] for r in rows])),
            "fraction_within_0.1": float(np.mean(np.abs(frac - 0.6) <= 0.1)),
            "interval_covers": float(np.mean([r["covered"] for r in rows])),
            "fraction_median": float(np.nanmedian(frac)) if np.isfinite(frac).any() else float("nan"),
            "fraction_max_error": float(np.nanmax(np.abs(frac - 0.6))) if np.isfinite(frac).any() else float("nan"),
            "interval_width_median": float(np.nanmedian(width)) if np.isfinite(width).any() else float("nan"),
            "false_alarms": float(sum(r["false_alarms"] for r in rows)),
            "intact_s": float(sum(r["intact_s"] for r in rows))}


def run() -> list[BenchmarkResult]:
    """One result per log, rate and figure (skipped when the real logs are absent)."""
    if not ULOG_DIR.exists():
        return []
    t0 = time.perf_counter()
    n = cases()
    table = study(n)
    wall = time.perf_counter() - t0
    results = []
    for (log, rate), rows in sorted(table.items()):
        s = summarise(rows)
        tag = f"{log} {rate:g} Hz"
        note = (f"{n} seeded cases, {s['intact_s'] / s['cases']:g} s flights, fault at {FAULT_S:g} s; "
                f"broken-leg delay median {s['delay_median_s']:.2f} s, max {s['delay_max_s']:.2f} s; "
                f"60 % fraction median {s['fraction_median']:.3f} (largest error {s['fraction_max_error']:.3f}), "
                f"interval covers 0.6 in {s['interval_covers']:.0%}, median width {s['interval_width_median']:.3f}; "
                f"study wall {wall:.0f} s")
        results += [
            BenchmarkResult(name=f"real flight {tag}: broken leg named", figure=s["broken_ok"], baseline=0.95,
                            unit="fraction", ratio=s["broken_ok"] / 0.95, target_ratio=1.0, higher_is_better=True,
                            note=note),
            BenchmarkResult(name=f"real flight {tag}: broken-leg detection delay (max)", figure=s["delay_max_s"],
                            baseline=5.0, unit="s", ratio=5.0 / s["delay_max_s"] if s["delay_max_s"] > 0 else 0.0,
                            target_ratio=1.0 if rate >= 200 else None, higher_is_better=False, note=note),
            BenchmarkResult(name=f"real flight {tag}: 60 % leg named", figure=s["degraded_ok"], baseline=0.95,
                            unit="fraction", ratio=s["degraded_ok"] / 0.95, target_ratio=1.0,
                            higher_is_better=True, note=note),
            BenchmarkResult(name=f"real flight {tag}: 60 % fraction within ±0.1", figure=s["fraction_within_0.1"],
                            baseline=0.95, unit="fraction", ratio=s["fraction_within_0.1"] / 0.95, target_ratio=1.0,
                            higher_is_better=True, note=note),
            BenchmarkResult(name=f"real flight {tag}: false alarms (must be 0)", figure=s["false_alarms"],
                            baseline=0.0, unit="alarms", ratio=1.0 if s["false_alarms"] == 0 else 0.0,
                            target_ratio=1.0, higher_is_better=False,
                            note=f"{s['intact_s']:.0f} s of intact flight; " + note),
        ]
    return results


if __name__ == "__main__":
    for r in run():
        print(f"{r.name}: {r.figure:.3f} {r.unit} ({r.note})")
