"""The demo's acceptance campaign (``make demo``'s main step) against its 3-minute budget."""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.framework import BenchmarkResult, time_ratio

ROOT = Path(__file__).resolve().parent.parent
BUDGET_S = 180.0


def run() -> list[BenchmarkResult]:
    out = Path(tempfile.mkdtemp(prefix="isobench-demo-"))
    try:
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "procedures.cli", "campaign", "run",
                               str(ROOT / "procedures" / "paper_acceptance.toml"), "--sim", "--quiet",
                               "-o", str(out / "demo")], capture_output=True, text=True, cwd=ROOT)
        wall = time.perf_counter() - t0
    finally:
        shutil.rmtree(out, ignore_errors=True)
    verdict = next((line for line in proc.stdout.splitlines() if line.startswith("verdict")), "no verdict")
    return [time_ratio("demo acceptance campaign (6 runs, 1-30 Hz at 2 oct/min)", wall, BUDGET_S, 1.0,
                       note=f"{verdict}; baseline is the 180 s budget, not a measurement")]
