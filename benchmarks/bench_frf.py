"""Random-excitation FRF estimation over a long recording against a bare numpy FFT pass.

The estimator (:func:`ident.identification.frf.welch.random_frf`: resampling of every sensor onto the
uniform grid chunk by chunk, gyro-derived tilt removal, windowed FFT, per-line 6-DOF kinematics of both
platforms and 6×6 cross-spectral accumulation) is timed against ``numpy.fft.rfft`` of the same windowed segments of
the same channels, nothing else.  Target: the estimator at least half as fast (ratio ≥ 0.5).  The
estimator's FFT stage runs scipy.fft in single precision (about twice numpy's speed here); for
transparency a second figure compares it with a bare pass of that same FFT (no target).  Peak
memory of the estimator (tracemalloc, beyond its input) is reported against the input size: the
processing is chunked, so it stays bounded by a chunk whatever the recording's length.
"""

from __future__ import annotations

import tracemalloc
from typing import Any

import numpy as np
import scipy.fft as scipy_fft
from numpy.lib.stride_tricks import sliding_window_view

from benchmarks.framework import BenchmarkResult, best_time, rate_ratio
from ident.identification.frf.welch import random_frf
from ident.identification.signals import SensorSamples
from ident.kinematics.sensors import Sensor

FS = 1000.0
DURATION_S = 240.0
NPERSEG = 2048
CHUNK = 32768


def default_sensors(radius_m: float = 0.3) -> list[Sensor]:
    """Per platform: three triaxial accelerometers at 0°, 120°, 240° on a circle and an IMU at the centre."""
    out: list[Sensor] = []
    for plat in ("base", "payload"):
        for k, ang in enumerate(np.radians([0.0, 120.0, 240.0])):
            pos = np.array([radius_m * np.cos(ang), radius_m * np.sin(ang), 0.0])
            out.append(Sensor(f"{plat}-acc{k + 1}", plat, pos))
        out.append(Sensor(f"{plat}-imu", plat, np.zeros(3), accel=True, gyro=True))
    return out


def _recording(seed: int = 0) -> list[SensorSamples]:
    """Random readings of the default layout (8 nodes, 30 channels), each node on a slightly drifting clock."""
    rng = np.random.default_rng(seed)
    n = int(DURATION_S * FS)
    out = []
    for k, s in enumerate(default_sensors()):
        t = np.arange(n) / FS * (1 + (k - 4) * 10e-6)
        accel = rng.standard_normal((n, 3)) if s.accel else None
        gyro = 0.1 * rng.standard_normal((n, 3)) if s.gyro else None
        out.append(SensorSamples(s, t, accel, gyro))
    return out


def _fft_pass(samples: list[SensorSamples], fast: bool = False) -> float:
    window = np.hanning(NPERSEG).astype(np.float32 if fast else np.float64)
    rfft: Any = scipy_fft.rfft if fast else np.fft.rfft
    step = NPERSEG // 2
    acc = 0.0
    for s in samples:
        x = s.channels().astype(np.float32) if fast else s.channels()
        view = sliding_window_view(x, NPERSEG, axis=0)[::step]  # (seg, ch, nperseg)
        for k in range(0, view.shape[0], 64):
            spec = rfft(np.multiply(view[k:k + 64], window), axis=2)
            acc += float(spec[0, 0, 1].real)
    return acc


def _estimate(samples: list[SensorSamples]) -> object:
    return random_frf(samples, 0.1, sample_rate_hz=FS, nperseg=NPERSEG, band_hz=(1.0, 60.0), chunk=CHUNK)


def run() -> list[BenchmarkResult]:
    samples = _recording()
    n_samples = sum(s.time_s.size * s.sensor.n_channels for s in samples)
    input_mb = sum(s.time_s.nbytes + s.channels().nbytes for s in samples) / 1e6
    t_frf = best_time(lambda: _estimate(samples), repeat=3)
    t_fft = best_time(lambda: _fft_pass(samples), repeat=3)
    t_fft32 = best_time(lambda: _fft_pass(samples, fast=True), repeat=3)
    tracemalloc.start()
    _estimate(samples)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    note = (f"{DURATION_S:.0f} s × {int(FS)} Hz, {n_samples / 1e6:.1f} M channel samples; estimator peak memory "
            f"{peak / 1e6:.1f} MB (chunk {CHUNK} samples) for {input_mb:.0f} MB of input")
    return [rate_ratio("random FRF (H1/H2/Hv/MIMO) vs bare numpy FFT pass", n_samples / t_frf / 1e6,
                       n_samples / t_fft / 1e6, "M samples/s", 0.5, note=note),
            rate_ratio("random FRF vs bare scipy.fft float32 pass (information)", n_samples / t_frf / 1e6,
                       n_samples / t_fft32 / 1e6, "M samples/s", None, note="same FFT as the estimator's")]
