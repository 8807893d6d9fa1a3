"""``estimate_modes``: the modal pipeline, and its result types.

See :mod:`ident.identification.modal` for which estimator gives the final numbers in which case.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import linear_sum_assignment

from ident.dof import DOF_NAMES
from ident.errors import NoModeFound
from ident.identification.frf.types import MeasuredFRF
from ident.identification.json_values import nan_to_none
from ident.identification.modal.lsfd import LsfdFit, lsfd, refine_poles
from ident.identification.modal.order import OrderSearch, automatic_diagram, fixed_order_diagram
from ident.identification.modal.peaks import PeakEstimate, peak_picking
from ident.identification.modal.plscf import PoleCluster, StabilizationDiagram
from ident.identification.modal.second_order import SecondOrderFit, second_order_fit
from ident.identification.modal.weights import noise_sigma
from ident.linalg import ComplexArray, FloatArray


@dataclass(frozen=True)
class IdentifiedMode:
    """One identified mode.

    Attributes
    ----------
    dof : str
        Dominant DOF of the shape (unique within an estimate; Hungarian assignment).
    damped_hz, undamped_hz : float
        f_d = Im λ/2π and f_n = |λ|/2π (Hz).
    damping_ratio : float
        ζ = −Re λ/|λ|.
    eigenvalue : complex
        λ (rad/s).
    shape : (n_out,) complex array
        Mode shape over the output DOFs, dominant entry 1.
    std_damped_hz, std_undamped_hz, std_damping : float
        Standard deviations from the Gauss–Newton covariance of the fit that gave the pole (the
        structured second-order fit, or the pole refinement); NaN when not estimated (``refine=False``).
    std_shape : (n_out,) array
        Standard deviation of |shape| entries over the stable orders (LSFD repeated at each order's
        pole); NaN when not estimated (structured fit, or a pole stable in one order only).
    multiplicity : int
        Number of coincident poles in its cluster (2 for a repeated pair).
    n_orders : int
        Orders in which the pole was stable in the pLSCF diagram (structured fit: those of the pLSCF
        cluster within 5 % of the pole, 0 when there is none).
    """

    dof: str
    damped_hz: float
    undamped_hz: float
    damping_ratio: float
    eigenvalue: complex
    shape: ComplexArray
    std_damped_hz: float
    std_undamped_hz: float
    std_damping: float
    std_shape: FloatArray
    multiplicity: int
    n_orders: int

    def to_json(self) -> dict[str, object]:
        """Plain dict (shape as magnitudes signed by the real part's sign relative to the dominant;
        unknown numbers as None)."""
        return nan_to_none({"dof": self.dof, "damped_hz": self.damped_hz, "undamped_hz": self.undamped_hz,
                            "damping_ratio": self.damping_ratio, "shape": real_shape(self.shape).tolist(),
                            "std_damped_hz": self.std_damped_hz, "std_damping": self.std_damping,
                            "multiplicity": self.multiplicity})


def real_shape(shape: ComplexArray) -> FloatArray:
    """Real-valued normal-mode approximation: |ψ_j| signed by cos of its phase relative to the dominant."""
    dom = int(np.argmax(np.abs(shape)))
    rel = shape / shape[dom]
    return np.asarray(np.abs(rel) * np.sign(np.where(np.abs(rel.real) > 0, rel.real, 1.0)), float)


@dataclass(frozen=True)
class ModalEstimate:
    """Result of :func:`estimate_modes`.

    Attributes
    ----------
    modes : tuple of IdentifiedMode
        Ascending in damped frequency.
    diagram : StabilizationDiagram
        pLSCF poles of every order with their stability labels.
    clusters : tuple of PoleCluster
        The physical poles selected from the diagram.
    fit : LsfdFit
        LSFD residues at the final poles.
    frf : MeasuredFRF
        The data (band-limited) the estimate was made from.
    peaks : tuple of PeakEstimate
        CMIF peak-picking cross-check.
    structured : SecondOrderFit or None
        The structured second-order fit when it gave the modes (full 6×6 matrix, ``refine``).
    search : OrderSearch or None
        The pLSCF order search (orders tried, weighting, whether the diagram settled).
    """

    modes: tuple[IdentifiedMode, ...]
    diagram: StabilizationDiagram
    clusters: tuple[PoleCluster, ...]
    fit: LsfdFit
    frf: MeasuredFRF
    peaks: tuple[PeakEstimate, ...]
    structured: SecondOrderFit | None = None
    search: OrderSearch | None = None

    @property
    def estimator(self) -> str:
        """Which estimator gave the reported numbers."""
        if self.structured is not None:
            return "structured second-order fit"
        if np.all(np.isnan([m.std_damped_hz for m in self.modes])):
            return "pLSCF poles, LSFD shapes"
        return "pLSCF poles refined by nonlinear least squares, LSFD shapes"

    def by_dof(self, dof: str) -> IdentifiedMode:
        """The mode labelled ``dof``."""
        for m in self.modes:
            if m.dof == dof:
                return m
        raise KeyError(dof)

    def synthesized(self) -> ComplexArray:
        """Synthesis on the data's lines (n_freq, n_out, n_in): structured model if fitted, else LSFD."""
        if self.structured is not None:
            return self.structured.synthesize(self.frf.frequencies_hz)
        return self.fit.synthesize(self.frf.frequencies_hz)

    def to_json(self) -> dict[str, object]:
        """``{"modes": [...]}`` ascending (unknown numbers as None)."""
        return {"modes": [m.to_json() for m in self.modes]}


def _groups_for_lsfd(lams: ComplexArray, merge: float) -> list[list[int]]:
    """Indices of poles merged for the LSFD (|Δλ| < merge·|Re λ|), in ascending ω_d."""
    order = np.argsort(lams.imag)
    groups: list[list[int]] = []
    for i in order:
        if groups and abs(lams[i] - lams[groups[-1][0]]) < merge * abs(lams[i].real):
            groups[-1].append(int(i))
        else:
            groups.append([int(i)])
    return groups


def _shapes_from_participation(res: ComplexArray, parts: Sequence[ComplexArray]) -> list[ComplexArray]:
    """Shapes of the poles of one LSFD group from its residue matrix and their participation vectors.

    For a rank-one residue R = ψ lᵀ, ψ ∝ R l̄: projecting on the participation vector keeps only the
    inputs that excite the mode (a missed or out-of-band mode that leaks into other residues then
    hardly shows).  For m > 1 coincident poles the DOF-aligned basis of span{R l̄_i} is used, paired
    with the poles by overlap.
    """
    cand = []
    for v in parts:
        a, b = res @ np.conj(v), res @ v
        cand.append(a if np.linalg.norm(a) >= np.linalg.norm(b) else b)
    if len(parts) == 1:
        return [_normalise(cand[0])]
    span, _ = np.linalg.qr(np.column_stack(cand))
    proj = span @ np.conj(span).T
    chosen = sorted(np.argsort(-np.real(np.diag(proj)))[: len(parts)].tolist())
    basis = [proj[:, j] for j in chosen]
    cost = np.array([[abs(np.vdot(c, b)) / (np.linalg.norm(c) * np.linalg.norm(b) + 1e-300) for b in basis]
                     for c in cand])
    rows, cols = linear_sum_assignment(-cost)
    out: list[ComplexArray] = [np.zeros(0, complex)] * len(parts)
    for r, c in zip(rows, cols, strict=True):
        out[r] = _normalise(basis[c])
    return out


def _normalise(shape: ComplexArray) -> ComplexArray:
    return shape / shape[int(np.argmax(np.abs(shape)))]


def _assign_labels(shapes: list[ComplexArray], outputs: Sequence[str],
                   weights: FloatArray | None) -> list[str]:
    w = np.ones(len(outputs)) if weights is None else np.asarray(weights, float)
    share = np.array([np.abs(s) ** 2 * w / np.sum(np.abs(s) ** 2 * w) for s in shapes])
    labels = [""] * len(shapes)
    if len(shapes) <= len(outputs):
        rows, cols = linear_sum_assignment(-share)
        for r, c in zip(rows, cols, strict=True):
            labels[r] = outputs[c]
    else:
        labels = [outputs[int(np.argmax(s))] for s in share]
    return labels


def no_mode_reason(data: MeasuredFRF, search: OrderSearch) -> str:
    """One line: why no physical pole was found (band, orders tried, noise or coherence, what to try)."""
    lo, hi = float(data.frequencies_hz.min()), float(data.frequencies_hz.max())
    level = np.abs(data.matrix)
    snr = float(np.median(level / np.maximum(noise_sigma(data), 1e-300 * level.max())))
    quality = f"median line SNR {snr:.3g}"
    if data.coherence is not None and np.isfinite(data.coherence).any():
        quality += f", median coherence {float(np.nanmedian(data.coherence)):.2f}"
    orders = "/".join(str(o) for o in search.max_orders)
    hint = ("try --band around the resonances or a higher --max-order" if search.automatic
            else "try without --max-order (automatic order) or with --band around the resonances")
    return (f"modal: no stable pole found in the band {lo:.4g}–{hi:.4g} Hz ({data.matrix.shape[0]} lines, "
            f"{len(data.outputs)}×{len(data.inputs)}; pLSCF up to order {orders} "
            f"with {search.weighting} weights; {quality}); {hint}")


def estimate_modes(frf: MeasuredFRF, *, band_hz: tuple[float, float] | None = None, max_order: int | None = None,
                   min_order: int = 2, min_fraction: float = 0.5, label_weights: FloatArray | None = None,
                   merge: float = 0.1, freq_tol: float = 0.01, damping_tol: float = 0.05,
                   mac_tol: float = 0.95, refine: bool = True) -> ModalEstimate:
    """Identify the modes in ``frf``.

    pLSCF stabilization diagram and physical poles first; then, for a full 6×6 transmissibility
    (``refine``), the structured second-order fit gives the modes, otherwise the pLSCF poles (refined
    when ``refine``) with LSFD shapes — see :mod:`ident.identification.modal`.

    Parameters
    ----------
    frf
        Measured FRF matrix (transmissibility).  Masked elements (``frf.valid``: coherence below the
        threshold, lines a lost stretch of a recording took) have weight 0 in every fit, and lines
        with no kept element are dropped.
    band_hz
        Analysis band (Hz); default all lines.
    max_order, min_order
        pLSCF order range; ``max_order`` None (default): automatic, grown until the stabilization
        diagram has settled (:mod:`~ident.identification.modal.order`).
    min_fraction
        A physical pole must be stable in at least this fraction of the orders.
    label_weights : (n_out,) array
        DOF weights for the dominant-DOF labelling (e.g. the mass-matrix diagonal); default equal.
    merge
        Poles closer than ``merge``·|Re λ| share one residue matrix in the LSFD (repeated poles).
    freq_tol, damping_tol, mac_tol
        Stability tolerances.
    refine
        Full 6×6 matrix: take the modes from the structured second-order fit
        (:func:`~ident.identification.modal.second_order.second_order_fit`); otherwise refine the
        selected poles by weighted nonlinear least squares
        (:func:`~ident.identification.modal.lsfd.refine_poles`).  False: pLSCF poles as selected.
    """
    data = (frf.band(*band_hz) if band_hz is not None else frf).kept_lines()  # masked lines feed nothing
    tol = (freq_tol, damping_tol, mac_tol)
    if max_order is None:
        diagram, clusters, search = automatic_diagram(data, min_order, min_fraction, tol)
    else:
        diagram, clusters, search = fixed_order_diagram(data, max_order, min_order, min_fraction, tol)
    if not clusters:
        raise NoModeFound(no_mode_reason(data, search))
    lams = np.concatenate([c.eigenvalues for c in clusters])
    parts = [p for c in clusters for p in c.participation]
    full = data.matrix.shape[1:] == (6, 6) and data.outputs == DOF_NAMES and data.inputs == DOF_NAMES
    if refine and full:
        return replace(_structured_estimate(data, diagram, clusters, label_weights), search=search)
    groups = _groups_for_lsfd(lams, merge)
    lo_hz, hi_hz = float(data.frequencies_hz.min()), float(data.frequencies_hz.max())
    # The refinement weights the data as the diagram kept did: uniformly when the diagram did (the
    # data-derived noise weights would down-weight sharp resonance peaks), else by the noise level.
    refine_w = np.ones(data.matrix.shape) if search.weighting == "uniform" else None
    # Refine the distinct poles; drop those that leave the band, exceed critical damping or merge.
    while True:
        distinct = np.array([np.mean(lams[g]) for g in groups])
        refined = refine_poles(data, distinct, refine_w) if refine else None
        new = refined.eigenvalues if refined is not None else distinct
        fd = new.imag / (2 * np.pi)
        zeta = -new.real / np.abs(new)
        bad = [gi for gi in range(len(groups)) if not (lo_hz <= fd[gi] <= hi_hz and 0 < zeta[gi] < 1)]
        for a in range(len(groups)):
            for b in range(a + 1, len(groups)):
                if a not in bad and b not in bad and abs(new[a] - new[b]) < merge * abs(new[a].real):
                    bad.append(b)
        if not bad:
            break
        groups = [g for gi, g in enumerate(groups) if gi not in bad]
        if not groups:
            raise NoModeFound("modal: no physical pole left after refinement")
    std_re = refined.std_real if refined is not None else np.full(len(groups), np.nan)
    std_im = refined.std_imag if refined is not None else np.full(len(groups), np.nan)
    fit = lsfd(data, new)
    pole_of = np.empty(lams.size, int)
    for gi, g in enumerate(groups):
        pole_of[g] = gi
    kept = [i for g in groups for i in g]
    shapes_all: list[ComplexArray] = []
    for gi, g in enumerate(groups):
        shapes_all += _shapes_from_participation(fit.residues[gi], [parts[i] for i in g])
    labels = _assign_labels(shapes_all, data.outputs, label_weights)
    cluster_of = np.concatenate([[ci] * c.multiplicity for ci, c in enumerate(clusters)])
    modes = []
    for k, i in enumerate(kept):
        gi = pole_of[i]
        lam = complex(new[gi])
        wn = abs(lam)
        # First-order propagation of the pole covariance to f_d, f_n and ζ.
        d_fn = np.hypot(lam.real * std_re[gi], lam.imag * std_im[gi]) / wn / (2 * np.pi)
        d_z = np.hypot((lam.imag**2 / wn**3) * std_re[gi], (lam.real * lam.imag / wn**3) * std_im[gi])
        c = clusters[int(cluster_of[i])]
        modes.append(IdentifiedMode(
            dof=labels[k], damped_hz=lam.imag / (2 * np.pi), undamped_hz=wn / (2 * np.pi),
            damping_ratio=-lam.real / wn, eigenvalue=lam, shape=shapes_all[k],
            std_damped_hz=float(std_im[gi] / (2 * np.pi)), std_undamped_hz=float(d_fn),
            std_damping=float(d_z), std_shape=_shape_spread(data, groups, c, shapes_all[k]),
            multiplicity=len(groups[gi]), n_orders=c.n_orders))
    modes.sort(key=lambda m: m.damped_hz)
    return ModalEstimate(tuple(modes), diagram, tuple(clusters), fit, data, tuple(peak_picking(data)),
                         search=search)


def _structured_estimate(data: MeasuredFRF, diagram: StabilizationDiagram, clusters: list[PoleCluster],
                         label_weights: FloatArray | None) -> ModalEstimate:
    """Modes from the structured second-order refinement, cross-checked against the pLSCF clusters."""
    so = second_order_fit(data)
    lam = so.eigenvalues
    shapes = [_normalise(so.shapes[:, k]) for k in range(lam.size)]
    labels = _assign_labels(shapes, data.outputs, label_weights)
    plscf_poles = np.concatenate([c.eigenvalues for c in clusters])
    n_orders = [c.n_orders for c in clusters for _ in range(c.multiplicity)]
    modes = []
    fit = lsfd(data, lam)
    for k in range(lam.size):
        lk = complex(lam[k])
        wn = abs(lk)
        dist = np.abs(plscf_poles - lk) / wn
        j = int(np.argmin(dist))
        d_fn = np.hypot(lk.real * so.std_real[k], lk.imag * so.std_imag[k]) / wn / (2 * np.pi)
        d_z = np.hypot((lk.imag**2 / wn**3) * so.std_real[k], (lk.real * lk.imag / wn**3) * so.std_imag[k])
        modes.append(IdentifiedMode(
            dof=labels[k], damped_hz=lk.imag / (2 * np.pi), undamped_hz=wn / (2 * np.pi),
            damping_ratio=-lk.real / wn, eigenvalue=lk, shape=shapes[k],
            std_damped_hz=float(so.std_imag[k] / (2 * np.pi)), std_undamped_hz=float(d_fn),
            std_damping=float(d_z), std_shape=np.full(6, np.nan),
            multiplicity=int(np.count_nonzero(np.abs(lam - lk) < 0.1 * abs(lk.real))),
            n_orders=n_orders[j] if dist[j] < 0.05 else 0))
    modes.sort(key=lambda m: m.damped_hz)
    return ModalEstimate(tuple(modes), diagram, tuple(clusters), fit, data, tuple(peak_picking(data)),
                         structured=so)


def _shape_spread(frf: MeasuredFRF, groups: list[list[int]], cluster: PoleCluster,
                  shape: ComplexArray) -> FloatArray:
    """Spread of |shape| entries when the LSFD is repeated at each stable order's pole of the cluster."""
    mags = []
    for lam_o in cluster.per_order.values():
        fit = lsfd(frf, np.array([np.mean(lam_o)]), lower=True, upper=True)
        u = np.linalg.svd(fit.residues[0])[0]
        best = max(range(min(u.shape[1], len(lam_o))), key=lambda j: abs(np.vdot(u[:, j], shape)))
        mags.append(np.abs(_normalise(u[:, best])))
    return np.std(np.array(mags), axis=0) if len(mags) > 1 else np.full(shape.size, np.nan)
