"""The acceptance report as a person sees it: opened in headless Chromium."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from headless_browser import headless_chromium, needs_chromium

from ident.identification.comparison import model_transmissibility_at_payload_centre
from ident.identification.frf.types import MeasuredFRF
from ident.model.isolator_file import IsolatorSpec
from procedures.acceptance import analyse, judge_analysis
from procedures.acceptance_report import write_report
from procedures.procedure_file import load_procedure
from procedures.test_record import TestRecord, Verdict

ROOT = Path(__file__).resolve().parent.parent

pytestmark = pytest.mark.browser


def _report(tmp: Path, spec: IsolatorSpec, broken: int | None) -> tuple[Path, TestRecord]:
    proc = load_procedure(ROOT / "procedures" / "paper_acceptance.toml")
    rng = np.random.default_rng(3)
    unit = spec.isolator if broken is None else spec.isolator.with_broken_leg(broken)
    f = np.logspace(np.log10(1.2), np.log10(25.0), 200)
    h = model_transmissibility_at_payload_centre(unit, "rigid-body", f)
    h = h * (1 + 0.005 * (rng.standard_normal(h.shape) + 1j * rng.standard_normal(h.shape)))
    analysis = analyse(MeasuredFRF(f, h), spec, "rigid-body")
    measurements, legs = judge_analysis(analysis, proc.limits)
    verdict: Verdict = "FAIL" if any(m.outcome == "FAIL" for m in measurements) else "PASS"
    record = TestRecord(serial="SN-42", operator="browser test", started_utc="2026-12-12T00:00:00Z",
                        finished_utc="2026-12-12T00:05:00Z", software_version="test", procedure=str(proc.path),
                        procedure_sha256=proc.sha256, isolator="paper", variant="", formulation="rigid-body",
                        bench="simulated", faults=(), recordings=(), measurements=tuple(measurements),
                        verdict=verdict, failed_legs=tuple(legs))
    path = write_report(tmp / "report.html", record, analysis, proc.limits.leg_stiffness_tolerance)
    return path, record


@needs_chromium
@pytest.mark.parametrize("broken", [None, 6])
def test_report_renders_in_chromium(tmp_path: Path, paper_spec: IsolatorSpec, broken: int | None) -> None:
    from selenium.webdriver.common.by import By

    path, record = _report(tmp_path, paper_spec, broken)
    driver = headless_chromium(tmp_path / "profile")
    try:
        driver.get(path.as_uri())
        verdict = driver.find_element(By.ID, "verdict")
        assert verdict.text == record.verdict == ("PASS" if broken is None else "FAIL")
        assert verdict.is_displayed()
        comparison = driver.find_element(By.CSS_SELECTOR, "table.comparison")
        rows = comparison.find_elements(By.CSS_SELECTOR, "tbody tr")
        assert [r.find_elements(By.TAG_NAME, "td")[0].text for r in rows] == ["Tx", "Ty", "Tz", "Rx", "Ry", "Rz"]
        images = driver.find_elements(By.TAG_NAME, "img")
        assert len(images) >= 5
        for img in images:
            width = driver.execute_script("return arguments[0].complete && arguments[0].naturalWidth", img)
            assert width and width > 300, img.get_attribute("alt")
        if broken is not None:
            summary = driver.find_element(By.ID, "summary").text
            assert f"legs named: {broken}" in summary
            failed_rows = driver.find_elements(By.CSS_SELECTOR, "table.measurements tr.fail")
            assert any(f"leg.{broken}.stiffness_ratio" in r.text for r in failed_rows)
        shot = tmp_path / "report.png"
        driver.save_screenshot(str(shot))
        assert shot.stat().st_size > 10_000
    finally:
        driver.quit()
