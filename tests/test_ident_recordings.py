"""End to end on recordings of the simulated bench (MCAP): six axes, sensor noise, quantisation, clock
errors and 1 % frame loss on; identified modes against the simulated plant, per-leg updating, CLI."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bench.recording.analysis import RunInputs, frf_from_recordings, run_inputs
from ident.identification.modal.estimate import estimate_modes
from ident.identification.uff import read_uff
from ident.identification.updating import update_legs
from ident.model.formulation import system_matrices
from ident.model.isolator_file import IsolatorSpec
from ident.model.modes import ModalResult, modal_analysis
from procedures.cli import main

pytestmark = pytest.mark.slow

AXES = ("Tx", "Ty", "Tz", "Rx", "Ry", "Rz")


def _record(directory: Path, faults: list[str]) -> list[Path]:
    """Six swept-sine runs (2–30 Hz, 4 oct/min) of the simulated bench, two at a time."""
    directory.mkdir(parents=True, exist_ok=True)
    paths = [directory / f"{a}.mcap" for a in AXES]
    for pair in (AXES[0:2], AXES[2:4], AXES[4:6]):
        procs = []
        for a in pair:
            amp = "0.3g" if a.startswith("T") else "0.5deg"
            cmd = [sys.executable, "-m", "procedures.cli", "bench", "sweep", "--axis", a, "--from", "2", "--to", "30",
                   "--rate", "4", "--amplitude", amp, "--sim", "--quiet", "--seed", str(AXES.index(a) + 1),
                   "--fault", "drop-frames:0.01", "-o", str(directory / f"{a}.mcap")]
            for f in faults:
                cmd += ["--fault", f]
            procs.append(subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE))
        for p in procs:
            _, err = p.communicate(timeout=600)
            assert p.returncode == 0, err.decode()
    return paths


@pytest.fixture(scope="module")
def intact_runs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    return _record(tmp_path_factory.mktemp("intact"), [])


@pytest.fixture(scope="module")
def leg3_runs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    return _record(tmp_path_factory.mktemp("leg3"), ["degraded-leg:3:0.6"])


def _truth(path: Path) -> tuple[RunInputs, ModalResult]:
    run = run_inputs(path)
    assert run.spec is not None
    sim = run.truth
    iso = run.spec.isolator.with_leg_properties(np.array(sim["leg_stiffness"]), np.array(sim["leg_damping"]))
    return run, modal_analysis(system_matrices(iso, str(sim["formulation"])))


def test_recordings_have_the_imperfections_on(intact_runs: list[Path]) -> None:
    run = run_inputs(intact_runs[0])
    assert sum(s.lost for s in run.samples) > 0  # frame loss
    acc = run.samples[0].accel
    assert acc is not None
    lsb = np.diff(np.unique(acc[:2000, 2]))
    assert lsb.min() > 1e-4  # quantised
    assert run.kind == "sweep" and run.axis == "Tx" and run.drive is not None


def test_six_axes_modes_match_the_simulated_plant(intact_runs: list[Path], paper_spec: IsolatorSpec) -> None:
    frf, runs = frf_from_recordings(intact_runs, sweep_method="fft")
    assert frf.inputs == AXES and frf.outputs == AXES
    _, truth = _truth(intact_runs[0])
    est = estimate_modes(frf, label_weights=np.diag(paper_spec.isolator.mass.mass_matrix(np.zeros(3))))
    assert sorted(m.dof for m in est.modes) == sorted(AXES)
    for m in est.modes:
        t = truth.by_dof(m.dof)
        assert abs(m.damping_ratio / t.damping_ratio - 1) < 0.10, (m.dof, m.damping_ratio, t.damping_ratio)
        assert abs(m.undamped_hz / t.undamped_hz - 1) < 5e-3, (m.dof, m.undamped_hz, t.undamped_hz)
        # the criterion for every mode, Rz included (ζ = 0.85, f_n = 38 Hz beyond the stage's
        # 30 Hz, where f_d = f_n √(1 − ζ²) amplifies the damping error by ζ²/(1 − ζ²) ≈ 2.6)
        assert abs(m.damped_hz / t.damped_hz - 1) < 5e-3, (m.dof, m.damped_hz, t.damped_hz)
    # The simulated plant is the rigid-body model: the comparison says so.
    from ident.identification.comparison import compare_formulations

    cmp = compare_formulations(est, paper_spec.isolator, frf)
    assert cmp.better == "rigid-body" and cmp.metric == "frf_chi2" and cmp.factor > 100
    assert cmp.results["rigid-body"].freq_rms < 5e-3 < 0.03 < cmp.results["paper"].freq_rms


def test_tracking_filter_on_recordings(intact_runs: list[Path]) -> None:
    """Tracking demodulation at the drive frequency from the controller status (sweep-rate lag included)."""
    frf, _ = frf_from_recordings(intact_runs, sweep_method="tracking")
    _, truth = _truth(intact_runs[0])
    est = estimate_modes(frf)
    for dof in ("Tx", "Ty", "Tz", "Rx", "Ry"):
        m, t = est.by_dof(dof), truth.by_dof(dof)
        assert abs(m.damped_hz / t.damped_hz - 1) < 5e-3, dof
        assert abs(m.damping_ratio / t.damping_ratio - 1) < 0.10, dof


def test_leg_at_60_percent_found_on_recordings(leg3_runs: list[Path], paper_spec: IsolatorSpec) -> None:
    frf, runs = frf_from_recordings(leg3_runs, sweep_method="fft")
    assert np.asarray(runs[0].truth["leg_stiffness"])[2] == pytest.approx(0.6 * 17000.0)
    res = update_legs(frf, paper_spec.isolator)
    assert [v.leg for v in res.legs if v.state != "nominal"] == [3]
    assert abs(res.legs[2].stiffness_ratio / 0.6 - 1) < 0.03
    for v in res.legs:
        if v.leg != 3:
            assert abs(v.stiffness_ratio - 1) < 0.03


def test_cli_on_recordings(leg3_runs: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    files = [str(p) for p in leg3_runs]
    iso = str(Path(__file__).resolve().parent.parent / "procedures" / "isolators" / "paper.toml")
    assert main(["ident", "update", *files, "--isolator", iso, "--json", "--quiet"]) == 0
    legs = json.loads(capsys.readouterr().out)["legs"]
    assert [leg["state"] for leg in legs] == ["nominal", "nominal", "degraded"] + ["nominal"] * 5
    assert legs[2]["stiffness_ratio"] == pytest.approx(0.6, rel=0.03)
    assert main(["ident", "modal", *files, "--json", "--quiet", "--plot", str(tmp_path / "plots")]) == 0
    modes = json.loads(capsys.readouterr().out)["modes"]
    assert len(modes) == 6 and all(len(m["shape"]) == 6 for m in modes)
    assert [m["damped_hz"] for m in modes] == sorted(m["damped_hz"] for m in modes)
    assert (tmp_path / "plots" / "stabilization.png").stat().st_size > 10_000
    uff = tmp_path / "frf.uff"
    assert main(["ident", "frf", *files, "-o", str(uff), "--quiet"]) == 0
    back = read_uff(uff)
    assert back.matrix.shape[1:] == (6, 6)
    assert main(["ident", "compare", str(uff), "--isolator", iso]) == 0
    out = capsys.readouterr().out
    assert "rigid-body formulation" in out and "paper formulation" in out and "better: " in out
