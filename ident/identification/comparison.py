"""Test against the model: the paper's Table 3 comparison for both formulations, MAC, FRF residual.

Which formulation fits better is decided by two stated metrics, each computed for both:

``freq_rms``
    RMS over the six modes of the relative damped-frequency error (f_meas − f_model)/f_model, modes
    matched by DOF label.
``frf_residual_db``
    Weighted RMS over the measured lines and elements of 20 log10 ((|H_meas| + ε_j)/(|H_model| + ε_j)),
    weights |H_meas|/(|H_meas| + ε_j), ε_j = 1 % of column j's largest measured |H| (elements far
    below their column's level count little and cannot blow up), both matrices about the payload
    centre (the paper model, written about the CoM, is moved there).

``frf_chi2``
    Mean over lines and elements of |H_meas − H_model|²/σ², σ the measurement noise of each line and
    element estimated from the data (:func:`ident.identification.modal.weights.noise_sigma`, dense
    lines only, ≥ 200): about 1 for a model that explains the data to within their noise.

The verdict ranks by ``frf_chi2`` when available, else ``frf_residual_db`` when an FRF is available
(both use all the data), else ``freq_rms``; "by how much" is the ratio of the two formulations'
metrics (worse / better).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ident.dof import DOF_NAMES
from ident.identification.frf.types import MeasuredFRF
from ident.identification.json_values import nan_to_none
from ident.identification.modal.estimate import ModalEstimate
from ident.identification.modal.mac import mac_matrix
from ident.identification.modal.weights import noise_sigma
from ident.kinematics import shift_matrix
from ident.linalg import ComplexArray, FloatArray
from ident.model.formulation import FORMULATIONS, system_matrices
from ident.model.isolator import Isolator
from ident.model.modes import modal_analysis
from ident.model.transmissibility import transmissibility_direct


@dataclass(frozen=True)
class ComparisonRow:
    """One row of the Table 3-style comparison.

    Attributes
    ----------
    dof : str
    model_hz : float
        Model damped frequency (Hz).
    measured_hz : float
        Identified damped frequency (Hz); NaN when the mode was not identified.
    relative_error : float
        (measured − model)/model.
    model_damping, measured_damping : float
    """

    dof: str
    model_hz: float
    measured_hz: float
    relative_error: float
    model_damping: float
    measured_damping: float


@dataclass(frozen=True)
class FormulationComparison:
    """Comparison of the measurement with one formulation.

    Attributes
    ----------
    formulation : str
    rows : tuple of ComparisonRow
        In DOF order Tx … Rz.
    mac : (n_measured, 6) array
        MAC between measured shapes (rows, ascending frequency) and model shapes (columns, DOF order),
        both about the payload centre.
    freq_rms : float
    frf_residual_db : float or None
    frf_chi2 : float or None
    """

    formulation: str
    rows: tuple[ComparisonRow, ...]
    mac: FloatArray
    freq_rms: float
    frf_residual_db: float | None
    frf_chi2: float | None = None


@dataclass(frozen=True)
class ModelComparison:
    """Both formulations against one measurement, and the verdict.

    Attributes
    ----------
    results : dict[str, FormulationComparison]
    better : str
        Formulation that fits better.
    metric : str
        ``"frf_residual_db"`` or ``"freq_rms"``.
    factor : float
        Worse metric / better metric (≥ 1).
    """

    results: dict[str, FormulationComparison]
    better: str
    metric: str
    factor: float

    def table(self) -> str:
        """Plain-text table: direction, model, measured, relative error, for both formulations."""
        lines = []
        for name, res in self.results.items():
            lines.append(f"{name} formulation")
            lines.append(f"{'DOF':<5}{'model Hz':>10}{'measured Hz':>13}{'rel. error':>12}"
                         f"{'model ζ':>9}{'meas. ζ':>9}")
            for r in res.rows:
                lines.append(f"{r.dof:<5}{r.model_hz:>10.3f}{r.measured_hz:>13.3f}{100 * r.relative_error:>11.2f}%"
                             f"{r.model_damping:>9.3f}{r.measured_damping:>9.3f}")
            frf = "n/a" if res.frf_residual_db is None else f"{res.frf_residual_db:.3f} dB"
            chi = "n/a" if res.frf_chi2 is None else f"{res.frf_chi2:.3g}"
            lines.append(f"RMS frequency error {100 * res.freq_rms:.2f} %, FRF log-magnitude residual {frf},"
                         f" FRF χ²/N {chi}")
            lines.append("")
        lines.append(f"better: {self.better} ({self.metric} smaller by a factor {self.factor:.2f})")
        return "\n".join(lines)

    def to_json(self) -> dict[str, object]:
        """Plain dict (unknown numbers, e.g. a mode not identified, as None)."""
        return nan_to_none({
            "better": self.better, "metric": self.metric, "factor": self.factor,
            "formulations": {
                name: {"freq_rms": r.freq_rms, "frf_residual_db": r.frf_residual_db, "frf_chi2": r.frf_chi2,
                       "mac": r.mac.tolist(),
                       "rows": [{"dof": x.dof, "model_hz": x.model_hz, "measured_hz": x.measured_hz,
                                 "relative_error": x.relative_error, "model_damping": x.model_damping,
                                 "measured_damping": x.measured_damping} for x in r.rows]}
                for name, r in self.results.items()}})


def model_transmissibility_at_payload_centre(isolator: Isolator, formulation: str,
                                             frequencies_hz: FloatArray) -> ComplexArray:
    """Model H (n_freq, 6, 6) with base and payload twists about the payload centre P0."""
    sm = system_matrices(isolator, formulation)
    h = transmissibility_direct(sm, frequencies_hz)
    ref = sm.reference_point
    if not np.any(ref):
        return h
    to_p = shift_matrix(ref, np.zeros(3))  # twist about ref → about P0
    to_ref = shift_matrix(np.zeros(3), ref)
    return np.asarray(to_p[None] @ h @ to_ref[None])


def model_shapes_at_payload_centre(isolator: Isolator, formulation: str) -> tuple[ComplexArray, object]:
    """Model mode shapes (6 DOF, 6 modes in DOF-label order) about P0, and the ModalResult."""
    sm = system_matrices(isolator, formulation)
    res = modal_analysis(sm)
    shapes = shift_matrix(sm.reference_point, np.zeros(3)) @ res.shapes()
    return shapes, res


def frf_residual_db(measured: MeasuredFRF, model: ComplexArray) -> float:
    """Weighted RMS of 20 log10 |H_meas/H_model| (dB), see the module docstring; masked elements weigh 0."""
    out_idx = [DOF_NAMES.index(d) for d in measured.outputs]
    in_idx = [DOF_NAMES.index(d) for d in measured.inputs]
    m = model[:, out_idx][:, :, in_idx]
    h = measured.matrix
    mag = np.abs(h)
    eps = 0.01 * mag.max(axis=(0, 1), keepdims=True)
    w = mag / (mag + eps) * measured.mask
    r = 20 * np.log10((mag + eps) / (np.abs(m) + eps))
    return float(np.sqrt(np.sum(w * r**2) / np.sum(w)))


def frf_chi2(measured: MeasuredFRF, model: ComplexArray) -> float | None:
    """Mean |H_meas − H_model|²/σ² over the unmasked elements, σ estimated from the data; None with fewer
    than 200 lines."""
    if measured.frequencies_hz.size < 200:
        return None
    out_idx = [DOF_NAMES.index(d) for d in measured.outputs]
    in_idx = [DOF_NAMES.index(d) for d in measured.inputs]
    m = model[:, out_idx][:, :, in_idx]
    col = np.abs(measured.matrix).max(axis=(0, 1), keepdims=True)
    sigma = np.maximum(noise_sigma(measured), 1e-4 * col)
    keep = measured.mask
    return float(np.mean((np.abs(measured.matrix - m) ** 2 / sigma**2)[keep])) if keep.any() else None


def compare_formulations(estimate: ModalEstimate, isolator: Isolator, frf: MeasuredFRF | None = None
                         ) -> ModelComparison:
    """Compare an identification with both model formulations.

    Parameters
    ----------
    estimate
        Identified modes (shapes about the payload centre).
    isolator
        The model isolator.
    frf
        The measured FRF for the log-magnitude residual (default: the estimate's data).
    """
    data = (frf if frf is not None else estimate.frf).kept_lines()  # masked lines feed nothing
    results: dict[str, FormulationComparison] = {}
    meas_shapes: ComplexArray = (np.column_stack([m.shape for m in estimate.modes]) if estimate.modes
                                 else np.zeros((6, 0), complex))
    for form in FORMULATIONS:
        shapes, res = model_shapes_at_payload_centre(isolator, form)
        rows = []
        for dof in DOF_NAMES:
            mm = res.by_dof(dof)  # type: ignore[attr-defined]
            found = [m for m in estimate.modes if m.dof == dof]
            meas = found[0].damped_hz if found else float("nan")
            zeta = found[0].damping_ratio if found else float("nan")
            rows.append(ComparisonRow(dof, mm.damped_hz, meas, (meas - mm.damped_hz) / mm.damped_hz,
                                      mm.damping_ratio, zeta))
        errs = np.array([r.relative_error for r in rows])
        freq_rms = float(np.sqrt(np.nanmean(errs**2)))
        mac = mac_matrix(meas_shapes, shapes) if meas_shapes.shape[0] == 6 else np.zeros((0, 6))
        resid = chi2 = None
        if data is not None:
            model = model_transmissibility_at_payload_centre(isolator, form, data.frequencies_hz)
            resid = frf_residual_db(data, model)
            chi2 = frf_chi2(data, model)
        results[form] = FormulationComparison(form, tuple(rows), mac, freq_rms, resid, chi2)
    if all(r.frf_chi2 is not None for r in results.values()):
        metric = "frf_chi2"
    elif all(r.frf_residual_db is not None for r in results.values()):
        metric = "frf_residual_db"
    else:
        metric = "freq_rms"
    vals = {k: float(getattr(v, metric)) for k, v in results.items()}
    better = min(vals, key=lambda k: vals[k])
    worse = max(vals, key=lambda k: vals[k])
    factor = vals[worse] / max(vals[better], 1e-300)
    return ModelComparison(results, better, metric, factor)
