"""Simulated flights: base vibration, manoeuvres and gravity, the isolator's answer, two IMUs, a real tlog.

Physics (DESIGN.md §2, docs/contracts.md sensor physics)
    The base platform moves with a translation x_B(t) (random vibration drawn from the isolator file's
    ``[random_vibration]`` PSD, plus slow manoeuvres) and small rotations θ_B(t) (slow manoeuvres), or
    with a real airframe's measured motion (:mod:`bench.sim.flight_base`, ``health simulate --base-from``).  The
    payload's answer comes from the bench's own plant, :class:`bench.sim.plant.IsolatorPlant` (built from
    M, K, C in absolute coordinates, stepped exactly with the cubic-Hermite hold), driven by the base
    twist about the model's reference point; it is not the health bank's relative-coordinate model.  A
    fault switches the plant's matrices at its time; the state (q, q̇) is continuous across the switch.
    :func:`flight_truth` gives this truth on the internal grid; :func:`simulate_flight` samples it.

Excitation band
    The physics runs at ``internal_rate_hz`` (600 Hz by default, three times the IMU rate) and the PSD is
    synthesised (random-phase lines, :func:`ident.dynamics.synthesis.random_phase_signal`, with the
    displacement and velocity the plant needs as its exact integrals) up to 45 % of that rate (270 Hz,
    not the table's 2000 Hz): the IMUs' anti-alias filter (a polyphase FIR decimator,
    :func:`scipy.signal.resample_poly`, the kind of digital filter MEMS IMUs apply) removes everything
    above their 100 Hz Nyquist frequency anyway (its stop band is some 50 dB down), so the truncated band
    changes neither IMU's samples noticeably while keeping the simulation fast (a few ms of CPU per
    simulated second).  A higher internal rate widens the band (``internal_rate_hz = 4400`` covers the
    whole table).

IMUs
    Each IMU samples specific force and angular rate at its position and orientation (the sensor model of
    :mod:`ident.kinematics.sensors`), filters and decimates to its rate, adds a constant bias, white noise
    (given as a noise density) and quantises to its LSB.  Its time stamps carry the vehicle clock (boot
    offset, a rate error in ppm) and a small jitter; the ground station's receive stamps carry a latency
    with jitter (which reorders a few frames).  Messages are occasionally lost (single losses and bursts)
    and duplicated.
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
from bench.sim.flight_base import BaseMotion, BaseMotionError, psd_base_motion
from bench.sim.plant import IsolatorPlant, PlantResponse
from drivers.mavlink.writer import TlogWriter
from ident.kinematics.frames import G0
from ident.kinematics.sensors import angular_rate, specific_force
from ident.linalg import FloatArray
from ident.model.formulation import system_matrices
from ident.model.isolator import Isolator
from ident.model.isolator_file import IsolatorSpec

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
        ``broken-leg``, ``degraded-leg`` and ``degrading-leg`` (a linear ramp, :data:`RAMP_STEP_S`) faults,
        each from its ``time_s``.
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
    """A simulated flight: both IMU traces, the truth, the settings.

    ``base_source`` is ``"psd"`` or the log the base motion came from, ``log_start_s`` the flight's start
    in that log (s since its first message) and ``assumptions`` what that base motion assumes
    (:mod:`bench.sim.flight_base`).
    """

    config: FlightSimConfig
    base: ImuTrace
    payload: ImuTrace
    isolator: Isolator
    base_source: str = "psd"
    log_start_s: float = 0.0
    assumptions: tuple[str, ...] = ()

    def fraction_at(self, leg: int, time_s: float) -> float:
        """True stiffness fraction of ``leg`` at ``time_s`` (1 intact, 0 broken; a ramp followed exactly)."""
        frac = 1.0
        for f in sorted(self.config.faults, key=lambda f: f.time_s):
            if f.leg == leg and f.time_s <= time_s:
                frac = f.fraction_at(time_s, frac)
        return frac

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


def _imu(spec: ImuModel, decim: int, t_int: FloatArray, force: FloatArray, rate: FloatArray,
         rng: np.random.Generator, boot: float, clock_ppm: float) -> ImuTrace:
    """Readings in sensor axes → anti-alias filter, decimate, bias, noise, quantise; stamps with jitter."""
    f_s, w_s = force, rate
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


@dataclass(frozen=True)
class FlightTruth:
    """The true motion of a simulated flight on the internal grid.

    Attributes
    ----------
    time_s : (n,) array
        Internal grid instants (s since the log start).
    base : PlantResponse
        Base platform twist, rate, acceleration about its centre B (m, rad, …), (n, 6) each.
    payload : PlantResponse
        Payload platform motion about its centre, from the plant.
    plant : IsolatorPlant
        The plant that produced ``payload`` (in its condition and state at the end of the flight).
    """

    time_s: FloatArray
    base: PlantResponse
    payload: PlantResponse
    plant: IsolatorPlant


RAMP_STEP_S = 1.0
"""A ``degrading-leg`` ramp is flown as a staircase of this step (s): the plant's matrices switch at each step
(state continuous), each stair at the ramp's value at its midpoint (0.022 % of stiffness per step for
40 % over 30 minutes)."""


def _condition_segments(iso: Isolator, config: FlightSimConfig, fs: float, n: int
                        ) -> list[tuple[int, int, Isolator]]:
    """(first step, end step, isolator) per stretch of constant condition; step k → k+1 uses its stretch's."""
    cuts = {f.time_s for f in config.faults}
    for f in config.faults:
        if f.kind == "degrading-leg":
            steps = max(int(np.ceil(f.ramp_s / RAMP_STEP_S)), 1)
            cuts |= {f.time_s + f.ramp_s * i / steps for i in range(1, steps + 1)}
    times = sorted(t for t in cuts if t < config.duration_s)
    edges = [0] + [min(int(np.ceil(tf * fs)), n) for tf in times] + [n]
    out = []
    for seg, (i0, i1) in enumerate(zip(edges[:-1], edges[1:], strict=True)):
        if i1 <= i0:
            continue
        t_seg = times[seg - 1] if seg > 0 else -1.0
        t_mid = 0.5 * (i0 + i1) / fs
        fracs: dict[int, float] = {}
        for f in sorted(config.faults, key=lambda f: f.time_s):
            if f.time_s <= t_seg:
                fracs[f.leg] = f.fraction_at(t_mid, fracs.get(f.leg, 1.0))
        cond = iso
        for leg, frac in fracs.items():
            cond = cond.with_degraded_leg(leg, frac)
        out.append((i0, i1, cond))
    return out


def flight_truth(spec: IsolatorSpec, config: FlightSimConfig, isolator: Isolator | None = None,
                 rng: np.random.Generator | None = None, base: BaseMotion | None = None) -> FlightTruth:
    """The base motion and the plant's payload answer of one flight (module docstring), internal grid.

    Parameters
    ----------
    spec, config, isolator
        As :func:`simulate_flight`.
    rng
        Random source (default: seeded with ``config.seed``); :func:`simulate_flight` goes on drawing the
        IMU errors from it.
    base
        The base platform's motion on the internal grid (:mod:`bench.sim.flight_base`, e.g. from a real
        log); default the PSD and manoeuvres of the module docstring.

    Raises
    ------
    FlightSpecError
        Bad rates, fault legs or duration; a description without ``[random_vibration]``.
    """
    iso = isolator or spec.isolator
    _check(config, iso)
    rng = np.random.default_rng(config.seed) if rng is None else rng
    fs = config.internal_rate_hz
    dt = 1.0 / fs
    n = int(round(config.duration_s * fs)) + 1
    t = np.arange(n) * dt
    if base is None:
        try:
            base = psd_base_motion(spec, n, fs, rng, config.excitation_scale, config.manoeuvre_accel_m_s2,
                                   config.tilt_rms_rad)
        except BaseMotionError as exc:
            raise FlightSpecError(str(exc)) from None
    elif base.time_s.size < n or abs(base.time_s[1] - base.time_s[0] - dt) > 1e-9 * dt:
        raise FlightSpecError(f"base motion {base.source}: {base.time_s.size} samples at "
                              f"{1.0 / (base.time_s[1] - base.time_s[0]):g} Hz, the flight needs {n} at {fs:g} Hz")
    x_b, v_b, a_b = base.twist[:n], base.rate[:n], base.accel[:n]
    segments = _condition_segments(iso, config, fs, n)
    plant: IsolatorPlant | None = None
    p: FloatArray = x_b
    p_dot: FloatArray = v_b
    q = np.empty((n, 6))
    qd = np.empty((n, 6))
    qdd = np.zeros((n, 6))
    for i0, i1, cond in segments:
        sm = system_matrices(cond, config.formulation)
        if plant is None:
            plant = IsolatorPlant(sm, dt, height_m=iso.layout.height)
            p, p_dot = plant.base_input(x_b), plant.base_input(v_b)
            # the payload starts moving with the base: no relative motion, no isolator force
            plant.reset(np.concatenate([p[0], p_dot[0]]), np.concatenate([p[0], p_dot[0]]))
            q[0], qd[0] = p[0], p_dot[0]
        else:
            plant.switch_matrices(sm)
        hi = min(i1 + 1, n)
        if hi > i0 + 1:
            r = plant.advance(p[i0 + 1:hi], p_dot[i0 + 1:hi])
            q[i0 + 1:hi], qd[i0 + 1:hi], qdd[i0 + 1:hi] = r.twist, r.rate, r.accel
    assert plant is not None
    payload = plant.payload_about_centre(PlantResponse(time_s=t, twist=q, rate=qd, accel=qdd, jerk=None))
    base_response = PlantResponse(time_s=t, twist=x_b, rate=v_b, accel=a_b, jerk=None)
    return FlightTruth(time_s=t, base=base_response, payload=payload, plant=plant)


def simulate_flight(spec: IsolatorSpec, config: FlightSimConfig, isolator: Isolator | None = None,
                    base: BaseMotion | None = None) -> SimulatedFlight:
    """Simulate one flight (see the module docstring for the physics).

    Parameters
    ----------
    spec
        Isolator description; its ``[random_vibration]`` PSD drives the base.
    config
        Flight settings.
    isolator
        The intact isolator to fly (default ``spec.isolator``).
    base
        The base platform's motion (default: from the PSD), as :func:`flight_truth`.

    Raises
    ------
    FlightSpecError
        Bad rates or duration; a description without ``[random_vibration]``.
    bench.faults.FaultSpecError
        A fault a flight does not take, or a leg the isolator does not have.
    """
    with threadpool_limits(limits=1, user_api="blas"):
        return _simulate(spec, config, isolator, base)


def _simulate(spec: IsolatorSpec, config: FlightSimConfig, isolator: Isolator | None,
              base: BaseMotion | None) -> SimulatedFlight:
    iso = isolator or spec.isolator
    d_base, d_pay = _check(config, iso)
    rng = np.random.default_rng(config.seed)
    truth = flight_truth(spec, config, iso, rng, base)
    traces = []
    for imu, motion, decim in ((config.base_imu, truth.base, d_base), (config.payload_imu, truth.payload, d_pay)):
        rot = np.asarray(imu.orientation, float)
        force = specific_force(np.asarray(imu.position_m, float), rot, motion.twist, motion.accel)
        traces.append(_imu(imu, decim, truth.time_s, force, angular_rate(rot, motion.rate), rng,
                           config.boot_offset_s, config.clock_ppm))
    src = base or BaseMotion(truth.time_s[:0], truth.base.twist[:0], truth.base.rate[:0], truth.base.accel[:0])
    return SimulatedFlight(config=config, base=traces[0], payload=traces[1], isolator=iso, base_source=src.source,
                           log_start_s=src.log_start_s, assumptions=src.assumptions)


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


