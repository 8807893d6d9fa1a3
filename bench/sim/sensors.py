"""Simulated triaxial accelerometers and gyros on the base and payload platforms (docs/contracts.md).

A sensor at position r (platform frame, about the platform centre) with orientation R (columns: the
sensor's axes in platform axes) on a platform moving with twist X = [x, θ] about its centre reads the
specific force f = Rᵀ (ẍ + θ̈ × r + g0 e_z − g0 (θ × e_z)) and the rate Rᵀ θ̇ (the sensor model of
:mod:`ident.kinematics.sensors`), plus bias and white noise (given as a density), then saturation at
full scale and quantisation to the LSB.  Each node samples on its own clock: nominal rate, a ppm
frequency error and a start offset, so its k-th sample is taken at bench time
t_k = (offset + k / fs) / (1 + ppm·10⁻⁶) and stamped with its own clock, offset + k / fs.  The
platform motion comes on the plant's time grid and is interpolated to those instants: cubic Hermite
with the next derivative where it is given (θ with θ̇, θ̇ with θ̈, accelerations with the jerk),
linear otherwise.

Speed: the cost of a call is mostly fixed overhead (~50–100 µs), so feed blocks of 50 ms or more and
sample the sensors of one platform together with :func:`sample_group` (identical results).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bench.errors import BenchError
from drivers.samples import SampleBlock
from ident.kinematics.frames import G0
from ident.kinematics.sensors import accelerometer_matrices
from ident.linalg import FloatArray as AnyFloatArray

FloatArray = NDArray[np.float64]
Platform = Literal["base", "payload"]


class SensorError(BenchError):
    """An invalid simulated sensor description; one line naming the sensor and field."""


class PlatformMotionLike(Protocol):
    """What a sensor needs of a platform's motion (``bench.sim.plant.PlantResponse`` fits).

    Attributes: ``time_s`` (n,), ``twist``, ``rate``, ``accel`` (n, 6) about the platform centre,
    ``jerk`` (n, 6) or None.
    """

    @property
    def time_s(self) -> AnyFloatArray: ...

    @property
    def twist(self) -> AnyFloatArray: ...

    @property
    def rate(self) -> AnyFloatArray: ...

    @property
    def accel(self) -> AnyFloatArray: ...

    @property
    def jerk(self) -> AnyFloatArray | None: ...


@dataclass(frozen=True)
class PlatformMotion:
    """Motion of a platform about its own centre on a time grid.

    Attributes
    ----------
    time_s : (n,) array
        Bench time, increasing (s).
    twist, rate, accel : (n, 6) arrays
        [x (m), θ (rad)] and their first two time derivatives.
    jerk : (n, 6) array or None
        Third derivative, when known (improves interpolation of the accelerations).
    """

    time_s: FloatArray
    twist: FloatArray
    rate: FloatArray
    accel: FloatArray
    jerk: FloatArray | None = None


@dataclass(frozen=True)
class SensorSpec:
    """One simulated sensor node.

    Attributes
    ----------
    name : str
    platform : {"base", "payload"}
    position_m : (3,) array
        Position in the platform frame, about its centre (m).
    orientation : (3, 3) array
        Columns: sensor x, y, z axes in platform axes (orthonormal).
    sample_rate_hz : float
        Nominal sample rate of the node's clock (Hz).
    accel, gyro : bool
        Which instruments are fitted.
    accel_noise_density : float
        (m/s²)/√Hz; per-sample σ = density·√(fs/2).
    gyro_noise_density : float
        (rad/s)/√Hz.
    accel_bias, gyro_bias : (3,) arrays
        Constant offsets in sensor axes (m/s², rad/s).
    accel_lsb, gyro_lsb : float
        Quantisation step (m/s², rad/s); 0 disables quantisation.
    accel_full_scale, gyro_full_scale : float
        Saturation limit ± (m/s², rad/s).
    clock_ppm : float
        Node clock frequency error (ppm; positive: the node clock runs fast).
    start_offset_s : float
        Node clock reading at bench time 0 (s); its first sample is taken when it reads this value.
    seed : int
        Noise seed.
    """

    name: str
    platform: Platform
    position_m: FloatArray
    orientation: FloatArray = field(default_factory=lambda: np.eye(3))
    sample_rate_hz: float = 2000.0
    accel: bool = True
    gyro: bool = False
    accel_noise_density: float = 100e-6 * G0
    gyro_noise_density: float = float(np.deg2rad(0.005))
    accel_bias: FloatArray = field(default_factory=lambda: np.zeros(3))
    gyro_bias: FloatArray = field(default_factory=lambda: np.zeros(3))
    accel_lsb: float = 16 * G0 / 32768
    gyro_lsb: float = float(np.deg2rad(2000.0)) / 32768
    accel_full_scale: float = 16 * G0
    gyro_full_scale: float = float(np.deg2rad(2000.0))
    clock_ppm: float = 0.0
    start_offset_s: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        where = f"sensor {self.name!r}"
        if self.platform not in ("base", "payload"):
            raise SensorError(f"{where}: platform must be base or payload, got {self.platform!r}")
        pos = np.asarray(self.position_m, dtype=float)
        ori = np.asarray(self.orientation, dtype=float)
        if pos.shape != (3,) or not np.all(np.isfinite(pos)):
            raise SensorError(f"{where}: position_m must be 3 finite numbers")
        if ori.shape != (3, 3) or not np.allclose(ori.T @ ori, np.eye(3), atol=1e-6):
            raise SensorError(f"{where}: orientation must be an orthonormal 3×3 matrix")
        if not self.sample_rate_hz > 0:
            raise SensorError(f"{where}: sample_rate_hz must be positive")
        if not (self.accel or self.gyro):
            raise SensorError(f"{where}: needs an accelerometer or a gyro")
        for label in ("accel_noise_density", "gyro_noise_density", "accel_lsb", "gyro_lsb"):
            if getattr(self, label) < 0:
                raise SensorError(f"{where}: {label} must be ≥ 0")
        for label in ("accel_full_scale", "gyro_full_scale"):
            if not getattr(self, label) > 0:
                raise SensorError(f"{where}: {label} must be positive")
        if abs(self.clock_ppm) >= 1e5:
            raise SensorError(f"{where}: clock_ppm {self.clock_ppm} is not a clock error")
        object.__setattr__(self, "position_m", pos)
        object.__setattr__(self, "orientation", ori)
        for label in ("accel_bias", "gyro_bias"):
            b = np.asarray(getattr(self, label), dtype=float)
            if b.shape != (3,):
                raise SensorError(f"{where}: {label} must be 3 numbers")
            object.__setattr__(self, label, b)

    def to_metadata(self) -> dict[str, object]:
        """The recording's ``sensors`` entry (docs/contracts.md)."""
        return {"name": self.name, "platform": self.platform, "position_m": self.position_m.tolist(),
                "orientation": self.orientation.tolist(), "accel": self.accel, "gyro": self.gyro,
                "sample_rate_hz": self.sample_rate_hz}


class _Interpolator:
    """Interpolation weights from a grid tg (m,) to instants t (n,), computed once, used for many columns."""

    def __init__(self, t: FloatArray, tg: FloatArray) -> None:
        i = np.clip(np.searchsorted(tg, t, side="left"), 1, tg.size - 1)
        t0, t1 = tg[i - 1], tg[i]
        self.i = i
        self.h = (t1 - t0)[:, None]
        s = ((t - t0) / (t1 - t0))[:, None]
        s2, s3 = s * s, s * s * s
        self.s = s
        self.h00, self.h10, self.h01, self.h11 = 2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2

    def __call__(self, y: FloatArray, dy: FloatArray | None) -> FloatArray:
        """Cubic Hermite of y (m, k) with derivative dy (m, k); linear without."""
        i = self.i
        y0, y1 = y[i - 1], y[i]
        if dy is None:
            return np.asarray(y0 + self.s * (y1 - y0))
        return np.asarray(self.h00 * y0 + self.h01 * y1 + self.h * (self.h10 * dy[i - 1] + self.h11 * dy[i]))


class SimulatedSensor:
    """A sensor node sampling a platform's motion on its own clock.

    Parameters
    ----------
    spec : SensorSpec

    Notes
    -----
    Feed the platform motion block by block (consecutive, increasing plant-grid times) to
    :meth:`sample`; each call returns the samples whose instants fall up to the block's last time.
    The platform is taken at rest before the first block.
    """

    def __init__(self, spec: SensorSpec) -> None:
        self.spec = spec
        self._rng = np.random.default_rng(spec.seed)
        self._next = 0
        self._scale = 1.0 + spec.clock_ppm * 1e-6
        fs = spec.sample_rate_hz
        self._sigma_a = spec.accel_noise_density * np.sqrt(fs / 2.0)
        self._sigma_g = spec.gyro_noise_density * np.sqrt(fs / 2.0)
        self._last: tuple[float, FloatArray, FloatArray, bool] = (-np.inf, np.zeros(12), np.zeros(12), True)
        self._forced_saturation = False
        self.saturated_samples = 0
        rot = spec.orientation
        # One linear map from the interpolated platform quantities v = [ẍ θ̈ | θ | θ̇] (12) to the
        # readings [accel (3)][gyro (3)]: accel = (ẍ + θ̈ × r − g0 θ × e_z + g0 e_z) in sensor axes
        # (row form: @ R), gyro = θ̇ in sensor axes; then offsets, noise, saturation and LSB per column.
        k = 3 * (int(spec.accel) + int(spec.gyro))
        self._map = np.zeros((12, k))
        self._offset = np.zeros(k)
        self._sigma = np.zeros(k)
        self._lsb = np.zeros(k)
        self._full_scale = np.zeros(k)
        j = 0
        if spec.accel:
            acc = accelerometer_matrices(spec.position_m, rot)
            self._map[:9, 0:3] = np.vstack([acc.linear.T, acc.angular.T, acc.tilt.T])
            self._offset[0:3] = acc.gravity + spec.accel_bias
            self._sigma[0:3], self._lsb[0:3], self._full_scale[0:3] = (
                self._sigma_a, spec.accel_lsb, spec.accel_full_scale)
            j = 3
        if spec.gyro:
            self._map[9:12, j:j + 3] = rot
            self._offset[j:j + 3] = spec.gyro_bias
            self._sigma[j:j + 3], self._lsb[j:j + 3], self._full_scale[j:j + 3] = (
                self._sigma_g, spec.gyro_lsb, spec.gyro_full_scale)
        self._noisy = bool(np.any(self._sigma > 0))
        self._all_quantised = bool(np.all(self._lsb > 0))
        safe = np.where(self._lsb > 0, self._lsb, 1.0)
        self._inv_lsb = 1.0 / safe
        self._top = np.where(self._lsb > 0, np.floor(self._full_scale / safe) * safe, self._full_scale)

    @property
    def samples_taken(self) -> int:
        """Samples produced so far (= the next sample counter)."""
        return self._next

    def bench_time_of(self, counter: ArrayLike) -> FloatArray:
        """Bench time (s) at which samples ``counter`` are taken."""
        k = np.asarray(counter, dtype=float)
        return (self.spec.start_offset_s + k / self.spec.sample_rate_hz) / self._scale

    def node_clock_at(self, t: float) -> float:
        """The node clock's reading (s) at bench time ``t``: ``offset + t · (1 + ppm·10⁻⁶)``."""
        return self.spec.start_offset_s + float(t) * self._scale

    def node_time_of(self, counter: ArrayLike) -> FloatArray:
        """Node-clock stamp (s) of samples ``counter``."""
        return self.spec.start_offset_s + np.asarray(counter, dtype=float) / self.spec.sample_rate_hz

    def force_saturation(self, on: bool = True) -> None:
        """Fault injection: pin every output at + full scale (a saturated / failed sensor)."""
        self._forced_saturation = bool(on)

    def sample(self, motion: PlatformMotionLike) -> SampleBlock:
        """Samples taken while the platform moved as ``motion`` (up to its last instant).

        Parameters
        ----------
        motion
            Platform motion about its centre on the plant grid: ``time_s`` (n,), ``twist``, ``rate``,
            ``accel``, optional ``jerk`` (n, 6).

        Returns
        -------
        SampleBlock
            counter, node-clock time_s, accel (n, 3) m/s² and / or gyro (n, 3) rad/s.

        See Also
        --------
        sample_group : several sensors of one platform at once (faster).
        """
        return sample_group([self], motion)[0]

    # -- stages shared with sample_group
    def _counters(self, t_last: float) -> NDArray[np.int64]:
        """Counters of the samples taken up to bench time ``t_last`` and not yet produced."""
        k_end = int(np.floor((t_last * self._scale - self.spec.start_offset_s) * self.spec.sample_rate_hz
                             + 1e-9)) + 1
        k_end = max(k_end, self._next)
        counter = np.arange(self._next, k_end, dtype=np.int64)
        self._next = k_end
        return counter

    def _finish(self, counter: NDArray[np.int64], v: FloatArray) -> SampleBlock:
        """Readings from the interpolated platform quantities v (n, 12) = [ẍ θ̈ | θ | θ̇]."""
        spec = self.spec
        n = counter.size
        x = v @ self._map + self._offset
        if self._noisy:
            x += self._rng.standard_normal((n, x.shape[1])) * self._sigma
        x = self._digitise(x)
        accel = x[:, :3] if spec.accel else None
        gyro = x[:, -3:] if spec.gyro else None
        return SampleBlock(sensor=spec.name, counter=counter, time_s=self.node_time_of(counter), accel=accel,
                           gyro=gyro, lost_before=0)

    def _digitise(self, x: FloatArray) -> FloatArray:
        """Saturate each column at ± its full scale (samples counted), then quantise to its LSB."""
        fs = self._full_scale
        if self._forced_saturation:
            x = np.broadcast_to(fs, x.shape).copy()
        over = np.abs(x) >= fs
        if over.any():
            self.saturated_samples += int(np.count_nonzero(over.any(axis=1)))
            np.minimum(x, fs, out=x)
            np.maximum(x, -fs, out=x)
        if self._all_quantised:
            x = np.round(x * self._inv_lsb) * self._lsb
        elif np.any(self._lsb > 0):
            q = self._lsb > 0
            x[:, q] = np.round(x[:, q] * self._inv_lsb[q]) * self._lsb[q]
        np.minimum(x, self._top, out=x)
        np.maximum(x, -self._top, out=x)
        return x

    def _empty(self) -> SampleBlock:
        z = np.zeros((0, 3))
        return SampleBlock(sensor=self.spec.name, counter=np.zeros(0, dtype=np.int64), time_s=np.zeros(0),
                           accel=z if self.spec.accel else None, gyro=z.copy() if self.spec.gyro else None)


def sample_group(sensors: list[SimulatedSensor], motion: PlatformMotionLike) -> list[SampleBlock]:
    """:meth:`SimulatedSensor.sample` for several sensors on the same platform, sharing the work.

    The platform quantities are stacked and interpolated once for all the sensors' sample instants
    (each sensor keeps its own clock, noise stream and counters); the result is identical to calling
    ``sample`` on each sensor.  Sensors must have been fed the same motion history (always true when
    they are always sampled together); otherwise each is handled on its own.
    """
    tg_new = np.asarray(motion.time_s, dtype=float)
    if tg_new.size == 0 or not sensors:
        return [s._empty() for s in sensors]
    first = sensors[0]._last
    if any(s._last[0] != first[0] or not np.array_equal(s._last[1], first[1]) for s in sensors[1:]):
        return [sample_group([s], motion)[0] for s in sensors]
    jerk_new = getattr(motion, "jerk", None)
    rate3 = motion.rate[:, 3:]
    # columns: [ẍ θ̈ (6) | θ (3) | θ̇ (3)] and their derivatives [jerk (6) | θ̇ | θ̈]
    y_new = np.concatenate([motion.accel, motion.twist[:, 3:], rate3], axis=1)
    d_new = np.concatenate([motion.accel if jerk_new is None else jerk_new, rate3, motion.accel[:, 3:]], axis=1)
    t0, y0, d0, had_jerk = first
    if not np.isfinite(t0):
        # at rest until the first block: at t = 0 when the grid starts after it (the plant's rest state)
        t0 = 0.0 if tg_new[0] > 0 else float(tg_new[0]) - 1.0
        had_jerk = True
    with_jerk = jerk_new is not None and had_jerk
    t_last = float(tg_new[-1])
    last = (t_last, y_new[-1].copy(), d_new[-1].copy(), jerk_new is not None)
    counters = []
    for s in sensors:
        counters.append(s._counters(t_last))
        s._last = last
    sizes = [c.size for c in counters]
    if sum(sizes) == 0:
        return [s._empty() for s in sensors]
    t = np.concatenate([np.maximum(s.bench_time_of(c), t0) for s, c in zip(sensors, counters, strict=True)])
    tg = np.concatenate([[t0], tg_new])
    y: FloatArray = np.concatenate([y0[None, :], y_new])
    d: FloatArray = np.concatenate([d0[None, :], d_new])
    interp = _Interpolator(t, tg)
    v = interp(y, d) if with_jerk else np.concatenate([interp(y[:, :6], None), interp(y[:, 6:], d[:, 6:])], axis=1)
    out = []
    lo = 0
    for s, c in zip(sensors, counters, strict=True):
        out.append(s._finish(c, v[lo:lo + c.size]) if c.size else s._empty())
        lo += c.size
    return out


def base_platform_motion(time_s: ArrayLike, twist: ArrayLike, rate: ArrayLike, accel: ArrayLike,
                         jerk: ArrayLike | None = None) -> PlatformMotion:
    """Bundle a base twist about B (e.g. ``BaseMotion.twist()`` etc.) as a :class:`PlatformMotion`."""
    return PlatformMotion(time_s=np.asarray(time_s, dtype=float), twist=np.asarray(twist, dtype=float),
                          rate=np.asarray(rate, dtype=float), accel=np.asarray(accel, dtype=float),
                          jerk=None if jerk is None else np.asarray(jerk, dtype=float))
