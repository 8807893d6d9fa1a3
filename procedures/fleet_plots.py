"""The fleet figure: every flight's final state and severity (stiffness fraction of the affected leg).

Built without pyplot (no backend is chosen); the caller saves it (``fig.savefig(path)``).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from procedures.fleet_summary import STATES, FleetRow, tally

COLOURS = {"intact": "#2a9d3f", "leg_degraded": "#e08a00", "leg_broken": "#c0392b", "unknown": "#7f7f7f"}
UNSTATED_Y = -0.12  # where flights without a stated fraction (unknown, degraded without estimate) are drawn


def fleet_figure(rows: Sequence[FleetRow], max_labels: int = 40) -> Figure:
    """Top: the affected leg's stiffness fraction of each flight (1 intact, 0 broken; error bars: the stated
    interval), coloured by final state and labelled with the leg.  Bottom: flights per final state.

    Flights whose fraction is not stated (unknown, or degraded without an estimate) sit on a separate lane
    below 0.  File names label the x axis when there are at most ``max_labels`` flights.
    """
    fig = Figure(figsize=(max(8.0, min(18.0, 0.18 * len(rows) + 6)), 7.5), layout="constrained")
    top, bottom = fig.subplots(2, 1, height_ratios=(3, 1.2))
    x = np.arange(len(rows))
    for state in STATES:
        idx = [i for i, r in enumerate(rows) if r.state == state]
        if not idx:
            continue
        y = np.array([UNSTATED_Y if rows[i].fraction is None else rows[i].fraction for i in idx])
        ivs = [rows[i].interval for i in idx]
        lo = np.array([0.0 if iv is None else max(y[k] - iv[0], 0.0) for k, iv in enumerate(ivs)])
        hi = np.array([0.0 if iv is None else max(iv[1] - y[k], 0.0) for k, iv in enumerate(ivs)])
        top.errorbar(x[idx], y, yerr=np.vstack([lo, hi]), fmt="o" if state != "unknown" else "x",
                     color=COLOURS[state], ecolor=COLOURS[state], capsize=2, ms=5, lw=0,
                     elinewidth=1, label=state.replace("_", " "))
        for k, i in enumerate(idx):
            if rows[i].leg is not None:
                top.annotate(str(rows[i].leg), (x[i], y[k]), textcoords="offset points", xytext=(0, 6),
                             ha="center", fontsize=7, color=COLOURS[state])
    top.axhline(1.0, color="0.8", lw=0.8, zorder=0)
    top.axhline(0.0, color="0.8", lw=0.8, zorder=0)
    top.set_ylim(UNSTATED_Y - 0.08, 1.1)
    top.set_yticks([UNSTATED_Y, 0.0, 0.25, 0.5, 0.75, 1.0], ["not stated", "0", "0.25", "0.5", "0.75", "1"])
    top.set_ylabel("stiffness fraction of the affected leg")
    top.set_title(f"Final state and severity of {len(rows)} flights (label: leg)")
    top.set_xlim(-0.7, max(len(rows) - 0.3, 0.7))
    if 0 < len(rows) <= max_labels:
        top.set_xticks(x, [Path(r.file).name for r in rows], rotation=60, ha="right", fontsize=7)
    else:
        top.set_xlabel("flight (in the order given)")
    top.legend(loc="lower left", fontsize=8, ncols=4)
    counts = tally(rows)
    keys = list(counts)
    bottom.barh(np.arange(len(keys)), [counts[k] for k in keys],
                color=[COLOURS.get(k.split()[0], "0.5") for k in keys])
    bottom.set_yticks(np.arange(len(keys)), [k.replace("_", " ") for k in keys], fontsize=8)
    bottom.invert_yaxis()
    bottom.set_xlabel("flights")
    return fig


def write_fleet_figure(rows: Sequence[FleetRow], path: str | Path, dpi: int = 90) -> Path:
    """Save :func:`fleet_figure` of ``rows`` as a PNG at ``path`` (folders made as needed); returns the path."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fleet_figure(rows).savefig(out, dpi=dpi)
    return out
