"""docs/contracts.md against real outputs: the documented JSON keys are exactly the keys the commands print."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ident.identification.comparison import model_transmissibility_at_payload_centre
from ident.identification.frf.types import MeasuredFRF
from ident.identification.uff import write_uff
from ident.model.isolator_file import IsolatorSpec
from procedures.cli import main

CONTRACTS = Path(__file__).resolve().parent.parent / "docs" / "contracts.md"
# a key opens an object or follows a comma; a value follows ':' or '|'
_KEY = re.compile(r'[{,]\s*"([A-Za-z_][\w.]*)"')


def documented_keys(heading: str) -> set[str]:
    """Every key named in the first code block after the section title ``heading``."""
    text = CONTRACTS.read_text(encoding="utf-8")
    start = text.index(f"\n{heading}\n")
    block = text[start:].split("```")[1]
    return set(_KEY.findall(block))


def json_keys(obj: Any, skip: frozenset[str] = frozenset()) -> set[str]:
    """Every key of every object in ``obj``; the values under ``skip`` keys (data-named maps) not entered."""
    out: set[str] = set()
    if isinstance(obj, dict):
        for k, v in obj.items():
            out.add(k)
            if k not in skip:
                out |= json_keys(v, skip)
    elif isinstance(obj, list):
        for v in obj:
            out |= json_keys(v, skip)
    return out


#: The keys of one ``lost_ranges`` item of ``record info --json`` (documented in docs/contracts.md).
LOST_RANGE_KEYS = frozenset({"offset", "bytes", "what", "reason", "start_s", "end_s", "range_from"})


def _run_json(capsys: pytest.CaptureFixture[str], *args: str) -> Any:
    assert main(list(args)) == 0
    return json.loads(capsys.readouterr().out)


def test_model_json_keys(capsys: pytest.CaptureFixture[str]) -> None:
    out = _run_json(capsys, "model", "--json")
    assert json_keys(out) == documented_keys("### `isobench model --json`")


def test_ident_modal_json_keys(paper_spec: IsolatorSpec, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = np.linspace(0.5, 60.0, 400)
    h = model_transmissibility_at_payload_centre(paper_spec.isolator, "rigid-body", f)
    write_uff(tmp_path / "h.uff", MeasuredFRF(f, h))
    out = _run_json(capsys, "ident", "modal", str(tmp_path / "h.uff"), "--json", "--band", "1:50", "--max-order", "12")
    assert len(out["modes"]) == 6
    assert json_keys(out) == documented_keys("### `isobench ident modal --json`")


def test_record_info_json_keys(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = tmp_path / "run.mcap"
    assert main(["bench", "sweep", "--sim", "--axis", "Tz", "--from", "20", "--to", "21", "--rate", "60",
                 "--amplitude", "0.1g", "--quiet", "-o", str(run)]) == 0
    capsys.readouterr()
    out = _run_json(capsys, "record", "info", str(run), "--json")
    data_maps = frozenset({"metadata", "excitation", "chunk_compressions"})
    assert out["events"] and out["sensors"] and out["attachments"] is not None
    keys = json_keys(out, data_maps)
    if not out["attachments"]:
        keys |= {"name", "media_type", "bytes"}
    if not out["lost_ranges"]:  # an intact file; the keys of a lost range: tests/test_damaged_recordings.py
        keys |= LOST_RANGE_KEYS
    assert keys == documented_keys("### `isobench record info RUN.mcap --json`")
    assert set(out["excitation"]) == documented_keys("### Excitation metadata")


def test_live_downlink_keys(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["health", "live", "--udp", "127.0.0.1:0", "--duration", "0.3"])
    out = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert code == 3
    assert json_keys(out["downlink"], frozenset({"frames"})) == documented_keys("#### `downlink` (live)") - \
        {"STATUSTEXT", "DEBUG_VECT"}
