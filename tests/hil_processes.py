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
#: Nice value the processes of a hardware-in-the-loop test ask for: the served devices stand in for
#: hardware, which keeps real time whatever else the computer runs, and the host must keep up with them.
#: On a machine with more runnable jobs than cores, at the default priority, the devices' frames and
#: the host's heartbeats come hundreds of ms late and the runs abort on lost heartbeats.
PRIORITY = -10


def prioritised() -> None:
    """``preexec_fn``: run the child at :data:`PRIORITY` (every thread inherits it); unchanged when not permitted."""
    try:
        os.nice(PRIORITY - os.nice(0))
    except OSError:
        pass


def prioritise(pid: int) -> None:
    """Give the running process ``pid`` (its main thread) :data:`PRIORITY`; unchanged when not permitted."""
    try:
        os.setpriority(os.PRIO_PROCESS, pid, PRIORITY)
    except OSError:
        pass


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
                                        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env(),
                                        preexec_fn=prioritised)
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


def run_on_terminal(args: list[str], timeout_s: float = 300.0, columns: int = 200) -> tuple[int, str, str]:
    """Run ``args`` (at :data:`PRIORITY`) with stderr on a pseudo-terminal, as an operator sees it (progress bars).

    Returns
    -------
    (exit code, stdout, everything written to the terminal)
    """
    import fcntl
    import pty
    import struct
    import termios
    import threading

    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 50, columns, 0, 0))
    chunks: list[bytes] = []

    def drain() -> None:
        while True:
            try:
                data = os.read(master, 65536)
            except OSError:  # EIO: every writer closed the terminal
                return
            if not data:
                return
            chunks.append(data)

    try:
        proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=slave, stdin=subprocess.DEVNULL, env=env(),
                                preexec_fn=prioritised)
    finally:
        os.close(slave)
    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    try:
        out, _ = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise
    finally:
        reader.join(10.0)
        os.close(master)
    return int(proc.returncode), out.decode("utf-8", "replace"), b"".join(chunks).decode("utf-8", "replace")
