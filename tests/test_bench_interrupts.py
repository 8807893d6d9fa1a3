"""A real SIGINT or SIGTERM sent to a running ``isobench bench sweep``: drives stopped, recording kept, exit 3.

The command runs in its own process and gets the signal from outside, as from a terminal's Ctrl-C or
a service manager.  A background shell hands its jobs SIGINT ignored (and Python then installs no
handler), so the child gets the default disposition back before it starts.
"""

from __future__ import annotations

import json
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from hil_processes import env, isobench

from bench.recording import read_recording

pytestmark = pytest.mark.slow

#: 117 s of bench time: still sweeping when the signal comes.
LONG_SWEEP = ["--axis", "Tx", "--from", "2", "--to", "30", "--rate", "2", "--amplitude", "0.2g"]
MOVING = ("RAMP_UP", "RUNNING", "RAMP_DOWN")


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start(out: Path, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen(isobench("bench", "sweep", "--sim", *LONG_SWEEP, *extra, "-o", out),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env(),
                            preexec_fn=_default_sigint)


def _wait_for_bytes(proc: subprocess.Popen[str], out: Path, size: int, timeout_s: float = 90.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not (out.exists() and out.stat().st_size >= size):
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            raise AssertionError(f"the sweep did not record {size} bytes: {proc.communicate()[1][-2000:]}")
        time.sleep(0.02)


def _one_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    return lines[0]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_mid_sweep_stops_the_drive_and_keeps_a_finished_recording(tmp_path: Path,
                                                                           sig: signal.Signals) -> None:
    out = tmp_path / "run.mcap"
    proc = _start(out)
    _wait_for_bytes(proc, out, 200_000)   # a few chunks on disk: the sweep is running
    proc.send_signal(sig)
    stdout, err = proc.communicate(timeout=60)
    assert proc.returncode == 3, err
    line = _one_line(err)
    assert line.startswith(f"isobench: interrupted ({sig.name}): drives stopped") and str(out) in line, line
    # finalised: footer, summary, nothing lost; what was recorded before the signal is all there
    rec = read_recording(out)
    ext = rec.summary.extent
    assert ext.footer and not rec.truncated and ext.lost_bytes == 0 and not ext.damage
    session = rec.summary.metadata["isobench.session"]
    assert session["interrupted"] == sig.name and json.loads(session["aborted"]) is True
    kinds = [e.kind for e in rec.events]
    assert kinds[0] == "session-start" and kinds[-2:] == ["interrupted", "session-end"], kinds
    t_int = next(e.time_s for e in rec.events if e.kind == "interrupted")
    assert all(s.lost == 0 and s.counter.size > 1000 for s in rec.sensors.values())
    # the drive was sweeping, was told to STOP after the signal, and ended at rest short of the band's end
    st = rec.status("shaker")
    running = st["state"] == "RUNNING"
    assert running.any() and float(st["time_s"][running][0]) < t_int
    stops = [c for c in rec.commands if c.device == "shaker" and c.name == "STOP"]
    assert stops and t_int <= stops[0].time_s < t_int + 0.1
    assert str(st["state"][-1]) not in MOVING
    f = st["frequency_hz"][running]
    assert 2.0 < float(np.max(f)) < 29.0
    assert "DISABLE" in [c.name for c in rec.commands if c.device == "shaker" and c.time_s >= t_int]
    # the command line reads it as an interrupted run, data usable
    info = subprocess.run(isobench("record", "info", out), capture_output=True, text=True, env=env(), timeout=60)
    assert info.returncode == 0 and f"interrupted ({sig.name})" in info.stdout, info.stdout + info.stderr


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_as_the_recording_opens_leaves_a_readable_recording(tmp_path: Path, sig: signal.Signals) -> None:
    """The signal lands while the recorder writes its header and attachments (an empty file before)."""
    out = tmp_path / "early.mcap"
    proc = _start(out)
    _wait_for_bytes(proc, out, 0)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 3, err
    assert _one_line(err).startswith(f"isobench: interrupted ({sig.name})"), err
    rec = read_recording(out)
    assert rec.summary.extent.footer and not rec.truncated
    assert rec.summary.metadata["isobench.session"]["interrupted"] == sig.name
    assert "interrupted" in [e.kind for e in rec.events]


def test_sigterm_mid_campaign_keeps_the_run_as_a_partial_and_counts_the_interruption(tmp_path: Path) -> None:
    procedure = Path(__file__).resolve().parent.parent / "procedures" / "rehearsal.toml"
    out = tmp_path / "campaign"
    proc = subprocess.Popen(isobench("campaign", "run", procedure, "--sim", "--quiet", "-o", out),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env(),
                            preexec_fn=_default_sigint)
    partial = out / "runs" / "Ty.partial-1.mcap"
    _wait_for_bytes(proc, partial, 150_000)   # the second run is sweeping
    proc.send_signal(signal.SIGTERM)
    stdout, err = proc.communicate(timeout=120)
    assert proc.returncode == 3, stdout + err
    assert "verdict: ABORTED (interrupted during run Ty)" in stdout
    state = json.loads((out / "campaign.json").read_text(encoding="utf-8"))
    assert state["status"] == "interrupted" and state["interruptions"] == 1
    assert [c["run"] for c in state["completed"]] == ["Tx"]
    assert [(p["run"], p["path"], p["why"]) for p in state["partials"]] == [
        ("Ty", "runs/Ty.partial-1.mcap", "interrupted (SIGTERM)")]
    rec = read_recording(partial)
    assert rec.summary.extent.footer and not rec.truncated
    assert rec.summary.metadata["isobench.session"]["interrupted"] == "SIGTERM"
    assert [e.kind for e in rec.events][-2:] == ["interrupted", "session-end"]
    assert str(rec.status("shaker")["state"][-1]) not in MOVING
