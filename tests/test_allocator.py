"""The replays' allocator settings (:mod:`procedures.allocator`): a large array freed and made again reuses the
heap instead of faulting in fresh pages, in this process and in the dask workers the fleet starts."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

PAGE_FAULTS = Path(__file__).resolve().parent / "page_faults.py"
ROOT = PAGE_FAULTS.parent.parent


def _faults(mode: str) -> int:
    # glibc's defaults: no MALLOC_* variables (dask's nannies put theirs into the environment of the process
    # that starts them, and an earlier test may have started some)
    env = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
    out = subprocess.run([sys.executable, str(PAGE_FAULTS), mode], capture_output=True, text=True, check=True,
                         env=env)
    return int(out.stdout.split()[-1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_tuned_process_reuses_freed_arrays() -> None:
    plain, tuned = _faults("plain"), _faults("tuned")
    assert plain >= 100  # ten 48 MB arrays faulted in afresh (fewer faults where huge pages serve them)
    assert tuned <= plain // 20


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_fleet_local_cluster_workers_reuse_freed_arrays() -> None:
    from dask.distributed import Client
    from page_faults import reallocation_faults

    from procedures.flight_replay import local_cluster

    with local_cluster(1) as cluster, Client(cluster) as client:
        faults = list(client.run(reallocation_faults).values())
    assert faults and faults[0] < 5_000
