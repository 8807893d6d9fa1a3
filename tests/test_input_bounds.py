"""Damaged or absurd description files end in one line naming the file and the field (issue 12).

Each case once reached linear algebra (``mass_kg = 1e308``: a LinAlgError in the modes; ``groups = 100000``:
a 298 GiB allocation) or was silently accepted (a typo of a key).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from ident.errors import InputError
from ident.model.isolator_file import default_isolator_path, load_isolator
from procedures.cli import main
from procedures.procedure_file import load_procedure

PAPER = default_isolator_path().read_text()
PROCEDURE = Path(__file__).resolve().parents[1] / "procedures" / "paper_acceptance.toml"


def _write(tmp_path: Path, old: str, new: str) -> Path:
    assert old in PAPER
    path = tmp_path / "iso.toml"
    path.write_text(PAPER.replace(old, new, 1))
    return path


@pytest.mark.parametrize("old, new, field", [
    ("mass_kg = 25.0", "mass_kg = 1e308", "mass.mass_kg"),
    ("mass_kg = 25.0", "mass_kg = 1e-300", "mass.mass_kg"),
    ("groups = 4", "groups = 100000", "geometry.groups"),
    ("stiffness_n_per_m = 17000.0", "stiffness_n_per_m = 1e300", "legs.stiffness_n_per_m"),
    ("stiffness_n_per_m = 17000.0", "stiffness_n_per_m = 1e-300", "legs.stiffness_n_per_m"),
    ("damping_n_s_per_m = 120.0", "damping_n_s_per_m = 1e300", "legs.damping_n_s_per_m"),
    ("height_m = 0.1", "height_m = 1e200", "geometry.height_m"),
    ("base_angle_deg = 20.0", "base_angle_deg = 1e30", "geometry.base_angle_deg"),
    ("com_m = [0.0, 0.0, 0.1]", "com_m = [0.0, 0.0, 1e200]", "mass.com_m"),
    ("xx = 0.5441", "xx = 1e200", "mass.inertia_kg_m2.xx"),
])
def test_out_of_range_numbers_are_refused(tmp_path: Path, old: str, new: str, field: str) -> None:
    path = _write(tmp_path, old, new)
    with pytest.raises(InputError) as info:
        load_isolator(path)
    message = str(info.value)
    assert field in message and str(path) in message and "\n" not in message


@pytest.mark.parametrize("old, new, field, suggestion", [
    ("mass_kg = 25.0", "mass_kgg = 25.0", "mass.mass_kgg", "mass_kg"),
    ("groups = 4", "groups = 4\ngroup = 4", "geometry.group", "groups"),
    ("damping_n_s_per_m = 120.0", "damping_n_s_per_m = 120.0\ndamping = 1.0", "legs.damping", None),
    ("name = \"paper\"", "name = \"paper\"\nnmae = \"x\"", "nmae", "name"),
    ("template_px = 64", "templat_px = 64", "optics.tracking.templat_px", "template_px"),
    ("peak_factor = 3.0", "peak_factr = 3.0", "random_vibration.peak_factr", "peak_factor"),
])
def test_unknown_keys_are_refused_with_the_nearest_valid_key(tmp_path: Path, old: str, new: str, field: str,
                                                             suggestion: str | None) -> None:
    path = _write(tmp_path, old, new)
    with pytest.raises(InputError) as info:
        load_isolator(path)
    message = str(info.value)
    assert field in message and "unknown field" in message
    if suggestion is not None:
        assert f"did you mean {suggestion!r}" in message


def test_the_shipped_isolator_still_loads() -> None:
    assert load_isolator().isolator.n_legs == 8


def test_a_typo_in_any_acceptance_variant_is_refused(tmp_path: Path) -> None:
    text = PROCEDURE.read_text()
    path = tmp_path / "proc.toml"
    path.write_text(text.replace("[acceptance]", "[acceptance.variants.other]\nmac_mn = 0.9\n\n[acceptance]", 1)
                    .replace('isolator = "isolators/paper.toml"',
                             f'isolator = "{default_isolator_path()}"'))
    assert "[acceptance]" in text
    with pytest.raises(InputError) as info:
        load_procedure(path)
    assert "acceptance.variants.other.mac_mn" in str(info.value) and "did you mean 'mac_min'" in str(info.value)


def test_cli_gives_exit_2_and_one_line_for_an_absurd_mass(tmp_path: Path) -> None:
    path = _write(tmp_path, "mass_kg = 25.0", "mass_kg = 1e308")
    proc = subprocess.run([sys.executable, "-m", "procedures.cli", "model", "--isolator", str(path)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert "mass.mass_kg" in proc.stderr


def test_a_flight_log_over_the_size_limit_is_refused_before_reading(tmp_path: Path,
                                                                    capsys: pytest.CaptureFixture[str]) -> None:
    """A sparse file one byte over the limit: refused from its size, in one line, exit 2 (nothing read)."""
    from drivers.onboard.read import MAX_LOG_BYTES

    big = tmp_path / "huge.tlog"
    with open(big, "wb") as fh:
        fh.truncate(MAX_LOG_BYTES + 1)
    assert main(["health", "replay", str(big)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "huge.tlog" in err and "split the log" in err


def test_a_recording_over_the_size_limit_is_refused_before_reading(tmp_path: Path,
                                                                   capsys: pytest.CaptureFixture[str]) -> None:
    from bench.recording.reader import MAX_RECORDING_BYTES

    big = tmp_path / "huge.mcap"
    with open(big, "wb") as fh:
        fh.write(b"\x89MCAP0\r\n")  # the MCAP magic, then a sparse hole: refused from its size, not its content
        fh.truncate(MAX_RECORDING_BYTES + 1)
    assert main(["ident", "frf", str(big), "--json"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "huge.mcap" in err and "GiB" in err
