"""The simulated isolator plant against the model: transmissibility, rest, exactness, block size."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from bench.sim.plant import IsolatorPlant
from ident.dof import DOF_NAMES
from ident.errors import GeometricallyUnstable
from ident.kinematics.frames import base_centre_to_reference, shift_twist
from ident.model.formulation import system_matrices
from ident.model.modes import modal_analysis
from ident.model.transmissibility import transmissibility_response

DT = 1.0 / 4000.0
DOF_INDEX = {name: i for i, name in enumerate(DOF_NAMES)}


def _steady_state_column(plant: IsolatorPlant, dof: int, f_hz: float, settle_s: float = 6.0,
                         fit_s: float = 1.0) -> np.ndarray:
    """Complex payload response (6,) to a unit sine of base DOF ``dof``, from a least-squares fit."""
    n = int(round((settle_s + fit_s) / DT))
    t = np.arange(1, n + 1) * DT
    w = 2 * np.pi * f_hz
    p = np.zeros((n, 6))
    v = np.zeros((n, 6))
    p[:, dof] = np.sin(w * t)
    v[:, dof] = w * np.cos(w * t)
    r = plant.advance(p, v)
    m = t > settle_s
    basis = np.column_stack([np.sin(w * t[m]), np.cos(w * t[m])])
    coef, *_ = np.linalg.lstsq(basis, r.twist[m], rcond=None)
    return coef[0] + 1j * coef[1]  # response = Re(H e^{iωt}) → sin coefficient Re H, cos coefficient Im H


@pytest.mark.parametrize("formulation", ["rigid-body", "paper"])
@pytest.mark.parametrize("f_hz", [2.0, 6.6, 14.0, 45.0, 90.0])
def test_sine_steady_state_equals_transmissibility(paper_spec, formulation, f_hz):
    sm = system_matrices(paper_spec.isolator, formulation)
    h = transmissibility_response(sm, np.array([f_hz])).matrix[0]
    for dof in (0, 2, 4):
        est = _steady_state_column(IsolatorPlant(sm, DT), dof, f_hz)
        err = np.abs(est - h[:, dof]).max() / np.abs(h[:, dof]).max()
        assert err < 1e-5, (formulation, f_hz, dof, err)
        assert err < 5e-3  # the bound, for the record


def test_first_order_hold_is_sinc_squared_low(paper_spec):
    sm = system_matrices(paper_spec.isolator)
    f_hz = 80.0
    h = transmissibility_response(sm, np.array([f_hz])).matrix[0][:, 0]
    est = _steady_state_column(IsolatorPlant(sm, DT, hold="foh"), 0, f_hz)
    x = np.pi * f_hz * DT
    expected = h * (np.sin(x) / x) ** 2
    assert np.abs(est - expected).max() / np.abs(h).max() < 1e-5
    assert np.abs(est - h).max() / np.abs(h).max() < 5e-3


@pytest.mark.parametrize("case", ["broken-6", "degraded-3", "misaligned-2"])
def test_faulted_plant_follows_its_own_model(paper_spec, case):
    iso = paper_spec.isolator
    iso = {"broken-6": lambda: iso.with_broken_leg(6), "degraded-3": lambda: iso.with_degraded_leg(3, 0.6),
           "misaligned-2": lambda: iso.with_base_misalignment(2, np.deg2rad(3.0))}[case]()
    sm = system_matrices(iso)
    modes = modal_analysis(sm)
    f_hz = modes.by_dof("Tx").damped_hz
    h = transmissibility_response(sm, np.array([f_hz])).matrix[0]
    for dof in (0, 4):
        est = _steady_state_column(IsolatorPlant(sm, DT), dof, f_hz)
        assert np.abs(est - h[:, dof]).max() / np.abs(h[:, dof]).max() < 1e-5, (case, dof)
    if case == "broken-6":  # leg 6 broken couples Tx into other DOFs: the plant shows it too
        est = _steady_state_column(IsolatorPlant(sm, DT), 0, f_hz)
        assert np.abs(est[1:]).max() > 1e-3 * np.abs(est[0])


def test_zero_input_stays_at_rest(paper_spec):
    plant = IsolatorPlant(system_matrices(paper_spec.isolator), DT)
    r = plant.advance(np.zeros((5000, 6)), np.zeros((5000, 6)), np.zeros((5000, 6)))
    assert np.all(r.twist == 0) and np.all(r.rate == 0) and np.all(r.accel == 0)
    assert r.jerk is not None and np.all(r.jerk == 0)
    assert plant.time_s == pytest.approx(5000 * DT)


def test_free_decay_equals_matrix_exponential(paper_spec):
    sm = system_matrices(paper_spec.isolator, "paper")
    plant = IsolatorPlant(sm, DT)
    x0 = np.array([1e-3, -2e-4, 5e-4, 1e-3, -3e-3, 2e-3, 0.01, 0, 0, 0, 0.02, 0])
    plant.reset(state=x0)
    r = plant.advance(np.zeros((2000, 6)), np.zeros((2000, 6)))
    a = sm.state_matrix()
    for k in (1, 17, 400, 2000):
        x = expm(a * k * DT) @ x0
        assert np.allclose(r.twist[k - 1], x[:6], rtol=0, atol=1e-12)
        assert np.allclose(r.rate[k - 1], x[6:], rtol=0, atol=1e-10)
        assert np.allclose(r.accel[k - 1], (a @ x)[6:], rtol=0, atol=1e-8)


@pytest.mark.parametrize("hold", ["hermite", "foh"])
def test_result_independent_of_block_size(paper_spec, hold):
    sm = system_matrices(paper_spec.isolator)
    rng = np.random.default_rng(1)
    n = 10_000
    p = np.cumsum(rng.standard_normal((n, 6)), axis=0) * 1e-5
    v = np.gradient(p, DT, axis=0)
    whole = IsolatorPlant(sm, DT, hold=hold).advance(p, v)
    split = IsolatorPlant(sm, DT, hold=hold)
    edges = [0, 1, 2, 7, 100, 4096, 4097, 8300, n]
    parts = [split.advance(p[a:b], v[a:b]) for a, b in zip(edges[:-1], edges[1:], strict=True)]
    for field in ("twist", "rate", "accel"):
        joined = np.concatenate([getattr(x, field) for x in parts])
        ref = getattr(whole, field)
        assert np.allclose(joined, ref, rtol=0, atol=1e-12 * np.abs(ref).max())
    assert np.array_equal(np.concatenate([x.time_s for x in parts]), whole.time_s)


def test_direct_recursion_matches_modal(paper_spec):
    sm = system_matrices(paper_spec.isolator.with_degraded_leg(3, 0.6))
    rng = np.random.default_rng(2)
    p = rng.standard_normal((3000, 6)) * 1e-4
    v = rng.standard_normal((3000, 6)) * 1e-2
    modal = IsolatorPlant(sm, DT)
    direct = IsolatorPlant(sm, DT, modal=False)
    assert modal.uses_modal_recursion and not direct.uses_modal_recursion
    a, b = modal.advance(p, v), direct.advance(p, v)
    assert np.allclose(a.twist, b.twist, rtol=0, atol=1e-10 * np.abs(b.twist).max())
    assert np.allclose(a.accel, b.accel, rtol=0, atol=1e-10 * np.abs(b.accel).max())


def test_jerk_is_derivative_of_acceleration(paper_spec):
    sm = system_matrices(paper_spec.isolator)
    plant = IsolatorPlant(sm, DT)
    t = np.arange(1, 8001) * DT
    w = 2 * np.pi * 9.0
    p = np.zeros((t.size, 6))
    v = np.zeros_like(p)
    a = np.zeros_like(p)
    p[:, 3], v[:, 3], a[:, 3] = np.sin(w * t) * 1e-3, w * np.cos(w * t) * 1e-3, -(w**2) * np.sin(w * t) * 1e-3
    r = plant.advance(p, v, a)
    assert r.jerk is not None
    num = np.gradient(r.accel, DT, axis=0)
    core = slice(100, -100)
    assert np.abs(num[core] - r.jerk[core]).max() < 1e-4 * np.abs(r.jerk[core]).max()


def test_unconstrained_isolator_is_refused(paper_spec):
    iso = paper_spec.isolator.with_broken_leg(1).with_broken_leg(2).with_broken_leg(3)
    with pytest.raises(GeometricallyUnstable):
        IsolatorPlant(system_matrices(iso), DT)


def test_base_twist_about_reference_point():
    h = 0.1
    # rotation about B's y axis by θ moves the point h above B along +x by θ h
    p = base_centre_to_reference([0, 0, 0, 0, 0.01, 0], h)
    assert np.allclose(p, [0.01 * h, 0, 0, 0, 0.01, 0])
    # rotation about x moves it along −y; translations pass unchanged
    p = base_centre_to_reference([1e-3, 0, 0, 0.02, 0, 0], h, reference_point_m=[0, 0, 0.1])
    assert np.allclose(p, [1e-3, -0.02 * 0.2, 0, 0.02, 0, 0])
    # shifting there and back is the identity
    tw = np.random.default_rng(3).standard_normal((4, 6))
    assert np.allclose(shift_twist(shift_twist(tw, [0.1, -0.2, 0.3]), [-0.1, 0.2, -0.3]), tw)


def test_plant_base_input_and_payload_centre(paper_spec):
    sm = system_matrices(paper_spec.isolator, "paper")  # reference = CoM, 0.1 m above P
    plant = IsolatorPlant(sm, DT, height_m=paper_spec.isolator.layout.height)
    p = plant.base_input(np.array([0, 0, 0, 0, 1e-3, 0]))
    assert np.allclose(p[:3], [1e-3 * (0.1 + 0.1), 0, 0])
    plant.reset(state=np.r_[np.zeros(4), 1e-3, 0, np.zeros(6)])
    raw = plant.advance(np.zeros((1, 6)), np.zeros((1, 6)))
    r = plant.payload_about_centre(raw)
    # θy about the CoM moves the platform centre (0.1 m below it) along −x
    assert r.twist[0, 0] == pytest.approx(raw.twist[0, 0] - 0.1 * raw.twist[0, 4], rel=1e-12)
    assert r.twist[0, 4] == raw.twist[0, 4] and abs(raw.twist[0, 4]) > 0.9e-3


@pytest.mark.parametrize("case", ["rigid-body", "paper", "broken-6"])
def test_free_decay_reproduces_modal_analysis(paper_spec, case):
    """Started on one mode (shape and eigenvalue from ident.model.modes), the plant rings at that mode only."""
    iso = paper_spec.isolator.with_broken_leg(6) if case == "broken-6" else paper_spec.isolator
    sm = system_matrices(iso, "paper" if case == "paper" else "rigid-body")
    for mode in modal_analysis(sm).modes:
        lam, phi = mode.eigenvalue, mode.shape
        plant = IsolatorPlant(sm, DT)
        plant.reset(state=np.real(np.concatenate([phi, lam * phi])))
        q = plant.advance(np.zeros((600, 6)), np.zeros((600, 6))).twist
        # the response stays proportional to Re(φ e^{λt}) in every DOF ...
        t = np.arange(1, 601) * DT
        expected = np.real(phi[None, :] * np.exp(lam * t)[:, None])
        assert np.abs(q - expected).max() < 1e-9 * np.abs(expected).max(), mode.dof
        # ... and a two-term linear prediction of the dominant DOF recovers λ: f_d and ζ to the digit
        y = q[:, DOF_INDEX[mode.dof]]
        a, *_ = np.linalg.lstsq(np.column_stack([y[1:-1], y[:-2]]), y[2:], rcond=None)
        z = np.roots([1.0, -a[0], -a[1]])
        est = np.log(z[np.argmax(z.imag)]) / DT
        assert abs(est.imag) / (2 * np.pi) == pytest.approx(mode.damped_hz, rel=1e-8)
        assert -est.real / abs(est) == pytest.approx(mode.damping_ratio, rel=1e-7)
