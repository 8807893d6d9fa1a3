"""Sessions on the simulated bench, recorded into MCAP: the must-show Tx sweep, faults, the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from scipy.signal import hilbert

from bench.config import load_bench_config
from bench.faults import parse_faults
from bench.recording import Recording, read_recording, verify_raw_frames
from bench.session import BenchSession, ExcitationRequest, SessionError, SessionResult
from drivers.can.protocol import parse_amplitude
from drivers.can.stream import SensorNode, decode_stream_frames
from ident.model.formulation import system_matrices
from ident.model.isolator_file import IsolatorSpec
from ident.model.modes import modal_analysis
from procedures.cli import main

SIM_BENCH = Path(__file__).resolve().parent.parent / "procedures" / "benches" / "sim.toml"


@pytest.fixture(scope="module")
def tx_sweep(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, SessionResult]:
    """The must-show run: a simulated Tx sweep from 1 to 100 Hz (12 oct/min, 0.05 g)."""
    out = tmp_path_factory.mktemp("sweep") / "tx.mcap"
    cfg = load_bench_config(SIM_BENCH)
    result = BenchSession(cfg, simulate=True, seed=1).run(
        ExcitationRequest("Tx", "sweep", 1.0, 100.0, 12.0, parse_amplitude("0.05g")), out)
    return out, result


def test_tx_sweep_opens_with_the_plain_mcap_reader(tx_sweep: tuple[Path, SessionResult]) -> None:
    path, result = tx_sweep
    assert not result.aborted and result.exit_code == 0
    topics: dict[str, int] = {}
    with path.open("rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        for _schema, channel, _message in reader.iter_messages():
            topics[channel.topic] = topics.get(channel.topic, 0) + 1
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    for name in ("base_1", "base_2", "payload_1", "payload_2"):
        assert topics[f"/sensors/{name}"] > 0
    assert topics["/can/frames"] > 0 and topics["/status/shaker"] > 50 and topics["/events"] >= 3
    md = meta["isobench"]
    assert md["isobench.kind"] == "bench-session"
    assert "[[sensors]]" in md["bench_config"] and "[geometry]" in md["isolator"]
    exc = json.loads(md["excitation"])
    assert (exc["axis"], exc["kind"], exc["from_hz"], exc["to_hz"], exc["rate_oct_per_min"]) == \
        ("Tx", "sweep", 1.0, 100.0, 12.0)
    sim = json.loads(md["sim"])
    assert sim["formulation"] == "rigid-body" and len(sim["leg_stiffness"]) == 8
    assert {s["name"] for s in json.loads(md["sensors"])} == {"base_1", "base_2", "payload_1", "payload_2"}
    assert json.loads(md["faults"]) == []


def test_tx_sweep_counters_are_complete(tx_sweep: tuple[Path, SessionResult]) -> None:
    path, result = tx_sweep
    rec = read_recording(path)
    assert set(rec.sensors) == {"base_1", "base_2", "payload_1", "payload_2"}
    for s in rec.sensors.values():
        assert s.counter[0] == 0 and np.array_equal(np.diff(s.counter), np.ones(s.counter.size - 1)), s.name
        assert s.lost == 0 and result.lost_samples[s.name] == 0
        assert s.counter.size > 0.9 * 1000 * result.bench_duration_s - 2000
        assert (s.gyro is not None) == s.name.endswith("_2")
    assert rec.summary.extent.truncated is False


def _peak_frequency(rec: Recording) -> float:
    """Drive frequency (shaker status) at which the payload/base Tx acceleration ratio peaks."""
    st = rec.status("shaker")
    base, pay = rec.sensors["base_1"], rec.sensors["payload_1"]
    assert base.accel is not None and pay.accel is not None
    env_b = np.abs(hilbert(base.accel[:, 0] - base.accel[:, 0].mean()))
    env_p = np.abs(hilbert(pay.accel[:, 0] - pay.accel[:, 0].mean()))
    f = np.interp(pay.time_s, st["time_s"], st["frequency_hz"])
    ratio = env_p / np.maximum(np.interp(pay.time_s, base.time_s, env_b), 1e-6)
    ok = (f > 2.0) & (f < 50.0)
    return float(f[ok][np.argmax(ratio[ok])])


def test_tx_sweep_payload_peaks_at_the_model_tx_mode(tx_sweep: tuple[Path, SessionResult],
                                                     paper_spec: IsolatorSpec) -> None:
    path, _ = tx_sweep
    tx_mode = modal_analysis(system_matrices(paper_spec.isolator)).by_dof("Tx").damped_hz
    assert tx_mode == pytest.approx(6.61, abs=0.01)
    assert _peak_frequency(read_recording(path)) == pytest.approx(tx_mode, rel=0.05)


def test_raw_frames_decode_again_to_the_recorded_blocks(tx_sweep: tuple[Path, SessionResult]) -> None:
    path, result = tx_sweep
    rec = read_recording(path)
    cfg = load_bench_config(SIM_BENCH)
    nodes = [SensorNode(s.name, s.node, s.gyro) for s in cfg.sensors]
    check = verify_raw_frames(rec, lambda frames: decode_stream_frames(frames, nodes))
    assert check.ok, check.mismatches
    assert check.frames == result.frames


def test_status_and_commands_are_recorded(tx_sweep: tuple[Path, SessionResult]) -> None:
    rec = read_recording(tx_sweep[0])
    st = rec.status("shaker")
    running = st["state"] == "RUNNING"
    assert running.sum() > 50 * 30 * 0.9                           # ≥ 50 Hz over the ~33 s sweep
    f = st["frequency_hz"][running]
    assert f[0] < 1.2 and f[-1] > 95 and np.all(np.diff(f) >= 0)
    assert np.allclose(st["amplitude"][running], 0.05, rtol=1e-6)
    names = [c.name for c in rec.commands if c.device == "shaker"]
    assert names[:3] == ["SET_ABORT_LIMITS", "ENABLE", "SINE_SWEEP"]
    kinds = [e.kind for e in rec.events]
    assert kinds[0] == "session-start" and "excitation-done" in kinds and kinds[-1] == "session-end"


def test_lost_and_corrupt_frames_are_counted_never_interpolated(tmp_path: Path) -> None:
    cfg = load_bench_config(SIM_BENCH)
    faults = parse_faults(["drop-frames:0.02", "corrupt-frames:0.01", "duplicate-frames:0.01",
                           "delay-frames:0.01:5ms", "degraded-leg:3:0.6"])
    out = tmp_path / "faults.mcap"
    result = BenchSession(cfg, simulate=True, faults=faults, seed=3).run(
        ExcitationRequest("Tz", "sweep", 5.0, 20.0, 60.0, parse_amplitude("0.05g"), ramp_s=0.1), out)
    assert not result.aborted
    rec = read_recording(out)
    for name, s in rec.sensors.items():
        assert result.lost_samples[name] > 0 and result.corrupt_frames[name] > 0
        assert result.duplicate_frames[name] > 0
        assert s.lost == result.lost_samples[name]
        assert np.all(np.diff(s.counter) >= 1)                  # gaps stay gaps
        assert s.counter[-1] + 1 - s.counter[0] == s.counter.size + s.lost
    sim = json.loads(rec.metadata["sim"])
    assert sim["leg_stiffness"][2] == pytest.approx(0.6 * sim["leg_stiffness"][0])
    assert "degraded-leg:3:0.6" in json.loads(rec.metadata["faults"])


def test_rotation_sweep_on_the_stage(tmp_path: Path) -> None:
    cfg = load_bench_config(SIM_BENCH)
    out = tmp_path / "ry.mcap"
    result = BenchSession(cfg, simulate=True).run(
        ExcitationRequest("Ry", "stepped", 2.0, 8.0, amplitude=parse_amplitude("0.5deg"), steps_per_octave=2,
                          dwell_s=0.3, settle_s=0.2, ramp_s=0.1), out)
    assert not result.aborted
    rec = read_recording(out)
    st = rec.status("stage")
    assert np.nanmax(np.abs(st["angle_y_deg"])) == pytest.approx(0.5, rel=0.05)
    gyro = rec.sensors["base_2"].gyro
    assert gyro is not None
    # base_2 is turned 90° about z: the base's y rotation appears on the sensor's −x axis
    assert np.abs(gyro[:, 0]).max() > 5 * np.abs(gyro[:, 1]).max()


def test_realtime_mode_runs_the_same_code(tmp_path: Path) -> None:
    cfg = load_bench_config(SIM_BENCH)
    result = BenchSession(cfg, simulate=True, realtime=True).run(
        ExcitationRequest("Tx", "sweep", 20.0, 40.0, 240.0, parse_amplitude("0.05g"), ramp_s=0.05),
        tmp_path / "rt.mcap")
    assert not result.aborted
    assert result.speedup == pytest.approx(1.0, rel=0.3)
    rec = read_recording(tmp_path / "rt.mcap")
    assert all(s.lost == 0 and s.counter.size > 200 for s in rec.sensors.values())


def test_bad_requests_are_one_line_errors() -> None:
    with pytest.raises(SessionError, match="rotations"):
        ExcitationRequest("Rx", amplitude=parse_amplitude("1g"))
    with pytest.raises(SessionError, match="axis"):
        ExcitationRequest("Qx")


# ---------------------------------------------------------------------------- CLI
def test_cli_sweep_and_abort(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cli.mcap"
    code = main(["bench", "sweep", "--axis", "Tz", "--from", "5", "--to", "10", "--rate", "60",
                 "--amplitude", "0.05g", "--sim", "--quiet", "-o", str(out)])
    assert code == 0 and out.is_file()
    assert "recorded" in capsys.readouterr().out
    code = main(["bench", "sweep", "--axis", "Tx", "--from", "5", "--to", "50", "--rate", "30", "--amplitude",
                 "0.05g", "--fault", "over-travel:1.5", "--quiet", "-o", str(tmp_path / "abort.mcap")])
    assert code == 3
    assert "OVER_TRAVEL" in capsys.readouterr().err
    rec = read_recording(tmp_path / "abort.mcap")
    assert any(e.kind == "aborted" and "OVER_TRAVEL" in e.message for e in rec.events)
    assert any(e.kind == "safety-trip" for e in rec.events)


@pytest.mark.parametrize("args, needle", [
    (["--amplitude", "0.5"], "amplitude '0.5'"),
    (["--amplitude", "0.5g"], "peak displacement"),
    (["--amplitude", "0.05g", "--fault", "broken-leg:x"], "leg must be a number"),
    (["--amplitude", "0.05g", "--fault", "silent:nobody"], "no device called"),
    (["--amplitude", "0.05g", "--bench", "missing.toml"], "missing.toml"),
])
def test_cli_bad_input_exits_2_with_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str],
                                             needle: str) -> None:
    code = main(["bench", "sweep", "--axis", "Tx", "--from", "1", "--to", "100", "--quiet",
                 "-o", str(tmp_path / "x.mcap"), *args])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert needle in err and len(err.splitlines()) == 1 and "Traceback" not in err


def test_saturated_sensor_raises_an_alarm_that_is_recorded(tmp_path: Path) -> None:
    cfg = load_bench_config(SIM_BENCH)
    out = tmp_path / "sat.mcap"
    result = BenchSession(cfg, simulate=True, faults=parse_faults(["saturate:payload_1"])).run(
        ExcitationRequest("Tx", "sweep", 5.0, 10.0, 120.0, parse_amplitude("0.05g"), ramp_s=0.1), out)
    assert not result.aborted                       # a WARNING alarm does not stop the run
    rec = read_recording(out)
    assert any(e.kind == "alarm" and "payload_1: SENSOR_SATURATION" in e.message for e in rec.events)
    sat = rec.sensors["payload_1"].accel
    assert sat is not None and np.all(np.abs(sat) >= 16 * 9.80665 * 0.999)
    assert rec.sensors["payload_2"].accel is not None and np.abs(rec.sensors["payload_2"].accel).max() < 20
