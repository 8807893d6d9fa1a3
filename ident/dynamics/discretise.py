"""Exact discretisation of ẋ = A x + B u for inputs interpolated between samples.

Both holds give the same discrete form, with u[k] the input sample at t_k = k·dt:

    x[k+1] = Φ x[k] + Γ0 u[k] + Γ1 u[k+1],   Φ = e^{A dt}.

First-order hold (:func:`foh_discretise`)
    u linear between samples (scipy's ``cont2discrete(..., method="foh")``); exact for such input, and
    a sampled sine is seen through sinc²(ω dt / 2).
Cubic Hermite hold (:func:`hermite_discretise`)
    The input is a position p and its rate ṗ (u = [p, ṗ]); p is the cubic Hermite interpolant of the
    samples of p and ṗ and the rate input its exact derivative.  A sampled sine then passes with an
    O((ω dt)⁴) error.  Γ0, Γ1 come from the integrals ∫ e^{A(dt−s)} (s/dt)^m ds, m = 0…3, taken from one
    block matrix exponential (Van Loan).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm
from scipy.signal import cont2discrete

from ident.linalg import FloatArray

# Cubic Hermite basis on τ ∈ [0, 1] as coefficients of τ⁰…τ³: p(τ) = h00 p0 + dt h10 v0 + h01 p1 + dt h11 v1.
_H00 = np.array([1.0, 0.0, -3.0, 2.0])
_H10 = np.array([0.0, 1.0, -2.0, 1.0])
_H01 = np.array([0.0, 0.0, 3.0, -2.0])
_H11 = np.array([0.0, 0.0, -1.0, 1.0])


@dataclass(frozen=True)
class DiscreteModel:
    """x[k+1] = phi x[k] + b0 u[k] + b1 u[k+1], exact for the hold it was built for.

    Attributes
    ----------
    phi : (nx, nx) array
        Transition matrix e^{A dt}.
    b0, b1 : (nx, nu) arrays
        Input matrices of the samples at the start and at the end of the step.
    dt : float
        Sample interval (s).
    """

    phi: FloatArray
    b0: FloatArray
    b1: FloatArray
    dt: float


def foh_discretise(a: FloatArray, b: FloatArray, dt: float) -> DiscreteModel:
    """First-order-hold discretisation of ẋ = a x + b u with step ``dt`` (s).

    Parameters
    ----------
    a : (nx, nx) array
    b : (nx, nu) array
    dt : float

    Returns
    -------
    DiscreteModel
        scipy's foh form has the state ξ = x − Γ1 u: Γ1 is its feed-through, Γ0 = B_d − Φ Γ1.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    nx, nu = b.shape
    ad, bd, _, dd, _ = cont2discrete((a, b, np.eye(nx), np.zeros((nx, nu))), float(dt), method="foh")
    phi = np.asarray(ad)
    b1 = np.asarray(dd)
    return DiscreteModel(phi=phi, b0=np.asarray(bd) - phi @ b1, b1=b1, dt=float(dt))


def _derivative(coef: FloatArray) -> FloatArray:
    """d/dτ of a polynomial given by coefficients of τ⁰…τ³ (result padded to 4 terms)."""
    return np.append(coef[1:] * np.arange(1, coef.size), 0.0)


def hermite_discretise(a: FloatArray, b_pos: FloatArray, b_rate: FloatArray, dt: float) -> DiscreteModel:
    """Exact discretisation of ẋ = A x + B_p p + B_v ṗ with p a cubic Hermite interpolant.

    Parameters
    ----------
    a : (nx, nx) array
    b_pos, b_rate : (nx, m) arrays
        Input matrices of p and ṗ.
    dt : float
        Step (s).

    Returns
    -------
    DiscreteModel
        With u = [p, ṗ] (2m,): x[k+1] = Φ x[k] + b0 [p_k, ṗ_k] + b1 [p_{k+1}, ṗ_{k+1}].
    """
    a = np.asarray(a, dtype=float)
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

    b0 = np.hstack([term(_H00, 1.0), term(_H10, dt)])
    b1 = np.hstack([term(_H01, 1.0), term(_H11, dt)])
    return DiscreteModel(phi=phi, b0=b0, b1=b1, dt=float(dt))
