"""Exit codes of the bench and of campaigns on damaged or impossible runs (issue 12): 0 pass, 1 fail, 2 bad
input, 3 aborted or unknown; a command that recorded nothing useful does not exit 0; campaigns count their
interruptions and list every partial recording kept."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from bench.recording import read_recording
from procedures.campaign import continue_campaign, start_campaign
from procedures.cli import main
from procedures.test_record import read_record

ROOT = Path(__file__).resolve().parent.parent
FAST = ["--axis", "Tz", "--from", "5", "--to", "10", "--rate", "30", "--sim", "--quiet"]


def _sweep(tmp_path: Path, capsys: pytest.CaptureFixture[str], *extra: str) -> tuple[int, str, Path]:
    out = tmp_path / "run.mcap"
    code = main(["bench", "sweep", *FAST, *extra, "-o", str(out)])
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) <= 1 and "Traceback" not in err, err
    return code, err, out


def test_all_frames_corrupt_records_nothing_useful_exit_3(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, err, out = _sweep(tmp_path, capsys, "--amplitude", "0.1g", "--fault", "corrupt-frames:1")
    assert code == 3 and "nothing useful recorded" in err and "no samples" in err
    rec = read_recording(out)
    assert rec.quality.verdict == "insufficient"
    assert any(e.kind == "insufficient" for e in rec.events)


def test_a_silent_sensor_is_a_device_fault_exit_3(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, err, out = _sweep(tmp_path, capsys, "--amplitude", "0.1g", "--fault", "silent:payload_1")
    assert code == 3 and "device fault" in err and "payload_1" in err and "heartbeat lost" in err
    rec = read_recording(out)
    assert json.loads(rec.summary.metadata["isobench.session"]["aborted"]) is True
    assert not rec.quality.sufficient


def test_a_refused_sweep_says_so_in_its_recording(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, err, out = _sweep(tmp_path, capsys, "--amplitude", "500g")
    assert code == 2 and "refused" in err and "500 g beyond 10 g" in err
    rec = read_recording(out)
    session = rec.summary.metadata["isobench.session"]
    assert json.loads(session["refused"]) is True and "500 g beyond 10 g" in session["reason"]
    assert any(e.kind == "safety-refusal" for e in rec.events)
    assert rec.quality.verdict == "insufficient" and "refused" in rec.quality.why()
    assert main(["record", "info", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["data_quality"]["verdict"] == "insufficient"


@pytest.mark.parametrize("lo, hi", [("30", "1"), ("10", "10")])
def test_a_downward_sweep_is_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str], lo: str, hi: str) -> None:
    code = main(["bench", "sweep", "--axis", "Tz", "--from", lo, "--to", hi, "--amplitude", "0.1g", "--sim",
                 "--quiet", "-o", str(tmp_path / "x.mcap")])
    err = capsys.readouterr().err
    assert code == 2 and "--to" in err and "--from" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x.mcap").exists()


def test_a_normal_sweep_still_exits_0(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, err, out = _sweep(tmp_path, capsys, "--amplitude", "0.1g")
    assert code == 0 and err == "" and read_recording(out).quality.verdict == "good"


# --------------------------------------------------------------------------- campaigns
def _fast_procedure(tmp_path: Path, groups: int = 4) -> Path:
    """The paper's procedure on a short fast band; the isolator with ``groups`` leg pairs."""
    iso = (ROOT / "procedures" / "isolators" / "paper.toml").read_text()
    (tmp_path / "unit.toml").write_text(re.sub(r"(?m)^groups = 4", f"groups = {groups}", iso))
    proc = (ROOT / "procedures" / "paper_acceptance.toml").read_text()
    proc = proc.replace('isolator = "isolators/paper.toml"', 'isolator = "unit.toml"')
    proc = proc.replace('bench = "benches/sim.toml"', f'bench = "{ROOT / "procedures" / "benches" / "sim.toml"}"')
    proc = re.sub(r"(?m)^from_hz = 1.0", "from_hz = 4.0", proc)
    proc = re.sub(r"(?m)^to_hz = 30.0", "to_hz = 8.0", proc)
    proc = re.sub(r"(?m)^rate_oct_per_min = 2.0", "rate_oct_per_min = 30.0", proc)
    path = tmp_path / "procedure.toml"
    path.write_text(proc)
    return path


def test_a_six_leg_unit_with_a_broken_leg_aborts_the_campaign(tmp_path: Path) -> None:
    proc = _fast_procedure(tmp_path, groups=3)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.run([sys.executable, "-W", "always::ResourceWarning", "-m", "procedures.cli", "campaign", "run",
                        str(proc), "--sim", "--fault", "broken-leg:2", "--serial", "S6", "--operator", "pytest",
                        "-o", str(tmp_path / "out"), "--quiet"], capture_output=True, text=True, timeout=300, env=env)
    assert p.returncode == 3, p.stdout + p.stderr
    assert "Traceback" not in p.stderr and "not properly shut down" not in p.stderr, p.stderr
    assert "ABORTED" in p.stdout and "cannot stand" in p.stdout and "DOF Tx" in p.stdout
    record = read_record(tmp_path / "out" / "record.json")
    assert record.verdict == "ABORTED" and record.exit_code == 3 and "unconstrained" in record.abort_reason
    state = json.loads((tmp_path / "out" / "campaign.json").read_text())
    assert state["status"] == "aborted"


def test_orphan_partials_are_counted_and_listed(tmp_path: Path) -> None:
    """A killed campaign leaves ``runs/<run>.partial-N.mcap``: the resume counts it and lists it."""
    proc = _fast_procedure(tmp_path)
    out = tmp_path / "out"
    start_campaign(proc, out, simulate=True, serial="K-1", operator="pytest", seed=3)
    orphan = out / "runs" / "Tx.partial-1.mcap"
    orphan.write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 100)  # what a recorder killed at once leaves
    record = continue_campaign(out, progress=False, stop_after=1)
    assert record.interruptions == 1
    assert [(p.run, p.path) for p in record.partials] == [("Tx", "runs/Tx.partial-1.mcap")]
    assert "killed" in record.partials[0].why and len(record.partials[0].sha256) == 64
    state = json.loads((out / "campaign.json").read_text())
    assert state["interruptions"] == 1 and state["partials"][0]["path"] == "runs/Tx.partial-1.mcap"
    html = (out / "report.html").read_text()
    assert "Interruptions: 1" in html and "runs/Tx.partial-1.mcap" in html
    # resumed again: the same partial is not counted twice; the completed run's recording is no partial
    again = continue_campaign(out, progress=False, stop_after=1)
    assert again.interruptions == 1 and len(again.partials) == 1
    assert read_record(out / "record.json").interruptions == 1
