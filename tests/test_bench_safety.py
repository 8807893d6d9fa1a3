"""The bench's safety supervisor: no command beyond the limits ever reaches a device; a lost heartbeat,
an exceeded abort limit or an ABORT alarm ramps the drives down, and the reason is recorded."""

from __future__ import annotations

import math
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bench.config import BenchConfig, load_bench_config
from bench.faults import parse_faults
from bench.safety import SafetyRefusal, SafetySupervisor
from bench.sim.clock import VirtualClock
from bench.sim.devices import SimulatedBench
from drivers.can import BusConfig, CanError, CanNetwork, RotaryStage, ShakerController, open_bus
from drivers.can.stream import SensorNode, SensorStream
from ident.kinematics.frames import G0
from ident.model.isolator_file import IsolatorSpec, load_isolator

SIM_BENCH = "procedures/benches/sim.toml"
SPEC = load_isolator()


@dataclass
class Supervised:
    cfg: BenchConfig
    sim: SimulatedBench
    clock: VirtualClock
    net: CanNetwork
    shaker: ShakerController
    stage: RotaryStage
    stream: SensorStream
    supervisor: SafetySupervisor
    events: list[tuple[float, str, str]]

    def close(self) -> None:
        self.net.close()
        self.sim.close()


def supervised(faults: tuple[str, ...] = (), max_step_s: float = 0.25, spec: IsolatorSpec = SPEC) -> Supervised:
    cfg = load_bench_config(SIM_BENCH)
    channel = f"safety-{uuid.uuid4().hex[:8]}"
    sim = SimulatedBench(cfg, spec.isolator, parse_faults(faults), channel=channel)
    clock = VirtualClock(max_step_s)
    clock.add_ticker(sim.advance_to)
    net = CanNetwork(open_bus(BusConfig(channel=channel)), clock, owns_bus=True)
    sh, sg = ShakerController(net), RotaryStage(net)
    stream = SensorStream(net, [SensorNode(s.name, s.node, s.gyro) for s in cfg.sensors], keep_blocks=False)
    events: list[tuple[float, str, str]] = []
    sup = SafetySupervisor(cfg, net, {"shaker": sh, "stage": sg}, {"shaker": sh, "stage": sg, **stream.nodes},
                           on_event=lambda t, k, m: events.append((t, k, m)))
    sup.install()
    return Supervised(cfg, sim, clock, net, sh, sg, stream, sup, events)


# ---------------------------------------------------------------------------- limits (property)
def _within_limits(cfg: BenchConfig, device: str, s: dict[str, Any]) -> bool:
    """Independent statement of the bench limits for one command a device received."""
    cmd = s["Command"]
    if cmd in ("PING", "ENABLE", "DISABLE", "STOP", "ABORT", "CLEAR_ALARM"):
        return True
    tol = 1 + 1e-9
    if device == "shaker":
        sc = cfg.shaker
        assert sc is not None
        lim = sc.limits
        if cmd == "SET_ABORT_LIMITS":
            return (s["AbortAccel"] <= sc.abort_acceleration_g * tol
                    and s["AbortDisplacement"] <= sc.abort_displacement_mm * tol)
        if cmd == "PSD_POINT":
            return lim.frequency_min_hz <= s["PsdFreq"] <= lim.frequency_max_hz
        lo, hi = sorted((s["FreqStart"], s["FreqEnd"]))
        if not (lim.frequency_min_hz <= lo and hi <= lim.frequency_max_hz):
            return False
        if cmd == "RANDOM":
            return 3 * s["Amplitude"] <= lim.acceleration_g * tol
        w_lo, w_hi = 2 * math.pi * lo, 2 * math.pi * hi
        if s["Unit"] == "G":
            acc, disp = s["Amplitude"], s["Amplitude"] * G0 / w_lo**2 * 1e3
        else:
            acc, disp = s["Amplitude"] * 1e-3 * w_hi**2 / G0, s["Amplitude"]
        return acc <= lim.acceleration_g * tol and disp <= lim.displacement_mm * tol
    sg = cfg.stage
    assert sg is not None
    if cmd == "SET_ABORT_LIMITS":
        return s["AbortAngle"] <= sg.abort_angle_deg * tol and s["AbortRate"] <= sg.abort_rate_deg_s * tol
    lo, hi = sorted((s["FreqStart"], s["FreqEnd"]))
    amp = s["Amplitude"]
    return (sg.limits.frequency_min_hz <= lo and hi <= sg.limits.frequency_max_hz and s["Unit"] == "DEG"
            and amp <= sg.limits.angle_deg * tol and 2 * math.pi * hi * amp <= sg.limits.rate_deg_s * tol)


_RIG: Supervised | None = None


@pytest.fixture(scope="module", autouse=True)
def _close_shared_rig() -> Iterator[None]:
    yield
    global _RIG
    if _RIG is not None:
        _RIG.close()
        _RIG = None


def _rig() -> Supervised:
    global _RIG
    if _RIG is None:
        _RIG = supervised(max_step_s=0.02)
        _RIG.shaker.enable()
        _RIG.stage.enable()
    return _RIG


freq = st.floats(0.01, 5000.0, allow_nan=False)
amp = st.floats(1e-4, 1e3, allow_nan=False)
call = st.one_of(
    st.tuples(st.just("shaker.sine_sweep"), st.sampled_from(["Tx", "Ty", "Tz"]), freq, freq,
              st.floats(0.1, 200.0), amp, st.sampled_from(["g", "mm"]), st.sampled_from(["log", "linear"])),
    st.tuples(st.just("shaker.stepped_sine"), st.sampled_from(["Tx", "Tz"]), freq, freq, st.floats(0.5, 12.0), amp,
              st.sampled_from(["g", "mm"]), st.just("log")),
    st.tuples(st.just("shaker.random"), st.just("Ty"), freq, freq, st.floats(1.0, 5.0), amp, st.just("g"),
              st.just("")),
    st.tuples(st.just("shaker.set_abort_limits"), st.just(""), amp, amp, st.just(0.0), amp, st.just(""), st.just("")),
    st.tuples(st.just("stage.sine_sweep"), st.sampled_from(["Rx", "Ry", "Rz"]), freq, freq, st.floats(0.1, 200.0),
              amp, st.just("deg"), st.just("log")),
    st.tuples(st.just("stage.set_abort_limits"), st.just(""), amp, amp, st.just(0.0), amp, st.just(""), st.just("")),
)


def _apply(r: Supervised, c: tuple[Any, ...]) -> None:
    name, axis, f0, f1, x, a, unit, spacing = c
    if name == "shaker.sine_sweep":
        r.shaker.sine_sweep(axis, f0, f1, x, f"{a!r}{unit}", spacing=spacing, ramp_s=0.05)
    elif name == "shaker.stepped_sine":
        r.shaker.stepped_sine(axis, f0, f1, x, f"{a!r}{unit}", dwell_s=0.05, settle_s=0.0, ramp_s=0.0)
    elif name == "shaker.random":
        lo, hi = sorted((f0, f1))
        if hi <= lo:
            hi = lo * 2
        r.shaker.random(axis, [lo, hi], [a * 1e-3, a * 1e-3], duration_s=x, ramp_s=0.1)
    elif name == "shaker.set_abort_limits":
        r.shaker.set_abort_limits(f0, f1)
    elif name == "stage.sine_sweep":
        r.stage.sine_sweep(axis, f0, f1, x, f"{a!r}deg", spacing=spacing, ramp_s=0.05)
    else:
        r.stage.set_abort_limits(f0, f1)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(call, min_size=1, max_size=6))
def test_no_sequence_of_calls_puts_a_setpoint_beyond_the_limits_on_a_device(calls: list[tuple[Any, ...]]) -> None:
    r = _rig()
    n_sh, n_st = len(r.sim.shaker.received), len(r.sim.stage.received)  # type: ignore[union-attr]
    for c in calls:
        try:
            _apply(r, c)
        except (SafetyRefusal, CanError):
            pass
        r.net.run_for(0.02)
    for dev in (r.shaker, r.stage):
        try:
            dev.abort()
        except CanError:
            pass
    r.net.run_for(0.1)
    assert r.sim.shaker is not None and r.sim.stage is not None
    for t, s in r.sim.shaker.received[n_sh:]:
        assert _within_limits(r.cfg, "shaker", s), (t, s)
    for t, s in r.sim.stage.received[n_st:]:
        assert _within_limits(r.cfg, "stage", s), (t, s)


def test_refusals_are_one_line_and_recorded() -> None:
    r = supervised()
    try:
        r.shaker.enable()
        with pytest.raises(SafetyRefusal) as exc:
            r.shaker.sine_sweep("Tx", 1, 100, 2, "0.5g")     # 124 mm at 1 Hz
        assert "peak displacement" in str(exc.value) and "\n" not in str(exc.value)
        with pytest.raises(SafetyRefusal, match="peak acceleration"):
            r.shaker.sine_sweep("Tx", 10, 2000, 2, "1mm")
        with pytest.raises(SafetyRefusal, match="peak rate"):
            r.stage.sine_sweep("Rx", 1, 30, 2, "2deg")
        with pytest.raises(SafetyRefusal, match="outside"):
            r.stage.sine_sweep("Rx", 1, 40, 2, "0.1deg")
        assert [k for _, k, _ in r.events] == ["safety-refusal"] * 4
        assert r.sim.shaker is not None and [s["Command"] for _, s in r.sim.shaker.received] == ["ENABLE"]
    finally:
        r.close()


# ---------------------------------------------------------------------------- heartbeat loss
def _run_until(r: Supervised, t_end: float) -> None:
    while r.clock.now() < t_end and not r.supervisor.tripped:
        r.net.poll(r.clock.max_step_s)
    r.net.run_for(0.05)


@settings(max_examples=12, deadline=None)
@given(st.sampled_from(["shaker", "stage", "payload_1", "base_2"]), st.sampled_from(["no-heartbeat", "silent"]),
       st.floats(0.3, 1.5), st.sampled_from([0.02, 0.1, 0.3, 0.5]))
def test_heartbeat_loss_ramps_the_drive_down_within_300_ms(device: str, kind: str, t_fault: float,
                                                          max_step: float) -> None:
    r = supervised((f"{kind}:{device}@{t_fault:.3f}",), max_step_s=max_step)
    try:
        for c in (r.shaker, r.stage, *r.stream.nodes.values()):
            c.wait_heartbeat(0.3)
        r.supervisor.arm()
        r.stream.start()
        r.shaker.enable()
        r.shaker.sine_sweep("Tx", 5, 50, 10, "0.05g", ramp_s=0.05)
        _run_until(r, t_fault + 1.0)
        assert r.supervisor.tripped
        trip = r.supervisor.trips[0]
        assert trip.device == device and "heartbeat lost" in trip.reason
        sim_shaker = r.sim.shaker
        assert sim_shaker is not None and sim_shaker.ramp_down_requested_s is not None
        t_fault_exact = float(f"{t_fault:.3f}")
        assert sim_shaker.ramp_down_requested_s - t_fault_exact <= 0.300
        assert trip.time_s - t_fault_exact <= 0.300
        assert any(k == "safety-trip" and device in m for _, k, m in r.events)
        # the drive then goes down and new drives are refused
        r.net.run_for(0.5)
        assert sim_shaker.exc is not None and not sim_shaker.running(r.clock.now())
        with pytest.raises(SafetyRefusal, match="tripped"):
            r.shaker.sine_sweep("Tx", 5, 50, 10, "0.05g")
    finally:
        r.close()


def test_abort_alarm_and_measured_abort_limit_trip_the_bench() -> None:
    r = supervised(("over-travel:0.5",))
    try:
        r.supervisor.arm()
        r.shaker.enable()
        r.shaker.sine_sweep("Tx", 5, 50, 10, "0.05g", ramp_s=0.05)
        _run_until(r, 1.5)
        assert r.supervisor.tripped and "OVER_TRAVEL" in r.supervisor.trips[0].reason
        assert any(k == "alarm" and "OVER_TRAVEL" in m for _, k, m in r.events)
        assert r.shaker.state in ("FAULT",)
    finally:
        r.close()
    r = supervised()
    try:
        r.stage.status = {"angle_x_deg": 0.0, "angle_y_deg": 9.0, "angle_z_deg": 0.0, "rate_deg_s": 1.0}
        r.supervisor.watch(r.clock.now())
        assert r.supervisor.tripped and "stage angle 9" in r.supervisor.trips[0].reason
    finally:
        r.close()
