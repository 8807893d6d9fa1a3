"""``isobench health``: simulate, replay (JSON, report), fleets (processes, dask), live UDP, bad input."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav2

from drivers.mavlink.framing import scan_tlog
from procedures.cli import main
from procedures.flight_file import load_flight
from procedures.flight_replay import NO_STREAM, replay_many

REPO = Path(__file__).resolve().parent.parent



def _state_leg(final: object) -> tuple[object, object]:
    """State and leg of a live summary's ``final`` (its severity keys checked for presence)."""
    assert isinstance(final, dict) and {"stiffness_fraction", "stiffness_interval"} <= set(final)
    return final["state"], final["leg"]

def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("flights")
    out = {}
    for name, args in (("intact", []), ("broken3", ["--fault", "broken-leg:3@6"]),
                       ("degraded5", ["--fault", "degraded-leg:5:0.5@4"])):
        path = d / f"{name}.tlog"
        assert main(["health", "simulate", "--duration", "14", "--seed", "11", "-o", str(path), *args]) == 0
        out[name] = path
    return out


def test_simulate_writes_a_real_tlog(logs: dict[str, Path]) -> None:
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(logs["broken3"]))
    kinds: dict[tuple[int, int, str], int] = {}
    ids = set()
    while (m := conn.recv_msg()) is not None:
        key = (m.get_srcSystem(), m.get_srcComponent(), m.get_type())
        kinds[key] = kinds.get(key, 0) + 1
        if m.get_type() == "HIGHRES_IMU":
            ids.add(m.id)
    assert ("BAD_DATA" not in {k[2] for k in kinds}) and ids == {0, 1}
    assert kinds[(1, 154, "HIGHRES_IMU")] > 0.98 * 2 * 14 * 200  # both IMUs at 200 Hz, a few lost
    assert (1, 1, "ATTITUDE") in kinds and (1, 154, "HEARTBEAT") in kinds
    idx = scan_tlog(logs["broken3"].read_bytes())
    assert set(np.unique(idx.compid)) == {1, 154}


@pytest.mark.slow
def test_replay_json_events_and_report(capsys: pytest.CaptureFixture[str], logs: dict[str, Path],
                                       tmp_path: Path) -> None:
    rep = tmp_path / "report"
    code, out, _ = run(capsys, "health", "replay", str(logs["intact"]), str(logs["broken3"]), str(logs["degraded5"]),
                       "--json", "--report", str(rep), "--quiet")
    assert code == 1  # at least one flight ends with a fault
    doc = json.loads(out)
    flights = {Path(f["file"]).stem: f for f in doc["flights"]}
    assert flights["intact"]["events"] == [] and flights["intact"]["final"]["state"] == "intact"
    ev = flights["broken3"]["events"]
    assert ev[0]["state"] == "leg_broken" and ev[0]["leg"] == 3 and 6.0 <= ev[0]["t_s"] <= 11.0
    assert 0.5 < ev[0]["probability"] <= 1.0
    fin = flights["broken3"]["final"]
    assert fin == {"state": "leg_broken", "leg": 3, "probability": pytest.approx(1, abs=0.5),
                   "stiffness_fraction": fin["stiffness_fraction"], "stiffness_interval": fin["stiffness_interval"]}
    assert fin["stiffness_fraction"] <= 0.1 and fin["stiffness_interval"][0] == 0.0  # broken: 0 … a little
    assert flights["degraded5"]["final"]["state"] == "leg_degraded" and flights["degraded5"]["final"]["leg"] == 5
    for stem in flights:
        folder = rep / stem
        for png in ("spectrogram.png", "tracks.png", "probabilities.png"):
            assert (folder / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert flights[stem]["finding"] in (folder / "index.html").read_text()
    assert "broken3/index.html" in (rep / "index.html").read_text()


def test_text_output_and_exit_code_of_an_intact_flight(capsys: pytest.CaptureFixture[str],
                                                       logs: dict[str, Path]) -> None:
    code, out, _ = run(capsys, "health", "replay", str(logs["intact"]))
    assert code == 0 and "isolator intact" in out and "CRC failures" in out


@pytest.mark.parametrize("damage", ["flip", "cut", "garbage"])
def test_damaged_logs_never_crash_a_replay(capsys: pytest.CaptureFixture[str], logs: dict[str, Path],
                                           tmp_path: Path, damage: str) -> None:
    raw = bytearray(logs["broken3"].read_bytes())
    rng = np.random.default_rng(len(damage))
    if damage == "flip":
        for pos in rng.integers(0, len(raw), 300):
            raw[int(pos)] ^= 0xFF
    elif damage == "cut":
        raw = raw[: len(raw) // 2 + 37]
    else:
        raw = raw[:5000] + bytearray(rng.integers(0, 256, 4000).astype(np.uint8)) + raw[5000:]
    path = tmp_path / f"{damage}.tlog"
    path.write_bytes(bytes(raw))
    code, out, err = run(capsys, "health", "replay", str(path), "--json")
    assert code in (0, 1) and err == ""
    f = json.loads(out)["flights"][0]
    c = f["counts"]
    assert c["crc_failures"] + c["bad_bytes"] > 0 or c["truncated"]
    if damage != "cut":  # the fault comes after the cut otherwise
        fin = f["final"]
        assert {k: fin[k] for k in ("state", "leg", "probability")} == {"state": "leg_broken", "leg": 3,
                                                                       "probability": pytest.approx(1, abs=0.5)}
        assert fin["stiffness_fraction"] <= 0.1 and fin["stiffness_interval"][0] == 0.0


def test_real_logs_give_the_plain_finding(capsys: pytest.CaptureFixture[str], shared_data: Path,
                                          tmp_path: Path) -> None:
    paths = sorted(str(p) for p in (shared_data / "mavlink").glob("*.tlog"))
    assert len(paths) == 3
    code, out, _ = run(capsys, "health", "replay", *paths, "--json", "--report", str(tmp_path))
    assert code == 3  # valid MAVLink logs, but nothing could be decided (issue 12)
    for f in json.loads(out)["flights"]:
        assert f["finding"].startswith(NO_STREAM)
        assert f["data_quality"]["verdict"] == "insufficient"
        assert f["events"] == [] and f["final"]["state"] == "unknown"
        assert f["counts"]["frames"] > 20000 and f["duration_s"] > 200
        assert (tmp_path / Path(f["file"]).stem / "index.html").exists()
    crc = {Path(f["file"]).name: f["counts"]["crc_failures"] for f in json.loads(out)["flights"]}
    assert crc == {"ardusub_crc_failures.tlog": 1967, "small.tlog": 4, "vtol.tlog": 0}


def test_fleet_with_worker_processes(capsys: pytest.CaptureFixture[str], logs: dict[str, Path]) -> None:
    code, out, _ = run(capsys, "health", "fleet", *(str(p) for p in logs.values()), "--workers", "2", "--json")
    doc = json.loads(out)
    assert code == 1
    assert doc["summary"] == {"intact": 1, "leg_broken 3": 1, "leg_degraded 5": 1}
    assert [Path(f["file"]).stem for f in doc["flights"]] == list(logs)


def test_fleet_on_a_dask_local_cluster(logs: dict[str, Path]) -> None:
    from dask.distributed import LocalCluster

    with LocalCluster(processes=False, n_workers=1, threads_per_worker=2, dashboard_address=None) as cluster:
        out = replay_many([logs["broken3"], logs["intact"]], dask_address=cluster.scheduler_address)
    assert [f["final"]["state"] for f in out] == ["leg_broken", "intact"]
    assert out[0]["final"]["leg"] == 3


def test_custom_flight_configuration(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    text = f"""
[isolator]
file = "{REPO / 'procedures/isolators/paper.toml'}"
[telemetry]
system_id = 3
[imu.base]
component_id = 200
imu_id = 4
position_m = [0.1, 0.0, 0.02]
[imu.payload]
component_id = 200
imu_id = 5
position_m = [0.0, -0.1, 0.05]
axes = [[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
"""
    cfg = tmp_path / "vehicle.toml"
    cfg.write_text(text)
    fl = load_flight(cfg)
    assert fl.selection.system_id == 3 and fl.selection.streams["payload"].imu_id == 5
    np.testing.assert_allclose(fl.geometry["payload"].orientation[:, 0], [0, 1, 0])
    log = tmp_path / "v.tlog"
    assert main(["health", "simulate", "--flight", str(cfg), "--duration", "10", "--fault", "broken-leg:8@4",
                 "-o", str(log)]) == 0
    capsys.readouterr()
    code, out, _ = run(capsys, "health", "replay", str(log), "--flight", str(cfg), "--json")
    f = json.loads(out)["flights"][0]
    assert code == 1 and f["final"]["state"] == "leg_broken" and f["final"]["leg"] == 8
    assert f["streams"]["base"]["component_id"] == 200
    code, out, _ = run(capsys, "health", "replay", str(log), "--json")  # the default convention finds nothing
    f = json.loads(out)["flights"][0]
    assert code == 3 and f["finding"].startswith(NO_STREAM) and f["counts"]["foreign_system"] > 0


@pytest.mark.parametrize(("argv", "needle"), [
    (["health", "replay", "/nonexistent/x.tlog"], "/nonexistent/x.tlog: no such"),
    (["health", "simulate", "--duration", "5", "--fault", "degraded-leg:2:1.5@1", "-o", "/tmp/x.tlog"], "FRACTION"),
    (["health", "replay", "x.tlog", "--workers", "0"], "--workers"),
])
def test_bad_input_is_one_line_exit_2(capsys: pytest.CaptureFixture[str], argv: list[str], needle: str) -> None:
    code, _, err = run(capsys, *argv)
    assert code == 2 and needle in err and err.count("\n") == 1


def test_bad_flight_configuration_names_the_field(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    cfg = tmp_path / "bad.toml"
    cfg.write_text('[telemetry]\nmessage = "HIGHRES_IMU"\naccel_fields = ["xacc", "yacc"]\n')
    code, _, err = run(capsys, "health", "replay", "x.tlog", "--flight", str(cfg))
    assert code == 2 and "telemetry.accel_fields" in err and err.count("\n") == 1
    cfg.write_text('[imu.payload]\naxes = [[1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]\n')
    code, _, err = run(capsys, "health", "replay", "x.tlog", "--flight", str(cfg))
    assert code == 2 and "imu.payload.axes" in err


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.slow
def test_live_udp_prints_changes_and_sends_statustext(logs: dict[str, Path]) -> None:
    port = _free_port()
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "procedures.cli", "health", "live", "--udp", f"127.0.0.1:{port}",
                             "--idle-timeout", "1.5", "--duration", "60"], cwd=REPO, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stderr is not None
        line = proc.stderr.readline()
        assert f"listening on 127.0.0.1:{port}" in line
        data = logs["broken3"].read_bytes()
        idx = scan_tlog(data)
        ends = np.append(idx.start[1:] - 8, len(data))
        frames = [data[int(s):int(e)] for s, e in zip(idx.start, ends, strict=True)]
        sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sender.bind(("127.0.0.1", 0))
        t0 = time.monotonic()
        for i in range(0, len(frames), 20):  # 20 frames a datagram, about 8× flight speed
            sender.sendto(b"".join(frames[i:i + 20]), ("127.0.0.1", port))
            time.sleep(max(0.0, t0 + (i + 20) / 400 / 8 - time.monotonic()))
        sender.settimeout(5.0)
        parser = mav2.MAVLink(None)
        texts: list[str] = []
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and not texts:
            try:
                pkt, _ = sender.recvfrom(4096)
            except TimeoutError:
                break
            texts += [m.text for m in parser.parse_buffer(pkt) or [] if m.get_type() == "STATUSTEXT"]
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, err
    assert texts and "leg 3 broken" in texts[0]
    lines = [json.loads(x) for x in out.splitlines() if x.strip()]
    events = [x for x in lines if "state" in x and "t_s" in x]
    assert events and events[0]["state"] == "leg_broken" and events[0]["leg"] == 3
    summary = lines[-1]
    assert _state_leg(summary["final"]) == ("leg_broken", 3)
    assert summary["frames"] >= 0.95 * len(frames)
