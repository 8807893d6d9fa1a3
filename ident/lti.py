"""Exact time stepping of linear time-invariant systems ẋ = A x + B u."""

from __future__ import annotations

import numpy as np
from scipy.signal import cont2discrete, lfilter

from ident.linalg import FloatArray


def simulate_lti(a: FloatArray, b: FloatArray, u: FloatArray, dt: float,
                 x0: FloatArray | None = None) -> FloatArray:
    """States of ẋ = A x + B u at the input samples, with a first-order hold on u.

    The first-order-hold discretisation is exact for inputs that are linear between samples.  The
    discrete state matrix is diagonalised so each mode is one first-order recursion run by
    ``scipy.signal.lfilter``, which keeps long simulations fast.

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
    n_states = a.shape[0]
    ad, bd, c_out, d_out, _ = cont2discrete((a, b, np.eye(n_states), np.zeros((n_states, b.shape[1]))),
                                            dt, method="foh")
    lam, vec = np.linalg.eig(ad)
    drive = np.linalg.solve(vec, bd @ u.T)  # (modes, time)
    z0 = np.zeros(n_states, dtype=complex)
    if x0 is not None:
        # x0 = C z0 + D u0 with C = I for the foh augmentation used by cont2discrete.
        z0 = np.linalg.solve(vec, np.linalg.solve(c_out, np.asarray(x0, float) - d_out @ u[0]))
    modal = np.empty_like(drive)
    for k in range(n_states):
        # y[i+1] = λ y[i] + drive[i]  ⇔  lfilter([0, 1], [1, −λ]) with initial condition y[0] = z0
        zi = np.array([lam[k] * z0[k]])
        out, _ = lfilter([0.0, 1.0], [1.0, -lam[k]], drive[k], zi=zi)
        modal[k] = out
        modal[k, 0] = z0[k]
    return np.real(c_out @ vec @ modal).T + u @ d_out.T
