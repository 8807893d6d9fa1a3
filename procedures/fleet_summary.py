"""The summary of a fleet of health replays: one row per flight (final state and severity), the tally, the table.

Built from the JSON summaries that :func:`procedures.flight_replay.replay_many` returns (small dicts, so a
fleet of any size is summarised without holding any flight's data).  The severity of a flight is the
affected leg's stiffness fraction: ``final["stiffness_fraction"]`` (and ``final["stiffness_interval"]``)
when the diagnosis states one; otherwise 1 for an intact isolator, 0 for a broken leg, and not stated
(None) for a degraded leg without an estimate or an unknown flight.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from procedures.health_finding import reported_stiffness

STATES = ("intact", "leg_degrading", "leg_degraded", "leg_broken", "unknown")


@dataclass(frozen=True)
class FleetRow:
    """One flight of the fleet.

    Attributes
    ----------
    file : str
    state : {"intact", "leg_degrading", "leg_degraded", "leg_broken", "unknown"}
        Final state.
    leg : int or None
        Affected leg (from 1).
    probability : float or None
        Posterior probability of the final state (None when unknown).
    fraction : float or None
        Stiffness fraction of the affected leg (1 intact, 0 broken), None when not stated.
    interval : (2,) tuple of float or None
        Interval of ``fraction``, when the diagnosis states one.
    since_s : float or None
        Time of the first event naming the final state and leg (s since the log's first message).
    duration_s : float
        Log duration (s).
    quality : str or None
        Data-quality verdict ("sufficient" / "insufficient").
    """

    file: str
    state: str
    leg: int | None
    probability: float | None
    fraction: float | None
    interval: tuple[float, float] | None
    since_s: float | None
    duration_s: float
    quality: str | None

    @property
    def key(self) -> str:
        """Tally key: the state, then the leg when there is one (``"leg_broken 3"``)."""
        return self.state if self.leg is None else f"{self.state} {self.leg}"


def _number(v: Any) -> float | None:
    return float(v) if isinstance(v, int | float) and math.isfinite(float(v)) else None


def severity(final: dict[str, Any]) -> tuple[float | None, tuple[float, float] | None]:
    """(stiffness fraction, its interval) of a flight's ``final`` object (see the module docstring)."""
    frac, interval = reported_stiffness(final)
    if frac is None:
        state = final.get("state")
        frac = 1.0 if state == "intact" else 0.0 if state == "leg_broken" else None
    return frac, interval


def fleet_row(summary: dict[str, Any]) -> FleetRow:
    """The row of one flight's JSON summary."""
    final = summary["final"]
    frac, interval = severity(final)
    since = next((float(e["t_s"]) for e in summary.get("events", ())
                  if e.get("state") == final["state"] and e.get("leg") == final.get("leg")), None)
    dq = summary.get("data_quality")
    return FleetRow(file=str(summary["file"]), state=str(final["state"]), leg=final.get("leg"),
                    probability=_number(final.get("probability")), fraction=frac, interval=interval,
                    since_s=since if final["state"] != "intact" else None,
                    duration_s=float(summary.get("duration_s", 0.0)),
                    quality=None if not dq else str(dq.get("verdict")))


def fleet_rows(summaries: Sequence[dict[str, Any]]) -> list[FleetRow]:
    """Rows of every flight, in the order given."""
    return [fleet_row(s) for s in summaries]


def tally(rows: Sequence[FleetRow]) -> dict[str, int]:
    """Flights per final state (and leg), keys sorted."""
    out: dict[str, int] = {}
    for r in rows:
        out[r.key] = out.get(r.key, 0) + 1
    return dict(sorted(out.items()))


def below_shared_folder(files: Sequence[str]) -> list[tuple[str, ...]]:
    """Each path's parts below the deepest folder all of ``files`` share (the file name alone for one file)."""
    paths = [Path(f).resolve() for f in files]
    if not paths:
        return []
    shared = Path(os.path.commonpath([p.parent for p in paths]))
    return [p.relative_to(shared).parts for p in paths]


def told_apart(files: Sequence[str], names: Sequence[str], separator: str) -> list[str]:
    """``names`` of ``files``, those alike replaced by their files' paths below the folder that group of files
    shares, parts joined by ``separator``."""
    out = list(names)
    alike: dict[str, list[int]] = {}
    for i, name in enumerate(names):
        alike.setdefault(name, []).append(i)
    for group in alike.values():
        if len(group) > 1:
            for i, parts in zip(group, below_shared_folder([files[i] for i in group]), strict=True):
                out[i] = separator.join(parts)
    return out


def flight_names(files: Sequence[str]) -> list[str]:
    """What a fleet's table and figures call each flight: its file name, or, for logs of the same name in
    different folders (``a/flight.tlog``, ``b/flight.tlog``), its path below the folder they share."""
    return told_apart(files, [Path(f).name for f in files], "/")


def _fmt(v: float | None, spec: str) -> str:
    return "–" if v is None else format(v, spec)


def table_text(rows: Sequence[FleetRow], width: int = 40) -> str:
    """A plain-text table: flight, final state, leg, stiffness [interval], probability, since, duration, data.

    Flights are named by :func:`flight_names`; names longer than ``width`` characters keep their end.
    """
    head = ("flight", "final state", "leg", "stiffness", "probability", "since (s)", "flight (s)", "data")
    body = []
    for r, name in zip(rows, flight_names([r.file for r in rows]), strict=True):
        name = name if len(name) <= width else "…" + name[-(width - 1):]
        stiff = _fmt(r.fraction, ".2f")
        if r.interval is not None:
            stiff += f" [{r.interval[0]:.2f}, {r.interval[1]:.2f}]"
        body.append((name, r.state, "–" if r.leg is None else str(r.leg), stiff, _fmt(r.probability, ".3f"),
                     _fmt(r.since_s, ".1f"), f"{r.duration_s:.1f}", r.quality or "–"))
    widths = [max(len(h), *(len(b[i]) for b in body)) if body else len(h) for i, h in enumerate(head)]
    right = {2, 3, 4, 5, 6}

    def line(cells: Sequence[str]) -> str:
        return "  ".join(c.rjust(w) if i in right else c.ljust(w) for i, (c, w) in enumerate(zip(cells, widths,
                                                                                                  strict=True)))

    rule = "  ".join("-" * w for w in widths)
    return "\n".join([line(head), rule, *(line(b) for b in body)])
