"""Accelerometer and gyro samples logged in separate records, put on one time base.

PX4 ``sensor_accel`` / ``sensor_gyro`` and ArduPilot ``ACC`` / ``GYR`` carry the two sensors of one IMU
in separate messages whose sample times need not coincide.  :func:`pair_by_time` keeps the times of the
stream with fewer samples (the lower rate: no information is invented) and brings the other onto them:
exactly where a time is shared, otherwise by linear interpolation between its two neighbouring samples,
and only when they are at most :data:`~drivers.mavlink.streams.GAP_FACTOR` of its median period apart.
Samples of the kept stream outside the other's span or inside one of its gaps are dropped (the replay
then sees a gap).  No anti-alias filtering is applied: the two sensors of one IMU run at similar rates.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from drivers.mavlink.streams import GAP_FACTOR

Array = NDArray[np.float64]


def _sorted_unique(t: Array, v: Array) -> tuple[Array, Array]:
    order = np.argsort(t, kind="stable")
    ts, vs = t[order], v[order]
    keep = np.ones(ts.size, dtype=bool)
    keep[1:] = ts[1:] != ts[:-1]
    return ts[keep], vs[keep]


def resample_onto(t_target: Array, t_src: Array, v_src: Array) -> tuple[Array, NDArray[np.bool_]]:
    """Values of ``v_src`` (n_src, k) at times ``t_target`` (n,), and which targets could be given one.

    Returns
    -------
    values : (n, k) array
        Exact copies where a source time equals the target time, linear interpolation otherwise; NaN
        where ``ok`` is false.
    ok : (n,) bool array
        Target inside the source span and its bracketing source samples at most GAP_FACTOR median
        periods apart.
    """
    ts, vs = _sorted_unique(t_src, v_src)
    n = t_target.size
    out = np.full((n, vs.shape[1]), np.nan)
    if ts.size == 0 or n == 0:
        return out, np.zeros(n, dtype=bool)
    hi = np.searchsorted(ts, t_target, side="left")
    exact = (hi < ts.size) & (ts[np.minimum(hi, ts.size - 1)] == t_target)
    out[exact] = vs[hi[exact]]
    ok = exact.copy()
    if ts.size >= 2:
        period = float(np.median(np.diff(ts)))
        inner = ~exact & (hi > 0) & (hi < ts.size)
        lo_i, hi_i = hi[inner] - 1, hi[inner]
        span = ts[hi_i] - ts[lo_i]
        good = span <= GAP_FACTOR * period
        w = ((t_target[inner] - ts[lo_i]) / span)[:, None]
        vals = vs[lo_i] + w * (vs[hi_i] - vs[lo_i])
        idx = np.flatnonzero(inner)[good]
        out[idx] = vals[good]
        ok[idx] = True
    return out, ok


def pair_by_time(t_accel: Array, accel: Array, t_gyro: Array, gyro: Array) -> tuple[Array, Array, Array]:
    """Accelerometer and gyro samples on the time base of the one with fewer samples.

    Parameters
    ----------
    t_accel, t_gyro : (n_a,), (n_g,) arrays
        Sample times (s), in arrival order.
    accel, gyro : (n_a, 3), (n_g, 3) arrays

    Returns
    -------
    time_s : (n,) array
        The kept stream's times (arrival order, its duplicates left for the stream builder to count).
    accel, gyro : (n, 3) arrays
    """
    if t_gyro.size < t_accel.size:
        acc, ok = resample_onto(t_gyro, t_accel, accel)
        return t_gyro[ok], acc[ok], gyro[ok]
    gyr, ok = resample_onto(t_accel, t_gyro, gyro)
    return t_accel[ok], accel[ok], gyr[ok]
