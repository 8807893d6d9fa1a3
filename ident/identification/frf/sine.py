"""FRFs from sine excitation: tracking / lock-in demodulation, the whole-sweep transform, the matrix.

* swept sine, tracking (:func:`sine_run`): blocks of at least ``1/bandwidth_hz`` s (and ``min_cycles``
  drive cycles); on each block every channel is fitted by least squares to a cos φ(t) + b sin φ(t) +
  c0 + c1 t with φ the instantaneous drive phase (:class:`~ident.identification.frf.types.DrivePhase`).
* stepped sine (:func:`sine_run` with ``stepped``): the same lock-in over each dwell after settling.
* swept sine, whole record (:func:`sweep_fft_run`): the ratio of the payload and base spectra of the
  unwindowed record, exact for a sweep that starts and ends at rest.
* :func:`transmissibility_from_runs`: the matrix from single-axis runs (full 6×6 with six runs).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ident.dof import DOF_NAMES
from ident.errors import InputError
from ident.identification.frf.types import DrivePhase, MeasuredFRF, SineRunEstimate, reference_transforms
from ident.identification.signals import SensorSamples, split_platforms, uniform_chunks
from ident.kinematics import PlatformKinematics
from ident.linalg import ComplexArray, FloatArray


def sweep_departure(drive: DrivePhase, rtol: float = 1e-6) -> float | None:
    """Bench time (s) at which a sweep leaves the start frequency its drive held (:func:`held_start`)."""
    held = held_start(drive, rtol)
    return None if held is None else held[0]


def held_start(drive: DrivePhase, rtol: float = 1e-6) -> tuple[float, float] | None:
    """(departure time (s), held frequency f₀ (Hz)) of a sweep whose drive held its start frequency
    (ramp-up, settling) before sweeping.

    The first running status gives the held frequency f₀; the sweep leaves it between the last status
    at f₀ and the next one, at the time the line through the next two statuses reaches f₀ (in log f
    for a log sweep, in f for a linear one: whichever the next three statuses follow more closely).  None when the
    trace holds no such stretch (it sweeps from its first running status, or never leaves f₀).
    """
    t, f = drive.time_s, drive.frequency_hz
    running = np.flatnonzero(f > 1e-3)
    if running.size < 4:
        return None
    i0 = int(running[0])
    f0 = float(f[i0])
    moved = np.flatnonzero(np.abs(f[i0:] - f0) > rtol * f0)
    if moved.size == 0 or moved[0] < 2:     # no held stretch of at least two statuses at f₀
        return None
    j = i0 + int(moved[0])
    if j + 2 >= f.size or not np.all(np.diff(t[j:j + 3]) > 0) or np.any(f[j:j + 3] <= 0):
        return None
    # log sweeps move by a constant ratio per unit time, linear ones by a constant step: extend the
    # next statuses' line in whichever of f and log f they lie straighter
    tt = t[j:j + 3]
    candidates = []
    for y, y0 in ((f[j:j + 3], f0), (np.log(f[j:j + 3]), np.log(f0))):
        s1, s2 = (y[1] - y[0]) / (tt[1] - tt[0]), (y[2] - y[1]) / (tt[2] - tt[1])
        if s1 == 0 or s2 == 0:
            return None
        candidates.append((abs(s2 / s1 - 1), float(tt[0] - (y[0] - y0) / s1)))
    t_dep = min(candidates)[1]
    return min(max(t_dep, float(t[j - 1])), float(t[j])), f0


def sweep_blocks(drive: DrivePhase, bandwidth_hz: float = 1.0, min_cycles: float = 4.0,
                 min_hz: float = 0.0, t_range: tuple[float, float] | None = None,
                 overlap: float = 0.5) -> list[tuple[float, float]]:
    """Analysis blocks (t0, t1) of a swept sine.

    Each block lasts max(1/bandwidth_hz, min_cycles/f) seconds at the frequency f where it starts,
    and consecutive blocks overlap by the fraction ``overlap``; blocks where the drive is below
    ``min_hz`` (ramps, idle) are skipped.  Without ``t_range`` the blocks start where the sweep leaves
    the start frequency its drive held (:func:`sweep_departure`), so that runs of one sweep law have
    their blocks at the same frequencies wherever their status frames fell; a trace without such a
    hold starts at its first status.
    """
    if not 0 <= overlap < 1:
        raise InputError("tracking filter: overlap must lie in [0, 1)")
    if bandwidth_hz <= 0 or min_cycles <= 0:
        raise InputError("tracking filter: bandwidth_hz and min_cycles must be positive")
    held_hz = None   # the first block's frequency where it starts: the held one (the trace's straight
    if t_range is None:  # line from the last held status to the first swept one cuts the corner)
        held = held_start(drive)
        if held is not None:
            held_hz = held[1]
        t_range = (float(drive.time_s[0]) if held is None else held[0], float(drive.time_s[-1]))
    t_lo, t_hi = t_range
    blocks = []
    t = t_lo
    threshold = max(min_hz, 1e-3)
    while t < t_hi:
        f = float(drive.frequency(np.array([t]))[0]) if held_hz is None or t > t_lo else held_hz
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


#: A tracking block with a stretch without samples (any sensor) longer than this share of it is
#: re-estimated from the samples present, at their mean drive frequency (a lost stretch of the recording
#: inside it); scattered frame loss (a few ms here and there) leaves the block at its nominal frequency.
HOLE_FRACTION = 0.05
#: A tracking block whose samples cover less than this share of it, or hold fewer than
#: :data:`MIN_BLOCK_CYCLES` drive cycles, is not estimated at all (its line is masked).
MIN_BLOCK_COVERAGE = 0.25
MIN_BLOCK_CYCLES = 1.0


def block_coverage(samples: Sequence[SensorSamples], drive: DrivePhase, blocks: Sequence[tuple[float, float]]
                   ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """How much of each block the samples cover, and the drive frequency they see.

    Returns
    -------
    coverage : (n_blocks,) array
        Smallest share, over the sensors, of the block's expected samples (duration / median sample
        period) that are present.
    cycles : (n_blocks,) array
        Drive cycles spanned by the samples present (smallest over the sensors).
    mean_hz : (n_blocks,) array
        Mean instantaneous drive frequency at the present samples of the least covered sensor (Hz):
        what the lock-in of a block with a hole in it estimates the response at.
    longest_gap : (n_blocks,) array
        Longest stretch of the block without samples, over the sensors, as a share of the block
        (the block's edges count as samples).
    """
    edges_t = np.asarray(blocks, float).reshape(-1, 2)
    coverage = np.full(edges_t.shape[0], np.inf)
    cycles = np.full(edges_t.shape[0], np.inf)
    mean_hz = np.full(edges_t.shape[0], np.nan)
    longest = np.zeros(edges_t.shape[0])
    for s in samples:
        t = np.asarray(s.time_s, float)
        period = float(np.median(np.diff(t[: min(t.size, 10001)])))
        edges = np.searchsorted(t, edges_t)
        for k, (i0, i1) in enumerate(edges):
            tt = t[i0:i1]
            length = edges_t[k, 1] - edges_t[k, 0]
            cov = tt.size * period / length
            gaps = np.diff(np.concatenate([[edges_t[k, 0]], tt, [edges_t[k, 1]]]))
            longest[k] = max(longest[k], float(gaps.max()) / length)
            if cov < coverage[k]:
                coverage[k] = cov
                f = drive.frequency(tt) if tt.size else np.zeros(0)
                mean_hz[k] = float(f.mean()) if f.size else np.nan
                cycles[k] = float(np.sum(f) * period)
    return coverage, cycles, mean_hz, longest


def _platform_twists(kin: PlatformKinematics, samples: Sequence[SensorSamples], drive: DrivePhase,
                     blocks: Sequence[tuple[float, float]], freqs: FloatArray) -> ComplexArray:
    phasors = np.hstack([lockin_phasors(s, drive, blocks) for s in samples])
    return kin.acceleration_twist(2 * np.pi * freqs, np.nan_to_num(phasors)) * np.where(
        np.all(np.isfinite(phasors), axis=1), 1.0, np.nan)[:, None]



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
    # A block with a lost stretch of the recording in it (a damaged chunk skipped by the reader): the
    # lock-in uses the samples present only (the fit needs no contiguous record), and the line is put
    # at the mean drive frequency of those samples — not at the block's nominal frequency, which the
    # missing half would have pulled towards its side.  Too little left: the block is lost.
    coverage, cycles, mean_hz, longest_gap = block_coverage(samples, drive, blocks)
    holed = longest_gap > HOLE_FRACTION
    lost = (coverage < MIN_BLOCK_COVERAGE) | (cycles < MIN_BLOCK_CYCLES)
    freqs = np.where(holed & ~lost, mean_hz, freqs)
    kin_b.check(2 * np.pi * float(freqs.mean()))
    kin_p.check(2 * np.pi * float(freqs.mean()))
    base = _platform_twists(kin_b, base_s, drive, blocks, freqs)
    pay = _platform_twists(kin_p, pay_s, drive, blocks, freqs)
    t_b, t_p = reference_transforms(height, reference_point)
    base = base @ t_b.T
    pay = pay @ t_p.T
    lost |= ~(np.all(np.isfinite(base), axis=1) & np.all(np.isfinite(pay), axis=1))
    base[lost] = np.nan
    pay[lost] = np.nan
    if np.all(lost):
        raise InputError("sine run: no analysis block holds enough samples")
    return SineRunEstimate(freqs, base, pay, axis, "stepped-sine" if stepped else "swept-sine",
                           holed & ~lost, lost)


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
    blocks = list(uniform_chunks(list(base_s) + list(pay_s), fs, chunk=1 << 62))
    data = np.vstack([b for b, _ in blocks])
    data = data - data[:1]  # the record starts at rest: remove the static (gravity) reading
    # a gap longer than a period of the band's top frequency (a damaged chunk skipped by the reader) is
    # left out of both spectra, not bridged by an interpolation that would invent a response
    data[_long_gaps(np.concatenate([v for _, v in blocks]), int(np.ceil(fs / band_hz[1])))] = 0.0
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
    t_b, t_p = reference_transforms(height, reference_point)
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


def _long_gaps(valid: np.ndarray, min_len: int) -> np.ndarray:
    """Mask of the runs of False in ``valid`` (n,) that are at least ``min_len`` samples long."""
    edges = np.diff(np.concatenate([[0], (~valid).astype(np.int8), [0]]))
    out = np.zeros(valid.size, dtype=bool)
    for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True):
        if b - a >= min_len:
            out[a:b] = True
    return out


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
    schedule = _shared_schedule(runs)
    edge_rtol = (0.0, 0.0)
    if frequencies_hz is None and same:
        grid = runs[0].frequencies_hz.copy()
    elif frequencies_hz is None and schedule is not None:
        # One block schedule (the same sweep law), a few lines moved by a hole in one run's record or
        # by frame loss: the lines of the least affected run, the others interpolated onto them (each
        # line within half a spacing of its own), not a new grid for everyone.
        grid = schedule.copy()
        if grid.size >= 2 and all(r.method in ("swept-sine", "stepped-sine") for r in runs):
            # one block schedule: each run's edge block is the schedule's edge line (its drive trace puts
            # it a little off, within half a spacing); FFT lines of records of different lengths are not blocks
            edge_rtol = (0.5 * (1 - grid[0] / grid[1]), 0.5 * (grid[-1] / grid[-2] - 1))
    elif frequencies_hz is None:
        n = 2 * max(r.frequencies_hz.size for r in runs)
        grid = np.logspace(np.log10(lo), np.log10(hi), n)
    else:
        grid = np.asarray(frequencies_hz, float)
        grid = grid[(grid >= lo) & (grid <= hi)]
    runs_sorted = sorted(runs, key=lambda r: DOF_NAMES.index(r.axis))
    q = np.empty((grid.size, 6, len(runs)), complex)
    p = np.empty((grid.size, 6, len(runs)), complex)
    known = np.ones((grid.size, len(runs)), bool)  # grid lines each run has a measurement for
    for j, r in enumerate(runs_sorted):
        d = DOF_NAMES.index(r.axis)
        ok = ~r.lost_mask
        ref = r.base[ok, d : d + 1]
        f_ok = r.frequencies_hz[ok]
        q[:, :, j] = _interp_complex(grid, f_ok, r.payload[ok] / ref)
        p[:, :, j] = _interp_complex(grid, f_ok, r.base[ok] / ref)
        known[:, j] = _bridged(grid, r.frequencies_hz, r.lost_mask, edge_rtol)
    method = runs_sorted[0].method
    if len(runs) == 6:
        line_ok = np.asarray(np.all(known, axis=1), bool)  # H = Q P⁻¹ mixes every run at each line
        p[~line_ok] = np.eye(6)
        q[~line_ok] = 0.0
        h = np.linalg.solve(np.swapaxes(p, 1, 2), np.swapaxes(q, 1, 2))
        return MeasuredFRF(grid, np.swapaxes(h, 1, 2), method=method,
                           valid=None if line_ok.all() else np.broadcast_to(line_ok[:, None, None], h.shape))
    q[~np.broadcast_to(known[:, None, :], q.shape)] = 0.0
    return MeasuredFRF(grid, q, DOF_NAMES, tuple(r.axis for r in runs_sorted), method=method,
                       valid=None if known.all() else np.broadcast_to(known[:, None, :], q.shape))


def _shared_schedule(runs: Sequence[SineRunEstimate]) -> FloatArray | None:
    """The lines of the least affected run when all runs follow one block schedule, else None.

    The least affected run has the fewest blocks re-estimated around a hole or lost.  One schedule:
    as many blocks each, and every run's block k within half the least affected run's local line
    spacing (log frequency) of its block k.
    """
    n = runs[0].frequencies_hz.size
    if n < 3 or any(r.frequencies_hz.size != n for r in runs):
        return None

    def affected(r: SineRunEstimate) -> int:
        return int(r.lost_mask.sum()) + (0 if r.reestimated is None else int(np.sum(r.reestimated)))

    best = min(runs, key=affected)
    with np.errstate(divide="ignore", invalid="ignore"):
        logs = np.log(np.array([r.frequencies_hz for r in runs]))
        ref = np.log(best.frequencies_hz)
    if not (np.all(np.isfinite(logs)) and np.all(np.diff(ref) > 0)):
        return None
    step = np.diff(ref)
    half = 0.5 * np.concatenate([[step[0]], np.minimum(step[:-1], step[1:]), [step[-1]]])
    if np.any(np.abs(logs - ref[None]) > half[None]):
        return None
    return best.frequencies_hz


def _bridged(grid: FloatArray, freqs: FloatArray, lost: np.ndarray,
             edge_rtol: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """(n_grid,) bool: grid lines that a run's estimated lines bracket with no lost block between them.

    ``edge_rtol`` (below, above): a grid line this far (relative) outside the run's first or last line
    still counts — on one block schedule, the run's own edge line (its value is taken as it is).
    """
    ok_f = np.sort(freqs[~lost])
    lost_f = np.sort(freqs[lost])
    if ok_f.size == 0:
        return np.zeros(grid.size, bool)
    tol = 1e-9 * grid  # the runs' lines agree to rounding
    inside = (grid >= ok_f[0] * (1 - edge_rtol[0]) - tol) & (grid <= ok_f[-1] * (1 + edge_rtol[1]) + tol)
    hi = np.clip(np.searchsorted(ok_f, grid - tol, side="left"), 0, ok_f.size - 1)
    lo = np.clip(hi - 1, 0, ok_f.size - 1)
    exact = np.abs(ok_f[hi] - grid) <= tol
    between = np.searchsorted(lost_f, ok_f[hi], side="left") - np.searchsorted(lost_f, ok_f[lo], side="right")
    return np.asarray(inside & (exact | (between <= 0)), bool)
