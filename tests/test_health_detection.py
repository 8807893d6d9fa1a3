"""Must-show detection figures over simulated flights: every leg, broken and at 50 %, several seeds."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.signal import resample_poly

from bench.faults import LegFault
from bench.sim.flight import FlightSimConfig, ImuModel, flight_truth, simulate_flight, write_flight_tlog
from bench.sim.plant import IsolatorPlant
from ident.health.diagnosis import HealthResult
from ident.kinematics.sensors import specific_force
from ident.model.formulation import system_matrices
from ident.model.modes import modal_analysis
from procedures.flight_file import FlightConfig, load_flight
from procedures.flight_replay import diagnose_arrays, replay_file

FAULT_AT = 5.0
SEEDS = (0, 1, 2)


@pytest.fixture(scope="module")
def flight() -> FlightConfig:
    return load_flight()


def judge(events: list[tuple[float, str, int | None]], final: tuple[str, int | None], fault: LegFault,
          ) -> tuple[bool, float | None, bool]:
    """(false alarm before the fault, delay of the first alarm after it, right state and leg named)."""
    early = any(t < fault.time_s and s != "intact" for t, s, _ in events)
    alarms = [(t, s, leg) for t, s, leg in events if t >= fault.time_s and s != "intact"]
    delay = alarms[0][0] - fault.time_s if alarms else None
    right = bool(alarms) and alarms[0][2] == fault.leg and final == (fault.state, fault.leg)
    return early, delay, right


def result_events(r: HealthResult) -> tuple[list[tuple[float, str, int | None]], tuple[str, int | None]]:
    return [(e.t_s, e.state, e.leg) for e in r.events], (r.final.state, r.final.leg)


@pytest.mark.slow
def test_every_leg_broken_and_degraded_array_path(flight: FlightConfig) -> None:
    outcomes: dict[str, list[tuple[bool, float | None, bool]]] = {"leg_broken": [], "leg_degraded": []}
    for leg in range(1, 9):
        for fraction in (0.0, 0.5):
            for seed in SEEDS:
                fault = LegFault.stiffness_fault(leg, fraction, FAULT_AT)
                sim = simulate_flight(flight.spec, FlightSimConfig(duration_s=12.0 if fraction == 0 else 20.0,
                                                                   seed=1000 * leg + 10 * seed + int(fraction * 2),
                                                                   faults=(fault,)))
                r, _ = diagnose_arrays(sim, flight)
                outcomes[fault.state].append(judge(*result_events(r), fault))
    for state, limit in (("leg_broken", 5.0), ("leg_degraded", 60.0)):
        rows = outcomes[state]
        assert len(rows) == 24
        assert not any(early for early, _, _ in rows), f"{state}: alarm before the fault"
        delays = [d for _, d, _ in rows]
        assert all(d is not None and d <= limit for d in delays), f"{state}: delays {delays}"
        assert sum(right for _, _, right in rows) >= 0.95 * len(rows)


def test_detection_through_real_tlogs(flight: FlightConfig, tmp_path: Path) -> None:
    rows = []
    cases = [LegFault.stiffness_fault(leg, 0.0, FAULT_AT) for leg in range(1, 9)]
    cases += [LegFault.stiffness_fault(leg, 0.5, FAULT_AT) for leg in (1, 4, 6, 7)]
    for i, fault in enumerate(cases):
        sim = simulate_flight(flight.spec, FlightSimConfig(duration_s=14.0, seed=500 + i, faults=(fault,)))
        path = tmp_path / f"f{i}.tlog"
        write_flight_tlog(sim, path)
        a = replay_file(path, flight, with_tracks=False)
        assert a.result is not None
        early, delay, right = judge(*result_events(a.result), fault)
        rows.append((fault, early, delay, right))
        assert a.log.counts.crc_failures == 0 and a.log.counts.bad_bytes == 0
        assert a.log.streams["base"].lost > 0 or a.log.streams["payload"].lost > 0  # the sim loses messages
    assert not any(r[1] for r in rows)
    assert all(r[2] is not None and r[2] <= (5.0 if r[0].fraction == 0 else 60.0) for r in rows)
    assert sum(r[3] for r in rows) >= 0.95 * len(rows)


@pytest.mark.slow
def test_no_alarm_over_an_hour_of_intact_flight(flight: FlightConfig, tmp_path: Path) -> None:
    total = 0.0
    worst = 0.0
    for seed in range(11):
        sim = simulate_flight(flight.spec, FlightSimConfig(duration_s=300.0, seed=7000 + seed))
        r, _ = diagnose_arrays(sim, flight)
        assert r.events == (), f"seed {seed}: {r.events[:3]}"
        worst = max(worst, float(r.posterior[:, 1:].max()))
        total += 300.0
    for seed in range(5):  # the rest through written logs (losses, bursts, duplicates, reordering)
        sim = simulate_flight(flight.spec, FlightSimConfig(duration_s=60.0, seed=7100 + seed))
        path = tmp_path / f"intact{seed}.tlog"
        write_flight_tlog(sim, path)
        a = replay_file(path, flight, with_tracks=False)
        assert a.result is not None and a.result.events == ()
        assert a.to_json()["final"]["state"] == "intact"
        worst = max(worst, float(a.result.posterior[:, 1:].max()))
        total += 60.0
    assert total >= 3600.0
    assert worst < 0.5


def test_mirror_legs_share_frequencies_but_are_told_apart(flight: FlightConfig) -> None:
    iso = flight.spec.isolator
    for a, b in ((1, 6), (2, 5), (3, 8), (4, 7)):
        fa = modal_analysis(system_matrices(iso.with_broken_leg(a))).damped_hz()
        fb = modal_analysis(system_matrices(iso.with_broken_leg(b))).damped_hz()
        # the same to within the products of inertia's small asymmetry (< 1 %): frequencies cannot tell them apart
        np.testing.assert_allclose(np.sort(fa), np.sort(fb), rtol=0.01)
        for leg in (a, b):
            sim = simulate_flight(flight.spec, FlightSimConfig(duration_s=8.0, seed=leg,
                                                               faults=(LegFault.stiffness_fault(leg, 0.0, 3.0),)))
            r, _ = diagnose_arrays(sim, flight)
            assert (r.final.state, r.final.leg) == ("leg_broken", leg)
            # its mirror image is far less probable
            mirror = b if leg == a else a
            j_mirror = next(i for i, h in enumerate(r.hypotheses) if h.state == "leg_broken" and h.leg == mirror)
            assert r.posterior[-1, j_mirror] < 1e-3


def test_flights_come_from_the_bench_plant_and_its_faults_are_detected(flight: FlightConfig) -> None:
    """The flight's truth is the bench's IsolatorPlant (M, K, C in absolute coordinates), not the bank's
    relative model: its matrices switch to the broken leg at the fault, the state stays continuous, the
    IMUs read that truth, and the bank finds the leg."""
    iso = flight.spec.isolator
    fault = LegFault.stiffness_fault(4, 0.0, 3.0)
    quiet = ImuModel(accel_noise_density=0.0, gyro_noise_density=0.0, accel_bias_m_s2=0.0, gyro_bias_rad_s=0.0,
                     accel_lsb_m_s2=1e-9, gyro_lsb_rad_s=1e-12, stamp_jitter_s=0.0)
    cfg = FlightSimConfig(duration_s=8.0, seed=77, faults=(fault,), base_imu=quiet, payload_imu=quiet)
    truth = flight_truth(flight.spec, cfg)
    assert isinstance(truth.plant, IsolatorPlant)
    broken = system_matrices(iso.with_broken_leg(4), cfg.formulation)
    np.testing.assert_array_equal(truth.plant.matrices.stiffness, broken.stiffness)
    assert not np.allclose(system_matrices(iso, cfg.formulation).stiffness, broken.stiffness)
    # the relative motion q − p has no jump at the switch: its step there is like its neighbours'
    rel = truth.payload.twist - truth.base.twist
    k = int(np.ceil(fault.time_s * cfg.internal_rate_hz))
    steps = np.abs(np.diff(rel[k - 50:k + 50], axis=0)).max(axis=1)
    assert steps[47:53].max() < 3 * np.median(steps)
    # the noise-free payload IMU reads the plant's payload through the sensor model and its decimator
    sim = simulate_flight(flight.spec, cfg)
    force = specific_force(np.zeros(3), np.eye(3), truth.payload.twist, truth.payload.accel)
    decimated = resample_poly(force, 1, 3, axis=0)[: sim.payload.accel.shape[0]]
    np.testing.assert_allclose(sim.payload.accel, decimated, rtol=0, atol=1e-8)
    # and the bank, given the noisy IMUs of the same flight, names the broken leg after the fault
    noisy = simulate_flight(flight.spec, FlightSimConfig(duration_s=8.0, seed=77, faults=(fault,)))
    r, _ = diagnose_arrays(noisy, flight)
    events, final = result_events(r)
    early, delay, right = judge(events, final, fault)
    assert not early and delay is not None and delay <= 5.0 and right
