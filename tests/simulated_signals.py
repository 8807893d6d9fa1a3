"""Test support: base motions, the isolator's answer and sensor samples, without a bench.

Generates test signals for the identification tests (swept sines, stepped sines, random): the payload's
answer comes from the bench's plant (:class:`bench.sim.plant.IsolatorPlant`, first-order hold), the
readings from the sensor model of :mod:`ident.kinematics.sensors`, the random motion from
:mod:`ident.dynamics.synthesis`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from bench.sim.plant import IsolatorPlant
from ident.dof import DOF_NAMES
from ident.dynamics.synthesis import multisine
from ident.errors import InputError
from ident.identification.signals import SensorSamples
from ident.kinematics.frames import base_centre_to_reference, base_twist_about_centre, reference_to_platform_centre
from ident.kinematics.sensors import Sensor, angular_rate, specific_force
from ident.linalg import FloatArray
from ident.model.formulation import SystemMatrices


@dataclass(frozen=True)
class BaseMotion:
    """Prescribed base motion about the model's reference point, sampled uniformly.

    Attributes
    ----------
    time_s : (n,) array
    p, p_dot, p_ddot : (n, 6) arrays
        Base twist about the reference point and its derivatives (m, rad; per s; per s²), DOF order
        Tx … Rz.
    drive_hz : (n,) array
        Instantaneous drive frequency (Hz); 0 for random excitation.
    axis : str
        Driven DOF name (``"Tx"`` … ``"Rz"``) or ``"multi"``.
    """

    time_s: FloatArray
    p: FloatArray
    p_dot: FloatArray
    p_ddot: FloatArray
    drive_hz: FloatArray
    axis: str


def _axis_index(axis: str) -> int:
    if axis not in DOF_NAMES:
        raise InputError(f"axis: expected one of {', '.join(DOF_NAMES)}, got {axis!r}")
    return DOF_NAMES.index(axis)


def _sine_motion(t: FloatArray, phase: FloatArray, omega: FloatArray, omega_dot: FloatArray,
                 amp: FloatArray, axis: str, height: float, about_base_centre: bool) -> BaseMotion:
    """Base twist for a displacement a(t) sin φ(t) along/about ``axis``.

    When ``about_base_centre`` is true and the axis is a rotation, the rotation is about the base
    platform centre B (rotary stage) and is converted to the reference point P0 = B + h e_z.
    """
    dt = float(t[1] - t[0])
    a_dot = np.gradient(amp, dt)
    a_ddot = np.gradient(a_dot, dt)
    s, c = np.sin(phase), np.cos(phase)
    x = amp * s
    v = a_dot * s + amp * omega * c
    acc = a_ddot * s + 2 * a_dot * omega * c + amp * omega_dot * c - amp * omega**2 * s
    j = _axis_index(axis)
    twist_b = np.zeros((t.size, 6))
    vel_b = np.zeros((t.size, 6))
    acc_b = np.zeros((t.size, 6))
    twist_b[:, j], vel_b[:, j], acc_b[:, j] = x, v, acc
    drive = omega / (2 * np.pi)
    if j < 3 or not about_base_centre:
        return BaseMotion(t, twist_b, vel_b, acc_b, drive, axis)
    conv = [base_centre_to_reference(a, height) for a in (twist_b, vel_b, acc_b)]
    return BaseMotion(t, conv[0], conv[1], conv[2], drive, axis)


def log_sweep(axis: str, from_hz: float, to_hz: float, rate_oct_per_min: float, amplitude: float,
              sample_rate_hz: float, height: float, amplitude_kind: str = "displacement",
              ramp_s: float = 0.5) -> BaseMotion:
    """Logarithmic sine sweep of the base along/about one DOF.

    Parameters
    ----------
    axis
        ``"Tx"`` … ``"Rz"``; rotations are about the base platform centre (rotary stage).
    from_hz, to_hz, rate_oct_per_min
        Sweep range (Hz) and rate (octaves per minute).
    amplitude
        Displacement amplitude (m or rad), or acceleration amplitude (m/s² or rad/s²) when
        ``amplitude_kind == "acceleration"`` (displacement amplitude a/ω(t)²).
    sample_rate_hz
        Output sample rate (Hz).
    height
        Platform separation h (m), for the conversion to the reference point.
    ramp_s
        Cosine fade-in and fade-out duration (s).
    """
    if not 0 < from_hz < to_hz or rate_oct_per_min <= 0:
        raise InputError("sweep: need 0 < from_hz < to_hz and a positive rate_oct_per_min")
    k = rate_oct_per_min / 60.0
    duration = np.log2(to_hz / from_hz) / k
    t = np.arange(0.0, duration, 1.0 / sample_rate_hz)
    w0 = 2 * np.pi * from_hz
    omega = w0 * 2.0 ** (k * t)
    omega_dot = k * np.log(2.0) * omega
    phase = w0 / (k * np.log(2.0)) * (2.0 ** (k * t) - 1.0)
    amp = np.full(t.size, float(amplitude))
    if amplitude_kind == "acceleration":
        amp = amp / omega**2
    elif amplitude_kind != "displacement":
        raise InputError(f"amplitude_kind: expected displacement or acceleration, got {amplitude_kind!r}")
    amp = amp * _fade(t, ramp_s)
    return _sine_motion(t, phase, omega, omega_dot, amp, axis, height, True)


def stepped_sine(axis: str, frequencies_hz: Sequence[float], dwell_s: float, amplitude: float,
                 sample_rate_hz: float, height: float, amplitude_kind: str = "displacement"
                 ) -> BaseMotion:
    """Stepped sine: one dwell of ``dwell_s`` at each frequency, phase-continuous between steps."""
    f = np.asarray(frequencies_hz, dtype=float)
    if f.size == 0 or np.any(f <= 0) or dwell_s <= 0:
        raise InputError("stepped sine: need positive frequencies and a positive dwell_s")
    n_step = int(round(dwell_s * sample_rate_hz))
    t = np.arange(f.size * n_step) / sample_rate_hz
    omega = np.repeat(2 * np.pi * f, n_step)
    phase = np.concatenate([[0.0], np.cumsum(omega[:-1]) / sample_rate_hz])
    amp = np.full(t.size, float(amplitude))
    if amplitude_kind == "acceleration":
        amp = amp / omega**2
    # Smooth the amplitude at the step edges so the derivatives stay bounded.
    amp = amp * _fade(t, 0.2)
    return _sine_motion(t, phase, omega, np.zeros_like(omega), amp, axis, height, True)


def random_motion(rms: Sequence[float], band_hz: tuple[float, float], duration_s: float,
                  sample_rate_hz: float, seed: int = 0, flat: str = "acceleration") -> BaseMotion:
    """Uncorrelated band-limited random base motion in every DOF with non-zero ``rms``.

    The spectrum is flat in acceleration (``flat="acceleration"``, as a shaker's random test; ``rms``
    in m/s², rad/s²) or in displacement (``flat="displacement"``; ``rms`` in m, rad) inside the band
    and zero outside; p, ṗ, p̈ are consistent (derivatives through the spectrum).
    """
    if flat not in ("acceleration", "displacement"):
        raise InputError(f"flat: expected acceleration or displacement, got {flat!r}")
    rms_arr = np.asarray(rms, dtype=float)
    if rms_arr.shape != (6,):
        raise InputError("random motion: rms needs 6 values (Tx … Rz)")
    rng = np.random.default_rng(seed)
    n = int(duration_s * sample_rate_hz)
    dt = 1.0 / sample_rate_hz
    t = np.arange(n) * dt
    freqs = np.fft.rfftfreq(n, dt)
    band = (freqs >= band_hz[0]) & (freqs <= band_hz[1]) & (freqs > 0)
    w = 2 * np.pi * np.where(band, freqs, 1.0)
    shape = band if flat == "displacement" else band / w**2  # displacement line amplitudes
    amp = np.repeat(shape[:, None], 6, axis=1)
    phase = 2 * np.pi * rng.random(amp.shape)
    (ref,) = multisine(amp, phase, n, dt, orders=(0 if flat == "displacement" else 2,))
    scale = np.where(rms_arr > 0, rms_arr / np.maximum(ref.std(axis=0), 1e-300), 0.0)
    p, p_dot, p_ddot = multisine(amp * scale, phase, n, dt, orders=(0, 1, 2))
    axis = "multi" if np.count_nonzero(rms_arr) > 1 else DOF_NAMES[int(np.argmax(rms_arr))]
    return BaseMotion(t, p, p_dot, p_ddot, np.zeros(n), axis)


def _fade(t: FloatArray, ramp_s: float) -> FloatArray:
    if ramp_s <= 0:
        return np.ones_like(t)
    up = np.clip(t / ramp_s, 0, 1)
    down = np.clip((t[-1] - t) / ramp_s, 0, 1)
    return 0.5 * (1 - np.cos(np.pi * up)) * 0.5 * (1 - np.cos(np.pi * down))


@dataclass(frozen=True)
class PlantResponse:
    """Payload response to a :class:`BaseMotion`, about the model's reference point.

    Attributes
    ----------
    q, q_dot, q_ddot : (n, 6) arrays
    """

    q: FloatArray
    q_dot: FloatArray
    q_ddot: FloatArray


def simulate_response(sm: SystemMatrices, motion: BaseMotion) -> PlantResponse:
    """The bench plant's payload answer (first-order hold) to ``motion``, from rest at its first instant."""
    t = motion.time_s
    plant = IsolatorPlant(sm, float(t[1] - t[0]), hold="foh")
    plant.reset(base_input=np.concatenate([motion.p[0], motion.p_dot[0]]))
    r = plant.advance(motion.p[1:], motion.p_dot[1:])
    first_accel = np.linalg.solve(sm.mass, sm.stiffness @ motion.p[0] + sm.damping @ motion.p_dot[0])
    return PlantResponse(np.vstack([np.zeros(6), r.twist]), np.vstack([np.zeros(6), r.rate]),
                         np.vstack([first_accel, r.accel]))


@dataclass(frozen=True)
class SensorImperfections:
    """Noise, quantisation and frame loss applied to simulated sensor samples.

    Attributes
    ----------
    accel_noise : float
        Accelerometer white-noise standard deviation (m/s²).
    gyro_noise : float
        Gyro white-noise standard deviation (rad/s).
    accel_lsb, gyro_lsb : float
        Quantisation step (m/s², rad/s); 0 for none.
    frame_loss : float
        Probability that a frame of ``frame_samples`` samples is lost.
    frame_samples : int
    seed : int
    """

    accel_noise: float = 0.0
    gyro_noise: float = 0.0
    accel_lsb: float = 0.0
    gyro_lsb: float = 0.0
    frame_loss: float = 0.0
    frame_samples: int = 8
    seed: int = 0


def _quantise(x: FloatArray, lsb: float) -> FloatArray:
    return np.round(x / lsb) * lsb if lsb > 0 else x


def sensor_readings(sensors: Sequence[Sensor], time_s: FloatArray, base: tuple[FloatArray, ...],
                    payload: tuple[FloatArray, ...],
                    imperfections: SensorImperfections | None = None) -> list[SensorSamples]:
    """Readings of each sensor for given platform twists about their own centres.

    Parameters
    ----------
    sensors
        Sensor geometry.
    time_s : (n,) array
    base, payload : tuple (X, X_dot, X_ddot) of (n, 6) arrays
        Platform twists about each platform's centre and their derivatives.
    imperfections
        Noise, quantisation and frame loss (none by default).
    """
    imp = imperfections or SensorImperfections()
    rng = np.random.default_rng(imp.seed)
    out: list[SensorSamples] = []
    for s in sensors:
        x, xd, xdd = base if s.platform == "base" else payload
        accel = gyro = None
        if s.accel:
            f = specific_force(s.position_m, s.orientation, x, xdd)
            f = f + imp.accel_noise * rng.standard_normal(f.shape)
            accel = _quantise(f, imp.accel_lsb)
        if s.gyro:
            g = angular_rate(s.orientation, xd)
            g = g + imp.gyro_noise * rng.standard_normal(g.shape)
            gyro = _quantise(g, imp.gyro_lsb)
        keep = np.ones(time_s.size, dtype=bool)
        if imp.frame_loss > 0:
            n_frames = -(-time_s.size // imp.frame_samples)
            lost_frames = rng.random(n_frames) < imp.frame_loss
            keep = ~np.repeat(lost_frames, imp.frame_samples)[: time_s.size]
        out.append(SensorSamples(
            sensor=s, time_s=time_s[keep],
            accel=None if accel is None else accel[keep], gyro=None if gyro is None else gyro[keep],
            lost=int(np.count_nonzero(~keep))))
    return out


def simulate_sensors(sm: SystemMatrices, motion: BaseMotion, sensors: Sequence[Sensor], height: float,
                     imperfections: SensorImperfections | None = None, decimate: int = 1) -> list[SensorSamples]:
    """Base motion → payload response → readings of every sensor on both platforms.

    ``sm`` must be written about the payload centre or the CoM; its reference point is used to
    convert the payload twist to the payload platform centre.  The plant is integrated on the
    motion's own grid (first-order hold: simulate at several times the highest frequency of interest,
    the hold attenuates a sampled sine by sinc²(ω dt/2)) and the sensors read every ``decimate``-th
    instant.
    """
    resp = simulate_response(sm, motion)
    sl = slice(None, None, max(int(decimate), 1))
    base = tuple(np.asarray(base_twist_about_centre(a[sl], height), float)
                 for a in (motion.p, motion.p_dot, motion.p_ddot))
    payload = tuple(np.asarray(reference_to_platform_centre(a[sl], sm.reference_point), float)
                    for a in (resp.q, resp.q_dot, resp.q_ddot))
    return sensor_readings(sensors, motion.time_s[sl], base, payload, imperfections)


def default_sensors(radius_m: float = 0.3) -> list[Sensor]:
    """A sensor layout that sees all six DOFs of each platform.

    Three triaxial accelerometers at 0°, 120° and 240° on a circle of ``radius_m`` and one gyro at
    the centre (together with its accelerometer), on each platform; axes along the platform's.
    """
    out: list[Sensor] = []
    for plat in ("base", "payload"):
        for k, ang in enumerate((0.0, 120.0, 240.0)):
            a = np.radians(ang)
            out.append(Sensor(f"{plat}-acc{k + 1}", plat, np.array([radius_m * np.cos(a), radius_m * np.sin(a), 0.0]),
                              accel=True, gyro=False))
        out.append(Sensor(f"{plat}-imu", plat, np.zeros(3), accel=True, gyro=True))
    return out
