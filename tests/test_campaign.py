"""Campaigns on the simulated bench: verdicts, named legs, kill and resume, the report in a browser."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from procedures.campaign import continue_campaign, start_campaign
from procedures.test_record import TestRecord, read_record

ROOT = Path(__file__).resolve().parent.parent
PAPER_PROCEDURE = ROOT / "procedures" / "paper_acceptance.toml"

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("campaigns")


@pytest.fixture(scope="module")
def procedure() -> Path:
    """The demo's procedure itself (2 oct/min: faster sweeps bias the tracked FRF by up to 7 %)."""
    return PAPER_PROCEDURE


def _campaign(procedure: Path, out: Path, faults: tuple[str, ...] = ()) -> TestRecord:
    start_campaign(procedure, out, simulate=True, faults=faults, serial="T-1", operator="pytest", seed=7)
    return continue_campaign(out, progress=False)


@pytest.fixture(scope="module")
def nominal(procedure: Path, workdir: Path) -> TestRecord:
    return _campaign(procedure, workdir / "nominal")


def test_nominal_unit_passes(nominal: TestRecord, workdir: Path) -> None:
    failed = [(m.name, m.value) for m in nominal.failed()]
    assert nominal.verdict == "PASS", failed
    assert nominal.exit_code == 0
    groups = {m.group for m in nominal.measurements}
    assert {"frequency", "damping", "mac", "leg_stiffness", "transmissibility", "coupling"} <= groups
    assert len(nominal.recordings) == 6 and all(len(r.sha256) == 64 for r in nominal.recordings)
    out = workdir / "nominal"
    assert (out / "report.html").stat().st_size > 50_000 and (out / "analysis.json").is_file()


@pytest.mark.parametrize("fault, leg", [("broken-leg:6", 6), ("degraded-leg:3:0.6", 3)])
def test_faulty_unit_fails_and_names_the_leg(procedure: Path, workdir: Path, fault: str, leg: int) -> None:
    record = _campaign(procedure, workdir / fault.replace(":", "_"), (fault,))
    assert record.verdict == "FAIL" and record.exit_code == 1
    assert record.failed_legs == (leg,)
    failed = {m.name for m in record.failed()}
    assert f"leg.{leg}.stiffness_ratio" in failed
    ratio = next(m for m in record.measurements if m.name == f"leg.{leg}.stiffness_ratio").value
    expected = 0.0 if fault.startswith("broken") else 0.6
    assert abs(ratio - expected) < 0.05
    assert record.faults == (fault,)


def test_killed_campaign_resumes_to_the_same_verdict(procedure: Path, workdir: Path, nominal: TestRecord) -> None:
    out = workdir / "killed"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "procedures.cli", "campaign", "run", str(procedure), "--sim",
                             "--serial", "T-1", "--operator", "pytest", "--seed", "7", "-o", str(out), "--quiet"],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 300
    try:
        # kill it in the middle of its third run
        while time.monotonic() < deadline and not list((out / "runs").glob("Tz.partial-*.mcap")):
            time.sleep(0.05)
        time.sleep(0.5)
        assert proc.poll() is None, "campaign finished before it could be killed"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    state = json.loads((out / "campaign.json").read_text())
    assert [c["run"] for c in state["completed"]] == ["Tx", "Ty"]
    assert list((out / "runs").glob("Tz.partial-1.mcap"))  # what the killed run recorded is kept
    resumed = subprocess.run([sys.executable, "-m", "procedures.cli", "campaign", "resume", str(out), "--quiet"],
                             env=env, capture_output=True, text=True, timeout=600)
    assert resumed.returncode == 0, resumed.stdout + resumed.stderr
    assert "verdict: PASS" in resumed.stdout
    record = read_record(out / "record.json")
    assert record.verdict == nominal.verdict
    assert [m.name for m in record.failed()] == [m.name for m in nominal.failed()]
    diffs = {a.name: (a.value, b.value) for a, b in zip(record.measurements, nominal.measurements, strict=True)
             if abs(a.value - b.value) > 1e-9 * max(1.0, abs(b.value))}
    assert not diffs, diffs
    assert list((out / "runs").glob("Tz.partial-1.mcap"))
    # the kill is counted and the orphan partial listed, in the state, the record and the report
    assert json.loads((out / "campaign.json").read_text())["interruptions"] == 1
    assert record.interruptions == 1 and [p.path for p in record.partials] == ["runs/Tz.partial-1.mcap"]
    assert "runs/Tz.partial-1.mcap" in (out / "report.html").read_text()


def test_report_rerenders_from_records(workdir: Path, nominal: TestRecord) -> None:
    out = workdir / "nominal"
    copy = workdir / "copy"
    shutil.copytree(out, copy)
    shutil.rmtree(copy / "runs")
    (copy / "report.html").unlink()
    proc = subprocess.run([sys.executable, "-m", "procedures.cli", "report", str(copy)], capture_output=True,
                          text=True, timeout=120, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 0, proc.stderr
    html = (copy / "report.html").read_text()
    assert "PASS" in html and html.count("data:image/png;base64,") >= 5


def test_bad_campaign_inputs(tmp_path: Path, procedure: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cases = [
        (["campaign", "run", str(tmp_path / "none.toml"), "--sim", "-o", str(tmp_path / "a")], "none.toml"),
        (["campaign", "run", str(procedure), "--sim", "--fault", "broken-leg:12", "-o", str(tmp_path / "b")],
         "leg"),
        (["campaign", "resume", str(tmp_path)], "not a campaign"),
        (["report", str(tmp_path)], "record.json"),
    ]
    for args, needle in cases:
        p = subprocess.run([sys.executable, "-m", "procedures.cli", *args], capture_output=True, text=True,
                           timeout=120, env=env)
        assert p.returncode == 2, (args, p.stderr)
        assert needle in p.stderr and "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1


def test_campaign_with_no_identifiable_mode_ends_recorded_as_unknown(tmp_path: Path) -> None:
    """Six complete runs swept above every mode of the unit (24-30 Hz): the identification finds no stable
    pole; the campaign ends ABORTED with the reason in campaign.json, record.json and the report, exit 3."""
    text = (ROOT / "procedures" / "rehearsal.toml").read_text(encoding="utf-8")
    assert "to_hz = 30.0" in text   # the rehearsal already ends at the stage's 30 Hz
    for old, new in (('isolator = "isolators/paper.toml"', f'isolator = "{ROOT / "procedures/isolators/paper.toml"}"'),
                     ('bench = "benches/sim.toml"', f'bench = "{ROOT / "procedures/benches/sim.toml"}"'),
                     ("from_hz = 3.0", "from_hz = 24.0"),
                     ("rate_oct_per_min = 20.0", "rate_oct_per_min = 3.0"),
                     ('"2mm"', '"0.1mm"'), ('"0.5deg"', '"0.05deg"')):
        assert old in text, old
        text = text.replace(old, new)
    proc = tmp_path / "above-the-modes.toml"
    proc.write_text(text, encoding="utf-8")
    out = tmp_path / "campaign"
    p = subprocess.run([sys.executable, "-m", "procedures.cli", "campaign", "run", str(proc), "--sim", "-o", str(out)],
                       capture_output=True, text=True, timeout=600, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert p.returncode == 3, p.stdout + p.stderr
    assert "Traceback" not in p.stderr
    state = json.loads((out / "campaign.json").read_text(encoding="utf-8"))
    assert state["status"] == "aborted" and "no stable pole" in state["reason"], state
    assert state["reason"].startswith("unknown: ")
    record = read_record(out / "record.json")
    assert record.verdict == "ABORTED" and record.abort_reason == state["reason"]
    assert [r.run for r in record.recordings] == ["Tx", "Ty", "Tz", "Rx", "Ry", "Rz"]
    assert "no stable pole" in (out / "report.html").read_text(encoding="utf-8")
    assert "ABORTED" in p.stdout and "no stable pole" in p.stdout
