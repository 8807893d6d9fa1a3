"""``health live`` down the link: STATUSTEXT on changes (rate-limited), DEBUG_VECT ISOHLTH, bytes, 50/100/200 Hz.

Every frame goes over a real socket (UDP on 127.0.0.1, or a pseudo-terminal standing for a radio's serial
port) and is decoded on the ground side by pymavlink's own parser, which also checks the signatures.
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import tty
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav2

from drivers.mavlink import UdpTelemetry
from drivers.mavlink.downlink import MavlinkSender, SerialPort, parse_downlink
from drivers.mavlink.errors import TelemetryConfigError
from drivers.mavlink.framing import scan_tlog
from drivers.mavlink.signing import SigningKey
from ident.errors import InputError
from procedures.cli import main
from procedures.flight_downlink import DownlinkReporter, DownlinkSettings, check_settings, state_code, status_text

REPO = Path(__file__).resolve().parent.parent
SECRET = bytes(range(7, 39))


def _ground_parser(secret: bytes | None = None) -> mav2.MAVLink:
    """pymavlink's parser (anything it refuses comes out as BAD_DATA); with ``secret`` it accepts only frames
    signed with it."""
    parser = mav2.MAVLink(None)
    parser.robust_parsing = True
    if secret is not None:
        parser.signing.secret_key = secret
        parser.signing.allow_unsigned_callback = None
    return parser


def _decode(parser: mav2.MAVLink, data: bytes) -> list[Any]:
    out = []
    for byte in data:  # byte by byte, as from a serial line
        m = parser.parse_char(bytes([byte]))
        if m is not None:
            out.append(m)
    return out


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


# ------------------------------------------------------------------------------------ settings and texts


def test_settings_are_validated_and_their_worst_case_stays_under_1_kbit() -> None:
    # the largest frames, packed here independently: a 50-character STATUSTEXT with its extension fields set
    # and a DEBUG_VECT with every field set, each + 13 signature bytes
    enc = mav2.MAVLink(None, 1, 191)
    status = len(enc.statustext_encode(6, b"a" * 50, 1, 1).pack(enc)) + 13
    vect = len(enc.debug_vect_encode(b"ISOHLTH", 1, 1.0, 1.0, 1.0).pack(enc)) + 13
    assert (status, vect) == (10 + 54 + 2 + 13, 10 + 27 + 2 + 13)  # header, payload, CRC, signature
    bound = check_settings(DownlinkSettings(), signed=True)
    assert bound == pytest.approx(8 * (status / 2.0 + vect / 1.0)) and bound < 1000
    for bad, needle in ((DownlinkSettings(period_s=0.1), "--downlink-period"),
                        (DownlinkSettings(statustext_interval_s=0.2), "--statustext-interval"),
                        (DownlinkSettings(period_s=0.5, statustext_interval_s=1.0), "worst-case downlink"),
                        (DownlinkSettings(severity_broken=9), "statustext_severity_broken")):
        with pytest.raises(InputError, match=needle):
            check_settings(bad, signed=True)


def test_bad_downlink_options_are_one_line_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    for argv, needle in ((["--downlink-period", "0.2"], "--downlink-period"),
                         (["--downlink", "serial:/dev/x:1234"], "baud 1234"),
                         (["--downlink", "serial:/nonexistent/tty"], "/nonexistent/tty: cannot open"),
                         (["--imu-rate", "5"], "--imu-rate")):
        code = main(["health", "live", "--udp", "127.0.0.1:0", "--duration", "0.2", *argv])
        err = capsys.readouterr().err
        assert code == 2 and needle in err and err.count("\n") == 1, err
    with pytest.raises(TelemetryConfigError):
        parse_downlink("udp:nowhere")
    assert parse_downlink("serial:/dev/ttyUSB0").baud == 57600
    assert parse_downlink("192.168.1.5:14550").describe() == "udp:192.168.1.5:14550"


def test_statustext_wording_and_state_codes() -> None:
    assert status_text({"state": "leg_broken", "leg": 3, "probability": 0.998}) == "isobench: leg 3 broken p=1.00"
    assert status_text({"state": "leg_degraded", "leg": 5, "probability": 0.97, "stiffness_fraction": 0.617,
                        "stiffness_interval": [0.55, 0.68]}) == "isobench: leg 5 degraded k=0.62 p=0.97"
    assert status_text({"state": "intact", "leg": None, "probability": 0.9}) == "isobench: isolator intact p=0.90"
    assert len(status_text({"state": "leg_" + "x" * 80, "leg": 12, "probability": 1.0})) == 50
    assert [state_code(s, leg) for s, leg in (("intact", None), ("leg_broken", 3), ("leg_degraded", 8),
                                              ("leg_degrading", 1), ("unknown", None))] == [0, 103, 208, 301, -1]


# ------------------------------------------------------------------------------------ rate limit over UDP


def test_worst_case_flapping_over_udp_stays_under_1_kbit_and_ends_on_the_current_state() -> None:
    """Ten simulated minutes of a hypothesis changing at every evidence block (0.25 s), signed, over UDP."""
    ground = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ground.bind(("127.0.0.1", 0))
    ground.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    g_host, g_port = ground.getsockname()
    states = [("leg_broken", 3), ("intact", None), ("leg_degraded", 5), ("leg_broken", 7)]
    settings = DownlinkSettings(period_s=1.0, statustext_interval_s=2.0)
    duration, step = 600.0, 0.05
    received = bytearray()
    with UdpTelemetry("127.0.0.1:0", reply_to=f"{g_host}:{g_port}") as link:
        sender = MavlinkSender(link, system_id=1, component_id=191, signing=SigningKey(SECRET, link_id=2))
        rep = DownlinkReporter(sender, settings, start_s=0.0)
        n = int(round(duration / step))
        rng = np.random.default_rng(3)
        last = states[0]
        current: dict[str, object] | None = None
        for i in range(n + 1):
            now = i * step
            if i % 5 == 0 and now < duration - 5.0:  # a change every 0.25 s, none in the last 5 s
                last = states[int(rng.integers(len(states)))]
                current = {"state": last[0], "leg": last[1], "probability": 0.9}
                rep.state_changed({"t_s": now, "state": last[0], "leg": last[1], "probability": 0.9}, now)
            rep.tick(now, current, now)
            ground.settimeout(0.0)
            try:
                while True:
                    received += ground.recv(65535)
            except BlockingIOError:
                pass
        summary = rep.summary(duration, "udp", check_settings(settings, True))
    ground.settimeout(0.5)
    try:
        while True:
            received += ground.recv(65535)
    except TimeoutError:
        pass
    ground.close()
    msgs = _decode(_ground_parser(SECRET), bytes(received))
    kinds = [m.get_type() for m in msgs]
    assert set(kinds) == {"STATUSTEXT", "DEBUG_VECT"}  # every frame correctly signed (no BAD_DATA)
    texts = [m for m in msgs if m.get_type() == "STATUSTEXT"]
    vects = [m for m in msgs if m.get_type() == "DEBUG_VECT"]
    assert len(received) == summary["bytes"]
    assert 8 * len(received) / duration < 1000
    assert len(texts) <= 1 + duration / settings.statustext_interval_s
    assert abs(len(vects) - (duration / settings.period_s + 1)) <= 1
    assert summary["state_changes"] == sum(1 for i in range(0, int(round(duration / step)) + 1, 5)
                                           if i * step < duration - 5.0)
    final_text = texts[-1].text
    assert f"leg {last[1]} " in final_text if last[1] else "intact" in final_text
    assert vects[-1].x == pytest.approx(state_code(*last)) and vects[-1].name == "ISOHLTH"
    sev = {t.text.split(": ", 1)[1].split(" p=")[0]: t.severity for t in texts}
    assert sev.get("leg 3 broken") == 2 and sev.get("leg 5 degraded") == 4 and sev.get("isolator intact") == 6
    # the same bytes under another key are refused by pymavlink
    wrong = _decode(_ground_parser(bytes(32)), bytes(received))
    assert not [m for m in wrong if m.get_type() in ("STATUSTEXT", "DEBUG_VECT")]


def test_downlink_over_a_serial_port() -> None:
    """A pseudo-terminal stands for the radio: frames written raw at 57600 baud, read back and decoded."""
    master, slave = os.openpty()
    tty.setraw(master)
    path = os.ttyname(slave)
    try:
        with SerialPort(path, 57600) as port:
            sender = MavlinkSender(port, system_id=1, component_id=191, signing=SigningKey(SECRET))
            rep = DownlinkReporter(sender, DownlinkSettings(), start_s=0.0)
            rep.tick(0.0, None, None)
            rep.state_changed({"t_s": 9.5, "state": "leg_broken", "leg": 4, "probability": 0.99}, 0.5)
            rep.tick(1.0, {"state": "leg_broken", "leg": 4, "probability": 0.99}, 9.75)
            sent = sender.counts.total_bytes
        data = b""
        deadline = time.monotonic() + 2.0
        while len(data) < sent and time.monotonic() < deadline:
            data += os.read(master, 4096)
    finally:
        os.close(master)
        os.close(slave)
    msgs = _decode(_ground_parser(SECRET), data)
    assert len(data) == sent
    assert [m.get_type() for m in msgs] == ["DEBUG_VECT", "STATUSTEXT", "DEBUG_VECT"]
    first, text, second = msgs
    assert first.x == -1 and math.isnan(first.y)
    assert text.text == "isobench: leg 4 broken p=0.99" and text.severity == 2
    assert second.x == 104 and second.y == pytest.approx(0.99) and second.time_usec == 9_750_000
    assert all(m.get_srcSystem() == 1 and m.get_srcComponent() == 191 for m in msgs)


# ------------------------------------------------------------------------------------ live sessions


@pytest.fixture(scope="module")
def flights(tmp_path_factory: pytest.TempPathFactory) -> dict[int, Path]:
    d = tmp_path_factory.mktemp("rates")
    out = {}
    for rate in (200, 100, 50):
        path = d / f"broken3_{rate}.tlog"
        assert main(["health", "simulate", "--duration", "24", "--imu-rate", str(rate), "--seed", "5",
                     "--fault", "broken-leg:3@8", "-o", str(path)]) == 0
        out[rate] = path
    return out


def _frames(path: Path) -> list[bytes]:
    data = path.read_bytes()
    idx = scan_tlog(data)
    ends = np.append(idx.start[1:] - 8, len(data))
    return [data[int(s):int(e)] for s, e in zip(idx.start, ends, strict=True)]


class _Ground(threading.Thread):
    """The ground side: a UDP socket recording every datagram with its arrival time."""

    def __init__(self) -> None:
        super().__init__(daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.port = int(self.sock.getsockname()[1])
        self.got: list[tuple[float, bytes]] = []
        self.running = True

    def run(self) -> None:
        while self.running:
            try:
                pkt, _ = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            self.got.append((time.monotonic(), pkt))

    def stop(self) -> None:
        self.running = False
        self.join()
        self.sock.close()


def _live_session(path: Path, rate: int, speed: float, *extra: str) -> tuple[dict[str, object], list[dict[str, object]],
                                                                          _Ground, float, str]:
    """Feed ``path`` to ``health live`` at ``speed`` × flight time; the downlink goes to a ground socket."""
    port = _free_port()
    ground = _Ground()
    ground.start()
    env = dict(os.environ, PYTHONUNBUFFERED="1", PYTHONPATH=str(REPO))
    proc = subprocess.Popen([sys.executable, "-m", "procedures.cli", "health", "live", "--udp", f"127.0.0.1:{port}",
                             "--idle-timeout", "2", "--duration", "120", "--imu-rate", str(rate),
                             "--downlink", f"udp:127.0.0.1:{ground.port}", *extra],
                            cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        assert proc.stderr is not None
        assert f"listening on 127.0.0.1:{port}" in proc.stderr.readline()
        t_ready = time.monotonic()
        frames = _frames(path)
        flight_s = 24.0
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            t0 = time.monotonic()
            for i in range(0, len(frames), 10):
                tx.sendto(b"".join(frames[i:i + 10]), ("127.0.0.1", port))
                time.sleep(max(0.0, t0 + (i + 10) / len(frames) * flight_s / speed - time.monotonic()))
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    session = time.monotonic() - t_ready
    ground.stop()
    assert proc.returncode == 1, err
    lines = [json.loads(x) for x in out.splitlines() if x.strip()]
    return lines[-1], [x for x in lines if "t_s" in x], ground, session, err


@pytest.mark.slow
def test_live_200_hz_downlink_over_udp_in_real_time(flights: dict[int, Path]) -> None:
    """A 24 s flight at 200 Hz fed in real time; leg 3 breaks at 8 s. The ground counts and decodes every byte."""
    summary, events, ground, session, err = _live_session(flights[200], 200, 1.0)
    assert events and events[0]["state"] == "leg_broken" and events[0]["leg"] == 3
    final = summary["final"]
    assert isinstance(final, dict)
    assert (final["state"], final["leg"]) == ("leg_broken", 3)
    assert final["stiffness_fraction"] is not None and final["stiffness_fraction"] <= 0.15  # a broken leg reads near 0
    parser = _ground_parser()
    timed = [(t, m) for t, pkt in ground.got for m in _decode(parser, pkt)]
    assert {m.get_type() for _, m in timed} == {"STATUSTEXT", "DEBUG_VECT"}
    texts = [(t, m) for t, m in timed if m.get_type() == "STATUSTEXT"]
    assert len(texts) == len(events) and "leg 3 broken" in texts[0][1].text
    assert texts[0][1].severity == 2
    vect_t = np.array([t for t, m in timed if m.get_type() == "DEBUG_VECT"])
    steps = np.diff(vect_t)
    assert abs(np.median(steps) - 1.0) < 0.05 and steps.max() < 1.6  # one a second, even while analysing
    assert len(vect_t) >= session - 2
    codes = [m.x for _, m in timed if m.get_type() == "DEBUG_VECT"]
    assert codes[0] == -1 and codes[-1] == 103 and 0 in codes  # unknown, then intact, then leg 3 broken
    nbytes = sum(len(p) for _, p in ground.got)
    duration = ground.got[-1][0] - ground.got[0][0]
    assert duration > 20 and nbytes * 8 / duration < 1000
    down = summary["downlink"]
    assert isinstance(down, dict)
    assert down["bytes"] == nbytes and down["frames"]["STATUSTEXT"] == len(texts)
    assert down["bit_rate_bps"] < 1000 and down["signed"] is False and "bit/s" in err


@pytest.mark.slow
@pytest.mark.parametrize("rate", [100, 50])
def test_live_at_lower_rates_names_the_broken_leg(flights: dict[int, Path], rate: int) -> None:
    summary, events, ground, _, _ = _live_session(flights[rate], rate, 4.0)
    assert events and events[0]["state"] == "leg_broken" and events[0]["leg"] == 3
    assert 8.0 <= float(events[0]["t_s"]) <= 14.0  # type: ignore[arg-type]
    final = summary["final"]
    assert isinstance(final, dict)
    assert (final["state"], final["leg"]) == ("leg_broken", 3)
    assert final["stiffness_fraction"] is not None and final["stiffness_fraction"] <= 0.15  # a broken leg reads near 0
    q = summary["data_quality"]
    assert isinstance(q, dict) and q["verdict"] == "sufficient" and q["expected_rate_hz"] == rate
    texts = [m.text for _, p in ground.got for m in _decode(_ground_parser(), p)
             if m.get_type() == "STATUSTEXT"]
    assert texts and "leg 3 broken" in texts[0]


def test_a_signed_link_gets_a_signed_downlink(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    """With a ``[signing]`` key the monitor signs what it sends (here before any telemetry: state unknown)."""
    from procedures.flight_file import default_flight_path

    monkeypatch.setenv("ISOBENCH_TEST_DOWNLINK_KEY", SECRET.hex())
    text = default_flight_path().read_text().replace(
        'file = "../isolators/paper.toml"', f'file = "{default_flight_path().parent.parent}/isolators/paper.toml"')
    flight = tmp_path / "signed.toml"
    flight.write_text(text + '\n[signing]\nkey_env = "ISOBENCH_TEST_DOWNLINK_KEY"\nlink_id = 9\n')
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as ground:
        ground.bind(("127.0.0.1", 0))
        code = main(["health", "live", "--flight", str(flight), "--udp", "127.0.0.1:0", "--duration", "2.2",
                     "--downlink", f"udp:127.0.0.1:{ground.getsockname()[1]}"])
        ground.settimeout(0.2)
        data = b""
        with pytest.raises(TimeoutError):
            while True:
                data += ground.recv(65535)
    summary = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert code == 3 and summary["downlink"]["signed"] is True
    msgs = _decode(_ground_parser(SECRET), data)
    assert len(msgs) == summary["downlink"]["frames"]["DEBUG_VECT"] >= 2
    assert all(m.get_type() == "DEBUG_VECT" and m.x == -1 for m in msgs)
    assert all(m.get_signed() and m.get_link_id() == 9 for m in msgs)
    assert not [m for m in _decode(_ground_parser(bytes(32)), data) if m.get_type() == "DEBUG_VECT"]


def test_live_table_of_the_flight_file(tmp_path: Path) -> None:
    from procedures.flight_file import default_flight_path, load_flight
    from procedures.flight_live import downlink_settings

    text = default_flight_path().read_text().replace(
        'file = "../isolators/paper.toml"', f'file = "{default_flight_path().parent.parent}/isolators/paper.toml"')
    path = tmp_path / "f.toml"
    path.write_text(text.replace("downlink_period_s = 1.0", "downlink_period_s = 5.0"))
    fl = load_flight(path)
    s = downlink_settings(fl)
    assert (s.period_s, s.statustext_interval_s, s.severity_broken, s.severity_degraded, s.severity_intact) == \
        (5.0, 2.0, 2, 4, 6)
    assert downlink_settings(fl, period_s=2.0, statustext_interval_s=10.0).statustext_interval_s == 10.0
    for bad, needle in (("statustext_severity_broken = 2", "statustext_severity_broken = 9"),
                        ("statustext_interval_s = 2.0", "statustext_intervl_s = 2.0")):
        path.write_text(text.replace(bad, needle))
        with pytest.raises(InputError, match=r"live\.statustext_"):
            load_flight(path)
