"""Onboard logs as inputs: real PX4 ULogs, DataFlash files written here (read back by pymavlink's own
mavlogdump.py too), format detection from content, the airframe motion, and a replay through the
existing diagnosis."""

from __future__ import annotations

import csv
import io
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pyulog import ULog

from drivers.mavlink.errors import TelemetryConfigError, TelemetryError
from drivers.mavlink.streams import build_stream
from drivers.mavlink.tlog import TelemetryLog
from drivers.onboard import (
    ACC,
    FRD_TO_ISOLATOR,
    GYR,
    IMU,
    NOT_A_LOG,
    DataFlashFormat,
    DataFlashWriter,
    NotAFlightLog,
    OnboardCounts,
    OnboardImu,
    OnboardSelection,
    SensorSource,
    add_imu_instance,
    airframe_motion,
    airframe_motion_from_log,
    check_streams,
    detect_format,
    imu_block,
    onboard_imu_from_table,
    read_dataflash,
    read_flight_log,
    read_ulog,
    write_imu_log,
)

ULOGS = {"sample.ulg": 247.8, "sample_px4_events.ulg": 250.0}  # mean sensor_combined rate (Hz)
TLOGS = ("small.tlog", "ardusub_crc_failures.tlog", "vtol.tlog")
JPEG = b"\xff\xd8\xff\xe0\x00\x10JFIF\x00\x01\x01\x00\x00\x01\x00\x01\x00\x00" + bytes(range(256)) * 40
START_US = 7_000_000


def _onboard(log: TelemetryLog) -> OnboardCounts:
    """The counts of an onboard log (ULog or DataFlash), with their extra fields."""
    assert isinstance(log.counts, OnboardCounts)
    return log.counts


def ulog_path(shared_data: Path, name: str) -> Path:
    return shared_data / "ulog" / name


# ---------------------------------------------------------------- PX4 ULog


@pytest.mark.parametrize("name", sorted(ULOGS))
def test_ulog_sensor_combined_is_pyulogs_data(shared_data: Path, name: str) -> None:
    path = ulog_path(shared_data, name)
    log = read_ulog(path, [OnboardImu.px4_sensor_combined("base")])
    s = log.streams["base"]
    ref = ULog(str(path), ["sensor_combined"])  # read independently
    d = ref.get_dataset("sensor_combined").data
    ts = d["timestamp"].astype(np.int64)
    assert len(s) == ts.size == log.counts.sources["sensor_combined[0]"]
    assert np.all(np.diff(s.time_s) > 0)
    np.testing.assert_array_equal(s.time_s, (ts - ref.start_timestamp) * 1e-6)
    np.testing.assert_array_equal(s.log_time_s, s.time_s)
    for i in range(3):
        np.testing.assert_array_equal(s.accel[:, i], d[f"accelerometer_m_s2[{i}]"].astype(np.float64))
        np.testing.assert_array_equal(s.gyro[:, i], d[f"gyro_rad[{i}]"].astype(np.float64))
    mean_rate = (ts.size - 1) / ((ts[-1] - ts[0]) * 1e-6)
    assert mean_rate == pytest.approx(ULOGS[name], abs=0.1)
    assert s.rate_hz == pytest.approx(250.0, abs=1e-6)  # median step: 4000 µs in both logs
    steps = np.diff(ts)
    assert len(s.gaps) == int((steps > 1.5 * np.median(steps)).sum())
    assert s.duplicates == 0 and s.out_of_order == 0
    assert s.time_s[0] > 0  # the header time precedes every data message
    assert _onboard(log).dropouts == len(ref.dropouts)
    assert _onboard(log).dropout_s == pytest.approx(sum(x.duration for x in ref.dropouts) * 1e-3)
    assert log.duration_s == pytest.approx((ref.last_timestamp - ref.start_timestamp) * 1e-6)
    assert log.counts.to_json()["format"] == "ulog" and not _onboard(log).corrupt


def test_ulog_dropouts_and_gaps_of_sample_ulg(shared_data: Path) -> None:
    log = read_ulog(ulog_path(shared_data, "sample.ulg"))
    assert _onboard(log).dropouts == 4 and _onboard(log).dropout_s == pytest.approx(0.119)
    s = log.streams["base"]
    assert len(s.gaps) == 8 and s.lost == 51
    assert log.missing(("base", "payload")) == ("payload",)  # default payload = sensor_combined[1]: absent


def test_ulog_accel_and_gyro_instances_merged_by_time(shared_data: Path) -> None:
    path = ulog_path(shared_data, "sample_px4_events.ulg")
    log = read_ulog(path, [OnboardImu.px4_sensor_accel_gyro("base", 0)])
    s = log.streams["base"]
    ref = ULog(str(path), ["sensor_accel", "sensor_gyro"])
    a, g = ref.get_dataset("sensor_accel").data, ref.get_dataset("sensor_gyro").data
    ta = (a["timestamp_sample"].astype(np.int64) - ref.start_timestamp) * 1e-6
    tg = (g["timestamp_sample"].astype(np.int64) - ref.start_timestamp) * 1e-6
    assert not np.array_equal(ta, tg)  # the two sensors' times differ: a real merge
    inside = (ta >= tg[0]) & (ta <= tg[-1])
    np.testing.assert_array_equal(s.time_s, ta[inside])  # accelerometer times kept (equal counts: accel)
    np.testing.assert_array_equal(s.accel[:, 0], a["x"][inside].astype(np.float64))
    np.testing.assert_allclose(s.gyro[:, 2], np.interp(ta[inside], tg, g["z"].astype(np.float64)), rtol=0,
                               atol=1e-12)
    assert s.imu_id == 0 and len(s) >= 29


def test_ulog_reading_faults(shared_data: Path, capsys: pytest.CaptureFixture[str]) -> None:
    raw = ulog_path(shared_data, "sample.ulg").read_bytes()
    with pytest.raises(TelemetryConfigError, match=r"sensor_combined\[0\] has no field 'gyro_rads\[0\]'.*gyro_rad"):
        read_ulog(raw, [OnboardImu("base", OnboardImu.px4_sensor_combined("b").accel,
                                   SensorSource("sensor_combined", ("gyro_rads[0]", "gyro_rad[1]", "gyro_rad[2]")))])
    half = read_ulog(raw[: len(raw) // 2])  # a cut file reads as far as it goes
    assert 8000 < len(half.streams["base"]) < 9000
    damaged = read_ulog(raw[: len(raw) // 2] + bytes(range(256)) * 8 + raw[len(raw) // 2:])
    assert _onboard(damaged).corrupt and len(damaged.streams["base"]) > 16_900
    assert capsys.readouterr().out == ""  # pyulog's warnings never reach stdout
    with pytest.raises(TelemetryError, match="not a readable PX4 ULog"):
        read_ulog(JPEG)
    with pytest.raises(TelemetryError, match="no such log file"):
        read_ulog(shared_data / "ulog" / "absent.ulg")


# ---------------------------------------------------------------- DataFlash


def sine_imus(n: int = 2400, rate: float = 400.0) -> dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Instances 0 and 1: known sines (accel around 1 g on z, gyro small), payload phase-shifted."""
    t = np.arange(n) / rate
    out = {}
    for k in (0, 1):
        acc = np.column_stack([0.8 * np.sin(2 * np.pi * 7.0 * t + k), 0.3 * np.cos(2 * np.pi * 13.0 * t),
                               -9.80665 + 0.5 * np.sin(2 * np.pi * 21.0 * t + 2 * k)])
        gyr = np.column_stack([0.05 * np.sin(2 * np.pi * 3.0 * t), -0.02 * np.sin(2 * np.pi * 5.0 * t + k),
                               0.01 * np.cos(2 * np.pi * 11.0 * t)])
        out[k] = (t, acc, gyr)
    return out


@pytest.fixture
def written_bin(tmp_path: Path) -> tuple[Path, dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]]]:
    imus = sine_imus()
    path = tmp_path / "flight.bin"
    write_imu_log(path, imus, start_us=START_US)
    return path, imus


def test_dataflash_written_then_read_exactly(written_bin: tuple[Path, dict]) -> None:
    path, imus = written_bin
    raw = path.read_bytes()
    assert raw[:3] == b"\xa3\x95\x80" and raw[5:8] == b"FMT"  # the FMT of FMT comes first
    log = read_dataflash(path)
    for role, k in (("base", 0), ("payload", 1)):
        s = log.streams[role]
        t, acc, gyr = imus[k]
        np.testing.assert_array_equal(s.time_s, np.rint(t * 1e6) * 1e-6)
        np.testing.assert_array_equal(s.accel, acc.astype(np.float32).astype(np.float64))
        np.testing.assert_array_equal(s.gyro, gyr.astype(np.float32).astype(np.float64))
        assert s.imu_id == k and s.rate_hz == pytest.approx(400.0) and not s.gaps
    c = _onboard(log)
    assert c.sources["IMU"] == 4800 and c.sources["FMT"] == 5  # FMT, UNIT, MULT, FMTU, IMU
    assert c.frames == sum(c.sources.values()) and c.bytes == len(raw)
    assert c.bad_bytes == 0 and not c.truncated and not c.corrupt and c.unknown_messages == 0
    assert log.duration_s == pytest.approx(imus[0][0][-1])


def test_mavlogdump_reads_the_written_file_identically(written_bin: tuple[Path, dict]) -> None:
    path, _ = written_bin
    out = subprocess.run([sys.executable, "-m", "pymavlink.tools.mavlogdump", "--format", "csv", "--types", "IMU",
                          str(path)], capture_output=True, text=True, timeout=120, check=True).stdout
    rows = list(csv.DictReader(io.StringIO(out)))
    assert len(rows) == 4800
    log = read_dataflash(path)
    for role, k in (("base", 0), ("payload", 1)):
        mine = [r for r in rows if int(r["I"]) == k]
        s = log.streams[role]
        assert len(mine) == len(s) == 2400
        time_us = np.array([int(r["TimeUS"]) for r in mine])
        np.testing.assert_array_equal((time_us - START_US) * 1e-6, s.time_s)
        for i, ax in enumerate("XYZ"):
            np.testing.assert_array_equal([float(r[f"Acc{ax}"]) for r in mine], s.accel[:, i])
            np.testing.assert_array_equal([float(r[f"Gyr{ax}"]) for r in mine], s.gyro[:, i])


def test_dataflash_old_names_and_batch_messages(tmp_path: Path) -> None:
    imus = sine_imus(800)
    old = DataFlashFormat(140, "IMU", "QffffffIIfBB", ("TimeUS", *IMU.columns[2:13]))
    old2 = DataFlashFormat(141, "IMU2", old.format, old.columns)
    path = tmp_path / "old.bin"
    with DataFlashWriter(path, (old, old2), units=False) as w:
        for record_format, k in ((old, 0), (old2, 1)):
            cols = imu_block(k, *imus[k], START_US)
            del cols["I"]
            w.write_rows(record_format.name, cols)
    log = read_dataflash(path)
    for role, k in (("base", 0), ("payload", 1)):
        np.testing.assert_array_equal(log.streams[role].accel, imus[k][1].astype(np.float32).astype(np.float64))
    # ACC / GYR: the gyro at twice the accelerometer's rate, interpolated onto the accelerometer's times
    t_a = np.arange(400) / 200.0
    t_g = np.arange(800) / 400.0 + 0.0005
    path = tmp_path / "batch.bin"
    with DataFlashWriter(path, (ACC, GYR), start_us=START_US) as w:
        for k in (0, 1):
            w.write_rows("ACC", {"TimeUS": START_US + np.rint(t_a * 1e6) + 300, "I": k,
                                 "SampleUS": START_US + np.rint(t_a * 1e6), "AccX": 0.5 * t_a, "AccY": k,
                                 "AccZ": -9.81})
            w.write_rows("GYR", {"TimeUS": START_US + np.rint(t_g * 1e6) + 300, "I": k,
                                 "SampleUS": START_US + np.rint(t_g * 1e6), "GyrX": 0.25 * t_g, "GyrY": -t_g,
                                 "GyrZ": k})
    onboard = OnboardSelection(dataflash=(OnboardImu.ardupilot_batch("base", 0),
                                          OnboardImu.ardupilot_batch("payload", 1)))
    fmt, log = read_flight_log(path, onboard=onboard)
    assert fmt == "dataflash"
    s = log.streams["payload"]
    assert len(s) == 399 and s.rate_hz == pytest.approx(200.0)  # t = 0 precedes the first gyro sample
    np.testing.assert_allclose(s.gyro[:, 0], 0.25 * s.time_s, atol=2e-7)  # linear signal: exact interpolation
    np.testing.assert_allclose(s.gyro[:, 1], -s.time_s, atol=1e-6)
    assert np.all(s.accel[:, 1] == 1.0) and np.all(s.gyro[:, 2] == 1.0)


def test_dataflash_damage_is_counted(written_bin: tuple[Path, dict], tmp_path: Path,
                                     capfd: pytest.CaptureFixture[str]) -> None:
    path, _ = written_bin
    raw = path.read_bytes()
    at = len(raw) - 1000 * IMU.length
    cases = {"zeros": raw[:at] + bytes(500) + raw[at:], "cut": raw[:-10],
             "unknown": raw[:at] + b"\xa3\x95\x50" + bytes(20) + raw[at:]}
    logs = {}
    for name, data in cases.items():
        p = tmp_path / f"{name}.bin"
        p.write_bytes(data)
        logs[name] = _onboard(read_dataflash(p))
    assert logs["zeros"].bad_bytes == 500 and logs["zeros"].corrupt and logs["zeros"].sources["IMU"] == 4800
    assert logs["cut"].truncated and logs["cut"].bad_bytes == IMU.length - 10 and not logs["cut"].corrupt
    assert logs["cut"].sources["IMU"] == 4799
    # pymavlink's indexer stops at a record type no FMT defined: the rest counts as bad bytes
    u = logs["unknown"]
    assert u.unknown_messages == 1 and u.sources["IMU"] == 3800 and u.bad_bytes == 23 + 1000 * IMU.length
    assert capfd.readouterr() == ("", "")  # pymavlink's "bad header" lines (one per byte) are kept off the console
    empty = tmp_path / "empty.bin"
    empty.write_bytes(b"")
    with pytest.raises(TelemetryError, match="empty file"):
        read_dataflash(empty)


def test_dataflash_writer_refuses_bad_input(tmp_path: Path) -> None:
    with pytest.raises(TelemetryConfigError, match="unknown DataFlash format character 'x'"):
        DataFlashFormat(150, "BAD", "Qx", ("TimeUS", "X"))
    with pytest.raises(TelemetryConfigError, match="2 format characters but 1 columns"):
        DataFlashFormat(150, "BAD", "Qf", ("TimeUS",))
    with DataFlashWriter(tmp_path / "w.bin") as w:
        with pytest.raises(TelemetryConfigError, match="IMU has no column 'AccW'"):
            w.write_rows("IMU", {"AccW": [1.0]})
        with pytest.raises(TelemetryConfigError, match="format 'GPS' not declared"):
            w.write_rows("GPS", {"TimeUS": [1]})
        with pytest.raises(TelemetryConfigError, match="different lengths"):
            w.write_rows("IMU", {"TimeUS": [1, 2], "AccX": [1.0, 2.0, 3.0]})


# ---------------------------------------------------------------- format detection


def test_detection_from_content(shared_data: Path, written_bin: tuple[Path, dict], tmp_path: Path) -> None:
    for name in ULOGS:
        assert detect_format(ulog_path(shared_data, name)) == "ulog"
    for name in TLOGS:
        assert detect_format(shared_data / "mavlink" / name) == "tlog"
    path, _ = written_bin
    assert detect_format(path) == "dataflash"
    # names mislead, content decides
    disguised = tmp_path / "flight.tlog"
    disguised.write_bytes(path.read_bytes())
    assert read_flight_log(disguised)[0] == "dataflash"
    ulog_as_bin = tmp_path / "log.bin"
    ulog_as_bin.write_bytes(ulog_path(shared_data, "sample_px4_events.ulg").read_bytes())
    fmt, log = read_flight_log(ulog_as_bin)
    assert fmt == "ulog" and len(log.streams["base"]) == 7783
    fmt, log = read_flight_log(shared_data / "mavlink" / "small.tlog")
    assert fmt == "tlog" and log.counts.crc_failures == 4 and not log.streams


@pytest.mark.parametrize("case", ["jpeg", "empty", "devnull", "text"])
def test_not_a_log_is_refused_naming_the_file(case: str, tmp_path: Path) -> None:
    if case == "devnull":
        path = Path("/dev/null")
    else:
        path = tmp_path / f"{case}.tlog"
        path.write_bytes({"jpeg": JPEG, "empty": b"", "text": b"time,ax,ay,az\n0,1,2,3\n" * 50}[case])
    with pytest.raises(NotAFlightLog) as err:
        read_flight_log(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}: {NOT_A_LOG}") and "\n" not in msg
    assert ("empty file" in msg) == (case in ("empty", "devnull"))
    with pytest.raises(NotAFlightLog, match="<bytes>: not a MAVLink tlog"):
        detect_format(JPEG)
    with pytest.raises(TelemetryError, match="is a directory"):
        detect_format(tmp_path)


# ---------------------------------------------------------------- mapping


def test_mapping_validation_one_line_errors() -> None:
    with pytest.raises(TelemetryConfigError, match="expected three field names"):
        SensorSource("IMU", ("AccX", "AccY"))  # type: ignore[arg-type]
    with pytest.raises(TelemetryConfigError, match="the three fields must differ"):
        SensorSource("IMU", ("AccX", "AccX", "AccZ"))
    with pytest.raises(TelemetryConfigError, match="instance must be an integer 0..255"):
        SensorSource("IMU", ("AccX", "AccY", "AccZ"), instance=-1)
    with pytest.raises(TelemetryConfigError, match="scale must be finite and non-zero"):
        SensorSource("IMU", ("AccX", "AccY", "AccZ"), scale=0.0)
    with pytest.raises(TelemetryConfigError, match="named twice"):
        check_streams([OnboardImu.ardupilot_imu("base", 0), OnboardImu.ardupilot_imu("base", 1)])
    with pytest.raises(TelemetryConfigError, match=r"reads IMU\[0\], as 'base' does"):
        check_streams([OnboardImu.ardupilot_imu("base", 0), OnboardImu.ardupilot_imu("payload", 0)])
    where = "flight.toml [imu.payload.dataflash]"
    assert onboard_imu_from_table("payload", {"preset": "ardupilot_imu", "instance": 1}) == \
        OnboardImu.ardupilot_imu("payload", 1)
    t = onboard_imu_from_table("base", {"topic": "sensor_accel", "accel_fields": ["x", "y", "z"],
                                        "gyro_topic": "sensor_gyro", "gyro_fields": ["x", "y", "z"],
                                        "time_field": "timestamp_sample", "instance": 2})
    assert t == OnboardImu.px4_sensor_accel_gyro("base", 2) and not t.combined
    for table, pattern in (({"presett": "ardupilot_imu"}, "unknown key 'presett' \\(did you mean 'preset'\\?\\)"),
                           ({"preset": "ardupilot_im"},
                            "unknown preset 'ardupilot_im' \\(did you mean 'ardupilot_imu'"),
                           ({}, "give a preset or a topic"),
                           ({"preset": "ardupilot_imu", "instance": "1"}, "instance must be an integer"),
                           ({"topic": "IMU", "accel_fields": ["AccX"]}, "accel_fields must be three field names")):
        with pytest.raises(TelemetryConfigError, match=f"^{re.escape(where)}: {pattern}"):
            onboard_imu_from_table("payload", table, where)


# ---------------------------------------------------------------- airframe motion


@pytest.mark.parametrize("name", sorted(ULOGS))
def test_airframe_motion_from_real_ulogs(shared_data: Path, name: str) -> None:
    path = ulog_path(shared_data, name)
    ref = ULog(str(path), ["sensor_combined"]).get_dataset("sensor_combined").data
    z_frd = ref["accelerometer_m_s2[2]"].astype(np.float64)
    for rate in (None, 200.0, 100.0, 50.0):
        m = airframe_motion_from_log(path, rate)
        expect = 250.0 if rate is None else rate
        assert m.rate_hz == expect and m.native_rate_hz == 250.0
        np.testing.assert_allclose(np.diff(m.time_s), 1.0 / expect, rtol=1e-9)
        assert m.specific_force.shape == m.angular_rate.shape == (len(m), 3)
        assert len(m) == pytest.approx(m.duration_s * expect + 1, abs=1)
        # FRD → Z up: at (mostly) rest Z reads +g, PX4's z read −g
        assert m.specific_force[:, 2].mean() == pytest.approx(-z_frd.mean(), abs=0.02)
        assert 9.5 < m.specific_force[:, 2].mean() < 9.9
        assert m.angular_acceleration().shape == (len(m), 3)
    assert m.bridged_gaps == (8 if name == "sample.ulg" else 0)


def test_airframe_motion_exact_on_a_uniform_log_and_frame(shared_data: Path) -> None:
    path = ulog_path(shared_data, "sample_px4_events.ulg")  # steps exactly 4000 µs: the grid is the samples
    s = read_ulog(path).streams["base"]
    m = airframe_motion(s)
    np.testing.assert_allclose(m.time_s, s.time_s, rtol=0, atol=1e-9)
    # the grid times t0 + k / 250 differ from the logged ones by float rounding only (< 1e-9 s)
    np.testing.assert_allclose(m.specific_force, s.accel * [1.0, -1.0, -1.0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(m.angular_rate, s.gyro * [1.0, -1.0, -1.0], rtol=0, atol=1e-12)
    assert np.linalg.det(FRD_TO_ISOLATOR) == 1.0
    with pytest.raises(TelemetryError, match="proper 3 × 3 rotation"):
        airframe_motion(s, rotation=np.diag([1.0, 1.0, -1.0]))


def test_airframe_resampling_keeps_the_band_and_removes_what_would_alias() -> None:
    fs, n = 250.0, 5000
    rng = np.random.default_rng(3)
    t = np.arange(n) / fs + rng.uniform(-20e-6, 20e-6, n)  # timestamp jitter
    sig = np.sin(2 * np.pi * 8.0 * t)
    alias = 0.5 * np.sin(2 * np.pi * 96.0 * t)  # would fold to 4 Hz at 50 Hz
    acc = np.column_stack([sig + alias, 0 * t, 9.81 + 0 * t])
    s = build_stream("base", 1, 0, t, t, acc, np.zeros((n, 3)))
    m = airframe_motion(s, 50.0, rotation=np.eye(3))
    x = m.specific_force[50:-50, 0]
    tt = m.time_s[50:-50]
    basis = np.column_stack([np.sin(2 * np.pi * f * tt + p) for f in (8.0, 4.0) for p in (0.0, np.pi / 2)])
    coef = np.linalg.lstsq(basis, x, rcond=None)[0]
    assert np.hypot(coef[0], coef[1]) == pytest.approx(1.0, abs=0.02)  # 8 Hz kept
    assert np.hypot(coef[2], coef[3]) < 0.01  # 96 Hz removed, not folded to 4 Hz
    assert np.abs(m.specific_force[:, 2] - 9.81).max() < 1e-6  # gravity does not ring at the ends


# ---------------------------------------------------------------- the replay consumes onboard streams unchanged


def test_dataflash_replay_names_the_broken_leg(tmp_path: Path) -> None:
    from bench.faults import LegFault
    from bench.sim.flight import FlightSimConfig, simulate_flight, write_flight_tlog
    from procedures.flight_file import load_flight
    from procedures.flight_replay import analyse_log

    flight = load_flight()
    fault = LegFault.stiffness_fault(3, 0.0, 5.0)
    sim = simulate_flight(flight.spec, FlightSimConfig(duration_s=14.0, seed=31, faults=(fault,)))
    bin_path = tmp_path / "flight.bin"
    t0 = float(min(sim.base.stamp_s[0], sim.payload.stamp_s[0]))
    write_imu_log(bin_path, {0: (sim.base.stamp_s - t0, sim.base.accel, sim.base.gyro),
                             1: (sim.payload.stamp_s - t0, sim.payload.accel, sim.payload.gyro)},
                  start_us=int(round(t0 * 1e6)))
    fmt, log = read_flight_log(bin_path)
    assert fmt == "dataflash" and len(log.streams["base"]) == sim.base.time_s.size
    a = analyse_log(log, flight, with_tracks=False)
    assert a.result is not None
    assert (a.result.final.state, a.result.final.leg) == ("leg_broken", 3)
    first = next(e for e in a.result.events if e.state != "intact")
    assert first.leg == 3 and 5.0 <= first.t_s <= 10.0
    js = a.to_json()
    assert js["counts"]["format"] == "dataflash" and js["streams"]["payload"]["imu_id"] == 1
    tlog = tmp_path / "flight.tlog"
    write_flight_tlog(sim, tlog)
    fmt, tl = read_flight_log(tlog, flight.selection)
    b = analyse_log(tl, flight, with_tracks=False)
    assert fmt == "tlog" and b.result is not None and b.result.final.leg == 3


def test_real_ulog_with_an_added_payload_instance(shared_data: Path, tmp_path: Path) -> None:
    path = ulog_path(shared_data, "sample_px4_events.ulg")
    base = read_ulog(path).streams["base"]
    rot = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    pay_acc, pay_gyr = 0.7 * base.accel @ rot.T, base.gyro @ rot.T
    out = tmp_path / "with_payload.ulg"
    assert add_imu_instance(path, out, base.time_s, pay_acc, pay_gyr) == len(base)
    fmt, log = read_flight_log(out)  # default: sensor_combined[0] = base, [1] = payload
    assert fmt == "ulog" and log.missing(("base", "payload")) == ()
    np.testing.assert_array_equal(log.streams["base"].accel, base.accel)
    p = log.streams["payload"]
    np.testing.assert_array_equal(p.time_s, base.time_s)
    np.testing.assert_array_equal(p.accel, pay_acc.astype(np.float32).astype(np.float64))
    np.testing.assert_array_equal(p.gyro, pay_gyr.astype(np.float32).astype(np.float64))
    assert p.imu_id == 1
    before, after = ULog(str(path)), ULog(str(out))  # every other topic survives the copy
    assert {(d.name, d.multi_id): len(d.data["timestamp"]) for d in after.data_list} == {
        **{(d.name, d.multi_id): len(d.data["timestamp"]) for d in before.data_list}, ("sensor_combined", 1): len(base)}
    with pytest.raises(TelemetryConfigError, match=r"already has sensor_combined\[1\]"):
        add_imu_instance(out, tmp_path / "again.ulg", base.time_s, pay_acc, pay_gyr)
    with pytest.raises(TelemetryConfigError, match="no vehicle_imu_payload topic"):
        add_imu_instance(path, tmp_path / "x.ulg", base.time_s, pay_acc, pay_gyr, topic="vehicle_imu_payload")


def test_ulog_replay_names_the_broken_leg(shared_data: Path, tmp_path: Path) -> None:
    """A simulated flight's two IMUs added to a real ULog as sensor_combined instances 1 and 2."""
    from bench.faults import LegFault
    from bench.sim.flight import FlightSimConfig, simulate_flight
    from procedures.flight_file import load_flight
    from procedures.flight_replay import analyse_log

    flight = load_flight()
    sim = simulate_flight(flight.spec, FlightSimConfig(duration_s=14.0, seed=52,
                                                       faults=(LegFault.stiffness_fault(5, 0.0, 5.0),)))
    t0 = float(min(sim.base.stamp_s[0], sim.payload.stamp_s[0])) - 2.0  # the flight starts 2 s into the log
    one, two = tmp_path / "one.ulg", tmp_path / "two.ulg"
    add_imu_instance(ulog_path(shared_data, "sample_px4_events.ulg"), one, sim.base.stamp_s - t0, sim.base.accel,
                     sim.base.gyro, instance=1)
    add_imu_instance(one, two, sim.payload.stamp_s - t0, sim.payload.accel, sim.payload.gyro, instance=2)
    onboard = OnboardSelection(ulog=(OnboardImu.px4_sensor_combined("base", 1),
                                     OnboardImu.px4_sensor_combined("payload", 2)))
    fmt, log = read_flight_log(two, onboard=onboard)
    assert fmt == "ulog" and len(log.streams["payload"]) == sim.payload.time_s.size
    a = analyse_log(log, flight, with_tracks=False)
    assert a.result is not None and (a.result.final.state, a.result.final.leg) == ("leg_broken", 5)
    first = next(e for e in a.result.events if e.state != "intact")
    assert first.leg == 5 and 7.0 <= first.t_s <= 12.0  # fault at 5 s of the flight = 7 s of the log


def test_airframe_motion_from_a_dataflash_log_and_not_from_a_tlog(written_bin: tuple[Path, dict],
                                                                   shared_data: Path) -> None:
    path, imus = written_bin
    m = airframe_motion_from_log(path)
    t, acc, gyr = imus[0]
    assert m.rate_hz == 400.0 and len(m) == t.size
    np.testing.assert_allclose(m.specific_force, acc.astype(np.float32) * [1.0, -1.0, -1.0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(m.angular_rate, gyr.astype(np.float32) * [1.0, -1.0, -1.0], rtol=0, atol=1e-9)
    with pytest.raises(TelemetryError, match="a MAVLink tlog; the airframe motion comes from an onboard log"):
        airframe_motion_from_log(shared_data / "mavlink" / "small.tlog")
