"""MAVLink telemetry reading: framing, CRC, decoding against pymavlink, damaged logs, real logs."""

from __future__ import annotations

import io
import struct
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v10 import ardupilotmega as mav1
from pymavlink.dialects.v20 import ardupilotmega as mav2

from drivers.mavlink import (
    ImuMessageSpec,
    StreamSource,
    TelemetryConfigError,
    TelemetryError,
    TelemetrySelection,
    TlogWriter,
    read_tlog,
)
from drivers.mavlink.framing import check_crc, scan_stream, scan_tlog
from drivers.mavlink.imu import decode_fields, message_layout

T0 = 1_767_225_600.0


def imu_msg(enc, t_us: int, imu_id: int, base: float = 0.0):
    return enc.highres_imu_encode(t_us, base + 0.1, 0.2, 9.8, 0.01, -0.02, 0.03, 0, 0, 0, 0, 0, 0, 20.0, 0x3F,
                                  imu_id)


def build_log(n: int = 400, rate: float = 200.0, system_id: int = 1, component: int = 154,
              extra: list[tuple[int, bytes]] | None = None) -> tuple[bytes, list[bytes]]:
    """A tlog with n samples of each IMU (ids 0 and 1); returns the bytes and the frames in order."""
    buf = io.BytesIO()
    frames: list[bytes] = []
    with TlogWriter(buf) as w:
        enc = w.encoder(system_id, component)
        for k in range(n):
            t = k / rate
            for imu_id in (0, 1):
                frames.append(w.write_message(imu_msg(enc, int(5e6 + t * 1e6), imu_id, base=k), system_id,
                                              component, T0 + t + 1e-4 * imu_id))
        for stamp, frame in extra or []:
            w.write_frame(frame, T0 + stamp)
    return buf.getvalue(), frames


def pymavlink_count(path: Path) -> tuple[int, int]:
    """(messages, BAD_DATA) from a plain pymavlink recv_msg loop."""
    m = mavutil.mavlink_connection(str(path), robust_parsing=True)
    n = bad = 0
    while True:
        msg = m.recv_msg()
        if msg is None:
            return n, bad
        n += 1
        bad += msg.get_type() == "BAD_DATA"


def test_crc_and_decoding_match_pymavlink(tmp_path: Path) -> None:
    data, frames = build_log(200)
    index = scan_tlog(data)
    assert len(index) == len(frames) == 400 and index.bad_bytes == 0
    valid, known = check_crc(index)
    assert valid.all() and known.all()
    log = read_tlog(data)
    parser = mav2.MAVLink(None)
    for role, imu_id in (("base", 0), ("payload", 1)):
        s = log.streams[role]
        msgs = [parser.decode(bytearray(f)) for f in frames[imu_id::2]]
        np.testing.assert_allclose(s.time_s, [m.time_usec * 1e-6 for m in msgs])
        np.testing.assert_allclose(s.accel, [[m.xacc, m.yacc, m.zacc] for m in msgs], rtol=1e-6)
        np.testing.assert_allclose(s.gyro, [[m.xgyro, m.ygyro, m.zgyro] for m in msgs], rtol=1e-6)
        assert s.rate_hz == pytest.approx(200.0)
        assert not s.gaps and s.duplicates == 0 and s.out_of_order == 0
    assert log.counts.sources == {"1/154 HIGHRES_IMU": 400}
    # id 0 is truncated away by MAVLink 2 (trailing zero): zero-extension restores it
    assert min(f[1] for f in frames[0::2]) < message_layout("HIGHRES_IMU").length


def test_flipped_bytes_counted_as_crc_failures_never_crash() -> None:
    data, frames = build_log(300)
    rng = np.random.default_rng(1)
    raw = bytearray(data)
    hit = rng.choice(len(frames), 25, replace=False)
    starts = scan_tlog(data).start
    for i in hit:
        raw[int(starts[i]) + 12] ^= 0x5A  # inside the payload
    log = read_tlog(bytes(raw))
    assert log.counts.crc_failures == 25
    total = len(log.streams["base"]) + len(log.streams["payload"])
    assert total == len(frames) - 25


@pytest.mark.parametrize("seed", range(6))
def test_random_damage_never_crashes(seed: int) -> None:
    data, frames = build_log(300)
    rng = np.random.default_rng(seed)
    raw = bytearray(data)
    for pos in rng.integers(0, len(raw), 40):
        raw[int(pos)] = int(rng.integers(0, 256))
    # garbage inserted, a record deleted, and the log cut mid-message
    cut = int(rng.integers(len(raw) // 2, len(raw) - 5))
    damaged = bytes(raw[:1000]) + bytes(rng.integers(0, 256, 333).astype(np.uint8)) + bytes(raw[1000:cut])
    log = read_tlog(damaged)
    c = log.counts
    assert c.truncated or c.bad_bytes > 0
    assert c.crc_failures + c.bad_bytes > 0
    got = sum(len(s) for s in log.streams.values())
    assert 0.5 * len(frames) < got < len(frames)
    for s in log.streams.values():
        assert np.all(np.diff(s.time_s) > 0)


def test_cut_mid_message_reads_up_to_the_cut() -> None:
    data, frames = build_log(100)
    index = scan_tlog(data)
    cut = int(index.start[150]) + 7  # inside frame 150
    log = read_tlog(data[:cut])
    assert log.counts.truncated
    assert sum(len(s) for s in log.streams.values()) == 150
    assert log.counts.bad_bytes == cut - (int(index.start[150]) - 8)


def test_foreign_systems_and_components_are_counted_not_used() -> None:
    buf = io.BytesIO()
    with TlogWriter(buf) as w:
        mine, other, gcs = w.encoder(1, 154), w.encoder(7, 154), w.encoder(255, 190)
        for k in range(300):
            t = k / 200
            for imu_id in (0, 1):
                w.write_message(imu_msg(mine, int(t * 1e6) + 1, imu_id), 1, 154, T0 + t)
                w.write_message(imu_msg(other, int(t * 1e6) + 1, imu_id, base=50.0), 7, 154, T0 + t)
            if k % 20 == 0:
                w.write_message(gcs.heartbeat_encode(6, 8, 0, 0, 4), 255, 190, T0 + t)
    log = read_tlog(buf.getvalue())
    assert log.counts.foreign_system == 600 + 15
    assert np.all(log.streams["base"].accel[:, 0] < 1.0)  # the foreign system's samples (≥ 50) are not mixed in
    sel = TelemetrySelection(system_id=7)
    other_log = read_tlog(buf.getvalue(), sel)
    assert np.all(other_log.streams["base"].accel[:, 0] > 50)


def test_duplicates_out_of_order_and_gaps() -> None:
    buf = io.BytesIO()
    with TlogWriter(buf) as w:
        enc = w.encoder(1, 154)
        ks = list(range(200))
        ks.remove(50)
        for k in range(120, 130):
            ks.remove(k)  # 10 lost
        ks[10], ks[11] = ks[11], ks[10]  # swapped in arrival
        ks.insert(30, ks[29])  # received twice
        for j, k in enumerate(ks):
            for imu_id in (0, 1):
                w.write_message(imu_msg(enc, int(1e6 + k * 5000), imu_id), 1, 154, T0 + j * 0.005)
    s = read_tlog(buf.getvalue()).streams["base"]
    assert s.duplicates == 1
    assert s.out_of_order == 1
    assert [g.missing for g in s.gaps] == [1, 10]
    assert len(s) == 189 and np.all(np.diff(s.time_s) > 0)


def test_mavlink1_framing_and_other_message_mapping() -> None:
    enc = mav1.MAVLink(None, srcSystem=1, srcComponent=1)
    buf = io.BytesIO()
    for k in range(100):
        msg = enc.scaled_imu2_encode(k * 10, 100, -50, -1000, 5, 6, 7, 0, 0, 0)
        buf.write(struct.pack(">Q", int((T0 + k * 0.01) * 1e6)) + msg.pack(enc))
    spec = ImuMessageSpec(message="SCALED_IMU2", time_field="time_boot_ms", time_scale_s=1e-3,
                          accel_scale=9.80665e-3, gyro_scale=1e-3, id_field=None)
    log = read_tlog(buf.getvalue(), TelemetrySelection(message=spec, streams={"base": StreamSource(1, 0)}))
    assert log.counts.mavlink1 == 100 and log.counts.crc_failures == 0
    s = log.streams["base"]
    np.testing.assert_allclose(s.accel[0], [0.980665, -0.4903325, -9.80665])
    np.testing.assert_allclose(s.gyro[0], [0.005, 0.006, 0.007])


def test_selection_errors_and_missing_file(tmp_path: Path) -> None:
    with pytest.raises(TelemetryConfigError, match="NO_SUCH"):
        read_tlog(b"", TelemetrySelection(message=ImuMessageSpec(message="NO_SUCH")))
    with pytest.raises(TelemetryConfigError, match="nonsense"):
        read_tlog(b"", TelemetrySelection(message=ImuMessageSpec(accel_fields=("xacc", "yacc", "nonsense"))))
    with pytest.raises(TelemetryError, match="no such telemetry log"):
        read_tlog(tmp_path / "absent.tlog")
    empty = read_tlog(b"")
    assert empty.counts.frames == 0 and not empty.streams


def test_decoded_fields_of_truncated_payloads_match_pymavlink() -> None:
    """MAVLink 2 drops a payload's trailing zero bytes; the fields read back are pymavlink's values."""
    enc = mav2.MAVLink(None, srcSystem=1, srcComponent=154)
    tails = [(20.0, 0x3F, 1), (20.0, 0x3F, 0), (20.0, 0, 0), (0.0, 0, 0), (0.0, 0x100, 0)]
    msgs = [enc.highres_imu_encode(1000 + k, 0.5 * k, -1.0, 0.0, 0.25, 0.0, 0.0, 0, 0, 0, 0, 0, 0, temp, upd, imu)
            for k, (temp, upd, imu) in enumerate(tails * 3)]
    frames = [m.pack(enc) for m in msgs]
    index = scan_stream(b"".join(frames))
    assert len(index) == len(frames) and len(set(index.payload_len.tolist())) >= 4  # truncated differently
    names = ["time_usec", "xacc", "ygyro", "temperature", "fields_updated", "id"]
    parser = mav2.MAVLink(None)
    expect = [parser.decode(bytearray(f)) for f in frames]
    got = decode_fields(index, np.arange(len(frames)), message_layout("HIGHRES_IMU"), names)
    for name in names:
        assert got[name].tolist() == [getattr(m, name) for m in expect], name
    tail = decode_fields(index, np.arange(len(frames)), message_layout("HIGHRES_IMU"), ["id"])
    assert tail["id"].tolist() == [m.id for m in expect]


def test_stream_framing_of_datagrams() -> None:
    enc = mav2.MAVLink(None, srcSystem=1, srcComponent=154)
    frames = b"".join(imu_msg(enc, k, k % 2).pack(enc) for k in range(10))
    idx = scan_stream(b"\x00\x01" + frames + frames[:5])
    assert len(idx) == 10 and idx.truncated and idx.bad_bytes == 2 + 5
    assert check_crc(idx)[0].all()


@pytest.mark.parametrize("name", ["small.tlog", "ardusub_crc_failures.tlog", "vtol.tlog"])
def test_real_logs_read_to_the_end(shared_data: Path, name: str) -> None:
    path = shared_data / "mavlink" / name
    log = read_tlog(path)
    n_py, bad_py = pymavlink_count(path)
    c = log.counts
    assert c.frames == n_py  # every message pymavlink sees, bad ones included
    assert c.crc_failures == bad_py
    assert c.bad_bytes == 0 and not c.truncated
    assert not log.streams  # none follows the project's convention
    if name == "vtol.tlog":
        assert c.mavlink1 == n_py and c.mavlink2 == 0
    else:
        assert c.foreign_system > 0 and len({k.split()[0] for k in c.sources}) >= 4
