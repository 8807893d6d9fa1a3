"""Page faults of a large array freed and made again: the measure of :mod:`procedures.allocator`'s settings,
run in a subprocess (``python page_faults.py plain|tuned``) or on a dask worker."""

from __future__ import annotations

import resource
import sys

import numpy as np

#: Elements of the array made again: 48 MB of float64, above glibc's largest mmap threshold (32 MiB).
ELEMENTS = 6_000_000


def reallocation_faults(times: int = 10) -> int:
    """Minor page faults of this process while it makes and frees a 48 MB array ``times`` times, after a
    first allocation (which may fault whatever the settings)."""
    np.ones(ELEMENTS)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(times):
        a = np.ones(ELEMENTS)
        del a
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before


if __name__ == "__main__":
    if sys.argv[1] == "tuned":
        from procedures.allocator import tune_allocator

        assert tune_allocator()
    print(reallocation_faults())
