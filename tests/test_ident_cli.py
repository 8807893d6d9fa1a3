"""``isobench ident`` on UFF files: modal, update, compare, errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from ident.identification.comparison import model_transmissibility_at_payload_centre
from ident.identification.frf.types import MeasuredFRF
from ident.identification.uff import write_uff
from ident.model.isolator_file import IsolatorSpec
from procedures.cli import main

ISO = str(Path(__file__).resolve().parent.parent / "procedures" / "isolators" / "paper.toml")


@pytest.fixture(scope="module")
def leg6_uff(paper_spec: IsolatorSpec, tmp_path_factory: pytest.TempPathFactory) -> Path:
    f = np.linspace(0.5, 60.0, 500)
    h = model_transmissibility_at_payload_centre(paper_spec.isolator.with_degraded_leg(6, 0.6), "rigid-body", f)
    rng = np.random.default_rng(8)
    h = h * (1 + 0.01 * (rng.standard_normal(h.shape) + 1j * rng.standard_normal(h.shape)) / np.sqrt(2))
    path = tmp_path_factory.mktemp("uff") / "leg6.uff"
    write_uff(path, MeasuredFRF(f, h))
    return path


@pytest.mark.slow
def test_modal_json(leg6_uff: Path, capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert main(["ident", "modal", str(leg6_uff), "--json", "--band", "1:50", "--max-order", "12",
                 "--plot", str(tmp_path)]) == 0
    modes = json.loads(capsys.readouterr().out)["modes"]
    assert len(modes) == 6
    assert {m["dof"] for m in modes} == {"Tx", "Ty", "Tz", "Rx", "Ry", "Rz"}
    assert [m["damped_hz"] for m in modes] == sorted(m["damped_hz"] for m in modes)
    for m in modes:
        assert set(m) >= {"dof", "damped_hz", "undamped_hz", "damping_ratio", "shape"}
        assert len(m["shape"]) == 6 and max(abs(v) for v in m["shape"]) == pytest.approx(1.0)
        assert m["undamped_hz"] >= m["damped_hz"] > 0
    assert (tmp_path / "stabilization.png").is_file() and (tmp_path / "synthesis.png").is_file()


def test_update_json_flags_only_the_degraded_leg(leg6_uff: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["ident", "update", str(leg6_uff), "--isolator", ISO, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    legs = out["legs"]
    assert [leg["leg"] for leg in legs] == list(range(1, 9))
    assert [leg["state"] for leg in legs] == ["nominal"] * 5 + ["degraded"] + ["nominal"] * 2
    assert legs[5]["stiffness_ratio"] == pytest.approx(0.6, rel=0.03)
    assert all(set(leg) >= {"leg", "stiffness_ratio", "damping_ratio_to_nominal", "state"} for leg in legs)
    assert out["thresholds"] == {"broken_below": 0.1, "degraded_below": 0.9}
    assert main(["ident", "update", str(leg6_uff), "--isolator", ISO]) == 0
    text = capsys.readouterr().out
    assert "degraded by 40" in text and "identifiability" in text


@pytest.mark.slow
def test_compare_text_and_plots(leg6_uff: Path, capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    args = ["ident", "compare", str(leg6_uff), "--isolator", ISO, "--plot", str(tmp_path), "--max-order", "12"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "paper formulation" in out and "rigid-body formulation" in out and "MAC" in out
    assert {p.name for p in tmp_path.iterdir()} >= {"mac_paper.png", "mac_rigid-body.png", "frf_overlay.png"}
    assert main(["ident", "compare", str(leg6_uff), "--json", "--max-order", "12"]) == 0
    js = json.loads(capsys.readouterr().out)
    assert js["better"] in ("paper", "rigid-body") and len(js["formulations"]["paper"]["rows"]) == 6


def test_user_errors_are_one_line_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str], leg6_uff: Path) -> None:
    assert main(["ident", "modal", str(tmp_path / "missing.uff")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("isobench: error:") and "missing.uff" in err and err.count("\n") == 1
    bad = tmp_path / "bad.uff"
    bad.write_text("garbage\n")
    assert main(["ident", "modal", str(bad)]) == 2
    assert "bad.uff" in capsys.readouterr().err
    assert main(["ident", "modal", str(leg6_uff), "--band", "30:10"]) == 2
    assert "--band" in capsys.readouterr().err
    assert main(["ident", "frf", str(leg6_uff)]) == 2
    assert "-o" in capsys.readouterr().err
