"""Command-line start-up: whole-process wall time of ``isobench`` commands against ``python -c pass``.

Each command runs as ``python -m procedures.cli …`` in a fresh interpreter (what a user's shell does),
best of several runs, interleaved with the baseline ``python -c pass`` so both see the same machine load:

* ``--help`` and ``--version``: the parser of every command family, nothing heavy imported;
* ``record info RUN.mcap``: a short simulated bench recording (a 2-second sweep), summarised.

The issue's target is absolute: each command under 0.3 s.  The ratio is baseline / figure (≤ 1, how close
to a bare interpreter the command starts); the target ratio is baseline / 0.3 s, so a command passes
exactly when it takes under 0.3 s.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.framework import BenchmarkResult

REPO_ROOT = Path(__file__).resolve().parent.parent
TARGET_S = 0.3
REPEAT = 7


def _wall(args: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, *args], cwd=REPO_ROOT, check=True, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def _small_recording(path: Path) -> None:
    subprocess.run([sys.executable, "-m", "procedures.cli", "bench", "sweep", "--sim", "--axis", "Tz", "--from", "20",
                    "--to", "22", "--rate", "60", "--amplitude", "0.1g", "--quiet", "-o", str(path)],
                   cwd=REPO_ROOT, check=True, stdout=subprocess.DEVNULL)


def run() -> list[BenchmarkResult]:
    with tempfile.TemporaryDirectory() as tmp:
        rec = Path(tmp) / "small.mcap"
        _small_recording(rec)
        commands = {"--help": ["--help"], "--version": ["--version"], "record info": ["record", "info", str(rec)]}
        baseline = float("inf")
        best = dict.fromkeys(commands, float("inf"))
        for _ in range(REPEAT):
            baseline = min(baseline, _wall(["-c", "pass"]))
            for name, args in commands.items():
                best[name] = min(best[name], _wall(["-m", "procedures.cli", *args]))
        size = rec.stat().st_size
    out = []
    for name, t in best.items():
        what = f"isobench {name}" + (f" ({size / 1e3:.0f} kB recording)" if name == "record info" else "")
        out.append(BenchmarkResult(
            name=f"start-up of {what} (whole process, target < {TARGET_S:g} s)", figure=t, baseline=baseline,
            unit="s", ratio=baseline / t, target_ratio=baseline / TARGET_S, higher_is_better=False,
            note=f"{t:.3f} s against python -c pass {baseline:.3f} s ({t - baseline:.3f} s of isobench); best of "
                 f"{REPEAT}; target ratio = baseline / {TARGET_S:g} s"))
    return out
