"""Detection delay of a broken leg at 200, 100 and 50 Hz IMU streams, by replay and by ``health live``.

For each rate, ``ISOBENCH_LIVE_RATE_CASES`` seeded cases (6 by default; about 35 s of wall time each at
1×): ``health simulate --duration 30 --imu-rate R --seed k --fault broken-leg:L@10`` (the isolator file's
PSD base motion; leg L drawn from the seed; the tlog with the telemetry link's losses and latency), then

* **replay**: ``health replay`` of the tlog (:func:`procedures.flight_replay.replay_file`); the delay is
  the time of the first event naming leg L broken, less 10 s (the end of the 0.25 s evidence block where
  the posterior changed);
* **live**: the tlog's frames sent over UDP to :func:`procedures.flight_live.live_monitor` at
  :data:`SPEED` × real time (``ISOBENCH_LIVE_SPEED``, default 1; the flight file's ``rate_hz`` set to
  R).  Two delays: the event's block time less 10 s (as the replay), and the *report* delay — the
  flight time whose frames had been sent when the monitor emitted the event (and its STATUSTEXT), less
  10 s.  The monitor analyses every 1 s of new data on a 12 s trailing window, so the report comes up
  to 1 s of data after the block, plus the analysis time (feeding faster than real time counts it
  :data:`SPEED` times over).

The results carry no target ratio (the issue asks for the figures to be stated); the baseline of each
delay figure is the 5 s the issue sets at 200 Hz.
"""

from __future__ import annotations

import contextlib
import io
import os
import socket
import threading
import time
from pathlib import Path
from tempfile import TemporaryDirectory
from typing import Any

import numpy as np

from benchmarks.framework import BenchmarkResult

RATES = (200, 100, 50)
FLIGHT_S = 30.0
FAULT_S = 10.0
SPEED = float(os.environ.get("ISOBENCH_LIVE_SPEED", "1.0"))  # feeding speed (× real time) of the live sessions


def cases() -> int:
    """Seeded cases per rate (``ISOBENCH_LIVE_RATE_CASES``, default 6)."""
    return int(os.environ.get("ISOBENCH_LIVE_RATE_CASES", "6"))


def _simulate(path: Path, rate: int, seed: int, leg: int) -> None:
    from procedures.cli import main

    with contextlib.redirect_stdout(io.StringIO()):
        code = main(["health", "simulate", "--duration", str(FLIGHT_S), "--imu-rate", str(rate), "--seed", str(seed),
                     "--fault", f"broken-leg:{leg}@{FAULT_S:g}", "-o", str(path)])
    if code != 0:
        raise RuntimeError(f"simulate {path} exited {code}")


def _first(events: list[dict[str, Any]], leg: int) -> float | None:
    for e in events:
        if e["state"] == "leg_broken" and e["leg"] == leg:
            return float(e["t_s"]) - FAULT_S
    return None


def live_case(path: Path, rate: int, leg: int) -> dict[str, Any]:
    """One live session on ``path``: block delay, report delay, final state."""
    import dataclasses

    from drivers.mavlink.framing import scan_tlog
    from procedures.flight_file import load_flight
    from procedures.flight_live import live_monitor

    flight = dataclasses.replace(load_flight(), expected_rate_hz=float(rate))
    data = path.read_bytes()
    idx = scan_tlog(data)
    ends = np.append(idx.start[1:] - 8, len(data))
    frames = [data[int(s):int(e)] for s, e in zip(idx.start, ends, strict=True)]
    stamps = (idx.log_time_us - idx.log_time_us[0]) * 1e-6  # flight time of each frame (receive stamps)
    sent_upto = [0.0]
    reported: list[tuple[dict[str, object], float]] = []
    bound: list[tuple[str, int]] = []
    ready = threading.Event()
    out: dict[str, Any] = {}

    def on_ready(address: tuple[str, int]) -> None:
        bound.append(address)
        ready.set()

    def serve() -> None:
        out["summary"] = live_monitor("127.0.0.1:0", flight, duration_s=FLIGHT_S / SPEED + 30, idle_timeout_s=1.5,
                                      emit=lambda ev: reported.append((ev, sent_upto[0])), ready=on_ready)

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    ready.wait(30)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        t0 = time.monotonic()
        for i in range(0, len(frames), 10):
            tx.sendto(b"".join(frames[i:i + 10]), bound[0])
            sent_upto[0] = float(stamps[min(i + 9, len(frames) - 1)])
            time.sleep(max(0.0, t0 + sent_upto[0] / SPEED - time.monotonic()))
    th.join(120)
    summary = out["summary"]
    events = [ev for ev, _ in reported]
    report = next((at - FAULT_S for ev, at in reported if ev["state"] == "leg_broken" and ev["leg"] == leg), None)
    return {"block_delay_s": _first(events, leg), "report_delay_s": report,
            "ok": summary.final == {"state": "leg_broken", "leg": leg},
            "downlink_bps": summary.downlink["bit_rate_bps"] if summary.downlink else None}


def study(n_cases: int) -> dict[int, list[dict[str, Any]]]:
    """Every case at every rate: replay and live delays."""
    from procedures.flight_replay import replay_file

    table: dict[int, list[dict[str, Any]]] = {}
    with TemporaryDirectory() as d:
        for rate in RATES:
            for seed in range(n_cases):
                leg = int(np.random.default_rng(1000 + seed).integers(1, 9))
                path = Path(d) / f"r{rate}_{seed}.tlog"
                _simulate(path, rate, seed, leg)
                import dataclasses

                from procedures.flight_file import load_flight

                fl = dataclasses.replace(load_flight(), expected_rate_hz=float(rate))
                rep = replay_file(path, fl, with_tracks=False).to_json()
                row = {"leg": leg, "replay_delay_s": _first(list(rep["events"]), leg),
                       "replay_ok": rep["final"]["state"] == "leg_broken" and rep["final"]["leg"] == leg}
                row.update(live_case(path, rate, leg))
                table.setdefault(rate, []).append(row)
    return table


def _stats(values: list[float | None]) -> tuple[float, float, int]:
    v = np.array([x for x in values if x is not None], float)
    return (float(np.median(v)) if v.size else float("nan"), float(v.max()) if v.size else float("nan"),
            len(values) - int(v.size))


def run() -> list[BenchmarkResult]:
    """Per rate: the replay delay, the live block delay and the live report delay (max over the cases)."""
    from procedures.flight_file import analysis_band, load_flight

    n = cases()
    t0 = time.perf_counter()
    table = study(n)
    wall = time.perf_counter() - t0
    band = load_flight().health.band_hz
    results = []
    for rate, rows in table.items():
        lo, hi = analysis_band(band, rate)
        named = sum(r["ok"] and r["replay_ok"] for r in rows)
        for key, what in (("replay_delay_s", "replay"), ("block_delay_s", "live, evidence block"),
                          ("report_delay_s", "live, reported")):
            med, mx, missed = _stats([r[key] for r in rows])
            bps = max(float(r["downlink_bps"] or 0.0) for r in rows)
            note = (f"{n} cases, band {lo:g}-{hi:g} Hz, median {med:.2f} s, max {mx:.2f} s, {missed} not found; "
                    f"named by both {named}/{n}; live fed at {SPEED:g}x real time, downlink ≤ {bps:.0f} bit/s; "
                    f"study wall {wall:.0f} s")
            results.append(BenchmarkResult(name=f"broken-leg delay at {rate} Hz ({what})", figure=mx, baseline=5.0,
                                           unit="s", ratio=5.0 / mx if mx > 0 else 0.0, target_ratio=None,
                                           higher_is_better=False, note=note))
    return results


if __name__ == "__main__":
    for r in run():
        print(f"{r.name}: {r.figure:.3f} {r.unit} ({r.note})", flush=True)
