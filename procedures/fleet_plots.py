"""The fleet summary figure (fleet page and ``health fleet --plot``): every flight's final state and severity.

Built without pyplot (a :class:`matplotlib.figure.Figure`), so no backend is chosen; the caller saves it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from procedures.fleet_summary import flight_names
from procedures.health_finding import Finding, finding_of, state_rank, state_word

STATE_COLOURS = {"leg_broken": "tab:red", "leg_degraded": "tab:orange", "leg_degrading": "gold",
                 "intact": "tab:green", "unknown": "0.55"}
_UNKNOWN_Y = 1.12


def fleet_summary_figure(names: Sequence[str], findings: Sequence[Finding]) -> Figure:
    """Flights per final state (left) and each flight's stiffness of the named leg with its interval (right).

    Parameters
    ----------
    names
        Flight labels, in the order to plot (the fleet table's).
    findings
        One finding per flight, same order.  Intact flights are drawn at 1 (nominal), flights whose state is
        unknown as grey crosses above the axis' top, fault states without a severity as open markers at 0.5
        with no error bar (labelled "no estimate").
    """
    if len(names) != len(findings):
        raise ValueError(f"{len(names)} names for {len(findings)} findings")
    fig = Figure(figsize=(11, 4.2), layout="constrained")
    ax0, ax1 = fig.subplots(1, 2, width_ratios=(1, 3))
    states = [f.state for f in findings]
    kinds = sorted(set(states), key=state_rank)
    counts = [states.count(s) for s in kinds]
    ax0.bar([state_word(s) for s in kinds], counts, color=[STATE_COLOURS.get(s, "tab:purple") for s in kinds])
    ax0.set_ylabel("flights")
    ax0.set_title("final state")
    ax0.yaxis.get_major_locator().set_params(integer=True)
    x = np.arange(len(findings))
    shown: set[str] = set()
    for i, f in enumerate(findings):
        colour = STATE_COLOURS.get(f.state, "tab:purple")
        label = state_word(f.state) if f.state not in shown else "_"
        shown.add(f.state)
        if f.state == "unknown":
            ax1.plot(i, _UNKNOWN_Y, "x", color=colour, ms=8, label=label)
        elif f.state == "intact":
            ax1.plot(i, 1.0, "o", color=colour, label=label)
        elif f.severity is None:
            ax1.plot(i, 0.5, "o", mfc="none", color=colour, label=f"{state_word(f.state)} (no estimate)")
        else:
            s = f.severity
            err = None if s.interval is None else [[max(s.fraction - s.interval[0], 0.0)],
                                                    [max(s.interval[1] - s.fraction, 0.0)]]
            ax1.errorbar(i, s.fraction, yerr=err, fmt="o", color=colour, capsize=3, label=label)
            ax1.annotate(f"leg {f.leg}", (i, s.fraction), textcoords="offset points", xytext=(5, -4), fontsize=7)
    ax1.axhline(1.0, color="k", lw=0.6, ls=":")
    ax1.set_ylim(-0.1, _UNKNOWN_Y + 0.1)
    ax1.set_yticks([0, 0.2, 0.4, 0.6, 0.8, 1.0, _UNKNOWN_Y], ["0", "0.2", "0.4", "0.6", "0.8", "1", "unknown"])
    if len(names) <= 30:
        ax1.set_xticks(x, list(names), rotation=60, ha="right", fontsize=7)
    else:
        ax1.set_xlabel("flight (fleet table order, worst first)")
    ax1.set_xlim(-0.7, max(len(findings) - 0.3, 0.7))
    ax1.set_ylabel("stiffness of the named leg / nominal")
    ax1.set_title("severity at the end of each flight (bars: interval)")
    if findings:
        ax1.legend(fontsize=8, loc="lower right")
    return fig


def write_fleet_figure(summaries: Sequence[Mapping[str, Any]], path: str | Path, dpi: int = 90) -> Path:
    """Save :func:`fleet_summary_figure` of a fleet's replay summaries as a PNG at ``path``, worst first.

    Parameters
    ----------
    summaries
        The replays' JSON summaries (``final``, ``events``, ``file``), as ``health fleet --json`` prints them.
    path
        PNG to write (folders made as needed).
    dpi
        Resolution (dots per inch).

    Returns
    -------
    Path
        ``path``.
    """
    findings = [finding_of(s) for s in summaries]
    order = sorted(range(len(summaries)), key=lambda i: (*findings[i].rank, str(summaries[i].get("file", ""))))
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    names = flight_names([str(s.get("file", "")) for s in summaries])
    fleet_summary_figure([names[i] for i in order], [findings[i] for i in order]).savefig(out, dpi=dpi)
    return out
