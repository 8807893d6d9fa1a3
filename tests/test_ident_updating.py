"""Per-leg model updating and the formulation comparison on analytic FRFs."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ident.identification.comparison import compare_formulations, model_transmissibility_at_payload_centre
from ident.identification.frf.types import MeasuredFRF
from ident.identification.modal.estimate import estimate_modes
from ident.identification.updating import update_legs
from ident.model.isolator_file import IsolatorSpec


def _noisy(h: np.ndarray, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return h * (1 + 0.01 * (rng.standard_normal(h.shape) + 1j * rng.standard_normal(h.shape)) / np.sqrt(2))


F = np.linspace(0.5, 40.0, 300)


@pytest.mark.parametrize("leg", [3, 6])
def test_degraded_leg_found_and_only_it_flagged(paper_spec: IsolatorSpec, leg: int) -> None:
    iso = paper_spec.isolator.with_degraded_leg(leg, 0.6)
    frf = MeasuredFRF(F, _noisy(model_transmissibility_at_payload_centre(iso, "rigid-body", F), leg))
    res = update_legs(frf, paper_spec.isolator)
    flagged = [v.leg for v in res.legs if v.state != "nominal"]
    assert flagged == [leg]
    v = res.legs[leg - 1]
    assert v.state == "degraded" and abs(v.stiffness_ratio / 0.6 - 1) < 0.03
    assert abs(v.degradation_percent - 40) < 2
    for other in res.legs:
        if other.leg != leg:
            assert abs(other.stiffness_ratio - 1) < 0.03
        assert abs(other.damping_ratio_to_nominal - 1) < 0.05
    assert res.identifiability.condition < 1e3  # the full 6×6 matrix tells every leg apart


def test_broken_leg_flagged(paper_spec: IsolatorSpec) -> None:
    iso = paper_spec.isolator.with_broken_leg(1)
    h = model_transmissibility_at_payload_centre(iso, "rigid-body", F)
    res = update_legs(MeasuredFRF(F, _noisy(h, 11)), paper_spec.isolator)
    assert [v.state for v in res.legs] == ["broken"] + ["nominal"] * 7
    assert res.legs[0].stiffness_ratio < 0.01


def test_identifiability_report_mirror_image_legs(paper_spec: IsolatorSpec) -> None:
    """The full matrix tells every leg apart; the Tz column alone cannot (mirror images correlate)."""
    h = _noisy(model_transmissibility_at_payload_centre(paper_spec.isolator, "rigid-body", F), 12)
    full = update_legs(MeasuredFRF(F, h), paper_spec.isolator, fit_damping=False)
    tz = update_legs(MeasuredFRF(F, h[:, :, 2:3], inputs=("Tz",)), paper_spec.isolator, fit_damping=False)
    assert full.identifiability.condition < 100
    assert tz.identifiability.condition > 1e3 * full.identifiability.condition
    pairs = {(a, b) for a, b, _ in tz.identifiability.correlated_pairs}
    assert ("k1", "k6") in pairs and ("k2", "k5") in pairs


@pytest.mark.slow
def test_paper_formulation_updating(paper_spec: IsolatorSpec) -> None:
    iso = paper_spec.isolator.with_degraded_leg(5, 0.6)
    h = model_transmissibility_at_payload_centre(iso, "paper", F)
    res = update_legs(MeasuredFRF(F, _noisy(h, 5)), paper_spec.isolator, "paper")
    assert [v.leg for v in res.legs if v.state != "nominal"] == [5]
    assert abs(res.legs[4].stiffness_ratio / 0.6 - 1) < 0.03
    # The rigid-body model fits the same data worse.
    other = update_legs(MeasuredFRF(F, _noisy(h, 5)), paper_spec.isolator, "rigid-body")
    assert other.residual_rms > 3 * res.residual_rms


@pytest.mark.parametrize("truth", ["rigid-body", "paper"])
def test_comparison_picks_the_generating_formulation(paper_spec: IsolatorSpec, truth: str) -> None:
    f = np.linspace(0.5, 100.0, 600)
    frf = MeasuredFRF(f, _noisy(model_transmissibility_at_payload_centre(paper_spec.isolator, truth, f), 2))
    est = estimate_modes(frf, max_order=12)
    cmp = compare_formulations(est, paper_spec.isolator)
    assert cmp.better == truth and cmp.metric == "frf_chi2" and cmp.factor is not None and cmp.factor > 10
    chi2 = cmp.results[truth].frf_chi2
    assert chi2 is not None and chi2 < 2  # explains the data to within their (1 %) noise
    own = cmp.results[truth]
    assert own.freq_rms < 2e-3
    other = cmp.results["paper" if truth == "rigid-body" else "rigid-body"]
    assert other.freq_rms > 0.03  # the two formulations differ by up to 6 % (DESIGN.md §2)
    rows = {r.dof: r for r in own.rows}
    assert abs(rows["Tz"].relative_error) < 1e-3
    assert np.all(np.max(own.mac, axis=1) > 0.99)
    text = cmp.table()
    assert "better: " + truth in text and "rel. error" in text


def test_unfitted_damping_has_unknown_uncertainty(paper_spec: IsolatorSpec) -> None:
    """Dampers held at nominal are an assumption: their standard deviation is NaN (null in JSON), not 0."""
    h = _noisy(model_transmissibility_at_payload_centre(paper_spec.isolator, "rigid-body", F), 13)
    res = update_legs(MeasuredFRF(F, h), paper_spec.isolator, fit_damping=False)
    assert all(v.damping_ratio_to_nominal == 1.0 and np.isnan(v.damping_ratio_std) for v in res.legs)
    assert all(v.stiffness_ratio_std > 0 for v in res.legs)
    legs = json.loads(json.dumps(res.to_json(), allow_nan=False))["legs"]
    assert all(leg["damping_ratio_std"] is None and leg["stiffness_ratio_std"] > 0 for leg in legs)
    fitted = update_legs(MeasuredFRF(F, h), paper_spec.isolator)
    assert all(v.damping_ratio_std > 0 for v in fitted.legs)


def test_bounded_fit_stops_at_the_bound_for_a_missing_leg(paper_spec: IsolatorSpec) -> None:
    """A leg with no stiffness at all: the fit stays inside [10⁻³, 3] k⁰ and says broken."""
    iso = paper_spec.isolator.with_broken_leg(4)
    h = _noisy(model_transmissibility_at_payload_centre(iso, "rigid-body", F), 14)
    res = update_legs(MeasuredFRF(F, h), paper_spec.isolator)
    assert [v.state for v in res.legs] == ["nominal"] * 3 + ["broken"] + ["nominal"] * 4
    assert 1e-3 * (1 - 1e-9) <= res.legs[3].stiffness_ratio < 0.01
    assert all(abs(v.stiffness_ratio - 1) < 0.03 for v in res.legs if v.leg != 4)
