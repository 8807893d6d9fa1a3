"""Health model: discretisation, the steady-state filter bank against filterpy, posterior, alignment."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import StateSpace, lsim

from bench.sim.flight import FlightSimConfig, simulate_flight
from ident.dynamics.discretise import foh_discretise
from ident.dynamics.stepping import run_recursion
from ident.health.bank import (
    Hypothesis,
    NoiseModel,
    SteadyFilter,
    bank_log_likelihoods,
    hypothesis_set,
    innovations,
    log_likelihoods,
    reference_innovations,
    steady_filter,
)
from ident.health.diagnosis import default_noise, evidence_mask
from ident.health.model import relative_model
from ident.health.motion import EDGE_SAMPLES, ImuGeometry, align_imus, differentiate, equalise_hold, motion_channels
from ident.health.posterior import SwitchingPrior, forward
from ident.linalg import FloatArray
from ident.model.formulation import system_matrices
from ident.model.isolator_file import IsolatorSpec


def test_foh_discretisation_is_exact_for_piecewise_linear_input(paper_spec: IsolatorSpec) -> None:
    sm = system_matrices(paper_spec.isolator.with_broken_leg(2), "paper")
    rm = relative_model(sm)
    dt = 2e-3
    t = np.arange(1500) * dt
    rng = np.random.default_rng(0)
    u = rng.standard_normal((6, t.size))
    d = foh_discretise(rm.a, rm.b, dt)
    drive = d.b0 @ u[:, :-1] + d.b1 @ u[:, 1:]
    x, x_next = run_recursion(d.phi, drive)
    _, y, _ = lsim(StateSpace(rm.a, rm.b, np.eye(12), np.zeros((12, 6))), u.T, t)
    np.testing.assert_allclose(x.T, y[:-1], atol=1e-9 * np.abs(y).max())
    np.testing.assert_allclose(x_next, y[-1], atol=1e-9 * np.abs(y).max())
    # continuing from x_next equals one long run
    x1, xn1 = run_recursion(d.phi, drive[:, :700])
    x2, _ = run_recursion(d.phi, drive[:, 700:], xn1)
    np.testing.assert_allclose(np.hstack([x1, x2]), x, atol=1e-12)


def test_fast_bank_equals_filterpy_predict_update(paper_spec: IsolatorSpec) -> None:
    iso = paper_spec.isolator
    hyps = hypothesis_set(iso.n_legs)
    assert len(hyps) == 17 and hyps[0].state == "intact"
    rng = np.random.default_rng(3)
    u = rng.standard_normal((400, 6))
    y = rng.standard_normal((400, 6)) * 0.1
    for h in (hyps[0], hyps[3], hyps[12]):
        f = steady_filter(iso, h, "rigid-body", 1 / 200, default_noise())
        ref = reference_innovations(f, u, y)
        fast = innovations(f, u, y)
        # filterpy starts from the steady covariance too, so the two agree from the first sample
        np.testing.assert_allclose(fast, ref, rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(bank_log_likelihoods([f], u, y)[:, 0], log_likelihoods(f, ref), rtol=1e-8)


def test_geometrically_unstable_hypothesis_is_reported() -> None:
    from ident.errors import GeometricallyUnstable
    from ident.model.geometry import grouped_layout
    from ident.model.isolator import Isolator
    from ident.model.mass import MassProperties

    layout = grouped_layout(n_groups=3, base_radius=0.5, payload_radius=0.44, height=0.1,
                            payload_angle_rad=np.radians(35), base_angle_rad=np.radians(20))
    iso = Isolator(layout=layout, stiffness=np.full(layout.n_legs, 17000.0), damping=np.full(layout.n_legs, 120.0),
                   mass=MassProperties(mass=25.0, com=np.array([0, 0, 0.1]), inertia_com=np.diag([0.5, 0.5, 0.3])))
    with pytest.raises(GeometricallyUnstable):
        steady_filter(iso, hypothesis_set(6)[1], "rigid-body", 1 / 200,
                      NoiseModel(np.ones(6), np.ones(6)))


def test_posterior_switches_only_on_consistent_evidence() -> None:
    prior = SwitchingPrior()
    h = 5
    ll = np.zeros((40, h))
    ll[10, 3] = 1e4  # one wild block
    post, _ = forward(ll, prior)
    assert np.all(np.argmax(post, axis=1) == 0)
    ll[20:, 2] = 1e3  # persistent evidence
    post, la = forward(ll, prior)
    best = np.argmax(post, axis=1)
    assert best[19] == 0 and best[-1] == 2
    switch = int(np.flatnonzero(best == 2)[0])
    assert 20 < switch <= 24
    np.testing.assert_allclose(post.sum(axis=1), 1.0)
    # continuing the recursion in two calls equals one call
    p1, la1 = forward(ll[:25], prior)
    p2, _ = forward(ll[25:], prior, la1)
    np.testing.assert_allclose(np.vstack([p1, p2]), post, rtol=1e-9)


def test_evidence_mask() -> None:
    valid = np.ones(1000, dtype=bool)
    valid[500] = False
    m = evidence_mask(valid, 200.0, 1.0, 0.25)
    assert not m[:200].any() and m[200:500].all()
    assert not m[500:550].any() and m[550:].all()


def test_alignment_and_kinematics_with_offset_rotated_imus(paper_spec: IsolatorSpec) -> None:
    from bench.sim.flight import ImuModel

    c, s = np.cos(np.radians(30)), np.sin(np.radians(30))
    rot = ((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0))
    flip = ((1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, -1.0))
    cfg = FlightSimConfig(duration_s=8, seed=4, base_imu=ImuModel(position_m=(0.1, -0.05, 0.02), orientation=rot),
                          payload_imu=ImuModel(position_m=(0.0, 0.12, 0.05), orientation=flip))
    sim = simulate_flight(paper_spec, cfg)
    ref = simulate_flight(paper_spec, FlightSimConfig(duration_s=8, seed=4))
    sm = system_matrices(paper_spec.isolator)
    out = []
    for flight, gb, gp in ((sim, ImuGeometry(np.array([0.1, -0.05, 0.02]), np.array(rot)),
                            ImuGeometry(np.array([0.0, 0.12, 0.05]), np.array(flip))),
                           (ref, ImuGeometry.centred(), ImuGeometry.centred())):
        al = align_imus(flight.base.stamp_s, flight.base.accel, flight.base.gyro, flight.payload.stamp_s,
                        flight.payload.accel, flight.payload.gyro)
        assert al.rate_hz == pytest.approx(200.0 / (1 + 1e-6 * flight.config.clock_ppm), rel=1e-7)
        out.append(motion_channels(al, gb, gp, paper_spec.isolator.layout.height, sm.reference_point))
    a, b = out
    sl = slice(400, None)
    # same physics seen through differently mounted sensors: the same model input and output
    for x, y in ((a.base_input, b.base_input), (a.payload_output, b.payload_output)):
        err = np.abs(x[sl, :3] - y[sl, :3]).std(axis=0) / y[sl, :3].std(axis=0)
        assert np.all(err < 0.05)


def test_long_flights_in_pieces_equal_one_piece(paper_spec: IsolatorSpec, monkeypatch: pytest.MonkeyPatch) -> None:
    import ident.health.diagnosis as diag
    from bench.faults import LegFault
    from procedures.flight_file import load_flight
    from procedures.flight_replay import diagnose_arrays

    flight = load_flight()
    fault = LegFault.stiffness_fault(4, 0.5, 60.0)
    sim = simulate_flight(paper_spec, FlightSimConfig(duration_s=90, seed=3, faults=(fault,)))
    whole, _ = diagnose_arrays(sim, flight)
    monkeypatch.setattr(diag, "CHUNK_S", 20)
    pieces, _ = diagnose_arrays(sim, flight)
    np.testing.assert_allclose(pieces.block_loglik, whole.block_loglik, rtol=1e-9)
    assert pieces.events == whole.events and whole.final.leg == 4


def test_every_steady_filter_is_a_filterpy_fixed_point(paper_spec: IsolatorSpec) -> None:
    """filterpy's own update and predict leave each hypothesis's steady-state covariance unchanged."""
    iso = paper_spec.isolator
    for h in hypothesis_set(iso.n_legs):
        f = steady_filter(iso, h, "rigid-body", 1 / 200, default_noise())
        kf = f.kalman_filter()
        kf.update(np.zeros(6))
        np.testing.assert_allclose(kf.K, f.gain, rtol=1e-6, atol=1e-12)
        kf.predict(u=np.zeros(12))
        np.testing.assert_allclose(kf.P, f.p_prior, rtol=1e-6, atol=1e-12 * np.abs(f.p_prior).max())


def test_replay_modules_do_not_import_filterpy() -> None:
    """The replay path builds its banks without filterpy (whose import costs seconds of start-up)."""
    import subprocess
    import sys

    code = ("import sys, procedures.flight_replay, procedures.cli_health; "
            "from procedures.flight_file import load_flight; from procedures.flight_replay import bank_for; "
            "bank_for(load_flight(), 200.0); print('filterpy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=Path(__file__).resolve().parent.parent).stdout.split()
    assert out == ["False"]


def _bank_on_noise(spec: IsolatorSpec, seed: int, n: int, hypotheses: Sequence[Hypothesis]
                   ) -> tuple[list[SteadyFilter], FloatArray, FloatArray]:
    """200 Hz filters of ``hypotheses`` and (n, 6) random base inputs and payload outputs for them."""
    rng = np.random.default_rng(seed)
    u = rng.standard_normal((n, 6))
    y = rng.standard_normal((n, 6)) * 0.1
    return [steady_filter(spec.isolator, h, "rigid-body", 1 / 200, default_noise()) for h in hypotheses], u, y


def test_blocked_bank_equals_filterpy_across_block_boundaries(paper_spec: IsolatorSpec) -> None:
    """Every filter run block by block (state carried across blocks) gives filterpy's own innovations."""
    filters, u, y = _bank_on_noise(paper_spec, 5, 500, hypothesis_set(paper_spec.isolator.n_legs)[::5])
    for block in (1, 2, 97, 500, 4096):
        got = bank_log_likelihoods(filters, u, y, dof=4.0, block=block)
        for j, f in enumerate(filters):
            np.testing.assert_allclose(got[:, j], log_likelihoods(f, reference_innovations(f, u, y), 4.0),
                                       rtol=1e-9, atol=1e-9)


def test_blocked_prediction_separation_equals_filterpy_innovations(paper_spec: IsolatorSpec) -> None:
    """The gate's separation ‖L₀⁻¹ (e₀ − e_j)‖², block by block, from filterpy's own innovations."""
    from ident.health.bank import bank_evidence

    filters, u, y = _bank_on_noise(paper_spec, 8, 400,
                                   hypothesis_set(paper_spec.isolator.n_legs, 0.5, 0.85)[::4])
    e0 = reference_innovations(filters[0], u, y)
    l0 = np.linalg.inv(filters[0].s_chol)
    for block in (1, 3, 128, 4096):
        ll, sep = bank_evidence(filters, u, y, dof=4.0, block=block)
        for j, f in enumerate(filters):
            e = reference_innovations(f, u, y)
            d = l0 @ (e0 - e).T
            np.testing.assert_allclose(ll[:, j], log_likelihoods(f, e, 4.0), rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(sep[:, j], np.einsum("ij,ij->j", d, d), rtol=1e-8, atol=1e-9)


@pytest.mark.parametrize("cycles_per_sample", [0.02, 0.1, 0.2, 0.3, 0.4])
def test_gyro_differentiator_is_exact_in_the_band(cycles_per_sample: float) -> None:
    """The angular acceleration of a sampled sine rate: within 0.5 % of the analytic derivative up to 0.4 × the
    rate (a central difference gives sin(2πf dt)/(2πf dt), 0.23 at 0.4); its ends are the central difference."""
    dt = 0.01
    t = np.arange(2000) * dt
    w = 2 * np.pi * cycles_per_sample / dt
    rate = np.column_stack([np.sin(w * t + 0.3), np.cos(w * t)])
    d = differentiate(rate, dt)
    truth = w * np.column_stack([np.cos(w * t + 0.3), -np.sin(w * t)])
    inner = slice(EDGE_SAMPLES, -EDGE_SAMPLES)
    assert np.abs(d[inner] - truth[inner]).max() <= 0.005 * w
    if cycles_per_sample >= 0.2:  # the central difference is far off there
        assert np.abs(np.gradient(rate, dt, axis=0)[inner] - truth[inner]).max() > 0.1 * w
    np.testing.assert_allclose(d[:3], np.gradient(rate, dt, axis=0)[:3])
    np.testing.assert_allclose(d[-3:], np.gradient(rate, dt, axis=0)[-3:])


@pytest.mark.parametrize("cycles_per_sample", [0.1, 0.2, 0.3])
def test_hold_equaliser_gives_a_first_order_hold_the_band_limited_answer(cycles_per_sample: float) -> None:
    """ẋ = −a x + u driven by a sampled sine, stepped exactly for a first-order hold.  Its steady amplitude is
    |Σ_m G(i(ω + mΩ)) sinc²((ω + mΩ) dt / 2π)| (G = 1/(s + a), Ω = 2π/dt: the hold's linear interpolant and
    its images); the equaliser multiplies it by 1/sinc²(f dt), so up to 0.2 × the rate the equalised answer
    is the band-limited one, |G(iω)|, within 1.5 % (the raw one is sinc² of it, 12 % low at 0.2)."""
    dt, a = 0.01, 20.0
    n = 4000
    t = np.arange(n) * dt
    w = 2 * np.pi * cycles_per_sample / dt
    u = np.sin(w * t)[:, None]
    dm = foh_discretise(np.array([[-a]]), np.array([[1.0]]), dt)
    m = np.arange(-200, 201)
    wm = w + m * 2 * np.pi / dt
    hold = abs(np.sum(np.sinc(wm * dt / (2 * np.pi)) ** 2 / (1j * wm + a)))
    amp = {}
    for name, drive in (("raw", u), ("equalised", equalise_hold(u))):
        x = np.zeros(n)
        for k in range(n - 1):
            x[k + 1] = dm.phi[0, 0] * x[k] + dm.b0[0, 0] * drive[k, 0] + dm.b1[0, 0] * drive[k + 1, 0]
        tail = x[n // 2:-EDGE_SAMPLES]  # steady state, clear of the equaliser's end
        amp[name] = float(np.sqrt(2.0) * tail.std())
    assert amp["raw"] == pytest.approx(hold, rel=0.005)
    assert amp["equalised"] == pytest.approx(hold / np.sinc(cycles_per_sample) ** 2, rel=0.005)
    band_limited = 1.0 / abs(1j * w + a)
    if cycles_per_sample <= 0.2:
        assert amp["equalised"] == pytest.approx(band_limited, rel=0.015)
    assert abs(amp["equalised"] - band_limited) < 0.3 * abs(amp["raw"] - band_limited)


def test_block_evidence_sums_filterpy_innovations_over_counted_samples(paper_spec: IsolatorSpec) -> None:
    """The diagnosis' evidence blocks: filterpy's own innovations, summed over each block's counted samples
    from ``first`` on, whatever the time blocks of the computation."""
    from ident.health.bank import bank_block_evidence

    filters, u, y = _bank_on_noise(paper_spec, 9, 1300, hypothesis_set(paper_spec.isolator.n_legs, 0.5, 0.85)[::6])
    counted = np.random.default_rng(2).random(1300) > 0.1
    errs = [reference_innovations(f, u, y) for f in filters]
    l0 = np.linalg.inv(filters[0].s_chol)
    first, per_block = 137, 50
    nb = (1300 - first) // per_block
    ll_want = np.zeros((nb, len(filters)))
    sep_want = np.zeros((nb, len(filters)))
    for j, (f, e) in enumerate(zip(filters, errs, strict=True)):
        ll = np.where(counted, log_likelihoods(f, e, 4.0), 0.0)
        d = l0 @ (errs[0] - e).T
        sep = np.where(counted, np.einsum("ij,ij->j", d, d), 0.0)
        for b in range(nb):
            s = slice(first + b * per_block, first + (b + 1) * per_block)
            ll_want[b, j], sep_want[b, j] = ll[s].sum(), sep[s].sum()
    for block in (50, 120, 4096):
        ll_got, sep_got = bank_block_evidence(filters, u, y, counted, first, per_block, 4.0, block=block)
        assert ll_got.shape == (nb, len(filters))
        np.testing.assert_allclose(ll_got, ll_want, rtol=1e-9, atol=1e-8)
        np.testing.assert_allclose(sep_got, sep_want, rtol=1e-8, atol=1e-8)
