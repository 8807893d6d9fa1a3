"""Transmissibility, random vibration (spectral vs time domain), wind, line of sight."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ident.model.formulation import system_matrices
from ident.model.isolator_file import IsolatorSpec
from ident.model.line_of_sight import line_of_sight_report
from ident.model.psd import AccelerationPSD
from ident.model.random_vibration import random_response, random_response_time_domain
from ident.model.transmissibility import paper_band_hz, transmissibility_direct, transmissibility_response
from ident.model.wind import wind_response


def test_paper_band_limits() -> None:
    f = paper_band_hz(500)
    assert f[0] == pytest.approx(0.159, abs=5e-4) and f[-1] == pytest.approx(503.25, abs=5e-3)
    assert np.all(np.diff(np.log(f)) > 0)


@pytest.mark.parametrize("formulation", ["paper", "rigid-body"])
@pytest.mark.parametrize("broken", [None, 6])
def test_bulk_transmissibility_equals_a_direct_solve(paper_spec: IsolatorSpec, formulation: str,
                                                     broken: int | None) -> None:
    iso = paper_spec.isolator if broken is None else paper_spec.isolator.with_broken_leg(broken)
    sm = system_matrices(iso, formulation)
    f = paper_band_hz(3000)
    fast = transmissibility_response(sm, f).matrix
    ref = transmissibility_direct(sm, f)
    assert fast.shape == (3000, 6, 6)
    assert np.abs(fast - ref).max() < 1e-10 * np.abs(ref).max()


def test_transmissibility_limits_and_resonance(paper_spec: IsolatorSpec) -> None:
    sm = system_matrices(paper_spec.isolator)
    r = transmissibility_response(sm, np.array([1e-3, 6.614, 500.0]))
    assert np.allclose(r.matrix[0], np.eye(6), atol=1e-4)  # rigid at low frequency
    assert abs(r.element("Tx", "Tx")[1]) > 3.0  # amplification near the Tx mode
    assert abs(r.element("Tx", "Tx")[2]) < 0.01  # isolation far above it
    assert r.formulation == "rigid-body"


def test_psd_rms_for_both_interpolations(paper_spec: IsolatorSpec) -> None:
    psd = paper_spec.random_vibration
    assert psd is not None
    assert round(psd.rms_g(), 2) == 4.92
    assert round(dataclasses.replace(psd, interpolation="linear").rms_g(), 1) == 5.2
    # the exact segment integral agrees with brute-force quadrature of the interpolated PSD
    f = np.logspace(1, np.log10(2000), 2_000_001)
    assert np.sqrt(np.trapezoid(psd.evaluate_g2_per_hz(f), f)) == pytest.approx(psd.rms_g(), rel=1e-6)
    assert psd.evaluate_g2_per_hz(np.array([5.0, 3000.0])).tolist() == [0.0, 0.0]


@pytest.mark.slow
@pytest.mark.parametrize("formulation", ["paper", "rigid-body"])
@pytest.mark.parametrize("broken", [None, 3, 6])
def test_spectral_and_time_domain_random_responses_agree_within_3_percent(
        paper_spec: IsolatorSpec, formulation: str, broken: int | None) -> None:
    iso = paper_spec.isolator if broken is None else paper_spec.isolator.with_broken_leg(broken)
    psd = paper_spec.random_vibration
    assert psd is not None
    check = random_response_time_domain(system_matrices(iso, formulation), psd, seed=broken or 0)
    sig = check.significant()
    assert sig[:3].all()  # the excited translations are always compared
    assert np.abs(check.relative_difference()[sig]).max() < 0.03


def test_random_response_scales_with_the_psd(paper_spec: IsolatorSpec) -> None:
    psd = paper_spec.random_vibration
    assert psd is not None
    sm = system_matrices(paper_spec.isolator)
    base = random_response(sm, psd)
    doubled = random_response(sm, AccelerationPSD(psd.frequencies_hz, 4 * psd.psd_g2_per_hz))
    assert np.allclose(doubled.displacement_rms, 2 * base.displacement_rms, rtol=1e-12)
    assert np.allclose(base.displacement_peak, 3 * base.displacement_rms)


def test_wind_static_and_gust_amplitude(paper_spec: IsolatorSpec) -> None:
    case = paper_spec.wind
    assert case is not None
    sm = system_matrices(paper_spec.isolator)
    resp = wind_response(sm, case)
    w = resp.wrench_per_newton * case.mean_drag()
    assert np.allclose(sm.stiffness @ resp.static, w)
    assert resp.static[0] < 0  # pushed along −X
    # steady gust amplitude ≈ |G(ω_g)| × linearised drag oscillation ρ Cd A V̄ ΔV
    omega = 2 * np.pi * case.gust_frequency_hz
    g = np.linalg.solve(-omega**2 * sm.mass + 1j * omega * sm.damping + sm.stiffness, resp.wrench_per_newton)
    df = case.air_density_kg_m3 * case.drag_coefficient * case.frontal_area_m2 * case.airspeed_m_s \
        * case.gust_amplitude_m_s
    assert resp.steady_amplitude[0] == pytest.approx(abs(g[0]) * df, rel=0.03)
    assert resp.time_s[-1] == pytest.approx(case.duration_s)


def test_optics_resolution_and_tolerance(paper_spec: IsolatorSpec) -> None:
    psd = paper_spec.random_vibration
    assert psd is not None
    rep = line_of_sight_report(paper_spec.isolator, paper_spec.optics, paper_spec.tracking, psd)
    vis, mwir = rep.bands
    assert vis.pixel_ifov_rad * 1e6 == pytest.approx(5.625)
    assert vis.diffraction_limit_rad * 1e6 == pytest.approx(1.22 * 0.7 / 0.15)
    assert vis.resolution_rad == max(vis.pixel_ifov_rad, vis.diffraction_limit_rad)
    assert round(vis.tolerance_rad * 1e6, 1) == 360.0
    assert mwir.pixel_ifov_rad * 1e6 == pytest.approx(20.0)
    assert mwir.limited_by == "diffraction"
    assert len(rep.cases) == 1 + paper_spec.isolator.n_legs
    intact = rep.cases[0]
    assert intact.margin_rad is not None and np.all(intact.margin_rad > 0)
    broken = [c for c in rep.cases if c.broken_leg is not None]
    assert all(c.peak_rotation_rad is not None and c.peak_rotation_rad.max() > 10 * intact.peak_rotation_rad.max()
               for c in broken if intact.peak_rotation_rad is not None)
