"""A bank of leg-condition hypotheses, each a steady-state Kalman filter (filterpy) of its model.

Each hypothesis (intact, leg i broken, leg i degraded to a fraction) is the relative-coordinate model
of :mod:`ident.health.model` at the IMU rate, x[k+1] = Φ x[k] + B0 u[k] + B1 u[k+1] + w, with
measurements y[k] = H x[k] + v (the payload's translational acceleration and the relative angular rate).
The filter of each hypothesis is a :class:`filterpy.kalman.KalmanFilter` whose covariance is at its
steady state (the discrete Riccati solution, checked to be a fixed point of one predict/update with
filterpy's equations; :meth:`SteadyFilter.kalman_filter` builds the filterpy object itself on demand, so a
replay does not import filterpy and, through it, scipy.stats).  Applying that
steady-state filter to a whole record is a linear time-invariant recursion, which
:func:`innovations` runs for all samples at once; :func:`reference_innovations` runs filterpy's own
predict/update loop sample by sample (slow; used to check the fast path).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import solve_discrete_are, solve_triangular

from ident.dynamics.chunked_recursion import SPARE, SecondOrderRows
from ident.dynamics.discretise import foh_discretise
from ident.dynamics.stepping import run_recursion
from ident.errors import InputError
from ident.health.model import relative_model
from ident.linalg import FloatArray
from ident.model.formulation import system_matrices
from ident.model.isolator import Isolator

if TYPE_CHECKING:
    from filterpy.kalman import KalmanFilter

State = Literal["intact", "leg_broken", "leg_degraded", "leg_degrading"]


@dataclass(frozen=True)
class Hypothesis:
    """One leg condition.

    Attributes
    ----------
    state : {"intact", "leg_broken", "leg_degraded", "leg_degrading"}
        ``leg_degrading`` is a leg slightly below its nominal stiffness (the degrading-fraction
        hypotheses, 0.85 by default), ``leg_degraded`` one well below it (0.5 by default).
    leg : int or None
        Leg number (from 1), None when intact.
    fraction : float
        Stiffness fraction of that leg (1 intact, 0 broken).
    """

    state: State
    leg: int | None
    fraction: float

    @property
    def label(self) -> str:
        """Short label, e.g. ``intact``, ``broken 3``, ``50% 3``."""
        if self.state == "intact":
            return "intact"
        if self.state == "leg_broken":
            return f"broken {self.leg}"
        return f"{self.fraction:.0%} {self.leg}"


def hypothesis_set(n_legs: int, degraded_fraction: float | None = 0.5,
                   degrading_fraction: float | None = None) -> tuple[Hypothesis, ...]:
    """Intact, each leg broken, each leg degraded to ``degraded_fraction`` and each leg degrading to
    ``degrading_fraction`` (either family left out when None)."""
    out = [Hypothesis("intact", None, 1.0)]
    out += [Hypothesis("leg_broken", i, 0.0) for i in range(1, n_legs + 1)]
    for name, frac, state in (("degraded_fraction", degraded_fraction, "leg_degraded"),
                              ("degrading_fraction", degrading_fraction, "leg_degrading")):
        if frac is None:
            continue
        if not 0 < frac < 1:
            raise InputError(f"{name}: must lie strictly between 0 and 1, got {frac}")
        out += [Hypothesis(state, i, frac) for i in range(1, n_legs + 1)]  # type: ignore[arg-type]
    if degraded_fraction is not None and degrading_fraction is not None and not degraded_fraction < degrading_fraction:
        raise InputError(f"degrading_fraction {degrading_fraction}: must be above degraded_fraction "
                         f"{degraded_fraction}")
    return tuple(out)


@dataclass(frozen=True)
class NoiseModel:
    """Noise assumed by every filter of the bank.

    Attributes
    ----------
    input_sigma : (6,) array
        Standard deviation of the error of the measured base input p̈ (m/s², rad/s²) per sample.
    output_sigma : (6,) array
        Standard deviation of the measurement error of y (m/s², rad/s) per sample.
    """

    input_sigma: FloatArray
    output_sigma: FloatArray


@dataclass(frozen=True)
class SteadyFilter:
    """The steady-state Kalman filter of one hypothesis.

    Attributes
    ----------
    hypothesis : Hypothesis
    phi, b0, b1, h : arrays
        Model matrices (12×12, 12×6, 12×6, 6×12).
    q, r : arrays
        Process noise covariance on the drive B0 u[k] + B1 u[k+1] (12×12) and measurement noise (6×6).
    p_prior : (12, 12) array
        Steady-state prior covariance (discrete Riccati solution).
    gain : (12, 6) array
        Steady-state Kalman gain.
    s_chol : (6, 6) array
        Lower Cholesky factor of the innovation covariance S.
    log_det_s : float
    """

    hypothesis: Hypothesis
    phi: FloatArray
    b0: FloatArray
    b1: FloatArray
    h: FloatArray
    q: FloatArray
    r: FloatArray
    p_prior: FloatArray
    gain: FloatArray
    s_chol: FloatArray
    log_det_s: float

    def kalman_filter(self) -> KalmanFilter:
        """The filter as a :class:`filterpy.kalman.KalmanFilter` (F = Φ, B = I on the drive B0 u[k] + B1 u[k+1],
        H, Q, R; P at the steady state, x = 0)."""
        from filterpy.kalman import KalmanFilter

        kf = KalmanFilter(dim_x=12, dim_z=6, dim_u=12)
        kf.F, kf.B, kf.H, kf.Q, kf.R = self.phi, np.eye(12), self.h, self.q, self.r
        kf.P = self.p_prior.copy()
        kf.x = np.zeros(12)
        return kf


def measurement_matrix(accel_output: FloatArray) -> FloatArray:
    """H (6, 12): translational rows of q̈ = accel_output x, then the relative angular rate ż_r."""
    h = np.zeros((6, 12))
    h[:3] = accel_output[:3]
    h[3:, 9:] = np.eye(3)
    return h


def steady_filter(isolator: Isolator, hyp: Hypothesis, formulation: str, dt: float,
                  noise: NoiseModel) -> SteadyFilter:
    """Build the steady-state filter of ``hyp`` for samples ``dt`` (s) apart.

    Raises
    ------
    ident.errors.GeometricallyUnstable
        When the hypothesis leaves a DOF unconstrained (e.g. a broken leg of a six-leg layout).
    """
    cond = isolator if hyp.leg is None else isolator.with_degraded_leg(hyp.leg, hyp.fraction)
    sm = system_matrices(cond, formulation)
    sm.require_constrained()
    rm = relative_model(sm)
    dm = foh_discretise(rm.a, rm.b, dt)
    h = measurement_matrix(rm.accel_output)
    bsum = dm.b0 + dm.b1
    q = bsum @ np.diag(np.asarray(noise.input_sigma, float) ** 2) @ bsum.T
    q = 0.5 * (q + q.T) + 1e-18 * np.eye(12)
    r = np.diag(np.asarray(noise.output_sigma, float) ** 2)
    p_prior = solve_discrete_are(dm.phi.T, h.T, q, r)
    s = h @ p_prior @ h.T + r
    gain = p_prior @ h.T @ np.linalg.inv(s)
    # one update (filterpy's Joseph form) and one predict must leave the prior unchanged at the steady state
    ikh = np.eye(12) - gain @ h
    p_next = dm.phi @ (ikh @ p_prior @ ikh.T + gain @ r @ gain.T) @ dm.phi.T + q
    if not np.allclose(p_next, p_prior, rtol=1e-6, atol=1e-12 * float(np.abs(p_prior).max())):
        raise RuntimeError(f"hypothesis {hyp.label}: Riccati solution is not a predict/update fixed point")
    chol = np.linalg.cholesky(0.5 * (s + s.T))
    return SteadyFilter(hypothesis=hyp, phi=dm.phi, b0=dm.b0, b1=dm.b1, h=h, q=q, r=r, p_prior=p_prior, gain=gain,
                        s_chol=chol, log_det_s=float(2 * np.log(np.diag(chol)).sum()))


def innovations(filt: SteadyFilter, u: FloatArray, y: FloatArray) -> FloatArray:
    """Innovations of the steady-state filter over a whole record, starting from x̂ = 0.

    Parameters
    ----------
    u : (n, 6) array
        Base input p̈ per sample.
    y : (n, 6) array
        Measurements per sample.

    Returns
    -------
    (n, 6) array
        e[k] = y[k] − H x̂⁻[k].
    """
    n = u.shape[0]
    if n < 2:
        return y.copy()
    ftilde = filt.phi @ (np.eye(12) - filt.gain @ filt.h)
    mix = np.hstack([filt.phi @ filt.gain, filt.b0, filt.b1])  # drive = mix @ [y_k; u_k; u_{k+1}]
    drive = mix[:, :6] @ y[:-1].T + mix[:, 6:12] @ u[:-1].T + mix[:, 12:] @ u[1:].T
    states, last = run_recursion(ftilde, drive)
    xs = np.hstack([states, last[:, None]])
    return y - (filt.h @ xs).T


def _loglik_from_squares(r2: FloatArray, log_det_s: float | FloatArray, dof: float | None) -> FloatArray:
    """Log-likelihood from squared whitened innovations r² (Gaussian, or Student t with ``dof``);
    ``log_det_s`` broadcasts against ``r2``."""
    m = 6
    if dof is None:
        return -0.5 * (r2 + log_det_s + m * np.log(2 * np.pi))
    from scipy.special import gammaln

    const = gammaln((dof + m) / 2) - gammaln(dof / 2) - 0.5 * m * np.log(dof * np.pi)
    return const - 0.5 * log_det_s - 0.5 * (dof + m) * np.log1p(r2 / dof)


def log_likelihoods(filt: SteadyFilter, e: FloatArray, dof: float | None = None) -> FloatArray:
    """Log-likelihood of each innovation e (n, 6): N(0, S), or a multivariate Student t with scale S and
    ``dof`` degrees of freedom (heavy tails: a transient after lost samples weighs little); returns (n,)."""
    w = solve_triangular(filt.s_chol, e.T, lower=True)
    return _loglik_from_squares(np.einsum("ij,ij->j", w, w), filt.log_det_s, dof)


@dataclass(frozen=True)
class RealModalForm:
    """The predictor of one steady filter in real modal form, for :func:`stacked_forms`.

    The predictor x̂⁻[k+1] = F̃ x̂⁻[k] + [ΦK, B0, B1] [y[k]; u[k]; u[k+1]] is diagonalised (F̃ = V Λ V⁻¹,
    one mode of each complex-conjugate pair kept).  A complex mode η[k] = λ η[k−1] + d[k] is run as the
    real second-order recursion v[k] = 2 Re λ v[k−1] − |λ|² v[k−2] + d[k] on the real and imaginary parts
    of its drive, since η = (1 − λ̄ z⁻¹) v; that first-order numerator is applied in the output map.

    Attributes
    ----------
    drive : (r, 18) array
        Rows of the real drive (Re d, Im d of each complex mode, d of each real mode) from the regressors.
    groups : tuple of (row, rows, denominator)
        Each mode's first row, its number of rows (2 or 1) and its recursion's denominator coefficients.
    out_now, out_prev : (6, r) arrays
        Whitened output map on v[k] and on v[k−1]: innovation e[k] = L⁻¹ y[k] − out_now v[k] − out_prev v[k−1].
    linv : (6, 6) array
        Inverse of the innovation covariance's Cholesky factor.
    """

    drive: FloatArray
    groups: tuple[tuple[int, int, FloatArray], ...]
    out_now: FloatArray
    out_prev: FloatArray
    linv: FloatArray


def real_modal_form(filt: SteadyFilter) -> RealModalForm:
    """The real modal form of ``filt``'s predictor (see :class:`RealModalForm`)."""
    ftilde = filt.phi @ (np.eye(12) - filt.gain @ filt.h)
    mix = np.hstack([filt.phi @ filt.gain, filt.b0, filt.b1])
    lam, vec = np.linalg.eig(ftilde)
    keep = np.flatnonzero(lam.imag >= -1e-12 * np.abs(lam))
    linv = np.linalg.inv(filt.s_chol)
    proj = np.linalg.inv(vec)[keep] @ mix  # (m, 18) complex
    weights = linv @ filt.h @ vec[:, keep]  # (6, m) complex: output of one unit of each kept mode
    drive: list[FloatArray] = []
    now: list[FloatArray] = []
    prev: list[FloatArray] = []
    groups: list[tuple[int, int, FloatArray]] = []
    for i, mode in enumerate(keep):
        lm = lam[mode]
        c = weights[:, i]
        row = len(drive)
        if lm.imag > 1e-12 * abs(lm):  # a pair: Re(2 c η) with η = v − λ̄ v[k−1]
            c2, cl = 2.0 * c, 2.0 * c * np.conj(lm)
            drive += [proj[i].real, proj[i].imag]
            now += [c2.real, -c2.imag]
            prev += [-cl.real, cl.imag]
            groups.append((row, 2, np.array([1.0, -2.0 * lm.real, abs(lm) ** 2])))
        else:  # a real mode: η = v, a first-order recursion
            drive.append(proj[i].real)
            now.append(c.real)
            prev.append(np.zeros(6))
            groups.append((row, 1, np.array([1.0, -lm.real])))
    return RealModalForm(drive=np.array(drive), groups=tuple(groups), out_now=np.array(now).T,
                         out_prev=np.array(prev).T, linv=linv)


LOGLIK_BLOCK = 4096  # samples per block of bank_evidence: a block's arrays stay in cache (the fastest of 2048–32768)


def bank_log_likelihoods(filters: tuple[SteadyFilter, ...] | list[SteadyFilter], u: FloatArray, y: FloatArray,
                         dof: float | None = None, block: int = LOGLIK_BLOCK) -> FloatArray:
    """:func:`log_likelihoods` of every filter's :func:`innovations`, (n, h), in time blocks of ``block`` samples
    (:func:`bank_evidence` without the separation)."""
    return bank_evidence(filters, u, y, dof, block, separation=False)[0]


@dataclass(frozen=True)
class StackedForms:
    """The real modal forms of a bank's filters stacked into arrays, for :func:`bank_evidence`.

    Every filter's predictor has as many modal rows r as states (a complex pair two, a real mode one), so the
    forms stack along a leading hypothesis axis.

    Attributes
    ----------
    drive : (h·r, 18) array
        Every filter's :attr:`RealModalForm.drive`, one above the next (filter j's rows j·r … j·r + r − 1).
    recursion : SecondOrderRows
        Every drive row's recursion (its mode's denominator), advanced for all rows at once.
    out_map : (h, 12, r) array
        Per filter, :attr:`RealModalForm.out_now` (rows 0–5) above :attr:`RealModalForm.out_prev` (rows 6–11).
    linv : (h·6, 6) array
        Every filter's :attr:`RealModalForm.linv`, one above the next.
    to_ref : (h, 6, 6) array
        L₀⁻¹ L_j per filter (the identity for filter 0).
    log_det_s : (h,) array
    """

    drive: FloatArray
    recursion: SecondOrderRows
    out_map: FloatArray
    linv: FloatArray
    to_ref: FloatArray
    log_det_s: FloatArray


def stacked_forms(filters: tuple[SteadyFilter, ...] | list[SteadyFilter]) -> StackedForms:
    """:func:`real_modal_form` of every filter, stacked (see :class:`StackedForms`)."""
    forms = [real_modal_form(f) for f in filters]
    r = forms[0].drive.shape[0]
    if any(fm.drive.shape[0] != r for fm in forms):
        raise ValueError("bank_evidence: every filter must have the same number of states")
    a1 = np.zeros(len(forms) * r)
    a2 = np.zeros(len(forms) * r)
    for j, fm in enumerate(forms):
        for row, rows, den in fm.groups:  # den = [1, −a1] or [1, −a1, −a2]
            a1[j * r + row:j * r + row + rows] = -den[1]
            a2[j * r + row:j * r + row + rows] = -den[2] if den.size > 2 else 0.0
    return StackedForms(drive=np.vstack([fm.drive for fm in forms]),
                        recursion=SecondOrderRows.build(a1, a2),
                        out_map=np.stack([np.vstack([fm.out_now, fm.out_prev]) for fm in forms]),
                        linv=np.vstack([fm.linv for fm in forms]),
                        to_ref=np.stack([forms[0].linv @ f.s_chol for f in filters]),
                        log_det_s=np.array([f.log_det_s for f in filters]))


def _evidence_blocks(sf: StackedForms, u: FloatArray, y: FloatArray, dof: float | None, edges: list[int],
                     separation: bool) -> Iterator[tuple[int, int, FloatArray, FloatArray | None]]:
    """The stacked bank's per-sample evidence, one time block after the next (see :func:`bank_evidence`).

    Sample k's modal drive comes from the regressors [y[k−1]; u[k−1]; u[k]] (none for k = 0: every state starts
    at rest); each row's recursion state is carried from block to block.

    Parameters
    ----------
    edges
        Increasing block boundaries from 0 to the last sample wanted (every block at least one sample long
        and at most ``sf.recursion`` allows).

    Yields
    ------
    c0, c1 : int
        The block's samples c0 … c1−1 (mm = c1 − c0).
    loglik : (h, mm) array
        Log-likelihood of each sample under each filter (a work array, valid until the next block).
    separation : (h − 1, mm) array or None
        ‖L₀⁻¹ (ŷ_j − ŷ₀)‖² of filters 1 … h−1 (None unless ``separation``).
    """
    rec = sf.recursion
    h, r = sf.out_map.shape[0], sf.out_map.shape[2]
    big = max(c1 - c0 for c0, c1 in zip(edges[:-1], edges[1:], strict=True))
    nc, chunk = rec.chunks(big), rec.chunk
    yt = np.ascontiguousarray(y.T)
    ut = np.ascontiguousarray(u.T)
    # work arrays reused by every block (fresh ones of this size would each be mapped and faulted in anew)
    reg = np.zeros((18, nc, chunk + SPARE))  # [y[k−1]; u[k−1]; u[k]] of every sample, in the chunk layout
    reg_flat = np.zeros((18, nc * chunk))
    drive = np.empty((h * r, nc, chunk + SPARE))
    v = np.empty((h * r, nc, chunk))
    mapped = np.empty((h, 12, nc * chunk))
    white = np.empty((h * 6, big))
    r2 = np.empty((h, big))
    diff = np.empty((max(h - 1, 1), 6, big))
    state = np.zeros((h * r, 2))  # (v[k−1], v[k−2]) of every row before the block
    for c0, c1 in zip(edges[:-1], edges[1:], strict=True):
        mm = c1 - c0
        cb = rec.chunks(mm)
        k0 = max(c0, 1)  # sample 0 has no drive
        reg_flat[:, :k0 - c0] = 0.0
        reg_flat[:6, k0 - c0:mm] = yt[:, k0 - 1:c1 - 1]
        reg_flat[6:12, k0 - c0:mm] = ut[:, k0 - 1:c1 - 1]
        reg_flat[12:, k0 - c0:mm] = ut[:, k0:c1]
        w = reg[:, :cb]
        w[:, :, :chunk] = reg_flat[:, :cb * chunk].reshape(18, cb, chunk)
        x = np.matmul(sf.drive, w.reshape(18, -1), out=drive[:, :cb].reshape(h * r, -1)).reshape(h * r, cb, -1)
        v_prev = state[:, 0].copy()  # v[c0 − 1], for the first sample's out_prev term
        vv = rec.advance(x, state, mm, out=v[:, :cb]).reshape(h, r, cb * chunk)
        mp = np.matmul(sf.out_map, vv, out=mapped[:, :, :cb * chunk])  # out_now v (rows 0–5), out_prev v (6–11)
        wh = np.matmul(sf.linv, yt[:, c0:c1], out=white[:, :mm]).reshape(h, 6, mm)
        wh -= mp[:, :6, :mm]
        wh[:, :, 0] -= np.matmul(sf.out_map[:, 6:], v_prev.reshape(h, r, 1))[:, :, 0]
        wh[:, :, 1:] -= mp[:, 6:, :mm - 1]
        sq = np.einsum("hij,hij->hj", wh, wh, out=r2[:, :mm])
        ll = _loglik_from_squares(sq, sf.log_det_s[:, None], dof)
        sep = None
        if separation and h > 1:
            d = np.matmul(sf.to_ref[1:], wh[1:], out=diff[:, :, :mm])
            np.subtract(wh[:1], d, out=d)
            sep = np.einsum("hij,hij->hj", d, d, out=r2[1:, :mm])
        yield c0, c1, ll, sep


def _time_edges(n: int, block: int, first: int = 0) -> list[int]:
    """Block boundaries 0, block, … (below ``first``), first, first + block, … up to n (no empty block)."""
    first = min(max(first, 0), n)
    return [*range(0, first, block), *range(first, n, block), n]


def bank_evidence(filters: tuple[SteadyFilter, ...] | list[SteadyFilter], u: FloatArray, y: FloatArray,
                  dof: float | None = None, block: int = LOGLIK_BLOCK,
                  separation: bool = True, stacked: StackedForms | None = None) -> tuple[FloatArray, FloatArray]:
    """Log-likelihoods of every filter and each one's prediction separation from the first (intact) one.

    The innovations of :func:`innovations` in real modal form (:class:`RealModalForm`), for every filter at
    once and in time blocks of ``block`` samples, so that the memory stays bounded (a block's regressors and
    intermediate arrays, not the whole record's): all filters' drives come from one matrix product per block,
    every modal recursion from the batched Toeplitz products of
    :class:`ident.dynamics.chunked_recursion.SecondOrderRows` (state carried across blocks), and all outputs
    from one stacked product (:class:`StackedForms`).

    Parameters
    ----------
    filters
        The bank's steady filters; ``filters[0]`` is the reference (intact) one.
    u, y : (n, 6) arrays
        Base input and payload output.
    dof
        Student-t degrees of freedom (None: Gaussian).
    block
        Samples per block.
    separation
        Also compute the separation (else it is returned as zeros).
    stacked
        :func:`stacked_forms` of ``filters``, if already built.

    Returns
    -------
    loglik : (n, h) array
        Log-likelihood of every sample under every filter.
    separation : (n, h) array
        ‖L₀⁻¹ (ŷ_j − ŷ₀)‖², the squared difference between filter j's one-step prediction and the
        reference filter's, whitened by the reference's innovation covariance (column 0 is zero).
        With e_j = L_j w_j (w_j filter j's whitened innovation), L₀⁻¹ (e₀ − e_j) = w₀ − L₀⁻¹ L_j w_j.
    """
    n = u.shape[0]
    h = len(filters)
    out = np.empty((n, h))
    sep = np.zeros((n, h))
    if n < 2:  # no prediction yet: every innovation is y itself, every separation 0
        for j, f in enumerate(filters):
            out[:, j] = log_likelihoods(f, y, dof)
        return out, sep
    sf = stacked_forms(filters) if stacked is None else stacked
    for c0, c1, ll, sp in _evidence_blocks(sf, u, y, dof, _time_edges(n, _block_size(sf, block)), separation):
        out[c0:c1] = ll.T
        if sp is not None:
            sep[c0:c1, 1:] = sp.T
    return out, sep


def _block_size(sf: StackedForms, block: int) -> int:
    """``block`` (≥ 1), at most what ``sf``'s recursion tables allow."""
    return max(1, min(int(block), sf.recursion.max_samples))


def bank_block_evidence(filters: tuple[SteadyFilter, ...] | list[SteadyFilter], u: FloatArray, y: FloatArray,
                        counted: NDArray[np.bool_], first: int, per_block: int, dof: float | None = None,
                        stacked: StackedForms | None = None, block: int = LOGLIK_BLOCK,
                        ) -> tuple[FloatArray, FloatArray]:
    """:func:`bank_evidence` summed over evidence blocks: the counted samples' log-likelihoods and separations.

    Parameters
    ----------
    filters, u, y, dof, stacked
        As for :func:`bank_evidence`.
    counted : (n,) bool array
        Samples whose evidence counts (the others add nothing to their block).
    first : int
        First sample of the first evidence block (the samples before it only settle the filters).
    per_block : int
        Samples per evidence block; the samples after the last whole block are not used.
    block
        Samples per time block of the computation (rounded down to whole evidence blocks).

    Returns
    -------
    loglik : (b, h) array
        Σ over each evidence block's counted samples of the log-likelihood under every filter,
        b = (n − first) // per_block.
    separation : (b, h) array
        The same sums of the separation (column 0 is zero).
    """
    n = u.shape[0]
    h = len(filters)
    nb = max((n - first) // per_block, 0)
    out = np.zeros((nb, h))
    sep = np.zeros((nb, h))
    if nb == 0:
        return out, sep
    if n < 2:
        ll1, _ = bank_evidence(filters, u, y, dof)
        out[:] = np.where(counted[first:first + per_block, None], ll1[first:first + per_block], 0.0).sum(axis=0)
        return out, sep
    sf = stacked_forms(filters) if stacked is None else stacked
    if per_block > sf.recursion.max_samples:
        raise ValueError(f"bank_block_evidence: {per_block} samples per block, at most {sf.recursion.max_samples}")
    step = per_block * max(_block_size(sf, block) // per_block, 1)
    stop = first + nb * per_block
    for c0, c1, ll, sp in _evidence_blocks(sf, u, y, dof, _time_edges(stop, step, first), True):
        if c1 <= first:
            continue
        skip = ~counted[c0:c1]
        b0 = (c0 - first) // per_block
        k = (c1 - c0) // per_block
        np.copyto(ll, 0.0, where=skip)
        out[b0:b0 + k] = ll.reshape(h, k, per_block).sum(axis=2).T
        if sp is not None:
            np.copyto(sp, 0.0, where=skip)
            sep[b0:b0 + k, 1:] = sp.reshape(h - 1, k, per_block).sum(axis=2).T
    return out, sep


def reference_innovations(filt: SteadyFilter, u: FloatArray, y: FloatArray) -> FloatArray:
    """The same innovations from filterpy's predict/update loop, sample by sample (slow)."""
    kf = filt.kalman_filter()
    out = np.zeros_like(y)
    for k in range(u.shape[0]):
        kf.update(y[k])
        out[k] = np.ravel(kf.y)
        if k + 1 < u.shape[0]:
            kf.predict(u=filt.b0 @ u[k] + filt.b1 @ u[k + 1])
    return out


