"""The lab's commands — ``bench status``, ``bench stop``, ``bench monitor`` — against the served simulation.

Each command runs in its own process, as in the lab, beside ``isobench sim serve`` on the bridge.  With
``--hardware BENCH.toml`` they run against that bench's devices (the tests that start a sweep then drive
the real shaker at 0.05 g).
"""

from __future__ import annotations

import json
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from hil_processes import Served, env, isobench

from bench.recording import read_recording
from bench.sim.bridge import LocalBridge

SIM_BENCH = Path(__file__).resolve().parent.parent / "procedures" / "benches" / "sim.toml"
DEVICES = {"shaker", "stage", "base_1", "base_2", "payload_1", "payload_2"}
#: 4-10 Hz at 3 oct/min: 26 s, far longer than a command's start-up on a loaded machine; the tests stop it.
SWEEP = ["--axis", "Tx", "--from", "4", "--to", "10", "--rate", "3", "--amplitude", "0.2g", "--ramp", "0.2"]

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def bench_file(tmp_path_factory: pytest.TempPathFactory, request: pytest.FixtureRequest) -> Iterator[Path]:
    """A bench file whose devices answer: the served simulation on a bridge, or ``--hardware FILE``."""
    hardware = request.config.getoption("--hardware")
    if isinstance(hardware, str):
        yield Path(hardware).resolve()
        return
    tmp = tmp_path_factory.mktemp("hil-commands")
    with LocalBridge(log=tmp / "bridge.log") as bridge:
        path = bridge.bench_file(SIM_BENCH, tmp / "bench.toml")
        served = Served(path, tmp / "summary.json")
        try:
            yield path
        finally:
            served.stop()


def _run(*args: str | Path, timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(isobench(*args), capture_output=True, text=True, env=env(), timeout=timeout_s)


def _start_sweep(bench_file: Path, out: Path) -> subprocess.Popen[str]:
    host = subprocess.Popen(isobench("bench", "sweep", "--bench", bench_file, *SWEEP, "--quiet", "-o", out),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env())
    deadline = time.monotonic() + 40
    while not out.exists():
        assert time.monotonic() < deadline and host.poll() is None, host.stderr.read() if host.stderr else ""
        time.sleep(0.02)
    time.sleep(2.0)   # into the drive
    return host


def test_status_answers_for_every_device(bench_file: Path) -> None:
    r = _run("bench", "status", "--bench", bench_file, "--json")
    assert r.returncode == 0, r.stderr
    report = json.loads(r.stdout)
    assert set(report["devices"]) == DEVICES and report["all_answered"]
    for name, d in report["devices"].items():
        assert d["answered"] and d["protocol_version"] == report["host_protocol_version"] == 1.0, name
        assert d["heartbeat_age_s"] is not None and 0 <= d["heartbeat_age_s"] < 3 * 0.05, name
        assert d["state"] in ("DISABLED", "READY", "IDLE", "DONE"), name
    # heartbeats and slow status of six devices at rest: a few hundred frames/s, a few % of the bus
    assert 100 < report["frames_per_s"] < 600 and 0 < report["load"] < 0.05
    assert report["error_frames"] == 0
    text = _run("bench", "status", "--bench", bench_file)
    assert text.returncode == 0 and all(name in text.stdout for name in DEVICES)


def test_status_exits_3_when_no_device_answers(tmp_path: Path) -> None:
    with LocalBridge() as empty:   # a bus with nothing on it
        path = empty.bench_file(SIM_BENCH, tmp_path / "empty.toml")
        r = _run("bench", "status", "--bench", path, "--json")
    assert r.returncode == 3
    report = json.loads(r.stdout)
    assert not report["all_answered"]
    assert all(not d["answered"] and "no acknowledgement of PING" in d["error"] for d in report["devices"].values())


def test_monitor_shows_the_running_sweep_and_records_it(bench_file: Path, tmp_path: Path) -> None:
    host = _start_sweep(bench_file, tmp_path / "sweep.mcap")
    try:
        r = _run("bench", "monitor", "--bench", bench_file, "--json", "--duration", "2", "--interval", "0.25",
                 "--record", tmp_path / "monitor.mcap")
    finally:
        stop = _run("bench", "stop", "--bench", bench_file)
        host.wait(60)
    assert r.returncode == 0, r.stderr
    readings = [json.loads(line) for line in r.stdout.splitlines()]
    assert 6 <= len(readings) <= 10           # a reading every 0.25 s for 2 s
    running = [x for x in readings if x["drives"]["shaker"]["state"] == "RUNNING"]
    assert len(running) >= 4, [x["drives"]["shaker"] for x in readings]
    freqs = [x["drives"]["shaker"]["frequency_hz"] for x in running]
    assert all(4.0 <= f <= 10.0 for f in freqs) and freqs == sorted(freqs) and freqs[-1] > freqs[0]
    # the base moves along x at the drive's 0.2 g peak: about 0.14 g rms on base_1's x axis, noise ~0.2 mg
    for x in running:
        lvl = x["sensors"]["base_1"]["rms_g"]
        assert 0.1 < lvl[0] < 0.18 and lvl[2] < 0.01
        assert all(v["samples"] > 150 for v in x["sensors"].values())
    assert stop.returncode == 0 and host.returncode == 0   # the monitor did not disturb the session
    rec = read_recording(tmp_path / "monitor.mcap")
    assert set(rec.sensors) == DEVICES - {"shaker", "stage"}
    assert all(s.time_s.size > 1500 and s.lost == 0 for s in rec.sensors.values())
    assert rec.status("shaker")["frequency_hz"].max() > 4.0


def test_stop_brings_a_running_sweep_to_rest(bench_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "stopped.mcap"
    host = _start_sweep(bench_file, out)
    r = _run("bench", "stop", "--bench", bench_file)
    assert r.returncode == 0, r.stderr
    assert "shaker: STOP acknowledged" in r.stdout and "stage: STOP acknowledged" in r.stdout
    assert "state DONE" in r.stdout or "state DISABLED" in r.stdout   # at rest when the command returns
    host.wait(60)
    rec = read_recording(out)
    status = rec.status("shaker")
    states = list(status["state"])
    assert "RUNNING" in states and states[-1] in ("DONE", "READY", "DISABLED")
    # the 4-10 Hz sweep (26 s) never reached its end: it was stopped, by a command the host did not send
    assert float(status["frequency_hz"].max()) < 9.0 and status["time_s"][-1] - status["time_s"][0] < 20.0
    assert not any(c.name in ("STOP", "ABORT") for c in rec.commands)
