"""Sampled sensor signals as the estimators take them (arrays only, no file formats)."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from ident.errors import InputError
from ident.kinematics import Sensor
from ident.linalg import FloatArray


@dataclass(frozen=True)
class SensorSamples:
    """Samples of one sensor node.

    Attributes
    ----------
    sensor : Sensor
        Geometry (platform, position, orientation, which parts fitted).
    time_s : (n,) array
        Sample times (s), increasing; samples lost to frame loss are simply absent.
    accel : (n, 3) array or None
        Specific force in sensor axes (m/s²).
    gyro : (n, 3) array or None
        Angular rate in sensor axes (rad/s).
    lost : int
        Number of samples lost (information only).
    """

    sensor: Sensor
    time_s: FloatArray
    accel: FloatArray | None
    gyro: FloatArray | None
    lost: int = 0

    def channels(self) -> FloatArray:
        """Channel matrix (n, n_channels): accel x y z then gyro x y z (those fitted)."""
        parts = []
        if self.sensor.accel:
            if self.accel is None:
                raise InputError(f"sensor {self.sensor.name}: accelerometer declared but no accel samples")
            parts.append(np.asarray(self.accel, float))
        if self.sensor.gyro:
            if self.gyro is None:
                raise InputError(f"sensor {self.sensor.name}: gyro declared but no gyro samples")
            parts.append(np.asarray(self.gyro, float))
        return np.hstack(parts)


def split_platforms(samples: Sequence[SensorSamples]) -> tuple[list[SensorSamples], list[SensorSamples]]:
    """(base sensors, payload sensors); raises :class:`InputError` when a side has none."""
    base = [s for s in samples if s.sensor.platform == "base"]
    payload = [s for s in samples if s.sensor.platform == "payload"]
    if not base:
        raise InputError("sensors: no base-platform sensor")
    if not payload:
        raise InputError("sensors: no payload-platform sensor")
    return base, payload


def uniform_chunks(samples: Sequence[SensorSamples], sample_rate_hz: float, chunk: int = 65536,
                   t_range: tuple[float, float] | None = None, channel_major: bool = False
                   ) -> Iterator[tuple[FloatArray, np.ndarray]]:
    """Channels of all ``samples`` resampled (linear interpolation) on a uniform grid, with validity.

    Yields ``(block, valid)``: (≤ chunk, total_channels) blocks in time order and a (≤ chunk,) bool
    mask, False where some sensor's bracketing samples are more than 1.5 of its median sample period
    apart (a gap from frame loss, bridged by the interpolation).  Memory is bounded by one chunk.
    With ``channel_major`` the blocks are (total_channels, ≤ chunk) single-precision arrays instead
    (what :meth:`ident.identification.frf.welch.CrossSpectra.add_channel_major` takes: sensor data
    have ≤ 16 significant bits, and the FFT runs twice as fast).
    """
    t0 = max(float(s.time_s[0]) for s in samples)
    t1 = min(float(s.time_s[-1]) for s in samples)
    if t_range is not None:
        t0, t1 = max(t0, t_range[0]), min(t1, t_range[1])
    n_total = int(np.floor((t1 - t0) * sample_rate_hz)) + 1
    if n_total < 2:
        raise InputError("random run: the sensors' records do not overlap in time")
    periods = [float(np.median(np.diff(s.time_s[: min(s.time_s.size, 10001)]))) for s in samples]
    parts = [[a for a in (s.accel if s.sensor.accel else None, s.gyro if s.sensor.gyro else None) if a is not None]
             for s in samples]
    for s, p in zip(samples, parts, strict=True):
        if len(p) != (int(s.sensor.accel) + int(s.sensor.gyro)):
            s.channels()  # raises the one-line error naming the sensor
    n_ch = sum(s.sensor.n_channels for s in samples)
    for start in range(0, n_total, chunk):
        grid = t0 + np.arange(start, min(start + chunk, n_total)) / sample_rate_hz
        out = np.empty((n_ch, grid.size), dtype=np.float32 if channel_major else np.float64)
        valid = np.ones(grid.size, dtype=bool)
        col = 0
        for s, p, per in zip(samples, parts, periods, strict=True):
            i0 = max(int(np.searchsorted(s.time_s, grid[0])) - 1, 0)
            i1 = min(int(np.searchsorted(s.time_s, grid[-1])) + 2, s.time_s.size)
            ts = s.time_s[i0:i1]
            span = (ts[-1] - ts[0]) / max(ts.size - 1, 1)
            if abs(span - per) < 1e-3 * per and abs((ts[ts.size // 2] - ts[0]) - span * (ts.size // 2)) < 1e-3 * per:
                # No gap in this stretch and a linear clock: nothing to flag, plain interpolation.
                for a in p:
                    seg = a[i0:i1]
                    for k in range(3):
                        out[col + k] = np.interp(grid, ts, seg[:, k])
                    col += 3
                continue
            else:
                j = np.clip(np.searchsorted(ts, grid), 1, ts.size - 1)
                gap = ts[j] - ts[j - 1]
                valid &= gap <= 1.5 * per
                frac = np.clip((grid - ts[j - 1]) / gap, 0.0, 1.0)
            for a in p:
                seg_t = a[i0:i1].T  # (3, n_s) view
                lo_v = seg_t[:, j - 1]
                out[col:col + 3] = lo_v + frac * (seg_t[:, j] - lo_v)
                col += 3
        yield (out if channel_major else out.T), valid

