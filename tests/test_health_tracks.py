"""In-flight frequency and leg-stiffness tracks; findings for logs the diagnosis cannot use."""

from __future__ import annotations

import io

import numpy as np
import pytest

from bench.faults import LegFault
from bench.sim.flight import FlightSimConfig, simulate_flight
from drivers.mavlink import TlogWriter, read_tlog
from ident.health.diagnosis import HealthConfig, HypothesisBank
from ident.health.motion import ImuGeometry, MotionChannels, align_imus, motion_channels
from ident.health.tracks import frequency_tracks
from ident.model.formulation import system_matrices
from ident.model.isolator_file import IsolatorSpec
from ident.model.modes import modal_analysis
from procedures.flight_file import load_flight
from procedures.flight_replay import NO_STREAM, analyse_log


def channels(spec: IsolatorSpec, cfg: FlightSimConfig) -> MotionChannels:
    sim = simulate_flight(spec, cfg)
    boot = cfg.boot_offset_s
    al = align_imus(sim.base.stamp_s - boot, sim.base.accel, sim.base.gyro, sim.payload.stamp_s - boot,
                    sim.payload.accel, sim.payload.gyro)
    sm = system_matrices(spec.isolator)
    return motion_channels(al, ImuGeometry.centred(), ImuGeometry.centred(), spec.isolator.layout.height,
                           sm.reference_point)


def test_tracks_follow_the_model_and_show_the_broken_leg(paper_spec: IsolatorSpec) -> None:
    mo = channels(paper_spec, FlightSimConfig(duration_s=40, seed=21, faults=(LegFault.stiffness_fault(2, 0.0, 20.0),)))
    tr = frequency_tracks(mo, paper_spec.isolator)
    before = tr.time_s < 17
    after = tr.time_s > 23
    intact = modal_analysis(system_matrices(paper_spec.isolator)).damped_hz()
    broken = modal_analysis(system_matrices(paper_spec.isolator.with_broken_leg(2))).damped_hz()
    np.testing.assert_allclose(tr.nominal_hz, intact)
    f_before = np.nanmedian(tr.frequency_smoothed_hz[before], axis=0)
    f_after = np.nanmedian(tr.frequency_smoothed_hz[after], axis=0)
    np.testing.assert_allclose(f_before, intact, rtol=0.05)
    np.testing.assert_allclose(np.sort(f_after), np.sort(broken), rtol=0.06)
    legs_after = np.nanmedian(tr.leg_fraction_smoothed[after], axis=0)
    legs_before = np.nanmedian(tr.leg_fraction_smoothed[before], axis=0)
    assert abs(legs_after[1]) < 0.15
    assert np.all(np.abs(np.delete(legs_after, 1) - 1) < 0.15)
    assert np.all(np.abs(legs_before - 1) < 0.15)
    assert np.all(tr.frequency_sigma_hz[np.isfinite(tr.frequency_sigma_hz)] > 0)
    # the diagnosis alone does not need the band-passed q̈: channels made without it refuse the tracks
    sm = system_matrices(paper_spec.isolator)
    al = align_imus(mo.time_s, np.zeros((mo.time_s.size, 3)), np.zeros((mo.time_s.size, 3)), mo.time_s,
                    np.zeros((mo.time_s.size, 3)), np.zeros((mo.time_s.size, 3)))
    lean = motion_channels(al, ImuGeometry.centred(), ImuGeometry.centred(), paper_spec.isolator.layout.height,
                           sm.reference_point, with_payload_accel=False)
    assert lean.payload_accel.shape == (0, 6) and lean.base_input.shape == (mo.time_s.size, 6)
    with pytest.raises(ValueError, match="without payload_accel"):
        frequency_tracks(lean, paper_spec.isolator)


def test_six_leg_bank_leaves_out_unstable_hypotheses(paper_spec: IsolatorSpec) -> None:
    from ident.model.geometry import grouped_layout
    from ident.model.isolator import Isolator

    layout = grouped_layout(n_groups=3, base_radius=0.5, payload_radius=0.44, height=0.1,
                            payload_angle_rad=np.radians(35), base_angle_rad=np.radians(20))
    iso = Isolator(layout=layout, stiffness=np.full(layout.n_legs, 17000.0), damping=np.full(layout.n_legs, 120.0),
                   mass=paper_spec.isolator.mass)
    bank = HypothesisBank(iso, HealthConfig(), 1 / 200)
    assert {h.state for h in bank.unstable} == {"leg_broken"} and len(bank.unstable) == 6
    assert [h.state for h in bank.hypotheses].count("leg_degraded") == 6


def _one_stream_log(seconds: float, ids: tuple[int, ...]) -> bytes:
    buf = io.BytesIO()
    with TlogWriter(buf) as w:
        enc = w.encoder(1, 154)
        for k in range(int(seconds * 200)):
            for i in ids:
                w.write_message(enc.highres_imu_encode(k * 5000, 0, 0, 9.8, 0, 0, 0, 0, 0, 0, 0, 0, 0, 20, 63, i),
                                1, 154, 1.7e9 + k * 0.005)
    return buf.getvalue()


@pytest.mark.parametrize(("ids", "seconds", "needle"), [((0,), 5.0, "payload"), ((0, 1), 0.8, "long enough")])
def test_unusable_logs_get_a_plain_finding(ids: tuple[int, ...], seconds: float, needle: str) -> None:
    flight = load_flight()
    a = analyse_log(read_tlog(_one_stream_log(seconds, ids), flight.selection), flight)
    assert a.finding.startswith(NO_STREAM) and needle in a.finding
    assert a.result is None and a.to_json()["final"] == {"state": "unknown", "leg": None, "stiffness_fraction": None,
                                                                 "stiffness_interval": None}
