"""Plots of a campaign's analysis for the acceptance report; each returns PNG bytes.

The transmissibility overlay, the stabilization diagram and the MAC matrix are the identification
plots of :mod:`ident.plots.modal_plots` (the ones ``isobench ident`` writes), re-rendered from the
arrays stored in ``analysis.json``.
"""

from __future__ import annotations

import io

import numpy as np
from matplotlib.figure import Figure

from ident.dof import DOF_NAMES
from ident.plots.modal_plots import plot_frf_overlay, plot_mac, plot_stabilization
from procedures.campaign_results import CampaignAnalysis


def _png(fig: Figure) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    return buf.getvalue()


def frf_overlay_png(a: CampaignAnalysis) -> bytes:
    """Diagonal transmissibility terms: measured against both model formulations (dB)."""
    curves = {"measured": a.measured, f"model ({a.formulation})": a.model,
              f"model ({a.other_formulation})": a.other_model}
    return _png(plot_frf_overlay(a.frequencies_hz, curves, DOF_NAMES, DOF_NAMES, [(j, j) for j in range(6)],
                                 "Transmissibility, measured and model (payload centre)"))


def stabilization_png(a: CampaignAnalysis) -> bytes:
    """Stabilization diagram (order against damped frequency) over the CMIF, identified modes marked."""
    return _png(plot_stabilization(a.stabilization, a.frequencies_hz, a.cmif,
                                   [(m.dof, m.measured_hz) for m in a.modes]))


def mac_png(a: CampaignAnalysis) -> bytes:
    """MAC matrix between identified (rows) and model (columns) mode shapes."""
    return _png(plot_mac(a.mac, DOF_NAMES, DOF_NAMES, "MAC, identified against model",
                         xlabel=f"model mode ({a.formulation})"))


def leg_stiffness_png(a: CampaignAnalysis, tolerance: float) -> bytes:
    """Each leg's identified stiffness ratio k/k⁰ with its standard deviation and the tolerance band."""
    fig = Figure(figsize=(8, 4.5), layout="constrained")
    ax = fig.subplots()
    legs = [leg.leg for leg in a.legs]
    ratio = np.array([leg.stiffness_ratio for leg in a.legs])
    std = np.array([leg.stiffness_ratio_std for leg in a.legs])
    colours = ["tab:green" if abs(r - 1) <= tolerance else "tab:red" for r in ratio]
    ax.bar(legs, ratio, yerr=np.nan_to_num(std), color=colours, capsize=4)
    ax.axhspan(1 - tolerance, 1 + tolerance, color="tab:green", alpha=0.12, label=f"±{tolerance:.0%} of nominal")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xticks(legs)
    ax.set_xlabel("leg")
    ax.set_ylabel("identified stiffness / nominal")
    ax.set_ylim(0, max(1.3, float(np.nanmax(ratio)) + 0.1) if ratio.size else 1.3)
    ax.legend(fontsize="small")
    ax.set_title("Per-leg stiffness from model updating")
    return _png(fig)


def line_of_sight_png(a: CampaignAnalysis) -> bytes:
    """Predicted peak rotation per band against the tracking tolerance."""
    fig = Figure(figsize=(8, 4.2), layout="constrained")
    ax = fig.subplots()
    names = [b.band for b in a.line_of_sight]
    x = np.arange(len(names))
    for k, rot in enumerate(("Rx", "Ry", "Rz")):
        vals = [min(b.peak_rotation_urad[k], 1e9) for b in a.line_of_sight]
        ax.bar(x + (k - 1) * 0.25, vals, width=0.25, label=f"peak {rot}")
    for i, b in enumerate(a.line_of_sight):
        ax.hlines(b.tolerance_urad, i - 0.45, i + 0.45, color="k", lw=2, label="tolerance" if i == 0 else "_")
    ax.set_yscale("log")
    ax.set_xticks(x, names)
    ax.set_ylabel("µrad")
    ax.legend(fontsize="small")
    ax.set_title("Line-of-sight jitter (3σ, random vibration) predicted from the identified model")
    return _png(fig)
