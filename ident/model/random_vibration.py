"""Random-vibration response of the isolated payload to a base acceleration PSD.

Spectral method (DESIGN.md §2): S_q(f) = Σ_j |H_qj(f)|² S_pj(f), S_p = S_a / ω⁴ for displacement
input, the excited base DOFs uncorrelated.  Cross-check: a time-domain simulation of a random-phase
multisine that carries exactly the same PSD on a fine frequency grid, integrated step by step through
the exact (first-order-hold) discretisation of the state equations (:mod:`ident.dynamics`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ident.dof import DOF_NAMES
from ident.dynamics.stepping import simulate_lti
from ident.dynamics.synthesis import multisine, psd_amplitudes
from ident.linalg import FloatArray
from ident.model.formulation import Formulation, SystemMatrices
from ident.model.psd import AccelerationPSD, Interpolation
from ident.model.transmissibility import transmissibility_response


@dataclass(frozen=True)
class RandomResponse:
    """Spectral random-vibration response of the payload.

    Attributes
    ----------
    formulation : str
    interpolation : {"log-log", "linear"}
        How the input PSD was interpolated between breakpoints.
    input_rms_g : float
        RMS of the input PSD of one excited axis (g).
    frequencies_hz : (n_freq,) array
    displacement_psd : (n_freq, 6) array
        One-sided PSD of each payload DOF, m²/Hz for Tx Ty Tz and rad²/Hz for Rx Ry Rz.
    displacement_rms : (6,) array
        RMS displacement (m) and rotation (rad).
    acceleration_rms : (6,) array
        RMS acceleration (m/s²) and angular acceleration (rad/s²).
    peak_factor : float
        Statistic used for peaks: peak = peak_factor × RMS (3 for 3σ).
    displacement_peak : (6,) array
        peak_factor × displacement_rms.
    """

    formulation: Formulation
    interpolation: Interpolation
    input_rms_g: float
    frequencies_hz: FloatArray
    displacement_psd: FloatArray
    displacement_rms: FloatArray
    acceleration_rms: FloatArray
    peak_factor: float
    displacement_peak: FloatArray


@dataclass(frozen=True)
class RandomTimeResponse:
    """Time-domain cross-check of :class:`RandomResponse`.

    Attributes
    ----------
    duration_s, sample_rate_hz, frequency_step_hz : float
        Length of the analysed (steady, periodic) record, its sample rate, and the multisine grid step.
    displacement_rms : (6,) array
        RMS of each payload DOF over the record (m, rad).
    displacement_max : (6,) array
        Largest absolute value seen over the record (m, rad).
    spectral_rms : (6,) array
        The spectral method's RMS on the same frequency grid (m, rad).
    """

    duration_s: float
    sample_rate_hz: float
    frequency_step_hz: float
    displacement_rms: FloatArray
    displacement_max: FloatArray
    spectral_rms: FloatArray

    def relative_difference(self) -> FloatArray:
        """(time − spectral) / spectral RMS for each DOF, shape (6,)."""
        return (self.displacement_rms - self.spectral_rms) / self.spectral_rms

    def significant(self, floor: float = 1e-6) -> NDArray[np.bool_]:
        """DOFs whose spectral RMS exceeds ``floor`` × the largest (m and rad compared at a 1 m arm).

        A DOF the excitation barely reaches (e.g. Rz under Tx/Ty/Tz inputs, ~10⁻⁷ of the
        translations) sits at the round-off level of the other states and is not compared.
        """
        return self.spectral_rms > floor * float(self.spectral_rms.max())


def _input_selector(psd: AccelerationPSD) -> FloatArray:
    sel = np.zeros(6)
    for axis in psd.axes:
        sel[DOF_NAMES.index(axis)] = 1.0
    return sel


def random_response(
    matrices: SystemMatrices,
    psd: AccelerationPSD,
    peak_factor: float = 3.0,
    n_freq: int = 8000,
) -> RandomResponse:
    """Payload response PSDs, RMS and peaks for a base acceleration PSD.

    Parameters
    ----------
    matrices
        The model.
    psd
        Base acceleration PSD, applied uncorrelated to each of ``psd.axes``.
    peak_factor
        Peak statistic (3 → 3σ).
    n_freq
        Log-spaced integration points across the PSD's band.
    """
    f = np.logspace(np.log10(psd.frequencies_hz[0]), np.log10(psd.frequencies_hz[-1]), n_freq)
    w = 2 * np.pi * f
    s_a = psd.evaluate_si(f)  # (m/s²)²/Hz per excited axis
    s_p = s_a / w**4  # base displacement PSD, m²/Hz (rad²/Hz for rotational axes)
    h = transmissibility_response(matrices, f).matrix  # (f, out, in)
    sel = _input_selector(psd)
    s_q = np.einsum("foi,i->fo", np.abs(h) ** 2, sel) * s_p[:, None]
    disp_rms = np.sqrt(np.trapezoid(s_q, f, axis=0))
    acc_rms = np.sqrt(np.trapezoid(s_q * (w**4)[:, None], f, axis=0))
    return RandomResponse(
        formulation=matrices.formulation, interpolation=psd.interpolation, input_rms_g=psd.rms_g(),
        frequencies_hz=f, displacement_psd=s_q, displacement_rms=disp_rms, acceleration_rms=acc_rms,
        peak_factor=peak_factor, displacement_peak=peak_factor * disp_rms,
    )


def random_response_time_domain(
    matrices: SystemMatrices,
    psd: AccelerationPSD,
    frequency_step_hz: float = 0.05,
    sample_rate_hz: float | None = None,
    seed: int = 0,
) -> RandomTimeResponse:
    """Simulate the payload under a random-phase multisine with the PSD, and measure RMS.

    The excited base axes share a periodic multisine whose lines sit at the centres (k + ½)·Δf of
    Δf-wide bands across the PSD's breakpoints, each with amplitude √(2 S_a(f_k) Δf) and a random
    phase (a midpoint-rule multisine whose RMS converges to the continuous PSD's).  The axes differ
    by Walsh-coded line signs, which makes them uncorrelated: their cross-terms cancel between
    neighbouring lines.  Base displacement and velocity follow exactly per line.  The 12-state
    system is stepped with its exact first-order-hold discretisation (diagonalised, so each
    discrete mode is one first-order recursion) for two periods; the second, steady one is analysed.

    Parameters
    ----------
    frequency_step_hz
        Band width Δf (Hz); the analysed record lasts 2/Δf s.
    sample_rate_hz
        Simulation rate (default 4 × the PSD's top frequency, adjusted to whole periods).
    seed
        Seed of the random phases.

    Returns
    -------
    RandomTimeResponse
        With ``spectral_rms`` from :func:`random_response` (continuous integral) for comparison.
    """
    rng = np.random.default_rng(seed)
    f_lo, f_top = float(psd.frequencies_hz[0]), float(psd.frequencies_hz[-1])
    grid = frequency_step_hz / 2.0  # FFT grid; lines on its odd bins are band centres
    fs = 4.0 * f_top if sample_rate_hz is None else float(sample_rate_hz)
    n = int(np.ceil(fs / grid))
    n += n % 2
    fs = n * grid
    freqs = np.fft.rfftfreq(n, 1.0 / fs)
    bins = np.arange(freqs.size)
    lines = (bins % 2 == 1) & (freqs > f_lo) & (freqs < f_top)
    amp = np.zeros_like(freqs)
    amp[lines] = psd_amplitudes(psd.evaluate_si(freqs[lines]), frequency_step_hz)  # band Δf per line
    sel = _input_selector(psd)
    excited = np.flatnonzero(sel)
    line_bins = np.flatnonzero(lines)
    line_index = np.arange(line_bins.size)
    phases = 2 * np.pi * rng.random(line_bins.size)
    u = np.zeros((n, 12))  # [p, ṗ]
    for order, j in enumerate(excited):
        # Walsh-coded signs: input j's lines carry (−1)^popcount(order & k), so for any two axes the
        # cross-terms at neighbouring lines alternate in sign and cancel (uncorrelated axes), while
        # every line keeps its exact midpoint-rule power.
        walsh = np.array([(-1.0) ** bin(order & int(k)).count("1") for k in line_index])
        line_amp = np.zeros(freqs.size)
        line_phase = np.zeros(freqs.size)
        line_amp[line_bins] = amp[line_bins] * walsh
        line_phase[line_bins] = phases
        # base displacement and velocity: the acceleration multisine integrated twice and once
        u[:, j], u[:, 6 + j] = multisine(line_amp, line_phase, n, 1.0 / fs, orders=(-2, -1))
    b = np.vstack([np.zeros((6, 12)),
                   np.hstack([np.linalg.solve(matrices.mass, matrices.stiffness),
                              np.linalg.solve(matrices.mass, matrices.damping)])])
    x = simulate_lti(matrices.state_matrix(), b, np.vstack([u, u]), 1.0 / fs)
    steady = x[n:, :6]
    spectral = random_response(matrices, psd).displacement_rms
    return RandomTimeResponse(
        duration_s=n / fs, sample_rate_hz=fs, frequency_step_hz=frequency_step_hz,
        displacement_rms=np.sqrt(np.mean(steady**2, axis=0)),
        displacement_max=np.abs(steady).max(axis=0), spectral_rms=spectral,
    )


__all__ = ["RandomResponse", "RandomTimeResponse", "random_response", "random_response_time_domain"]
