"""HTML reports of health replays: one page per flight (PNG plots next to it) and a fleet page.

A flight's page leads with its finding — state, leg, stiffness with its interval, onset
(:mod:`procedures.health_finding`) — then tables of the state changes, the data-quality verdict, the counts,
the message sources, the IMU streams and the leg stiffness track, then the plots of
:mod:`ident.health.plots`.  Next to it ``finding.json`` holds that finding (``docs/contracts.md``), which the
fleet page reads.  The fleet page (``index.html`` of the report folder) lists every flight worst first with a
link to its page, and shows the summary figure of :mod:`procedures.fleet_plots`.  Pages are built from the
blocks of :mod:`procedures.report_html`.
"""

from __future__ import annotations

import html
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from procedures.fleet_summary import flight_names, told_apart
from procedures.health_finding import (
    Finding,
    finding_of,
    fraction_text,
    interval_text,
    state_rank,
    state_word,
    track_at_end,
)
from procedures.report_html import Link, Table, image_file_html, meta_html, page_html, table_html, verdict_html

if TYPE_CHECKING:
    from procedures.flight_replay import FlightAnalysis

PLOT_DPI = 90
FINDING_FILE = "finding.json"
FLEET_PLOT = "fleet_summary.png"

_COUNT_LABELS = {
    "format": "log format", "frames": "frames (records) read", "bytes": "bytes", "mavlink1": "MAVLink 1 frames",
    "mavlink2": "MAVLink 2 frames", "crc_failures": "CRC failures", "bad_bytes": "bad bytes (no frame)",
    "unknown_messages": "unknown messages", "foreign_system": "frames from other systems",
    "truncated": "truncated at the end", "dropouts": "logger dropouts", "dropout_s": "logger dropout time (s)",
    "corrupt": "corrupt",
}


def _cell(v: object) -> str:
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return "—" if not math.isfinite(v) else f"{v:.6g}"
    return str(v)


def _severity_cells(d: Mapping[str, Any]) -> tuple[str, str]:
    """Stiffness fraction and interval cells of an event or ``final`` carrying the severity keys."""
    frac = d.get("stiffness_fraction")
    iv = d.get("stiffness_interval")
    return fraction_text(frac), ("—" if not iv else interval_text(iv[0], iv[1]))


def events_table(summary: Mapping[str, Any]) -> Table:
    """Every state change: time, state, leg, probability and, when the replay gives it, the severity."""
    rows = tuple((f"{e['t_s']:.2f}", state_word(str(e["state"])), _cell(e.get("leg")), f"{e['probability']:.3f}",
                  *_severity_cells(e)) for e in summary.get("events") or [])
    return Table(f"State changes ({len(rows)})", ("t (s)", "state", "leg", "probability", "stiffness / nominal",
                                                  "interval"), rows, "events")


def quality_table(quality: Mapping[str, Any] | None) -> Table:
    """The data-quality verdict: each check with its value, limit and outcome (FAIL rows marked)."""
    if quality is None:
        return Table("Data quality: not assessed", ("check", "value", "limit", "outcome"), (), "quality")
    th = quality.get("thresholds", {})
    ok = quality["verdict"] == "sufficient"
    rows: list[tuple[str, ...]] = [("verdict", str(quality["verdict"]), "", "ok" if ok else "FAIL")]
    max_crc = th.get("max_crc_failure_fraction")
    crc = quality.get("crc_failure_fraction")
    rows.append(("CRC failures / frames", f"{quality.get('crc_failures')} / {quality.get('frames')} = {crc:.4f}",
                 f"≤ {max_crc:g}" if max_crc is not None else "",
                 "" if max_crc is None else ("ok" if crc <= max_crc else "FAIL")))
    max_loss, max_drift = th.get("max_sample_loss_fraction"), th.get("max_rate_drift_fraction")
    expected = quality.get("expected_rate_hz")
    for role, s in (quality.get("streams") or {}).items():
        loss = s["loss_fraction"]
        rows.append((f"{role} IMU samples lost", f"{s['samples']} of {s['expected_samples']} kept: {loss:.4f}",
                     f"≤ {max_loss:g}" if max_loss is not None else "",
                     "" if max_loss is None else ("ok" if loss <= max_loss else "FAIL")))
        drift = s.get("rate_drift_fraction")
        rate = _cell(s.get("rate_hz"))
        if drift is None:
            rows.append((f"{role} IMU rate (Hz)", rate, "no rate stated", "not checked"))
        else:
            rows.append((f"{role} IMU rate (Hz) against {expected:g}", f"{rate}: drift {drift:.4f}",
                         f"≤ {max_drift:g}" if max_drift is not None else "",
                         "" if max_drift is None else ("ok" if drift <= max_drift else "FAIL")))
    if quality.get("signing_rejected") is not None:
        rows.append(("frames rejected by the signing check", str(quality["signing_rejected"]), "", ""))
    for reason in quality.get("reasons") or []:
        rows.append(("reason", str(reason), "", "FAIL"))
    return Table(f"Data quality: {quality['verdict']}", ("check", "value", "limit", "outcome"), tuple(rows), "quality")


def counts_table(counts: Mapping[str, Any]) -> Table:
    """What the reader found in the file (frames, bytes, CRC failures, …; signing counts when checked)."""
    rows = [(_COUNT_LABELS.get(k, k.replace("_", " ")), _cell(v)) for k, v in counts.items()
            if k not in ("sources", "signing")]
    sig = counts.get("signing")
    if sig:
        rows += [(label, _cell(sig.get(key))) for key, label in (
            ("accepted", "frames correctly signed"), ("unsigned", "rejected: unsigned"),
            ("bad_signature", "rejected: badly signed"), ("replayed", "rejected: replayed"))]
    return Table("Counts", ("quantity", "value"), tuple(rows), "counts")


def sources_table(counts: Mapping[str, Any]) -> Table:
    """Messages per source (``system/component MESSAGE`` for tlogs, topic or message for onboard logs)."""
    src = counts.get("sources") or {}
    rows = tuple((str(k), str(v)) for k, v in sorted(src.items(), key=lambda kv: (-int(kv[1]), kv[0])))
    return Table("Message sources", ("source", "messages"), rows, "sources")


def streams_table(streams: Mapping[str, Mapping[str, Any]]) -> Table:
    """The base and payload IMU streams as read."""
    keys = ("component_id", "imu_id", "samples", "rate_hz", "duplicates", "out_of_order", "gaps", "lost")
    rows = tuple((role, *(_cell(s.get(k)) for k in keys)) for role, s in streams.items())
    return Table("IMU streams", ("stream", "component", "IMU id", "samples", "rate (Hz)", "duplicates",
                                 "out of order", "gaps", "samples lost"), rows, "streams")


def legs_table(analysis: FlightAnalysis, finding: Finding, window_s: float) -> Table | None:
    """Each leg's stiffness on the track at the end of the flight (the named leg's row first)."""
    if analysis.tracks is None:
        return None
    legs = track_at_end(analysis.tracks, finding.onset_s, window_s)
    legs.sort(key=lambda t: (t.leg != finding.leg, t.leg))
    rows = tuple((str(t.leg), fraction_text(t.median), interval_text(t.low, t.high), str(t.windows),
                  f"{t.t_first_s:.1f}–{t.t_last_s:.1f}", fraction_text(t.smoothed_end)) for t in legs)
    after = f" after t = {finding.onset_s:.2f} s" if finding.onset_s is not None else ""
    return Table(f"Leg stiffness on the track at the end of the flight (last windows{after})",
                 ("leg", "median / nominal", "range", "windows", "window centres (s)", "smoothed track at end"),
                 rows, "legs")


def finding_html(finding: Finding) -> str:
    """The finding first: badge with the state, the sentence, then probability and severity basis."""
    badge = "UNKNOWN" if finding.state == "unknown" else (
        "INTACT" if finding.state == "intact" else f"LEG {finding.leg} {state_word(finding.state).upper()}")
    return (f"<p class='finding'>{verdict_html(badge, finding.state, 'state')} "
            f"<span id='finding'>{html.escape(finding.headline)}</span></p>"
            f"<p class='detail' id='finding-detail'>{html.escape(finding.detail)}</p>")


def report_folders(files: Sequence[str]) -> list[str]:
    """The sub-folder of the report folder that each log's page goes in, one per log and no two alike.

    A log's folder is its file stem.  Logs whose stems are alike (``a/flight.tlog`` and ``b/flight.tlog``,
    or ``flight.tlog`` and ``flight.bin``) are told apart by their path below the folder they share, its
    separators written ``__`` (``a__flight.tlog``, ``b__flight.tlog``); a name still taken (the same log
    named twice) gets ``-2``, ``-3``, ….

    Parameters
    ----------
    files
        The logs' paths, in the order of the fleet.

    Returns
    -------
    list of str
        Folder names, in the order of ``files``.
    """
    names = told_apart(files, [Path(f).stem for f in files], "__")
    taken: set[str] = set()
    for i, name in enumerate(names):
        unique, k = name, 1
        while unique in taken:
            k += 1
            unique = f"{name}-{k}"
        taken.add(unique)
        names[i] = unique
    return names


def write_flight_report(analysis: FlightAnalysis, report_dir: Path, window_s: float = 4.0,
                        folder_name: str | None = None) -> Path:
    """A flight's page ``report_dir/<folder>/index.html``, its PNG plots and ``finding.json``.

    Parameters
    ----------
    analysis
        The replay.
    report_dir
        The report folder (the fleet page goes in it, each flight in a sub-folder).
    window_s
        Length of the stiffness track's windows (s; ``[tracks] window_s``), for the track-based severity.
    folder_name
        The flight's sub-folder (:func:`report_folders` of the fleet's logs); None: the log's file stem.

    Returns
    -------
    Path
        The flight's folder.
    """
    from ident.health import plots

    folder = report_dir / (Path(analysis.file).stem if folder_name is None else folder_name)
    folder.mkdir(parents=True, exist_ok=True)
    figures: list[tuple[str, str]] = []
    if analysis.tracks is not None:
        plots.tracks_figure(analysis.tracks).savefig(folder / "tracks.png", dpi=PLOT_DPI)
        figures.append(("tracks.png", "In-flight identified modal frequencies and leg stiffnesses (Kalman-smoothed)"))
    if analysis.result is not None:
        plots.probability_figure(analysis.result).savefig(folder / "probabilities.png", dpi=PLOT_DPI)
        figures.append(("probabilities.png", "Probability of each hypothesis"))
    if analysis.aligned is not None:
        plots.spectrogram_figure(analysis.aligned).savefig(folder / "spectrogram.png", dpi=PLOT_DPI)
        figures.append(("spectrogram.png", "Spectrogram of the base and payload IMUs (specific force)"))
    summary = analysis.to_json()
    finding = finding_of(summary, analysis.tracks, window_s)
    name = Path(analysis.file).name
    quality = summary.get("data_quality")
    counts = summary["counts"]
    meta = {"log": analysis.file, "format": str(counts.get("format", "tlog")),
            "duration (s)": f"{summary['duration_s']:.1f}", "replay finding": str(summary["finding"]),
            "data quality": "not assessed" if quality is None else str(quality["verdict"])}
    tables = [events_table(summary), quality_table(quality), counts_table(counts), sources_table(counts),
              streams_table(summary["streams"])]
    legs = legs_table(analysis, finding, window_s)
    if legs is not None:
        tables.append(legs)
    page = page_html(f"isobench health: {name}: {finding.headline}", [
        f"<h1>Flight health: {html.escape(name)}</h1>",
        finding_html(finding),
        "<p><a id='fleet-link' href='../index.html'>All flights (fleet page)</a></p>",
        meta_html(meta),
        *(table_html(t) for t in tables),
        *(image_file_html(src, title) for src, title in figures),
    ])
    (folder / "index.html").write_text(page, encoding="utf-8")
    (folder / FINDING_FILE).write_text(json.dumps({"file": analysis.file, **finding.to_json()}, indent=1),
                                       encoding="utf-8")
    return folder


def _fleet_finding(summary: Mapping[str, Any], folder: Path) -> Finding:
    """The flight page's finding (its ``finding.json`` in ``folder``) when that page was written for this
    log, else the finding from the summary alone (severity only from the replay's keys)."""
    path = folder / FINDING_FILE
    if path.is_file():
        try:
            d = json.loads(path.read_text(encoding="utf-8"))
            if d.get("file") == summary["file"]:
                return Finding.from_json(d)
        except (ValueError, KeyError, TypeError):
            pass
    return finding_of(summary)


def fleet_order(summaries: Sequence[Mapping[str, Any]], findings: Sequence[Finding]) -> list[int]:
    """Indices of the flights worst first (broken, degraded, degrading, unknown, intact; lower stiffness
    first; then by file)."""
    return sorted(range(len(summaries)), key=lambda i: (*findings[i].rank, str(summaries[i]["file"])))


def write_fleet_index(summaries: Sequence[dict[str, Any]], report_dir: Path) -> Path:
    """The fleet page ``report_dir/index.html``: every flight worst first, linking its page
    ``<folder>/index.html`` (:func:`report_folders`), a tally by final state and the summary figure
    (``fleet_summary.png``)."""
    from procedures.fleet_plots import fleet_summary_figure

    report_dir.mkdir(parents=True, exist_ok=True)
    files = [str(s["file"]) for s in summaries]
    folders, names = report_folders(files), flight_names(files)
    findings = [_fleet_finding(s, report_dir / folder) for s, folder in zip(summaries, folders, strict=True)]
    order = fleet_order(summaries, findings)
    rows = []
    for i in order:
        s, f = summaries[i], findings[i]
        q = s.get("data_quality")
        page = report_dir / folders[i] / "index.html"
        name: str | Link = Link(names[i], f"{folders[i]}/index.html") if page.is_file() else names[i]
        sev = f.severity
        rows.append((name, f"{float(s['duration_s']):.1f}", state_word(f.state), _cell(f.leg),
                     "—" if sev is None else fraction_text(sev.fraction),
                     "—" if sev is None or sev.interval is None else interval_text(*sev.interval),
                     "—" if sev is None else sev.source, "not assessed" if q is None else str(q["verdict"]),
                     f.headline))
    flights = Table(f"Flights ({len(rows)}), worst first",
                    ("log", "duration (s)", "final state", "leg", "stiffness / nominal", "interval",
                     "severity from", "data quality", "finding"), tuple(rows), "flights")
    tally: dict[str, int] = {}
    for f in findings:
        tally[f.state] = tally.get(f.state, 0) + 1
    states = sorted(tally, key=state_rank)
    by_state = Table("Flights by final state", ("final state", "flights"),
                     tuple((state_word(st), str(tally[st])) for st in states), "tally")
    fig = fleet_summary_figure([names[i] for i in order], [findings[i] for i in order])
    fig.savefig(report_dir / FLEET_PLOT, dpi=PLOT_DPI)
    total_s = sum(float(s["duration_s"]) for s in summaries)
    worst = findings[order[0]].headline if order else "no flight"
    path = report_dir / "index.html"
    path.write_text(page_html("isobench health fleet", [
        "<h1>Fleet health</h1>",
        f"<p class='finding' id='fleet-summary'>{len(summaries)} flights, {total_s / 60:.1f} min in all; worst: "
        f"{html.escape(worst)}</p>",
        table_html(by_state), table_html(flights),
        image_file_html(FLEET_PLOT, "Final state and severity of every flight"),
    ]), encoding="utf-8")
    return path
