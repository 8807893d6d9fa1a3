"""Procedure files, measurements and test records."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from ident.errors import InputError
from procedures.measurements import judge, relative_band
from procedures.procedure_file import load_procedure
from procedures.test_record import RecordingRef, TestRecord, read_record, write_record

PROCEDURES = Path(__file__).resolve().parent.parent / "procedures"
PAPER = PROCEDURES / "paper_acceptance.toml"


def test_paper_procedure_reads() -> None:
    proc = load_procedure(PAPER)
    assert [r.axis for r in proc.runs] == ["Tx", "Ty", "Tz", "Rx", "Ry", "Rz"]
    assert {r.device for r in proc.runs[:3]} == {"shaker"} and {r.device for r in proc.runs[3:]} == {"stage"}
    assert all(r.from_hz == 1.0 and r.to_hz == 30.0 for r in proc.runs)
    assert proc.isolator == PROCEDURES / "isolators" / "paper.toml"
    assert proc.limits.frequency_tolerance == 0.05 and proc.limits.mac_min == 0.9
    assert len(proc.sha256) == 64 and proc.formulation == "rigid-body"


def test_variant_limits_override_the_base(tmp_path: Path) -> None:
    assert load_procedure(PAPER, variant="heavy-payload").limits.frequency_tolerance == 0.08
    with pytest.raises(InputError, match="no variant 'nope'"):
        load_procedure(PAPER, variant="nope")


def _variant(tmp_path: Path, old: str, new: str) -> Path:
    text = PAPER.read_text()
    assert old in text
    path = tmp_path / "proc.toml"
    path.write_text(text.replace(old, new, 1).replace('"isolators/paper.toml"', f'"{PROCEDURES}/isolators/paper.toml"')
                    .replace('"benches/sim.toml"', f'"{PROCEDURES}/benches/sim.toml"'))
    return path


@pytest.mark.parametrize("old, new, field", [
    ('amplitude = "1mm"', 'amplitude = "1deg"', "runs[0].amplitude"),
    ('amplitude = "0.2deg"', 'amplitude = "loud"', "runs[3].amplitude"),
    ('axis = "Tx"', 'axis = "Tw"', "runs[0].axis"),
    ("to_hz = 30.0", "to_hz = 0.5", "to_hz"),
    ("mac_min = 0.9", "mac_min = 1.5", "acceptance.mac_min"),
    ('formulation = "rigid-body"', 'formulation = "exact"', "formulation"),
    ("repeats = 1", "repeat = 1", "defaults"),
])
def test_bad_procedure_names_the_field(tmp_path: Path, old: str, new: str, field: str) -> None:
    path = _variant(tmp_path, old, new)
    if not (PROCEDURES / "benches" / "sim.toml").exists():
        pytest.skip("bench file not yet present")
    with pytest.raises(InputError) as info:
        load_procedure(path)
    assert field.split(".")[-1] in str(info.value) and str(path) in str(info.value)


def test_analysis_table_chooses_the_sweep_method(tmp_path: Path) -> None:
    assert load_procedure(PROCEDURES / "paper_acceptance.toml").sweep_method == "tracking"
    assert load_procedure(PROCEDURES / "rehearsal.toml").sweep_method == "fft"
    for table, field in (('[analysis]\nsweep_method = "wavelet"\n', "sweep_method"),
                         ('[analysis]\nmethod = "fft"\n', "method")):
        path = _variant(tmp_path, "[acceptance]", table + "\n[acceptance]")
        with pytest.raises(InputError) as info:
            load_procedure(path)
        assert field in str(info.value) and str(path) in str(info.value), info.value


def test_repeats_expand_runs(tmp_path: Path) -> None:
    if not (PROCEDURES / "benches" / "sim.toml").exists():
        pytest.skip("bench file not yet present")
    path = _variant(tmp_path, "repeats = 1", "repeats = 2")
    names = [r.name for r in load_procedure(path).runs]
    assert names[:2] == ["Tx-1", "Tx-2"] and len(names) == 12


def test_measurement_outcomes() -> None:
    assert judge("a", "g", "s", 1.0, low=0.0, high=2.0).outcome == "PASS"
    assert judge("a", "g", "s", 2.5, low=0.0, high=2.0).outcome == "FAIL"
    assert judge("a", "g", "s", float("nan"), low=0.0).outcome == "FAIL"
    m = relative_band("f", "frequency", "Tx", 6.9, expected=6.614, tolerance=0.05, units="Hz")
    assert m.outcome == "PASS" and m.low == pytest.approx(6.614 * 0.95)
    assert relative_band("f", "frequency", "Tx", 7.0, expected=6.614, tolerance=0.05, units="Hz").outcome == "FAIL"


def test_record_round_trip(tmp_path: Path) -> None:
    rec = TestRecord(serial="SN1", operator="op", started_utc="2026-12-12T00:00:00Z",
                     finished_utc="2026-12-12T00:10:00Z", software_version="0.1.0", procedure="p.toml",
                     procedure_sha256="0" * 64, isolator="paper", variant="", formulation="rigid-body",
                     bench="simulated", faults=("broken-leg:6",),
                     recordings=(RecordingRef("Tx", "Tx.mcap", "1" * 64),),
                     measurements=(judge("x", "g", "s", float("nan"), low=0.0),
                                   judge("y", "g", "s", 1.0, high=2.0)),
                     verdict="FAIL", failed_legs=(6,))
    write_record(rec, tmp_path / "record.json")
    back = read_record(tmp_path / "record.json")
    assert back.verdict == "FAIL" and back.exit_code == 1 and back.failed_legs == (6,)
    assert math.isnan(back.measurements[0].value) and back.measurements[1] == rec.measurements[1]
    assert [m.name for m in back.failed()] == ["x"]
