"""Identification on data isobench did not make: single-axis runs, the real beam, other tools' UFF,
cut-short sweeps, and cross-validation with sdypy-EMA (an independent LSCF implementation)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import pyuff
from scipy import signal

from ident.identification.comparison import model_transmissibility_at_payload_centre
from ident.identification.frf.types import MeasuredFRF
from ident.identification.lvm import read_lvm
from ident.identification.modal.estimate import estimate_modes
from ident.identification.uff import read_uff, write_uff
from ident.model.isolator_file import IsolatorSpec
from procedures.cli import main

ISO = str(Path(__file__).resolve().parent.parent / "procedures" / "isolators" / "paper.toml")
BEAM_PUBLISHED_HZ = (695.0, 1897.6, 3671.2)


def sdypy_modes(frf: MeasuredFRF, approx_hz: list[float], lower: float, upper: float,
                order: int = 60, form: str = "accelerance") -> tuple[np.ndarray, np.ndarray]:
    """Natural frequencies (Hz) and damping ratios sdypy-EMA finds near ``approx_hz``."""
    ema = pytest.importorskip("sdypy.EMA")
    h = frf.matrix[:, :, 0].T  # (n_out, n_freq)
    model = ema.Model(frf=h, freq=frf.frequencies_hz, lower=lower, upper=upper, pol_order_high=order,
                      frf_form=form)
    model.get_poles(show_progress=False)
    model.select_closest_poles(approx_hz)
    return np.asarray(model.nat_freq, float), np.asarray(model.nat_xi, float)


@pytest.fixture(scope="session")
def beam_frf(shared_data: Path) -> MeasuredFRF:
    """Accelerance (g/N) of the free beam from the impact record, H1 over the whole record."""
    rec = read_lvm(shared_data / "ema" / "acceleration.lvm")
    assert rec.units == ("g", "Newtons") and rec.delta_s == pytest.approx(2e-5)
    acc, force = rec.channel(0), rec.channel(1)
    fs = 1.0 / rec.delta_s
    f, pfa = signal.csd(force, acc, fs=fs, window="boxcar", nperseg=acc.size, detrend=False)
    _, pff = signal.welch(force, fs=fs, window="boxcar", nperseg=acc.size, detrend=False)
    sel = (f >= 1) & (f <= 5000)
    return MeasuredFRF(f[sel], (pfa / pff)[sel, None, None], ("accel",), ("force",), kind="frf")


@pytest.mark.slow
def test_beam_defaults_give_the_published_modes(beam_frf: MeasuredFRF) -> None:
    est = estimate_modes(beam_frf)
    assert est.search is not None and est.search.automatic
    found = np.array([m.undamped_hz for m in est.modes])
    zeta = np.array([m.damping_ratio for m in est.modes])
    fn, xi = sdypy_modes(beam_frf, list(BEAM_PUBLISHED_HZ), 1, 5000)
    for pub, f_sd, z_sd in zip(BEAM_PUBLISHED_HZ, fn, xi, strict=True):
        k = int(np.argmin(np.abs(found - pub)))
        assert abs(found[k] / pub - 1) < 0.003
        assert abs(found[k] / f_sd - 1) < 0.001  # sdypy-EMA on the same FRF
        assert abs(zeta[k] / z_sd - 1) < 0.3
    assert {m.dof for m in est.modes} == {"accel"}  # channel names, not DOF labels


def _partial_fractions(f: np.ndarray, poles_hz: list[tuple[float, float]]) -> np.ndarray:
    """Accelerance of modes (f_n Hz, ζ) with unit modal constants, from partial fractions."""
    s = 2j * np.pi * f
    h = np.zeros(f.size, complex)
    for fn, z in poles_hz:
        wn = 2 * np.pi * fn
        lam = -z * wn + 1j * wn * np.sqrt(1 - z * z)
        r = 1.0 / (2j * lam.imag)
        h += s * s * (r / (s - lam) + np.conj(r) / (s - np.conj(lam)))
    return h


@pytest.mark.parametrize("poles", [[(120.0, 0.01), (310.0, 0.02)], [(50.0, 0.05), (200.0, 0.003), (420.0, 0.1)]])
def test_synthetic_siso_known_poles_match_truth_and_sdypy(poles: list[tuple[float, float]]) -> None:
    f = np.arange(1.0, 600.0, 0.5)
    rng = np.random.default_rng(3)
    h = _partial_fractions(f, poles)
    h = h + 1e-4 * np.abs(h).max() * (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size))
    frf = MeasuredFRF(f, h[:, None, None], ("a",), ("F",), kind="frf")
    est = estimate_modes(frf)
    fn_sd, xi_sd = sdypy_modes(frf, [p[0] for p in poles], 1, 599)
    for (fn, z), f_sd, z_sd in zip(poles, fn_sd, xi_sd, strict=True):
        m = min(est.modes, key=lambda m: abs(m.undamped_hz - fn))
        assert abs(m.undamped_hz / fn - 1) < 1e-3 and abs(m.damping_ratio / z - 1) < 0.1
        if abs(f_sd / fn - 1) < 1e-3:  # where sdypy-EMA finds the mode (0.2 % off at 420 Hz, ζ 0.1)
            assert abs(m.undamped_hz / f_sd - 1) < 1e-3 and abs(m.damping_ratio / z_sd - 1) < 0.1


@pytest.fixture(scope="session")
def tx_sweep(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("foreign") / "tx.mcap"
    assert main(["bench", "sweep", "--axis", "Tx", "--from", "1", "--to", "100", "--rate", "8",
                 "--amplitude", "0.1g", "--sim", "-o", str(path)]) == 0
    return path


@pytest.mark.slow
def test_single_axis_tx_run_defaults(tx_sweep: Path, capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert main(["ident", "modal", str(tx_sweep), "--json"]) == 0
    modes = json.loads(capsys.readouterr().out)["modes"]
    tx = next(m for m in modes if m["dof"] == "Tx")
    # The simulated bench's rigid-body model: Tx f_d 6.614 Hz, ζ 0.148.
    assert abs(tx["damped_hz"] / 6.614 - 1) < 0.005
    assert main(["ident", "frf", str(tx_sweep), "-o", str(tmp_path / "tx.uff")]) == 0
    frf = read_uff(tmp_path / "tx.uff").band(2, 30)
    fn_sd, xi_sd = sdypy_modes(frf, [6.7], 2, 30, order=30, form="receptance")
    est = estimate_modes(frf)
    m = est.by_dof("Tx")
    assert abs(m.undamped_hz / 6.688 - 1) < 0.005
    if fn_sd[0] > 0:  # where sdypy-EMA finds the mode
        assert abs(m.undamped_hz / fn_sd[0] - 1) < 1e-3 and abs(m.damping_ratio / xi_sd[0] - 1) < 0.1


def test_cut_short_sweep_gives_frf_over_the_swept_band(tx_sweep: Path, tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    cut = tmp_path / "killed.mcap"
    raw = tx_sweep.read_bytes()
    cut.write_bytes(raw[: len(raw) // 2])  # the file as a killed run leaves it (no footer)
    capsys.readouterr()
    assert main(["ident", "frf", str(cut), "-o", str(tmp_path / "cut.uff")]) == 0
    err = capsys.readouterr().err
    assert "cut short" in err and "commanded 1–100 Hz" in err
    frf = read_uff(tmp_path / "cut.uff")
    assert frf.frequencies_hz.max() < 50  # only what was swept, never the unexcited rest
    assert main(["ident", "frf", str(tx_sweep), "-o", str(tmp_path / "full.uff")]) == 0
    assert "cut short" not in capsys.readouterr().err


def _pyuff_type4(path: Path, f: np.ndarray, h: np.ndarray, ordinate: int, denominator: int) -> None:
    sets = []
    for o in range(6):
        for i in range(6):
            sets.append(pyuff.prepare_58(
                binary=1, func_type=4, rsp_node=1, rsp_dir=o + 1, ref_node=2, ref_dir=i + 1,
                data=h[:, o, i], x=f, id1="other tool", rsp_ent_name="payload", ref_ent_name="base",
                abscissa_spacing=1, abscissa_spec_data_type=18, ordinate_spec_data_type=ordinate,
                orddenom_spec_data_type=denominator))
    pyuff.UFF(str(path)).write_sets(sets, mode="add")


@pytest.mark.parametrize("ordinate,denominator", [(12, 12), (0, 0)])
def test_update_on_pyuff_type4_matches_type5(paper_spec: IsolatorSpec, tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str], ordinate: int,
                                             denominator: int) -> None:
    f = np.linspace(0.5, 60.0, 400)
    h = model_transmissibility_at_payload_centre(paper_spec.isolator.with_degraded_leg(3, 0.7), "rigid-body", f)
    rng = np.random.default_rng(5)
    h = h * (1 + 0.01 * (rng.standard_normal(h.shape) + 1j * rng.standard_normal(h.shape)) / np.sqrt(2))
    _pyuff_type4(tmp_path / "t4.uff", f, h, ordinate, denominator)
    write_uff(tmp_path / "t5.uff", MeasuredFRF(f, h))
    ratios = {}
    for name in ("t4", "t5"):
        assert main(["ident", "update", str(tmp_path / f"{name}.uff"), "--isolator", ISO, "--json"]) == 0
        legs = json.loads(capsys.readouterr().out)["legs"]
        assert [leg["state"] for leg in legs] == ["nominal"] * 2 + ["degraded"] + ["nominal"] * 5
        ratios[name] = legs[2]["stiffness_ratio"]
    assert ratios["t4"] == pytest.approx(0.7, rel=0.03)
    # Same answer; the only difference is the evenly spaced abscissa (pyuff recomputes it from the
    # start and increment) against the explicit one isobench writes.
    assert ratios["t4"] == pytest.approx(ratios["t5"], rel=1e-4)


def test_type4_accelerance_is_not_a_transmissibility(tmp_path: Path) -> None:
    f = np.linspace(1, 50, 100)
    _pyuff_type4(tmp_path / "acc.uff", f, np.ones((f.size, 6, 6), complex), 12, 13)
    assert read_uff(tmp_path / "acc.uff").kind == "frf"


def test_no_mode_found_says_why(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    f = np.linspace(1, 50, 100)
    rng = np.random.default_rng(1)
    h = (1e-3 * (rng.standard_normal((f.size, 6, 6)) + 1j * rng.standard_normal((f.size, 6, 6)))).astype(np.complex128)
    write_uff(tmp_path / "noise.uff", MeasuredFRF(f, h))
    assert main(["ident", "modal", str(tmp_path / "noise.uff")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "1–50 Hz" in err and "order" in err and "SNR" in err and "try" in err


# The simulated bench's rigid-body model: damped frequency (Hz) and damping ratio of each DOF's mode.
MODEL_MODES = {"Tx": (6.614, 0.148), "Ty": (6.614, 0.148), "Tz": (6.869, 0.154), "Rx": (13.288, 0.310),
               "Ry": (14.369, 0.339), "Rz": (20.067, 0.853)}


@pytest.mark.slow
@pytest.mark.parametrize("axis", list(MODEL_MODES))
def test_each_single_axis_run_gives_its_own_mode(axis: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / f"{axis}.mcap"
    rot = axis.startswith("R")
    assert main(["bench", "sweep", "--axis", axis, "--from", "1", "--to", "30" if rot else "100", "--rate", "8",
                 "--amplitude", "0.2deg" if rot else "0.1g", "--sim", "-o", str(path)]) == 0
    capsys.readouterr()
    assert main(["ident", "modal", str(path), "--json"]) == 0
    modes = json.loads(capsys.readouterr().out)["modes"]
    own = next(m for m in modes if m["dof"] == axis)
    fd, zeta = MODEL_MODES[axis]
    fn = fd / np.sqrt(1 - zeta**2)
    if axis == "Rz":
        # ζ ≈ 0.85 and f_n ≈ 38 Hz above the 30 Hz sweep, which the stage cannot extend
        # (test_rotary_stage_cannot_sweep_rz_past_its_range; docs/identification.md): f_n within 5 %.
        assert abs(own["damped_hz"] / np.sqrt(1 - own["damping_ratio"] ** 2) / fn - 1) < 0.05
    else:
        assert abs(own["damped_hz"] / fd - 1) < 0.005 and abs(own["damping_ratio"] / zeta - 1) < 0.05


@pytest.mark.slow
def test_rotary_stage_cannot_sweep_rz_past_its_range(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Why the Rz run stops at 30 Hz (its mode: f_n ≈ 38 Hz, ζ ≈ 0.85): the bench file's stage limit
    (the safety supervisor refuses the command) and, with that limit raised, the stage controller's own
    0.01–50 Hz range (it answers OUT_OF_RANGE)."""
    sweep = ["bench", "sweep", "--axis", "Rz", "--from", "1", "--to", "60", "--rate", "8", "--amplitude", "0.1deg",
             "--sim", "--quiet", "-o", str(tmp_path / "rz.mcap")]
    capsys.readouterr()
    assert main(sweep) == 2
    assert "FreqEnd 60 Hz outside 0.1-30 Hz" in capsys.readouterr().err
    root = Path(__file__).resolve().parent.parent / "procedures"
    text = (root / "benches" / "sim.toml").read_text()
    assert "frequency_max_hz = 30.0" in text
    text = text.replace("frequency_max_hz = 30.0", "frequency_max_hz = 80.0").replace(
        '"../isolators/paper.toml"', json.dumps(str(root / "isolators" / "paper.toml")))
    (tmp_path / "bench80.toml").write_text(text)
    assert main(sweep + ["--bench", str(tmp_path / "bench80.toml")]) == 2
    assert "rejected: OUT_OF_RANGE (detail 60)" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["binary8byte.uff", "time-history-not-all-columns-filled.uff"])
def test_vendor_time_history_uff_needs_a_reference(name: str, capsys: pytest.CaptureFixture[str]) -> None:
    """Without --reference a time-history file fails in one line that says a reference channel is needed
    (with one: tests/test_ident_uff_channels.py)."""
    path = Path(__file__).resolve().parent / "data" / name
    assert main(["ident", "modal", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "record 1 is function type 1 (time response)" in err
    assert "needs a reference channel (--reference NODE:DIR" in err
