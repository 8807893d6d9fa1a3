"""Every model form against one reference: H(ω) from ``transmissibility_response``, and scipy's ``lsim``.

The relative-coordinate model of the health bank, its discretisation run by the modal recursion, and
the bench plant (absolute coordinates, built from M, K, C) are each compared with the transmissibility
at many frequencies, for both formulations and for an intact, a broken-leg and a degraded-leg isolator.
The plant's time response is compared with ``scipy.signal.lsim`` of the continuous system built here,
independently, from M, K, C.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import StateSpace, lsim

from bench.sim.plant import IsolatorPlant
from ident.dynamics.discretise import foh_discretise
from ident.dynamics.stepping import run_recursion
from ident.health.model import relative_model
from ident.model.formulation import SystemMatrices, system_matrices
from ident.model.isolator_file import IsolatorSpec
from ident.model.transmissibility import transmissibility_response

FREQS_HZ = np.geomspace(0.7, 150.0, 40)
CASES = ["intact", "broken-3", "degraded-5"]
FORMULATIONS = ["rigid-body", "paper"]


def _matrices(spec: IsolatorSpec, case: str, formulation: str) -> SystemMatrices:
    iso = spec.isolator
    cond = {"intact": iso, "broken-3": iso.with_broken_leg(3), "degraded-5": iso.with_degraded_leg(5, 0.5)}[case]
    return system_matrices(cond, formulation)


def _continuous_state_space(sm: SystemMatrices) -> tuple[np.ndarray, np.ndarray]:
    """ẋ = A x + B [p, ṗ] for x = [q, q̇], written from M q̈ + C (q̇ − ṗ) + K (q − p) = 0."""
    m_inv = np.linalg.inv(sm.mass)
    z, i6 = np.zeros((6, 6)), np.eye(6)
    a = np.block([[z, i6], [-m_inv @ sm.stiffness, -m_inv @ sm.damping]])
    b = np.block([[z, z], [m_inv @ sm.stiffness, m_inv @ sm.damping]])
    return a, b


@pytest.mark.parametrize("formulation", FORMULATIONS)
@pytest.mark.parametrize("case", CASES)
def test_relative_model_frequency_response_equals_transmissibility(paper_spec, case, formulation):
    sm = _matrices(paper_spec, case, formulation)
    rm = relative_model(sm)
    h_ref = transmissibility_response(sm, FREQS_HZ).matrix  # (f, out, in)
    for k, f in enumerate(FREQS_HZ):
        # u = p̈ = −ω² P and Q = Q̈ / (−ω²): the payload-per-base-displacement transfer is C (iωI − A)⁻¹ B
        h = rm.accel_output @ np.linalg.solve(2j * np.pi * f * np.eye(12) - rm.a, rm.b)
        assert np.abs(h - h_ref[k]).max() <= 1e-9 * np.abs(h_ref[k]).max(), (case, formulation, f)


@pytest.mark.parametrize("formulation", FORMULATIONS)
@pytest.mark.parametrize("case", CASES)
def test_modal_recursion_of_the_relative_model_follows_transmissibility(paper_spec, case, formulation):
    """Started on the sampled sine's steady state (H(ω) sinc²(ω dt / 2), the first-order hold's gain),
    the recursion stays on it: payload displacement equal to H(ω) · sinc² · base displacement."""
    sm = _matrices(paper_spec, case, formulation)
    rm = relative_model(sm)
    dt = 2.5e-4
    dm = foh_discretise(rm.a, rm.b, dt)
    h_ref = transmissibility_response(sm, FREQS_HZ).matrix
    n = 600
    k = np.arange(n + 1)
    for i, f in enumerate(FREQS_HZ[::3]):
        w = 2 * np.pi * f
        gain = np.sinc(f * dt) ** 2  # np.sinc(x) = sin(πx)/(πx): sinc²(ω dt / 2)
        h = h_ref[3 * i] * gain
        for dof in (0, 2, 4):
            # base displacement cos(ω t) in one DOF; the relative model is driven by p̈ = −ω² cos(ω t)
            u = np.zeros((6, n + 1))
            u[dof] = -(w**2) * np.cos(w * k * dt)
            drive = dm.b0 @ u[:, :-1] + dm.b1 @ u[:, 1:]
            # steady state of x = [z, ż], z = q − p, from the continuous transmissibility
            zc = h[:, dof] - np.eye(6)[dof] * gain
            x0 = np.real(np.concatenate([zc, 1j * w * zc]))
            states, _ = run_recursion(dm.phi, drive, x0)
            q_ddot = rm.accel_output @ states  # (6, n)
            expected = np.real(-(w**2) * h[:, dof, None] * np.exp(1j * w * k[:-1] * dt)[None, :])
            scale = np.abs(w**2 * h[:, dof]).max()
            err = np.abs(q_ddot - expected).max() / scale
            assert err < 2e-5, (case, formulation, f, dof, err)


@pytest.mark.parametrize("formulation", FORMULATIONS)
@pytest.mark.parametrize("case", CASES)
def test_plant_follows_transmissibility_at_many_frequencies(paper_spec, case, formulation):
    """The plant started on the continuous steady state of a base sine stays on q = H(ω) p (to its hold error)."""
    sm = _matrices(paper_spec, case, formulation)
    dt = 2.5e-4
    h_ref = transmissibility_response(sm, FREQS_HZ).matrix
    n = 800
    t = np.arange(n + 1) * dt
    for i, f in enumerate(FREQS_HZ):
        w = 2 * np.pi * f
        for dof in (0, 3, 5):
            e = np.exp(1j * w * t)
            p = np.zeros((n + 1, 6))
            v = np.zeros((n + 1, 6))
            p[:, dof], v[:, dof] = np.real(e), np.real(1j * w * e)
            h = h_ref[i][:, dof]
            plant = IsolatorPlant(sm, dt)
            plant.reset(np.real(np.concatenate([h, 1j * w * h])), np.concatenate([p[0], v[0]]))
            r = plant.advance(p[1:], v[1:])
            expected = np.real(h[None, :] * e[1:, None])
            # the cubic Hermite hold interpolates a sine to (ω dt)⁴ / 384 of its amplitude
            bound = (w * dt) ** 4 / 100 + 1e-9
            err = np.abs(r.twist - expected).max() / np.abs(h).max()
            assert err < bound, (case, formulation, f, dof, err)
            acc_err = np.abs(r.accel + w**2 * expected).max() / (w**2 * np.abs(h).max())
            assert acc_err < 10 * bound, (case, formulation, f, dof, acc_err)


@pytest.mark.parametrize("case", CASES)
def test_plant_time_response_equals_scipy_lsim(paper_spec, case):
    """Plant (first-order hold) = ``lsim`` (linear interpolation of the input) of the same M, K, C system,
    for a multi-DOF random input; the Hermite-hold plant agrees to its smaller hold error on a smooth one."""
    sm = _matrices(paper_spec, case, "paper")
    a, b = _continuous_state_space(sm)
    system = StateSpace(a, b, np.eye(12), np.zeros((12, 12)))
    dt = 1e-3
    n = 3000
    t = np.arange(n) * dt
    rng = np.random.default_rng(7)
    u = np.cumsum(rng.standard_normal((n, 12)), axis=0) * np.r_[np.full(6, 1e-5), np.full(6, 1e-3)]
    u[0] = 0.0
    _, y, _ = lsim(system, u, t)
    plant = IsolatorPlant(sm, dt, hold="foh")
    r = plant.advance(u[1:, :6], u[1:, 6:])
    got = np.hstack([r.twist, r.rate])
    assert np.abs(got - y[1:]).max() <= 1e-9 * np.abs(y).max()
    # smooth input with consistent p, ṗ: sum of sines in every DOF
    f = rng.uniform(1.0, 40.0, (6, 3))
    ph = rng.uniform(0, 2 * np.pi, (6, 3))
    arg = 2 * np.pi * f[None] * t[:, None, None] + ph[None]
    p = (1e-4 * np.sin(arg)).sum(axis=2)
    v = (1e-4 * 2 * np.pi * f[None] * np.cos(arg)).sum(axis=2)
    uu = np.hstack([p, v])
    _, y2, _ = lsim(system, uu, t, X0=np.zeros(12))
    herm = IsolatorPlant(sm, dt)
    herm.reset(None, uu[0])
    r2 = herm.advance(p[1:], v[1:])
    # lsim's linear interpolation errs by O((ω dt)²), the Hermite hold by O((ω dt)⁴): against lsim on a
    # grid 8 times finer (itself checked against the plant with the same hold there)
    fine = IsolatorPlant(sm, dt / 8, hold="foh")
    fine.reset(None, uu[0])
    tf = np.arange(1, 8 * (n - 1) + 1) * dt / 8
    pf = (1e-4 * np.sin(2 * np.pi * f[None] * tf[:, None, None] + ph[None])).sum(axis=2)
    vf = (1e-4 * 2 * np.pi * f[None] * np.cos(2 * np.pi * f[None] * tf[:, None, None] + ph[None])).sum(axis=2)
    _, yf, _ = lsim(system, np.vstack([uu[:1], np.hstack([pf, vf])]), np.r_[0.0, tf])
    ref = yf[8::8, :6]
    scale = np.abs(ref).max()
    assert np.abs(fine.advance(pf, vf).twist[7::8] - ref).max() <= 1e-9 * scale
    # the fine reference still carries lsim's O((ω dt / 8)²) hold error, 64 times below the coarse run's
    herm_err = np.abs(r2.twist - ref).max()
    assert herm_err <= 1e-4 * scale
    assert np.abs(y2[1:, :6] - ref).max() > 20 * herm_err
