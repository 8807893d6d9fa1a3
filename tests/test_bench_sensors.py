"""Simulated sensors: the contract's physics, own clocks, interpolation, noise, bias, LSB, saturation."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from bench.errors import BenchError
from bench.sim.excitation import SineSweep, SteppedSine
from bench.sim.plant import IsolatorPlant
from bench.sim.sensors import (
    PlatformMotion,
    SensorError,
    SensorSpec,
    SimulatedSensor,
    base_platform_motion,
    sample_group,
)
from ident.kinematics.frames import G0
from ident.kinematics.sensors import angular_rate, specific_force
from ident.model.formulation import system_matrices
from ident.model.transmissibility import transmissibility_response

# sensor x along platform −y, sensor y along platform +x, z up
ROT = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
DT = 1.0 / 4000.0
W = 2 * np.pi * 37.0
AMP = np.array([1e-4, -2e-4, 3e-4, 1e-3, -2e-3, 5e-4])


def _sine(t: np.ndarray) -> PlatformMotion:
    tt = np.asarray(t)[:, None]
    return PlatformMotion(time_s=np.asarray(t), twist=AMP * np.sin(W * tt), rate=AMP * W * np.cos(W * tt),
                          accel=-AMP * W**2 * np.sin(W * tt), jerk=-AMP * W**3 * np.cos(W * tt))


def _ideal(**kw: Any) -> SensorSpec:
    base: dict[str, Any] = dict(name="p1", platform="payload", position_m=np.array([0.1, 0.05, 0.02]), orientation=ROT,
                sample_rate_hz=2000.0, accel=True, gyro=True, accel_noise_density=0.0, gyro_noise_density=0.0,
                accel_lsb=0.0, gyro_lsb=0.0)
    base.update(kw)
    return SensorSpec(**base)


def test_contract_formula_at_rest_and_by_hand():
    # at rest, axes aligned: +g0 on z
    f = specific_force([0.3, 0, 0], np.eye(3), np.zeros((1, 6)), np.zeros((1, 6)))
    assert np.allclose(f, [[0, 0, G0]])
    # a tilt θy = +0.01 rad: gravity leaks into x as −g0 (θ × e_z)_x = −g0 θy
    f = specific_force([0, 0, 0], np.eye(3), [[0, 0, 0, 0, 0.01, 0]], np.zeros((1, 6)))
    assert np.allclose(f, [[-G0 * 0.01, 0, G0]])
    # θ̈z = 2 rad/s² at r = (0.1, 0, 0): tangential +0.2 m/s² along y; read by the rotated sensor on its −x
    f = specific_force([0.1, 0, 0], ROT, np.zeros((1, 6)), [[0, 0, 0, 0, 0, 2.0]])
    assert np.allclose(f, [[-0.2, 0, G0]])
    assert np.allclose(angular_rate(ROT, [[0, 0, 0, 0.5, 0, 0]]), [[0, 0.5, 0]])


def test_samples_follow_own_clock_and_interpolate_exactly():
    spec = _ideal(clock_ppm=50.0, start_offset_s=3e-4)
    sensor = SimulatedSensor(spec)
    blocks = [sensor.sample(_sine((np.arange(400) + 1 + 400 * b) * DT)) for b in range(10)]
    counter = np.concatenate([b.counter for b in blocks])
    assert np.array_equal(counter, np.arange(counter.size))
    # last sample not after t = 1 s: k ≤ (1·(1 + 50 ppm) − 0.3 ms)·2000
    assert counter[-1] == int(np.floor((1.0 * (1 + 50e-6) - 3e-4) * 2000))
    time_s = np.concatenate([b.time_s for b in blocks])
    assert np.allclose(time_s, 3e-4 + counter / 2000.0, rtol=0, atol=1e-12)
    tb = sensor.bench_time_of(counter)
    assert np.all(np.diff(tb) == pytest.approx(1 / (2000.0 * (1 + 50e-6)), rel=1e-9))
    truth = _sine(tb)
    fa = specific_force(spec.position_m, ROT, truth.twist, truth.accel)
    fg = angular_rate(ROT, truth.rate)
    acc = np.concatenate([b.accel for b in blocks])
    gyr = np.concatenate([b.gyro for b in blocks])
    dyn = np.abs(fa - fa.mean(axis=0)).max()
    # first sample falls between the rest state at t = 0 and the grid: skip it
    assert np.abs(acc[1:] - fa[1:]).max() < 1e-6 * dyn  # cubic Hermite with the jerk
    assert np.abs(gyr[1:] - fg[1:]).max() < 1e-6 * np.abs(fg).max()


def test_linear_interpolation_without_jerk_is_coarser():
    spec = _ideal(gyro=False, clock_ppm=120.0, start_offset_s=1e-4)  # instants off the plant grid
    s_h, s_l = SimulatedSensor(spec), SimulatedSensor(spec)
    tg = (np.arange(4000) + 1) * DT
    m = _sine(tg)
    a_h = s_h.sample(m).accel
    a_l = s_l.sample(PlatformMotion(m.time_s, m.twist, m.rate, m.accel, None)).accel
    assert a_h is not None and a_l is not None
    tb = s_h.bench_time_of(np.arange(a_h.shape[0]))
    truth = _sine(tb)
    fa = specific_force(spec.position_m, ROT, truth.twist, truth.accel)
    e_h, e_l = np.abs(a_h - fa)[1:].max(), np.abs(a_l - fa)[1:].max()
    dyn = np.abs(fa - fa.mean(axis=0)).max()
    assert e_h < 1e-6 * dyn < e_l < 1e-2 * dyn


def test_noise_bias_quantisation_and_saturation():
    fs = 1000.0
    spec = SensorSpec(name="b1", platform="base", position_m=np.zeros(3), sample_rate_hz=fs, accel=True, gyro=True,
                      accel_noise_density=2e-3, gyro_noise_density=1e-4, accel_bias=np.array([0.05, -0.02, 0.0]),
                      gyro_bias=np.array([0.0, 0.0, 0.01]), accel_lsb=1e-3, gyro_lsb=1e-5, seed=7)
    s = SimulatedSensor(spec)
    tg = np.arange(1, 40001, dtype=np.float64) * DT
    z = np.zeros((tg.size, 6))
    b = s.sample(PlatformMotion(tg, z, z, z))
    a = b.accel
    assert a is not None and b.gyro is not None
    assert a.shape == (10001, 3)  # t = 0 … 10 s inclusive
    sigma = 2e-3 * np.sqrt(fs / 2)
    assert np.allclose(a.mean(axis=0), [0.05, -0.02, G0], rtol=0, atol=4 * sigma / np.sqrt(a.shape[0]))
    assert np.std(a[:, 0]) == pytest.approx(2e-3 * np.sqrt(fs / 2), rel=0.05)
    assert np.std(b.gyro[:, 2]) == pytest.approx(1e-4 * np.sqrt(fs / 2), rel=0.05)
    assert np.allclose(a / 1e-3, np.round(a / 1e-3), atol=1e-6)  # on the LSB grid
    # same seed, same samples; another seed, other noise
    again = SimulatedSensor(spec).sample(PlatformMotion(tg, z, z, z))
    assert again.accel is not None and np.array_equal(again.accel, a)
    other = SimulatedSensor(SensorSpec(**{**spec.__dict__, "seed": 8})).sample(PlatformMotion(tg, z, z, z))
    assert other.accel is not None and not np.array_equal(other.accel, a)
    # saturation at full scale: a 3 g sine on a 2 g sensor is clipped
    sat = SimulatedSensor(SensorSpec(name="s", platform="base", position_m=np.zeros(3), sample_rate_hz=fs,
                                     accel_full_scale=2 * G0, accel_noise_density=0.0, accel_lsb=0.0))
    acc6 = np.zeros((tg.size, 6))
    acc6[:, 0] = 3 * G0 * np.sin(2 * np.pi * 20 * tg)
    out = sat.sample(PlatformMotion(tg, np.zeros_like(acc6), np.zeros_like(acc6), acc6)).accel
    assert out is not None
    assert out[:, 0].max() == pytest.approx(2 * G0) and out[:, 0].min() == pytest.approx(-2 * G0)
    assert sat.saturated_samples > 0
    sat.force_saturation()
    forced = sat.sample(PlatformMotion(tg + tg[-1], np.zeros_like(acc6), np.zeros_like(acc6), acc6 * 0)).accel
    assert np.all(forced == 2 * G0)


def test_base_sensor_on_a_sweep_sees_the_drive():
    sw = SineSweep.create("Tx", 5.0, 20.0, "0.5g", rate_oct_per_min=60.0, ramp_s=0.2)
    tg = (np.arange(int(sw.duration_s / DT)) + 1) * DT
    m = sw.motion(tg)
    spec = _ideal(name="b1", platform="base", orientation=np.eye(3), gyro=False, position_m=np.array([0.1, 0, 0]))
    s = SimulatedSensor(spec)
    b = s.sample(base_platform_motion(tg, m.twist(), m.twist_rate(), m.twist_accel()))
    mid = (b.time_s > 0.5) & (b.time_s < sw.duration_s - 0.5)
    assert b.accel is not None
    assert np.abs(b.accel[mid, 0]).max() / G0 == pytest.approx(0.5, rel=5e-3)
    assert np.allclose(b.accel[:, 2], G0)


def test_payload_sensor_on_the_plant(paper_spec):
    """A payload sensor at the centre reads the base motion through the model's H_zz (after the transient)."""
    sm = system_matrices(paper_spec.isolator)
    plant = IsolatorPlant(sm, DT)
    tg = (np.arange(8000) + 1) * DT
    w = 2 * np.pi * 1.0
    p = np.zeros((tg.size, 6))
    v = np.zeros_like(p)
    a = np.zeros_like(p)
    p[:, 2], v[:, 2], a[:, 2] = 1e-3 * np.sin(w * tg), 1e-3 * w * np.cos(w * tg), -1e-3 * w**2 * np.sin(w * tg)
    r = plant.payload_about_centre(plant.advance(p, v, a))
    s = SimulatedSensor(_ideal(orientation=np.eye(3), gyro=False, position_m=np.zeros(3)))
    b = s.sample(r)
    late = b.time_s > 1.5
    assert b.accel is not None
    tb = s.bench_time_of(b.counter)
    h = transmissibility_response(sm, np.array([1.0])).element("Tz", "Tz")[0]
    expected = -1e-3 * w**2 * np.imag(h * np.exp(1j * w * tb[late]))
    assert np.abs(b.accel[late, 2] - G0 - expected).max() < 1e-3 * 1e-3 * w**2


def test_invalid_specs():
    with pytest.raises(SensorError, match="orientation"):
        _ideal(orientation=np.ones((3, 3)))
    with pytest.raises(SensorError, match="platform"):
        _ideal(platform="roof")
    with pytest.raises(SensorError, match="sample_rate_hz"):
        _ideal(sample_rate_hz=0.0)
    assert issubclass(SensorError, BenchError)
    meta = _ideal().to_metadata()
    assert meta["platform"] == "payload" and meta["orientation"] == ROT.tolist() and meta["gyro"] is True


def test_sample_group_equals_individual_sampling():
    specs = [_ideal(name=f"n{i}", clock_ppm=30.0 * i - 40.0, start_offset_s=1e-4 * i, accel_noise_density=1e-3,
                    gyro_noise_density=1e-4, accel_lsb=1e-3, gyro=bool(i % 2), seed=i) for i in range(3)]
    alone = [SimulatedSensor(s) for s in specs]
    group = [SimulatedSensor(s) for s in specs]
    for b in range(6):
        m = _sine((np.arange(173) + 1 + 173 * b) * DT)
        one = [s.sample(m) for s in alone]
        many = sample_group(group, m)
        for x, y in zip(one, many, strict=True):
            assert x.sensor == y.sensor and np.array_equal(x.counter, y.counter)
            assert x.accel is not None and y.accel is not None
            assert np.array_equal(x.time_s, y.time_s) and np.array_equal(x.accel, y.accel)
            assert (x.gyro is None and y.gyro is None) or (
                x.gyro is not None and y.gyro is not None and np.array_equal(x.gyro, y.gyro))
    assert [s.samples_taken for s in group] == [s.samples_taken for s in alone]


def test_stepped_sine_chain_measures_the_model(paper_spec):
    """Excitation → plant → sensors on their own clocks: the measured base→payload ratio is the model's.

    At the payload centre an x accelerometer reads ẍ − g0 θy, so its ratio to the base reading −ω² P
    is H_TxTx + (g0/ω²) H_RyTx, taken from ident's transmissibility.
    """
    sm = system_matrices(paper_spec.isolator)
    freqs = np.array([3.0, 6.6, 15.0, 40.0])
    ss = SteppedSine.create("Tx", freqs, "0.2g", settle_s=2.5, dwell_s=1.0, transition_s=0.2, ramp_s=0.5)
    plant = IsolatorPlant(sm, DT, height_m=paper_spec.isolator.layout.height)
    kw = dict(accel_noise_density=0.0, accel_lsb=0.0, gyro=False, orientation=np.eye(3), position_m=np.zeros(3))
    base = SimulatedSensor(_ideal(name="b", platform="base", clock_ppm=80.0, start_offset_s=2e-4, **kw))
    pay = SimulatedSensor(_ideal(name="p", platform="payload", clock_ppm=-60.0, start_offset_s=7e-4, **kw))
    n_total = int(ss.duration_s / DT)
    blocks_b, blocks_p = [], []
    for lo in range(0, n_total, 300):
        t = (lo + 1 + np.arange(min(300, n_total - lo))) * DT
        m = ss.motion(t)
        tw, tr, ta = m.twist(), m.twist_rate(), m.twist_accel()
        r = plant.payload_about_centre(plant.advance(plant.base_input(tw), plant.base_input(tr), plant.base_input(ta)))
        blocks_b.append(base.sample(base_platform_motion(t, tw, tr, ta, m.twist_jerk())))
        blocks_p.append(pay.sample(r))
    h = transmissibility_response(sm, freqs)
    for f, t0, t1 in ss.dwell_windows():
        w = 2 * np.pi * f
        est = []
        for sensor, blocks in ((base, blocks_b), (pay, blocks_p)):
            c = np.concatenate([b.counter for b in blocks])
            a = np.concatenate([b.accel for b in blocks])[:, 0]
            tb = sensor.bench_time_of(c)
            sel = (tb >= t0) & (tb < t1)
            basis = np.column_stack([np.sin(w * tb[sel]), np.cos(w * tb[sel]), np.ones(sel.sum())])
            coef, *_ = np.linalg.lstsq(basis, a[sel], rcond=None)
            est.append(coef[0] + 1j * coef[1])
        k = int(np.argmin(np.abs(freqs - f)))
        expected = h.element("Tx", "Tx")[k] + G0 / w**2 * h.element("Ry", "Tx")[k]
        assert est[1] / est[0] == pytest.approx(expected, rel=2e-6), f
