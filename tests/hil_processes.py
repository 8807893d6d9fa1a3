"""Processes of the hardware-in-the-loop tests: ``isobench sim serve`` and host commands, each in its own process."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

REPO_ROOT = Path(__file__).resolve().parent.parent


def env() -> dict[str, str]:
    """The environment of a child process: this source tree first on the path."""
    e = dict(os.environ)
    e["PYTHONPATH"] = str(REPO_ROOT) + (os.pathsep + e["PYTHONPATH"] if e.get("PYTHONPATH") else "")
    return e


def isobench(*args: str | Path) -> list[str]:
    """The command line of ``isobench ARGS`` run from this tree."""
    return [sys.executable, "-m", "procedures.cli", *map(str, args)]


class Served:
    """``isobench sim serve --bench FILE`` in its own process, with its JSON summary."""

    def __init__(self, bench: Path, summary: Path, *extra: str, timeout_s: float = 30.0) -> None:
        self.summary_path = summary
        self.process = subprocess.Popen(isobench("sim", "serve", "--bench", bench, "--summary", summary, *extra),
                                        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env())
        assert self.process.stdout is not None
        deadline = time.monotonic() + timeout_s
        line = self.process.stdout.readline()
        if not line.startswith("serving bench") or time.monotonic() > deadline:
            self.process.kill()
            raise RuntimeError(f"sim serve did not start: {line!r} {self.process.communicate()[1][-2000:]}")
        self.stdout = line
        self.stderr = ""

    def stop(self, sig: int = signal.SIGTERM, timeout_s: float = 20.0) -> int:
        """Signal the process and wait for it; returns its exit code."""
        if self.process.poll() is None:
            self.process.send_signal(sig)
        out, err = self.process.communicate(timeout=timeout_s)
        self.stdout += out
        self.stderr += err
        return int(self.process.returncode)

    def summary(self) -> dict[str, Any]:
        data: dict[str, Any] = json.loads(self.summary_path.read_text(encoding="utf-8"))
        return data

    def kill(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
            self.process.communicate(timeout=20.0)
