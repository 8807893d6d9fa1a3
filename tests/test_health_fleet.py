"""``isobench health fleet``: the table, the summary figure, progress across flights, worker processes and a
dask LocalCluster, small per-flight results."""

from __future__ import annotations

import json
import pickle
import sys
from pathlib import Path

import numpy as np
import pytest

from procedures.cli import main
from procedures.fleet_summary import fleet_row, fleet_rows, severity, table_text, tally
from procedures.flight_replay import _replay_job, replay_many


@pytest.fixture(scope="module")
def fleet_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("fleet")
    for name, args in (("a_intact", []), ("b_broken3", ["--fault", "broken-leg:3@6"]),
                       ("c_degraded5", ["--fault", "degraded-leg:5:0.5@4"])):
        assert main(["health", "simulate", "--duration", "14", "--seed", "21", "-o", str(d / f"{name}.tlog"),
                     *args]) == 0
    (d / "notes.txt").write_text("not a flight log\n")  # passed over: its content is no log
    return d


def test_fleet_table_summary_and_figure(capsys: pytest.CaptureFixture[str], fleet_dir: Path,
                                        tmp_path: Path) -> None:
    png = tmp_path / "fig" / "fleet.png"
    code = main(["health", "fleet", str(fleet_dir), "--workers", "2", "--plot", str(png), "--quiet"])
    out = capsys.readouterr().out.splitlines()
    assert code == 1  # a flight ends with a leg fault
    header, rule, *body = out[:-1]
    assert header.split()[:3] == ["flight", "final", "state"] and set(rule) <= {"-", " "}
    cells = {line.split()[0]: line.split() for line in body}
    assert set(cells) == {"a_intact.tlog", "b_broken3.tlog", "c_degraded5.tlog"}
    assert cells["a_intact.tlog"][1:4] == ["intact", "–", "1.00"]
    assert cells["b_broken3.tlog"][1:4] == ["leg_broken", "3", "0.00"]
    assert cells["c_degraded5.tlog"][1:3] == ["leg_degraded", "5"]
    assert out[-1] == "summary: intact: 1, leg_broken 3: 1, leg_degraded 5: 1"
    from matplotlib.image import imread

    img = imread(png)
    assert img.ndim == 3 and img.shape[0] > 300 and img.shape[1] > 500
    assert float(np.std(img[..., :3])) > 0.05  # drawn, not blank


def test_progress_runs_across_flights_in_finishing_order(fleet_dir: Path) -> None:
    files = sorted(str(p) for p in fleet_dir.glob("*.tlog"))
    calls: list[tuple[int, int]] = []
    out = replay_many(files, workers=2, progress=lambda d, t: calls.append((d, t)))
    assert calls == [(1, 3), (2, 3), (3, 3)]
    assert [Path(s["file"]).name for s in out] == [Path(f).name for f in files]  # results in the order given


def test_progress_bar_is_drawn_on_a_terminal(capsys: pytest.CaptureFixture[str],
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    from procedures.cli_health import progress_printer

    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    assert progress_printer(quiet=True) is None
    update = progress_printer(quiet=False)
    assert update is not None
    for k in range(1, 5):
        update(k, 4)
    err = capsys.readouterr().err
    assert "flights" in err and "4/4" in err


def test_a_job_returns_only_a_small_summary(fleet_dir: Path) -> None:
    s = _replay_job(str(fleet_dir / "b_broken3.tlog"), None, None)
    assert len(pickle.dumps(s)) < 64_000  # what travels back from a worker: no sample arrays
    assert s["final"]["state"] == "leg_broken" and s["final"]["leg"] == 3


def test_severity_uses_the_stated_stiffness_fraction() -> None:
    assert severity({"state": "leg_degraded", "leg": 2, "stiffness_fraction": 0.62,
                     "stiffness_interval": [0.55, 0.7]}) == (0.62, (0.55, 0.7))
    assert severity({"state": "intact", "leg": None}) == (1.0, None)
    assert severity({"state": "leg_broken", "leg": 4}) == (0.0, None)
    assert severity({"state": "leg_degraded", "leg": 4}) == (None, None)
    assert severity({"state": "unknown", "leg": None}) == (None, None)
    row = fleet_row({"file": "/x/f.tlog", "final": {"state": "leg_degraded", "leg": 6, "probability": 0.93,
                                                    "stiffness_fraction": 0.4, "stiffness_interval": [0.3, 0.5]},
                     "events": [{"t_s": 12.5, "state": "leg_degraded", "leg": 6, "probability": 0.7}],
                     "duration_s": 60.0, "data_quality": {"verdict": "sufficient"}})
    assert (row.fraction, row.interval, row.since_s, row.key) == (0.4, (0.3, 0.5), 12.5, "leg_degraded 6")
    text = table_text([row])
    assert "0.40 [0.30, 0.50]" in text and "12.5" in text and "sufficient" in text


def test_tally_and_unknown_rows() -> None:
    rows = fleet_rows([{"file": f"f{i}.tlog", "final": {"state": s, "leg": leg}, "events": [], "duration_s": 1.0}
                       for i, (s, leg) in enumerate([("intact", None), ("unknown", None), ("intact", None),
                                                     ("leg_broken", 2)])])
    assert tally(rows) == {"intact": 2, "leg_broken 2": 1, "unknown": 1}
    from matplotlib.patches import Rectangle

    from procedures.fleet_plots import fleet_summary_figure
    from procedures.health_finding import finding_of, state_word

    summaries = [{"file": f"f{i}.tlog", "final": {"state": s, "leg": leg}, "events": [], "duration_s": 1.0}
                 for i, (s, leg) in enumerate([("intact", None), ("unknown", None), ("intact", None)])]
    fig = fleet_summary_figure([str(s["file"]) for s in summaries], [finding_of(s) for s in summaries])
    bars = fig.axes[0]
    assert [t.get_text() for t in bars.get_xticklabels()] == [state_word("unknown"), state_word("intact")]
    assert sorted(p.get_height() for p in bars.patches if isinstance(p, Rectangle)) == [1, 2]


@pytest.mark.slow
def test_fleet_on_a_local_dask_cluster_of_processes(capsys: pytest.CaptureFixture[str], fleet_dir: Path) -> None:
    pytest.importorskip("distributed")
    code = main(["health", "fleet", str(fleet_dir), "--dask", "local", "--workers", "2", "--json", "--quiet"])
    doc = json.loads(capsys.readouterr().out)
    assert code == 1
    assert doc["summary"] == {"intact": 1, "leg_broken 3": 1, "leg_degraded 5": 1}
    assert [Path(f["file"]).name for f in doc["flights"]] == ["a_intact.tlog", "b_broken3.tlog",
                                                              "c_degraded5.tlog"]
