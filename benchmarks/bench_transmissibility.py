"""H(ω) for 10 000 frequencies: the project's bulk evaluation against a per-frequency solve loop."""

from __future__ import annotations

from functools import partial

import numpy as np

from benchmarks.framework import BenchmarkResult, best_time, time_ratio
from ident.model.formulation import system_matrices
from ident.model.isolator_file import load_isolator
from ident.model.transmissibility import paper_band_hz, transmissibility_response


def _solve_loop(mass: np.ndarray, stiffness: np.ndarray, damping: np.ndarray, freqs: np.ndarray) -> np.ndarray:
    out = np.empty((freqs.size, 6, 6), dtype=complex)
    for i, f in enumerate(freqs):
        w = 2 * np.pi * f
        rhs = 1j * w * damping + stiffness
        out[i] = np.linalg.solve(-w * w * mass + rhs, rhs)
    return out


def run() -> list[BenchmarkResult]:
    spec = load_isolator()
    results = []
    freqs = paper_band_hz(10_000)
    for form in ("rigid-body", "paper"):
        sm = system_matrices(spec.isolator, form)
        fast = transmissibility_response(sm, freqs).matrix
        slow = _solve_loop(sm.mass, sm.stiffness, sm.damping, freqs)
        err = float(np.abs(fast - slow).max() / np.abs(slow).max())
        t_fast = best_time(partial(transmissibility_response, sm, freqs), repeat=30)
        t_slow = best_time(partial(_solve_loop, sm.mass, sm.stiffness, sm.damping, freqs), repeat=5)
        results.append(time_ratio(f"transmissibility 10k freqs ({form})", t_fast, t_slow, 20.0,
                                  note=f"max rel. difference {err:.1e}"))
    return results
