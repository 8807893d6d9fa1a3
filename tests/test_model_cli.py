"""``isobench model`` from the command line, and isolator-file validation."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from ident.errors import InputError
from ident.model.isolator_file import default_isolator_path, load_isolator
from procedures.cli import main

PAPER = default_isolator_path().read_text()


def run(args: list[str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "procedures.cli", *args], capture_output=True, text=True,
                          timeout=120)


def test_model_json_is_one_object_in_ascending_order(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["model", "--formulation", "paper", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["formulation"] == "paper"
    freqs = [m["damped_hz"] for m in out["modes"]]
    assert freqs == sorted(freqs) and len(freqs) == 6
    assert round(freqs[0], 2) == 6.23 and round(out["modes"][0]["undamped_hz"], 2) == 6.29
    assert round(out["modes"][0]["damping_ratio"], 3) == 0.139
    assert set(out["modes"][0]) == {"dof", "damped_hz", "undamped_hz", "damping_ratio"}


def test_model_default_is_rigid_body(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["model", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["formulation"] == "rigid-body"


def test_leg_options_change_the_modes(capsys: pytest.CaptureFixture[str]) -> None:
    results = []
    for extra in ([], ["--broken-leg", "6"], ["--degraded-leg", "3:0.6"], ["--misalign", "2:3"]):
        assert main(["model", "--json", *extra]) == 0
        results.append([m["damped_hz"] for m in json.loads(capsys.readouterr().out)["modes"]])
    for other in results[1:]:
        assert other != results[0]


def test_unstable_case_exits_3_with_json(tmp_path: Path) -> None:
    six = tmp_path / "six.toml"
    six.write_text(PAPER.replace("groups = 4", "groups = 3"))
    proc = run(["model", "--isolator", str(six), "--broken-leg", "2", "--json"])
    assert proc.returncode == 3
    out = json.loads(proc.stdout)
    assert out["error"] == "geometrically unstable" and out["unconstrained"]


@pytest.mark.parametrize("args, needle", [
    (["model", "--broken-leg", "9"], "leg 9"),
    (["model", "--degraded-leg", "3"], "fault 'degraded-leg:3': expected degraded-leg:N:FRACTION"),
    (["model", "--degraded-leg", "3:1.5"], "fault 'degraded-leg:3:1.5': FRACTION must lie strictly between"),
    (["model", "--formulation", "nope"], "formulation"),
    (["model", "--isolator", "/nonexistent/iso.toml"], "/nonexistent/iso.toml"),
])
def test_bad_input_is_one_line_and_exit_2(args: list[str], needle: str) -> None:
    proc = run(args)
    assert proc.returncode == 2
    assert needle in proc.stderr
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("edit, field", [
    (("stiffness_n_per_m = 17000.0", "stiffness_n_per_m = -1.0"), "legs.stiffness_n_per_m"),
    (("mass_kg = 25.0", "mass_kg = \"heavy\""), "mass.mass_kg"),
    (("height_m = 0.1", ""), "geometry.height_m"),
    (("com_m = [0.0, 0.0, 0.1]", "com_m = [0.0, 0.1]"), "mass.com_m"),
    (("layout = \"grouped\"", "layout = \"hexagon\""), "geometry.layout"),
    (("psd_g2_per_hz = [0.03, 0.03, 0.015, 0.015, 0.003]", "psd_g2_per_hz = [0.03, 0.03]"), "random_vibration"),
    (("focal_length_m = 0.8", "focal_length_m = 0.0"), "focal_length_m"),
])
def test_isolator_file_errors_name_the_field(tmp_path: Path, edit: tuple[str, str], field: str) -> None:
    bad = tmp_path / "bad.toml"
    assert edit[0] in PAPER
    bad.write_text(PAPER.replace(edit[0], edit[1], 1))
    with pytest.raises(InputError) as info:
        load_isolator(bad)
    assert field in str(info.value) and str(bad) in str(info.value)
    assert "\n" not in str(info.value)


def test_explicit_points_file(tmp_path: Path) -> None:
    spec = load_isolator()
    lay = spec.isolator.layout
    geo = ("[geometry]\nlayout = \"points\"\nheight_m = 0.1\n"
           f"base_points_m = {[list(map(float, p)) for p in lay.base_points]}\n"
           f"payload_points_m = {[list(map(float, p)) for p in lay.payload_points]}\n")
    text = PAPER.split("[geometry]")[0] + geo + "[legs]" + PAPER.split("[legs]")[1]
    path = tmp_path / "points.toml"
    path.write_text(text)
    assert load_isolator(path).isolator.n_legs == 8


@pytest.mark.slow
def test_environment_commands(tmp_path: Path) -> None:
    proc = run(["model", "optics", "--json"])
    assert proc.returncode == 0, proc.stderr
    bands = json.loads(proc.stdout)["bands"]
    assert [b["name"] for b in bands] == ["visible", "MWIR"]
    assert round(bands[0]["tolerance_urad"], 1) == 360.0
    proc = run(["model", "random", "--json"])
    assert proc.returncode == 0, proc.stderr
    rnd = json.loads(proc.stdout)
    assert round(rnd["input_rms_g"], 2) == 4.92 and rnd["time_domain_check"]["max_relative_difference"] < 0.03
    proc = run(["model", "random", "--json", "--interpolation", "linear", "--no-time-domain"])
    assert round(json.loads(proc.stdout)["input_rms_g"], 1) == 5.2
    proc = run(["model", "wind", "--json", "--plot", str(tmp_path / "wind.png")])
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["dofs"][0]["static"] < 0 and (tmp_path / "wind.png").stat().st_size > 10_000


@pytest.mark.slow
def test_transmissibility_plot_and_csv(tmp_path: Path) -> None:
    png, csv = tmp_path / "h.png", tmp_path / "h.csv"
    proc = run(["model", "transmissibility", "--broken-leg", "6", "--overlay-intact", "--column", "Tx",
                "--plot", str(png), "--csv", str(csv), "--points", "200"])
    assert proc.returncode == 0, proc.stderr
    assert png.read_bytes()[:4] == b"\x89PNG"
    rows = csv.read_text().splitlines()
    assert len(rows) == 1 + 2 * 200 and rows[0].startswith("case,frequency_hz,Tx/Tx_db")
