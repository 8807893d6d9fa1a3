"""Severity of a named leg (issue 13): the stiffness-fraction estimate and its interval, the degrading-leg
hypotheses, the ramped stiffness fault of the fault grammar, the slow degradation, the excitation gate."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from bench.faults import BENCH, FLIGHT, FaultSpecError, LegFault, parse_fault
from bench.sim.flight import FlightSimConfig, ImuModel, SimulatedFlight, _condition_segments, simulate_flight
from bench.sim.flight_base import BaseMotion
from ident.health.diagnosis import HealthResult
from ident.health.severity import LR_HALF_WIDTH, profile_estimate
from procedures.flight_file import FlightConfig, load_flight
from procedures.flight_replay import diagnose_arrays


@lru_cache(maxsize=1)
def _flight() -> FlightConfig:
    return load_flight()


def _fly(faults: tuple[LegFault, ...], seconds: float = 30.0, rate: float = 200.0, seed: int = 2,
         base: BaseMotion | None = None, flight: FlightConfig | None = None) -> tuple[SimulatedFlight, HealthResult]:
    fl = flight or _flight()
    imu = ImuModel(rate_hz=rate)
    cfg = FlightSimConfig(duration_s=seconds, faults=faults, seed=seed, base_imu=imu, payload_imu=imu,
                          clock_ppm=0.0)
    sim = simulate_flight(fl.spec, cfg, base=base)
    return sim, diagnose_arrays(sim, fl)[0]


def test_profile_estimate_of_a_known_profile() -> None:
    grid = np.linspace(0.0, 1.0, 21)
    sigma = 0.05  # a Gaussian likelihood in k: the 95 % interval is ± 1.96 σ
    est, lo, hi = profile_estimate(-(grid - 0.62) ** 2 / (2 * sigma**2), grid)
    assert est == pytest.approx(0.62, abs=1e-9)
    half = sigma * np.sqrt(2 * LR_HALF_WIDTH)
    assert lo == pytest.approx(0.62 - half, abs=0.01) and hi == pytest.approx(0.62 + half, abs=0.01)
    est, lo, hi = profile_estimate(-10 * grid, grid)  # maximum at the edge: the interval starts there
    assert est == 0.0 and lo == 0.0 and hi == pytest.approx(0.192, abs=1e-3)


def test_a_leg_at_60_percent_gets_its_fraction_and_interval() -> None:
    sim, res = _fly((LegFault.stiffness_fault(7, 0.6, 8.0),))
    assert (res.final.state, res.final.leg) == ("leg_degraded", 7)
    sev = res.severity
    assert sev is not None and sev.leg == 7
    assert abs(sev.fraction - 0.6) <= 0.1 and sev.interval[0] <= sev.fraction <= sev.interval[1]
    assert sev.interval[1] - sev.interval[0] < 0.2 and sev.onset_s == pytest.approx(8.0, abs=1.5)
    last = res.events[-1]
    assert last.severity is not None
    js = last.to_json()
    frac, interval = js["stiffness_fraction"], js["stiffness_interval"]
    assert isinstance(frac, float) and isinstance(interval, list) and frac == round(last.severity.fraction, 3)
    assert 0.0 <= interval[0] <= frac <= interval[1] <= 1.0


def test_a_leg_at_85_percent_is_not_called_intact() -> None:
    _, res = _fly((LegFault.stiffness_fault(5, 0.85, 5.0),))
    assert (res.final.state, res.final.leg) == ("leg_degrading", 5)
    assert {(e.state, e.leg) for e in res.events} == {("leg_degrading", 5)}
    assert res.severity is not None and abs(res.severity.fraction - 0.85) <= 0.05


def test_intact_flight_has_no_severity() -> None:
    _, res = _fly(())
    assert res.events == () and res.severity is None
    assert res.final.state == "intact"


def test_a_broken_leg_reads_near_zero() -> None:
    _, res = _fly((LegFault.stiffness_fault(2, 0.0, 8.0),), seconds=16.0)
    assert (res.final.state, res.final.leg) == ("leg_broken", 2)
    assert res.severity is not None and res.severity.fraction <= 0.1 and res.severity.interval[0] == 0.0


# ------------------------------------------------------------------------------------------ ramped fault


def test_ramp_fault_grammar() -> None:
    f = parse_fault("degrading-leg:3:0.6:1800@60", FLIGHT, 8)
    assert f == LegFault("degrading-leg", 3, fraction=0.6, time_s=60.0, ramp_s=1800.0)
    assert isinstance(f, LegFault) and f.spec == "degrading-leg:3:0.6:1800@60" and f.state == "leg_degrading"
    assert f.fraction_at(0.0) == 1.0 and f.fraction_at(960.0) == pytest.approx(0.8) and f.fraction_at(1e4) == 0.6
    for bad, why in (("degrading-leg:3:0.6:0", "RAMP must be a positive"), ("degrading-leg:3:1:60", "FRACTION"),
                     ("degrading-leg:3:0.6", "expected degrading-leg:N:FRACTION:RAMP"),
                     ("degrading-leg:3:0.6:-5@2", "RAMP must be a positive")):
        with pytest.raises(FaultSpecError, match=why):
            parse_fault(bad, FLIGHT, 8)
    with pytest.raises(FaultSpecError, match="its plant is built once per run"):
        parse_fault("degrading-leg:3:0.6:10", BENCH, 8)


def test_ramp_is_flown_as_a_staircase_of_the_ramp() -> None:
    fl = _flight()
    f = parse_fault("degrading-leg:4:0.5:10@2", FLIGHT, 8)
    assert isinstance(f, LegFault)
    cfg = FlightSimConfig(duration_s=20.0, faults=(f,))
    segs = _condition_segments(fl.spec.isolator, cfg, 600.0, 12001)
    assert len(segs) == 12  # intact, ten one-second stairs, the end value
    for i0, i1, iso in segs:
        mid = 0.5 * (i0 + i1) / 600.0  # each stair holds the ramp's value at its middle
        want = 1.0 if mid < 2.0 else max(0.5, 1.0 - 0.5 * (mid - 2.0) / 10.0)
        assert iso.fractions[3] == pytest.approx(want, abs=1e-9)
        assert np.all(np.delete(iso.fractions, 3) == 1.0)


@pytest.mark.slow
def test_slow_degradation_raises_degrading_before_degraded() -> None:
    """Leg 3 loses 40 % of its stiffness over 30 minutes (from t = 60 s), flown at 100 Hz on the PSD base."""
    f = parse_fault("degrading-leg:3:0.6:1800@60", FLIGHT, 8)
    assert isinstance(f, LegFault)
    sim, res = _fly((f,), seconds=1860.0, rate=100.0, seed=5)
    named = [(e.t_s, e.state) for e in res.events if e.leg is not None]
    assert {e.leg for e in res.events if e.leg is not None} == {3}  # never another leg
    first_ing = next(t for t, s in named if s == "leg_degrading")
    first_ed = next((t for t, s in named if s == "leg_degraded"), np.inf)
    assert not any(s == "leg_broken" for _, s in named)
    print(f"first degrading event at {first_ing:.1f} s (fraction {sim.fraction_at(3, first_ing):.3f}); "
          f"first degraded event at {first_ed:.1f} s")
    assert first_ing < first_ed
    # the degrading event comes while the leg still has more than the degraded threshold (0.70) left
    assert sim.fraction_at(3, first_ing) > 0.70
    assert res.final.state in ("leg_degrading", "leg_degraded") and res.severity is not None
    assert abs(res.severity.fraction - 0.6) <= 0.1


@pytest.mark.slow
def test_streaming_monitor_reports_the_severity() -> None:
    """The live path (:class:`HealthMonitor` on trailing 12 s windows, one update a second) names the 60 % leg
    with its fraction, as the whole-flight diagnosis does."""
    import dataclasses

    from ident.health.diagnosis import HealthEvent, HealthMonitor
    from ident.health.motion import align_imus, motion_channels
    from ident.model.formulation import system_matrices
    from procedures.flight_file import analysis_band
    from procedures.flight_replay import bank_for

    fl = _flight()
    imu = ImuModel(rate_hz=200.0)
    cfg = FlightSimConfig(duration_s=30.0, faults=(LegFault.stiffness_fault(7, 0.6, 8.0),), seed=2, base_imu=imu,
                          payload_imu=imu, clock_ppm=0.0)
    sim = simulate_flight(fl.spec, cfg)
    parts = [(tr.stamp_s - cfg.boot_offset_s, tr.accel, tr.gyro) for tr in (sim.base, sim.payload)]
    aligned = align_imus(*parts[0], *parts[1])
    sm = system_matrices(fl.spec.isolator, fl.formulation)
    monitor = HealthMonitor(bank_for(fl, aligned.rate_hz), origin_s=float(aligned.time_s[0]))
    events: list[HealthEvent] = []
    for end in np.arange(13.0, 30.0, 1.0):
        sel = (aligned.time_s > end - 12.0) & (aligned.time_s <= end)
        window = dataclasses.replace(aligned, time_s=aligned.time_s[sel], base_accel=aligned.base_accel[sel],
                                     base_gyro=aligned.base_gyro[sel], payload_accel=aligned.payload_accel[sel],
                                     payload_gyro=aligned.payload_gyro[sel], valid=aligned.valid[sel])
        motion = motion_channels(window, fl.geometry["base"], fl.geometry["payload"], fl.spec.isolator.layout.height,
                                 sm.reference_point, analysis_band(fl.health.band_hz, aligned.rate_hz))
        events += monitor.update(motion)
    assert monitor.best is not None and (monitor.best.state, monitor.best.leg) == ("leg_degraded", 7)
    named = [e for e in events if e.leg is not None]
    assert named and all(e.leg == 7 and e.severity is not None for e in named)
    assert monitor.severity is not None and abs(monitor.severity.fraction - 0.6) <= 0.1
    lo, hi = monitor.severity.interval
    assert lo <= monitor.severity.fraction <= hi


def test_replay_of_a_degrading_leg_through_the_cli(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """A tlog with a leg at 85 %: exit code 1, state leg_degrading, the severity keys in events and final."""
    import json

    from procedures.cli import main

    log = tmp_path / "f.tlog"
    assert main(["health", "simulate", "--duration", "16", "--fault", "degraded-leg:2:0.85@5", "--seed", "3",
                 "-o", str(log)]) == 0
    capsys.readouterr()
    assert main(["health", "replay", str(log), "--json"]) == 1
    f = json.loads(capsys.readouterr().out)["flights"][0]
    fin = f["final"]
    assert (fin["state"], fin["leg"]) == ("leg_degrading", 2) and abs(fin["stiffness_fraction"] - 0.85) <= 0.05
    assert fin["stiffness_interval"][0] <= fin["stiffness_fraction"] <= fin["stiffness_interval"][1]
    assert all({"stiffness_fraction", "stiffness_interval"} <= set(e) for e in f["events"])
    assert "degrading" in f["finding"]
