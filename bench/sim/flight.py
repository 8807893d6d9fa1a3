"""Simulated flights: base vibration, manoeuvres and gravity, the isolator's answer, two IMUs, a real tlog.

Physics (DESIGN.md §2, docs/contracts.md sensor physics)
    The base platform moves with translational acceleration a_B(t) (random vibration drawn from the
    isolator file's ``[random_vibration]`` PSD, plus slow manoeuvre accelerations) and small rotations
    θ_B(t) (slow manoeuvres).  The model input is the base twist about the payload centre,
    p = [x_B + θ_B × h e_z, θ_B]; the payload answers through M z̈ + C ż + K z = −M p̈ (z = q − p),
    discretised exactly for input linear between internal samples (:func:`ident.health.model.foh_discretise`).
    A fault switches the model at its time; the state (z, ż) is continuous across the switch.

Excitation band
    The physics runs at ``internal_rate_hz`` (600 Hz by default, three times the IMU rate) and the PSD is
    synthesised up to 45 % of that rate (270 Hz, not the table's 2000 Hz): the IMUs' anti-alias filter (a
    polyphase FIR decimator, :func:`scipy.signal.resample_poly`, the kind of digital filter MEMS IMUs
    apply) removes everything above their 100 Hz Nyquist frequency anyway (its stop band is some 50 dB
    down), so the truncated band changes neither IMU's samples noticeably while keeping the simulation
    fast (a few ms of CPU per simulated second).  A higher internal rate widens
    the band (``internal_rate_hz = 4400`` covers the whole table).

IMUs
    Each IMU samples specific force and angular rate at its position and orientation, filters and
    decimates to its rate, adds a constant bias, white noise (given as a noise density) and quantises to
    its LSB.  Its time stamps carry the vehicle clock (boot offset, a rate error in ppm) and a small
    jitter; the ground station's receive stamps carry a latency with jitter (which reorders a few
    frames).  Messages are occasionally lost (single losses and bursts) and duplicated.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, BinaryIO

import numpy as np
from numpy.typing import NDArray
from scipy.signal import resample_poly
from threadpoolctl import threadpool_limits

from bench.errors import BenchError
from bench.faults import FLIGHT, LegFault, check_faults
from drivers.mavlink.writer import TlogWriter
from ident.health.model import foh_discretise, modal_recursion, relative_model
from ident.linalg import FloatArray
from ident.model.formulation import system_matrices
from ident.model.isolator import Isolator
from ident.model.isolator_file import IsolatorSpec
from ident.model.psd import G0, AccelerationPSD

if TYPE_CHECKING:
    from drivers.mavlink.signing import SigningKey


class FlightSpecError(BenchError):
    """A flight simulation setting is malformed (fault specs raise :class:`bench.faults.FaultSpecError`)."""


@dataclass(frozen=True)
class ImuModel:
    """One simulated IMU.

    Attributes
    ----------
    rate_hz : float
        Output rate; the internal rate must be an integer multiple of it.
    position_m : (3,) sequence
        Position about its platform's centre (platform axes, m).
    orientation : (3, 3) sequence
        Columns: the sensor's axes in platform axes.
    accel_noise_density : float
        White noise density of the accelerometer ((m/s²)/√Hz); 150 µg/√Hz by default.
    gyro_noise_density : float
        White noise density of the gyro ((rad/s)/√Hz); 0.005 °/s/√Hz by default.
    accel_bias_m_s2, gyro_bias_rad_s : float
        Standard deviation of the constant bias drawn per axis and flight.
    accel_lsb_m_s2, gyro_lsb_rad_s : float
        Quantisation steps (±32 g and ±2000 °/s over 16 bits by default).
    stamp_jitter_s : float
        Standard deviation of the sample time stamp's jitter (s).
    """

    rate_hz: float = 200.0
    position_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    orientation: tuple[tuple[float, ...], ...] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    accel_noise_density: float = 150e-6 * G0
    gyro_noise_density: float = float(np.radians(0.005))
    accel_bias_m_s2: float = 0.05
    gyro_bias_rad_s: float = 0.002
    accel_lsb_m_s2: float = 32 * G0 / 32768
    gyro_lsb_rad_s: float = float(np.radians(2000.0) / 32768)
    stamp_jitter_s: float = 20e-6


@dataclass(frozen=True)
class FlightSimConfig:
    """Settings of a simulated flight.

    Attributes
    ----------
    duration_s : float
    faults : tuple of bench.faults.LegFault
        ``broken-leg`` and ``degraded-leg`` faults, each from its ``time_s``.
    seed : int
    internal_rate_hz : float
        Rate the physics runs at (Hz).
    base_imu, payload_imu : ImuModel
    formulation : str
        Model formulation of the simulated truth.
    excitation_scale : float
        Factor on the PSD's amplitude (1 = the table).
    tilt_rms_rad : float
        RMS of the slow manoeuvre rotations per axis (rad).
    manoeuvre_accel_m_s2 : float
        RMS of the slow manoeuvre accelerations per axis (m/s²).
    loss_probability : float
        Chance that any one message is lost.
    burst_rate_per_s : float
        Rate of loss bursts (2 to 20 consecutive messages of both IMUs).
    duplicate_probability : float
        Chance that a message is received twice.
    latency_s, latency_jitter_s : float
        Mean ground-station receive latency and its exponential jitter (s).
    start_unix_s : float
        Receive stamp of the log's first message (s since 1970).
    boot_offset_s : float
        Vehicle clock at the log's start (s since the vehicle booted).
    clock_ppm : float
        Rate error of the vehicle clock that stamps the IMU samples against the ground station's (ppm).
    """

    duration_s: float
    faults: tuple[LegFault, ...] = ()
    seed: int = 0
    internal_rate_hz: float = 600.0
    base_imu: ImuModel = field(default_factory=ImuModel)
    payload_imu: ImuModel = field(default_factory=ImuModel)
    formulation: str = "rigid-body"
    excitation_scale: float = 1.0
    tilt_rms_rad: float = 0.03
    manoeuvre_accel_m_s2: float = 0.5
    loss_probability: float = 0.002
    burst_rate_per_s: float = 1.0 / 60.0
    duplicate_probability: float = 0.0005
    latency_s: float = 0.004
    latency_jitter_s: float = 0.002
    start_unix_s: float = 1_767_225_600.0
    boot_offset_s: float = 123.456
    clock_ppm: float = 25.0


@dataclass(frozen=True)
class ImuTrace:
    """Samples of one simulated IMU.

    Attributes
    ----------
    time_s : (n,) array
        True sample times (s since the log start).
    stamp_s : (n,) array
        Time stamps sent (vehicle clock, s, with jitter).
    accel : (n, 3) array
        Measured specific force in sensor axes (m/s²).
    gyro : (n, 3) array
        Measured angular rate in sensor axes (rad/s).
    """

    time_s: FloatArray
    stamp_s: FloatArray
    accel: FloatArray
    gyro: FloatArray


@dataclass(frozen=True)
class SimulatedFlight:
    """A simulated flight: both IMU traces, the truth, the settings."""

    config: FlightSimConfig
    base: ImuTrace
    payload: ImuTrace
    isolator: Isolator

    def condition_at(self, time_s: float) -> tuple[str, int | None]:
        """True state and leg at ``time_s``: the latest fault that has begun (``"intact"``, None before)."""
        active = [f for f in self.config.faults if f.time_s <= time_s]
        if not active:
            return "intact", None
        last = max(active, key=lambda f: f.time_s)
        return last.state, last.leg


def _check(config: FlightSimConfig, isolator: Isolator) -> tuple[int, int]:
    if not config.duration_s > 0:
        raise FlightSpecError(f"duration {config.duration_s}: must be positive")
    decim = []
    for name, imu in (("base", config.base_imu), ("payload", config.payload_imu)):
        ratio = config.internal_rate_hz / imu.rate_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise FlightSpecError(f"{name} IMU rate {imu.rate_hz} Hz: must divide the internal rate "
                                  f"{config.internal_rate_hz} Hz")
        decim.append(int(round(ratio)))
    check_faults(config.faults, FLIGHT, isolator.n_legs)
    return decim[0], decim[1]


def _psd_noise(psd: AccelerationPSD, n: int, fs: float, rng: np.random.Generator, axes: int) -> FloatArray:
    """(n, axes) Gaussian acceleration with one-sided PSD ``psd`` up to 0.45 fs (m/s²)."""
    freqs = np.fft.rfftfreq(n, 1.0 / fs)
    s = psd.evaluate_si(freqs)
    s[freqs > 0.45 * fs] = 0.0
    amp = np.sqrt(s * fs * n / 2.0)
    spec = (rng.standard_normal((axes, freqs.size)) + 1j * rng.standard_normal((axes, freqs.size))) / np.sqrt(2)
    return np.fft.irfft(spec * amp, n=n, axis=1).T


def _manoeuvres(t: FloatArray, rms: float, rng: np.random.Generator, f_lo: float, f_hi: float,
                ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Sum of 4 slow sinusoids per axis: value, first and second derivative, each (n, 3)."""
    k = 4
    step = 10  # evaluated every 10 samples and interpolated (the motion is below 1 Hz)
    fine = t
    t = fine[::step] if fine.size > 2 * step else fine
    if t[-1] < fine[-1]:
        t = np.append(t, fine[-1])
    f = rng.uniform(f_lo, f_hi, (3, k))
    ph = rng.uniform(0, 2 * np.pi, (3, k))
    amp = rms * np.sqrt(2.0 / k)
    w = 2 * np.pi * f
    arg = w[:, :, None] * t[None, None, :] + ph[:, :, None]
    val = amp * np.sin(arg).sum(axis=1).T
    d1 = amp * (w[:, :, None] * np.cos(arg)).sum(axis=1).T
    d2 = -amp * (w[:, :, None] ** 2 * np.sin(arg)).sum(axis=1).T
    if t.size == fine.size:
        return val, d1, d2

    def up(v: FloatArray) -> FloatArray:
        return np.column_stack([np.interp(fine, t, v[:, i]) for i in range(3)])

    return up(val), up(d1), up(d2)


def _imu(spec: ImuModel, decim: int, t_int: FloatArray, force: FloatArray, rate: FloatArray,
         rng: np.random.Generator, boot: float, clock_ppm: float) -> ImuTrace:
    """Anti-alias filter, decimate, bias, noise, quantise; stamps with jitter."""
    rot = np.asarray(spec.orientation, float)
    if np.array_equal(rot, np.eye(3)):
        f_s, w_s = force, rate
    else:
        f_s = force @ rot  # v_sensor = Rᵀ v_platform, row-wise
        w_s = rate @ rot
    if decim > 1:
        f_s = resample_poly(f_s, 1, decim, axis=0)
        w_s = resample_poly(w_s, 1, decim, axis=0)
    t = t_int[::decim][: f_s.shape[0]]
    n = t.size
    sig_a = spec.accel_noise_density * np.sqrt(spec.rate_hz / 2.0)
    sig_g = spec.gyro_noise_density * np.sqrt(spec.rate_hz / 2.0)
    acc = f_s[:n] + rng.normal(0, spec.accel_bias_m_s2, 3) + rng.normal(0, sig_a, (n, 3))
    gyr = w_s[:n] + rng.normal(0, spec.gyro_bias_rad_s, 3) + rng.normal(0, sig_g, (n, 3))
    acc = np.round(acc / spec.accel_lsb_m_s2) * spec.accel_lsb_m_s2
    gyr = np.round(gyr / spec.gyro_lsb_rad_s) * spec.gyro_lsb_rad_s
    stamp = boot + t * (1.0 + 1e-6 * clock_ppm) + rng.normal(0, spec.stamp_jitter_s, n)
    return ImuTrace(time_s=t, stamp_s=stamp, accel=acc, gyro=gyr)


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    return np.cross(a, np.broadcast_to(b, a.shape))


def _tilt(theta: FloatArray) -> FloatArray:
    """θ × e_z = [θy, −θx, 0] per row."""
    out = np.zeros_like(theta)
    out[:, 0] = theta[:, 1]
    out[:, 1] = -theta[:, 0]
    return out


def simulate_flight(spec: IsolatorSpec, config: FlightSimConfig, isolator: Isolator | None = None,
                    ) -> SimulatedFlight:
    """Simulate one flight (see the module docstring for the physics).

    Parameters
    ----------
    spec
        Isolator description; its ``[random_vibration]`` PSD drives the base.
    config
        Flight settings.
    isolator
        The intact isolator to fly (default ``spec.isolator``).

    Raises
    ------
    FlightSpecError
        Bad rates or duration; a description without ``[random_vibration]``.
    bench.faults.FaultSpecError
        A fault a flight does not take, or a leg the isolator does not have.
    """
    with threadpool_limits(limits=1, user_api="blas"):
        return _simulate(spec, config, isolator)


def _simulate(spec: IsolatorSpec, config: FlightSimConfig, isolator: Isolator | None) -> SimulatedFlight:
    iso = isolator or spec.isolator
    d_base, d_pay = _check(config, iso)
    if spec.random_vibration is None:
        raise FlightSpecError(f"{spec.source}: no [random_vibration] table to excite a flight with")
    psd = spec.random_vibration
    rng = np.random.default_rng(config.seed)
    fs = config.internal_rate_hz
    dt = 1.0 / fs
    n = int(round(config.duration_s * fs)) + 1
    t = np.arange(n) * dt
    # base motion
    a_vib = np.zeros((n, 3))
    taxes = [ax for ax in psd.axes if ax in ("Tx", "Ty", "Tz")]
    noise = _psd_noise(psd, n, fs, rng, len(taxes)) * config.excitation_scale
    for i, ax in enumerate(taxes):
        a_vib[:, ("Tx", "Ty", "Tz").index(ax)] = noise[:, i]
    _, _, a_man = _manoeuvres(t, config.manoeuvre_accel_m_s2 / (2 * np.pi * 0.1) ** 2, rng, 0.03, 0.2)
    theta_b, omega_b, alpha_b = _manoeuvres(t, config.tilt_rms_rad, rng, 0.03, 0.3)
    acc_b = a_vib + a_man
    h = iso.layout.height
    ez = np.array([0.0, 0.0, 1.0])
    p_dd_t = np.empty((6, n))  # base input p̈, (DOF, sample)
    p_dd_t[:3] = (acc_b + _cross(alpha_b, h * ez)).T
    p_dd_t[3:] = alpha_b.T
    # payload relative motion, model switched at each fault
    times = sorted({f.time_s for f in config.faults if f.time_s < config.duration_s})
    edges = [0] + [min(int(np.ceil(tf * fs)), n) for tf in times] + [n]
    x = np.zeros((12, n))
    q_dd = np.zeros((n, 6))
    x0: FloatArray = np.zeros(12)
    for seg, (i0, i1) in enumerate(zip(edges[:-1], edges[1:], strict=True)):
        cond = iso
        t_seg = times[seg - 1] if seg > 0 else -1.0
        for f in sorted(config.faults, key=lambda f: f.time_s):
            if f.time_s <= t_seg:
                cond = cond.with_degraded_leg(f.leg, f.fraction)
        if i1 <= i0:
            continue
        sm = system_matrices(cond, config.formulation)
        sm.require_constrained()
        rm = relative_model(sm)
        dm = foh_discretise(rm.a, rm.b, dt)
        nxt = p_dd_t[:, i0 + 1:i1 + 1] if i1 < n else np.hstack([p_dd_t[:, i0 + 1:i1], p_dd_t[:, -1:]])
        drive = dm.b0 @ p_dd_t[:, i0:i1] + dm.b1 @ nxt
        xs, x0 = modal_recursion(dm.phi, drive, x0)
        x[:, i0:i1] = xs
        q_dd[i0:i1] = (rm.accel_output @ xs).T
    z_r, zd_r = x[3:6].T, x[9:12].T
    q_r = z_r + theta_b
    qd_r = zd_r + omega_b
    g_ez = G0 * ez
    r_b = np.asarray(config.base_imu.position_m, float)
    r_p = np.asarray(config.payload_imu.position_m, float)
    f_base = acc_b + g_ez - G0 * _tilt(theta_b)
    if np.any(r_b):
        f_base += _cross(alpha_b, r_b)
    f_pay = q_dd[:, :3] + g_ez - G0 * _tilt(q_r)
    if np.any(r_p):
        f_pay += _cross(q_dd[:, 3:], r_p)
    base = _imu(config.base_imu, d_base, t, f_base, omega_b, rng, config.boot_offset_s, config.clock_ppm)
    payload = _imu(config.payload_imu, d_pay, t, f_pay, qd_r, rng, config.boot_offset_s, config.clock_ppm)
    return SimulatedFlight(config=config, base=base, payload=payload, isolator=iso)


def _losses(n: int, times: FloatArray, config: FlightSimConfig, rng: np.random.Generator) -> NDArray[np.bool_]:
    lost = rng.random(n) < config.loss_probability
    bursts = rng.poisson(config.burst_rate_per_s * config.duration_s)
    for start in rng.uniform(0, config.duration_s, bursts):
        length = rng.integers(2, 21) / 2 / 200.0  # 2 … 20 messages of the two 200 Hz streams
        lost |= (times >= start) & (times < start + length)
    return lost


def write_flight_tlog(flight: SimulatedFlight, target: str | Path | BinaryIO, system_id: int = 1,
                      component_id: int = 154, base_id: int = 0, payload_id: int = 1,
                      signing: SigningKey | None = None) -> int:
    """Write ``flight`` as a .tlog (pymavlink encoder, 8-byte receive stamp per frame).

    With ``signing`` every frame is MAVLink 2 signed with that key and link id.

    Besides the two HIGHRES_IMU streams the log holds 1 Hz HEARTBEATs of the turret and of the autopilot
    (component 1) and the autopilot's 10 Hz ATTITUDE, as a real log would.

    Returns
    -------
    int
        Frames written.
    """
    cfg = flight.config
    rng = np.random.default_rng([cfg.seed, 0x71061])
    entries: list[tuple[float, int, int]] = []  # (send time, kind, index)
    for kind, trace in ((0, flight.base), (1, flight.payload)):
        entries += [(float(tt), kind, i) for i, tt in enumerate(trace.time_s)]
    hb = np.arange(0.0, cfg.duration_s, 1.0)
    entries += [(float(tt) + 0.0003, 2, i) for i, tt in enumerate(hb)]
    att = np.arange(0.0, cfg.duration_s, 0.1)
    entries += [(float(tt) + 0.0007, 3, i) for i, tt in enumerate(att)]
    send = np.array([e[0] for e in entries])
    lost = _losses(send.size, send, cfg, rng)
    lost[[i for i, e in enumerate(entries) if e[1] >= 2]] = False
    recv = send + cfg.latency_s + rng.exponential(cfg.latency_jitter_s, send.size)
    recv[0] = min(recv.min(), recv[0])
    dup = rng.random(send.size) < cfg.duplicate_probability
    order = np.argsort(recv, kind="stable")
    t0 = float(recv[order[0]])
    with TlogWriter(target, signing=signing) as w:
        from pymavlink.dialects.v20 import ardupilotmega as mav

        turret = w.encoder(system_id, component_id)
        autopilot = w.encoder(system_id, 1)
        for j in order:
            if lost[j]:
                continue
            _, kind, i = entries[j]
            stamp = cfg.start_unix_s + float(recv[j]) - t0
            if kind < 2:
                tr = flight.base if kind == 0 else flight.payload
                a, g = tr.accel[i], tr.gyro[i]
                msg = turret.highres_imu_encode(
                    int(round(tr.stamp_s[i] * 1e6)), float(a[0]), float(a[1]), float(a[2]), float(g[0]),
                    float(g[1]), float(g[2]), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 20.0, 0x3F,
                    base_id if kind == 0 else payload_id)
                frame = w.write_message(msg, system_id, component_id, stamp)
                if dup[j]:
                    w.write_frame(frame, stamp + 1e-4)
            elif kind == 2:
                for enc, comp, typ in ((turret, component_id, mav.MAV_TYPE_GIMBAL),
                                       (autopilot, 1, mav.MAV_TYPE_QUADROTOR)):
                    w.write_message(enc.heartbeat_encode(typ, mav.MAV_AUTOPILOT_GENERIC, 0, 0, 4),
                                    system_id, comp, stamp)
            else:
                w.write_message(autopilot.attitude_encode(int((cfg.boot_offset_s + att[i]) * 1000), 0.0, 0.0,
                                                          0.0, 0.0, 0.0, 0.0), system_id, 1, stamp)
        return w.frames


def simulate_to_tlog(spec: IsolatorSpec, config: FlightSimConfig, target: str | Path | BinaryIO,
                     ) -> SimulatedFlight:
    """Simulate and write in one call; returns the simulated flight (its truth)."""
    flight = simulate_flight(spec, config)
    write_flight_tlog(flight, target)
    return flight
