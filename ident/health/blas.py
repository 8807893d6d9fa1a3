"""Run numpy's OpenBLAS single-threaded for a while.

The diagnosis multiplies small matrices (≤ 18 rows) by long sample arrays; OpenBLAS splits those over its
threads, which on a busy machine (or in a pool of worker processes) costs more than it gains — about 2× here.
``single_threaded_blas()`` sets the thread count of the OpenBLAS library that numpy ships (found through
ctypes) to one and restores it afterwards; it does nothing when that library is not found.
"""

from __future__ import annotations

import ctypes
import glob
import os
from collections.abc import Iterator
from contextlib import contextmanager
from functools import lru_cache
from typing import Any

import numpy as np


@lru_cache(maxsize=1)
def _openblas() -> tuple[Any, Any] | None:
    here = os.path.join(os.path.dirname(np.__file__), os.pardir, "numpy.libs")
    for path in sorted(glob.glob(os.path.join(here, "libscipy_openblas*.so*"))):
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for suffix in ("64_", ""):
            get = getattr(lib, f"scipy_openblas_get_num_threads{suffix}", None)
            set_ = getattr(lib, f"scipy_openblas_set_num_threads{suffix}", None)
            if get is not None and set_ is not None:
                return get, set_
    return None


@contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Context in which numpy's OpenBLAS uses one thread (restored on exit)."""
    fns = _openblas()
    if fns is None:
        yield
        return
    get, set_ = fns
    before = int(get())
    set_(1)
    try:
        yield
    finally:
        set_(before)
