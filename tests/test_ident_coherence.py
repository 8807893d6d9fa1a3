"""Coherence of random-excitation FRFs (issue 10): the Welch spectra against scipy.signal, the mask below a
coherence threshold, masked lines feeding neither modal estimation nor updating, and the FRF data-quality
verdict (issue 12).  Test signals come from scipy.signal.lfilter of known filters plus noise, or from the
model's transmissibility, never from the estimators."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy import signal
from test_contracts import documented_keys, json_keys

from ident.dof import DOF_NAMES
from ident.errors import InputError
from ident.identification.comparison import model_transmissibility_at_payload_centre
from ident.identification.frf.quality import MIN_KEPT_FRACTION, assess_frf
from ident.identification.frf.types import MeasuredFRF
from ident.identification.frf.welch import DEFAULT_COHERENCE_THRESHOLD, CrossSpectra, check_coherence_threshold
from ident.identification.modal.estimate import estimate_modes
from ident.identification.uff import read_uff, write_uff
from ident.identification.updating import update_legs
from ident.kinematics import PlatformKinematics, Sensor
from ident.model.isolator_file import IsolatorSpec
from procedures.cli import main
from procedures.cli_ident import DEFAULT_MIN_COHERENCE

FS = 500.0
NPERSEG = 512
TZ = DOF_NAMES.index("Tz")


def _siso_signals(n: int = 60_000, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """(base, payload) channel blocks (n, 6) of one accel+gyro sensor each: base z white noise, payload
    z = a 2nd-order resonant filter of it (scipy.signal.lfilter) plus white measurement noise; the other
    channels independent noise."""
    rng = np.random.default_rng(seed)
    x = rng.standard_normal(n)
    b, a = signal.iirpeak(40.0, 4.0, fs=FS)
    y = signal.lfilter(b + 0.05 * a, a, x) + 0.1 * rng.standard_normal(n)
    base = 0.01 * rng.standard_normal((n, 6))
    pay = 0.01 * rng.standard_normal((n, 6))
    base[:, 2], pay[:, 2] = x, y
    return base, pay


def _one_sensor(platform: str) -> PlatformKinematics:
    # one accel+gyro node at the platform centre, axes along the platform's: its z reading is the Tz twist
    # (the tilt term g0 e_z × θ has no z component, and moving the base twist up by h adds α × h e_z ⊥ e_z)
    return PlatformKinematics([Sensor(f"{platform}_1", platform, np.zeros(3), accel=True, gyro=True)])  # type: ignore[arg-type]


def _welch(base: np.ndarray, pay: np.ndarray, *, overlap: float, window: str, double: bool = True) -> CrossSpectra:
    acc = CrossSpectra(_one_sensor("base"), _one_sensor("payload"), FS, NPERSEG, overlap=overlap, window=window,
                       band_hz=(1.0, 200.0), height=0.1, inputs=("Tz",), gyro_tilt=False, double=double)
    acc.add(base, pay)
    return acc


@pytest.mark.parametrize(("overlap", "window"), [(0.5, "hann"), (0.75, "hamming"), (0.0, "boxcar")])
def test_welch_cross_spectra_equal_scipy_csd(overlap: float, window: str) -> None:
    base, pay = _siso_signals()
    acc = _welch(base, pay, overlap=overlap, window=window)
    res = acc.result()
    noverlap = NPERSEG - acc.step
    f, pxy = signal.csd(base[:, 2], pay[:, 2], fs=FS, window=window, nperseg=NPERSEG, noverlap=noverlap,
                        detrend=False, scaling="density")
    _, pxx = signal.welch(base[:, 2], fs=FS, window=window, nperseg=NPERSEG, noverlap=noverlap, detrend=False)
    _, pyy = signal.welch(pay[:, 2], fs=FS, window=window, nperseg=NPERSEG, noverlap=noverlap, detrend=False)
    sel = np.searchsorted(f, res.frequencies_hz)
    assert np.allclose(f[sel], res.frequencies_hz, rtol=0, atol=1e-12)
    scale = 2.0 / (FS * float(np.sum(acc.window**2)) * acc.n_averages)  # scipy's one-sided density scaling
    assert acc.n_averages == (base.shape[0] - noverlap) // acc.step
    np.testing.assert_allclose(acc.syx[:, TZ, 0] * scale, pxy[sel], rtol=1e-12, atol=1e-12 * np.abs(pxy).max())
    np.testing.assert_allclose(res.input_psd[:, 0], pxx[sel], rtol=1e-12)
    np.testing.assert_allclose(np.real(acc.syy[:, TZ, TZ]) * scale, pyy[sel], rtol=1e-12)
    _, coh = signal.coherence(base[:, 2], pay[:, 2], fs=FS, window=window, nperseg=NPERSEG, noverlap=noverlap,
                              detrend=False)
    np.testing.assert_allclose(res.coherence[:, TZ, 0], coh[sel], rtol=1e-10, atol=1e-12)
    # and H1 = Pxy/Pxx, the filter's response where the coherence is high
    np.testing.assert_allclose(res.h1[:, TZ, 0], pxy[sel] / pxx[sel], rtol=1e-10)


def test_single_precision_default_stays_close_to_scipy() -> None:
    base, pay = _siso_signals()
    res = _welch(base, pay, overlap=0.5, window="hann", double=False).result()
    _, coh = signal.coherence(base[:, 2], pay[:, 2], fs=FS, nperseg=NPERSEG, detrend=False)
    sel = np.searchsorted(np.fft.rfftfreq(NPERSEG, 1 / FS), res.frequencies_hz)
    np.testing.assert_allclose(res.coherence[:, TZ, 0], coh[sel], atol=1e-4)


def test_lines_below_the_coherence_threshold_are_masked() -> None:
    base, pay = _siso_signals()
    res = _welch(base, pay, overlap=0.5, window="hann").result()
    _, coh = signal.coherence(base[:, 2], pay[:, 2], fs=FS, nperseg=NPERSEG, detrend=False)
    sel = np.searchsorted(np.fft.rfftfreq(NPERSEG, 1 / FS), res.frequencies_hz)
    for thr in (DEFAULT_COHERENCE_THRESHOLD, 0.5, 0.95):
        frf = res.estimate("H1", coherence_threshold=thr)
        assert frf.coherence_threshold == thr
        np.testing.assert_array_equal(frf.mask[:, TZ, 0], coh[sel] >= thr)
        assert 0 < np.count_nonzero(frf.mask[:, TZ, 0]) < frf.frequencies_hz.size  # the test can fail both ways
    for bad in (0.0, 1.0, -0.2, 1.5, float("nan")):
        with pytest.raises(InputError, match="coherence"):
            res.estimate("H1", coherence_threshold=bad)
    assert check_coherence_threshold(0.3) == 0.3
    assert DEFAULT_MIN_COHERENCE == DEFAULT_COHERENCE_THRESHOLD


# --------------------------------------------------------------------------- masked lines feed nothing
def _spoiled(frf: MeasuredFRF, keep: np.ndarray, seed: int = 5) -> MeasuredFRF:
    """``frf`` with garbage on the lines not in ``keep`` and those lines masked (coherence 0 there)."""
    rng = np.random.default_rng(seed)
    h = frf.matrix.copy()
    h[~keep] = 50 * (rng.standard_normal(h[~keep].shape) + 1j * rng.standard_normal(h[~keep].shape))
    coh = np.where(keep[:, None, None], 0.99, 0.05) * np.ones(h.shape)
    return MeasuredFRF(frf.frequencies_hz, h, frf.outputs, frf.inputs, coh, method="H1",
                       valid=coh >= 0.8, coherence_threshold=0.8)


def test_masked_lines_feed_neither_modal_estimation_nor_updating(paper_spec: IsolatorSpec) -> None:
    f = np.linspace(1.0, 40.0, 300)
    h = model_transmissibility_at_payload_centre(paper_spec.isolator, "rigid-body", f)
    keep = (f < 8.0) | (f > 9.5)  # a band between the modes, where a masked line must change nothing
    clean = MeasuredFRF(f[keep], h[keep])
    spoiled = _spoiled(MeasuredFRF(f, h), keep)
    w = np.diag(paper_spec.isolator.mass.mass_matrix(np.zeros(3)))
    a = {m.dof: m.damped_hz for m in estimate_modes(clean, label_weights=w, max_order=12).modes}
    b = {m.dof: m.damped_hz for m in estimate_modes(spoiled, label_weights=w, max_order=12).modes}
    assert sorted(a) == sorted(b) == sorted(DOF_NAMES)
    for d in DOF_NAMES:
        assert b[d] == pytest.approx(a[d], rel=1e-9)
    weak = paper_spec.isolator.with_leg_properties(paper_spec.isolator.stiffness * np.r_[1, 1, 0.7, 1, 1, 1, 1, 1],
                                                   paper_spec.isolator.damping)
    hw = model_transmissibility_at_payload_centre(weak, "rigid-body", f)
    up_clean = update_legs(MeasuredFRF(f[keep], hw[keep]), paper_spec.isolator)
    up_spoiled = update_legs(_spoiled(MeasuredFRF(f, hw), keep), paper_spec.isolator)
    ra = [leg.stiffness_ratio for leg in up_clean.legs]
    rb = [leg.stiffness_ratio for leg in up_spoiled.legs]
    np.testing.assert_allclose(rb, ra, rtol=1e-6)
    assert rb[2] == pytest.approx(0.7, abs=0.01)
    # without the mask the garbage would move them: the test can fail
    unmasked = MeasuredFRF(f, _spoiled(MeasuredFRF(f, hw), keep).matrix)
    assert abs(update_legs(unmasked, paper_spec.isolator).legs[2].stiffness_ratio - 0.7) > 0.01


def test_a_masked_element_of_a_simo_frf_has_no_weight(paper_spec: IsolatorSpec) -> None:
    """One single-axis column (6×1): the cross-axis outputs masked on half the lines; the modes are those of
    the FRF whose masked elements are garbage, as of the one where they are exact."""
    f = np.linspace(2.0, 30.0, 400)
    col = model_transmissibility_at_payload_centre(paper_spec.isolator, "rigid-body", f)[:, :, [TZ]]
    rng = np.random.default_rng(2)
    valid = np.ones(col.shape, bool)
    valid[::2, [0, 1, 3, 4, 5], 0] = False
    garbage = col.copy()
    garbage[~valid] = 10 * rng.standard_normal(np.count_nonzero(~valid))
    exact = MeasuredFRF(f, col, DOF_NAMES, ("Tz",), valid=valid)
    spoiled = MeasuredFRF(f, garbage, DOF_NAMES, ("Tz",), valid=valid)
    fa = sorted(m.damped_hz for m in estimate_modes(exact).modes)
    fb = sorted(m.damped_hz for m in estimate_modes(spoiled).modes)
    assert len(fa) == len(fb) >= 1
    np.testing.assert_allclose(fb, fa, rtol=1e-6)


def test_uff_keeps_coherence_and_the_mask(tmp_path: Path) -> None:
    base, pay = _siso_signals()
    frf = _welch(base, pay, overlap=0.5, window="hann").result().estimate("H1", coherence_threshold=0.7)
    write_uff(tmp_path / "h.uff", frf)
    back = read_uff(tmp_path / "h.uff")
    assert back.coherence is not None and back.coherence_threshold == 0.7
    assert frf.coherence is not None
    np.testing.assert_allclose(back.coherence, frf.coherence, rtol=1e-12)
    np.testing.assert_array_equal(back.mask, frf.mask)


# --------------------------------------------------------------------------- data-quality verdict
def test_frf_verdict_thresholds() -> None:
    f = np.linspace(1.0, 10.0, 100)
    h = np.ones((100, 6, 1), complex)
    valid = np.zeros(h.shape, bool)
    valid[: int(MIN_KEPT_FRACTION * 100) - 1, 2, 0] = True
    low = assess_frf(MeasuredFRF(f, h, DOF_NAMES, ("Tz",), valid=valid, coherence_threshold=0.8))
    assert low.verdict == "insufficient" and "coherence γ² ≥ 0.8" in low.why()
    valid[: int(MIN_KEPT_FRACTION * 100) + 1, 2, 0] = True
    ok = assess_frf(MeasuredFRF(f, h, DOF_NAMES, ("Tz",), valid=valid, coherence_threshold=0.8))
    assert ok.verdict == "degraded" and ok.sufficient
    short = assess_frf(MeasuredFRF(f, h, DOF_NAMES, ("Tz",)), excited_band_hz=(1.0, 1.5),
                       commanded_band_hz=(1.0, 10.0), excited_fraction=0.17)
    assert short.verdict == "insufficient" and "commanded band excited" in short.why()
    assert assess_frf(MeasuredFRF(f, h, DOF_NAMES, ("Tz",))).verdict == "good"


@pytest.fixture(scope="module")
def random_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A simulated single-axis random run (Tz, the isolator file's PSD, 10–80 Hz breakpoints, 30 s)."""
    path = tmp_path_factory.mktemp("random") / "rand.mcap"
    assert main(["bench", "sweep", "--axis", "Tz", "--from", "5", "--to", "100", "--random", "30", "--amplitude",
                 "0.1g", "--sim", "--quiet", "-o", str(path)]) == 0
    return path


@pytest.mark.slow
def test_ident_frf_json_reports_coherence_and_verdict(random_run: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import json

    capsys.readouterr()
    assert main(["ident", "frf", str(random_run), "--quiet", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert json_keys(out) == documented_keys("### `isobench ident frf --json`")  # docs/contracts.md
    coh = np.array(out["coherence"], float)
    valid = np.array(out["valid"], bool)
    f = np.array(out["frequencies_hz"])
    assert out["coherence_threshold"] == DEFAULT_COHERENCE_THRESHOLD
    np.testing.assert_array_equal(valid, coh >= DEFAULT_COHERENCE_THRESHOLD)
    tz = valid[:, TZ, 0]
    # the isolator file's PSD drives 10–80 Hz: coherent there, masked outside
    assert tz[(f > 12) & (f < 75)].mean() > 0.95 and not tz[(f < 8) | (f > 85)].any()
    q = out["data_quality"]
    run_q = q["runs"][0]["frf"]
    assert q["verdict"] == "degraded" and run_q["coherence_threshold"] == DEFAULT_COHERENCE_THRESHOLD
    lo, hi = run_q["excited_band_hz"]
    assert lo == pytest.approx(10, abs=1.0) and hi == pytest.approx(80, abs=1.5)
    assert run_q["kept_fraction"] == pytest.approx(float(np.all(np.any(valid, axis=1), axis=1).mean()))


@pytest.mark.slow
def test_too_little_coherence_is_unknown_exit_3(random_run: Path, tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    capsys.readouterr()
    code = main(["ident", "frf", str(random_run), "--quiet", "--min-coherence", "0.9999999", "--csv",
                 str(tmp_path / "h.csv")])
    err = capsys.readouterr().err
    assert code == 3 and "unknown: insufficient data" in err and "coherence" in err, err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "h.csv").exists()
    for bad in ("0", "1", "1.2", "x", "nan"):
        with pytest.raises(SystemExit) as stop:  # argparse's own exit, code 2
            main(["ident", "frf", str(random_run), "--quiet", "--min-coherence", bad, "--json"])
        assert stop.value.code == 2
        err = capsys.readouterr().err
        assert "--min-coherence" in err and len(err.strip().splitlines()) == 1
