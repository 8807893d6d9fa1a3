"""HTML building blocks of the reports (page, tables, figures) and the acceptance-test report.

The acceptance report (:func:`render_report`) is one self-contained file with every PNG embedded; the
health reports (:mod:`procedures.health_report`) use the same page, tables and figures with PNG files
next to the page.
"""

from __future__ import annotations

import base64
import html
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from procedures.test_record import TestRecord


@dataclass(frozen=True)
class Link:
    """A table cell that links to ``href`` (a relative URL)."""

    text: str
    href: str


@dataclass(frozen=True)
class Table:
    """A titled table for the report: ``rows`` of already formatted cells (text or links)."""

    title: str
    header: tuple[str, ...]
    rows: tuple[tuple[str | Link, ...], ...]
    css_class: str = ""


@dataclass(frozen=True)
class Figure:
    """A titled PNG image for the report."""

    title: str
    png: bytes
    alt: str


_STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1200px; color: #222; }
h1 { margin-bottom: 0.2em; }
.verdict { display: inline-block; padding: 0.3em 0.9em; border-radius: 0.3em; font-weight: bold;
           font-size: 1.4em; color: white; background: #444; }
.PASS { background: #1b7f3b; } .FAIL { background: #b3261e; } .ABORTED { background: #8a6d00; }
.intact { background: #1b7f3b; } .leg_broken { background: #b3261e; } .leg_degraded { background: #c25e00; }
.leg_degrading { background: #8a6d00; } .unknown { background: #666; }
p.finding { font-size: 1.25em; margin: 0.4em 0; } p.detail { color: #555; margin-top: 0; }
table.flights td:last-child, table.quality td:nth-child(2) { text-align: left; }
table { border-collapse: collapse; margin: 0.8em 0 1.6em; font-size: 0.92em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: right; }
th { background: #f0f0f0; } td:first-child, th:first-child { text-align: left; }
tr.fail td { background: #fde7e6; }
figure { margin: 1em 0 2em; } figure img { max-width: 100%; border: 1px solid #ddd; }
dl.meta { display: grid; grid-template-columns: max-content auto; gap: 0.2em 1em; }
dl.meta dt { font-weight: bold; }
"""


def _cell_html(c: str | Link) -> str:
    if isinstance(c, Link):
        return f'<td><a href="{html.escape(c.href)}">{html.escape(c.text)}</a></td>'
    return f"<td>{html.escape(c)}</td>"


def table_html(t: Table) -> str:
    """``<h2>`` title and the table; rows holding a "FAIL" cell are marked ``class="fail"``."""
    head = "".join(f"<th>{html.escape(h)}</th>" for h in t.header)
    body = []
    for row in t.rows:
        cls = ' class="fail"' if "FAIL" in row else ""
        body.append(f"<tr{cls}>" + "".join(_cell_html(c) for c in row) + "</tr>")
    css = f' class="{html.escape(t.css_class)}"' if t.css_class else ""
    return (f"<h2>{html.escape(t.title)}</h2>\n<table{css}><thead><tr>{head}</tr></thead>"
            f"<tbody>{''.join(body)}</tbody></table>")


def figure_html(f: Figure) -> str:
    """The figure with its PNG embedded (base64 data URL)."""
    data = base64.b64encode(f.png).decode("ascii")
    return (f"<figure><figcaption><h2>{html.escape(f.title)}</h2></figcaption>"
            f'<img alt="{html.escape(f.alt)}" src="data:image/png;base64,{data}"></figure>')


def image_file_html(src: str, title: str) -> str:
    """A figure showing the image file ``src`` (a URL relative to the page)."""
    return (f"<figure><figcaption><h2>{html.escape(title)}</h2></figcaption>"
            f'<img alt="{html.escape(title)}" src="{html.escape(src)}"></figure>')


def verdict_html(text: str, css_class: str, element_id: str) -> str:
    """The coloured verdict badge (``css_class``: PASS, FAIL, ABORTED or a health state such as leg_broken)."""
    return (f'<span class="verdict {html.escape(css_class)}" id="{html.escape(element_id)}">'
            f"{html.escape(text)}</span>")


def meta_html(items: Mapping[str, str]) -> str:
    """A definition list of ``name: value`` lines (the report's metadata block)."""
    body = "".join(f"<dt>{html.escape(k)}</dt><dd>{html.escape(str(v))}</dd>" for k, v in items.items())
    return f'<dl class="meta">{body}</dl>'


def preformatted_html(title: str, text: str) -> str:
    """``<h2>`` title and ``text`` verbatim (escaped) in a ``<pre>``."""
    return f"<h2>{html.escape(title)}</h2><pre>{html.escape(text)}</pre>"


def page_html(title: str, body: Sequence[str]) -> str:
    """A whole HTML document: ``title`` in the head, the report style, the ``body`` parts in order."""
    return "\n".join(["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
                      f"<title>{html.escape(title)}</title>", f"<style>{_STYLE}</style></head><body>",
                      *body, "</body></html>"])


def render_report(record: TestRecord, tables: Sequence[Table], figures: Sequence[Figure]) -> str:
    """The whole report as one HTML document with every image embedded.

    Parameters
    ----------
    record
        The test record (verdict, metadata, measurements).
    tables
        Summary tables, in order (the Table 3-style comparison first).
    figures
        Plots, in order.
    """
    failed = record.failed()
    meta = {
        "serial": record.serial, "operator": record.operator, "isolator": record.isolator,
        "variant": record.variant or "base limits", "formulation": record.formulation, "bench": record.bench,
        "faults": ", ".join(record.faults) or "none", "procedure": record.procedure,
        "procedure sha256": record.procedure_sha256, "software": record.software_version,
        "started (UTC)": record.started_utc, "finished (UTC)": record.finished_utc,
    }
    summary = (f"{len(record.measurements)} measurements, {len(failed)} failed"
               + (f"; legs named: {', '.join(map(str, record.failed_legs))}" if record.failed_legs else ""))
    if record.abort_reason:
        summary += f"; aborted: {record.abort_reason}"
    measurements = Table(
        "All measurements", ("measurement", "value", "low", "high", "units", "model", "outcome"),
        tuple((m.name, _num(m.value), _num(m.low), _num(m.high), m.units, _num(m.expected), m.outcome)
              for m in record.measurements), "measurements")
    return page_html(f"isobench acceptance {record.serial}: {record.verdict}", [
        f"<h1>Acceptance test — {html.escape(record.isolator)} serial {html.escape(record.serial)}</h1>",
        f'<p>{verdict_html(record.verdict, record.verdict, "verdict")} '
        f'<span id="summary">{html.escape(summary)}</span></p>',
        meta_html(meta),
        *(table_html(t) for t in tables),
        *(figure_html(f) for f in figures),
        table_html(measurements),
        "<h2>Recordings</h2><ul>" + "".join(
            f"<li>{html.escape(r.run)}: {html.escape(r.path)} <code>sha256 {r.sha256}</code></li>"
            for r in record.recordings) + "</ul>",
    ])


def _num(x: float | None) -> str:
    if x is None:
        return ""
    if x != x:  # NaN
        return "not measured"
    return f"{x:.4g}"
