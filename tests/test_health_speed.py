"""The fast paths of the health replay give what the plain computations give.

* the stacked bank (:func:`ident.health.bank.bank_evidence`, every filter's drive and output in one product per
  block) against each filter run alone through its state-space recursion (:func:`ident.health.bank.innovations`,
  no modal form), to 1e-10 of scale, for several block sizes;
* the evidence pieces of a long flight computed on two threads against one thread (the same numbers);
* the forward recursion (on probabilities) against the plain log-space formula written out here, to 1e-12.
"""

from __future__ import annotations

import numpy as np
import pytest

from bench.sim.flight import FlightSimConfig, simulate_flight
from ident.health.bank import bank_evidence, hypothesis_set, innovations, log_likelihoods, stacked_forms, steady_filter
from ident.health.diagnosis import default_noise
from ident.health.posterior import SwitchingPrior, forward
from ident.model.isolator_file import IsolatorSpec


def test_stacked_bank_equals_each_filter_alone(paper_spec: IsolatorSpec) -> None:
    iso = paper_spec.isolator
    rng = np.random.default_rng(11)
    n = 3000
    u = rng.standard_normal((n, 6))
    y = rng.standard_normal((n, 6)) * 0.1
    filters = [steady_filter(iso, h, "rigid-body", 1 / 200, default_noise())
               for h in hypothesis_set(iso.n_legs, 0.5, 0.85)[::3]]
    errs = [innovations(f, u, y) for f in filters]  # state-space recursion, filter by filter
    want_ll = np.column_stack([log_likelihoods(f, e, 4.0) for f, e in zip(filters, errs, strict=True)])
    l0 = np.linalg.inv(filters[0].s_chol)
    want_sep = np.column_stack([np.einsum("ij,ij->j", d, d) for d in (l0 @ (errs[0] - e).T for e in errs)])
    stacked = stacked_forms(filters)
    for block in (1, 7, 1000, 4096, 5000):
        ll, sep = bank_evidence(filters, u, y, dof=4.0, block=block, stacked=stacked)
        assert np.abs(ll - want_ll).max() <= 1e-10 * np.abs(want_ll).max()
        assert np.abs(sep - want_sep).max() <= 1e-10 * np.abs(want_sep).max()
    assert not np.any(sep[:, 0])  # the reference against itself


def test_stacked_forms_need_filters_of_one_size(paper_spec: IsolatorSpec) -> None:
    f = steady_filter(paper_spec.isolator, hypothesis_set(paper_spec.isolator.n_legs)[0], "rigid-body", 1 / 200,
                      default_noise())
    sf = stacked_forms([f, f])
    assert sf.drive.shape == (24, 18) and sf.out_map.shape == (2, 12, 12) and sf.linv.shape == (12, 6)
    np.testing.assert_allclose(sf.to_ref[1], np.eye(6), atol=1e-12)


def test_evidence_pieces_on_two_threads_equal_one(paper_spec: IsolatorSpec, monkeypatch: pytest.MonkeyPatch) -> None:
    import ident.health.diagnosis as diag
    from bench.faults import LegFault
    from ident.health.motion import align_imus, motion_channels
    from ident.model.formulation import system_matrices
    from procedures.flight_file import analysis_band, load_flight
    from procedures.flight_replay import bank_for

    flight = load_flight()
    sim = simulate_flight(paper_spec, FlightSimConfig(duration_s=70, seed=4,
                                                      faults=(LegFault.stiffness_fault(2, 0.0, 30.0),)))
    parts = [(t.stamp_s, t.accel, t.gyro) for t in (sim.base, sim.payload)]
    aligned = align_imus(*parts[0], *parts[1])
    sm = system_matrices(flight.spec.isolator, flight.formulation)
    motion = motion_channels(aligned, flight.geometry["base"], flight.geometry["payload"],
                             flight.spec.isolator.layout.height, sm.reference_point,
                             analysis_band(flight.health.band_hz, aligned.rate_hz))
    monkeypatch.setattr(diag, "CHUNK_S", 20)  # four pieces
    bank = bank_for(flight, aligned.rate_hz)
    one = diag.diagnose(motion, flight.spec.isolator, flight.health, bank, threads=1)
    two = diag.diagnose(motion, flight.spec.isolator, flight.health, bank, threads=2)
    assert np.array_equal(one.block_loglik, two.block_loglik) and np.array_equal(one.posterior, two.posterior)
    assert one.events == two.events and one.final.leg == 2 and one.final.state == "leg_broken"


def _plain_forward(ll_raw: np.ndarray, prior: SwitchingPrior) -> np.ndarray:
    """The HMM forward recursion in log space, written out sample by sample."""
    b, h = ll_raw.shape
    stay = np.log1p(-prior.switch_probability)
    move = np.log(prior.switch_probability / (h - 1))
    ll = prior.tempering * ll_raw
    ll = np.maximum(ll - ll.max(axis=1, keepdims=True), -prior.max_block_evidence)
    la = prior.initial_log(h)
    out = np.empty((b, h))
    for i in range(b):
        pred = la if i == 0 else np.logaddexp(stay + la, move + np.log(np.maximum(-np.expm1(la), 1e-300)))
        la = pred + ll[i]
        top = la.max()
        la = la - (top + np.log(np.exp(la - top).sum()))
        out[i] = np.exp(la)
    return out


def test_forward_equals_the_plain_log_space_recursion() -> None:
    rng = np.random.default_rng(3)
    ll = rng.standard_normal((600, 9)) * 30.0
    ll[200:, 4] += 40.0  # a change of state
    prior = SwitchingPrior()
    post, _ = forward(ll, prior)
    want = _plain_forward(ll, prior)
    assert want.min() < 1e-9  # probabilities far from 0.5 too
    np.testing.assert_allclose(post, want, rtol=1e-12, atol=0)
    assert np.argmax(post[-1]) == 4
