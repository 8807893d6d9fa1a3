"""Device clients back to back with the simulated devices on a python-can virtual bus.

The same tests run against real devices with ``--hardware`` (``hardware`` marker; the bench file is
taken from ``ISOBENCH_BENCH``).
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator
from dataclasses import dataclass

import can
import pytest

from bench.config import BenchConfig, load_bench_config
from bench.faults import parse_faults
from bench.sim.clock import VirtualClock
from bench.sim.devices import SimulatedBench
from drivers.can import (
    BusConfig,
    CanNetwork,
    CommandRejected,
    CommandTimeout,
    DeviceClosed,
    HeartbeatLost,
    InvalidSetpoint,
    RotaryStage,
    ShakerController,
    open_bus,
)
from drivers.can.errors import BusError
from drivers.can.stream import SensorNode, SensorStream
from ident.model.isolator_file import IsolatorSpec

SIM_BENCH = "procedures/benches/sim.toml"


@dataclass
class Rig:
    config: BenchConfig
    sim: SimulatedBench
    clock: VirtualClock
    net: CanNetwork
    shaker: ShakerController
    stage: RotaryStage


def make_rig(paper_spec: IsolatorSpec, faults: tuple[str, ...] = ()) -> Rig:
    cfg = load_bench_config(SIM_BENCH)
    channel = f"clients-{uuid.uuid4().hex[:8]}"
    sim = SimulatedBench(cfg, paper_spec.isolator, parse_faults(faults), channel=channel)
    clock = VirtualClock(0.02)
    clock.add_ticker(sim.advance_to)
    net = CanNetwork(open_bus(BusConfig(channel=channel)), clock, owns_bus=True)
    return Rig(cfg, sim, clock, net, ShakerController(net, ack_timeout_s=0.05, retries=1), RotaryStage(net))


@pytest.fixture
def rig(paper_spec: IsolatorSpec) -> Iterator[Rig]:
    r = make_rig(paper_spec)
    yield r
    r.net.close()
    r.sim.close()


def test_ack_nack_with_reasons(rig: Rig) -> None:
    sh = rig.shaker
    with pytest.raises(CommandRejected) as exc:
        sh.sine_sweep("Tx", 1, 100, 2, "0.1g")
    assert exc.value.reason == "NOT_ENABLED"
    ack = sh.enable()
    assert ack.command == "ENABLE" and ack.time_s > 0
    with pytest.raises(CommandRejected) as exc:
        sh.sine_sweep("Tx", 1, 5000, 2, "0.1g")
    assert exc.value.reason == "OUT_OF_RANGE" and exc.value.detail == pytest.approx(5000)
    assert "rejected: OUT_OF_RANGE" in str(exc.value) and "\n" not in str(exc.value)
    sh.sine_sweep("Tx", 5, 10, 60, "0.05g", ramp_s=0.1)
    with pytest.raises(CommandRejected) as exc:
        sh.sine_sweep("Tx", 5, 10, 60, "0.05g")
    assert exc.value.reason == "BUSY"
    with pytest.raises(CommandRejected) as exc:
        rig.stage.sine_sweep("Rx", 1, 2, 60, 0.5)
    assert exc.value.reason == "NOT_ENABLED"


def test_a_command_without_a_handler_is_unknown(rig: Rig) -> None:
    """Each simulated device answers from its own command table: the stage has no random drive, and a
    number that names no command is unknown to every device."""
    for client, command in ((rig.stage, "RANDOM"), (rig.stage, "PSD_POINT"), (rig.shaker, 11)):
        with pytest.raises(CommandRejected) as exc:
            client.command(command)  # type: ignore[arg-type]
        assert exc.value.reason == "UNKNOWN_COMMAND"
    assert rig.shaker.ping().command == "PING" and rig.stage.ping().command == "PING"


def test_local_validation_never_reaches_the_bus(rig: Rig) -> None:
    sent = rig.net.frames_sent
    with pytest.raises(InvalidSetpoint):
        rig.shaker.sine_sweep("Rx", 1, 10, 2, "0.1g")
    with pytest.raises(InvalidSetpoint):
        rig.shaker.sine_sweep("Tx", 1, 10, 2, "1deg")
    with pytest.raises(InvalidSetpoint):
        rig.stage.sine_sweep("Rx", 1, 10, 2, "0.1g")
    with pytest.raises(InvalidSetpoint):
        rig.shaker.sine_sweep("Tx", -1, 10, 2, "0.1g")
    assert rig.net.frames_sent == sent


def test_sweep_status_carries_the_drive_at_50_hz_or_more(rig: Rig) -> None:
    sh = rig.shaker
    seen: list[tuple[float, dict[str, object]]] = []
    sh.add_status_listener(lambda dev, t, f: seen.append((t, f)))
    sh.enable()
    sh.sine_sweep("Tz", 2, 8, 120, "0.05g", ramp_s=0.1)
    rig.net.run_for(0.6)
    run = [(t, f) for t, f in seen if f["state"] == "RUNNING"]
    assert len(run) >= 20
    times = [t for t, _ in run]
    assert max(b - a for a, b in zip(times, times[1:], strict=False)) <= 0.02 + 1e-9   # ≥ 50 Hz
    freqs = [float(f["frequency_hz"]) for _, f in run]  # type: ignore[arg-type]
    assert freqs == sorted(freqs) and 2.0 <= freqs[0] < freqs[-1] <= 8.0
    assert all(f["axis"] == "Tz" and f["amplitude"] == pytest.approx(0.05, rel=1e-6) for _, f in run[2:-2])
    assert sh.wait_state(["DONE"], 3.0)


def test_stage_sweep_reports_angles(rig: Rig) -> None:
    st = rig.stage
    st.enable()
    st.sine_sweep("Ry", 1, 2, 60, "0.5deg", ramp_s=0.1)
    peak = 0.0
    for _ in range(40):
        rig.net.run_for(0.02)
        peak = max(peak, abs(float(st.status.get("angle_y_deg", 0.0))))
        assert st.status.get("angle_x_deg", 0.0) == 0.0
    assert 0.3 < peak <= 0.5 + 1e-6
    st.stop(0.1)
    assert st.wait_state(["DONE"], 1.0)


def test_random_uploads_the_psd_then_runs(rig: Rig) -> None:
    sh = rig.shaker
    sh.enable()
    before = len(rig.sim.shaker.received)  # type: ignore[union-attr]
    sh.random("Tx", [20, 100, 500], [0.001, 0.002, 0.001], duration_s=1.0, ramp_s=0.1)
    got = [s["Command"] for _, s in rig.sim.shaker.received[before:]]  # type: ignore[union-attr]
    assert got == ["PSD_POINT"] * 3 + ["RANDOM"]
    assert sh.wait_state(["RUNNING"], 0.5)
    assert sh.status["profile"] == "RANDOM"


def test_retry_with_the_same_sequence_number_executes_once(rig: Rig) -> None:
    codec = rig.net.codec
    frame = codec.encode("SHAKER_CMD", {"Seq": 99, "Command": "ENABLE"})
    acks: list[can.Message] = []
    rig.net.subscribe([codec.frame_id("SHAKER_ACK")], lambda frames, now: acks.extend(frames))
    n0 = len(rig.sim.shaker.received)  # type: ignore[union-attr]
    rig.net.send(frame)
    rig.net.run_for(0.01)
    rig.net.send(codec.encode("SHAKER_CMD", {"Seq": 99, "Command": "ENABLE"}))
    rig.net.run_for(0.01)
    assert len(rig.sim.shaker.received) - n0 == 1  # type: ignore[union-attr]
    assert [codec.decode(a).signals["Seq"] for a in acks] == [99, 99]


def test_timeout_when_the_device_is_silent(paper_spec: IsolatorSpec) -> None:
    r = make_rig(paper_spec, ("silent:shaker",))
    try:
        t0 = r.clock.now()
        with pytest.raises(CommandTimeout) as exc:
            r.shaker.enable()
        assert exc.value.device == "shaker" and "2 attempts" in str(exc.value)
        assert r.clock.now() - t0 == pytest.approx(2 * 0.05, abs=0.01)
        with pytest.raises(HeartbeatLost):
            r.shaker.wait_heartbeat(0.2)
        r.stage.wait_heartbeat(0.2)   # the stage still answers
    finally:
        r.net.close()
        r.sim.close()


def test_heartbeat_loss_is_detected(paper_spec: IsolatorSpec) -> None:
    r = make_rig(paper_spec, ("no-heartbeat:stage@0.3",))
    try:
        r.stage.wait_heartbeat(0.2)
        r.stage.check_heartbeat()
        r.net.run_for(0.2)
        r.stage.check_heartbeat()
        r.net.run_for(0.3)
        with pytest.raises(HeartbeatLost) as exc:
            r.stage.check_heartbeat()
        assert "stage: heartbeat lost" in str(exc.value)
        r.stage.ping()           # it still answers commands
    finally:
        r.net.close()
        r.sim.close()


def test_clients_are_context_managers_with_idempotent_close(paper_spec: IsolatorSpec) -> None:
    r = make_rig(paper_spec)
    with r.net, r.shaker as sh, SensorStream(r.net, [SensorNode("base_1", 1)]) as stream:
        sh.ping()
        stream.start()
        r.net.run_for(0.1)
        assert stream.stats["base_1"].samples > 50
    sh.close()
    stream.close()
    r.net.close()
    with pytest.raises(DeviceClosed):
        sh.ping()
    r.sim.close()
    r.sim.close()


def test_bad_bus_configuration_is_one_line() -> None:
    with pytest.raises(BusError) as exc:
        open_bus(BusConfig(interface="no-such-interface", channel="x"))
    assert "no-such-interface" in str(exc.value) and "\n" not in str(exc.value)


@pytest.mark.hardware
def test_real_bench_answers() -> None:
    """Against the real bench: every device answers a PING and sends heartbeats."""
    cfg = load_bench_config(os.environ.get("ISOBENCH_BENCH", SIM_BENCH))
    with CanNetwork(open_bus(cfg.bus), owns_bus=True) as net:
        shaker = ShakerController(net)
        shaker.wait_heartbeat(1.0)
        shaker.ping()
        stage = RotaryStage(net)
        stage.wait_heartbeat(1.0)
        stage.ping()


def test_network_rebases_foreign_timestamps_to_bench_time() -> None:
    """A real interface stamps frames on its own clock; recordings need bench time."""
    channel = f"rebase-{uuid.uuid4().hex[:8]}"
    tx = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    clock = VirtualClock(0.01)
    net = CanNetwork(open_bus(BusConfig(channel=channel)), clock, owns_bus=True, rebase_timestamps=True)
    got: list[float] = []
    net.subscribe([0x701], lambda frames, now: got.extend(m.timestamp for m in frames))
    epoch = 1.7e9
    clock.advance_to(2.0)
    for dt in (0.0, 0.05):
        tx.send(can.Message(arbitration_id=0x701, data=bytes(8), is_fd=True, is_extended_id=False,
                            timestamp=epoch + dt))
    net.poll(0.0)
    assert got[1] - got[0] == pytest.approx(0.05) and got[1] == pytest.approx(2.0)
    tx.shutdown()
    net.close()


@pytest.mark.hardware
def test_real_sensor_nodes_stream_without_loss() -> None:
    """Against the real bench: every configured node streams one second with complete counters."""
    cfg = load_bench_config(os.environ.get("ISOBENCH_BENCH", SIM_BENCH))
    with CanNetwork(open_bus(cfg.bus), owns_bus=True, rebase_timestamps=True) as net:
        with SensorStream(net, [SensorNode(s.name, s.node, s.gyro) for s in cfg.sensors]) as stream:
            stream.start()
            net.run_for(1.0)
            stream.stop()
            stream.flush()
            for s in cfg.sensors:
                st = stream.stats[s.name]
                assert st.samples > 0.9 * s.sample_rate_hz and st.lost_samples == 0 and st.corrupt_frames == 0
