"""Base and payload IMU samples → the model's base input p̈ and payload measurements, on one time grid.

Conventions (docs/contracts.md): an accelerometer at r (platform axes, about its platform's centre) with
orientation R reads f = Rᵀ (ẍ + θ̈ × r + g0 e_z − g0 θ × e_z); a gyro reads Rᵀ θ̇.  The model's twists are
about its reference point ρ (payload frame; the payload centre for the rigid-body default), the base twist
being p = [x_B + θ_B × (h e_z + ρ), θ_B].

The band-pass pre-filter (same filter on every channel, so the linear input–output relation is kept)
removes biases, gravity and slow manoeuvres below the isolator's band and noise above it.

Angular accelerations come from the gyros through a wide-band differentiator (:func:`rate_differentiator`,
exact to 0.1 % up to 0.4 × the rate; a central difference passes a sine at 0.4 × the rate with only
sin(0.8π)/(0.8π) = 0.23 of its derivative).  The model input p̈ is then equalised for the hypothesis
bank's first-order hold (:func:`hold_equaliser`): that hold sees a sampled sine at f through
sinc²(f dt) (:mod:`ident.dynamics.discretise`; 0.57 at 0.4 × the rate), so the input is passed through
1/sinc²(f dt), after which the hold's linear interpolant carries the band-limited input's amplitude in
the band.  Without either, the high-frequency input looks weaker than the payload's answer and a
softened leg reads stiffer (on a real airframe whose vibration lies mostly above the isolator's modes,
a 60 % leg read 0.68 at 100 Hz).  Both are symmetric (non-causal) FIR filters of a few samples'
half-length: the first and last :data:`EDGE_SAMPLES` samples of a record fall back to a central
difference and to no equalisation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import convolve1d
from scipy.signal import butter, sosfilt

from ident.errors import InputError
from ident.kinematics.frames import G0
from ident.linalg import FloatArray

GAP_FACTOR = 1.5
DIFF_HALF_TAPS = 12
"""Half-length of the differentiator (:func:`rate_differentiator`), samples."""
EQ_HALF_TAPS = 8
"""Half-length of the hold equaliser (:func:`hold_equaliser`), samples."""
EDGE_SAMPLES = DIFF_HALF_TAPS + EQ_HALF_TAPS
"""Samples at either end of a record where the FIR filters fall back (see the module docstring)."""
FIT_TOP = 0.42
"""Both FIR filters are fitted (least squares) from 0 to this fraction of the sample rate."""


@dataclass(frozen=True)
class ImuGeometry:
    """Where an IMU sits: position about its platform's centre (m) and orientation (columns = sensor axes)."""

    position_m: FloatArray
    orientation: FloatArray

    @staticmethod
    def centred() -> ImuGeometry:
        """At the platform centre, axes along the platform's."""
        return ImuGeometry(np.zeros(3), np.eye(3))


@dataclass(frozen=True)
class AlignedImus:
    """Both IMUs on one regular time grid.

    Attributes
    ----------
    time_s : (n,) array
        Grid times (s, on the time base the samples were given in).
    rate_hz : float
    base_accel, base_gyro, payload_accel, payload_gyro : (n, 3) arrays
        Sensor-axis readings (m/s², rad/s), interpolated where a sample was missing.
    valid : (n,) bool array
        False where either stream had to be bridged over missing samples.
    """

    time_s: FloatArray
    rate_hz: float
    base_accel: FloatArray
    base_gyro: FloatArray
    payload_accel: FloatArray
    payload_gyro: FloatArray
    valid: NDArray[np.bool_]


def _regular_times(t: FloatArray, period: float) -> tuple[NDArray[np.int64], float, float]:
    """Sample indices of a regularly sampled stream with jittered stamps, and the fitted t0, period."""
    # index steps from neighbouring stamps (robust to jitter and to slow clock drift), then a straight-line
    # fit of the stamps over the indices for the exact period and phase
    steps = np.maximum(np.rint(np.diff(t) / period).astype(np.int64), 1)
    k = np.concatenate([[0], np.cumsum(steps)])
    if k.size >= 3 and k[-1] > 0:
        kf = k.astype(float)
        kc = kf - kf.mean()  # least-squares line through (k, t), centred: the same fit as polyfit(k, t, 1)
        tm = float(t.mean())
        slope = float(kc @ (t - tm)) / float(kc @ kc)
        return k, tm - slope * float(kf.mean()), slope
    return k, float(t[0]), period


def align_imus(base_time_s: FloatArray, base_accel: FloatArray, base_gyro: FloatArray,
               payload_time_s: FloatArray, payload_accel: FloatArray, payload_gyro: FloatArray,
               ) -> AlignedImus:
    """Put both IMU streams on the base stream's regular grid (fitted to its jittered stamps).

    Raises
    ------
    InputError
        When either stream has fewer than 10 samples or the two do not overlap in time.
    """
    for name, t in (("base", base_time_s), ("payload", payload_time_s)):
        if t.size < 10:
            raise InputError(f"{name} IMU: {t.size} samples, need at least 10")
    period = float(np.median(np.diff(base_time_s)))
    if not period > 0:
        raise InputError("base IMU: time stamps do not increase")
    kb, t0b, per_b = _regular_times(base_time_s, period)
    pp = float(np.median(np.diff(payload_time_s)))
    kp, t0p, per_p = _regular_times(payload_time_s, pp)
    tb_fit = t0b + kb * per_b
    tp_fit = t0p + kp * per_p
    start = max(tb_fit[0], tp_fit[0])
    stop = min(tb_fit[-1], tp_fit[-1])
    if stop - start < 10 * per_b:
        raise InputError("base and payload IMU streams do not overlap in time")
    k0 = int(np.ceil((start - t0b) / per_b - 1e-9))
    k1 = int(np.floor((stop - t0b) / per_b + 1e-9))
    grid_k = np.arange(k0, k1 + 1)
    grid = t0b + grid_k * per_b

    def onto(t_fit: FloatArray, k: NDArray[np.int64], per: float, accel: FloatArray,
             gyro: FloatArray) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
        acc, gyr = (np.column_stack([np.interp(grid, t_fit, v[:, i]) for i in range(v.shape[1])])
                    for v in (accel, gyro))
        # neighbours of each grid time in this stream must be consecutive samples
        pos = np.clip(np.searchsorted(t_fit, grid, side="right"), 1, t_fit.size - 1)
        ok = (k[pos] - k[pos - 1]) <= 1
        exact = np.abs(t_fit[np.clip(pos - 1, 0, None)] - grid) < 1e-3 * per
        return acc, gyr, ok | exact

    ba, bg, okb = onto(tb_fit, kb, per_b, base_accel, base_gyro)
    pa, pg, okp = onto(tp_fit, kp, per_p, payload_accel, payload_gyro)
    return AlignedImus(time_s=grid, rate_hz=1.0 / per_b, base_accel=ba, base_gyro=bg, payload_accel=pa,
                       payload_gyro=pg, valid=okb & okp)


@dataclass(frozen=True)
class MotionChannels:
    """Band-passed model input and payload measurements.

    Attributes
    ----------
    time_s : (n,) array
    dt : float
    base_input : (n, 6) array
        p̈ about the model's reference point (m/s², rad/s²).
    payload_output : (n, 6) array
        Measured payload quantities the hypothesis models predict: q̈_t (m/s², translational acceleration
        of the reference point) and the relative angular rate q̇_r − θ̇_B (rad/s).
    payload_accel : (n, 6) array
        q̈ (translations and angular accelerations) of the reference point, for the frequency tracks ((0, 6)
        when :func:`motion_channels` was told they are not wanted).
    valid : (n,) bool array
    """

    time_s: FloatArray
    dt: float
    base_input: FloatArray
    payload_output: FloatArray
    payload_accel: FloatArray
    valid: NDArray[np.bool_]


def band_filter(rate_hz: float, band_hz: tuple[float, float]) -> FloatArray:
    """Second-order sections of the pre-filter: 2nd-order Butterworth high-pass, 4th-order low-pass."""
    lo, hi = band_hz
    if not 0 < lo < hi < rate_hz / 2:
        raise InputError(f"health band {band_hz} Hz: need 0 < low < high < {rate_hz / 2:g} Hz (Nyquist)")
    hp = butter(2, lo, "highpass", fs=rate_hz, output="sos")
    lp = butter(4, hi, "lowpass", fs=rate_hz, output="sos")
    return np.vstack([hp, lp])


def rate_differentiator(half_taps: int = DIFF_HALF_TAPS) -> FloatArray:
    """Antisymmetric FIR differentiator, least-squares fitted to jω (relative error) up to :data:`FIT_TOP` × the
    rate.

    Returns
    -------
    (half_taps,) array
        c_k, k = 1 … half_taps: ẋ[n] ≈ Σ_k c_k (x[n+k] − x[n−k]) / dt, whose response is
        2j Σ_k c_k sin(k ω dt) / dt.
    """
    w = np.linspace(2 * np.pi * 0.002, 2 * np.pi * FIT_TOP, 2000)
    basis = 2 * np.sin(np.outer(w, np.arange(1, half_taps + 1))) / w[:, None]  # relative error
    coef: FloatArray = np.linalg.lstsq(basis, np.ones_like(w), rcond=None)[0]
    return coef


def hold_equaliser(half_taps: int = EQ_HALF_TAPS) -> FloatArray:
    """Symmetric FIR 1/sinc²(f dt), least-squares fitted from 0 to :data:`FIT_TOP` × the rate (held at that
    value above it, weighted 0.1 there).

    Returns
    -------
    (2 half_taps + 1,) array
        Taps h[−half_taps … half_taps] (h[k] = h[−k]), unit gain at 0 Hz.
    """
    w = np.linspace(0.0, np.pi, 2000)
    f = w / (2 * np.pi)  # cycles per sample
    target = 1.0 / np.sinc(np.minimum(f, FIT_TOP)) ** 2
    weight = np.where(f <= FIT_TOP, 1.0, 0.1)
    basis = np.hstack([np.ones((w.size, 1)), 2 * np.cos(np.outer(w, np.arange(1, half_taps + 1)))])
    a = np.linalg.lstsq(basis * weight[:, None], target * weight, rcond=None)[0]
    a = a / (a[0] + 2 * a[1:].sum())  # exactly 1 at 0 Hz
    taps: FloatArray = np.concatenate([a[:0:-1], a])
    return taps


def differentiate(x: FloatArray, dt: float) -> FloatArray:
    """Time derivative of uniformly sampled ``x`` (n, c) along axis 0 (:func:`rate_differentiator`; a central
    difference within its half-length of either end)."""
    c = rate_differentiator()
    m = c.size
    if x.shape[0] <= 2 * m:
        return np.gradient(x, dt, axis=0) if x.shape[0] > 1 else np.zeros_like(x)
    kernel = np.concatenate([-c[::-1], [0.0], c]) / dt  # correlation weights on x[n−m … n+m]
    out = convolve1d(x, kernel[::-1], axis=0, mode="nearest")  # convolve1d convolves: flip
    out[:m] = np.gradient(x[:m + 1], dt, axis=0)[:m]  # the ends: np.gradient's differences
    out[-m:] = np.gradient(x[-m - 1:], dt, axis=0)[1:]
    return out


def equalise_hold(u: FloatArray) -> FloatArray:
    """``u`` (n, c) through :func:`hold_equaliser` along axis 0 (unchanged within its half-length of either end)."""
    h = hold_equaliser()
    m = (h.size - 1) // 2
    out = u.copy()
    if u.shape[0] > 2 * m:
        out[m:-m] = convolve1d(u, h, axis=0, mode="nearest")[m:-m]
    return out


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """a × b for rows a (n, 3) and one vector b (3,), with ``np.cross``'s own products and differences."""
    b = np.asarray(b, float)
    out = np.empty(a.shape)
    np.subtract(a[:, 1] * b[2], a[:, 2] * b[1], out=out[:, 0])
    np.subtract(a[:, 2] * b[0], a[:, 0] * b[2], out=out[:, 1])
    np.subtract(a[:, 0] * b[1], a[:, 1] * b[0], out=out[:, 2])
    return out


def motion_channels(imus: AlignedImus, base: ImuGeometry, payload: ImuGeometry, height_m: float,
                    reference_point: FloatArray, band_hz: tuple[float, float] = (2.0, 40.0),
                    with_payload_accel: bool = True) -> MotionChannels:
    """Model input and measurements from aligned IMU readings (see the module docstring).

    ``with_payload_accel``: also band-pass q̈ for the frequency tracks (else ``payload_accel`` is (0, 6)).
    """
    dt = 1.0 / imus.rate_hz
    sos = band_filter(imus.rate_hz, band_hz)
    rb = np.asarray(base.orientation, float)
    rp = np.asarray(payload.orientation, float)
    w_b = imus.base_gyro @ rb.T
    w_p = imus.payload_gyro @ rp.T
    w_b = w_b - w_b.mean(axis=0)
    w_p = w_p - w_p.mean(axis=0)
    f_b = imus.base_accel @ rb.T
    f_p = imus.payload_accel @ rp.T
    a_b = differentiate(w_b, dt)
    a_p = differentiate(w_p, dt)
    th_b = np.cumsum(w_b, axis=0) * dt
    th_p = np.cumsum(w_p, axis=0) * dt
    ez = np.array([0.0, 0.0, 1.0])
    rho = np.asarray(reference_point, float)
    # base centre acceleration (specific force form), then the base twist's translation at the reference
    acc_bc = f_b - _cross(a_b, np.asarray(base.position_m, float)) - G0 * ez + G0 * _cross(th_b, ez)
    p_t = acc_bc + _cross(a_b, height_m * ez + rho)
    acc_pc = f_p - _cross(a_p, np.asarray(payload.position_m, float)) - G0 * ez + G0 * _cross(th_p, ez)
    q_t = acc_pc + _cross(a_p, rho)
    u = np.hstack([p_t, a_b])
    y = np.hstack([q_t, w_p - w_b])
    u = equalise_hold(sosfilt(sos, u - u[:1], axis=0))
    y = sosfilt(sos, y - y[:1], axis=0)
    qa = np.zeros((0, 6))
    if with_payload_accel:
        qa = np.hstack([q_t, a_p])
        qa = sosfilt(sos, qa - qa[:1], axis=0)
    return MotionChannels(time_s=imus.time_s, dt=dt, base_input=u, payload_output=y, payload_accel=qa,
                          valid=imus.valid)
