"""Time stepping of x[k+1] = Φ x[k] + Γ0 u[k] + Γ1 u[k+1] (a :class:`~ident.dynamics.discretise.DiscreteModel`).

The recursion runs in modal coordinates z = V⁻¹ x of Φ = V Λ V⁻¹, one complex first-order recursion
per mode.  LAPACK returns exact conjugate pairs and exactly real eigenvalues for a real matrix, so only
one mode of each pair is run (its real part counted twice).  A long block runs each mode through
``scipy.signal.lfilter``; a block of up to :data:`SHORT_BLOCK` steps is advanced in chunks of
:data:`TOEPLITZ_CHUNK` steps by a cached per-mode Toeplitz product instead (``lfilter``'s per-call
overhead dominates short blocks): a 200-step block of a 12-state model costs ~0.1 ms.  When the
eigenvector basis is ill-conditioned (a defective Φ) the direct state recursion is used instead.

The stepper keeps its state between calls; the result does not depend on how the input is cut into
blocks.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy.signal import lfilter

from ident.dynamics.discretise import DiscreteModel, foh_discretise
from ident.linalg import FloatArray

#: Eigenvector bases worse conditioned than this use the direct state recursion instead.
MODAL_CONDITION_LIMIT = 1e8
#: Steps processed together inside :meth:`LtiStepper.advance` (keeps the working set in cache).
SUB_BLOCK = 4096
#: Blocks up to SHORT_BLOCK steps are advanced in chunks of TOEPLITZ_CHUNK steps by Toeplitz products.
TOEPLITZ_CHUNK = 32
SHORT_BLOCK = 256


class LtiStepper:
    """Advance x[k+1] = Φ x[k] + Γ0 u[k] + Γ1 u[k+1] block by block, exactly.

    Parameters
    ----------
    model : DiscreteModel
        Φ (nx, nx), Γ0 = ``model.b0`` and Γ1 = ``model.b1`` (nx, nu).
    modal : bool
        Use the modal recursion when Φ's eigenvector basis is well conditioned (default); False forces
        the direct state recursion (a reference for tests and benchmarks).

    Notes
    -----
    Starts at x = 0 with last input u = 0 (:meth:`reset` sets others).
    """

    def __init__(self, model: DiscreteModel, modal: bool = True) -> None:
        self.model = model
        phi = np.asarray(model.phi, dtype=float)
        self._phi = phi
        self._b0 = np.asarray(model.b0, dtype=float)
        self._b1 = np.asarray(model.b1, dtype=float)
        self.n_states = phi.shape[0]
        self.n_inputs = self._b0.shape[1]
        self._modal = False
        if modal:
            lam, vec = np.linalg.eig(phi)
            keep = np.flatnonzero(lam.imag >= 0)
            weight = np.where(lam[keep].imag > 0, 2.0, 1.0)
            self._modal = bool(np.linalg.cond(vec) < MODAL_CONDITION_LIMIT
                               and np.isclose(weight.sum(), float(self.n_states)))
        if self._modal:
            w = np.linalg.inv(vec)[keep]
            self._lam = lam[keep]
            self._w = w
            self._wt = np.ascontiguousarray(w.T)
            g0, g1 = w @ self._b0, w @ self._b1
            self._g0_re, self._g0_im = np.ascontiguousarray(g0.real.T), np.ascontiguousarray(g0.imag.T)
            self._g1_re, self._g1_im = np.ascontiguousarray(g1.real.T), np.ascontiguousarray(g1.imag.T)
            self._g0c, self._g1c = np.ascontiguousarray(g0.T), np.ascontiguousarray(g1.T)
            v = vec[:, keep] * weight[None, :]
            self._v_re, self._v_im = np.ascontiguousarray(v.real.T), np.ascontiguousarray(v.imag.T)
            # powers λ^p, p = 0 … TOEPLITZ_CHUNK, and the lower-triangular Toeplitz T[i, k, j] = λ_i^(k−j)
            c = TOEPLITZ_CHUNK
            pw = self._lam[None, :] ** np.arange(c + 1)[:, None]
            self._powers = pw
            kk, jj = np.meshgrid(np.arange(c), np.arange(c), indexing="ij")
            lag = kk - jj
            self._toeplitz = np.ascontiguousarray(
                np.where(lag[None] >= 0, pw[np.clip(lag, 0, None)].transpose(2, 0, 1), 0.0))
        self.reset()

    @property
    def uses_modal_recursion(self) -> bool:
        """Whether the modal path is in use (False: direct state recursion)."""
        return self._modal

    @property
    def state(self) -> FloatArray:
        """Present state x (nx,)."""
        return self._x.copy()

    @property
    def last_input(self) -> FloatArray:
        """Input u of the present instant (nu,)."""
        return self._u.copy()

    def reset(self, state: ArrayLike | None = None, last_input: ArrayLike | None = None) -> None:
        """Set the present state x (nx,) and input u (nu,) (default zero)."""
        self._x = np.zeros(self.n_states) if state is None else np.array(state, dtype=float).reshape(self.n_states)
        self._u = (np.zeros(self.n_inputs) if last_input is None
                   else np.array(last_input, dtype=float).reshape(self.n_inputs))
        if self._modal:
            self._z = self._w @ self._x

    def advance(self, u: ArrayLike) -> FloatArray:
        """States at the next n instants for the inputs u (n, nu) at those instants; returns (n, nx)."""
        uu = np.atleast_2d(np.asarray(u, dtype=float))
        if uu.shape[1] != self.n_inputs:
            raise ValueError(f"input must be (n, {self.n_inputs}), got {uu.shape}")
        n = uu.shape[0]
        out = np.empty((n, self.n_states))
        for lo in range(0, n, SUB_BLOCK):
            hi = min(n, lo + SUB_BLOCK)
            blk = uu[lo:hi]
            u_prev = np.concatenate([self._u[None, :], blk[:-1]])
            if self._modal:
                out[lo:hi] = self._advance_modal(u_prev, blk)
            else:
                out[lo:hi] = self._run_direct(u_prev @ self._b0.T + blk @ self._b1.T)
            self._u = blk[-1].copy()
        return out

    def propagate(self, drive: ArrayLike) -> FloatArray:
        """States after x[k+1] = Φ x[k] + drive[k] for drive (n, nx); returns x at the n new instants.

        The stored input is not used nor changed.
        """
        d = np.atleast_2d(np.asarray(drive, dtype=float))
        if d.shape[1] != self.n_states:
            raise ValueError(f"drive must be (n, {self.n_states}), got {d.shape}")
        if not self._modal:
            return self._run_direct(d)
        return self._run_modal(d @ self._wt)

    # ------------------------------------------------------------------ paths
    def _advance_modal(self, u_prev: FloatArray, u: FloatArray) -> FloatArray:
        if u.shape[0] <= SHORT_BLOCK:
            return self._run_modal(u_prev @ self._g0c + u @ self._g1c)
        # real matrix products on real data, then one complex drive per mode
        drive = (u_prev @ self._g0_re + u @ self._g1_re) + 1j * (u_prev @ self._g0_im + u @ self._g1_im)
        return self._run_modal(drive)

    def _run_modal(self, drive: np.ndarray) -> FloatArray:
        """z[k+1] = λ z[k] + drive[k] for the modal drive (n, modes); returns the states x (n, nx)."""
        n = drive.shape[0]
        if n <= SHORT_BLOCK:
            # per chunk: z_{k+1} = λ^{k+1} z_0 + Σ_{j ≤ k} λ^{k−j} d_j, all modes at once
            drive_t = drive.T
            c = TOEPLITZ_CHUNK
            z = np.empty((n, drive_t.shape[0]), dtype=complex)
            z0 = self._z
            for lo in range(0, n, c):
                m = min(c, n - lo)
                tp = self._toeplitz if m == c else self._toeplitz[:, :m, :m]
                conv = np.matmul(tp, drive_t[:, lo:lo + m, None])[:, :, 0].T
                z[lo:lo + m] = self._powers[1:m + 1] * z0[None, :] + conv
                z0 = z[lo + m - 1]
            z_re: FloatArray = z.real
            z_im: FloatArray = z.imag
        else:
            z_re = np.empty(drive.shape)
            z_im = np.empty(drive.shape)
            for i, lam in enumerate(self._lam):
                zi, _ = lfilter([1.0], [1.0, -lam], drive[:, i], zi=[lam * self._z[i]])
                z_re[:, i], z_im[:, i] = zi.real, zi.imag
        self._z = z_re[-1] + 1j * z_im[-1]
        x = np.asarray(z_re @ self._v_re - z_im @ self._v_im)
        self._x = x[-1].copy()
        return x

    def _run_direct(self, drive: FloatArray) -> FloatArray:
        x = np.empty_like(drive)
        xk = self._x
        phi = self._phi
        for k in range(drive.shape[0]):
            xk = phi @ xk + drive[k]
            x[k] = xk
        self._x = xk.copy()
        return x


def run_recursion(transition: FloatArray, drive: FloatArray, x0: FloatArray | None = None
                  ) -> tuple[FloatArray, FloatArray]:
    """Run x[k+1] = transition x[k] + drive[:, k] for a whole record.

    Parameters
    ----------
    transition : (n, n) real array
    drive : (n, N) real array
        Drive of each step (state axis first).
    x0 : (n,) array, optional
        State at k = 0 (zero by default).

    Returns
    -------
    states : (n, N) array
        x[0] … x[N−1].
    x_next : (n,) array
        x[N], to continue a later block.
    """
    phi = np.asarray(transition, dtype=float)
    n = phi.shape[0]
    none = np.zeros((n, 0))
    stepper = LtiStepper(DiscreteModel(phi=phi, b0=none, b1=none, dt=float("nan")))
    start = np.zeros(n) if x0 is None else np.asarray(x0, dtype=float)
    stepper.reset(start)
    after = stepper.propagate(np.asarray(drive, dtype=float).T)  # x[1] … x[N]
    states = np.vstack([start[None, :], after[:-1]]).T
    return states, after[-1].copy()


def simulate_lti(a: FloatArray, b: FloatArray, u: FloatArray, dt: float,
                 x0: FloatArray | None = None) -> FloatArray:
    """States of ẋ = A x + B u at the input samples, with a first-order hold on u.

    Parameters
    ----------
    a : (n_states, n_states) array
    b : (n_states, n_inputs) array
    u : (n_samples, n_inputs) array
        Inputs at t_k = k·dt.
    dt : float
        Sample interval (s).
    x0 : (n_states,) array, optional
        State at t_0 (default zero).

    Returns
    -------
    (n_samples, n_states) array
    """
    uu = np.atleast_2d(np.asarray(u, dtype=float))
    stepper = LtiStepper(foh_discretise(a, b, dt))
    stepper.reset(x0, uu[0])
    first = stepper.state[None, :]
    return np.vstack([first, stepper.advance(uu[1:])]) if uu.shape[0] > 1 else first
