"""In-flight health on onboard logs and on real base motion (issue 13): replays of PX4 ULog and DataFlash logs
through the CLI, the flight TOML's onboard mapping, fleets chosen by content, detection at 200/100/50 Hz
on flights whose base motion is a real ULog's airframe IMU.  The full statistics are in
``benchmarks/bench_real_flights.py``.
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from bench.faults import LegFault
from bench.sim.flight import FlightSimConfig, ImuModel, simulate_flight
from bench.sim.flight_base import ASSUMPTIONS, BaseMotion, airframe_base_motion, base_motion_from_airframe
from drivers.onboard import airframe_motion_from_log, read_flight_log
from procedures.cli import main
from procedures.flight_file import analysis_band, load_flight
from procedures.flight_replay import NO_STREAM, diagnose_arrays

REPO = Path(__file__).resolve().parents[1]
PX4_FLIGHT = REPO / "procedures" / "flights" / "px4.toml"
ULOGS = ("sample.ulg", "sample_px4_events.ulg")


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def _ulog(shared_data: Path, name: str) -> Path:
    p = shared_data / "ulog" / name
    if not p.exists():
        pytest.skip(f"{p} absent")
    return p


# ------------------------------------------------------------------------------------ replays through the CLI


@pytest.mark.parametrize("name", ULOGS)
def test_ulog_replay_of_a_real_log_with_a_simulated_payload(capsys: pytest.CaptureFixture[str], shared_data: Path,
                                                              tmp_path: Path, name: str) -> None:
    src = _ulog(shared_data, name)
    out = tmp_path / "flight.ulg"
    code, o, _ = run(capsys, "health", "simulate", "--flight", str(PX4_FLIGHT), "--base-from", str(src),
                     "--duration", "16", "--fault", "broken-leg:6@6", "--format", "ulog", "--seed", "4", "-o", str(out))
    sim = json.loads(o)
    assert code == 0 and sim["format"] == "ulog" and sim["imu_rate_hz"] == 250.0
    assert sim["assumptions"] == list(ASSUMPTIONS) and "sensor_combined[0]" in sim["base_from"]
    renamed = tmp_path / "flight.dat"  # the format comes from the content, not the name
    renamed.write_bytes(out.read_bytes())
    code, o, _ = run(capsys, "health", "replay", str(renamed), "--flight", str(PX4_FLIGHT), "--json")
    f = json.loads(o)["flights"][0]
    assert code == 1 and f["counts"]["format"] == "ulog"
    assert (f["final"]["state"], f["final"]["leg"]) == ("leg_broken", 6)
    first = next(e for e in f["events"] if e["state"] != "intact")
    assert first["leg"] == 6 and 6.0 <= first["t_s"] <= 11.0
    base, pay = f["streams"]["base"], f["streams"]["payload"]
    assert base["imu_id"] == 0 and pay["imu_id"] == 1 and base["rate_hz"] == pytest.approx(250.0, rel=1e-3)


def test_dataflash_replay_through_the_cli(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out = tmp_path / "flight.bin"
    code, o, _ = run(capsys, "health", "simulate", "--duration", "14", "--fault", "broken-leg:2@5", "--imu-rate",
                     "100", "--format", "dataflash", "--seed", "7", "-o", str(out))
    assert code == 0 and json.loads(o)["imu_rate_hz"] == 100.0
    fmt, log = read_flight_log(out)
    assert fmt == "dataflash" and log.streams["payload"].rate_hz == pytest.approx(100.0, rel=1e-3)
    from pymavlink import DFReader  # pymavlink's own reader sees the same IMU records

    df = DFReader.DFReader_binary(str(out))
    n = 0
    while df.recv_match(type="IMU") is not None:
        n += 1
    assert n == len(log.streams["base"]) + len(log.streams["payload"])
    code, o, _ = run(capsys, "health", "replay", str(out), "--json")
    f = json.loads(o)["flights"][0]
    assert code == 1 and f["counts"]["format"] == "dataflash"
    assert (f["final"]["state"], f["final"]["leg"]) == ("leg_broken", 2)
    first = next(e for e in f["events"] if e["state"] != "intact")
    assert first["leg"] == 2 and 5.0 <= first["t_s"] <= 11.0


def test_missing_onboard_stream_names_the_topic(capsys: pytest.CaptureFixture[str], shared_data: Path) -> None:
    src = _ulog(shared_data, "sample.ulg")  # only the airframe IMU: no payload stream
    code, o, _ = run(capsys, "health", "replay", str(src), "--flight", str(PX4_FLIGHT), "--json")
    f = json.loads(o)["flights"][0]
    assert code == 3 and f["final"]["state"] == "unknown"  # nothing could be decided: exit 3 (docs/contracts.md)
    assert f["finding"].startswith(NO_STREAM) and "payload: PX4 ULog sensor_combined[1]" in f["finding"]


def test_fleet_picks_logs_by_content(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    d = tmp_path / "fleet"
    (d / "sub").mkdir(parents=True)
    for name, fmt, fault in (("a.log", "tlog", "broken-leg:4@4"), ("sub/b", "dataflash", "")):
        argv = ["health", "simulate", "--duration", "10", "--format", fmt, "--seed", "3", "-o", str(d / name)]
        assert run(capsys, *argv, *(["--fault", fault] if fault else []))[0] == 0
    (d / "notes.tlog").write_text("not a log\n")
    code, o, _ = run(capsys, "health", "fleet", str(d), "--json")
    js = json.loads(o)
    assert [Path(f["file"]).name for f in js["flights"]] == ["a.log", "b"]
    assert code == 1 and js["summary"] == {"leg_broken 4": 1, "intact": 1}
    code, _, err = run(capsys, "health", "fleet", str(d / "sub" / "nothing"), "--json")
    assert code == 2 and err.count("\n") == 1


def test_onboard_mapping_in_the_flight_file(tmp_path: Path) -> None:
    fl = load_flight(PX4_FLIGHT)
    assert [s.accel.label for s in fl.onboard.ulog] == ["sensor_combined[0]", "sensor_combined[1]"]
    assert [s.accel.label for s in fl.onboard.dataflash] == ["IMU[0]", "IMU[1]"]
    np.testing.assert_array_equal(fl.geometry["base"].orientation, np.diag([1.0, -1.0, -1.0]))
    default = load_flight()  # the default file: sensor_combined / IMU instances 0 and 1
    assert [s.name for s in default.onboard.ulog] == ["base", "payload"]
    text = PX4_FLIGHT.read_text().replace("instance = 1\n[imu.payload.dataflash]",
                                          "instnace = 1\n[imu.payload.dataflash]")
    text = text.replace('file = "../isolators/paper.toml"', f'file = "{REPO / "procedures/isolators/paper.toml"}"')
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    from ident.errors import InputError

    with pytest.raises(InputError, match=r"imu.payload.ulog.*'instnace'.*'instance'"):
        load_flight(bad)
    bad.write_text(text.replace("instnace = 1", "instance = 0"))
    with pytest.raises(InputError, match="sensor_combined"):  # base and payload on the same instance
        load_flight(bad)


def test_analysis_band_follows_the_rate() -> None:
    assert analysis_band((2.0, 40.0), 200.0) == (2.0, 40.0)
    assert analysis_band((2.0, 40.0), 100.0) == (2.0, 40.0)
    assert analysis_band((2.0, 40.0), 50.0) == (2.0, 20.0)


# ---------------------------------------------------------------------------------------- real base motion


def test_base_motion_from_a_real_log_is_consistent(shared_data: Path) -> None:
    src = _ulog(shared_data, "sample.ulg")
    motion = airframe_motion_from_log(src, 600.0)
    base = base_motion_from_airframe(motion, 6001, start_s=10.0)
    dt = 1.0 / 600.0
    from scipy.signal import butter, sosfiltfilt

    # the three arrays are derivatives of one another: below 30 Hz (where central differences at 600 Hz
    # are exact to 1 %) the differences of one equal the next; filtering commutes with differentiation
    low = butter(6, 30.0, fs=600.0, output="sos")
    for lo, hi in ((base.twist, base.rate), (base.rate, base.accel)):
        d = np.gradient(sosfiltfilt(low, lo, axis=0), dt, axis=0)[600:-600]
        ref = sosfiltfilt(low, hi, axis=0)[600:-600]
        assert np.all(np.abs(d - ref).max(axis=0) <= 0.02 * np.abs(ref).max(axis=0))
    # in the monitor's band the base acceleration and rotation rate are the log's, gravity and bias removed
    sos = butter(4, [2.0, 40.0], "bandpass", fs=600.0, output="sos")
    i0 = int(round(10.0 * 600.0))
    for ours, log in ((base.accel[:, :3], motion.specific_force[i0:i0 + 6001]),
                      (base.rate[:, 3:], motion.angular_rate[i0:i0 + 6001])):
        a, b = sosfiltfilt(sos, ours, axis=0)[900:-900], sosfiltfilt(sos, log, axis=0)[900:-900]
        assert np.abs(a - b).max() <= 1e-3 * np.abs(b).max() + 1e-9
    assert base.log_start_s == pytest.approx(motion.time_s[0] + 10.0) and base.assumptions == ASSUMPTIONS
    with pytest.raises(Exception, match="the flight needs"):
        airframe_base_motion(src, 600.0, duration_s=500.0)


FAULT_S = 3.0  # in flight on both logs (sample.ulg's vehicle flies from log time ≈ 2 s to ≈ 7 s only)
CASES = {"broken": ((LegFault.stiffness_fault(3, 0.0, FAULT_S),), ("leg_broken", 3)),
         "degraded": ((LegFault.stiffness_fault(7, 0.6, FAULT_S),), ("leg_degraded", 7)),
         "intact": ((), ("intact", None))}


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("name", ULOGS)
@pytest.mark.parametrize("rate", [200.0, pytest.param(100.0, marks=pytest.mark.slow),
                                  pytest.param(50.0, marks=pytest.mark.slow)])
def test_detection_on_real_base_motion(shared_data: Path, name: str, rate: float, case: str) -> None:
    """A broken leg and a leg at 60 % named with their stiffness fraction, an intact flight without alarm, on a
    real log's vibration (on sample.ulg the vehicle lands at ≈ 7 s: the state found in flight is kept)."""
    src = _ulog(shared_data, name)
    flight = load_flight()
    base = _base_30s(str(src))
    imu = ImuModel(rate_hz=rate)
    faults, want = CASES[case]
    cfg = FlightSimConfig(duration_s=30.0, faults=faults, seed=11, base_imu=imu, payload_imu=imu, clock_ppm=0.0)
    result, _ = diagnose_arrays(simulate_flight(flight.spec, cfg, base=base), flight)
    assert (result.final.state, result.final.leg) == want
    alarms = {(e.state, e.leg) for e in result.events if e.state != "intact"}
    assert alarms == (set() if case == "intact" else {want})  # never another leg or state on the way
    sev = result.severity
    if case == "intact":
        assert sev is None
    else:
        truth = 0.6 if case == "degraded" else 0.0
        assert sev is not None and sev.leg == want[1] and abs(sev.fraction - truth) <= 0.1
        assert sev.interval[0] <= sev.fraction <= sev.interval[1]


@lru_cache(maxsize=2)
def _ground(path: str) -> BaseMotion:
    """40 s of a log from log time 20 s (sample.ulg: the vehicle on the ground, base ≈ 0.01 m/s² RMS)."""
    return base_motion_from_airframe(airframe_motion_from_log(path, 600.0), int(40.0 * 600) + 1, start_s=20.0)


@pytest.mark.slow
@pytest.mark.parametrize("rate", [200.0, 100.0])
def test_quiet_ground_gives_no_evidence(shared_data: Path, rate: float) -> None:
    """sample.ulg on the ground: the excitation gate leaves the small-change hypotheses without evidence, so
    the intact flight stays intact; without the gate the same flight raises a false alarm at 200 Hz."""
    import dataclasses

    src = _ulog(shared_data, "sample.ulg")
    base = _ground(str(src))
    flight = load_flight()
    imu = ImuModel(rate_hz=rate)
    cfg = FlightSimConfig(duration_s=40.0, seed=1, base_imu=imu, payload_imu=imu, clock_ppm=0.0)
    sim = simulate_flight(flight.spec, cfg, base=base)
    res, _ = diagnose_arrays(sim, flight)
    assert res.events == () and res.final.state == "intact"
    soft = [j for j, h in enumerate(res.hypotheses) if h.state in ("leg_degraded", "leg_degrading")]
    assert res.gated[:, soft].mean() > 0.95
    if rate == 200.0:
        ungated = dataclasses.replace(flight, health=dataclasses.replace(flight.health, min_separation=0.0))
        off, _ = diagnose_arrays(sim, ungated)
        assert off.alarms > 0


@lru_cache(maxsize=2)
def _base_30s(path: str) -> BaseMotion:
    return airframe_base_motion(path, 600.0, duration_s=30.0)


@pytest.mark.slow
def test_rotation_dominated_vibration_gives_an_honest_fraction(shared_data: Path) -> None:
    """sample_px4_events.ulg shakes the base mostly in rotation, above the isolator's modes: at 100 Hz a leg at
    60 % reads within 0.03 of 0.6 and its interval covers 0.6 (with a central-difference angular acceleration
    and the hold's sinc² left in, this flight read 0.678, interval 0.622–0.735)."""
    src = _ulog(shared_data, "sample_px4_events.ulg")
    flight = load_flight()
    imu = ImuModel(rate_hz=100.0)
    cfg = FlightSimConfig(duration_s=30.0, faults=(LegFault.stiffness_fault(4, 0.6, FAULT_S),), seed=3,
                          base_imu=imu, payload_imu=imu, clock_ppm=0.0)
    result, _ = diagnose_arrays(simulate_flight(flight.spec, cfg, base=_base_30s(str(src))), flight)
    sev = result.severity
    assert (result.final.state, result.final.leg) == ("leg_degraded", 4)
    assert sev is not None and sev.leg == 4
    assert abs(sev.fraction - 0.6) <= 0.03
    assert sev.interval[0] <= 0.6 <= sev.interval[1]
