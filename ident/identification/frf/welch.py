"""FRFs from random excitation: Welch cross-spectra accumulated chunk by chunk, H1, H2, Hv, H1 MIMO.

The sensors are resampled onto one uniform grid (:func:`~ident.identification.signals.uniform_chunks`),
each platform's gyro-derived tilt is removed from its accelerometers, and the windowed segments'
spectra are turned into 6-DOF twists per line and accumulated into S_xx, S_yx, S_yy (bounded memory).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.fft as scipy_fft
from scipy.signal import get_window

from ident.dof import DOF_NAMES
from ident.errors import InputError
from ident.identification.frf.types import MeasuredFRF, reference_transforms
from ident.identification.signals import SensorSamples, split_platforms, uniform_chunks
from ident.kinematics import G0 as G0_TILT
from ident.kinematics import PlatformKinematics
from ident.linalg import ComplexArray, FloatArray

#: Default coherence threshold γ²: FRF elements of a random run below it are masked (not estimated from).
DEFAULT_COHERENCE_THRESHOLD = 0.8


def check_coherence_threshold(value: float, name: str = "coherence threshold") -> float:
    """``value`` as a float if 0 < value < 1, else :class:`InputError` naming ``name``."""
    v = float(value)
    if not 0.0 < v < 1.0:  # NaN fails both comparisons
        raise InputError(f"{name}: expected 0 < γ² < 1, got {value!r}")
    return v


@dataclass(frozen=True)
class RandomFRF:
    """Spectral FRF estimates from random excitation.

    Attributes
    ----------
    frequencies_hz : (n_freq,) array
    inputs : tuple of str
        Base DOFs used as inputs.
    h1, h2, hv : (n_freq, 6, n_in) complex arrays
        Single-input estimators per output/input pair (H1 = S_yx/S_xx, H2 = S_yy/S_xy, Hv the
        total-least-squares estimate).
    coherence : (n_freq, 6, n_in) array
        Ordinary coherence |S_yx|²/(S_xx S_yy).
    h1_mimo : (n_freq, 6, n_in) complex array
        H1 = S_yx S_xx⁻¹ over all inputs at once.
    multiple_coherence : (n_freq, 6) array
        Multiple coherence of each output with all inputs.
    n_averages : int
        Number of Welch segments averaged.
    input_psd : (n_freq, n_in) array
        Welch auto-spectrum S_xx of each input twist (one-sided density scaling, (m/s²)²/Hz or
        (rad/s²)²/Hz): what the excitation put in at each line.
    """

    frequencies_hz: FloatArray
    inputs: tuple[str, ...]
    h1: ComplexArray
    h2: ComplexArray
    hv: ComplexArray
    coherence: FloatArray
    h1_mimo: ComplexArray
    multiple_coherence: FloatArray
    n_averages: int
    input_psd: FloatArray

    def estimate(self, estimator: str = "H1", coherence_threshold: float = DEFAULT_COHERENCE_THRESHOLD
                 ) -> MeasuredFRF:
        """One estimator as a :class:`MeasuredFRF` (``"H1"``, ``"H2"``, ``"Hv"`` or ``"H1-MIMO"``).

        The FRF carries the ordinary coherence (single-input estimators) or the multiple coherence
        (H1-MIMO, repeated over the inputs), and masks (``valid`` False) every element whose coherence
        is below ``coherence_threshold`` (0 < γ² < 1) or not finite.
        """
        table = {"H1": self.h1, "H2": self.h2, "Hv": self.hv, "H1-MIMO": self.h1_mimo}
        if estimator not in table:
            raise InputError(f"estimator: expected one of {', '.join(table)}, got {estimator!r}")
        thr = check_coherence_threshold(coherence_threshold)
        coh = (np.repeat(self.multiple_coherence[:, :, None], len(self.inputs), axis=2)
               if estimator == "H1-MIMO" else self.coherence)
        h = table[estimator]
        with np.errstate(invalid="ignore"):
            valid = np.isfinite(coh) & (coh >= thr) & np.isfinite(h)
        return MeasuredFRF(self.frequencies_hz, np.where(np.isfinite(h), h, 0.0), DOF_NAMES, self.inputs, coh,
                           method=estimator, valid=valid, coherence_threshold=thr)


class CrossSpectra:
    """Chunk-by-chunk Welch accumulation of base/payload cross-spectral matrices.

    Feed uniformly sampled channel blocks with :meth:`add` (any block length; the overlap tail is
    kept), then call :meth:`result`.  Memory is bounded by one chunk plus one segment.

    Parameters
    ----------
    base_kinematics, payload_kinematics
        Least-squares kinematics of the two platforms (channel order = the blocks' column order).
    sample_rate_hz
        Uniform sample rate of the blocks.
    nperseg
        Segment length (samples).
    overlap
        Fraction of overlap between segments (0 ≤ overlap < 1).
    window
        Any :func:`scipy.signal.get_window` name.
    band_hz
        Keep only lines in (lo, hi]; line 0 is always dropped (the tilt term needs ω ≠ 0).
    height, reference_point
        Conversion of both twists to the model's reference point.
    inputs
        Base DOFs to use as inputs (default all six).
    gyro_tilt
        On a platform with gyros, integrate their rate in time (trapezoid, then a first-order
        high-pass at ``tilt_highpass_hz``) and subtract the tilt term g0 Rᵀ (e_z × θ) from its
        accelerometers before the FFT; the per-line kinematics then carries only the tilt the
        high-pass let through (factor 1 − H(ω)).  Without this the tilt is modelled per line, which is
        exact for periodic signals but leaks between lines for random ones at low frequency.
    tilt_highpass_hz
        Corner of that high-pass (Hz); default a tenth of the band's lower edge (at most 0.1 Hz).
    reject_gaps
        Drop segments that contain bridged gaps (frame loss) instead of using the linear
        interpolation across them.  Exact, but with several lossy sensors few segments survive.
    double
        Run the FFT stage in double precision (default single: sensor data have ≤ 16 significant
        bits, and single precision is twice as fast); the sums are double either way.
    """

    def __init__(self, base_kinematics: PlatformKinematics, payload_kinematics: PlatformKinematics,
                 sample_rate_hz: float, nperseg: int, *, overlap: float = 0.5, window: str = "hann",
                 band_hz: tuple[float, float] | None = None, height: float, reference_point: FloatArray | None = None,
                 inputs: Sequence[str] = DOF_NAMES, gyro_tilt: bool = True,
                 tilt_highpass_hz: float | None = None, reject_gaps: bool = False, double: bool = False) -> None:
        self.reject_gaps = reject_gaps
        self._dtype = np.float64 if double else np.float32
        if not 0 <= overlap < 1 or nperseg < 8:
            raise InputError("Welch: need nperseg ≥ 8 and 0 ≤ overlap < 1")
        self.fs = float(sample_rate_hz)
        self.nperseg = int(nperseg)
        self.step = max(int(round(self.nperseg * (1 - overlap))), 1)
        self.window = get_window(window, self.nperseg)
        self._window32 = self.window.astype(self._dtype)
        freqs = np.fft.rfftfreq(self.nperseg, 1.0 / self.fs)
        lo, hi = band_hz if band_hz is not None else (0.0, self.fs / 2)
        # Lines 0 and 1 are dropped: the static (gravity) reading leaks into line 1 through the Hann
        # window, so no per-segment mean removal is needed.
        self.lines = np.flatnonzero((freqs > max(lo, 0.0)) & (freqs <= hi) & (np.arange(freqs.size) >= 2))
        if self.lines.size == 0:
            raise InputError("Welch: no frequency line inside the band")
        self.frequencies_hz = freqs[self.lines]
        omega = 2 * np.pi * self.frequencies_hz
        base_kinematics.check(float(omega[omega.size // 2]))
        payload_kinematics.check(float(omega[omega.size // 2]))
        t_b, t_p = reference_transforms(height, reference_point)
        self.inputs = tuple(inputs)
        sel = [DOF_NAMES.index(d) for d in self.inputs]
        fc = tilt_highpass_hz if tilt_highpass_hz is not None else min(0.1 * max(lo, 1e-3), 0.1)
        self._tilt = [_TiltRemoval(k, self.fs, fc) if gyro_tilt and any(s.gyro for s in k.sensors) else None
                      for k in (base_kinematics, payload_kinematics)]
        gf = [None if t is None else t.residual_factor(omega) for t in self._tilt]
        self._sb = np.einsum("ij,fjc->fic", t_b, base_kinematics.solver(omega, gf[0]))[:, sel]
        self._sp = np.einsum("ij,fjc->fic", t_p, payload_kinematics.solver(omega, gf[1]))
        self._nb = base_kinematics.n_channels
        self._np = payload_kinematics.n_channels
        nf, ni = self.lines.size, len(self.inputs)
        self.sxx = np.zeros((nf, ni, ni), complex)
        self.syx = np.zeros((nf, 6, ni), complex)
        self.syy = np.zeros((nf, 6, 6), complex)
        self.n_averages = 0
        self.n_rejected = 0
        self._tail = np.empty((self._nb + self._np, 0), dtype=self._dtype)
        self._tail_ok = np.empty(0, dtype=bool)

    def add(self, base_block: FloatArray, payload_block: FloatArray, valid: np.ndarray | None = None) -> None:
        """Append (n, n_base_channels) and (n, n_payload_channels) samples on the uniform grid.

        ``valid`` (n,) marks samples that are real (not bridged gaps); with ``reject_gaps`` segments
        holding any invalid sample are rejected (counted in :attr:`n_rejected`).
        """
        if base_block.shape[1] != self._nb or payload_block.shape[1] != self._np:
            raise InputError("Welch: block channel count does not match the sensor layout")
        self.add_channel_major(np.vstack([base_block.T, payload_block.T]).astype(self._dtype), valid)

    def add_channel_major(self, block: FloatArray, valid: np.ndarray | None = None) -> None:
        """Append a (n_base + n_payload channels, n) block (base channels first); modified in place."""
        if block.shape[0] != self._nb + self._np:
            raise InputError("Welch: block channel count does not match the sensor layout")
        if self._tilt[0] is not None:
            self._tilt[0].apply(block[: self._nb])
        if self._tilt[1] is not None:
            self._tilt[1].apply(block[self._nb:])
        ok = (np.ones(block.shape[1], dtype=bool) if valid is None or not self.reject_gaps
              else np.asarray(valid, dtype=bool))
        data = np.concatenate([self._tail, block], axis=1) if self._tail.size else block
        mask = np.concatenate([self._tail_ok, ok])
        n = data.shape[1]
        n_seg = (n - self.nperseg) // self.step + 1 if n >= self.nperseg else 0
        if n_seg > 0:
            starts = np.arange(n_seg) * self.step
            bad = np.concatenate([[0], np.cumsum(~mask)])
            clean = (bad[starts + self.nperseg] - bad[starts]) == 0
            self.n_rejected += int(np.count_nonzero(~clean))
            view = np.lib.stride_tricks.sliding_window_view(data, self.nperseg, axis=1)[:, ::self.step]
            good = np.flatnonzero(clean)
            for k in range(0, good.size, 16):  # cache-sized working set
                self._accumulate(view[:, good[k:k + 16]])
        self._tail = np.ascontiguousarray(data[:, n_seg * self.step:])
        self._tail_ok = mask[n_seg * self.step:]

    def _accumulate(self, segs: FloatArray) -> None:
        """segs: (channels, segments, nperseg) view."""
        spec = scipy_fft.rfft(segs * self._window32, axis=2)[:, :, self.lines]  # (c, s, f), single precision
        spec_t = np.ascontiguousarray(np.transpose(spec, (2, 0, 1)))  # (f, c, s)
        x = np.matmul(self._sb, spec_t[:, : self._nb])  # (f, in, s)
        y = np.matmul(self._sp, spec_t[:, self._nb:])  # (f, 6, s)
        xh = np.conj(np.swapaxes(x, 1, 2))
        self.sxx += np.matmul(x, xh)
        self.syx += np.matmul(y, xh)
        self.syy += np.matmul(y, np.conj(np.swapaxes(y, 1, 2)))
        self.n_averages += segs.shape[1]

    def result(self) -> RandomFRF:
        """H1, H2, Hv, coherence and H1 MIMO from what was accumulated."""
        if self.n_averages == 0:
            raise InputError("Welch: no complete segment (record too short, or every segment holds a gap;"
                             " try a smaller nperseg)")
        sxx_d = np.real(np.einsum("fii->fi", self.sxx))  # (f, in)
        syy_d = np.real(np.einsum("fii->fi", self.syy))  # (f, out)
        syx = self.syx
        with np.errstate(divide="ignore", invalid="ignore"):
            h1 = syx / sxx_d[:, None, :]
            h2 = syy_d[:, :, None] / np.conj(syx)
            diff = syy_d[:, :, None] - sxx_d[:, None, :]
            hv = (diff + np.sqrt(diff**2 + 4 * np.abs(syx) ** 2)) / (2 * np.conj(syx))
            coh = np.abs(syx) ** 2 / (sxx_d[:, None, :] * syy_d[:, :, None])
            h_mimo = np.swapaxes(np.linalg.solve(np.swapaxes(self.sxx, 1, 2), np.swapaxes(syx, 1, 2)), 1, 2)
            explained = np.real(np.einsum("foi,fij,foj->fo", h_mimo, self.sxx, np.conj(h_mimo)))
            mcoh = explained / syy_d
        # one-sided PSD scaling of the Welch sums (scipy.signal.csd's "density")
        psd_scale = 2.0 / (self.fs * float(np.sum(self.window**2)) * self.n_averages)
        return RandomFRF(self.frequencies_hz, self.inputs, h1, h2, np.asarray(hv, complex), np.asarray(coh, float),
                         np.asarray(h_mimo, complex),
                         np.asarray(mcoh, float), self.n_averages, np.asarray(sxx_d * psd_scale, float))


class _TiltRemoval:
    """Gyro-derived tilt θ(t) of one platform, streamed, and its removal from the accelerometers."""

    def __init__(self, kin: PlatformKinematics, fs: float, corner_hz: float) -> None:
        from scipy.signal import butter

        self.fs = fs
        self.dt = 1.0 / fs
        self.accel_cols: list[tuple[int, FloatArray]] = []
        self.gyro_cols: list[tuple[int, FloatArray]] = []
        col = 0
        ez_cross = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])  # S(e_z)
        for s in kin.sensors:
            if s.accel:
                self.accel_cols.append((col, G0_TILT * s.orientation.T @ ez_cross))
                col += 3
            if s.gyro:
                self.gyro_cols.append((col, s.orientation))
                col += 3
        self.sos = butter(1, corner_hz, btype="highpass", fs=fs, output="sos")
        self.zi = np.zeros((self.sos.shape[0], 3, 2))  # sosfilt along axis 1 of (3, n): (sections, 3, 2)
        self.theta = np.zeros(3)
        self.last_rate: FloatArray | None = None

    def residual_factor(self, omega: FloatArray) -> ComplexArray:
        """1 − H_hp(ω)·(trapezoid integrator)·iω: the share of the tilt left in the readings."""
        from scipy.signal import sosfreqz

        _, hp = sosfreqz(self.sos, worN=omega / self.fs)
        z = np.exp(1j * omega * self.dt)
        trap = self.dt / 2 * (1 + 1 / z) / (1 - 1 / z)
        return np.asarray(1 - hp * trap * 1j * omega, complex)

    def apply(self, block: FloatArray) -> None:
        """Remove the gyro-derived tilt from a (platform channels, n) block, in place."""
        from scipy.signal import sosfilt

        rate: FloatArray = np.mean([r @ block[c:c + 3] for c, r in self.gyro_cols], axis=0)  # (3, n) platform
        prev = rate[:, :1] if self.last_rate is None else self.last_rate[:, None]
        inc = rate.copy()
        inc[:, 1:] += rate[:, :-1]
        inc[:, :1] += prev
        inc *= 0.5 * self.dt
        theta = np.cumsum(inc, axis=1)
        theta += self.theta[:, None]
        self.theta = np.asarray(theta[:, -1], float).copy()
        self.last_rate = np.asarray(rate[:, -1], float).copy()
        hp, self.zi = sosfilt(self.sos, theta, axis=1, zi=self.zi)
        for c, m in self.accel_cols:
            block[c:c + 3] -= m @ hp



def random_frf(samples: Sequence[SensorSamples], height: float, *, sample_rate_hz: float | None = None,
               nperseg: int = 4096, overlap: float = 0.5, window: str = "hann",
               band_hz: tuple[float, float] | None = None, inputs: Sequence[str] = DOF_NAMES,
               reference_point: FloatArray | None = None, chunk: int = 65536, gyro_tilt: bool = True,
               reject_gaps: bool = False) -> RandomFRF:
    """H1/H2/Hv/H1-MIMO from a random-excitation run, processed chunk by chunk.

    Parameters
    ----------
    samples
        Every sensor of the run.
    height
        Platform separation h (m).
    sample_rate_hz
        Uniform analysis rate; default the lowest sensor rate.
    nperseg, overlap, window
        Welch parameters.
    band_hz
        Analysis band (Hz).
    inputs
        Base DOFs used as inputs: all six for a multi-input run; the driven DOF for a single-axis run
        (then Sxx is not near-singular).
    """
    base_s, pay_s = split_platforms(samples)
    if sample_rate_hz is None:
        sample_rate_hz = min((s.time_s.size - 1) / (s.time_s[-1] - s.time_s[0]) for s in samples)
    acc = CrossSpectra(PlatformKinematics([s.sensor for s in base_s]),
                       PlatformKinematics([s.sensor for s in pay_s]), sample_rate_hz, nperseg,
                       overlap=overlap, window=window, band_hz=band_hz, height=height,
                       reference_point=reference_point, inputs=inputs, gyro_tilt=gyro_tilt,
                       reject_gaps=reject_gaps)
    for block, valid in uniform_chunks(list(base_s) + list(pay_s), sample_rate_hz, chunk, channel_major=True):
        acc.add_channel_major(block, valid)
    return acc.result()
