"""Fleet scale: ``isobench health fleet`` over a directory of 100 one-hour 200 Hz flights in ≤ 10 minutes,
with ``--workers 2`` and through a dask ``LocalCluster`` (``--dask local --workers 2``).

The flights are real tlogs written by ``isobench health simulate`` (two 200 Hz HIGHRES_IMU streams, ≈ 119 MB
an hour): ``ISOBENCH_FLEET_DISTINCT`` distinct flights (default 3: intact, a leg broken, a leg degraded,
different seeds) are simulated, then hard-linked to ``ISOBENCH_FLEET_FLIGHTS`` files (default 100) in one
directory, so the disk holds only the distinct ones and every replay reads a whole file (from the page cache
after the first).  ``ISOBENCH_FLEET_FLIGHT_S`` sets the flight length (default 3600 s), and
``ISOBENCH_FLEET_DASK_FLIGHTS`` how many of the files the dask run replays (default all); the budget scales
with the total flight time (600 s for 100 flight hours).  Each figure is the whole command's wall time,
start-up included, as a subprocess; the peak memory is that of the whole process tree (the command and its
workers), sampled every 0.2 s.  A run over fewer flights (e.g. ``ISOBENCH_FLEET_FLIGHTS=10``) states the wall
time projected to 100 flight hours (linear in the flight hours: each flight is one job) next to the budget.
Each figure also comes with the CPU time (user + system of the command and all its workers) per flight hour,
which depends less than the wall time on the other jobs of the machine (the note gives the load average).
The directory is removed afterwards.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from benchmarks.framework import BenchmarkResult

REPO = Path(__file__).resolve().parent.parent
BUDGET_S = 600.0  # for 100 flight hours
KINDS: tuple[list[str], ...] = ([], ["--fault", "broken-leg:3@1200"], ["--fault", "degraded-leg:5:0.5@600"])


def fleet_size() -> tuple[int, float, int]:
    """(flights, flight length in s, distinct flights) from the ISOBENCH_FLEET_* variables."""
    n = int(os.environ.get("ISOBENCH_FLEET_FLIGHTS", "100"))
    dur = float(os.environ.get("ISOBENCH_FLEET_FLIGHT_S", "3600"))
    distinct = int(os.environ.get("ISOBENCH_FLEET_DISTINCT", "3"))
    return n, dur, max(1, min(distinct, n))


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "procedures.cli", *args]


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def _simulate(path: Path, duration_s: float, k: int) -> float:
    kind = list(KINDS[k % len(KINDS)])
    if kind:  # fault times within the flight
        t = float(kind[1].rsplit("@", 1)[1])
        kind[1] = kind[1].rsplit("@", 1)[0] + f"@{min(t, duration_s / 3):g}"
    t0 = time.perf_counter()
    subprocess.run(_cli("health", "simulate", "--duration", f"{duration_s:g}", "--seed", str(500 + k), "-o",
                        str(path), *kind), check=True, env=_env(), stdout=subprocess.DEVNULL, cwd=REPO)
    return time.perf_counter() - t0


def make_fleet(folder: Path, n: int, duration_s: float, distinct: int) -> list[Path]:
    """``distinct`` simulated flights in ``folder``, hard-linked (or copied, where links fail) to ``n`` files."""
    folder.mkdir(parents=True, exist_ok=True)
    sources = [folder / f"flight_{k:03d}.tlog" for k in range(distinct)]
    with ProcessPoolExecutor(max_workers=min(2, distinct)) as pool:
        list(pool.map(_simulate, sources, [duration_s] * distinct, range(distinct)))
    files = list(sources)
    for i in range(distinct, n):
        target = folder / f"flight_{i:03d}.tlog"
        try:
            os.link(sources[i % distinct], target)
        except OSError:
            shutil.copyfile(sources[i % distinct], target)
        files.append(target)
    return files


def timed_tree(cmd: list[str]) -> tuple[float, float, str]:
    """(wall s, peak RSS of the process tree in MB, stdout) of running ``cmd``."""
    wall, peak, _, out = timed_tree_cpu(cmd)
    return wall, peak, out


def timed_tree_cpu(cmd: list[str]) -> tuple[float, float, float, str]:
    """(wall s, peak RSS of the process tree in MB, CPU s of the tree, stdout) of running ``cmd``.

    The CPU time is the user + system time of ``cmd`` and of every process it waited for (its workers).
    """
    import resource

    import psutil

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, cwd=REPO,
                            text=True)
    root = psutil.Process(proc.pid)
    peak = 0
    chunks: list[str] = []
    import threading

    reader = threading.Thread(target=lambda: chunks.append(proc.stdout.read() if proc.stdout else ""))
    reader.start()
    while proc.poll() is None:
        try:
            procs = [root, *root.children(recursive=True)]
            peak = max(peak, sum(p.memory_info().rss for p in procs if p.is_running()))
        except psutil.Error:
            pass
        time.sleep(0.2)
    reader.join()
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, peak / 1e6, cpu, "".join(chunks)


def run() -> list[BenchmarkResult]:
    n, dur, distinct = fleet_size()
    results: list[BenchmarkResult] = []
    with tempfile.TemporaryDirectory(dir=os.environ.get("ISOBENCH_FLEET_DIR")) as tmp:
        folder = Path(tmp) / "fleet"
        t0 = time.perf_counter()
        make_fleet(folder, n, dur, distinct)
        t_make = time.perf_counter() - t0
        files = sorted(folder.iterdir())
        n_dask = min(int(os.environ.get("ISOBENCH_FLEET_DASK_FLIGHTS", str(n))), n)
        for label, extra, m in (("--workers 2", ["--workers", "2"], n),
                                ("dask LocalCluster (--dask local --workers 2)", ["--dask", "local", "--workers", "2"],
                                 n_dask)):
            what = [str(folder)] if m == n else [str(p) for p in files[:m]]
            wall, peak_mb, cpu, out = timed_tree_cpu(_cli("health", "fleet", *what, "--json", "--quiet", *extra))
            la = os.getloadavg()
            doc = json.loads(out)
            flights = len(doc["flights"])
            hours = m * dur / 3600.0
            budget = BUDGET_S * hours / 100.0
            size_gb = sum(p.stat().st_size for p in files[:m]) / 1e9
            projected = "" if hours == 100 else f"projected to 100 flight hours {wall * 100 / hours:.0f} s; "
            results.append(BenchmarkResult(
                name=f"health fleet of {m} × {dur / 3600:g} h flights, {label}", figure=wall, baseline=budget,
                unit="s", ratio=budget / wall, target_ratio=1.0, higher_is_better=False,
                note=f"{flights} flights replayed ({hours:g} flight hours, {size_gb:.1f} GB of tlogs as named files, "
                     f"{distinct} distinct flights hard-linked), {hours * 3600 / wall:.0f}× flight time, {projected}"
                     f"CPU {cpu:.0f} s = {cpu / hours:.1f} s per flight hour; peak RSS of the process tree "
                     f"{peak_mb:.0f} MB, summary {doc['summary']}; load average {la[0]:.2f} / {la[1]:.2f} / "
                     f"{la[2]:.2f} on {os.cpu_count()} cores; baseline = the issue's budget (600 s per 100 flight "
                     f"hours); flights simulated in {t_make:.0f} s beforehand"))
            results.append(BenchmarkResult(
                name=f"health fleet CPU time per flight hour, {label}", figure=cpu / hours, baseline=2 * 6.0,
                unit="CPU s per flight hour", ratio=2 * 6.0 / (cpu / hours), target_ratio=None,
                higher_is_better=False,
                note="user + system CPU of the fleet command and its workers; baseline = what two cores can spend "
                     "per flight hour within the budget (2 × 600 s / 100 h)"))
    return results
