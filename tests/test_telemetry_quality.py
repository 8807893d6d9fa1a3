"""Telemetry data quality (issue 12): damaged logs give "unknown: insufficient data (why)", exit 3, never a verdict."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from drivers.mavlink.framing import scan_tlog
from procedures.cli import main
from procedures.flight_quality import (
    INSUFFICIENT,
    MAX_CRC_FAILURE_FRACTION,
    MAX_RATE_DRIFT_FRACTION,
    MAX_SAMPLE_LOSS_FRACTION,
    StreamFigures,
    assess,
)

REPO = Path(__file__).resolve().parent.parent



UNKNOWN_FINAL = {"state": "unknown", "leg": None, "stiffness_fraction": None, "stiffness_interval": None}

def _state_leg(final: object) -> tuple[object, object]:
    """State and leg of a live summary's ``final`` (its severity keys checked for presence)."""
    assert isinstance(final, dict) and {"stiffness_fraction", "stiffness_interval"} <= set(final)
    return final["state"], final["leg"]

def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def broken(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("quality") / "broken3.tlog"
    assert main(["health", "simulate", "--duration", "60", "--seed", "11", "--fault", "broken-leg:3@6",
                 "-o", str(path)]) == 0
    return path


def flip_bits(raw: bytes, n: int, seed: int) -> bytes:
    buf = bytearray(raw)
    rng = np.random.default_rng(seed)
    for pos in rng.integers(0, len(buf) * 8, n):
        buf[int(pos) // 8] ^= 1 << (int(pos) % 8)
    return bytes(buf)


def test_a_log_with_20000_bit_flips_is_unknown_not_intact(capsys: pytest.CaptureFixture[str], broken: Path,
                                                          tmp_path: Path) -> None:
    code, out, _ = run(capsys, "health", "replay", str(broken), "--json")
    assert code == 1 and json.loads(out)["flights"][0]["final"]["leg"] == 3  # the intact file knows the leg
    bad = tmp_path / "flipped.tlog"
    bad.write_bytes(flip_bits(broken.read_bytes(), 20_000, seed=12))
    code, out, err = run(capsys, "health", "replay", str(bad), "--json")
    assert code == 3 and err == ""
    f = json.loads(out)["flights"][0]
    assert f["final"] == UNKNOWN_FINAL
    assert f["events"] == []
    assert f["finding"].startswith(INSUFFICIENT)
    q = f["data_quality"]
    assert q["verdict"] == "insufficient"
    assert q["crc_failures"] == f["counts"]["crc_failures"] > 10_000
    assert q["crc_failure_fraction"] > MAX_CRC_FAILURE_FRACTION
    base = q["streams"]["base"]
    assert base["loss_fraction"] > 0.28 and base["rate_drift_fraction"] > 0.4  # rate estimated near 100 Hz
    assert 90 < base["rate_hz"] < 110 and q["expected_rate_hz"] == 200.0
    text = " ".join(q["reasons"])
    assert "CRC failures" in text and "base IMU samples lost" in text and "instead of 200" in text
    # the text output says the same and exits the same
    code, out, _ = run(capsys, "health", "replay", str(bad))
    assert code == 3 and f"{INSUFFICIENT} (" in out and "data quality: insufficient" in out


def test_light_damage_keeps_the_verdict_and_says_the_data_suffice(capsys: pytest.CaptureFixture[str], broken: Path,
                                                                   tmp_path: Path) -> None:
    bad = tmp_path / "light.tlog"
    bad.write_bytes(flip_bits(broken.read_bytes(), 300, seed=3))
    code, out, _ = run(capsys, "health", "replay", str(bad), "--json")
    f = json.loads(out)["flights"][0]
    assert code == 1 and f["final"]["state"] == "leg_broken" and f["final"]["leg"] == 3
    assert f["data_quality"]["verdict"] == "sufficient" and f["data_quality"]["reasons"] == []
    assert 0 < f["data_quality"]["crc_failures"] and f["data_quality"]["streams"]["base"]["loss_fraction"] < 0.05


@pytest.mark.parametrize("kind", ["jpeg", "empty", "devnull", "text"])
def test_a_file_that_is_no_log_is_bad_input(capsys: pytest.CaptureFixture[str], tmp_path: Path, kind: str) -> None:
    if kind == "devnull":
        path = "/dev/null"
    else:
        p = tmp_path / f"{kind}.tlog"
        p.write_bytes({"jpeg": b"\xff\xd8\xff\xe0\x00\x10JFIF\x00" + bytes(range(256)) * 40, "empty": b"",
                       "text": b"hello, this is not telemetry\n" * 100}[kind])
        path = str(p)
    code, out, err = run(capsys, "health", "replay", path)
    assert code == 2 and out == "" and err.count("\n") == 1
    assert err.startswith(f"isobench: error: {path}: not a MAVLink tlog")


def test_thresholds_are_the_stated_constants() -> None:
    def one(samples: int, rate: float, crc: int = 0) -> tuple[bool, tuple[str, ...]]:
        q = assess(1000, crc, {"base": StreamFigures(samples, 9.995, rate, 0)}, 200.0)
        return q.sufficient, q.reasons

    full = 2000
    assert one(full, 200.0) == (True, ())
    assert one(int(full * (1 - MAX_SAMPLE_LOSS_FRACTION)) + 2, 200.0)[0]
    assert not one(int(full * (1 - MAX_SAMPLE_LOSS_FRACTION)) - 2, 200.0)[0]
    assert one(full, 200.0 * (1 + MAX_RATE_DRIFT_FRACTION * 0.9))[0]
    assert "instead of 200" in one(full, 200.0 * (1 + MAX_RATE_DRIFT_FRACTION * 1.1))[1][0]
    assert one(full, 200.0, crc=int(1000 * MAX_CRC_FAILURE_FRACTION))[0]
    assert "CRC failures" in one(full, 200.0, crc=int(1000 * MAX_CRC_FAILURE_FRACTION) + 1)[1][0]
    # without an expected rate the loss is measured by the stream's own gaps and drift is not checked
    q = assess(1000, 0, {"base": StreamFigures(900, 9.0, 50.0, 300)}, None)
    assert not q.sufficient and q.streams["base"].rate_drift_fraction is None
    assert q.streams["base"].loss_fraction == pytest.approx(0.25)
    # a signing key under which nothing was accepted decides nothing
    q = assess(1000, 0, {}, 200.0, {"accepted": 0, "unsigned": 1000, "bad_signature": 0, "replayed": 0})
    assert not q.sufficient and q.signing_rejected == 1000 and "no correctly signed frame" in q.finding


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _live(port: int) -> subprocess.Popen[str]:
    env = dict(os.environ, PYTHONUNBUFFERED="1", PYTHONPATH=str(REPO))
    # A shell that starts a job in the background hands it SIGINT ignored, and Python then installs no
    # KeyboardInterrupt handler: give the monitor the default disposition, as a terminal would.
    proc = subprocess.Popen([sys.executable, "-m", "procedures.cli", "health", "live", "--udp", f"127.0.0.1:{port}",
                             "--duration", "120"], cwd=REPO, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    assert proc.stderr is not None
    assert f"listening on 127.0.0.1:{port}" in proc.stderr.readline()
    return proc


def _send(data: bytes, port: int, seconds: float) -> None:
    idx = scan_tlog(data)
    ends = np.append(idx.start[1:] - 8, len(data))
    frames = [data[int(s):int(e)] for s, e in zip(idx.start, ends, strict=True)]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
        t0 = time.monotonic()
        n = len(frames)
        for i in range(0, n, 20):
            sender.sendto(b"".join(frames[i:i + 20]), ("127.0.0.1", port))
            time.sleep(max(0.0, t0 + (i + 20) / n * seconds - time.monotonic()))


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_live_stopped_by_a_signal_prints_its_summary(broken: Path, tmp_path: Path, sig: signal.Signals) -> None:
    port = _free_port()
    proc = _live(port)
    try:
        data = broken.read_bytes()
        cut = data[: len(data) // 4]  # 15 s of flight, the leg breaks at 6 s
        _send(cut, port, 3.0)
        time.sleep(1.0)
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    lines = [json.loads(x) for x in out.splitlines() if x.strip()]
    summary = lines[-1]
    assert proc.returncode == 1, err
    assert _state_leg(summary["final"]) == ("leg_broken", 3) and summary["interrupted"] is True
    assert summary["data_quality"]["verdict"] == "sufficient"
    assert "Traceback" not in err


@pytest.mark.slow
def test_live_interrupted_before_any_data_is_unknown(tmp_path: Path) -> None:
    port = _free_port()
    proc = _live(port)
    try:
        time.sleep(0.5)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    summary = json.loads(out.splitlines()[-1])
    assert proc.returncode == 3 and summary["final"] == UNKNOWN_FINAL
    assert summary["data_quality"]["verdict"] == "insufficient" and summary["interrupted"] is True
    assert "Traceback" not in err


@pytest.mark.slow
def test_live_on_damaged_telemetry_ends_unknown(broken: Path) -> None:
    port = _free_port()
    proc = _live(port)
    try:
        data = flip_bits(broken.read_bytes()[: len(broken.read_bytes()) // 4], 5000, seed=5)
        _send(data, port, 3.0)
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    summary = json.loads(out.splitlines()[-1])
    assert proc.returncode == 3, err
    assert summary["final"] == UNKNOWN_FINAL
    assert summary["data_quality"]["verdict"] == "insufficient"
