"""Rigid-body kinematics from sensors: sensor-model consistency, rank checks, twist conversions."""

from __future__ import annotations

import numpy as np
import pytest
from simulated_signals import default_sensors, sensor_readings

from ident.errors import InputError
from ident.identification.frf.sine import lockin_phasors, sweep_blocks
from ident.identification.frf.types import DrivePhase
from ident.identification.signals import SensorSamples
from ident.kinematics import (
    PlatformKinematics,
    Sensor,
    base_centre_to_reference,
    base_twist_about_centre,
    shift_matrix,
    shift_twist,
)
from ident.linalg import rotation_z


def _harmonic_twist(amp: np.ndarray, f_hz: float, t: np.ndarray) -> tuple[np.ndarray, ...]:
    w = 2 * np.pi * f_hz
    e = np.exp(1j * w * t)[:, None]
    x = np.real(amp[None] * e)
    return x, np.real(1j * w * amp[None] * e), np.real(-(w**2) * amp[None] * e)


@pytest.mark.parametrize("f_hz", [1.5, 12.0])
def test_time_domain_sensor_model_and_frequency_solver_agree(f_hz: float) -> None:
    """Readings built from the docs/contracts.md formula in time (incl. gravity tilt) give back the twist."""
    rng = np.random.default_rng(3)
    amp_b = (rng.standard_normal(6) + 1j * rng.standard_normal(6)) * np.array([1e-3] * 3 + [5e-3] * 3)
    amp_p = (rng.standard_normal(6) + 1j * rng.standard_normal(6)) * np.array([1e-3] * 3 + [5e-3] * 3)
    fs = 1000.0
    t = np.arange(0, 4.0, 1 / fs)
    sensors = default_sensors()
    # Rotated sensor axes must be handled too.
    sensors[1] = Sensor(sensors[1].name, "base", sensors[1].position_m, rotation_z(0.7), accel=True)
    samples = sensor_readings(sensors, t, _harmonic_twist(amp_b, f_hz, t), _harmonic_twist(amp_p, f_hz, t))
    drive = DrivePhase(np.array([0.0, 4.0]), np.array([f_hz, f_hz]))
    blocks = [(0.0, 3.99)]
    w = 2 * np.pi * f_hz
    for plat, amp in (("base", amp_b), ("payload", amp_p)):
        group = [s for s in samples if s.sensor.platform == plat]
        phasors = np.hstack([lockin_phasors(s, drive, blocks) for s in group])
        acc = PlatformKinematics([s.sensor for s in group]).acceleration_twist(np.array([w]), phasors)[0]
        np.testing.assert_allclose(acc, -(w**2) * amp, rtol=1e-6, atol=1e-9 * w**2)


def test_accelerometers_alone_see_tilt_through_gravity() -> None:
    """Three accelerometers (no gyro) resolve all six DOFs; the tilt term separates Tx from Ry."""
    sensors = [s for s in default_sensors() if s.platform == "base" and not s.gyro]
    kin = PlatformKinematics(sensors)
    kin.check(2 * np.pi * 5.0)  # does not raise


def test_single_centre_accelerometer_cannot_see_rotation() -> None:
    kin = PlatformKinematics([Sensor("a", "base", np.zeros(3))])
    with pytest.raises(InputError, match="base sensor layout cannot see DOF .*Rz"):
        kin.check(2 * np.pi * 10.0)


def test_collinear_accelerometers_miss_rotation_about_their_line() -> None:
    sensors = [Sensor(f"a{i}", "payload", np.array([x, 0.0, 0.0])) for i, x in enumerate((-0.3, 0.0, 0.3))]
    with pytest.raises(InputError, match=r"payload sensor layout cannot see DOF .*Rx") as exc:
        PlatformKinematics(sensors).solver(np.array([2 * np.pi * 8.0]))
    assert "\n" not in str(exc.value)
    assert "Rz" not in str(exc.value) and "Tz" not in str(exc.value)


def test_bad_sensor_geometry_is_an_input_error() -> None:
    with pytest.raises(InputError, match="sensor s1: orientation"):
        Sensor("s1", "base", np.zeros(3), orientation=np.ones((3, 3)))
    with pytest.raises(InputError, match="platform"):
        Sensor("s2", "nowhere", np.zeros(3))  # type: ignore[arg-type]


def test_rotary_stage_about_base_centre_maps_to_reference_point() -> None:
    """docs/contracts.md: p = [x_B + θ_B × (h e_z), θ_B]."""
    h = 0.1
    x_b = np.array([0.0, 0.0, 0.0, 0.01, -0.02, 0.03])
    p = base_centre_to_reference(x_b, h)
    expected = np.concatenate([np.cross(x_b[3:], [0, 0, h]), x_b[3:]])
    np.testing.assert_allclose(p, expected)
    np.testing.assert_allclose(base_twist_about_centre(p, h), x_b, atol=1e-15)
    a, b = np.array([0.1, -0.2, 0.3]), np.array([-0.4, 0.0, 0.2])
    tw = np.array([1e-3, 2e-3, -1e-3, 0.01, 0.02, -0.03])
    np.testing.assert_allclose(shift_matrix(a, b) @ tw, shift_twist(tw, b - a))
    np.testing.assert_allclose(shift_twist(shift_twist(tw, b - a), a - b), tw)


def test_samples_declaring_missing_instrument_are_rejected() -> None:
    s = SensorSamples(Sensor("imu", "base", np.zeros(3), gyro=True), np.arange(10.0), np.zeros((10, 3)), None)
    with pytest.raises(InputError, match="sensor imu: gyro declared"):
        s.channels()


def test_sweep_blocks_cover_band_with_min_cycles() -> None:
    t = np.linspace(0, 60, 601)
    drive = DrivePhase(t, 1.0 * 2 ** (t / 30))
    blocks = sweep_blocks(drive, bandwidth_hz=2.0, min_cycles=4.0, overlap=0.0)
    lengths = np.array([b1 - b0 for b0, b1 in blocks])
    f_start = drive.frequency(np.array([b[0] for b in blocks]))
    np.testing.assert_allclose(lengths, np.maximum(0.5, 4.0 / f_start))
