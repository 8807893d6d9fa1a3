"""IMU sample streams out of decoded frames: duplicates, out-of-order samples and gaps."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from drivers.samples import SampleBlock

GAP_FACTOR = 1.5  # a step longer than 1.5 nominal periods is a gap


@dataclass(frozen=True)
class Gap:
    """Missing samples in one stream.

    Attributes
    ----------
    after_s : float
        Vehicle time of the last sample before the gap (s).
    duration_s : float
        Time between the samples either side (s).
    missing : int
        Samples missing (at the stream's nominal rate).
    """

    after_s: float
    duration_s: float
    missing: int


@dataclass(frozen=True)
class ImuStream:
    """Samples of one IMU (one component and IMU id), cleaned and in time order.

    Attributes
    ----------
    name : str
        Role given by the selection ("base", "payload", …).
    component_id, imu_id : int
    time_s : (n,) array
        Sample time on the vehicle's clock (s), strictly increasing.
    log_time_s : (n,) array
        Receive time of each sample's frame (s since the log's first message).
    accel : (n, 3) array
        Specific force along the sensor's x, y, z (m/s²).
    gyro : (n, 3) array
        Angular rate about the sensor's x, y, z (rad/s).
    received : int
        Frames of this stream with a valid CRC.
    duplicates : int
        Frames dropped because a sample with the same time had been received.
    out_of_order : int
        Frames that arrived after a later sample (kept, put in order).
    gaps : tuple of Gap
    rate_hz : float
        Nominal sample rate (median step), NaN with fewer than two samples.
    """

    name: str
    component_id: int
    imu_id: int
    time_s: NDArray[np.float64]
    log_time_s: NDArray[np.float64]
    accel: NDArray[np.float64]
    gyro: NDArray[np.float64]
    received: int
    duplicates: int
    out_of_order: int
    gaps: tuple[Gap, ...]
    rate_hz: float

    def __len__(self) -> int:
        return int(self.time_s.size)

    @property
    def lost(self) -> int:
        """Samples missing in gaps."""
        return sum(g.missing for g in self.gaps)

    @property
    def clock_offset_s(self) -> float:
        """Median of (receive time − vehicle time): adds to ``time_s`` to give log time (s)."""
        if self.time_s.size == 0:
            return 0.0
        return float(np.median(self.log_time_s - self.time_s))

    def to_sample_block(self) -> SampleBlock:
        """The samples as a :class:`~drivers.samples.SampleBlock` (counter from the nominal rate)."""
        if self.time_s.size and np.isfinite(self.rate_hz):
            counter = np.rint((self.time_s - self.time_s[0]) * self.rate_hz).astype(np.int64)
        else:
            counter = np.arange(self.time_s.size, dtype=np.int64)
        return SampleBlock(sensor=self.name, counter=counter, time_s=self.time_s, accel=self.accel,
                           gyro=self.gyro, lost_before=0)


def _gaps(t: NDArray[np.float64], step: NDArray[np.float64], period: float) -> tuple[Gap, ...]:
    """The gaps of samples ``t`` (s, increasing) whose steps ``step = diff(t)`` exceed 1.5 ``period`` (s)."""
    at = np.flatnonzero(step > GAP_FACTOR * period)
    if at.size == 0:
        return ()
    dur = step[at]
    ratio = np.rint(dur / period)  # round half to even, as round() of a float
    if ratio.max() < 2.0**62:  # the usual case: every count fits an int64
        missing = np.maximum(ratio.astype(np.int64) - 1, 1).tolist()
    else:
        missing = [max(int(round(x / period)) - 1, 1) for x in dur]
    return tuple(Gap(after_s=a, duration_s=d, missing=m)
                 for a, d, m in zip(t[at].tolist(), dur.tolist(), missing, strict=True))


def build_stream(name: str, component_id: int, imu_id: int, time_s: NDArray[np.float64],
                 log_time_s: NDArray[np.float64], accel: NDArray[np.float64],
                 gyro: NDArray[np.float64]) -> ImuStream:
    """Clean one stream given in arrival order.

    Exact duplicates of a sample time are dropped (the first copy is kept); samples older than one
    already received are counted as out of order and sorted in; steps longer than 1.5 nominal periods
    are reported as gaps.  Non-finite values drop the sample (counted as a duplicate of nothing: lost).
    """
    n = time_s.size
    if np.isfinite(time_s).all() and np.isfinite(accel).all() and np.isfinite(gyro).all():  # the usual case
        t, lt, a, g = time_s, log_time_s, accel, gyro
    else:
        finite = np.isfinite(time_s) & np.isfinite(accel).all(axis=1) & np.isfinite(gyro).all(axis=1)
        t, lt, a, g = time_s[finite], log_time_s[finite], accel[finite], gyro[finite]
    if t.size < 2 or bool((t[1:] > t[:-1]).all()):  # already in order, no duplicate (the usual case)
        duplicates = out_of_order = 0
    else:
        running = np.maximum.accumulate(t)
        late = np.zeros(t.size, dtype=bool)
        late[1:] = t[1:] < running[:-1]
        order = np.argsort(t, kind="stable")
        ts = t[order]
        keep = np.ones(ts.size, dtype=bool)
        keep[1:] = ts[1:] != ts[:-1]
        duplicates = int((~keep).sum())
        # a late frame that is a duplicate counts as a duplicate only
        out_of_order = int((late[order] & keep).sum())
        sel = order[keep]
        t, lt, a, g = t[sel], lt[sel], np.take(a, sel, axis=0), np.take(g, sel, axis=0)
    gaps: tuple[Gap, ...] = ()
    rate = float("nan")
    if t.size >= 2:
        step = np.diff(t)
        period = float(np.median(step))
        if period > 0:
            rate = 1.0 / period
            gaps = _gaps(t, step, period)
    return ImuStream(name=name, component_id=component_id, imu_id=imu_id, time_s=t, log_time_s=lt,
                     accel=a, gyro=g, received=int(n), duplicates=duplicates, out_of_order=out_of_order,
                     gaps=gaps, rate_hz=rate)
