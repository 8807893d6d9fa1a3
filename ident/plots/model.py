"""Plots of model results: transmissibility (the paper's Figures 8–10), wind response."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.figure import Figure

from ident.dof import DOF_NAMES
from ident.model.transmissibility import FrequencyResponse
from ident.model.wind import WindResponse


def transmissibility_plot(responses: Sequence[FrequencyResponse], column: str | None = None) -> Figure:
    """Magnitude (dB) of H over frequency.

    Parameters
    ----------
    responses
        One or more responses to overlay (e.g. intact and a broken leg), labelled by ``label``.
    column
        ``None``: the six diagonal terms H[i, i], one panel each.  A DOF name: that input's column,
        the six outputs' response to base motion in that DOF, one panel each.
    """
    fig = Figure(figsize=(11, 7), layout="constrained")
    axes = fig.subplots(2, 3, sharex=True)
    for k, ax in enumerate(axes.flat):
        out = DOF_NAMES[k]
        inp = out if column is None else column
        for r in responses:
            with np.errstate(divide="ignore"):
                db = 20 * np.log10(np.abs(r.element(out, inp)))
            ax.semilogx(r.frequencies_hz, db, label=r.label or r.formulation)
        ax.set_title(f"{out} / {inp}")
        ax.grid(True, which="both", alpha=0.3)
        ax.set_ylabel("|H| (dB)")
        if k >= 3:
            ax.set_xlabel("frequency (Hz)")
    axes.flat[0].legend(fontsize="small")
    what = "diagonal terms" if column is None else f"column {column} (base motion in {column})"
    fig.suptitle(f"Transmissibility, {what} — formulation {responses[0].formulation}")
    return fig


def wind_plot(response: WindResponse) -> Figure:
    """Drag force and the payload's translations and rotations over time."""
    fig = Figure(figsize=(10, 7), layout="constrained")
    ax_f, ax_t, ax_r = fig.subplots(3, 1, sharex=True)
    ax_f.plot(response.time_s, response.drag_n)
    ax_f.set_ylabel("drag (N)")
    for j in range(3):
        ax_t.plot(response.time_s, response.displacement[:, j] * 1e3, label=DOF_NAMES[j])
        ax_r.plot(response.time_s, response.displacement[:, 3 + j] * 1e6, label=DOF_NAMES[3 + j])
    ax_t.set_ylabel("translation (mm)")
    ax_r.set_ylabel("rotation (µrad)")
    ax_r.set_xlabel("time (s)")
    for ax in (ax_f, ax_t, ax_r):
        ax.grid(True, alpha=0.3)
    ax_t.legend(fontsize="small")
    ax_r.legend(fontsize="small")
    fig.suptitle(f"Wind response — formulation {response.formulation}")
    return fig
