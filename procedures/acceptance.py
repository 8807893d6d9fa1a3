"""Acceptance of a built isolator: identify, compare with the model, update the legs, judge.

``analyse`` turns a measured transmissibility matrix into a :class:`CampaignAnalysis` (plain data);
``judge`` turns that and the procedure's limits into measurements with outcomes.
"""

from __future__ import annotations

import numpy as np

from ident.dof import DOF_NAMES, ROTATIONS, TRANSLATIONS
from ident.errors import GeometricallyUnstable
from ident.identification.comparison import (
    compare_formulations,
    model_shapes_at_payload_centre,
    model_transmissibility_at_payload_centre,
)
from ident.identification.frf.types import MeasuredFRF
from ident.identification.modal.estimate import estimate_modes
from ident.identification.modal.peaks import cmif
from ident.identification.updating import UpdateResult, update_legs
from ident.linalg import ComplexArray, FloatArray
from ident.model.formulation import FORMULATIONS
from ident.model.isolator_file import IsolatorSpec
from ident.model.line_of_sight import line_of_sight_report
from procedures.campaign_results import BandMargin, CampaignAnalysis, LegRow, ModeRow
from procedures.measurements import Measurement, judge, relative_band
from procedures.procedure_file import AcceptanceLimits


def _line_of_sight(spec: IsolatorSpec, update: UpdateResult, formulation: str) -> tuple[BandMargin, ...]:
    if not spec.optics or spec.random_vibration is None:
        return ()
    try:
        rep = line_of_sight_report(update.updated, spec.optics, spec.tracking, spec.random_vibration,
                                   formulation, spec.peak_factor, with_broken_legs=False)
    except GeometricallyUnstable:
        return tuple(BandMargin(b.name, spec.tracking.tolerance_rad(b) * 1e6, (np.inf, np.inf, np.inf))
                     for b in spec.optics)
    case = rep.cases[0]
    assert case.peak_rotation_rad is not None
    peak = tuple(float(x) * 1e6 for x in case.peak_rotation_rad)
    return tuple(BandMargin(b.name, b.tolerance_rad * 1e6, (peak[0], peak[1], peak[2])) for b in rep.bands)


REPEATED_MODE_TOLERANCE = 0.02


def subspace_mac(shape: ComplexArray, model_shapes: ComplexArray, model_hz: FloatArray, dof: int,
                 rel_tol: float = REPEATED_MODE_TOLERANCE) -> float:
    """MAC of an identified shape with the model mode ``dof``, or with its repeated-mode subspace.

    Model modes within ``rel_tol`` of mode ``dof``'s frequency form one subspace (the paper's isolator
    has Tx and Ty exactly repeated, where any combination is an equally valid model shape); the MAC is
    then that of the identified shape with its projection on the subspace, ‖P ψ‖² / ‖ψ‖², which
    reduces to the ordinary MAC for a single mode.

    Parameters
    ----------
    shape : (6,) complex array
    model_shapes : (6 DOF, 6 modes) complex array
        Model shapes in DOF-label order.
    model_hz : (6,) array
        Model frequencies in DOF-label order (Hz).
    dof : int
        Index of the model mode the identified one is labelled as.
    """
    cluster = np.flatnonzero(np.abs(model_hz / model_hz[dof] - 1.0) <= rel_tol)
    basis = model_shapes[:, cluster]
    coef, *_ = np.linalg.lstsq(basis, shape, rcond=None)
    proj = basis @ coef
    return float(np.vdot(proj, proj).real / np.vdot(shape, shape).real)


def analyse(frf: MeasuredFRF, spec: IsolatorSpec, formulation: str,
            band_hz: tuple[float, float] | None = None) -> CampaignAnalysis:
    """Identify modes, compare both formulations, update each leg, predict the line-of-sight margin.

    Parameters
    ----------
    frf
        Measured 6×6 transmissibility about the payload centre.
    spec
        The isolator's description (its nominal legs are the reference of the ratios).
    formulation
        The formulation the verdict will be judged against.
    band_hz
        Identification band (Hz); default all lines.
    """
    est = estimate_modes(frf, band_hz=band_hz)
    comparison = compare_formulations(est, spec.isolator, frf)
    update = update_legs(frf, spec.isolator, formulation)
    other = next(f for f in FORMULATIONS if f != formulation)
    judged, alt = comparison.results[formulation], comparison.results[other]
    measured_index = {m.dof: k for k, m in enumerate(est.modes)}
    mac = np.full((6, 6), np.nan)
    for dof, k in measured_index.items():
        if judged.mac.shape[0] > k:
            mac[DOF_NAMES.index(dof)] = judged.mac[k]
    model_shapes, _ = model_shapes_at_payload_centre(spec.isolator, formulation)
    model_hz = np.array([r.model_hz for r in judged.rows])
    rows = []
    for j, (r, r_alt) in enumerate(zip(judged.rows, alt.rows, strict=True)):
        found = [m for m in est.modes if m.dof == r.dof]
        rows.append(ModeRow(dof=r.dof, model_hz=r.model_hz, model_damping=r.model_damping,
                            other_model_hz=r_alt.model_hz, measured_hz=r.measured_hz,
                            measured_damping=r.measured_damping,
                            measured_hz_std=found[0].std_damped_hz if found else float("nan"),
                            measured_damping_std=found[0].std_damping if found else float("nan"),
                            mac=subspace_mac(found[0].shape, model_shapes, model_hz, j) if found
                            else float("nan")))
    f = frf.frequencies_hz
    ident = update.identifiability
    return CampaignAnalysis(
        formulation=formulation, other_formulation=other, frequencies_hz=f, measured=frf.matrix,
        model=model_transmissibility_at_payload_centre(spec.isolator, formulation, f),
        other_model=model_transmissibility_at_payload_centre(spec.isolator, other, f),
        cmif=np.asarray(cmif(frf)), modes=tuple(rows), mac=mac,
        better_formulation=comparison.better, fit_metric=comparison.metric, fit_factor=comparison.factor,
        fit_metrics={k: float(getattr(v, comparison.metric)) for k, v in comparison.results.items()},
        legs=tuple(LegRow(v.leg, v.stiffness_ratio, v.stiffness_ratio_std, v.damping_ratio_to_nominal, v.state)
                   for v in update.legs),
        line_of_sight=_line_of_sight(spec, update, formulation),
        stabilization=est.diagram.points(),
        identifiability={"condition": ident.condition,
                         "correlated_pairs": [list(p) for p in ident.correlated_pairs],
                         "residual_rms": update.residual_rms},
    )


def _peak_db(h: np.ndarray) -> float:
    mag = np.abs(h)
    return float(20 * np.log10(mag.max())) if mag.size and mag.max() > 0 else float("-inf")


def judge_analysis(analysis: CampaignAnalysis, limits: AcceptanceLimits) -> tuple[list[Measurement], list[int]]:
    """Measurements with outcomes, and the legs that failed their stiffness check.

    Checks: each mode's damped frequency and damping ratio against the judged model, each mode's MAC,
    the transmissibility envelopes, the largest translation→translation and rotation→rotation
    cross-coupling peaks, each leg's identified stiffness ratio, and the line-of-sight margin of
    every band predicted from the updated model.
    """
    out: list[Measurement] = []
    for m in analysis.modes:
        out.append(relative_band(f"mode.{m.dof}.frequency", "frequency", m.dof, m.measured_hz, m.model_hz,
                                 limits.frequency_tolerance, "Hz",
                                 f"damped natural frequency within ±{limits.frequency_tolerance:.0%} of the model"))
        out.append(relative_band(f"mode.{m.dof}.damping", "damping", m.dof, m.measured_damping, m.model_damping,
                                 limits.damping_tolerance, "",
                                 f"damping ratio within ±{limits.damping_tolerance:.0%} of the model"))
        out.append(judge(f"mode.{m.dof}.mac", "mac", m.dof, m.mac, low=limits.mac_min, high=1.0 + 1e-9,
                         description="MAC of the identified shape with the model's (repeated modes: with "
                                     "their subspace)"))
    f = analysis.frequencies_hz
    for env in limits.envelopes:
        sel = (f >= env.from_hz) & (f <= env.to_hz)
        o, i = DOF_NAMES.index(env.output), DOF_NAMES.index(env.input)
        value = _peak_db(analysis.measured[sel, o, i]) if sel.any() else float("nan")
        out.append(judge(f"transmissibility.{env.output}/{env.input}.envelope", "transmissibility",
                         f"{env.output}/{env.input}", value, high=env.max_db, units="dB",
                         description=f"|H| from {env.from_hz:g} to {min(env.to_hz, float(f.max())):g} Hz"))
    if limits.cross_coupling_max_db is not None:
        for name, block in (("translations", TRANSLATIONS), ("rotations", ROTATIONS)):
            idx = [DOF_NAMES.index(d) for d in block]
            sub = analysis.measured[:, idx][:, :, idx].copy()
            for k in range(len(idx)):
                sub[:, k, k] = 0.0
            out.append(judge(f"coupling.{name}", "coupling", name, _peak_db(sub),
                             high=limits.cross_coupling_max_db, units="dB",
                             description=f"largest off-diagonal {name[:-1]}→{name[:-1]} transmissibility peak"))
    failed_legs: list[int] = []
    for leg in analysis.legs:
        check = relative_band(f"leg.{leg.leg}.stiffness_ratio", "leg_stiffness", f"leg {leg.leg}", leg.stiffness_ratio,
                          1.0, limits.leg_stiffness_tolerance, "k/k0",
                          f"identified stiffness within ±{limits.leg_stiffness_tolerance:.0%} of nominal "
                          f"(state: {leg.state})")
        out.append(check)
        if check.outcome == "FAIL":
            failed_legs.append(leg.leg)
    for band in analysis.line_of_sight:
        out.append(judge(f"line_of_sight.{band.band}.margin", "line_of_sight", band.band, band.margin_urad,
                         low=0.0, units="µrad", expected=band.tolerance_urad,
                         description="tracking tolerance minus peak (3σ) random-vibration rotation"))
    return out, failed_legs
