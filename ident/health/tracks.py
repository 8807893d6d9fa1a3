"""In-flight identified modal frequencies and leg stiffnesses, window by window, smoothed by a Kalman filter.

On each window every leg's stiffness k_i and damping c_i are identified by least squares from the equation
of motion M q̈ + Jᵀ diag(c) J ż + Jᵀ diag(k) J z = 0 in the frequency domain (z = q − p the relative twist,
Z = (Q̈ − P̈)/(iω)², over Hann-windowed segments and the bins of the analysis band), with the model's mass
matrix and Jacobian; the modal frequencies of (M, Jᵀ diag(k) J, Jᵀ diag(c) J) follow.  A random-walk
Kalman filter with a Rauch–Tung–Striebel pass (filterpy) smooths each track.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from threadpoolctl import threadpool_limits

from ident.dof import DOF_NAMES
from ident.health.motion import MotionChannels
from ident.linalg import FloatArray
from ident.model.formulation import SystemMatrices, system_matrices
from ident.model.isolator import Isolator
from ident.model.modes import modal_analysis


@dataclass(frozen=True)
class FrequencyTracks:
    """Tracks over a flight.

    Attributes
    ----------
    time_s : (w,) array
        Window centres.
    dofs : tuple of str
        Mode labels (Tx … Rz), the columns of the frequency arrays.
    frequency_hz, frequency_smoothed_hz, frequency_sigma_hz : (w, 6) arrays
        Identified damped frequency of each mode per window (NaN when not identifiable), its smoothed value
        and the smoother's standard deviation (Hz).
    nominal_hz : (6,) array
        Damped frequencies of the intact model.
    leg_fraction, leg_fraction_smoothed : (w, n_legs) arrays
        Identified stiffness of each leg as a fraction of its nominal value.
    """

    time_s: FloatArray
    dofs: tuple[str, ...]
    frequency_hz: FloatArray
    frequency_smoothed_hz: FloatArray
    frequency_sigma_hz: FloatArray
    nominal_hz: FloatArray
    leg_fraction: FloatArray
    leg_fraction_smoothed: FloatArray


def identify_window(sm: SystemMatrices, u: FloatArray, qa: FloatArray, rate_hz: float,
                    band_hz: tuple[float, float], segment: int,
                    valid: NDArray[np.bool_] | None = None) -> tuple[FloatArray, FloatArray] | None:
    """Per-leg stiffness k (n,) and damping c (n,) from one window.

    Least squares on M Q̈ + Jᵀ diag(c) J Ż + Jᵀ diag(k) J Z = 0 over Hann-windowed segments and the bins
    of ``band_hz``, with Z, Ż from the relative acceleration Q̈ − P̈ divided by (iω)², iω.

    Parameters
    ----------
    u : (n, 6) array
        Base input p̈.
    qa : (n, 6) array
        Payload acceleration q̈ (translations and angular accelerations).
    valid : (n,) bool array, optional
        Segments holding an invalid (bridged) sample are left out; None when fewer than two remain.
    """
    n = u.shape[0]
    if n < segment:
        return None
    jac = sm.jacobian
    legs = jac.shape[0]
    gram = jac @ jac.T
    win = np.hanning(segment)
    freqs = np.fft.rfftfreq(segment, 1.0 / rate_hz)
    sel = (freqs >= band_hz[0]) & (freqs <= band_hz[1])
    iw = 2j * np.pi * freqs[sel]
    normal = np.zeros((2 * legs, 2 * legs))
    rhs = np.zeros(2 * legs)
    used = 0
    for s0 in range(0, n - segment + 1, segment // 2):
        if valid is not None and not valid[s0:s0 + segment].all():
            continue
        used += 1
        uq = np.fft.rfft(win[:, None] * u[s0:s0 + segment], axis=0)[sel].T  # (6, f)
        aq = np.fft.rfft(win[:, None] * qa[s0:s0 + segment], axis=0)[sel].T
        rel = aq - uq
        ext = jac @ (rel / iw**2)  # leg extensions (legs, f)
        rate = jac @ (rel / iw)
        target = jac @ (-sm.mass @ aq)  # J_i · (−M Q̈)
        regs = (ext, rate)
        for a_i, ra in enumerate(regs):
            rhs[a_i * legs:(a_i + 1) * legs] += np.einsum("if,if->i", target, ra.conj()).real
            for b_i, rb in enumerate(regs):
                normal[a_i * legs:(a_i + 1) * legs, b_i * legs:(b_i + 1) * legs] += gram * (ra @ rb.conj().T).real
    if used < 2:
        return None
    try:
        theta = np.linalg.solve(normal, rhs)
    except np.linalg.LinAlgError:
        return None
    return theta[:legs], theta[legs:]


def _smooth(values: FloatArray, drift: float) -> tuple[FloatArray, FloatArray]:
    """Random-walk Kalman filter + RTS smoother per column (NaN = no measurement)."""
    from filterpy.kalman import KalmanFilter  # imported here: filterpy imports scipy.stats (slow start-up)

    w, m = values.shape
    out = np.full((w, m), np.nan)
    sig = np.full((w, m), np.nan)
    for j in range(m):
        z = values[:, j]
        good = np.isfinite(z)
        if good.sum() < 1:
            continue
        spread = float(np.median(np.abs(np.diff(z[good])))) if good.sum() > 2 else float(abs(z[good][0]) * 0.05)
        r = max(spread, 1e-6) ** 2
        kf = KalmanFilter(dim_x=1, dim_z=1)
        kf.x = np.array([[z[good][0]]])
        kf.F = np.eye(1)
        kf.H = np.eye(1)
        kf.P = np.eye(1) * r * 10
        kf.R = np.eye(1) * r
        kf.Q = np.eye(1) * (drift * max(abs(float(z[good][0])), 1e-6)) ** 2
        zs = [np.array([[v]]) if np.isfinite(v) else None for v in z]
        mu, cov, _, _ = kf.batch_filter(zs)
        xs, ps, _, _ = kf.rts_smoother(mu, cov)
        out[:, j] = xs[:, 0, 0]
        sig[:, j] = np.sqrt(ps[:, 0, 0])
    return out, sig


def frequency_tracks(motion: MotionChannels, isolator: Isolator, formulation: str = "rigid-body",
                     window_s: float = 4.0, hop_s: float = 2.0, band_hz: tuple[float, float] = (3.0, 35.0),
                     segment_s: float = 1.0, drift: float = 0.02) -> FrequencyTracks:
    """Identify k, c on windows of ``window_s`` every ``hop_s`` and track frequencies and leg stiffnesses.

    Parameters
    ----------
    motion
        Band-passed channels (their ``payload_accel`` and ``base_input``).
    isolator
        The intact isolator (mass matrix, Jacobian, nominal stiffnesses).
    formulation
        Model formulation (mass matrix and Jacobian).
    window_s, hop_s, segment_s
        Window length, step and Welch segment length (s).
    band_hz
        Frequencies used (Hz).
    drift
        Relative random-walk step of every track per window (smoother's process noise).
    """
    # small matrices times long sample arrays: BLAS threads cost more than they gain
    with threadpool_limits(limits=1, user_api="blas"):
        return _tracks(motion, isolator, formulation, window_s, hop_s, band_hz, segment_s, drift)


def _tracks(motion: MotionChannels, isolator: Isolator, formulation: str, window_s: float, hop_s: float,
            band_hz: tuple[float, float], segment_s: float, drift: float) -> FrequencyTracks:
    if motion.payload_accel.shape[0] != motion.time_s.size:
        raise ValueError("frequency_tracks: motion channels made without payload_accel (with_payload_accel=False)")
    sm = system_matrices(isolator, formulation)
    nominal = modal_analysis(sm)
    rate = 1.0 / motion.dt
    win = int(round(window_s * rate))
    hop = max(int(round(hop_s * rate)), 1)
    seg = int(round(segment_s * rate))
    n = motion.time_s.size
    starts = list(range(0, max(n - win + 1, 0), hop))
    k_nom = isolator.stiffness
    freqs = np.full((len(starts), 6), np.nan)
    fracs = np.full((len(starts), isolator.n_legs), np.nan)
    times = np.zeros(len(starts))
    for w, s0 in enumerate(starts):
        times[w] = motion.time_s[min(s0 + win // 2, n - 1)]
        kc = identify_window(sm, motion.base_input[s0:s0 + win], motion.payload_accel[s0:s0 + win], rate,
                             band_hz, seg, motion.valid[s0:s0 + win])
        if kc is None:
            continue
        k_legs, c_legs = kc
        fracs[w] = k_legs / k_nom
        jac = sm.jacobian
        kk = np.clip(k_legs, 0.0, None)
        cc = np.clip(c_legs, 0.0, None)
        trial = dataclasses.replace(sm, stiffness=jac.T @ (kk[:, None] * jac), damping=jac.T @ (cc[:, None] * jac),
                                    leg_stiffness=kk, leg_damping=cc)
        if trial.unconstrained_dofs():
            continue
        try:
            modes = modal_analysis(trial)
        except (np.linalg.LinAlgError, ValueError):
            continue
        for m in modes.modes:
            if m.dof in DOF_NAMES and m.damped_hz > 0:
                freqs[w, DOF_NAMES.index(m.dof)] = m.damped_hz
    fs, fsig = _smooth(freqs, drift) if len(starts) else (freqs, freqs)
    ls, _ = _smooth(fracs, drift) if len(starts) else (fracs, fracs)
    return FrequencyTracks(time_s=times, dofs=DOF_NAMES, frequency_hz=freqs, frequency_smoothed_hz=fs,
                           frequency_sigma_hz=fsig,
                           nominal_hz=np.array([nominal.by_dof(d).damped_hz for d in DOF_NAMES]),
                           leg_fraction=fracs, leg_fraction_smoothed=ls)
