"""Modal estimation on analytic transmissibilities with 1 % noise (both formulations)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ident.dof import DOF_NAMES
from ident.identification.frf.types import MeasuredFRF
from ident.identification.modal.estimate import estimate_modes
from ident.identification.modal.lsfd import lsfd
from ident.identification.modal.mac import mac_matrix
from ident.identification.modal.peaks import peak_picking
from ident.identification.modal.plscf import plscf
from ident.model.formulation import system_matrices
from ident.model.isolator_file import IsolatorSpec
from ident.model.modes import modal_analysis
from ident.model.transmissibility import transmissibility_response


def _noisy(h: np.ndarray, level: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return h * (1 + level * (rng.standard_normal(h.shape) + 1j * rng.standard_normal(h.shape)) / np.sqrt(2))


@pytest.mark.slow
@pytest.mark.parametrize(("formulation", "seed"), [("rigid-body", 1), ("rigid-body", 2), ("paper", 3)])
def test_poles_from_noisy_analytic_frf(paper_spec: IsolatorSpec, formulation: str, seed: int) -> None:
    """Every mode found, none spurious; pole frequency within 0.1 %, damping within 2 %."""
    sm = system_matrices(paper_spec.isolator, formulation)
    truth = modal_analysis(sm)
    f = np.linspace(0.5, 100.0, 1000)
    frf = MeasuredFRF(f, _noisy(transmissibility_response(sm, f).matrix, 0.01, seed))
    est = estimate_modes(frf, max_order=16)
    assert sorted(m.dof for m in est.modes) == sorted(DOF_NAMES)  # all six, no spurious mode
    for m in est.modes:
        t = truth.by_dof(m.dof)
        assert abs(m.undamped_hz / t.undamped_hz - 1) < 1e-3, m.dof
        assert abs(m.damping_ratio / t.damping_ratio - 1) < 0.02, m.dof
        if t.damping_ratio < 0.5:  # f_d = f_n √(1 − ζ²) amplifies ζ errors by ζ²/(1 − ζ²) ≈ 2.6 for Rz
            assert abs(m.damped_hz / t.damped_hz - 1) < 1e-3, m.dof
        assert m.std_undamped_hz > 0 and m.std_damping > 0
        # The uncertainty is realistic: the error is within 5 standard deviations.
        assert abs(m.undamped_hz - t.undamped_hz) < 5 * m.std_undamped_hz + 1e-4 * t.undamped_hz
    mac = mac_matrix(np.column_stack([m.shape for m in est.modes]),
                     np.column_stack([truth.by_dof(m.dof).shape for m in est.modes]))
    assert np.all(np.diag(mac) > 0.99)


def test_repeated_pair_found_by_poly_reference(paper_spec: IsolatorSpec) -> None:
    """Rigid-body Tx/Ty coincide (6.614 Hz): pLSCF alone gives two stable poles there."""
    sm = system_matrices(paper_spec.isolator, "rigid-body")
    f = np.linspace(0.5, 60.0, 600)
    frf = MeasuredFRF(f, _noisy(transmissibility_response(sm, f).matrix, 0.01, 5))
    est = estimate_modes(frf, refine=False)
    pair = [m for m in est.modes if m.dof in ("Tx", "Ty")]
    assert len(pair) == 2 and all(m.multiplicity == 2 for m in pair)
    for m in pair:
        assert abs(m.damped_hz / 6.6141 - 1) < 0.005
    shapes = np.abs(np.column_stack([m.shape for m in pair]))  # (6 DOF, 2 modes)
    assert {int(np.argmax(shapes[:, 0])), int(np.argmax(shapes[:, 1]))} == {0, 1}  # one along Tx, one Ty
    assert np.all(np.delete(shapes, [0, 1], axis=0) < 0.05)


def test_single_column_lightly_damped_modes_with_plscf_lsfd(paper_spec: IsolatorSpec) -> None:
    """One reference (Tz column) and the pole-residue refinement path."""
    sm = system_matrices(paper_spec.isolator, "rigid-body")
    f = np.linspace(0.5, 40.0, 600)
    h = transmissibility_response(sm, f).matrix[:, :, 2:3]
    frf = MeasuredFRF(f, _noisy(h, 0.01, 7), inputs=("Tz",))
    est = estimate_modes(frf, max_order=16)
    tz = [m for m in est.modes if m.dof == "Tz"]
    assert len(tz) == 1
    assert abs(tz[0].damped_hz / modal_analysis(sm).by_dof("Tz").damped_hz - 1) < 1e-3
    syn = est.synthesized()
    assert np.median(np.abs(syn - frf.matrix) / np.abs(frf.matrix).max()) < 0.01


def test_plscf_exact_data_converges_to_true_poles(paper_spec: IsolatorSpec) -> None:
    sm = system_matrices(paper_spec.isolator, "paper")
    f = np.linspace(0.5, 60.0, 500)
    frf = MeasuredFRF(f, transmissibility_response(sm, f).matrix)
    poles = plscf(frf, [8])[0].eigenvalues
    truth = np.array([m.eigenvalue for m in modal_analysis(sm).modes])
    for lam in truth[:5]:  # the lightly damped ones; Rz (ζ = 0.85) needs higher orders
        assert np.min(np.abs(poles - lam) / abs(lam)) < 1e-3
    fit = lsfd(frf, truth)  # exact poles: the residue model reproduces H
    assert np.abs(fit.synthesize(f) - frf.matrix).max() < 1e-6 * np.abs(frf.matrix).max()


def test_peak_picking_cross_check(paper_spec: IsolatorSpec) -> None:
    sm = system_matrices(paper_spec.isolator, "rigid-body")
    f = np.linspace(0.5, 40.0, 2000)
    frf = MeasuredFRF(f, transmissibility_response(sm, f).matrix[:, 2:3, 2:3], outputs=("Tz",), inputs=("Tz",))
    peaks = peak_picking(frf)
    tz = modal_analysis(sm).by_dof("Tz")
    assert len(peaks) == 1
    # A transmissibility peak sits below f_d and the half-power width is that of |(k + icω)/(k − mω² + icω)|.
    assert abs(peaks[0].frequency_hz / tz.damped_hz - 1) < 0.05
    assert abs(peaks[0].damping_ratio / tz.damping_ratio - 1) < 0.3


def test_full_matrix_modes_come_from_the_structured_fit(paper_spec: IsolatorSpec) -> None:
    """Full 6×6: the reported poles are the second-order fit's; pLSCF gives the diagram and n_orders."""
    sm = system_matrices(paper_spec.isolator, "rigid-body")
    f = np.linspace(0.5, 60.0, 400)
    frf = MeasuredFRF(f, _noisy(transmissibility_response(sm, f).matrix, 0.01, 4))
    est = estimate_modes(frf, max_order=16)
    assert est.structured is not None
    fitted = est.structured.eigenvalues
    for m in est.modes:
        assert np.min(np.abs(fitted - m.eigenvalue)) == 0.0  # the fit's own pole, not a pLSCF pole
        assert np.all(np.isnan(m.std_shape))  # no shape spread is estimated: unknown, not 0
        assert m.std_damped_hz > 0
    # The pLSCF diagram confirms every mode but the heavily damped Rz (ζ = 0.85), which it cannot see.
    assert all(m.n_orders > 0 for m in est.modes if m.dof != "Rz")
    js = json.dumps(est.to_json(), allow_nan=False)
    assert '"std_damping": null' not in js


def test_unknown_uncertainties_are_nan_and_null_in_json(paper_spec: IsolatorSpec) -> None:
    """Without refinement the pole standard deviations are not estimated: NaN, null in JSON, never 0."""
    sm = system_matrices(paper_spec.isolator, "rigid-body")
    f = np.linspace(0.5, 60.0, 600)
    frf = MeasuredFRF(f, _noisy(transmissibility_response(sm, f).matrix, 0.01, 5))
    est = estimate_modes(frf, refine=False)
    assert est.structured is None
    for m in est.modes:
        assert np.isnan(m.std_damped_hz) and np.isnan(m.std_undamped_hz) and np.isnan(m.std_damping)
    modes = json.loads(json.dumps(est.to_json(), allow_nan=False))["modes"]
    assert all(m["std_damped_hz"] is None and m["std_damping"] is None for m in modes)
    assert all(isinstance(m["damped_hz"], float) for m in modes)


def test_second_order_jacobian_operator_matches_finite_differences(paper_spec: IsolatorSpec) -> None:
    """The matrix-free Jacobian of the structured fit: J v against a central difference, and Jᵀ its adjoint."""
    from ident.identification.modal.second_order import _WeightedResidual

    sm = system_matrices(paper_spec.isolator, "rigid-body")
    f = np.linspace(0.5, 40.0, 50)
    h = transmissibility_response(sm, f).matrix
    rng = np.random.default_rng(0)
    prob = _WeightedResidual(h, 2j * np.pi * f, 1.0 + rng.random(h.shape))
    mm = sm.mass
    x = np.concatenate([np.linalg.solve(mm, sm.stiffness).ravel(), np.linalg.solve(mm, sm.damping).ravel()])
    x = x * (1 + 0.05 * rng.standard_normal(72))
    v = rng.standard_normal(72) * np.abs(x) * 1e-6
    jac = prob.jacobian(x)
    fd = (prob.residual(x + v) - prob.residual(x - v)) / 2
    jv = jac.matvec(v)
    assert np.linalg.norm(fd - jv) < 1e-6 * np.linalg.norm(jv)
    u = rng.standard_normal(jv.size)
    assert abs(jv @ u - v @ jac.rmatvec(u)) < 1e-12 * np.linalg.norm(jv) * np.linalg.norm(u)


def test_plscf_heavily_damped_pole_above_the_band_on_a_quarter_circle() -> None:
    """A single-DOF transmissibility (closed form) with its pole where the isolator's Rz mode is — f_n 38.5 Hz,
    ζ 0.85, above a 1–30 Hz sweep — and the z-domain basis that leaves room for it (``nyquist_factor`` 2:
    the band covers a quarter of the unit circle, the basis' Gram matrix is nearly singular).  Exact data:
    the z-domain model converges to the true pole by order 8 and keeps it in every order up to 59, on one
    BLAS thread as on two (the textbook elimination kept it in 12–15 of the 58 orders, which ones
    depending on the threads)."""
    from threadpoolctl import threadpool_limits

    fn, zeta = 38.5, 0.85
    f = np.linspace(1.0, 30.0, 1103)
    s, wn = 2j * np.pi * f, 2 * np.pi * fn
    lam = complex(-zeta * wn, wn * np.sqrt(1 - zeta**2))
    h = (2 * zeta * wn * s + wn**2) / (s**2 + 2 * zeta * wn * s + wn**2)
    frf = MeasuredFRF(f, h[:, None, None], outputs=("Rz",), inputs=("Rz",))
    orders = list(range(2, 60))
    found = []
    for threads in (1, 2):
        with threadpool_limits(threads):
            ops = plscf(frf, orders, nyquist_factor=2.0)
        found.append([op.order for op in ops
                      if op.eigenvalues.size and np.min(np.abs(op.eigenvalues - lam)) < 1e-3 * abs(lam)])
    assert found[0] == found[1] == list(range(8, 60))
