"""Base-platform motion of a simulated flight: synthetic (PSD + manoeuvres) or from a real airframe log.

Both sources give the base twist about the platform centre B, its rate and its acceleration on the
simulation's internal grid, three arrays that are exact derivatives of one another (the plant's
cubic-Hermite hold takes the twist and its rate; the base IMU reads the acceleration and the tilt).

From a real log (:func:`airframe_base_motion`)
    The log's airframe IMU (:func:`drivers.onboard.airframe_motion_from_log`: specific force and angular
    rate, FRD turned into the isolator's Z-up axes, linearly interpolated onto a uniform grid at the
    log's rate, then ``resample_poly`` to the internal rate) becomes the base platform's motion under
    these assumptions, each stated:

    * **Placement.** The airframe IMU sits at the base platform centre B and the airframe is rigid
      between that IMU and the mounting plate, with the isolator's X along the airframe's forward axis:
      the platform's motion is the IMU's.  A lever arm r would add ω̇ × r + ω × (ω × r); it is ignored.
    * **Gravity and biases.** The per-axis mean of the specific force (gravity at the mean attitude plus
      the accelerometer bias) is removed; what remains is taken as the platform's translational
      acceleration.  The gyro's mean (its bias, and any steady turn) is removed likewise.  The
      simulated base IMU then reads the specific force of this motion, gravity projected on the small
      rotations included (:func:`ident.kinematics.sensors.specific_force`).
    * **Small rotations.** The plant and the sensor model are linear about the platform's mean attitude,
      so slow attitude changes are not followed: a zero-phase high-pass |H(f)| = (f/f_c)⁴ / (1 + (f/f_c)⁴)
      (``highpass_hz`` = f_c, 0.2 Hz by default) is applied to every channel; it leaves the 2–40 Hz band
      the monitor analyses untouched (|H| > 0.99999 from 2 Hz) and keeps the integrated angles small.
    * **Consistent derivatives.** Translation and rotation are integrated, and angular acceleration
      differentiated, in one spectral representation: with A(f) and W(f) the FFTs of the (tapered,
      zero-padded) acceleration and angular rate, x = F⁻¹[H A / (i2πf)²], ẋ = F⁻¹[H A / (i2πf)],
      ẍ = F⁻¹[H A], θ = F⁻¹[H W / (i2πf)], θ̇ = F⁻¹[H W], θ̈ = F⁻¹[i2πf H W].  Each is the exact
      derivative of the one before (a sum of sinusoids), so the plant, which steps exactly for such
      inputs, sees the same base as the base IMU.  The first and last second are faded in and out with a
      cosine taper (the spectral integrals need no wrap-around), and they count as settling time.
    * **Band.** The motion is band-limited below the log's Nyquist frequency (125 Hz for PX4's 250 Hz
      ``sensor_combined``), and below that by the sensor's and PX4's own filtering.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.fft import irfft, next_fast_len, rfft, rfftfreq
from scipy.signal.windows import tukey

from bench.errors import BenchError
from drivers.onboard import AirframeMotion, airframe_motion_from_log
from ident.dynamics.synthesis import random_phase_signal
from ident.linalg import FloatArray
from ident.model.isolator_file import IsolatorSpec

ASSUMPTIONS = (
    "airframe IMU at the base platform centre, airframe rigid to the mounting plate (lever arm ignored)",
    "isolator X along the airframe's forward axis; FRD turned to Z up by a half turn about X",
    "per-axis mean of specific force (gravity, bias) and of angular rate (bias, steady turn) removed",
    "zero-phase 4th-order high-pass at highpass_hz on every channel: small rotations about the mean attitude",
    "integrals and angular acceleration from one spectrum: exact derivatives of each other",
    "first and last second faded in and out (cosine taper)",
)


class BaseMotionError(BenchError):
    """The base motion cannot be made (a log too short, a bad setting)."""


@dataclass(frozen=True)
class BaseMotion:
    """Base platform motion about its centre B on the internal grid.

    Attributes
    ----------
    time_s : (n,) array
        Internal grid instants (s since the flight's start).
    twist, rate, accel : (n, 6) arrays
        [x, θ], its first and second time derivatives (m, rad; m/s, rad/s; m/s², rad/s²).
    source : str
        ``"psd"`` or the log and stream the motion came from.
    log_start_s : float
        Time of the flight's start in the source log (s since the log's first message; 0 for a PSD).
    assumptions : tuple of str
        Every assumption the source makes (empty for a PSD, whose model is the module docstring's).
    """

    time_s: FloatArray
    twist: FloatArray
    rate: FloatArray
    accel: FloatArray
    source: str = "psd"
    log_start_s: float = 0.0
    assumptions: tuple[str, ...] = ()


def _manoeuvres(t: FloatArray, rms: float, rng: np.random.Generator, f_lo: float, f_hi: float,
                ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Sum of 4 slow sinusoids per axis: value, first and second derivative, each (n, 3), exact."""
    k = 4
    f = rng.uniform(f_lo, f_hi, (3, k))
    ph = rng.uniform(0, 2 * np.pi, (3, k))
    amp = rms * np.sqrt(2.0 / k)
    w = 2 * np.pi * f.reshape(-1)  # (3k,), axis-major
    pick = np.kron(np.eye(3), np.ones((k, 1)))  # (3k, 3): sums each axis' k sinusoids
    out = [np.empty((t.size, 3)) for _ in range(3)]
    for lo in range(0, t.size, 65536):
        e = np.exp(1j * (t[lo:lo + 65536, None] * w[None, :] + ph.reshape(-1)[None, :]))
        out[0][lo:lo + 65536] = (amp * e.imag) @ pick
        out[1][lo:lo + 65536] = (amp * w * e.real) @ pick
        out[2][lo:lo + 65536] = (-amp * w**2 * e.imag) @ pick
    return out[0], out[1], out[2]


def psd_base_motion(spec: IsolatorSpec, n: int, fs: float, rng: np.random.Generator, excitation_scale: float,
                    manoeuvre_accel_m_s2: float, tilt_rms_rad: float) -> BaseMotion:
    """Random vibration on the ``[random_vibration]`` PSD's translation axes plus slow manoeuvres.

    Parameters
    ----------
    spec
        Isolator description with a ``[random_vibration]`` table.
    n, fs
        Internal grid length and rate (Hz).
    rng
        Random source (draws the vibration, then the manoeuvres).
    excitation_scale, manoeuvre_accel_m_s2, tilt_rms_rad
        As :class:`bench.sim.flight.FlightSimConfig`.
    """
    if spec.random_vibration is None:
        raise BaseMotionError(f"{spec.source}: no [random_vibration] table to excite a flight with")
    psd = spec.random_vibration
    dt = 1.0 / fs
    t = np.arange(n) * dt
    x_b = np.zeros((n, 6))
    v_b = np.zeros((n, 6))
    a_b = np.zeros((n, 6))
    taxes = [("Tx", "Ty", "Tz").index(ax) for ax in psd.axes if ax in ("Tx", "Ty", "Tz")]
    if taxes:
        n_fft = next_fast_len(n, real=True)  # synthesised on a fast FFT length, the first n samples kept
        disp, vel, acc = random_phase_signal(psd.evaluate_si, n_fft, dt, rng, orders=(-2, -1, 0),
                                             n_signals=len(taxes), f_max_hz=0.45 * fs)
        x_b[:, taxes] = excitation_scale * disp[:n]
        v_b[:, taxes] = excitation_scale * vel[:n]
        a_b[:, taxes] = excitation_scale * acc[:n]
    man = _manoeuvres(t, manoeuvre_accel_m_s2 / (2 * np.pi * 0.1) ** 2, rng, 0.03, 0.2)
    tilt = _manoeuvres(t, tilt_rms_rad, rng, 0.03, 0.3)
    for arr, m_tr, m_rot in zip((x_b, v_b, a_b), man, tilt, strict=True):
        arr[:, :3] += m_tr
        arr[:, 3:] = m_rot
    return BaseMotion(time_s=t, twist=x_b, rate=v_b, accel=a_b)


def base_motion_from_airframe(motion: AirframeMotion, n: int, highpass_hz: float = 0.2,
                              start_s: float = 0.0) -> BaseMotion:
    """The base platform's motion from a measured airframe motion (module docstring for every assumption).

    Parameters
    ----------
    motion
        Airframe specific force and angular rate, isolator axes, on a uniform grid at the internal rate.
    n
        Samples wanted (the flight's internal grid length).
    highpass_hz
        Corner f_c of the zero-phase high-pass (Hz).
    start_s
        Where in the log the flight starts (s after the grid's first sample).

    Raises
    ------
    BaseMotionError
        The log holds fewer than ``n`` samples after ``start_s``, or a bad corner frequency.
    """
    fs = motion.rate_hz
    if not 0 < highpass_hz < 1.0:
        raise BaseMotionError(f"base high-pass {highpass_hz} Hz: expected 0 < f_c < 1 Hz")
    i0 = int(round(start_s * fs))
    if i0 < 0 or i0 + n > len(motion):
        raise BaseMotionError(f"{motion.source}: {len(motion) / fs:.1f} s of airframe motion, the flight needs "
                              f"{(i0 + n) / fs:.1f} s")
    raw = np.hstack([motion.specific_force[i0:i0 + n], motion.angular_rate[i0:i0 + n]])
    raw = raw - raw.mean(axis=0)
    taper = tukey(n, alpha=min(1.0, 2.0 * fs / n))[:, None] if n > 2 * fs else np.ones((n, 1))
    n_fft = next_fast_len(2 * n, real=True)
    spec = rfft(raw * taper, n_fft, axis=0)
    f = rfftfreq(n_fft, 1.0 / fs)
    iw = 2j * np.pi * f
    x4 = (f / highpass_hz) ** 4
    h = x4 / (1.0 + x4)
    iw_safe = np.where(f > 0, iw, 1.0)
    s0 = spec * h[:, None]  # H A (translation) and H W (rotation)
    trans = s0[:, :3]
    rot = s0[:, 3:]

    def back(z: np.ndarray) -> FloatArray:
        out: FloatArray = irfft(z, n_fft, axis=0)[:n]
        return out

    twist = np.hstack([back(trans / iw_safe[:, None] ** 2), back(rot / iw_safe[:, None])])
    rate = np.hstack([back(trans / iw_safe[:, None]), back(rot)])
    accel = np.hstack([back(trans), back(rot * iw[:, None])])
    t = np.arange(n) / fs
    return BaseMotion(time_s=t, twist=twist, rate=rate, accel=accel, source=motion.source,
                      log_start_s=float(motion.time_s[0] + start_s), assumptions=ASSUMPTIONS)


def airframe_base_motion(path: str | Path, internal_rate_hz: float, duration_s: float | None = None,
                         start_s: float = 0.0, highpass_hz: float = 0.2) -> BaseMotion:
    """Base motion from a real PX4 ULog or ArduPilot DataFlash log's airframe IMU (instance 0, FRD).

    Parameters
    ----------
    path
        The log (format from its content).
    internal_rate_hz
        The simulation's internal rate (Hz): the log's IMU is resampled to it.
    duration_s
        Flight length (s); default all of the log after ``start_s``.
    start_s, highpass_hz
        As :func:`base_motion_from_airframe`.

    Raises
    ------
    BaseMotionError
        Too short a log.
    drivers.mavlink.errors.TelemetryError
        The log cannot be read, is a tlog or lacks the airframe IMU.
    """
    motion = airframe_motion_from_log(path, internal_rate_hz)
    avail = len(motion) - int(round(start_s * motion.rate_hz))
    n = avail if duration_s is None else int(round(duration_s * motion.rate_hz)) + 1
    if n < 2:
        raise BaseMotionError(f"{path}: no airframe motion after {start_s} s")
    return base_motion_from_airframe(motion, n, highpass_hz, start_s)
