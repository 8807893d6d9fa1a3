"""Base-to-payload FRF (transmissibility) estimation from sensor samples.

Three excitations:

* swept sine — tracking demodulation: the record is cut into consecutive blocks of at least
  ``1/bandwidth_hz`` seconds (and ``min_cycles`` drive cycles); on each block every channel is fitted by
  least squares to a cos φ(t) + b sin φ(t) + c0 + c1 t with φ the instantaneous drive phase, taken from
  the controller's frequency trace (integrated) or from a reference channel (Hilbert phase).  This is
  a tracking filter of bandwidth ≈ 1/T_block centred on the instantaneous drive frequency; samples lost
  to frame loss are simply absent from the fit.
* stepped sine — the same lock-in over each dwell after a settling time.
* random — Welch cross-spectra (window, overlap, averages) accumulated chunk by chunk (bounded
  memory): H1, H2 and Hv with ordinary coherence per input/output pair, and H1 MIMO
  (S_yx S_xx⁻¹) with multiple coherence from multi-input runs.

Each channel's phasor (or FFT line) is turned into the platform's 6-DOF acceleration twist by the
least-squares kinematics of :mod:`ident.kinematics`, then written about the model's reference point
(payload centre at rest P0 = B + h e_z by default; ``reference_point`` in P otherwise).

Array axis order is (frequency, output, input) throughout.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
import scipy.fft as scipy_fft
from scipy.signal import get_window, hilbert

from ident.dof import DOF_NAMES
from ident.errors import InputError
from ident.identification.signals import SensorSamples, split_platforms
from ident.kinematics import G0 as G0_TILT
from ident.kinematics import PlatformKinematics, shift_matrix
from ident.linalg import ComplexArray, FloatArray
from ident.model.transmissibility import FrequencyResponse

# ------------------------------------------------------------------------------------------ data


@dataclass(frozen=True)
class MeasuredFRF:
    """A measured frequency response matrix.

    Attributes
    ----------
    frequencies_hz : (n_freq,) array
    matrix : (n_freq, n_out, n_in) complex array
        Payload DOF ``outputs[o]`` per base DOF ``inputs[i]``, both about the reference point.
    outputs, inputs : tuple of str
        DOF names (``"Tx"`` … ``"Rz"``).  For single-axis column estimates the input is the driven
        base DOF (other base DOFs' small cross-axis motion not removed).
    coherence : (n_freq, n_out, n_in) array or None
        Ordinary (or multiple, for MIMO) coherence when estimated from random data.
    kind : str
        ``"transmissibility"`` (payload motion per base motion, UFF function type 5) or ``"frf"``.
    method : str
        Estimator that produced it (``"swept-sine"``, ``"stepped-sine"``, ``"H1"``, …).
    reference : str
        Point the twists are written about.
    """

    frequencies_hz: FloatArray
    matrix: ComplexArray
    outputs: tuple[str, ...] = DOF_NAMES
    inputs: tuple[str, ...] = DOF_NAMES
    coherence: FloatArray | None = None
    kind: str = "transmissibility"
    method: str = ""
    reference: str = "payload-centre"

    def __post_init__(self) -> None:
        f = np.asarray(self.frequencies_hz, float)
        h = np.asarray(self.matrix, complex)
        if h.shape != (f.size, len(self.outputs), len(self.inputs)):
            raise InputError(f"FRF: matrix shape {h.shape} does not match "
                             f"({f.size}, {len(self.outputs)}, {len(self.inputs)})")
        object.__setattr__(self, "frequencies_hz", f)
        object.__setattr__(self, "matrix", h)

    def band(self, lo_hz: float, hi_hz: float) -> MeasuredFRF:
        """The lines with lo_hz ≤ f ≤ hi_hz."""
        sel = (self.frequencies_hz >= lo_hz) & (self.frequencies_hz <= hi_hz)
        if np.count_nonzero(sel) < 4:
            raise InputError(f"band {lo_hz}:{hi_hz} Hz: fewer than 4 frequency lines in it")
        coh = None if self.coherence is None else self.coherence[sel]
        return MeasuredFRF(self.frequencies_hz[sel], self.matrix[sel], self.outputs, self.inputs, coh,
                           self.kind, self.method, self.reference)

    def to_frequency_response(self, label: str = "measured") -> FrequencyResponse:
        """As the model's :class:`FrequencyResponse` (needs the full 6×6 matrix in DOF order)."""
        if self.outputs != DOF_NAMES or self.inputs != DOF_NAMES:
            raise InputError("FRF: the full 6×6 matrix (all base DOFs) is needed here")
        return FrequencyResponse(self.frequencies_hz, self.matrix, "measured", self.reference, label)

    def element(self, output: str, input: str) -> ComplexArray:
        """H[:, output, input] by DOF names, shape (n_freq,)."""
        return self.matrix[:, self.outputs.index(output), self.inputs.index(input)]


@dataclass(frozen=True)
class SineRunEstimate:
    """Base and payload phasors of one sine run (swept or stepped), per analysis block.

    Attributes
    ----------
    frequencies_hz : (n_blocks,) array
        Mean drive frequency of each block (Hz).
    base, payload : (n_blocks, 6) complex arrays
        Acceleration-twist phasors about the reference point (m/s², rad/s²), relative to the drive
        phase e^{iφ(t)}.
    axis : str
        Driven DOF.
    method : str
        ``"swept-sine"`` or ``"stepped-sine"``.
    """

    frequencies_hz: FloatArray
    base: ComplexArray
    payload: ComplexArray
    axis: str
    method: str

    def column(self) -> MeasuredFRF:
        """Payload response per unit base motion in the driven DOF, (n_blocks, 6, 1)."""
        d = DOF_NAMES.index(self.axis)
        h = self.payload / self.base[:, d : d + 1]
        return MeasuredFRF(self.frequencies_hz, h[:, :, None], DOF_NAMES, (self.axis,), None,
                           method=self.method)


# -------------------------------------------------------------------------------- drive phase


class DrivePhase:
    """Instantaneous drive phase φ(t) (rad) from a frequency trace, by trapezoidal integration.

    Parameters
    ----------
    time_s, frequency_hz : (n,) arrays
        Controller status trace (bench time, Hz), at least two points.
    """

    def __init__(self, time_s: FloatArray, frequency_hz: FloatArray) -> None:
        t = np.asarray(time_s, float)
        f = np.asarray(frequency_hz, float)
        if t.size < 2 or t.shape != f.shape:
            raise InputError("drive trace: need at least two (time_s, frequency_hz) points")
        order = np.argsort(t, kind="stable")
        self.time_s, self.frequency_hz = t[order], f[order]
        inc = 0.5 * (self.frequency_hz[1:] + self.frequency_hz[:-1]) * np.diff(self.time_s)
        self._cycles = np.concatenate([[0.0], np.cumsum(inc)])

    @classmethod
    def from_reference(cls, time_s: FloatArray, signal: FloatArray) -> DrivePhase:
        """Phase from a reference channel (e.g. the base accelerometer along the drive axis).

        The channel is resampled to a uniform grid, its analytic signal (Hilbert) gives the phase, and
        the instantaneous frequency is the smoothed derivative of the unwrapped phase.
        """
        t = np.asarray(time_s, float)
        y = np.asarray(signal, float)
        fs = (t.size - 1) / (t[-1] - t[0])
        grid = np.arange(t[0], t[-1], 1.0 / fs)
        yg = np.interp(grid, t, y - np.mean(y))
        phase = np.unwrap(np.angle(hilbert(yg)))
        n = max(int(fs * 0.2), 1)
        kernel = np.ones(n) / n
        freq = np.gradient(phase, grid) / (2 * np.pi)
        freq = np.convolve(freq, kernel, mode="same")
        return cls(grid, np.abs(freq))

    def phase(self, t: FloatArray) -> FloatArray:
        """φ(t) (rad) at times ``t`` (s), exact between trace points for a linear frequency ramp."""
        t = np.asarray(t, float)
        i = np.clip(np.searchsorted(self.time_s, t, side="right") - 1, 0, self.time_s.size - 2)
        t0 = self.time_s[i]
        f0 = self.frequency_hz[i]
        slope = (self.frequency_hz[i + 1] - f0) / np.maximum(self.time_s[i + 1] - t0, 1e-300)
        dt = t - t0
        return 2 * np.pi * (self._cycles[i] + f0 * dt + 0.5 * slope * dt * dt)

    def frequency(self, t: FloatArray) -> FloatArray:
        """Instantaneous frequency (Hz) at times ``t``."""
        return np.interp(t, self.time_s, self.frequency_hz)


# ------------------------------------------------------------------------------------ lock-in


def sweep_blocks(drive: DrivePhase, bandwidth_hz: float = 1.0, min_cycles: float = 4.0,
                 min_hz: float = 0.0, t_range: tuple[float, float] | None = None,
                 overlap: float = 0.5) -> list[tuple[float, float]]:
    """Analysis blocks (t0, t1) of a swept sine.

    Each block lasts max(1/bandwidth_hz, min_cycles/f) seconds at the frequency f where it starts,
    and consecutive blocks overlap by the fraction ``overlap``; blocks where the drive is below
    ``min_hz`` (ramps, idle) are skipped.
    """
    if not 0 <= overlap < 1:
        raise InputError("tracking filter: overlap must lie in [0, 1)")
    if bandwidth_hz <= 0 or min_cycles <= 0:
        raise InputError("tracking filter: bandwidth_hz and min_cycles must be positive")
    t_lo, t_hi = t_range or (float(drive.time_s[0]), float(drive.time_s[-1]))
    blocks = []
    t = t_lo
    threshold = max(min_hz, 1e-3)
    while t < t_hi:
        f = float(drive.frequency(np.array([t]))[0])
        if f < threshold:  # idle or ramping from rest: skip to where the drive runs
            ahead = np.flatnonzero((drive.time_s > t) & (drive.frequency_hz >= threshold))
            if ahead.size == 0:
                break
            t = float(drive.time_s[ahead[0]])
            continue
        length = max(1.0 / bandwidth_hz, min_cycles / f)
        if t + length > t_hi:
            break
        blocks.append((t, t + length))
        t += length * (1 - overlap)
    return blocks


def dwell_blocks(drive: DrivePhase, settle_s: float, rtol: float = 1e-6) -> list[tuple[float, float]]:
    """One block per stepped-sine dwell: where the frequency trace is constant, after ``settle_s``."""
    f = drive.frequency_hz
    t = drive.time_s
    change = np.flatnonzero(np.abs(np.diff(f)) > rtol * np.maximum(np.abs(f[1:]), 1e-9)) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change - 1, [f.size - 1]])
    blocks = []
    for a, b in zip(starts, ends, strict=True):
        if f[a] <= 0:
            continue
        t0, t1 = float(t[a]) + settle_s, float(t[b])
        if t1 - t0 >= 2.0 / f[a]:
            blocks.append((t0, t1))
    return blocks


def lockin_phasors(samples: SensorSamples, drive: DrivePhase, blocks: Sequence[tuple[float, float]],
                   min_samples: int = 8) -> ComplexArray:
    """Complex amplitude Y of each channel on each block: y ≈ Re(Y e^{iφ}) + c0 + c1 (t − t_mid).

    Returns
    -------
    (n_blocks, n_channels) complex array; NaN where a block holds fewer than ``min_samples`` samples.
    """
    t = np.asarray(samples.time_s, float)
    y = samples.channels()
    out = np.full((len(blocks), y.shape[1]), np.nan + 0j)
    edges = np.searchsorted(t, np.asarray(blocks, float).reshape(-1, 2))
    for k, (i0, i1) in enumerate(edges):
        if i1 - i0 < min_samples:
            continue
        tt = t[i0:i1]
        ph = drive.phase(tt)
        tm = 0.5 * (tt[0] + tt[-1])
        design = np.column_stack([np.cos(ph), np.sin(ph), np.ones_like(tt), tt - tm])
        coef, *_ = np.linalg.lstsq(design, y[i0:i1], rcond=None)
        out[k] = coef[0] - 1j * coef[1]
    return out


def _platform_twists(kin: PlatformKinematics, samples: Sequence[SensorSamples], drive: DrivePhase,
                     blocks: Sequence[tuple[float, float]], freqs: FloatArray) -> ComplexArray:
    phasors = np.hstack([lockin_phasors(s, drive, blocks) for s in samples])
    return kin.acceleration_twist(2 * np.pi * freqs, np.nan_to_num(phasors)) * np.where(
        np.all(np.isfinite(phasors), axis=1), 1.0, np.nan)[:, None]


def _reference_transforms(height: float, reference_point: FloatArray | None) -> tuple[FloatArray, FloatArray]:
    ref = np.zeros(3) if reference_point is None else np.asarray(reference_point, float)
    t_base = shift_matrix(np.zeros(3), np.array([0.0, 0.0, height]) + ref)
    t_payload = shift_matrix(np.zeros(3), ref)
    return t_base, t_payload


def sine_run(samples: Sequence[SensorSamples], drive: DrivePhase, axis: str, height: float, *,
             stepped: bool = False, bandwidth_hz: float = 1.0, min_cycles: float = 4.0,
             settle_s: float = 1.0, band_hz: tuple[float, float] | None = None,
             reference_point: FloatArray | None = None) -> SineRunEstimate:
    """Base and payload twist phasors of one swept- or stepped-sine run.

    Parameters
    ----------
    samples
        Every sensor of the run (base and payload).
    drive
        Drive phase (from the controller status trace or a reference channel).
    axis
        Driven DOF name.
    height
        Platform separation h (m): the base twist is moved from B to P0 = B + h e_z.
    stepped
        Lock-in over each dwell (after ``settle_s``) instead of tracking blocks.
    bandwidth_hz, min_cycles
        Tracking filter: block length max(1/bandwidth_hz, min_cycles/f).
    band_hz
        Keep blocks whose frequency lies in (lo, hi) (Hz).
    reference_point
        Model reference point in P (m); default the payload centre.
    """
    if axis not in DOF_NAMES:
        raise InputError(f"axis: expected one of {', '.join(DOF_NAMES)}, got {axis!r}")
    base_s, pay_s = split_platforms(samples)
    kin_b = PlatformKinematics([s.sensor for s in base_s])
    kin_p = PlatformKinematics([s.sensor for s in pay_s])
    blocks = dwell_blocks(drive, settle_s) if stepped else sweep_blocks(drive, bandwidth_hz, min_cycles)
    if not blocks:
        raise InputError("sine run: no analysis block (recording too short or drive idle)")
    starts = np.array([b[0] for b in blocks])
    ends = np.array([b[1] for b in blocks])
    freqs = (drive.phase(ends) - drive.phase(starts)) / (2 * np.pi * (ends - starts))
    keep = freqs > 0
    if band_hz is not None:
        keep &= (freqs >= band_hz[0]) & (freqs <= band_hz[1])
    blocks = [b for b, k in zip(blocks, keep, strict=True) if k]
    freqs = freqs[keep]
    if freqs.size == 0:
        raise InputError("sine run: no analysis block inside the band")
    kin_b.check(2 * np.pi * float(freqs.mean()))
    kin_p.check(2 * np.pi * float(freqs.mean()))
    base = _platform_twists(kin_b, base_s, drive, blocks, freqs)
    pay = _platform_twists(kin_p, pay_s, drive, blocks, freqs)
    t_b, t_p = _reference_transforms(height, reference_point)
    base = base @ t_b.T
    pay = pay @ t_p.T
    good = np.all(np.isfinite(base), axis=1) & np.all(np.isfinite(pay), axis=1)
    return SineRunEstimate(freqs[good], base[good], pay[good], axis,
                           "stepped-sine" if stepped else "swept-sine")


def sweep_fft_run(samples: Sequence[SensorSamples], axis: str, height: float, *,
                  band_hz: tuple[float, float], sample_rate_hz: float | None = None,
                  reference_point: FloatArray | None = None, max_lines: int = 2000) -> SineRunEstimate:
    """Base and payload twist spectra of a whole swept-sine record (broadband ratio, no tracking).

    A sweep that starts and ends at rest is a transient: the Fourier transform of the whole record,
    taken without a window, gives payload/base spectra whose ratio is the FRF exactly, free of the
    sweep-rate lag that a tracking filter sees near lightly damped modes.  The per-line kinematics
    (tilt term included) is exact here for the same reason.  Needs the whole record in memory
    (unlike :func:`sine_run`); lines are thinned to at most ``max_lines`` inside ``band_hz`` by
    averaging neighbouring lines of the spectra.
    """
    if axis not in DOF_NAMES:
        raise InputError(f"axis: expected one of {', '.join(DOF_NAMES)}, got {axis!r}")
    base_s, pay_s = split_platforms(samples)
    fs = sample_rate_hz or min((s.time_s.size - 1) / (s.time_s[-1] - s.time_s[0]) for s in samples)
    blocks = [b for b, _ in uniform_chunks(list(base_s) + list(pay_s), fs, chunk=1 << 62)]
    data = np.vstack(blocks)
    data = data - data[:1]  # the record starts at rest: remove the static (gravity) reading
    spec = np.fft.rfft(data, axis=0)
    freqs = np.fft.rfftfreq(data.shape[0], 1.0 / fs)
    sel = np.flatnonzero((freqs >= band_hz[0]) & (freqs <= band_hz[1]) & (freqs > 0))
    if sel.size < 4:
        raise InputError("sweep: fewer than 4 spectral lines in the band (record too short)")
    group = max(int(np.ceil(sel.size / max_lines)), 1)
    n_keep = sel.size // group
    sel = sel[: n_keep * group]
    nb = sum(s.sensor.n_channels for s in base_s)
    kin_b = PlatformKinematics([s.sensor for s in base_s])
    kin_p = PlatformKinematics([s.sensor for s in pay_s])
    omega = 2 * np.pi * freqs[sel]
    base = np.einsum("fic,fc->fi", kin_b.solver(omega), spec[sel, :nb])
    pay = np.einsum("fic,fc->fi", kin_p.solver(omega), spec[sel, nb:])
    t_b, t_p = _reference_transforms(height, reference_point)
    base = base @ t_b.T
    pay = pay @ t_p.T
    if group > 1:  # average cross/auto products per group, keep ratios consistent
        d = DOF_NAMES.index(axis)
        ref = base[:, d]
        w = np.conj(ref)
        power = (np.abs(ref) ** 2).reshape(n_keep, group).sum(1)[:, None]
        base = (base * w[:, None]).reshape(n_keep, group, 6).sum(1) / power
        pay = (pay * w[:, None]).reshape(n_keep, group, 6).sum(1) / power
        f_out = freqs[sel].reshape(n_keep, group).mean(1)
    else:
        f_out = freqs[sel]
    return SineRunEstimate(f_out, base, pay, axis, "swept-sine-fft")


def _interp_complex(x_new: FloatArray, x: FloatArray, y: ComplexArray) -> ComplexArray:
    """Linear interpolation in log frequency of a complex array (n, …) along axis 0."""
    order = np.argsort(x)
    lx, lxn = np.log(x[order]), np.log(x_new)
    flat = y[order].reshape(x.size, -1)
    out = np.empty((x_new.size, flat.shape[1]), complex)
    for j in range(flat.shape[1]):
        out[:, j] = np.interp(lxn, lx, flat[:, j].real) + 1j * np.interp(lxn, lx, flat[:, j].imag)
    return out.reshape((x_new.size,) + y.shape[1:])


def transmissibility_from_runs(runs: Sequence[SineRunEstimate], frequencies_hz: FloatArray | None = None
                               ) -> MeasuredFRF:
    """Transmissibility from single-axis sine runs.

    Each run's base and payload phasors are normalised by the driven base DOF and interpolated
    (log frequency) onto a common grid.  With runs for all six DOFs the full matrix is
    H = Q̃ P̃⁻¹ (columns of Q̃, P̃ = runs), which removes each run's cross-axis base motion (e.g. the
    rotary stage turning about B rather than P0); with fewer runs the result holds one column per
    run, H[:, :, run] = Q̃ (cross-axis base motion not removed).

    Parameters
    ----------
    runs
        At most one run per driven DOF.
    frequencies_hz
        Common grid (Hz); default: log-spaced over the range all runs cover, as many lines as the
        densest run.
    """
    if not runs:
        raise InputError("transmissibility: no sine run given")
    axes = [r.axis for r in runs]
    if len(set(axes)) != len(axes):
        raise InputError(f"transmissibility: more than one run drives {max(axes, key=axes.count)}")
    lo = max(float(r.frequencies_hz.min()) for r in runs)
    hi = min(float(r.frequencies_hz.max()) for r in runs)
    if not hi > lo:
        raise InputError("transmissibility: the runs' frequency ranges do not overlap")
    same = all(r.frequencies_hz.shape == runs[0].frequencies_hz.shape
               and np.allclose(r.frequencies_hz, runs[0].frequencies_hz, rtol=1e-9) for r in runs)
    if frequencies_hz is None and same:
        grid = runs[0].frequencies_hz.copy()
    elif frequencies_hz is None:
        n = 2 * max(r.frequencies_hz.size for r in runs)
        grid = np.logspace(np.log10(lo), np.log10(hi), n)
    else:
        grid = np.asarray(frequencies_hz, float)
        grid = grid[(grid >= lo) & (grid <= hi)]
    runs_sorted = sorted(runs, key=lambda r: DOF_NAMES.index(r.axis))
    q = np.empty((grid.size, 6, len(runs)), complex)
    p = np.empty((grid.size, 6, len(runs)), complex)
    for j, r in enumerate(runs_sorted):
        d = DOF_NAMES.index(r.axis)
        ref = r.base[:, d : d + 1]
        q[:, :, j] = _interp_complex(grid, r.frequencies_hz, r.payload / ref)
        p[:, :, j] = _interp_complex(grid, r.frequencies_hz, r.base / ref)
    method = runs_sorted[0].method
    if len(runs) == 6:
        h = np.linalg.solve(np.swapaxes(p, 1, 2), np.swapaxes(q, 1, 2))
        return MeasuredFRF(grid, np.swapaxes(h, 1, 2), method=method)
    return MeasuredFRF(grid, q, DOF_NAMES, tuple(r.axis for r in runs_sorted), method=method)


# ------------------------------------------------------------------------------------- random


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

    def estimate(self, estimator: str = "H1") -> MeasuredFRF:
        """One estimator as a :class:`MeasuredFRF` (``"H1"``, ``"H2"``, ``"Hv"`` or ``"H1-MIMO"``)."""
        table = {"H1": self.h1, "H2": self.h2, "Hv": self.hv, "H1-MIMO": self.h1_mimo}
        if estimator not in table:
            raise InputError(f"estimator: expected one of {', '.join(table)}, got {estimator!r}")
        coh = (np.repeat(self.multiple_coherence[:, :, None], len(self.inputs), axis=2)
               if estimator == "H1-MIMO" else self.coherence)
        return MeasuredFRF(self.frequencies_hz, table[estimator], DOF_NAMES, self.inputs, coh,
                           method=estimator)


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
    """

    def __init__(self, base_kinematics: PlatformKinematics, payload_kinematics: PlatformKinematics,
                 sample_rate_hz: float, nperseg: int, *, overlap: float = 0.5, window: str = "hann",
                 band_hz: tuple[float, float] | None = None, height: float, reference_point: FloatArray | None = None,
                 inputs: Sequence[str] = DOF_NAMES, gyro_tilt: bool = True,
                 tilt_highpass_hz: float | None = None, reject_gaps: bool = False) -> None:
        self.reject_gaps = reject_gaps
        if not 0 <= overlap < 1 or nperseg < 8:
            raise InputError("Welch: need nperseg ≥ 8 and 0 ≤ overlap < 1")
        self.fs = float(sample_rate_hz)
        self.nperseg = int(nperseg)
        self.step = max(int(round(self.nperseg * (1 - overlap))), 1)
        self.window = get_window(window, self.nperseg)
        self._window32 = self.window.astype(np.float32)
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
        t_b, t_p = _reference_transforms(height, reference_point)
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
        self._tail = np.empty((self._nb + self._np, 0), dtype=np.float32)
        self._tail_ok = np.empty(0, dtype=bool)

    def add(self, base_block: FloatArray, payload_block: FloatArray, valid: np.ndarray | None = None) -> None:
        """Append (n, n_base_channels) and (n, n_payload_channels) samples on the uniform grid.

        ``valid`` (n,) marks samples that are real (not bridged gaps); with ``reject_gaps`` segments
        holding any invalid sample are rejected (counted in :attr:`n_rejected`).
        """
        if base_block.shape[1] != self._nb or payload_block.shape[1] != self._np:
            raise InputError("Welch: block channel count does not match the sensor layout")
        self.add_channel_major(np.vstack([base_block.T, payload_block.T]).astype(np.float32), valid)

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
        return RandomFRF(self.frequencies_hz, self.inputs, h1, h2, np.asarray(hv, complex), np.asarray(coh, float),
                         np.asarray(h_mimo, complex),
                         np.asarray(mcoh, float), self.n_averages)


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


def uniform_chunks(samples: Sequence[SensorSamples], sample_rate_hz: float, chunk: int = 65536,
                   t_range: tuple[float, float] | None = None, channel_major: bool = False
                   ) -> Iterator[tuple[FloatArray, np.ndarray]]:
    """Channels of all ``samples`` resampled (linear interpolation) on a uniform grid, with validity.

    Yields ``(block, valid)``: (≤ chunk, total_channels) blocks in time order and a (≤ chunk,) bool
    mask, False where some sensor's bracketing samples are more than 1.5 of its median sample period
    apart (a gap from frame loss, bridged by the interpolation).  Memory is bounded by one chunk.
    With ``channel_major`` the blocks are (total_channels, ≤ chunk) single-precision arrays instead
    (what :meth:`CrossSpectra.add_channel_major` takes: sensor data have ≤ 16 significant bits, and the
    FFT runs twice as fast).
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
