"""The flight report and the fleet page as people read them: parsed HTML, and opened in headless Chromium.

Four simulated flights (bench/sim/flight.py, written as real tlogs) go through ``isobench health replay
--report``: intact, leg 3 broken at 8 s, leg 7 at 60 % from 8 s, and a flight whose payload IMU is absent
(unknown).  The truths are the simulator's faults and what pymavlink reads back from the written tlogs.
"""

from __future__ import annotations

import contextlib
import io
import json
import re
from dataclasses import dataclass, field
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import pytest
from headless_browser import headless_chromium, needs_chromium
from pymavlink import mavutil

from bench.faults import FLIGHT, leg_faults, parse_faults
from bench.sim.flight import FlightSimConfig, simulate_flight, write_flight_tlog
from procedures.cli import main
from procedures.flight_file import load_flight
from procedures.health_finding import finding_of
from procedures.health_report import report_folders, write_fleet_index

DURATION_S = 30.0
FAULT_S = 8.0
FLIGHTS: dict[str, tuple[str, ...]] = {"intact": (), "broken3": ("broken-leg:3@8",),
                                       "degraded7": ("degraded-leg:7:0.6@8",)}
TRUTH = {"intact": ("intact", None, None), "broken3": ("leg_broken", 3, 0.0), "degraded7": ("leg_degraded", 7, 0.6),
         "nopayload": ("unknown", None, None)}
NUM = r"(−?\d+\.\d\d)"
HEADLINE = re.compile(rf"^Leg (\d) (broken|degraded): stiffness {NUM} of nominal \({NUM}(?:–| to ){NUM}\), "
                      r"from t = (\d+\.\d\d) s$")

pytestmark = pytest.mark.slow


def _num(text: str) -> float:
    return float(text.replace("−", "-"))


@dataclass
class Page:
    """What a page holds: tables by class (rows of cell texts, links per row), images, texts by id, order."""

    tables: dict[str, list[list[str]]] = field(default_factory=dict)
    links: dict[str, list[list[str]]] = field(default_factory=dict)
    images: list[str] = field(default_factory=list)
    by_id: dict[str, str] = field(default_factory=dict)
    hrefs: dict[str, str] = field(default_factory=dict)
    order: list[str] = field(default_factory=list)
    text: str = ""


class _Parser(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.page = Page()
        self._table: str | None = None
        self._row: list[str] | None = None
        self._row_links: list[str] = []
        self._cell: list[str] | None = None
        self._ids: list[tuple[str, str, list[str]]] = []  # open elements with an id: (tag, id, text)
        self._in_body_text: list[str] = []
        self._skip = 0

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        if tag in ("style", "title"):
            self._skip += 1
        if tag == "table":
            self._table = a.get("class") or ""
            self.page.tables[self._table] = []
            self.page.links[self._table] = []
            self.page.order.append(f"table.{self._table}")
        elif tag == "tr" and self._table is not None:
            self._row, self._row_links = [], []
        elif tag in ("td", "th") and self._row is not None:
            self._cell = []
        elif tag == "a" and a.get("href"):
            if self._row is not None:
                self._row_links.append(str(a["href"]))
            if a.get("id"):
                self.page.hrefs[str(a["id"])] = str(a["href"])
        elif tag == "img":
            self.page.images.append(str(a.get("src")))
            self.page.order.append("img")
        if a.get("id"):
            self._ids.append((tag, str(a["id"]), []))
            self.page.order.append(f"#{a['id']}")

    def handle_endtag(self, tag: str) -> None:
        if tag in ("style", "title"):
            self._skip -= 1
        if tag in ("td", "th") and self._cell is not None and self._row is not None:
            self._row.append("".join(self._cell).strip())
            self._cell = None
        elif tag == "tr" and self._row is not None and self._table is not None:
            if self._row and not all(c == "" for c in self._row):
                self.page.tables[self._table].append(self._row)
                self.page.links[self._table].append(self._row_links)
            self._row = None
        elif tag == "table":
            self._table = None
        if self._ids and self._ids[-1][0] == tag:
            _, ident, text = self._ids.pop()
            self.page.by_id[ident] = "".join(text).strip()

    def handle_data(self, data: str) -> None:
        if self._skip:
            return
        if self._cell is not None:
            self._cell.append(data)
        for _, _, text in self._ids:
            text.append(data)
        self._in_body_text.append(data)

    def close(self) -> None:
        super().close()
        self.page.text = " ".join(self._in_body_text)


def parse(path: Path) -> Page:
    p = _Parser()
    p.feed(path.read_text(encoding="utf-8"))
    p.close()
    return p.page


def _tlog_truth(path: Path) -> dict[str, Any]:
    """Frames, HIGHRES_IMU messages per IMU id and messages per source, as pymavlink reads the tlog."""
    conn = mavutil.mavlink_connection(str(path))
    frames = 0
    imu: dict[int, int] = {}
    sources: dict[str, int] = {}
    while (m := conn.recv_msg()) is not None:
        if m.get_type() == "BAD_DATA":
            continue
        frames += 1
        key = f"{m.get_srcSystem()}/{m.get_srcComponent()} {m.get_type()}"
        sources[key] = sources.get(key, 0) + 1
        if m.get_type() == "HIGHRES_IMU":
            imu[m.id] = imu.get(m.id, 0) + 1
    conn.close()
    return {"frames": frames, "imu": imu, "sources": sources}


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The four flights written, replayed through the CLI with ``--report``; their JSON and tlog truths."""
    d = tmp_path_factory.mktemp("flights")
    fl = load_flight()
    logs, written = {}, {}
    for name, faults in FLIGHTS.items():
        cfg = FlightSimConfig(duration_s=DURATION_S, faults=leg_faults(parse_faults(faults, FLIGHT, 8)), seed=5)
        sim = simulate_flight(fl.spec, cfg)
        logs[name] = d / f"{name}.tlog"
        written[name] = write_flight_tlog(sim, logs[name])
        if name == "intact":  # the same flight with the payload IMU under an id the flight file does not map
            logs["nopayload"] = d / "nopayload.tlog"
            written["nopayload"] = write_flight_tlog(sim, logs["nopayload"], payload_id=5)
    report = d / "report"
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(["health", "replay", *map(str, logs.values()), "--json", "--report", str(report), "--quiet"])
    assert code == 1
    summaries = {Path(f["file"]).stem: f for f in json.loads(out.getvalue())["flights"]}
    return {"report": report, "logs": logs, "written": written, "summaries": summaries,
            "truth": {k: _tlog_truth(p) for k, p in logs.items()}}


@pytest.mark.parametrize("name", ["intact", "broken3", "degraded7", "nopayload"])
def test_flight_page_leads_with_the_finding_and_tabulates_the_replay(fleet: dict[str, Any], name: str) -> None:
    folder: Path = fleet["report"] / name
    page = parse(folder / "index.html")
    state, leg, fraction = TRUTH[name]
    headline = page.by_id["finding"]
    # the finding comes before every table and plot
    later = [i for i, x in enumerate(page.order) if x.startswith("table.") or x == "img"]
    assert later and page.order.index("#finding") < min(later)
    assert "about 50" not in page.text and "50 %" not in page.text
    if fraction is not None:
        m = HEADLINE.match(headline)
        assert m, headline
        assert int(m.group(1)) == leg and m.group(2) == ("broken" if state == "leg_broken" else "degraded")
        frac, lo, hi, onset = (_num(m.group(i)) for i in (3, 4, 5, 6))
        assert abs(frac - fraction) <= 0.1 and lo <= frac <= hi
        assert FAULT_S <= onset <= FAULT_S + 5.0
        assert page.by_id["state"] == f"LEG {leg} {m.group(2).upper()}"
        # the replay's own severity when it gives one, else the stiffness track's, and the page says which
        reported = fleet["summaries"][name]["final"].get("stiffness_fraction") is not None
        assert ("diagnosis" if reported else "from the stiffness track") in page.by_id["finding-detail"]
        legs = page.tables["legs"]
        # the legs table is the stiffness track's: the headline's own figure when it came from the track,
        # an independent estimate of the same fraction when the diagnosis gave one
        assert legs[1][0] == str(leg) and _num(legs[1][1]) == pytest.approx(frac, abs=0.1 if reported else 0.005)
        others = [_num(r[1]) for r in legs[2:]]
        assert len(others) == 7 and min(others) > 0.85  # the other legs are intact on the track
    elif state == "intact":
        assert headline == "Isolator intact" and page.by_id["state"] == "INTACT"
    else:
        assert headline.startswith("no base/payload IMU stream") and page.by_id["state"] == "UNKNOWN"
    # counts, sources and streams against pymavlink's reading of the same tlog
    truth = fleet["truth"][name]
    counts = dict((r[0], r[1]) for r in page.tables["counts"][1:])
    assert int(counts["frames (records) read"]) == truth["frames"] == fleet["written"][name]
    assert int(counts["MAVLink 2 frames"]) == truth["frames"] and counts["CRC failures"] == "0"
    sources = {r[0]: int(r[1]) for r in page.tables["sources"][1:]}
    assert sources == truth["sources"]
    streams = {r[0]: r for r in page.tables["streams"][1:]}
    header = page.tables["streams"][0]
    col = {h: i for i, h in enumerate(header)}
    wanted = {"base": 0} if name == "nopayload" else {"base": 0, "payload": 1}
    assert set(streams) == set(wanted)
    for role, imu_id in wanted.items():
        r = streams[role]
        assert int(r[col["samples"]]) + int(r[col["duplicates"]]) == truth["imu"][imu_id]
        assert r[col["IMU id"]] == str(imu_id) and float(r[col["rate (Hz)"]]) == pytest.approx(200.0, rel=1e-3)
    # the data-quality verdict
    quality = page.tables["quality"]
    verdict = quality[1]
    if name == "nopayload":
        assert verdict[:2] == ["verdict", "insufficient"] and verdict[-1] == "FAIL"
        assert any(r[0] == "reason" and "payload" in r[1] for r in quality)
    else:
        assert verdict[:2] == ["verdict", "sufficient"] and all(r[-1] != "FAIL" for r in quality[1:])
        lost = next(r for r in quality if r[0] == "payload IMU samples lost")
        assert lost[1].startswith(f"{int(streams['payload'][col['samples']])} of ")
    events = page.tables["events"][1:]
    assert len(events) == len(fleet["summaries"][name]["events"])
    # plots next to the page, real PNGs
    for src in page.images:
        assert (folder / src).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(page.images) == (0 if name == "nopayload" else 3)
    assert (folder / page.hrefs["fleet-link"]).resolve() == (fleet["report"] / "index.html").resolve()


def test_fleet_page_lists_the_worst_first_and_links_every_flight(fleet: dict[str, Any]) -> None:
    report: Path = fleet["report"]
    page = parse(report / "index.html")
    rows = page.tables["flights"]
    col = {h: i for i, h in enumerate(rows[0])}
    body, links = rows[1:], page.links["flights"][1:]
    assert [r[0] for r in body] == ["broken3.tlog", "degraded7.tlog", "nopayload.tlog", "intact.tlog"]
    for r, href in zip(body, links, strict=True):
        stem = r[0].removesuffix(".tlog")
        state, leg, fraction = TRUTH[stem]
        s = fleet["summaries"][stem]
        assert r[col["final state"]] == {"leg_broken": "broken", "leg_degraded": "degraded"}.get(state, state)
        assert r[col["leg"]] == (str(leg) if leg else "—")
        assert float(r[col["duration (s)"]]) == pytest.approx(s["duration_s"], abs=0.05)
        assert float(r[col["duration (s)"]]) == pytest.approx(DURATION_S, abs=0.1)
        assert r[col["data quality"]] == ("insufficient" if stem == "nopayload" else "sufficient")
        if fraction is not None:
            reported = s["final"].get("stiffness_fraction") is not None
            assert abs(_num(r[col["stiffness / nominal"]]) - fraction) <= 0.1
            assert r[col["severity from"]] == ("diagnosis" if reported else "track")
        else:
            assert r[col["stiffness / nominal"]] == "—"
        assert href == [f"{stem}/index.html"] and (report / href[0]).is_file()
        assert parse(report / href[0]).by_id["finding"] == r[col["finding"]]
    tally = {r[0]: int(r[1]) for r in page.tables["tally"][1:]}
    assert tally == {"broken": 1, "degraded": 1, "unknown": 1, "intact": 1}
    assert page.images == ["fleet_summary.png"] and (report / "fleet_summary.png").read_bytes()[:4] == b"\x89PNG"


def test_report_folders_tell_logs_of_the_same_name_apart(tmp_path: Path) -> None:
    f = tmp_path / "fleet"
    files = [f / "a" / "flight.tlog", f / "c.tlog", f / "b" / "flight.tlog", f / "flight.bin", f / "c.tlog"]
    assert report_folders([str(p) for p in files]) == ["a__flight.tlog", "c.tlog", "b__flight.tlog", "flight.bin",
                                                       "c.tlog-2"]
    assert report_folders([str(f / "x.tlog"), str(f / "x.tlog")]) == ["x.tlog", "x.tlog-2"]
    assert report_folders([str(f / "one.tlog"), str(f / "two.bin")]) == ["one", "two"]


def test_fleet_logs_of_the_same_name_keep_their_own_pages(fleet: dict[str, Any], tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    """Two aircraft's folders, each with a ``flight.tlog``: two pages, each with its own log's finding, and
    the table names them apart."""
    logs = {"one": fleet["logs"]["broken3"], "two": fleet["logs"]["intact"]}
    for aircraft, log in logs.items():
        (tmp_path / "fleet" / aircraft).mkdir(parents=True)
        (tmp_path / "fleet" / aircraft / "flight.tlog").write_bytes(log.read_bytes())
    report = tmp_path / "report"
    assert main(["health", "fleet", str(tmp_path / "fleet"), "--report", str(report), "--quiet"]) == 1
    rows = {line.split()[0]: line.split()[1] for line in capsys.readouterr().out.splitlines()[2:-1]}
    assert rows == {"one/flight.tlog": "leg_broken", "two/flight.tlog": "intact"}
    for aircraft, truth in (("one", "broken3"), ("two", "intact")):
        d = json.loads((report / f"{aircraft}__flight.tlog" / "finding.json").read_text(encoding="utf-8"))
        assert d["file"] == str(tmp_path / "fleet" / aircraft / "flight.tlog") and d["state"] == TRUTH[truth][0]
    page = parse(report / "index.html")
    assert [r[0] for r in page.tables["flights"][1:]] == ["one/flight.tlog", "two/flight.tlog"]
    assert page.links["flights"][1:] == [["one__flight.tlog/index.html"], ["two__flight.tlog/index.html"]]


def test_finding_json_has_the_documented_keys(fleet: dict[str, Any]) -> None:
    text = (Path(__file__).resolve().parent.parent / "docs" / "contracts.md").read_text(encoding="utf-8")
    block = text[text.index("\n### Health report folder (`health replay|fleet --report DIR`)\n"):].split("```")[1]
    documented = set(re.findall(r'[{,]\s*"([A-Za-z_][\w.]*)"', block))
    for name in TRUTH:
        d = json.loads((fleet["report"] / name / "finding.json").read_text(encoding="utf-8"))
        assert set(d) == documented
        assert d["file"] == str(fleet["logs"][name]) and d["state"] == TRUTH[name][0] and d["leg"] == TRUTH[name][1]
        assert (d["stiffness_fraction"] is None) == (TRUTH[name][2] is None)


def test_severity_keys_of_the_replay_are_shown_when_present(fleet: dict[str, Any], tmp_path: Path) -> None:
    """When the replay's ``final`` and events carry ``stiffness_fraction`` / ``stiffness_interval`` the finding
    and the fleet page show those, not the track's."""
    s = json.loads(json.dumps(fleet["summaries"]["degraded7"]))
    s["final"].update({"stiffness_fraction": 0.61, "stiffness_interval": [0.53, 0.69]})
    for e in s["events"]:
        e.update({"stiffness_fraction": 0.64, "stiffness_interval": [0.5, 0.78]})
    f = finding_of(s)
    onset = s["events"][0]["t_s"]
    assert f.headline == f"Leg 7 degraded: stiffness 0.61 of nominal (0.53–0.69), from t = {onset:.2f} s"
    assert f.severity is not None and f.severity.source == "diagnosis"
    intact = fleet["summaries"]["intact"]
    write_fleet_index([intact, s], tmp_path)  # no flight pages here: the summaries alone
    page = parse(tmp_path / "index.html")
    rows = page.tables["flights"]
    col = {h: i for i, h in enumerate(rows[0])}
    assert rows[1][0] == "degraded7.tlog" and rows[1][col["stiffness / nominal"]] == "0.61"
    assert rows[1][col["interval"]] == "0.53–0.69" and rows[1][col["severity from"]] == "diagnosis"
    assert page.links["flights"][1] == []  # no page to link to


@pytest.mark.browser
@needs_chromium
def test_fleet_and_flight_pages_render_in_chromium(fleet: dict[str, Any], tmp_path: Path) -> None:
    from selenium.webdriver.common.by import By

    driver = headless_chromium(tmp_path / "profile", browser_log=True)
    report: Path = fleet["report"]

    def images_loaded(count: int) -> None:
        images = driver.find_elements(By.TAG_NAME, "img")
        assert len(images) == count
        for img in images:
            width = driver.execute_script("return arguments[0].complete && arguments[0].naturalWidth", img)
            assert width and width > 300, img.get_attribute("src")

    def no_errors() -> None:
        severe = [e for e in driver.get_log("browser") if e["level"] == "SEVERE"]
        assert severe == []

    try:
        driver.get((report / "index.html").as_uri())
        assert driver.title == "isobench health fleet"
        images_loaded(1)
        rows = driver.find_elements(By.CSS_SELECTOR, "table.flights tbody tr")
        names = [r.find_elements(By.TAG_NAME, "td")[0].text for r in rows]
        assert names == ["broken3.tlog", "degraded7.tlog", "nopayload.tlog", "intact.tlog"]
        findings = {n: r.find_elements(By.TAG_NAME, "td")[-1].text for n, r in zip(names, rows, strict=True)}
        no_errors()
        fleet_url = driver.current_url
        for name in names:
            driver.get(fleet_url)
            driver.find_element(By.LINK_TEXT, name).click()  # the link resolves to the flight's page
            stem = name.removesuffix(".tlog")
            assert driver.current_url == (report / stem / "index.html").as_uri()
            finding = driver.find_element(By.ID, "finding")
            assert finding.is_displayed() and finding.text == findings[name]
            first_table = driver.find_element(By.TAG_NAME, "table")
            assert finding.location["y"] < first_table.location["y"]
            state, leg, fraction = TRUTH[stem]
            badge = driver.find_element(By.ID, "state")
            assert state in (badge.get_attribute("class") or "").split()
            if fraction is not None:
                m = HEADLINE.match(finding.text)
                assert m and int(m.group(1)) == leg and abs(_num(m.group(3)) - fraction) <= 0.1
            for css in ("events", "quality", "counts", "sources", "streams"):
                assert driver.find_element(By.CSS_SELECTOR, f"table.{css}").is_displayed(), css
            events = driver.find_elements(By.CSS_SELECTOR, "table.events tbody tr")
            assert len(events) == len(fleet["summaries"][stem]["events"]) and (fraction is None) == (not events)
            frames = driver.find_element(By.XPATH, "//table[@class='counts']//tr[td[1]='frames (records) read']/td[2]")
            assert int(frames.text) == fleet["truth"][stem]["frames"]
            images_loaded(0 if stem == "nopayload" else 3)
            no_errors()
            driver.find_element(By.ID, "fleet-link").click()
            assert driver.current_url == fleet_url and driver.title == "isobench health fleet"
        shot = tmp_path / "fleet.png"
        driver.save_screenshot(str(shot))
        assert shot.stat().st_size > 10_000
    finally:
        driver.quit()
