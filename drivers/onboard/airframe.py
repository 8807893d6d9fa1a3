"""The airframe's measured motion, from an onboard log's IMU, as base-platform input for simulated flights.

``health simulate --base-from LOG`` drives the bench plant with a real airframe's vibration.  This
module extracts it: specific force and angular rate on a uniform time grid, in the isolator's axes.

Assumptions (every one of them stated, none hidden)
    * The log's IMU sits at the base platform centre and the airframe is rigid between the IMU and the
      isolator's mounting plate: the platform's motion *is* the IMU's.  An IMU at a lever arm r from the
      platform centre would see ω̇ × r + ω × (ω × r) more; that difference is ignored.
    * Axes: PX4's body frame is FRD (x forward, y right, z down), and its accelerometer reads specific
      force, −9.81 m/s² on z at rest (ArduPilot's IMU messages use the same body frame and sign).
      The isolator frame (DESIGN.md §6) is X, Y, Z with Z up, where the base IMU reads +9.81 m/s² on
      Z at rest.  With X forward, the conversion is a half turn about x:
      v_iso = R v_FRD with R = diag(1, −1, −1) (:data:`FRD_TO_ISOLATOR`, right-handed, det +1), applied
      to specific force and angular rate alike.  Another mounting passes its own rotation.
    * Gravity stays in the specific force (it is what an IMU on the platform measures); biases are not
      removed.  The samples are as PX4 logged them (``sensor_combined``: after the sensor's own
      anti-alias filter and PX4's averaging), so the motion is band-limited below the log's Nyquist
      frequency (125 Hz at 250 Hz).

Resampling method
    1. The samples (sorted, duplicates dropped, by :func:`drivers.mavlink.streams.build_stream`) are put
       on a uniform grid at the stream's nominal rate f₀ (1 / median step, rounded to the nearest integer
       hertz when within 1 ppm of one) by linear interpolation in time: timestamp jitter is removed, and
       gaps (logger dropouts) are bridged by straight lines; the bridged gaps are counted.
    2. When another rate is asked for, :func:`scipy.signal.resample_poly` changes f₀ by the rational
       factor up / down (``Fraction.limit_denominator(1000)``) with its Kaiser-window FIR anti-alias
       filter, the ends padded by a straight-line fit (``padtype="line"``, so gravity does not ring in).
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from drivers.mavlink.errors import TelemetryError
from drivers.mavlink.streams import ImuStream
from drivers.onboard.dataflash import read_dataflash
from drivers.onboard.detect import detect_format
from drivers.onboard.mapping import OnboardImu
from drivers.onboard.ulog import read_ulog

FRD_TO_ISOLATOR = np.diag([1.0, -1.0, -1.0])
METHOD = ("linear interpolation onto a uniform grid at the stream's nominal rate (jitter removed, gaps "
          "bridged), then scipy.signal.resample_poly (Kaiser FIR anti-alias, line padding) to the requested rate")


@dataclass(frozen=True)
class AirframeMotion:
    """Specific force and angular rate of the base platform on a uniform grid, isolator axes (Z up).

    Attributes
    ----------
    source : str
        The log (and stream) it came from.
    time_s : (n,) array
        Uniform sample times, s since the log's first message.
    specific_force : (n, 3) array
        Along the isolator's X, Y, Z (m/s²; +9.81 on Z at rest).
    angular_rate : (n, 3) array
        About X, Y, Z (rad/s).
    rate_hz : float
        Sample rate of the grid (Hz).
    native_rate_hz : float
        The log stream's nominal rate (Hz).
    bridged_gaps : int
        Gaps of the log stream bridged by the interpolation.
    bridged_s : float
        Their total duration (s).
    method : str
        The resampling method, in words.
    """

    source: str
    time_s: NDArray[np.float64]
    specific_force: NDArray[np.float64]
    angular_rate: NDArray[np.float64]
    rate_hz: float
    native_rate_hz: float
    bridged_gaps: int
    bridged_s: float
    method: str = METHOD

    def __len__(self) -> int:
        return int(self.time_s.size)

    @property
    def duration_s(self) -> float:
        """Span of the grid (s)."""
        return float(self.time_s[-1] - self.time_s[0]) if self.time_s.size else 0.0

    def angular_acceleration(self) -> NDArray[np.float64]:
        """(n, 3) angular acceleration (rad/s²): second-order central differences of ``angular_rate``."""
        out: NDArray[np.float64] = np.gradient(self.angular_rate, 1.0 / self.rate_hz, axis=0, edge_order=2)
        return out


def _nominal_rate(rate: float) -> float:
    r = round(rate)
    return float(r) if r > 0 and abs(rate - r) <= 1e-6 * rate else float(rate)


def airframe_motion(stream: ImuStream, rate_hz: float | None = None,
                    rotation: NDArray[np.float64] = FRD_TO_ISOLATOR, source: str = "") -> AirframeMotion:
    """Resample one IMU stream into :class:`AirframeMotion` (see the module docstring for the method).

    Parameters
    ----------
    stream
        The airframe IMU (sensor axes).
    rate_hz
        Rate of the output grid (Hz); default the stream's nominal rate.
    rotation : (3, 3) array
        Sensor → isolator axes (v_iso = rotation @ v_sensor); default PX4 FRD → Z up.

    Raises
    ------
    TelemetryError
        Fewer than two samples, or a rotation that is not a proper rotation.
    """
    rot = np.asarray(rotation, dtype=np.float64)
    if rot.shape != (3, 3) or not np.allclose(rot @ rot.T, np.eye(3), atol=1e-9) or np.linalg.det(rot) < 0:
        raise TelemetryError("airframe motion: rotation must be a proper 3 × 3 rotation matrix")
    name = source or stream.name
    if len(stream) < 2 or not np.isfinite(stream.rate_hz):
        raise TelemetryError(f"{name}: airframe stream {stream.name!r} has fewer than two samples")
    f0 = _nominal_rate(stream.rate_hz)
    t = stream.time_s
    n0 = int(np.floor((t[-1] - t[0]) * f0 + 1e-9)) + 1
    grid = t[0] + np.arange(n0) / f0
    acc = np.column_stack([np.interp(grid, t, stream.accel[:, i]) for i in range(3)])
    gyr = np.column_stack([np.interp(grid, t, stream.gyro[:, i]) for i in range(3)])
    rate = f0
    if rate_hz is not None:
        if not (np.isfinite(rate_hz) and rate_hz > 0):
            raise TelemetryError(f"{name}: airframe motion rate must be positive, got {rate_hz!r}")
        ratio = Fraction(rate_hz / f0).limit_denominator(1000)
        if ratio != 1:
            from scipy.signal import resample_poly  # imported here: replays need no scipy.signal start-up

            acc = resample_poly(acc, ratio.numerator, ratio.denominator, axis=0, padtype="line")
            gyr = resample_poly(gyr, ratio.numerator, ratio.denominator, axis=0, padtype="line")
            rate = f0 * ratio.numerator / ratio.denominator
    time_s = t[0] + np.arange(acc.shape[0]) / rate
    return AirframeMotion(source=name, time_s=time_s, specific_force=acc @ rot.T, angular_rate=gyr @ rot.T,
                          rate_hz=float(rate), native_rate_hz=f0, bridged_gaps=len(stream.gaps),
                          bridged_s=float(sum(g.duration_s for g in stream.gaps)))


def airframe_motion_from_log(path: str | Path, rate_hz: float | None = None, imu: OnboardImu | None = None,
                             rotation: NDArray[np.float64] = FRD_TO_ISOLATOR) -> AirframeMotion:
    """The airframe motion of an onboard log: a PX4 ULog or an ArduPilot DataFlash log (told apart by content).

    Parameters
    ----------
    path
        The log.
    rate_hz
        Rate of the output grid (Hz); default the IMU's nominal rate.
    imu
        Which IMU; default PX4 ``sensor_combined`` instance 0, or ArduPilot ``IMU`` instance 0.  Both
        autopilots log in the body frame FRD, hence the default rotation.
    rotation : (3, 3) array
        Sensor → isolator axes (default FRD → Z up).

    Raises
    ------
    TelemetryError
        The log cannot be read, is a tlog (no full-rate airframe IMU travels there) or lacks the IMU.
    """
    fmt = detect_format(path)
    if fmt == "ulog":
        stream_imu = imu or OnboardImu.px4_sensor_combined("airframe", 0)
        log = read_ulog(path, [stream_imu])
    elif fmt == "dataflash":
        stream_imu = imu or OnboardImu.ardupilot_imu("airframe", 0)
        log = read_dataflash(path, [stream_imu])
    else:
        raise TelemetryError(f"{path}: a MAVLink tlog; the airframe motion comes from an onboard log (ULog, DataFlash)")
    s = log.streams.get(stream_imu.name)
    if s is None:
        raise TelemetryError(f"{path}: no {stream_imu.accel.label} samples for the airframe motion")
    return airframe_motion(s, rate_hz, rotation, f"{path} {stream_imu.accel.label}")
