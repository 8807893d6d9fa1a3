"""Authenticated telemetry: MAVLink 2 signing checked against pymavlink, spoofers, replays, live UDP, exposure."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import os
import socket
import time
import types
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav2

from drivers.mavlink import TelemetrySelection, UdpTelemetry, read_tlog
from drivers.mavlink.framing import _frame_length, check_crc, scan_stream, scan_tlog
from drivers.mavlink.signing import (
    ONE_MINUTE,
    SigningKey,
    SigningState,
    check_signatures,
    signing_timestamp,
)
from procedures.cli import main
from procedures.exposure import exposure_warning, is_loopback
from procedures.flight_file import default_flight_path, load_flight
from procedures.flight_replay import replay_file

SECRET = bytes(range(32))
WRONG = bytes(range(100, 132))
DURATION_S = 14.0


def run(capsys: pytest.CaptureFixture[str], *argv: object) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _private(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    os.chmod(path, 0o600)
    return path


def _flight_file(directory: Path, signing: str) -> Path:
    text = default_flight_path().read_text().replace('file = "../isolators/paper.toml"',
                                                      f'file = "{default_flight_path().parent.parent}/isolators/'
                                                      'paper.toml"')
    path = directory / "flight.toml"
    path.write_text(text + "\n[signing]\n" + signing + "\n")
    return path


def _pymavlink_encoder(secret: bytes, link_id: int, initial_timestamp: int) -> mav2.MAVLink:
    """A pymavlink encoder set up for signing by pymavlink's own ``mavfile.setup_signing``."""
    holder = types.SimpleNamespace(mav=mav2.MAVLink(None, srcSystem=1, srcComponent=154))
    mavutil.mavfile.setup_signing(holder, secret, sign_outgoing=True, initial_timestamp=initial_timestamp,
                                  link_id=link_id)
    return holder.mav


def _heartbeats(enc: mav2.MAVLink, n: int) -> list[bytes]:
    return [enc.heartbeat_encode(mav2.MAV_TYPE_GIMBAL, mav2.MAV_AUTOPILOT_GENERIC, 0, 0, 4).pack(enc)
            for _ in range(n)]


def _check(frames: list[bytes], secret: bytes = SECRET, state: SigningState | None = None):
    index = scan_stream(b"".join(frames))
    valid, _ = check_crc(index)
    return check_signatures(index, valid, SigningKey(secret), state)


# ------------------------------------------------------------------------------------ frame checks


def test_pymavlink_signed_frames_are_accepted_and_others_rejected() -> None:
    t0 = signing_timestamp(1.7e9)
    good = _heartbeats(_pymavlink_encoder(SECRET, 3, t0), 5)
    res = _check(good)
    assert res.accepted.all() and (res.unsigned, res.bad_signature, res.replayed) == (0, 0, 0)
    assert _check(good, WRONG).bad_signature == 5
    plain = [mav2.MAVLink(None, 1, 154).heartbeat_encode(6, 8, 0, 0, 4).pack(mav2.MAVLink(None, 1, 154))]
    v1_enc = mav2.MAVLink(None, 1, 154)
    v1 = [v1_enc.heartbeat_encode(6, 8, 0, 0, 4).pack(v1_enc, force_mavlink1=True)]
    assert v1[0][0] == 0xFE
    res = _check(good[:2] + plain + v1 + good[2:])
    assert res.unsigned == 2 and res.accepted.sum() == 5  # MAVLink 1 cannot be signed
    # a flipped signature byte leaves the CRC valid but the signature wrong
    forged = bytearray(good[1])
    forged[-1] ^= 0xFF
    res = _check([good[0], bytes(forged), *good[2:]])
    assert res.bad_signature == 1 and res.accepted.sum() == 4
    # a link id or timestamp changed by a forger breaks the signature too
    relinked = bytearray(good[4])
    relinked[-13] = 7
    assert _check([bytes(relinked)]).bad_signature == 1


def test_timestamp_rule_rejects_replays_per_stream() -> None:
    t0 = signing_timestamp(1.7e9)
    link0 = _heartbeats(_pymavlink_encoder(SECRET, 0, t0), 4)
    link1 = _heartbeats(_pymavlink_encoder(SECRET, 1, t0), 2)
    # an exact copy (replayed) and an older frame (out of order) of link 0 are rejected; link 1 is its own stream
    res = _check([link0[0], link0[1], link0[1], link1[0], link0[0], link0[2], link1[1], link0[3]])
    assert res.accepted.tolist() == [True, True, False, True, False, True, True, True]
    assert res.replayed == 2
    # a live link remembers across batches
    state = SigningState()
    assert _check(link0[:2], state=state).accepted.all()
    assert _check(link0[:2], state=state).replayed == 2
    assert _check(link0[2:], state=state).accepted.all()


def test_new_stream_more_than_a_minute_old_is_a_replay() -> None:
    now = signing_timestamp(1.7e9)
    fresh = _heartbeats(_pymavlink_encoder(SECRET, 0, now), 1)
    recent = _heartbeats(_pymavlink_encoder(SECRET, 1, now - ONE_MINUTE + 5), 1)
    stale = _heartbeats(_pymavlink_encoder(SECRET, 2, now - ONE_MINUTE - 5), 1)
    res = _check(fresh + recent + stale)
    assert res.accepted.tolist() == [True, True, False] and res.replayed == 1
    # the clock of a live link starts at the wall clock: a stale stream is refused from the first frame
    state = SigningState(timestamp=now)
    assert _check(stale, state=state).replayed == 1


def test_a_forged_frame_does_not_lock_out_the_genuine_stream() -> None:
    """pymavlink stores a new stream's timestamp before checking the signature; here only accepted frames count."""
    t0 = signing_timestamp(1.7e9)
    forger = _heartbeats(_pymavlink_encoder(WRONG, 0, t0 + 10 * ONE_MINUTE), 1)
    genuine = _heartbeats(_pymavlink_encoder(SECRET, 0, t0), 3)
    res = _check(forger + genuine)
    assert res.bad_signature == 1 and res.accepted.tolist() == [False, True, True, True]


# ------------------------------------------------------------------------------------ flights


@pytest.fixture(scope="module")
def flights(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """Signed flights (key SECRET, link 0) and spoofers' flights, written by ``health simulate``.

    The spoofers fly the same vehicle id, components and clocks with another seed: unsigned, or signed with
    a wrong key on link 1 (their own flight file's [signing] table).
    """
    d = tmp_path_factory.mktemp("signed-flights")
    _private(d / "vehicle.key", SECRET.hex().encode() + b"\n")
    (d / "spoofer").mkdir()
    _private(d / "spoofer" / "wrong.key", WRONG)
    flight_path = _flight_file(d, 'key_file = "vehicle.key"')
    files = {"signed": flight_path, "wrong": _flight_file(d / "spoofer", 'key_file = "wrong.key"\nlink_id = 1'),
             "unsigned": default_flight_path()}
    out: dict[str, Any] = {"dir": d, "flight_path": flight_path, "flight": load_flight(flight_path)}
    broken = ["--fault", "broken-leg:3@6"]
    plans = {"broken": (broken, 11, "signed"), "intact": ([], 12, "signed"),
             "spoof_intact_unsigned": ([], 21, "unsigned"), "spoof_intact_wrong": ([], 22, "wrong"),
             "spoof_broken_unsigned": (broken, 23, "unsigned"), "spoof_broken_wrong": (broken, 24, "wrong")}
    for name, (faults, seed, how) in plans.items():
        path = d / f"{name}.tlog"
        argv = ["health", "simulate", "--duration", str(DURATION_S), "--seed", str(seed), "--flight",
                str(files[how]), "-o", str(path), *faults]
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            assert main(argv) == 0
        out[name + "_frames"] = json.loads(buf.getvalue())["frames"]
        out[name] = path
    return out


def _records(buf: bytes) -> list[tuple[int, bytes]]:
    index = scan_tlog(buf)
    return [(int(t), buf[s - 8:s + _frame_length(buf, s)]) for s, t in zip(index.start.tolist(),
                                                                               index.log_time_us.tolist(), strict=True)]


def _interleave(target: Path, *sources: Path) -> Path:
    """One tlog holding the frames of every source in receive-stamp order (a spoofer on the same link)."""
    records = []
    for k, src in enumerate(sources):
        records += [(t, k, rec) for t, rec in _records(src.read_bytes())]
    records.sort(key=lambda r: (r[0], r[1]))
    target.write_bytes(b"".join(r[2] for r in records))
    return target


def test_pymavlink_accepts_the_simulated_signatures(flights: dict[str, Any]) -> None:
    path = flights["broken"]
    conn = mavutil.mavlink_connection(str(path))
    conn.setup_signing(SECRET, sign_outgoing=False, initial_timestamp=0)
    imu = bad = 0
    while (m := conn.recv_msg()) is not None:
        imu += m.get_type() == "HIGHRES_IMU"
        bad += m.get_type() == "BAD_DATA"
    log = read_tlog(path, flights["flight"].selection)
    s = log.counts.signing
    assert s is not None and s["unsigned"] == s["bad_signature"] == 0
    assert imu == sum(st.received for st in log.streams.values()) > 0.98 * 2 * 200 * DURATION_S
    assert bad == s["replayed"]  # the radio's duplicates: exact copies, rejected by pymavlink too
    # with another key pymavlink believes nothing
    conn = mavutil.mavlink_connection(str(path))
    conn.setup_signing(WRONG, sign_outgoing=False, initial_timestamp=0)
    kinds = set()
    while (m := conn.recv_msg()) is not None:
        kinds.add(m.get_type())
    assert kinds == {"BAD_DATA"}


def test_spoofer_cannot_hide_a_broken_leg(flights: dict[str, Any]) -> None:
    d = flights["dir"]
    wrong = Path(flights["spoof_intact_wrong"]).read_bytes()
    index = scan_tlog(wrong)
    raw = np.frombuffer(wrong, np.uint8)
    ends = index.start + 12 + index.payload_len + 13
    assert (raw[index.start + 2] & 1).all() and (raw[ends - 13] == 1).all()  # all signed, on link 1
    mixed = _interleave(d / "broken_spoofed.tlog", flights["broken"], flights["spoof_intact_unsigned"],
                        flights["spoof_intact_wrong"])
    flight = flights["flight"]
    alone = replay_file(flights["broken"], flight, with_tracks=False).to_json()
    res = replay_file(mixed, flight, with_tracks=False).to_json()
    assert alone["final"]["state"] == "leg_broken" and alone["final"]["leg"] == 3
    assert res["final"] == alone["final"] and res["finding"] == alone["finding"]
    sig = res["counts"]["signing"]
    assert sig["unsigned"] == flights["spoof_intact_unsigned_frames"]
    assert sig["bad_signature"] == flights["spoof_intact_wrong_frames"]
    assert sig["replayed"] == alone["counts"]["signing"]["replayed"]
    assert sig["accepted"] == alone["counts"]["signing"]["accepted"]
    # without a key the monitor believes the spoofer's samples too
    plain = dataclasses.replace(flight, selection=dataclasses.replace(flight.selection, signing=None))
    unsigned_view = replay_file(mixed, plain, with_tracks=False).to_json()
    assert unsigned_view["streams"]["base"]["samples"] > 2.9 * res["streams"]["base"]["samples"]


def test_spoofed_broken_leg_raises_no_alarm(flights: dict[str, Any]) -> None:
    d = flights["dir"]
    mixed = _interleave(d / "intact_spoofed.tlog", flights["intact"], flights["spoof_broken_unsigned"],
                        flights["spoof_broken_wrong"])
    res = replay_file(mixed, flights["flight"], with_tracks=False).to_json()
    assert res["final"]["state"] == "intact" and res["finding"] == "isolator intact"
    assert not [e for e in res["events"] if e["state"] != "intact"]
    sig = res["counts"]["signing"]
    assert sig["unsigned"] == flights["spoof_broken_unsigned_frames"]
    assert sig["bad_signature"] == flights["spoof_broken_wrong_frames"]


def test_cli_simulate_signed_and_replay(capsys: pytest.CaptureFixture[str], flights: dict[str, Any],
                                        tmp_path: Path) -> None:
    key = _private(tmp_path / "k.bin", SECRET)
    tlog = tmp_path / "signed.tlog"
    code, out, _ = run(capsys, "health", "simulate", "--duration", "8", "--seed", "3", "--signing-key", key,
                       "-o", tlog)
    assert code == 0
    frames = json.loads(out)["frames"]
    index = scan_tlog(tlog.read_bytes())
    raw = np.frombuffer(index.buffer, np.uint8)
    assert len(index) == frames and (raw[index.start + 2] & 1).all()  # every frame signed
    code, out, _ = run(capsys, "health", "replay", tlog, "--flight", flights["flight_path"], "--json")
    assert code == 0
    counts = json.loads(out)["flights"][0]["counts"]
    assert counts["signing"]["accepted"] + counts["signing"]["replayed"] == frames
    code, out, _ = run(capsys, "health", "replay", tlog, "--flight", flights["flight_path"])
    assert code == 0 and "signing: " in out and "0 unsigned, 0 badly signed" in out
    # an unsigned log under a signing flight file: nothing believed, every frame counted as unsigned
    code, out, _ = run(capsys, "health", "replay", flights["spoof_intact_unsigned"], "--flight",
                       flights["flight_path"], "--json")
    s = json.loads(out)["flights"][0]
    assert code == 3 and s["finding"].startswith("no base/payload IMU stream")
    assert "no correctly signed frame" in " ".join(s["data_quality"]["reasons"])
    assert s["counts"]["signing"]["unsigned"] == s["counts"]["frames"]
    # the secret is in no output
    for text in (out, json.dumps(counts)):
        assert SECRET.hex() not in text
    shown = repr(flights["flight"].selection.signing)
    assert SECRET.hex() not in shown and repr(SECRET) not in shown


def test_secret_from_environment_and_bad_key_files(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ISOBENCH_TEST_MAVLINK_KEY", SECRET.hex())
    fl = load_flight(_flight_file(tmp_path, 'key_env = "ISOBENCH_TEST_MAVLINK_KEY"\nlink_id = 4'))
    assert fl.selection.signing == SigningKey(SECRET, 4)
    monkeypatch.delenv("ISOBENCH_TEST_MAVLINK_KEY")
    code, _, err = run(capsys, "health", "replay", "x.tlog", "--flight", tmp_path / "flight.toml")
    assert code == 2 and "ISOBENCH_TEST_MAVLINK_KEY is not set" in err
    key = tmp_path / "open.key"
    key.write_bytes(SECRET)
    os.chmod(key, 0o644)
    code, out, err = run(capsys, "health", "simulate", "--duration", "2", "--signing-key", key,
                         "-o", tmp_path / "x.tlog")
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1 and "chmod 600" in err
    _private(tmp_path / "short.key", b"too short")
    code, _, err = run(capsys, "health", "replay", "x.tlog", "--flight",
                       _flight_file(tmp_path, 'key_file = "short.key"'))
    assert code == 2 and "32 bytes" in err
    code, _, err = run(capsys, "health", "replay", "x.tlog", "--flight",
                       _flight_file(tmp_path, 'key_file = "short.key"\nkey_env = "X"'))
    assert code == 2 and "exactly one of key_file and key_env" in err
    code, _, err = run(capsys, "health", "replay", "x.tlog", "--flight", _flight_file(tmp_path, 'keyfile = "a"'))
    assert code == 2 and "signing.keyfile: unknown field" in err


# ------------------------------------------------------------------------------------ live and exposure


def test_live_udp_believes_only_signed_frames() -> None:
    sel = TelemetrySelection(signing=SigningKey(SECRET))
    now = signing_timestamp(time.time())
    good = _heartbeats(_pymavlink_encoder(SECRET, 0, now), 3)
    wrong = _heartbeats(_pymavlink_encoder(WRONG, 1, now), 2)
    plain_enc = mav2.MAVLink(None, 1, 154)
    plain = [plain_enc.heartbeat_encode(6, 8, 0, 0, 4).pack(plain_enc)]
    with UdpTelemetry("127.0.0.1:0", sel) as link, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        assert link.address[0] == "127.0.0.1"
        for frame in [*good[:2], *wrong, *plain, good[0], good[2]]:
            tx.sendto(frame, link.address)
        totals = {"accepted": 0, "unsigned": 0, "bad_signature": 0, "replayed": 0}
        for _ in range(10):
            batch = link.poll(timeout_s=0.5)
            for k, v in (batch.counts.signing or {}).items():
                totals[k] += v
            if sum(totals.values()) >= 7:
                break
    assert totals == {"accepted": 3, "unsigned": 1, "bad_signature": 2, "replayed": 1}


def test_listening_sockets_are_local_unless_told_and_then_warn(capsys: pytest.CaptureFixture[str]) -> None:
    assert is_loopback("127.0.0.1") and is_loopback("localhost") and not is_loopback("0.0.0.0")
    assert exposure_warning("127.0.0.1", 14550) is None
    assert "reachable from other machines" in (exposure_warning("0.0.0.0", 14550) or "")
    code, _, err = run(capsys, "health", "live", "--udp", "0.0.0.0:0", "--duration", "0.2")
    assert code == 3 and "warning: listening on 0.0.0.0:" in err
    code, _, err = run(capsys, "health", "live", "--udp", "127.0.0.1:0", "--duration", "0.2")
    assert code == 3 and "warning" not in err
