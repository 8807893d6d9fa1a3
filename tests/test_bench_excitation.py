"""Base-motion generators: exact frequency, phase and derivatives, regulation, ramps, aborts, random PSD."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import welch

from bench.errors import BenchError
from bench.sim.excitation import (
    STATES,
    AmplitudeProfile,
    ExcitationError,
    RandomExcitation,
    SineSweep,
    SteppedSine,
    parse_amplitude,
    step_frequencies,
)
from ident.kinematics.frames import G0

H = 1e-5  # step of the 5-point derivative used to check the analytic derivatives


def _derivative(fn, t: float, field: str) -> float:
    y = getattr(fn(t + np.arange(-2, 3) * H), field)
    return float((y[0] - 8 * y[1] + 8 * y[3] - y[4]) / (12 * H))


def _check_derivatives(exc, instants, rel=1e-7):
    grid = exc.motion(np.linspace(0, exc.duration_s, 20001))
    peak_v, peak_a, peak_j = (np.abs(x).max() for x in (grid.velocity, grid.acceleration, grid.jerk))
    for t in instants:
        m = exc.motion(np.array([t]))
        assert _derivative(exc.motion, t, "displacement") == pytest.approx(m.velocity[0], abs=rel * peak_v), t
        assert _derivative(exc.motion, t, "velocity") == pytest.approx(m.acceleration[0], abs=rel * peak_a), t
        assert _derivative(exc.motion, t, "acceleration") == pytest.approx(m.jerk[0], abs=10 * rel * peak_j), t


def test_parse_amplitude():
    assert parse_amplitude("0.5g") == (0.5, "g")
    assert parse_amplitude("2mm") == (2.0, "mm")
    assert parse_amplitude(" 1.5 deg") == (1.5, "deg")
    for bad in ("0.5", "2 inch", "-1g", "0g", "g"):
        with pytest.raises(ExcitationError, match="amplitude"):
            parse_amplitude(bad)
    assert issubclass(ExcitationError, BenchError)


def test_log_sweep_frequency_phase_and_duration():
    sw = SineSweep.create("Tx", 1.0, 100.0, "0.5g", rate_oct_per_min=2.0, ramp_s=1.0)
    t_sweep = math.log2(100.0) / 2.0 * 60.0
    assert sw.duration_s == pytest.approx(t_sweep + 2.0, rel=1e-12)
    t = np.array([1.0 + 30.0, 1.0 + 60.0, 1.0 + 90.0])
    assert np.allclose(sw.frequency_at(t), [2.0, 4.0, 8.0], rtol=1e-12)  # one octave per 30 s
    # phase is the exact integral of 2π f: ramp-up at 1 Hz, then f0·60/(r ln2)·(2^(rτ/60) − 1)
    tau = 45.0
    expected = 2 * np.pi * (1.0 * 1.0 + 1.0 * 60.0 / (2.0 * math.log(2)) * (2 ** (2.0 * tau / 60.0) - 1))
    assert sw.motion(np.array([1.0 + tau])).phase_rad[0] == pytest.approx(expected, rel=1e-12)
    # down sweep too
    down = SineSweep.create("Tz", 50.0, 5.0, "1mm", rate_oct_per_min=1.0, ramp_s=0.0)
    assert down.frequency_at(np.array([60.0]))[0] == pytest.approx(25.0, rel=1e-12)


def test_linear_sweep():
    sw = SineSweep.create("Ty", 5.0, 25.0, "1mm", sweep="linear", rate_hz_per_s=0.5, ramp_s=0.5)
    assert sw.duration_s == pytest.approx(41.0)
    assert sw.frequency_at(np.array([0.5 + 10.0]))[0] == pytest.approx(10.0)
    _check_derivatives(sw, [0.3, 3.7, 20.0, 40.9])


@pytest.mark.parametrize("amplitude", ["0.5g", "2mm"])
def test_sweep_derivatives_are_exact(amplitude):
    sw = SineSweep.create("Tx", 2.0, 60.0, amplitude, rate_oct_per_min=4.0, ramp_s=1.0)
    _check_derivatives(sw, [0.4, 0.99, 5.0, 33.3, sw.duration_s - 0.5])


def test_amplitude_regulation_g_and_mm():
    sw = SineSweep.create("Tx", 5.0, 80.0, "0.5g", rate_oct_per_min=4.0, ramp_s=1.0)
    t = np.arange(2.0, sw.duration_s - 2.0, 1e-4)
    m = sw.motion(t)
    assert np.abs(m.acceleration).max() / G0 == pytest.approx(0.5, rel=2e-3)
    assert np.allclose(m.amplitude, 0.5)
    # displacement amplitude follows A g0 / ω² at the instantaneous frequency
    env = np.abs(m.displacement) / (0.5 * G0 / (2 * np.pi * m.frequency_hz) ** 2)
    assert env.max() == pytest.approx(1.0, rel=1e-3)
    sw = SineSweep.create("Tz", 5.0, 80.0, "2mm", rate_oct_per_min=4.0, ramp_s=1.0)
    m = sw.motion(np.arange(2.0, sw.duration_s - 2.0, 1e-4))
    assert np.abs(m.displacement).max() == pytest.approx(2e-3, rel=1e-6)


def test_amplitude_profile_breakpoints():
    prof = AmplitudeProfile(unit="g", frequencies_hz=np.array([5.0, 20.0, 80.0]), values=np.array([0.2, 0.8, 0.8]))
    v, s = prof.value_and_slope(np.array([2.0, 5.0, 10.0, 20.0, 50.0, 200.0]))
    assert np.allclose(v, [0.2, 0.2, 0.4, 0.8, 0.8, 0.8])
    assert np.allclose(s, [0, 1, 1, 0, 0, 0])
    sw = SineSweep.create("Tx", 5.0, 80.0, prof, rate_oct_per_min=6.0, ramp_s=0.5)
    m = sw.motion(np.array([0.5 + 10.0]))  # one octave in: 10 Hz
    assert m.frequency_hz[0] == pytest.approx(10.0)
    assert m.amplitude[0] == pytest.approx(0.4)
    _check_derivatives(sw, [3.0, 10.5, 25.0])
    with pytest.raises(ExcitationError):
        AmplitudeProfile(unit="g", frequencies_hz=np.array([5.0, 4.0]), values=np.array([1.0, 1.0]))


def test_ramps_and_states():
    sw = SineSweep.create("Tx", 10.0, 20.0, "1mm", rate_oct_per_min=6.0, ramp_s=2.0)
    m = sw.motion(np.array([-1.0, 0.0, 1.0, 2.5, sw.duration_s - 1.0, sw.duration_s, sw.duration_s + 5]))
    assert m.states == ["idle", "ramp-up", "ramp-up", "sweep", "ramp-down", "done", "done"]
    assert m.amplitude[1] == 0.0 and m.amplitude[2] == pytest.approx(0.5)
    assert m.displacement[0] == 0.0 and m.displacement[-1] == 0.0 and m.velocity[-1] == 0.0
    assert m.frequency_hz[2] == 10.0 and m.frequency_hz[4] == 20.0
    assert m.amplitude[4] == pytest.approx(0.5)
    assert sw.status_at(3.0)["state"] == "sweep" and sw.status_at(3.0)["axis"] == "Tx"


def test_abort_ramp_down():
    sw = SineSweep.create("Tx", 2.0, 50.0, "0.3g", rate_oct_per_min=3.0, ramp_s=1.0)
    t = np.arange(0.0, 40.0, 1e-4)
    ab = sw.ramp_down(20.0, 0.5)
    before, after = sw.motion(t), ab.motion(t)
    pre = t < 20.0
    assert np.array_equal(before.displacement[pre], after.displacement[pre])
    assert ab.duration_s == pytest.approx(20.5)
    mid = ab.motion(np.array([20.25]))
    assert mid.frequency_hz[0] == pytest.approx(sw.frequency_at(np.array([20.25]))[0], rel=1e-12)
    assert mid.amplitude[0] == pytest.approx(0.15)
    assert STATES[int(mid.state_code[0])] == "abort"
    assert np.all(after.displacement[t >= 20.5] == 0.0)
    # continuous, with exact derivatives through the abort
    # displacement and velocity continuous across the abort (the 5-point stencil straddles it)
    v = ab.motion(np.array([20.0 + 1e-6])).velocity[0]
    assert _derivative(ab.motion, 20.0 + 1e-6, "displacement") == pytest.approx(v, rel=1e-4)
    _check_derivatives(ab, [19.9, 20.1, 20.4])
    # an abort during the ramp-up starts from the level reached
    early = sw.ramp_down(0.5, 0.5).motion(np.array([0.5, 0.75]))
    assert early.amplitude[1] == pytest.approx(0.5 * early.amplitude[0], rel=1e-9)


def test_stepped_sine():
    freqs = step_frequencies(2.0, 32.0, 1.0)
    assert np.allclose(freqs, [2, 4, 8, 16, 32])
    ss = SteppedSine.create("Rx", freqs, "1deg", settle_s=1.0, dwell_s=2.0, transition_s=0.25, ramp_s=0.5)
    assert ss.duration_s == pytest.approx(0.5 + 5 * 3.0 + 0.5)
    windows = ss.dwell_windows()
    assert [w[0] for w in windows] == list(freqs)
    for f, t0, t1 in windows:
        m = ss.motion(np.linspace(t0, t1 - 1e-9, 50))
        assert np.all(m.frequency_hz == f) and set(m.states) == {"dwell"}
        assert np.abs(m.displacement).max() == pytest.approx(np.deg2rad(1.0), rel=1e-3)
    assert ss.motion(np.array([windows[1][1] - 0.9])).states == ["settle"]
    _check_derivatives(ss, [windows[1][1] - 0.9, windows[1][1] - 0.8, windows[2][1] + 0.5])
    tw = ss.motion(np.array([windows[0][1] + 1.0])).twist(stage_centre_m=[0.0, 0.0, 0.05])
    # rotation θx about a centre 5 cm above B: B moves by −θ × c = +θx·0.05 along y
    assert tw[0, 3] != 0 and tw[0, 1] == pytest.approx(tw[0, 3] * 0.05) and tw[0, 0] == 0


def test_axis_unit_checks():
    with pytest.raises(ExcitationError, match="rotations take deg"):
        SineSweep.create("Rx", 1, 10, "0.5g", rate_oct_per_min=1)
    with pytest.raises(ExcitationError, match="translations take g or mm"):
        SineSweep.create("Tx", 1, 10, "1deg", rate_oct_per_min=1)
    with pytest.raises(ExcitationError, match="axis"):
        SineSweep.create("Qx", 1, 10, "1mm", rate_oct_per_min=1)
    with pytest.raises(ExcitationError, match="rate"):
        SineSweep.create("Tx", 1, 10, "1mm", rate_oct_per_min=0)


def test_random_matches_psd_and_integrates_exactly(paper_spec):
    psd = paper_spec.random_vibration
    fs = 5000.0
    rnd = RandomExcitation.create("Tz", psd, 40.0, 1 / fs, ramp_s=0.0, seed=3)
    assert rnd.rms_g == pytest.approx(psd.rms_g(), rel=1e-3)  # log-log table: 4.92 g
    t = np.arange(int(round(rnd.duration_s * fs))) / fs
    m = rnd.motion(t)
    f, s = welch(m.acceleration / G0, fs=fs, nperseg=8192)
    band = (f > 20) & (f < 1500)
    ratio = s[band] / psd.evaluate_g2_per_hz(f[band])
    assert np.median(ratio) == pytest.approx(1.0, abs=0.03)
    # periodic record: acceleration = (iω)² displacement, velocity = iω displacement, bin by bin
    w = 2j * np.pi * np.fft.rfftfreq(t.size, 1 / fs)
    assert m.jerk is not None
    d, v, a, j = (np.fft.rfft(x) for x in (m.displacement, m.velocity, m.acceleration, m.jerk))
    assert np.abs(a - w**2 * d).max() < 1e-9 * np.abs(a).max()
    assert np.abs(v - w * d).max() < 1e-9 * np.abs(v).max()
    assert np.abs(j - w * a).max() < 1e-9 * np.abs(j).max()
    assert np.all(np.isnan(m.frequency_hz)) and set(m.states) == {"random"}
    with pytest.raises(ExcitationError, match="grid"):
        rnd.motion(np.array([0.5 / fs]))
    with pytest.raises(ExcitationError, match="translations"):
        RandomExcitation.create("Rx", psd, 10.0, 1e-3)


def test_random_ramps_and_abort(paper_spec):
    fs = 4000.0
    rnd = RandomExcitation.create("Tx", paper_spec.random_vibration, 10.0, 1 / fs, ramp_s=1.0, seed=1)
    t = np.arange(int(round(rnd.duration_s * fs))) / fs
    m = rnd.motion(t)
    assert m.displacement[0] == 0.0 and m.states[0] == "ramp-up" and m.states[int(5 * fs)] == "random"
    ab = rnd.ramp_down(5.0, 0.5)
    n = ab.motion(t)
    assert np.array_equal(n.acceleration[t < 5.0], m.acceleration[t < 5.0])
    assert np.all(n.acceleration[t >= 5.5] == 0.0) and ab.duration_s == pytest.approx(5.5)
    assert n.amplitude[int(5.25 * fs)] == pytest.approx(0.5 * rnd.rms_g, rel=1e-6)
