"""Bench configuration files and fault specifications: validated, one-line errors naming the field."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bench.config import load_bench_config, parse_bench_config
from bench.faults import (
    DeviceFault,
    FaultSpecError,
    FrameFault,
    LegFault,
    SensorFault,
    TimedFault,
    apply_leg_faults,
    parse_fault,
)
from ident.errors import InputError
from ident.kinematics import Sensor, observation_matrix, unseen_dofs
from ident.model.isolator_file import IsolatorSpec
from ident.toml_fields import load_toml

SIM_BENCH = Path(__file__).resolve().parent.parent / "procedures" / "benches" / "sim.toml"


def test_shipped_sim_bench() -> None:
    cfg = load_bench_config(SIM_BENCH)
    assert cfg.bus.fd and cfg.bus.interface == "virtual"
    assert cfg.shaker is not None and cfg.shaker.axes == ("Tx", "Ty", "Tz")
    assert cfg.stage is not None and cfg.stage.limits.frequency_max_hz == 30.0
    assert cfg.timing.status_rate_hz >= 50
    assert all(s.sample_rate_hz >= 1000 for s in cfg.sensors)
    assert cfg.sim.isolator is not None and cfg.sim.isolator.is_file()
    for platform in ("base", "payload"):
        sensors = cfg.sensors_on(platform)
        assert len(sensors) == 2 and any(s.gyro for s in sensors)
        for s in sensors:
            assert np.allclose(s.orientation.T @ s.orientation, np.eye(3))


@pytest.mark.parametrize("omega", [2 * np.pi * 1.0, 2 * np.pi * 30.0])
def test_sim_bench_sensors_see_all_six_dofs_of_each_platform(omega: float) -> None:
    cfg = load_bench_config(SIM_BENCH)
    for platform in ("base", "payload"):
        sensors = [Sensor(s.name, s.platform, s.position_m, s.orientation, gyro=s.gyro)  # type: ignore[arg-type]
                   for s in cfg.sensors_on(platform)]
        assert unseen_dofs(observation_matrix(sensors, np.array([omega]))[0]) == ()


def _raw() -> dict[str, object]:
    return load_toml(SIM_BENCH)


@pytest.mark.parametrize("edit, needle", [
    (lambda d: d["sensors"][0].update(orientation=[[1, 0, 0], [0, 1, 0], [0, 0, 2]]), "sensors[0].orientation"),
    (lambda d: d["sensors"][1].update(node=1), "node 1 used twice"),
    (lambda d: d["sensors"][0].update(node=9), "sensors[0].node"),
    (lambda d: d["sensors"][0].update(platform="roof"), "sensors[0].platform"),
    (lambda d: d["sensors"][0].update(position_m=[1, 2]), "sensors[0].position_m"),
    (lambda d: d["shaker"]["limits"].update(acceleration_g=-1), "shaker.limits.acceleration_g"),
    (lambda d: d["shaker"]["abort"].update(displacement_mm=1), "shaker.abort.displacement_mm"),
    (lambda d: d["stage"]["limits"].update(frequency_max_hz=0.01), "stage.limits.frequency_max_hz"),
    (lambda d: d["bus"].update(fd=False), "bus.fd"),
    (lambda d: d["timing"].update(status_rate_hz=10), "timing.status_rate_hz"),
    (lambda d: d.update(sensorz=[]), "sensorz: unknown field"),
    (lambda d: d.pop("sensors"), "sensors: at least one"),
])
def test_bad_bench_files_fail_on_one_line_naming_the_field(edit: object, needle: str) -> None:
    data = _raw()
    edit(data)  # type: ignore[operator]
    with pytest.raises(InputError) as exc:
        parse_bench_config(data, "bench.toml")
    msg = str(exc.value)
    assert msg.startswith("bench.toml: ") and needle in msg and "\n" not in msg


def test_missing_bench_file() -> None:
    with pytest.raises(InputError, match="no such file"):
        load_bench_config("nowhere/bench.toml")


@pytest.mark.parametrize("text, expected", [
    ("broken-leg:6", LegFault("broken-leg", 6)),
    ("degraded-leg:3:0.6", LegFault("degraded-leg", 3, fraction=0.6)),
    ("misalign:2:1.5", LegFault("misalign", 2, angle_deg=1.5)),
    ("drop-frames:0.01", FrameFault("drop-frames", 0.01)),
    ("duplicate-frames:0.01", FrameFault("duplicate-frames", 0.01)),
    ("delay-frames:0.01:5ms", FrameFault("delay-frames", 0.01, 0.005)),
    ("corrupt-frames:0.001", FrameFault("corrupt-frames", 0.001)),
    ("silent:shaker", DeviceFault("silent", "shaker")),
    ("no-heartbeat:stage", DeviceFault("no-heartbeat", "stage")),
    ("no-heartbeat:stage@2.5", DeviceFault("no-heartbeat", "stage", 2.5)),
    ("over-travel:12.5", TimedFault("over-travel", 12.5)),
    ("saturate:payload_1", SensorFault("saturate", "payload_1")),
])
def test_fault_specs(text: str, expected: object) -> None:
    f = parse_fault(text)
    assert f == expected
    assert parse_fault(f.spec) == f


@pytest.mark.parametrize("text, needle", [
    ("broken-leg", "expected broken-leg:N[@T]"), ("broken-leg:0", "leg must be"),
    ("degraded-leg:3:1.5", "strictly between 0 and 1"), ("drop-frames:2", "probability"),
    ("delay-frames:0.1:soon", "duration"), ("explode:1", "unknown fault"), ("misalign:2:abc", "angle"),
    ("silent:", "expected silent:DEVICE[@T]"), ("over-travel:-1", "≥ 0"),
])
def test_bad_fault_specs(text: str, needle: str) -> None:
    with pytest.raises(FaultSpecError) as exc:
        parse_fault(text)
    assert needle in str(exc.value) and text in str(exc.value) and "\n" not in str(exc.value)


def test_leg_faults_change_the_isolator(paper_spec: IsolatorSpec) -> None:
    iso = paper_spec.isolator
    out = apply_leg_faults(iso, [parse_fault("broken-leg:6"), parse_fault("degraded-leg:3:0.6"),
                                 parse_fault("drop-frames:0.5")])
    k = out.effective_stiffness()
    assert k[5] == 0 and k[2] == pytest.approx(0.6 * iso.stiffness[2]) and k[0] == iso.stiffness[0]
    moved = apply_leg_faults(iso, [parse_fault("misalign:2:1.5")])
    assert not np.allclose(moved.layout.base_points[1], iso.layout.base_points[1])
    with pytest.raises(FaultSpecError, match="8 legs"):
        apply_leg_faults(iso, [parse_fault("broken-leg:9")])
