"""The simulated isolator: exact discretisation of the base-excited linear model M, C, K.

The model (DESIGN.md §2) is M q̈ + C (q̇ − ṗ) + K (q − p) = 0 with q the payload twist and p the base
twist, both about the model's reference point.  In state form, x = [q, q̇] (12,), u = [p, ṗ] (12,):

    ẋ = A x + B u,   A = [[0, I], [−M⁻¹K, −M⁻¹C]],   B = [[0, 0], [M⁻¹K, M⁻¹C]].

Between grid instants the base motion is interpolated, and for that interpolated input the
discretisation is exact: x[k+1] = Φ x[k] + Γ0 u[k] + Γ1 u[k+1] with Φ = e^{A dt}.

``hold="hermite"`` (default)
    p is the cubic Hermite interpolant of the samples of p and ṗ, and the rate input is its exact
    derivative; the response to a sampled sine then equals H(ω) to O((ω dt)⁴) (3.5·10⁻⁷ relative at
    80 Hz with dt = 0.25 ms).  Γ0, Γ1 from the integrals ∫ e^{A(dt−s)} (s/dt)^m ds, m = 0…3, by one block
    matrix exponential (Van Loan).
``hold="foh"``
    p and ṗ each piecewise linear (first-order hold, scipy's ``cont2discrete(..., method="foh")``);
    a sampled sine is then seen through sinc²(ω dt / 2) (0.13 % low at 80 Hz with dt = 0.25 ms).

The recursion runs in modal coordinates z = V⁻¹ x (one mode of each conjugate pair), one
first-order complex filter per mode (``scipy.signal.lfilter``), so a block of any length costs a few
vector operations; the state is kept between calls and the result does not depend on how the input
is cut into blocks.  Blocks up to 256 steps use cached Toeplitz products per mode (no ``lfilter``
call overhead); a 200-step block costs ~0.1 ms, so a 4 kHz plant advanced in 50 ms blocks runs a
few hundred times faster than real time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import expm
from scipy.signal import cont2discrete, lfilter

from ident.model.formulation import SystemMatrices

FloatArray = NDArray[np.float64]

#: Eigenvector bases worse conditioned than this use the direct state recursion instead.
MODAL_CONDITION_LIMIT = 1e8
#: Steps processed together inside :meth:`IsolatorPlant.advance` (keeps the working set in cache).
SUB_BLOCK = 4096
#: Blocks up to SHORT_BLOCK steps are advanced in chunks of TOEPLITZ_CHUNK steps by a cached per-mode
#: Toeplitz product instead of ``lfilter`` (whose per-call overhead dominates short blocks).
TOEPLITZ_CHUNK = 32
SHORT_BLOCK = 256

Hold = Literal["hermite", "foh"]

# Cubic Hermite basis on τ ∈ [0, 1] as coefficients of τ⁰…τ³: p(τ) = h00 p0 + dt h10 v0 + h01 p1 + dt h11 v1.
_H00 = np.array([1.0, 0.0, -3.0, 2.0])
_H10 = np.array([0.0, 1.0, -2.0, 1.0])
_H01 = np.array([0.0, 0.0, 3.0, -2.0])
_H11 = np.array([0.0, 0.0, -1.0, 1.0])


def _derivative(coef: FloatArray) -> FloatArray:
    """d/dτ of a polynomial given by coefficients of τ⁰…τ³ (result padded to 4 terms)."""
    return np.append(coef[1:] * np.arange(1, coef.size), 0.0)


def hermite_hold_matrices(a: FloatArray, b_pos: FloatArray, b_rate: FloatArray, dt: float
                          ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Exact discretisation of ẋ = A x + B_p p + B_v ṗ with p a cubic Hermite interpolant.

    Parameters
    ----------
    a : (n, n) array
    b_pos, b_rate : (n, m) arrays
        Input matrices of p and ṗ.
    dt : float

    Returns
    -------
    phi : (n, n) array
        e^{A dt}.
    gamma0, gamma1 : (n, 2m) arrays
        x[k+1] = Φ x[k] + Γ0 [p_k, ṗ_k] + Γ1 [p_{k+1}, ṗ_{k+1}].
    """
    n = a.shape[0]
    big = np.zeros((5 * n, 5 * n))
    big[:n, :n] = a * dt
    for j in range(4):
        big[j * n:(j + 1) * n, (j + 1) * n:(j + 2) * n] = np.eye(n)
    e = expm(big)
    phi = e[:n, :n]
    # J_m = ∫_0^dt e^{A(dt−s)} (s/dt)^m ds = dt · m! · E[0, m+1]
    jm = [dt * math.factorial(m) * e[:n, (m + 1) * n:(m + 2) * n] for m in range(4)]

    def term(coef: FloatArray, scale: float) -> FloatArray:
        # position part through B_p, rate part (dp/ds = (1/dt) dp/dτ) through B_v
        dcoef = _derivative(coef)
        pos = sum(coef[m] * jm[m] for m in range(4)) @ b_pos
        rate = sum(dcoef[m] * jm[m] for m in range(4)) @ b_rate / dt
        return np.asarray(scale * (pos + rate))

    gamma0 = np.hstack([term(_H00, 1.0), term(_H10, dt)])
    gamma1 = np.hstack([term(_H01, 1.0), term(_H11, dt)])
    return phi, gamma0, gamma1


def cross_matrix(v: ArrayLike) -> FloatArray:
    """S(v) (3, 3) with S(v) x = v × x; for row vectors, a × v = a @ S(v)."""
    x, y, z = np.asarray(v, dtype=float).reshape(3)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def shift_twist(twist: ArrayLike, offset_m: ArrayLike) -> FloatArray:
    """Move small-motion twists to another point of the same rigid body.

    Parameters
    ----------
    twist : (..., 6) array
        [x (m), θ (rad)] about point a (or their rates / accelerations, the map is linear).
    offset_m : (3,) array
        b − a (m), in the body's axes.

    Returns
    -------
    (..., 6) array
        The same motion about b: [x + θ × (b − a), θ].
    """
    tw = np.asarray(twist, dtype=float)
    out = tw.copy()
    out[..., :3] += tw[..., 3:] @ cross_matrix(offset_m)  # θ × d, row-wise
    return out


def base_twist_about_reference(base_twist_b: ArrayLike, height_m: float,
                               reference_point_m: ArrayLike = (0.0, 0.0, 0.0)) -> FloatArray:
    """Base twist about the base platform centre B → about the model's reference point.

    The model's reference point r is given in frame P; at rest it lies at B + [0, 0, h] + r, so
    p = [x_B + θ_B × (h e_z + r), θ_B] (docs/contracts.md).

    Parameters
    ----------
    base_twist_b : (..., 6) array
        Base motion about B (m, rad) — or its rate or acceleration.
    height_m : float
        Platform separation h (m).
    reference_point_m : (3,) array
        Model reference point in frame P (m); ``SystemMatrices.reference_point``.
    """
    offset = np.array([0.0, 0.0, height_m]) + np.asarray(reference_point_m, dtype=float)
    return shift_twist(base_twist_b, offset)


@dataclass(frozen=True)
class PlantResponse:
    """Payload motion over one block of plant steps.

    Attributes
    ----------
    time_s : (n,) array
        Grid instants k·dt of the samples (s, bench time).
    twist : (n, 6) array
        Payload twist q about the model's reference point (m, rad), DOF order Tx … Rz.
    rate : (n, 6) array
        q̇ (m/s, rad/s).
    accel : (n, 6) array
        q̈ (m/s², rad/s²).
    jerk : (n, 6) array or None
        d q̈ / dt (m/s³, rad/s³), when the base acceleration was given.
    """

    time_s: FloatArray
    twist: FloatArray
    rate: FloatArray
    accel: FloatArray
    jerk: FloatArray | None

    def about_point(self, offset_m: ArrayLike) -> PlantResponse:
        """The same response about another payload point (``offset_m`` = new − reference, frame P)."""
        if not np.any(np.asarray(offset_m, dtype=float)):
            return self
        s = cross_matrix(offset_m)

        def move(x: FloatArray) -> FloatArray:
            out = x.copy()
            out[:, :3] += x[:, 3:] @ s
            return out

        return PlantResponse(time_s=self.time_s, twist=move(self.twist), rate=move(self.rate),
                             accel=move(self.accel), jerk=None if self.jerk is None else move(self.jerk))


class IsolatorPlant:
    """Payload of a base-excited isolator, advanced exactly on a fixed time grid.

    Parameters
    ----------
    matrices : SystemMatrices
        The model in its present condition (broken / degraded legs, misalignment already applied to
        the Isolator it was built from), any formulation.
    dt : float
        Grid step (s).
    height_m : float, optional
        Platform separation h (m), used by :meth:`base_input` to move a twist about B to the model's
        reference point.  Needed only for that helper.
    check_constrained : bool
        Refuse a model with an unconstrained DOF (raises ``ident.errors.GeometricallyUnstable``).
    hold : {"hermite", "foh"}
        Interpolation of the base input between grid instants (module docstring).

    Notes
    -----
    The plant starts at rest at t = 0 with zero input.  Each :meth:`advance` call gives the base
    input at the next n grid instants and returns the payload response at those instants.
    """

    def __init__(self, matrices: SystemMatrices, dt: float, height_m: float | None = None,
                 check_constrained: bool = True, hold: Hold = "hermite") -> None:
        if not dt > 0:
            raise ValueError(f"dt must be positive, got {dt!r}")
        if hold not in ("hermite", "foh"):
            raise ValueError(f"hold must be 'hermite' or 'foh', got {hold!r}")
        self.hold: Hold = hold
        if check_constrained:
            matrices.require_constrained()
        self.matrices = matrices
        self.dt = float(dt)
        self.height_m = height_m
        self._base_shift: FloatArray | None = None
        m = matrices.mass
        self._minv_k = np.linalg.solve(m, matrices.stiffness)
        self._minv_c = np.linalg.solve(m, matrices.damping)
        z6 = np.zeros((6, 6))
        a = np.block([[z6, np.eye(6)], [-self._minv_k, -self._minv_c]])
        b = np.block([[z6, z6], [self._minv_k, self._minv_c]])
        if hold == "foh":
            ad, bd, _, dd, _ = cont2discrete((a, b, np.eye(12), np.zeros((12, 12))), self.dt, method="foh")
            # x[k+1] = Φ x[k] + Γ0 u[k] + Γ1 u[k+1]   (scipy's foh state is x − Γ1 u: Γ1 = dd, Γ0 = bd − Φ dd)
            self._phi = np.asarray(ad)
            self._gamma1 = np.asarray(dd)
            self._gamma0 = np.asarray(bd) - self._phi @ self._gamma1
        else:
            self._phi, self._gamma0, self._gamma1 = hermite_hold_matrices(a, b[:, :6], b[:, 6:], self.dt)
        lam, vec = np.linalg.eig(a)
        self._modal = bool(np.linalg.cond(vec) < MODAL_CONDITION_LIMIT)
        if self._modal:
            # LAPACK returns exact conjugate pairs and exactly real eigenvalues for a real matrix: keep
            # one mode of each pair (its real part counted twice) and every real mode.
            keep = np.flatnonzero(lam.imag >= 0)
            weight = np.where(lam[keep].imag > 0, 2.0, 1.0)
            if not np.isclose(weight.sum(), 12.0):
                self._modal = False
        if self._modal:
            w = np.linalg.inv(vec)[keep]
            self._lam_d = np.exp(lam[keep] * self.dt)
            g0, g1 = w @ self._gamma0, w @ self._gamma1
            self._g0_re, self._g0_im = np.ascontiguousarray(g0.real.T), np.ascontiguousarray(g0.imag.T)
            self._g1_re, self._g1_im = np.ascontiguousarray(g1.real.T), np.ascontiguousarray(g1.imag.T)
            v = vec[:, keep] * weight[None, :]
            self._v_re, self._v_im = np.ascontiguousarray(v.real.T), np.ascontiguousarray(v.imag.T)
            self._w = w
            self._g0c, self._g1c = np.ascontiguousarray(g0.T), np.ascontiguousarray(g1.T)
            # powers λd^p, p = 0 … TOEPLITZ_CHUNK, and the lower-triangular Toeplitz T[i, k, j] = λd_i^(k−j)
            c = TOEPLITZ_CHUNK
            pw = self._lam_d[None, :] ** np.arange(c + 1)[:, None]
            self._powers = pw
            kk, jj = np.meshgrid(np.arange(c), np.arange(c), indexing="ij")
            lag = kk - jj
            self._toeplitz = np.ascontiguousarray(
                np.where(lag[None] >= 0, pw[np.clip(lag, 0, None)].transpose(2, 0, 1), 0.0))
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self, state: ArrayLike | None = None, base_input: ArrayLike | None = None) -> None:
        """Return to t = 0 with the given state x = [q, q̇] (12,) and input u = [p, ṗ] (12,) (default rest)."""
        self._x = np.zeros(12) if state is None else np.array(state, dtype=float).reshape(12)
        self._u = np.zeros(12) if base_input is None else np.array(base_input, dtype=float).reshape(12)
        self._step = 0
        if self._modal:
            self._z = self._w @ self._x

    @property
    def time_s(self) -> float:
        """Time of the present state (s)."""
        return self._step * self.dt

    @property
    def steps(self) -> int:
        """Grid steps taken since the start."""
        return self._step

    @property
    def state(self) -> FloatArray:
        """Present state x = [q, q̇] (12,) (m, rad, m/s, rad/s)."""
        return self._x.copy()

    @property
    def uses_modal_recursion(self) -> bool:
        """Whether the fast modal path is in use (False: direct state recursion)."""
        return self._modal

    # ------------------------------------------------------------------ helpers
    def base_input(self, base_twist_b: ArrayLike) -> FloatArray:
        """Base twist (or rate / acceleration) about B (..., 6) → about the model's reference point."""
        if self.height_m is None:
            raise ValueError("IsolatorPlant.base_input needs height_m")
        if self._base_shift is None:
            self._base_shift = cross_matrix(np.array([0.0, 0.0, self.height_m]) + self.matrices.reference_point)
        tw = np.asarray(base_twist_b, dtype=float)
        out = tw.copy()
        out[..., :3] += tw[..., 3:] @ self._base_shift
        return out

    def payload_about_centre(self, response: PlantResponse) -> PlantResponse:
        """Response about the payload platform centre (frame P origin) instead of the reference point."""
        return response.about_point(-np.asarray(self.matrices.reference_point, dtype=float))

    # ------------------------------------------------------------------ stepping
    def advance(self, p: ArrayLike, p_dot: ArrayLike, p_ddot: ArrayLike | None = None) -> PlantResponse:
        """Advance over the next n grid instants.

        Parameters
        ----------
        p, p_dot : (n, 6) arrays
            Base twist and its rate about the model's reference point at t_{k+1} … t_{k+n}
            (m, rad; m/s, rad/s).
        p_ddot : (n, 6) array, optional
            Base acceleration at the same instants; when given the payload jerk is returned too.

        Returns
        -------
        PlantResponse
            Payload twist, rate, acceleration (and jerk) at those n instants.
        """
        pp = np.atleast_2d(np.asarray(p, dtype=float))
        pv = np.atleast_2d(np.asarray(p_dot, dtype=float))
        if pp.shape != pv.shape or pp.shape[-1] != 6:
            raise ValueError(f"p and p_dot must both be (n, 6), got {pp.shape} and {pv.shape}")
        n = pp.shape[0]
        pa = None if p_ddot is None else np.atleast_2d(np.asarray(p_ddot, dtype=float))
        if pa is not None and pa.shape != pp.shape:
            raise ValueError(f"p_ddot must be (n, 6) like p, got {pa.shape}")
        q = np.empty((n, 6))
        qd = np.empty((n, 6))
        acc = np.empty((n, 6))
        jerk = None if pa is None else np.empty((n, 6))
        kt, ct = self._minv_k.T, self._minv_c.T
        # Sub-blocks that stay in cache: the cost is memory traffic, not arithmetic.
        for lo in range(0, n, SUB_BLOCK):
            hi = min(n, lo + SUB_BLOCK)
            u = np.concatenate([pp[lo:hi], pv[lo:hi]], axis=1)
            x = self._advance_modal(u) if self._modal else self._advance_direct(u)
            self._u = u[-1].copy()
            q[lo:hi], qd[lo:hi] = x[:, :6], x[:, 6:]
            acc[lo:hi] = (pp[lo:hi] - x[:, :6]) @ kt + (pv[lo:hi] - x[:, 6:]) @ ct
            if jerk is not None and pa is not None:
                jerk[lo:hi] = (pv[lo:hi] - x[:, 6:]) @ kt + (pa[lo:hi] - acc[lo:hi]) @ ct
        self._step += n
        t = (self._step - n + 1 + np.arange(n)) * self.dt
        return PlantResponse(time_s=t, twist=q, rate=qd, accel=acc, jerk=jerk)

    def _advance_modal(self, u: FloatArray) -> FloatArray:
        n = u.shape[0]
        u_prev = np.concatenate([self._u[None, :], u[:-1]])
        if n <= SHORT_BLOCK:
            # per chunk: y_k = z_{k+1} = λ^{k+1} z_0 + Σ_{j ≤ k} λ^{k−j} d_j, all modes at once
            drive_t = (u_prev @ self._g0c + u @ self._g1c).T  # (modes, n) complex
            c = TOEPLITZ_CHUNK
            z = np.empty((n, drive_t.shape[0]), dtype=complex)
            z0 = self._z
            for lo in range(0, n, c):
                m = min(c, n - lo)
                tp = self._toeplitz if m == c else self._toeplitz[:, :m, :m]
                conv = np.matmul(tp, drive_t[:, lo:lo + m, None])[:, :, 0].T
                z[lo:lo + m] = self._powers[1:m + 1] * z0[None, :] + conv
                z0 = z[lo + m - 1]
            self._z = z[-1].copy()
            x = z.real @ self._v_re - z.imag @ self._v_im
            self._x = x[-1].copy()
            return x
        # z[k+1] = λd z[k] + drive[k], one complex first-order recursion per kept mode
        drive_re = u_prev @ self._g0_re + u @ self._g1_re
        drive_im = u_prev @ self._g0_im + u @ self._g1_im
        n_modes = self._lam_d.size
        z_re = np.empty((u.shape[0], n_modes))
        z_im = np.empty((u.shape[0], n_modes))
        for i in range(n_modes):
            lam = self._lam_d[i]
            zi, _ = lfilter([1.0], [1.0, -lam], drive_re[:, i] + 1j * drive_im[:, i], zi=[lam * self._z[i]])
            z_re[:, i], z_im[:, i] = zi.real, zi.imag
        self._z = z_re[-1] + 1j * z_im[-1]
        x = z_re @ self._v_re - z_im @ self._v_im
        self._x = x[-1].copy()
        return x

    def _advance_direct(self, u: FloatArray) -> FloatArray:
        u_prev = np.concatenate([self._u[None, :], u[:-1]])
        drive = u_prev @ self._gamma0.T + u @ self._gamma1.T
        x = np.empty_like(drive)
        xk = self._x
        phi = self._phi
        for k in range(drive.shape[0]):
            xk = phi @ xk + drive[k]
            x[k] = xk
        self._x = xk.copy()
        return x
