"""The acceptance report: tables and plots of a campaign's record and analysis, as one HTML file."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from procedures import report_plots
from procedures.campaign_results import CampaignAnalysis
from procedures.report_html import Figure, Table, render_report
from procedures.test_record import TestRecord


def _f(x: float, fmt: str = ".3f") -> str:
    return "not found" if not np.isfinite(x) else format(x, fmt)


def comparison_table(a: CampaignAnalysis) -> Table:
    """The paper's Table 3 layout: direction, model, measured, relative error — both formulations."""
    rows = []
    for m in a.modes:
        err = (m.measured_hz - m.model_hz) / m.model_hz
        err_other = (m.measured_hz - m.other_model_hz) / m.other_model_hz
        rows.append((m.dof, _f(m.model_hz), _f(m.other_model_hz), _f(m.measured_hz) + (
            f" ± {m.measured_hz_std:.3f}" if np.isfinite(m.measured_hz_std) else ""),
            _f(100 * err, "+.2f") + " %", _f(100 * err_other, "+.2f") + " %",
            _f(m.model_damping), _f(m.measured_damping), _f(m.mac)))
    return Table("Natural frequencies: model against measurement (Table 3 layout)",
                 ("direction", f"model {a.formulation} (Hz)", f"model {a.other_formulation} (Hz)",
                  "measured (Hz)", f"error vs {a.formulation}", f"error vs {a.other_formulation}",
                  "model ζ", "measured ζ", "MAC"), tuple(rows), "comparison")


def fit_table(a: CampaignAnalysis) -> Table:
    """Which formulation fits better, by how much."""
    rows = tuple((name, f"{value:.4g}", "better" if name == a.better_formulation else "")
                 for name, value in a.fit_metrics.items())
    return Table(f"Formulation fit ({a.fit_metric}; {a.better_formulation} better by ×{a.fit_factor:.2f})",
                 ("formulation", a.fit_metric, ""), rows, "fit")


def legs_table(a: CampaignAnalysis) -> Table:
    """Identified leg properties."""
    rows = tuple((str(leg.leg), _f(leg.stiffness_ratio), _f(leg.stiffness_ratio_std),
                  _f(leg.damping_ratio_to_nominal), leg.state) for leg in a.legs)
    return Table("Per-leg model updating", ("leg", "k/k0", "std", "c/c0", "state"), rows, "legs")


def partials_table(record: TestRecord) -> Table:
    """Interruptions and every partial recording kept (none of them analysed)."""
    rows = tuple((p.run, p.path, p.why, p.sha256[:16]) for p in record.partials)
    return Table(f"Interruptions: {record.interruptions}; partial recordings kept (not analysed): "
                 f"{len(record.partials)}", ("run", "recording", "why", "sha256 (first 16)"), rows, "partials")


def render(record: TestRecord, analysis: CampaignAnalysis | None, leg_tolerance: float) -> str:
    """HTML of the report (``analysis`` is None when the campaign stopped before identification)."""
    extra = [partials_table(record)] if record.interruptions or record.partials else []
    if analysis is None:
        return render_report(record, extra, [])
    tables = [comparison_table(analysis), fit_table(analysis), legs_table(analysis), *extra]
    figures = [
        Figure("Transmissibility overlays", report_plots.frf_overlay_png(analysis),
               "measured and model transmissibility, diagonal terms"),
        Figure("Stabilization diagram", report_plots.stabilization_png(analysis), "pLSCF stabilization diagram"),
        Figure("MAC matrix", report_plots.mac_png(analysis), "MAC between identified and model mode shapes"),
        Figure("Per-leg stiffness", report_plots.leg_stiffness_png(analysis, leg_tolerance),
               "identified stiffness ratio of each leg"),
    ]
    if analysis.line_of_sight:
        figures.append(Figure("Line-of-sight margin", report_plots.line_of_sight_png(analysis),
                              "predicted peak rotation against the tracking tolerance per band"))
    return render_report(record, tables, figures)


def write_report(path: str | Path, record: TestRecord, analysis: CampaignAnalysis | None,
                 leg_tolerance: float) -> Path:
    """Write the report; returns its path."""
    p = Path(path)
    p.write_text(render(record, analysis, leg_tolerance), encoding="utf-8")
    return p
