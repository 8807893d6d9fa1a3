"""FRF estimators on simulated sensor signals through the exact model."""

from __future__ import annotations

import numpy as np
import pytest
from simulated_signals import (
    SensorImperfections,
    default_sensors,
    log_sweep,
    random_motion,
    simulate_sensors,
    stepped_sine,
)

from ident.errors import InputError
from ident.identification.frf.sine import sine_run, sweep_blocks, sweep_departure, transmissibility_from_runs
from ident.identification.frf.types import DrivePhase
from ident.identification.frf.welch import CrossSpectra, random_frf
from ident.identification.signals import uniform_chunks
from ident.kinematics import PlatformKinematics
from ident.model.formulation import SystemMatrices, system_matrices
from ident.model.isolator_file import IsolatorSpec
from ident.model.transmissibility import transmissibility_response

IMPERFECT = SensorImperfections(accel_noise=0.02, gyro_noise=0.002, accel_lsb=0.0048, gyro_lsb=0.00027,
                                frame_loss=0.01, frame_samples=8)


@pytest.fixture(scope="module")
def plant(paper_spec: IsolatorSpec) -> tuple[SystemMatrices, float]:
    return system_matrices(paper_spec.isolator), float(paper_spec.isolator.layout.height)


def test_stepped_sine_lockin_matches_model(plant: tuple[SystemMatrices, float]) -> None:
    sm, h = plant
    freqs = [3.0, 6.6, 14.0, 25.0]
    m = stepped_sine("Ty", freqs, dwell_s=4.0, amplitude=2.0, sample_rate_hz=2000.0, height=h,
                     amplitude_kind="acceleration")
    samples = simulate_sensors(sm, m, default_sensors(), h, IMPERFECT, decimate=4)
    drive = DrivePhase(m.time_s[::40], m.drive_hz[::40])  # a 50 Hz status trace
    run = sine_run(samples, drive, "Ty", h, stepped=True, settle_s=2.0)
    np.testing.assert_allclose(run.frequencies_hz, freqs, rtol=1e-9)
    model = transmissibility_response(sm, run.frequencies_hz).matrix[:, :, 1]
    col = run.column().matrix[:, :, 0]
    driven = np.abs(col[:, 1] - model[:, 1]) / np.abs(model[:, 1])
    assert driven.max() < 5e-3
    others = np.abs(col - model) / np.abs(model).max()
    assert others.max() < 0.01


def test_sweep_with_reference_channel_phase_matches_status_trace(plant: tuple[SystemMatrices, float]) -> None:
    sm, h = plant
    m = log_sweep("Tz", 2.0, 30.0, 2.0, 3.0, 2000.0, h, amplitude_kind="acceleration")
    samples = simulate_sensors(sm, m, default_sensors(), h, IMPERFECT, decimate=4)
    status = DrivePhase(m.time_s[::40], m.drive_hz[::40])
    ref = next(s for s in samples if s.sensor.name == "base-imu")
    from_ref = DrivePhase.from_reference(ref.time_s, ref.accel[:, 2])  # type: ignore[index]
    a = sine_run(samples, status, "Tz", h, band_hz=(3.0, 25.0)).column()
    b = sine_run(samples, from_ref, "Tz", h, band_hz=(3.0, 25.0)).column()
    model = transmissibility_response(sm, a.frequencies_hz).matrix[:, 2, 2]
    # At 2 oct/min the response lags the sweep (sweep-rate effect, ≈ 2.5 % at the Tz peak).
    assert np.max(np.abs(a.matrix[:, 2, 0] - model) / np.abs(model).max()) < 0.03
    common = np.interp(a.frequencies_hz, b.frequencies_hz, np.abs(b.matrix[:, 2, 0]))
    np.testing.assert_allclose(common, np.abs(a.matrix[:, 2, 0]), rtol=0.01)


def test_random_single_axis_h1_h2_hv_and_coherence(plant: tuple[SystemMatrices, float]) -> None:
    sm, h = plant
    m = random_motion([0, 0, 3.0, 0, 0, 0], (1.0, 60.0), 120.0, 1000.0, seed=4)
    samples = simulate_sensors(sm, m, default_sensors(), h, IMPERFECT)
    res = random_frf(samples, h, nperseg=1024, band_hz=(2.0, 40.0), inputs=["Tz"])
    model = transmissibility_response(sm, res.frequencies_hz).matrix[:, 2, 2]
    coh = res.coherence[:, 2, 0]
    assert res.n_averages > 200
    assert np.all(coh <= 1 + 1e-9) and np.median(coh) > 0.95
    good = coh > 0.9
    for est in (res.h1, res.h2, res.hv):
        rel = np.abs(est[good, 2, 0] - model[good]) / np.abs(model[good])
        assert np.median(rel) < 0.02
    # H1 is biased low and H2 high by output / input noise; Hv lies between.
    mag1, mag2, magv = (np.abs(x[good, 2, 0]) for x in (res.h1, res.h2, res.hv))
    assert np.all(mag1 <= mag2 * (1 + 1e-12))
    assert np.all((magv >= mag1 * (1 - 1e-9)) & (magv <= mag2 * (1 + 1e-9)))


def test_random_multi_input_h1_mimo_recovers_full_matrix(plant: tuple[SystemMatrices, float]) -> None:
    sm, h = plant
    m = random_motion([3.0, 3.0, 3.0, 30.0, 30.0, 30.0], (1.0, 60.0), 150.0, 1000.0, seed=5)
    samples = simulate_sensors(sm, m, default_sensors(), h, IMPERFECT)
    res = random_frf(samples, h, nperseg=2048, band_hz=(3.0, 30.0))
    model = transmissibility_response(sm, res.frequencies_hz).matrix
    err = np.abs(res.h1_mimo - model) / np.abs(model).max(axis=(0, 1))[None, None, :]
    assert np.median(err) < 0.01
    good = res.multiple_coherence > 0.99  # (line, output) pairs explained by the six inputs
    assert good.mean() > 0.5
    assert err[good].max() < 0.08  # Hann-window bias at the lightly damped peaks (Δf = 0.5 Hz)
    assert np.median(res.multiple_coherence) > 0.98
    frf = res.estimate("H1-MIMO")
    assert frf.inputs == ("Tx", "Ty", "Tz", "Rx", "Ry", "Rz")


def test_cross_spectra_do_not_depend_on_chunking(plant: tuple[SystemMatrices, float]) -> None:
    sm, h = plant
    m = random_motion([1.0, 0, 1.0, 0, 10.0, 0], (1.0, 40.0), 30.0, 500.0, seed=6)
    samples = simulate_sensors(sm, m, default_sensors(), h)
    base = [s for s in samples if s.sensor.platform == "base"]
    pay = [s for s in samples if s.sensor.platform == "payload"]
    nb = sum(s.sensor.n_channels for s in base)
    results = []
    for chunk in (997, 4096, 10**6):
        acc = CrossSpectra(PlatformKinematics([s.sensor for s in base]), PlatformKinematics([s.sensor for s in pay]),
                           500.0, 512, height=h, band_hz=(1.0, 40.0), inputs=["Tx", "Tz", "Ry"])
        for block, valid in uniform_chunks(base + pay, 500.0, chunk):
            acc.add(block[:, :nb], block[:, nb:], valid)
        results.append(acc.result())
    for r in results[1:]:
        assert r.n_averages == results[0].n_averages
        np.testing.assert_allclose(r.h1_mimo, results[0].h1_mimo, rtol=1e-9, atol=1e-12)


def test_runs_must_overlap_and_be_distinct(plant: tuple[SystemMatrices, float]) -> None:
    sm, h = plant
    m = log_sweep("Tx", 2.0, 8.0, 12.0, 2.0, 1000.0, h, amplitude_kind="acceleration")
    samples = simulate_sensors(sm, m, default_sensors(), h)
    run = sine_run(samples, DrivePhase(m.time_s[::20], m.drive_hz[::20]), "Tx", h)
    with pytest.raises(InputError, match="more than one run drives Tx"):
        transmissibility_from_runs([run, run])
    with pytest.raises(InputError, match="axis"):
        sine_run(samples, DrivePhase(m.time_s[::20], m.drive_hz[::20]), "Qx", h)


@pytest.mark.slow
def test_tracking_block_with_a_hole_is_reestimated_at_its_samples_frequency(plant: tuple[SystemMatrices, float]
                                                                              ) -> None:
    """A 0.6 s stretch cut from every sensor near the Tz mode (a lost chunk): the blocks it cut are fitted
    on the samples left and put at their mean drive frequency, where they match the model as well as the
    intact run's lines do; left at their nominal frequency they would not."""
    sm, h = plant
    m = log_sweep("Tz", 2.0, 30.0, 2.0, 3.0, 2000.0, h, amplitude_kind="acceleration")
    samples = simulate_sensors(sm, m, default_sensors(), h, IMPERFECT, decimate=4)
    status = DrivePhase(m.time_s[::40], m.drive_hz[::40])
    t_hole = float(np.interp(6.0, m.drive_hz[m.time_s > 3.5], m.time_s[m.time_s > 3.5]))  # drive at 6 Hz
    cut = [type(s)(s.sensor, s.time_s[keep], None if s.accel is None else s.accel[keep],
                   None if s.gyro is None else s.gyro[keep], s.lost)
           for s in samples for keep in [(s.time_s < t_hole) | (s.time_s > t_hole + 0.6)]]
    intact = sine_run(samples, status, "Tz", h, band_hz=(3.0, 25.0))
    holed = sine_run(cut, status, "Tz", h, band_hz=(3.0, 25.0))
    moved = holed.reestimated
    assert moved is not None and 1 <= np.count_nonzero(moved) <= 3 and not np.any(holed.lost_mask)
    assert intact.reestimated is not None and not intact.reestimated.any()  # frame loss alone is no hole
    np.testing.assert_array_equal(holed.frequencies_hz[~moved], intact.frequencies_hz[~moved])

    def error(run_h: np.ndarray, f: np.ndarray) -> np.ndarray:
        model = transmissibility_response(sm, f).matrix[:, 2, 2]
        return np.asarray(np.abs(run_h - model) / np.abs(model))

    col = holed.column().matrix[moved, 2, 0]
    at_samples = error(col, holed.frequencies_hz[moved])
    at_nominal = error(col, intact.frequencies_hz[moved])
    reference = error(intact.column().matrix[moved, 2, 0], intact.frequencies_hz[moved])
    assert at_samples.max() < reference.max() + 0.01, (at_samples, reference)
    assert at_nominal.max() > 2 * at_samples.max(), (at_nominal, at_samples)


def _held_log_sweep(status_phase_s: float, hold_s: float, start_s: float) -> tuple[DrivePhase, float]:
    """A drive trace at 50 Hz status: idle, held at 3 Hz for ``hold_s`` (ramp-up, settling), then a log sweep
    at 20 oct/min to 25 Hz; status frames fall ``status_phase_s`` after whole 20 ms.  Returns the trace and
    the true departure time."""
    rate = 20.0 / 60.0                                    # octaves per second
    t_dep = start_s + hold_s
    t_end = t_dep + np.log2(25.0 / 3.0) / rate
    t = np.arange(0.0, t_end + 1.0, 0.02) + status_phase_s
    f = np.where(t < start_s, 0.0, np.where(t < t_dep, 3.0, np.minimum(3.0 * 2.0 ** (rate * (t - t_dep)), 25.0)))
    return DrivePhase(t, f), t_dep


def test_sweep_blocks_of_one_sweep_law_fall_on_the_same_lines_wherever_the_status_frames_fall() -> None:
    """Two runs of one sweep: statuses 13 ms out of phase, the drive held 0.46 s in one and 0.38 s in the
    other (as measured across the bridge), starting 1 s apart: same number of blocks, same frequencies."""
    a, dep_a = _held_log_sweep(0.0, 0.38, 0.2)
    b, dep_b = _held_log_sweep(0.013, 0.46, 1.2)
    assert sweep_departure(a) == pytest.approx(dep_a, abs=1e-9)
    assert sweep_departure(b) == pytest.approx(dep_b, abs=1e-9)
    blocks = []
    for drive in (a, b):
        bl = sweep_blocks(drive)
        blocks.append(np.array([np.mean(drive.frequency(np.linspace(t0, t1, 201))) for t0, t1 in bl]))
    inside = [f[(f > 3.3) & (f < 22.5)] for f in blocks]
    assert inside[0].size == inside[1].size >= 14
    # the same lines: to 1e-5 (the first block's mean reads the trace's straight line across the corner
    # where the hold ends, which differs with the statuses' phase), where one schedule needs half a spacing
    np.testing.assert_allclose(inside[1], inside[0], rtol=2e-5)
    # a trace that sweeps from its first status holds nothing: the blocks start at that status
    t = np.arange(0, 10, 0.02)
    assert sweep_departure(DrivePhase(t, 3.0 * 2.0 ** (t / 3.0))) is None
