"""Start-up of the ``isobench`` command: which modules each path imports (structural, not timed).

``isobench --help``/``--version`` build the parser of every command family; that must not import numpy,
scipy, matplotlib, python-can or the campaign machinery.  ``record info`` may import numpy and mcap
(it reads the recording) but not scipy, matplotlib or python-can.  The timed figure is in
``benchmarks/bench_cli.py``.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent
HEAVY = ("numpy", "scipy", "matplotlib", "can", "mcap", "tqdm", "dask", "pymavlink", "cantools", "filterpy",
         "procedures.campaign", "importlib.metadata")


def _loaded_after(code: str) -> list[str]:
    probe = f"import json, sys\n{code}\nprint(json.dumps([m for m in {HEAVY!r} if m in sys.modules]))"
    out = subprocess.run([sys.executable, "-c", probe], cwd=REPO_ROOT, check=True, capture_output=True, text=True)
    return list(json.loads(out.stdout.strip().splitlines()[-1]))


def test_building_the_parser_imports_nothing_heavy() -> None:
    assert _loaded_after("import procedures.cli as c\nc.build_parser()") == []


def test_record_info_imports_no_scipy_matplotlib_or_python_can() -> None:
    loaded = _loaded_after("import procedures.cli_record\nimport bench.recording")
    assert "numpy" in loaded  # the probe sees real imports
    assert not {"scipy", "matplotlib", "can", "procedures.campaign"} & set(loaded)


def test_version_prints_to_stdout_and_exits_0() -> None:
    out = subprocess.run([sys.executable, "-m", "procedures.cli", "--version"], cwd=REPO_ROOT, capture_output=True,
                         text=True)
    assert out.returncode == 0
    assert out.stdout.startswith("isobench ") and out.stderr == ""


def test_help_lists_every_command_family() -> None:
    out = subprocess.run([sys.executable, "-m", "procedures.cli", "--help"], cwd=REPO_ROOT, capture_output=True,
                         text=True)
    assert out.returncode == 0
    for family in ("model", "bench", "record", "ident", "campaign", "report", "health"):
        assert family in out.stdout
