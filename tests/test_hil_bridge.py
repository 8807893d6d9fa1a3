"""The bench across a process boundary: ``sim serve`` in one process, the host in another, over the bridge.

The python-can-remote server on a free loopback port is the bus (``bench.sim.bridge.LocalBridge``).
With ``--hardware BENCH.toml`` the tests that only need devices on a bus talk to that bench instead;
those that kill or restart the device side are skipped then.
"""

from __future__ import annotations

import signal
import subprocess
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from hil_processes import Served, env, isobench, prioritised
from test_bench_progress import check_sweep_progress, sweep_progress

from bench.config import load_bench_config
from bench.recording import read_recording
from bench.recording.analysis import frf_from_recordings
from bench.session import BenchSession, ExcitationRequest
from bench.sim.bridge import LocalBridge
from drivers.can.protocol import Codec, parse_amplitude

SIM_BENCH = Path(__file__).resolve().parent.parent / "procedures" / "benches" / "sim.toml"
#: Frames only the host sends.
HOST_FRAMES = ("SHAKER_CMD", "STAGE_CMD", "SENSOR_CMD", "HOST_HEARTBEAT")
#: A stepped sine across the Tx mode (6.61 Hz): steady-state answers at the same five frequencies in any run.
STEPPED = ["--axis", "Tx", "--from", "6.4", "--to", "7.0", "--stepped", "--steps-per-octave", "23.3",
           "--dwell", "1.5", "--settle", "0.3", "--amplitude", "0.2g", "--ramp", "0.2", "--seed", "1"]
#: A sweep long enough to be interrupted (13 s).
LONG_SWEEP = ["--axis", "Tx", "--from", "4", "--to", "10", "--rate", "6", "--amplitude", "0.2g", "--ramp", "0.2"]

pytestmark = pytest.mark.slow


@pytest.fixture
def bench_file(bridge: LocalBridge, tmp_path: Path) -> Path:
    return bridge.bench_file(SIM_BENCH, tmp_path / "bench.toml")


@pytest.fixture
def served(bench_file: Path, tmp_path: Path, hardware_bench: Path | None) -> Iterator[Served]:
    if hardware_bench is not None:
        pytest.skip("kills or counts the served simulation: not on real hardware")
    s = Served(bench_file, tmp_path / "summary.json", "--seed", "1")
    try:
        yield s
    finally:
        s.kill()


def _host(*args: str | Path, timeout_s: float = 120.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(isobench(*args), capture_output=True, text=True, env=env(), timeout=timeout_s,
                          preexec_fn=prioritised)


def _wait_for_sweep(output: Path, timeout_s: float = 40.0, into_s: float = 3.0) -> None:
    """Until the host has opened its recording (session started), then ``into_s`` more: mid-way in a 13 s sweep."""
    deadline = time.monotonic() + timeout_s
    while not output.exists():
        if time.monotonic() > deadline:
            raise AssertionError(f"{output}: the host did not start within {timeout_s:g} s")
        time.sleep(0.02)
    time.sleep(into_s)


def test_served_sweep_loses_no_frame_and_matches_the_in_process_frf(served: Served, bench_file: Path,
                                                                    tmp_path: Path) -> None:
    out = tmp_path / "remote.mcap"
    host = _host("bench", "sweep", "--bench", bench_file, *STEPPED, "--quiet", "-o", out)
    assert host.returncode == 0, host.stderr
    assert served.stop() == 0, served.stderr
    sent = served.summary()["frames_sent"]
    rec = read_recording(out)
    codec = Codec()
    recorded: Counter[str] = Counter()
    beats: dict[str, list[int]] = {}
    device_times: list[float] = []
    stream_times: list[float] = []
    for m in rec.raw_frames():
        msg = codec.by_id(m.arbitration_id)
        assert msg is not None
        recorded[msg.name] += 1
        if msg.name not in HOST_FRAMES:
            device_times.append(m.timestamp)
        if msg.name.startswith(("SENSOR_ACC", "SENSOR_IMU")):
            stream_times.append(m.timestamp)
        if msg.name.endswith("HEARTBEAT") or msg.name.startswith("SENSOR_HEARTBEAT"):
            beats.setdefault(msg.name, []).append(int(codec.decode(m).signals["Counter"]))
    # frames the devices send only while the host runs its session: every one of them is in the recording
    session_frames = [n for n in sent if n.startswith(("SENSOR_ACC", "SENSOR_IMU", "SHAKER_ACK", "STAGE_ACK",
                                                       "SENSOR_ACK", "SHAKER_ALARM", "STAGE_ALARM"))]
    assert session_frames and sum(sent[n] for n in session_frames) > 5000
    assert {n: recorded[n] for n in session_frames} == {n: sent[n] for n in session_frames}
    assert not set(recorded) - set(sent) - set(HOST_FRAMES)
    # periodic frames (heartbeats) run before and after: no counter skipped while recording
    for name, counters in beats.items():
        if name == "HOST_HEARTBEAT":
            continue
        assert np.all(np.diff(counters) % 256 == 1), name
    # while the nodes stream: their ~800 frames/s, the heartbeats and the driving shaker's 50 Hz status
    # (bench time: the host rebased the timestamps)
    t0, t1 = min(stream_times), max(stream_times)
    rate = np.count_nonzero((np.array(device_times) >= t0) & (np.array(device_times) <= t1)) / (t1 - t0)
    assert 750 < rate < 1000, rate
    assert all(s.lost == 0 for s in rec.sensors.values())
    # the same run in process on the virtual clock: the same transmissibility at the Tx peak
    cfg = load_bench_config(SIM_BENCH)
    ref = tmp_path / "in-process.mcap"
    BenchSession(cfg, simulate=True, seed=1).run(ExcitationRequest(
        "Tx", "stepped", 6.4, 7.0, amplitude=parse_amplitude("0.2g"), steps_per_octave=23.3, dwell_s=1.5,
        settle_s=0.3, ramp_s=0.2), ref)
    curves = []
    for path in (ref, out):
        frf, _ = frf_from_recordings([path], band_hz=(6.0, 7.2))
        curves.append((frf.frequencies_hz, np.abs(frf.matrix[:, frf.outputs.index("Tx"), frf.inputs.index("Tx")])))
    (f_ref, h_ref), (f_hil, h_hil) = curves
    assert f_ref.size == 5 and np.allclose(f_ref, f_hil)
    k = int(np.argmax(h_ref))
    assert 6.4 < f_ref[k] < 7.0
    print(f"[hil] {sum(sent[n] for n in session_frames)} session frames sent, all recorded; {rate:.0f} frames/s; "
          f"|T_TxTx| at {f_ref[k]:.3f} Hz: {h_hil[k]:.5f} served vs {h_ref[k]:.5f} in process "
          f"({100 * (h_hil[k] / h_ref[k] - 1):+.3f} %)")
    assert h_hil[k] == pytest.approx(h_ref[k], rel=0.005)


def test_devices_killed_mid_sweep_abort_the_host_with_exit_3(served: Served, bench_file: Path,
                                                            tmp_path: Path) -> None:
    out = tmp_path / "killed.mcap"
    host = subprocess.Popen(isobench("bench", "sweep", "--bench", bench_file, *LONG_SWEEP, "--quiet", "-o", out),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env(),
                            preexec_fn=prioritised)
    _wait_for_sweep(out)
    served.stop(signal.SIGKILL)
    _, err = host.communicate(timeout=60)
    assert host.returncode == 3, err
    assert "heartbeat lost" in err
    rec = read_recording(out)
    kinds = [e.kind for e in rec.events]
    assert "aborted" in kinds and "session-end" in kinds
    aborted = next(e for e in rec.events if e.kind == "aborted")
    assert "heartbeat lost" in aborted.message
    assert not rec.truncated and sum(1 for _ in rec.raw_frames()) > 1000


def test_host_killed_mid_sweep_the_devices_ramp_down_within_the_watchdog(served: Served, bench_file: Path,
                                                                        tmp_path: Path) -> None:
    out = tmp_path / "host-killed.mcap"
    host = subprocess.Popen(isobench("bench", "sweep", "--bench", bench_file, *LONG_SWEEP, "--quiet", "-o", out),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env(),
                            preexec_fn=prioritised)
    _wait_for_sweep(out)
    host.kill()
    host.wait(20)
    time.sleep(1.5)   # the watchdog (0.5 s) and the abort ramp happen on the device side meanwhile
    assert served.stop() == 0, served.stderr
    summary = served.summary()
    shaker = summary["drives"]["shaker"]
    assert any("HOST_HEARTBEAT_LOST" in a for a in shaker["alarms"])
    # measured on the devices' clock: from the last host heartbeat received to the start of the ramp-down
    delay = shaker["ramp_down_s"] - shaker["last_host_heartbeat_s"]
    print(f"[hil] watchdog: ramp-down {delay:.4f} s after the last host heartbeat (device clock)")
    assert 0 < delay <= summary["host_watchdog_s"] + 1e-9
    # the stage was not driven: nothing to ramp down
    assert summary["drives"]["stage"]["ramp_down_s"] is None


def test_bridge_restarted_mid_sweep_is_a_one_line_error_and_the_recording_is_kept(
        served: Served, bridge: LocalBridge, bench_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "bridge-restart.mcap"
    host = subprocess.Popen(isobench("bench", "sweep", "--bench", bench_file, *LONG_SWEEP, "--quiet", "-o", out),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env(),
                            preexec_fn=prioritised)
    _wait_for_sweep(out)
    bridge.restart()
    _, err = host.communicate(timeout=60)
    assert host.returncode == 3, err  # the run was aborted by a lost bus (DESIGN §7: 3 aborted), not bad input
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("isobench: aborted:") and "bridge" in lines[0], err
    # the device side says it too, in one line, and stops
    assert served.process.wait(20) == 1
    served.stop()
    assert [ln for ln in served.stderr.splitlines() if ln.startswith("isobench: error:")] and "bridge" in served.stderr
    rec = read_recording(out)
    assert not rec.truncated and rec.summary.extent.lost_bytes == 0
    assert any(e.kind == "error" and "bridge" in e.message for e in rec.events)
    assert sum(1 for _ in rec.raw_frames()) > 1000 and all(s.lost == 0 for s in rec.sensors.values())


def test_served_sweep_progress_shows_the_drive_frequency_and_level(served: Served, bench_file: Path,
                                                                   tmp_path: Path) -> None:
    points = sweep_progress(["--bench", bench_file], "Tx", "0.2g", tmp_path / "progress.mcap")
    check_sweep_progress(points, 0.2, "g")
