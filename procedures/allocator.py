"""Allocator settings for the flight replays: large numpy arrays reused from the heap, not mapped afresh.

glibc's malloc serves every block above its mmap threshold (which it never raises above 32 MiB) with a new
``mmap`` and unmaps it on ``free``.  A one-hour 200 Hz flight's (n, 6) float arrays are 35 MB each, so every
such array a replay makes is faulted in page by page, zero-filled by the kernel, and handed back when freed:
about 48 000 page faults and 0.8 s of CPU a flight, every flight.  With mmap disabled for malloc and the heap's
trimming off, a freed block stays in the heap and the next flight's arrays reuse it.  The price is that a worker
keeps its largest flight's peak until it exits (the fleet's memory stays bounded by that peak per worker).

Only the processes that replay flights are set: this one (:func:`tune_allocator`, also the initializer of the
fleet's worker processes) and the dask ``LocalCluster`` workers the fleet starts (:data:`ALLOCATOR_ENV`, set
before they are spawned, as dask itself sets ``MALLOC_TRIM_THRESHOLD_`` to 64 KiB for its workers by default:
glibc reads these when a process starts).  Elsewhere (another C library, or a remote dask cluster) nothing is
changed.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys
from functools import lru_cache

M_TRIM_THRESHOLD = -1
M_MMAP_MAX = -4
NO_TRIM = 2 ** 31 - 1
"""Bytes of free heap top kept before malloc gives memory back to the system (mallopt's largest: 2 GiB)."""

ALLOCATOR_ENV = {"MALLOC_MMAP_MAX_": "0", "MALLOC_TRIM_THRESHOLD_": str(NO_TRIM)}
"""The same settings as environment variables, for worker processes started afresh (glibc reads them at start)."""


@lru_cache(maxsize=1)
def tune_allocator() -> bool:
    """Turn off malloc's mmap use and heap trimming in this process (glibc on Linux); True when set.

    Idempotent; does nothing (False) on other platforms or C libraries.
    """
    if not sys.platform.startswith("linux"):
        return False
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    return bool(mallopt(M_MMAP_MAX, 0)) and bool(mallopt(M_TRIM_THRESHOLD, NO_TRIM))
