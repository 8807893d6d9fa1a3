"""Keeping third-party readers' console chatter off the caller's output.

pyulog prints warnings on stdout (which would corrupt a JSON result) and pymavlink's DataFlash indexer
writes one "bad header" line per skipped byte to the process's standard error.  :func:`captured_output`
collects both (Python's ``sys.stdout`` / ``sys.stderr`` and file descriptor 2) while a log is parsed.
"""

from __future__ import annotations

import contextlib
import io
import os
import sys
import tempfile
from collections.abc import Iterator


@contextlib.contextmanager
def captured_output() -> Iterator[io.StringIO]:
    """Collect what is printed inside the block (the StringIO holds the Python-level text).

    File descriptor 2 is pointed at a temporary file for the duration (output of other threads to
    standard error is then lost too); when it cannot be duplicated only Python's streams are captured.
    """
    buf = io.StringIO()
    for s in (sys.stdout, sys.stderr, sys.__stderr__):
        with contextlib.suppress(Exception):
            if s is not None:
                s.flush()
    try:
        saved = os.dup(2)
    except OSError:
        saved = -1
    with tempfile.TemporaryFile() as tmp:
        if saved >= 0:
            os.dup2(tmp.fileno(), 2)
        try:
            with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(buf):
                yield buf
        finally:
            with contextlib.suppress(Exception):
                if sys.__stderr__ is not None:
                    sys.__stderr__.flush()
            if saved >= 0:
                os.dup2(saved, 2)
                os.close(saved)
