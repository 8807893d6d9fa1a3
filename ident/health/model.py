"""The base-to-payload model in relative coordinates, discretised exactly for piecewise-linear input.

With z = q − p (payload twist relative to the base twist, both about the model's reference point),
M q̈ + C (q̇ − ṗ) + K (q − p) = 0 becomes

    M z̈ + C ż + K z = −M p̈,

a linear system with state x = [z, ż] (12) driven by the base acceleration twist u = p̈ (6), whose
payload acceleration is q̈ = −M⁻¹ (K z + C ż).  Between samples the input is taken as linear in time
(first-order hold), for which the discretisation below is exact:

    x[k+1] = Φ x[k] + B0 u[k] + B1 u[k+1].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm
from scipy.signal import lfilter

from ident.linalg import FloatArray
from ident.model.formulation import SystemMatrices


@dataclass(frozen=True)
class RelativeModel:
    """Continuous relative-coordinate model of one isolator condition.

    Attributes
    ----------
    a : (12, 12) array
        State matrix of x = [z, ż].
    b : (12, 6) array
        Input matrix of u = p̈ (m/s², rad/s²).
    accel_output : (6, 12) array
        q̈ = accel_output @ x (absolute payload acceleration twist).
    """

    a: FloatArray
    b: FloatArray
    accel_output: FloatArray


def relative_model(sm: SystemMatrices) -> RelativeModel:
    """The relative-coordinate model of ``sm`` (any formulation)."""
    minv_k = np.linalg.solve(sm.mass, sm.stiffness)
    minv_c = np.linalg.solve(sm.mass, sm.damping)
    a = np.block([[np.zeros((6, 6)), np.eye(6)], [-minv_k, -minv_c]])
    b = np.vstack([np.zeros((6, 6)), -np.eye(6)])
    return RelativeModel(a=a, b=b, accel_output=np.hstack([-minv_k, -minv_c]))


@dataclass(frozen=True)
class DiscreteModel:
    """x[k+1] = phi x[k] + b0 u[k] + b1 u[k+1], exact for input linear between samples.

    Attributes
    ----------
    phi : (nx, nx) array
    b0, b1 : (nx, nu) arrays
    dt : float
        Sample interval (s).
    """

    phi: FloatArray
    b0: FloatArray
    b1: FloatArray
    dt: float


def foh_discretise(a: FloatArray, b: FloatArray, dt: float) -> DiscreteModel:
    """First-order-hold discretisation of ẋ = a x + b u with step ``dt`` (s).

    One matrix exponential of [[a, b, 0], [0, 0, I], [0, 0, 0]]·dt gives Φ, Γ1 = ∫₀ᵀ e^{as} ds b and
    Γ2 = ∫₀ᵀ e^{as} (T − s) ds b; then b0 = Γ1 − Γ2/T and b1 = Γ2/T.
    """
    nx, nu = b.shape
    big = np.zeros((nx + 2 * nu, nx + 2 * nu))
    big[:nx, :nx] = a
    big[:nx, nx:nx + nu] = b
    big[nx:nx + nu, nx + nu:] = np.eye(nu)
    e = expm(big * dt)
    phi = e[:nx, :nx]
    g1 = e[:nx, nx:nx + nu]
    g2 = e[:nx, nx + nu:]
    return DiscreteModel(phi=phi, b0=g1 - g2 / dt, b1=g2 / dt, dt=dt)


def modal_recursion(transition: FloatArray, drive: np.ndarray, x0: FloatArray | None = None,
                    ) -> tuple[np.ndarray, FloatArray]:
    """Run x[k+1] = transition x[k] + drive[:, k] for all k, fast (one first-order filter per mode).

    Parameters
    ----------
    transition : (n, n) real array
        Diagonalisable transition matrix.
    drive : (n, N) real array
        Drive of each step.
    x0 : (n,) array, optional
        State at k = 0 (zero by default).

    Returns
    -------
    states : (n, N) array
        x[0] … x[N−1].
    x_next : (n,) array
        x[N], to continue a later block.
    """
    n, count = drive.shape
    lam, vec = np.linalg.eig(transition)
    vinv = np.linalg.inv(vec)
    # keep one of each conjugate pair (its real part, doubled, carries both); real eigenvalues once
    keep = np.flatnonzero(lam.imag >= -1e-12 * np.abs(lam))
    pair = lam[keep].imag > 1e-12 * np.abs(lam[keep])
    vk = vinv[keep]
    # modal drive with real matrix products (faster than complex ones on real data)
    drive = np.ascontiguousarray(drive)
    eta_drive = vk.real @ drive + 1j * (vk.imag @ drive)
    eta0 = vk @ (np.zeros(n) if x0 is None else np.asarray(x0, float))
    etas = np.empty((keep.size, count + 1), dtype=complex)
    for row in range(keep.size):
        # eta[k+1] = λ eta[k] + d[k], eta[0] = eta0  →  eta[0 … N]
        etas[row, 0] = eta0[row]
        etas[row, 1:] = eta_drive[row]
        etas[row] = lfilter([1.0], [1.0, -lam[keep[row]]], etas[row])
    weight = np.where(pair, 2.0, 1.0)
    vw = vec[:, keep] * weight[None, :]
    full = vw.real @ np.ascontiguousarray(etas.real) - vw.imag @ np.ascontiguousarray(etas.imag)
    return full[:, :count], full[:, count]
