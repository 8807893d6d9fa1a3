"""HTML reports of health replays: one page per flight (PNG plots next to it) and a fleet index.

The pages are built from the report building blocks of :mod:`procedures.report_html`; the figures come
from :mod:`ident.health.plots`.
"""

from __future__ import annotations

import html
import json
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from procedures.report_html import Link, Table, image_file_html, page_html, preformatted_html, table_html

if TYPE_CHECKING:
    from procedures.flight_replay import FlightAnalysis

PLOT_DPI = 90


def write_flight_report(analysis: FlightAnalysis, report_dir: Path) -> Path:
    """PNG plots (spectrogram of both IMUs, frequency tracks, hypothesis probabilities) and index.html.

    Returns the flight's report folder ``report_dir/<log stem>``.
    """
    from ident.health import plots

    folder = report_dir / Path(analysis.file).stem
    folder.mkdir(parents=True, exist_ok=True)
    figures: list[tuple[str, str]] = []
    if analysis.aligned is not None:
        plots.spectrogram_figure(analysis.aligned).savefig(folder / "spectrogram.png", dpi=PLOT_DPI)
        figures.append(("spectrogram.png", "Spectrogram of the base and payload IMUs (specific force)"))
    if analysis.tracks is not None:
        plots.tracks_figure(analysis.tracks).savefig(folder / "tracks.png", dpi=PLOT_DPI)
        figures.append(("tracks.png", "In-flight identified modal frequencies and leg stiffnesses (Kalman-smoothed)"))
    if analysis.result is not None:
        plots.probability_figure(analysis.result).savefig(folder / "probabilities.png", dpi=PLOT_DPI)
        figures.append(("probabilities.png", "Probability of each hypothesis"))
    summary = analysis.to_json()
    name = Path(analysis.file).name
    events = Table("State changes", ("t (s)", "state", "leg", "probability"),
                   tuple((str(e["t_s"]), str(e["state"]), str(e["leg"]), str(e["probability"]))
                         for e in summary["events"]), "events")
    page = page_html(f"isobench health: {name}", [
        f"<h1>Health replay: {html.escape(name)}</h1>",
        f"<p><b>Finding:</b> <span id='finding'>{html.escape(analysis.finding)}</span></p>",
        table_html(events),
        preformatted_html("Counts", json.dumps(summary["counts"], indent=1)),
        preformatted_html("Streams", json.dumps(summary["streams"], indent=1)),
        *(image_file_html(src, title) for src, title in figures),
    ])
    (folder / "index.html").write_text(page, encoding="utf-8")
    return folder


def write_fleet_index(summaries: Sequence[dict[str, Any]], report_dir: Path) -> Path:
    """``report_dir/index.html`` linking every flight's report (``<log stem>/index.html``)."""
    report_dir.mkdir(parents=True, exist_ok=True)
    flights = Table("Flights", ("log", "final state", "leg", "finding"), tuple(
        (Link(Path(s["file"]).name, f"{Path(s['file']).stem}/index.html"), str(s["final"]["state"]),
         str(s["final"]["leg"]), str(s["finding"])) for s in summaries), "flights")
    path = report_dir / "index.html"
    path.write_text(page_html("isobench health fleet", ["<h1>Health replays</h1>", table_html(flights)]),
                    encoding="utf-8")
    return path
