"""Automatic pLSCF model order: the order range grows until the stabilization diagram has settled.

Start
    p₀ = ⌈24·√(6/n_in)⌉ (24 for six inputs, 59 for one: the poles per order, p·n_in, grow with the
    inputs), bounded by the lines available, p·n_in ≤ (n_freq − 2)/2.
Settled
    The physical poles selected from orders ``min_order`` … P equal (same count, natural frequencies
    within 1 %) those selected from ``min_order`` … ⌈0.7 P⌉ of the same diagram, so a settled range
    costs one pLSCF run.  Otherwise P grows by 1.5 up to 2 p₀ (or the line bound).
Weighting and basis
    Full 6×6 DOF matrix: relative-error weights first (each output row divided by its level), then
    uniform; any other shape: uniform first (plain PolyMAX, which follows the resonance peaks and is not
    pulled by a noisy roll-off), relative last.  In both, uniform weights with the z-domain Nyquist
    frequency at twice the band top (``nyquist_factor`` 2 of :func:`~ident.identification.modal.plscf.plscf`),
    for a heavily damped mode whose natural frequency lies near or above the band top (the isolator's
    Rz, ζ ≈ 0.85, on a sweep that stops at 30 Hz).  The first variant whose diagram gives physical poles
    is kept.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ident.dof import DOF_NAMES
from ident.identification.frf.types import MeasuredFRF
from ident.identification.modal.plscf import (
    PoleCluster,
    StabilizationDiagram,
    label_stability,
    plscf,
    select_physical_poles,
)
from ident.linalg import FloatArray


@dataclass(frozen=True)
class OrderSearch:
    """What the order search did.

    Attributes
    ----------
    max_orders : tuple of int
        Highest order P of each pLSCF run, in the order tried.
    weighting : str
        ``"relative"`` or ``"uniform"``: the weighting of the diagram kept.
    nyquist_factor : float
        The z-domain basis of the diagram kept (1: band top at Nyquist).
    settled : bool
        Whether the kept diagram had settled (False: the last diagram with poles was kept).
    automatic : bool
        False when the order was fixed by the caller (``max_order``).
    """

    max_orders: tuple[int, ...]
    weighting: str
    settled: bool
    automatic: bool = True
    nyquist_factor: float = 1.0


def relative_weights(frf: MeasuredFRF) -> FloatArray:
    """Per-line, per-output weights 1/max(‖H[f, o, :]‖, 10⁻³ max), shape (n_freq, n_out)."""
    norms = np.linalg.norm(frf.matrix, axis=2)
    return np.asarray(1.0 / np.maximum(norms, 1e-3 * float(norms.max())), float)


def is_full_dof_matrix(frf: MeasuredFRF) -> bool:
    """All six isolator DOFs as outputs and inputs, in DOF order."""
    return frf.outputs == DOF_NAMES and frf.inputs == DOF_NAMES


def start_order(n_in: int, n_freq: int) -> tuple[int, int]:
    """(p₀, cap) of the automatic search for ``n_in`` inputs on ``n_freq`` lines."""
    bound = max(2, (n_freq - 2) // (2 * n_in))
    p0 = min(math.ceil(24 * math.sqrt(6 / n_in)), bound)
    return p0, max(p0, min(2 * p0, bound))


def _diagram(frf: MeasuredFRF, orders: list[int], weights: FloatArray | None, tol: tuple[float, float, float],
             nyquist_factor: float = 1.0) -> StabilizationDiagram:
    ops = plscf(frf, orders, weights, nyquist_factor)
    labels = label_stability(ops, *tol)
    band = (float(frf.frequencies_hz.min()), float(frf.frequencies_hz.max()))
    return StabilizationDiagram(tuple(ops), tuple(labels), band, *tol)


def _truncated(diagram: StabilizationDiagram, top: int) -> StabilizationDiagram:
    keep = [k for k, op in enumerate(diagram.orders) if op.order <= top]
    return StabilizationDiagram(tuple(diagram.orders[k] for k in keep), tuple(diagram.labels[k] for k in keep),
                                diagram.band_hz, diagram.freq_tol, diagram.damping_tol, diagram.mac_tol)


def _same(a: list[PoleCluster], b: list[PoleCluster]) -> bool:
    if len(a) != len(b) or [c.multiplicity for c in a] != [c.multiplicity for c in b]:
        return False
    fa = np.array([abs(c.eigenvalues[0]) for c in a])
    fb = np.array([abs(c.eigenvalues[0]) for c in b])
    return bool(np.all(np.abs(fa - fb) <= 0.01 * fa))


def fixed_order_diagram(frf: MeasuredFRF, max_order: int, min_order: int, min_fraction: float,
                        tol: tuple[float, float, float]
                        ) -> tuple[StabilizationDiagram, list[PoleCluster], OrderSearch]:
    """One diagram over ``min_order`` … ``max_order``, relative weights (the caller's override)."""
    d = _diagram(frf, list(range(min_order, max_order + 1)), relative_weights(frf), tol)
    return d, select_physical_poles(d, min_fraction), OrderSearch((max_order,), "relative", True, False)


def automatic_diagram(frf: MeasuredFRF, min_order: int, min_fraction: float, tol: tuple[float, float, float]
                      ) -> tuple[StabilizationDiagram, list[PoleCluster], OrderSearch]:
    """Grow the order range until the selected physical poles have settled (see the module docstring).

    Returns
    -------
    (diagram, clusters, search): the diagram kept, its physical poles (empty when none was found with
    any weighting or order) and the record of the search.
    """
    nf, _, ni = frf.matrix.shape
    p0, cap = start_order(ni, nf)
    tried: list[int] = []
    variants = ([("relative", 1.0), ("uniform", 1.0), ("uniform", 2.0)] if is_full_dof_matrix(frf)
                else [("uniform", 1.0), ("uniform", 2.0), ("relative", 1.0)])
    fallback: tuple[StabilizationDiagram, list[PoleCluster], str, float] | None = None
    last: tuple[StabilizationDiagram, str, float] | None = None
    for weighting, nyq in variants:
        w = relative_weights(frf) if weighting == "relative" else None
        top = max(p0, min_order + 2)
        while True:
            tried.append(top)
            d = _diagram(frf, list(range(min_order, top + 1)), w, tol, nyq)
            clusters = select_physical_poles(d, min_fraction)
            last = (d, weighting, nyq)
            if clusters:
                fallback = (d, clusters, weighting, nyq)
                early = select_physical_poles(_truncated(d, math.ceil(0.7 * top)), min_fraction)
                if _same(clusters, early):
                    return d, clusters, OrderSearch(tuple(tried), weighting, True, True, nyq)
            if top >= cap:
                break
            top = min(cap, math.ceil(1.5 * top))
        if fallback is not None:
            d, clusters, weighting, nyq = fallback
            return d, clusters, OrderSearch(tuple(tried), weighting, False, True, nyq)
    assert last is not None
    return last[0], [], OrderSearch(tuple(tried), last[1], False, True, last[2])
