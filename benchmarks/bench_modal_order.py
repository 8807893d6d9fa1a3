"""Automatic pLSCF order search against the fixed-order run, on the 6×6 campaign matrix."""

from __future__ import annotations

import numpy as np

from benchmarks.framework import BenchmarkResult, best_time
from ident.identification.comparison import model_transmissibility_at_payload_centre
from ident.identification.frf.types import MeasuredFRF
from ident.identification.modal.estimate import estimate_modes
from ident.model.isolator_file import load_isolator


def _campaign_matrix() -> MeasuredFRF:
    f = np.linspace(0.5, 60.0, 600)
    h = model_transmissibility_at_payload_centre(load_isolator().isolator, "rigid-body", f)
    rng = np.random.default_rng(4)
    h = h * (1 + 0.01 * (rng.standard_normal(h.shape) + 1j * rng.standard_normal(h.shape)) / np.sqrt(2))
    return MeasuredFRF(f, h)


def run() -> list[BenchmarkResult]:
    """Automatic order search (figure) against the fixed order 24 (baseline), same run, same data.

    Target: the search costs at most twice the fixed-order run (ratio baseline/figure ≥ 0.5).
    """
    frf = _campaign_matrix()
    fixed = best_time(lambda: estimate_modes(frf, max_order=24), repeat=3)
    auto = best_time(lambda: estimate_modes(frf), repeat=3)
    return [BenchmarkResult("modal order search, 6×6 campaign matrix", auto, fixed, "s", fixed / auto, 0.5, False,
                            "automatic pLSCF order search vs fixed max_order=24")]
