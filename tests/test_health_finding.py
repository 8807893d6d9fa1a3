"""The finding a health report leads with, from replay summaries and stiffness tracks written out by hand."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from ident.dof import DOF_NAMES
from ident.health.tracks import FrequencyTracks
from procedures.health_finding import Finding, finding_of, interval_text, track_at_end
from procedures.health_report import fleet_order


def _tracks(times: list[float], leg_values: dict[int, list[float]], legs: int = 8) -> FrequencyTracks:
    w = len(times)
    frac = np.full((w, legs), 1.0)
    for leg, vals in leg_values.items():
        frac[:, leg - 1] = vals
    nan6 = np.full((w, 6), np.nan)
    return FrequencyTracks(time_s=np.array(times), dofs=DOF_NAMES, frequency_hz=nan6, frequency_smoothed_hz=nan6,
                           frequency_sigma_hz=nan6, nominal_hz=np.ones(6), leg_fraction=frac,
                           leg_fraction_smoothed=frac.copy())


def _summary(state: str, leg: int | None, events: list[dict[str, Any]], **final: Any) -> dict[str, Any]:
    return {"file": f"/logs/{state}{leg}.tlog", "finding": "replay's own sentence", "duration_s": 60.0,
            "events": events, "final": {"state": state, "leg": leg, "probability": 0.987, **final}}


def test_the_track_severity_takes_the_last_windows_wholly_after_the_onset() -> None:
    # windows of 4 s centred every 2 s; onset at 9 s: the first window starting after it is centred at 12 s
    times = [2.0 * k for k in range(1, 15)]  # 2 … 28 s
    vals = [1.0, 1.0, 1.0, 1.0, 0.8, np.nan, 0.62, 0.58, 0.61, 0.57, 0.60, np.nan, 0.59, 0.63]
    row = next(t for t in track_at_end(_tracks(times, {4: vals}), 9.0, 4.0) if t.leg == 4)
    used = [0.57, 0.60, 0.59, 0.63, 0.61]  # the last five finite ones at centres ≥ 11 s: 18, 20, 22, 26, 28 s
    assert row.windows == 5 and row.t_first_s == 18.0 and row.t_last_s == 28.0
    assert row.median == pytest.approx(float(np.median(used))) and (row.low, row.high) == (0.57, 0.63)
    # no window starts after the onset: those centred after it are used, and said to be fewer
    row = next(t for t in track_at_end(_tracks(times, {4: vals}), 26.5, 4.0) if t.leg == 4)
    assert row.windows == 1 and row.median == 0.63


def test_a_degraded_leg_without_severity_keys_gets_the_track_value_and_says_so() -> None:
    times = [2.0 * k for k in range(1, 15)]
    vals = [1.0] * 5 + [0.61, 0.6, 0.59, 0.6, 0.62, 0.58, 0.6, 0.6, 0.61]
    s = _summary("leg_degraded", 3, [{"t_s": 10.25, "state": "leg_degraded", "leg": 3, "probability": 0.81}])
    f = finding_of(s, _tracks(times, {3: vals}), 4.0)
    assert f.headline == "Leg 3 degraded: stiffness 0.60 of nominal (0.58–0.62), from t = 10.25 s"
    assert f.severity is not None and f.severity.source == "track"
    assert "probability 0.987" in f.detail and "median of the last 5 window estimates (20.0–28.0 s)" in f.detail
    assert "about" not in f.headline + f.detail and "%" not in f.headline + f.detail
    bare = finding_of(s)  # nothing to estimate it from
    assert bare.headline == "Leg 3 degraded, from t = 10.25 s" and bare.severity is None
    assert "no stiffness estimate" in bare.detail


def test_the_replays_severity_keys_win_and_a_degrading_onset_is_named() -> None:
    events = [{"t_s": 300.0, "state": "leg_degrading", "leg": 7, "probability": 0.7,
               "stiffness_fraction": 0.8, "stiffness_interval": [0.72, 0.88]},
              {"t_s": 900.5, "state": "leg_degraded", "leg": 7, "probability": 0.9,
               "stiffness_fraction": 0.66, "stiffness_interval": [0.6, 0.72]}]
    s = _summary("leg_degraded", 7, events, stiffness_fraction=0.6, stiffness_interval=[0.52, 0.68])
    f = finding_of(s, _tracks([2.0, 4.0], {7: [0.9, 0.9]}), 4.0)
    assert f.headline == "Leg 7 degraded: stiffness 0.60 of nominal (0.52–0.68), from t = 900.50 s"
    assert f.severity is not None and f.severity.source == "diagnosis" and f.onset_s == 900.5
    assert f.first_named_s == 300.0 and "first named at t = 300.00 s (degrading)" in f.detail
    # only the onset event has the keys: its figures, said to be from then
    del s["final"]["stiffness_fraction"], s["final"]["stiffness_interval"]
    f = finding_of(s)
    assert f.headline.startswith("Leg 7 degraded: stiffness 0.66 of nominal (0.60–0.72)")
    assert "at t = 900.50 s" in f.detail


def test_intact_unknown_and_broken_findings() -> None:
    back = _summary("intact", None, [{"t_s": 5.0, "state": "leg_degraded", "leg": 2, "probability": 0.6},
                                     {"t_s": 7.0, "state": "intact", "leg": None, "probability": 0.7}],
                    stiffness_fraction=None)
    f = finding_of(back)
    assert f.headline == "Isolator intact at the end of the flight" and f.severity is None
    assert finding_of(_summary("intact", None, [])).headline == "Isolator intact"
    unknown = {"file": "x.tlog", "finding": "unknown: insufficient data (CRC failures 40 % of frames)",
               "events": [], "final": {"state": "unknown", "leg": None}, "duration_s": 3.0}
    f = finding_of(unknown)
    assert f.headline == unknown["finding"] and f.state == "unknown" and f.severity is None
    times = [2.0 * k for k in range(1, 10)]
    broken = _summary("leg_broken", 1, [{"t_s": 4.0, "state": "leg_broken", "leg": 1, "probability": 0.9}])
    f = finding_of(broken, _tracks(times, {1: [1.0, 1.0, 0.0, -0.01, -0.03, 0.01, -0.02, 0.0, -0.01]}), 4.0)
    assert f.headline == "Leg 1 broken: stiffness −0.01 of nominal (−0.03 to 0.01), from t = 4.00 s"
    assert interval_text(0.52, 0.68) == "0.52–0.68"


def test_fleet_order_is_worst_first() -> None:
    def fd(state: str, frac: float | None) -> Finding:
        s = _summary(state, None if state in ("intact", "unknown") else 1, [],
                     **({} if frac is None else {"stiffness_fraction": frac, "stiffness_interval": [frac, frac]}))
        return finding_of(s)

    cases = [("a", fd("intact", None)), ("b", fd("leg_degraded", 0.7)), ("c", fd("unknown", None)),
             ("d", fd("leg_broken", 0.0)), ("e", fd("leg_degraded", 0.4)), ("f", fd("leg_degrading", 0.85)),
             ("g", fd("leg_degraded", None))]
    summaries = [{"file": name} for name, _ in cases]
    order = fleet_order(summaries, [f for _, f in cases])
    assert [cases[i][0] for i in order] == ["d", "e", "b", "g", "f", "c", "a"]
