"""A local CAN bus across processes: the ``python-can-remote`` bridge on a free loopback port.

The bridge's server (``python -m can_remote``) relays every CAN (FD) frame between its websocket clients
on one python-can ``virtual`` channel; clients open ``can.Bus(interface="remote",
channel="ws://127.0.0.1:PORT/")``.  :class:`LocalBridge` starts it bound to 127.0.0.1 only, waits
until it accepts connections, and stops (or restarts) it — for rehearsals, tests and benchmarks.
"""

from __future__ import annotations

import re
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import IO

from bench.errors import BenchError

HOST = "127.0.0.1"


class BridgeError(BenchError):
    """The bridge could not be started."""


def free_port() -> int:
    """A TCP port free on the loopback interface now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((HOST, 0))
        return int(s.getsockname()[1])


class LocalBridge:
    """The python-can-remote server on 127.0.0.1.

    Parameters
    ----------
    port : int, optional
        TCP port (default: a free one).
    channel : str
        The server's virtual channel.
    log : path, optional
        Where the server's (verbose) output goes (default: discarded).
    """

    def __init__(self, port: int | None = None, channel: str = "bench", log: str | Path | None = None) -> None:
        self.port = port or free_port()
        self.channel = channel
        self.log = Path(log) if log is not None else None
        self.process: subprocess.Popen[bytes] | None = None
        self._log_file: IO[bytes] | None = None

    @property
    def url(self) -> str:
        """The clients' channel: ``ws://127.0.0.1:PORT/``."""
        return f"ws://{HOST}:{self.port}/"

    def start(self, timeout_s: float = 10.0) -> LocalBridge:
        """Start the server and wait until it accepts connections."""
        if self.process is not None:
            return self
        out: IO[bytes] | int = subprocess.DEVNULL
        if self.log is not None:
            self._log_file = self.log.open("ab")
            out = self._log_file
        self.process = subprocess.Popen(
            [sys.executable, "-m", "can_remote", "-i", "virtual", "-c", self.channel, "-H", HOST,
             "--port", str(self.port)], stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                self.process = None
                raise BridgeError(f"bridge on {self.url}: the server exited at start (port taken?)")
            try:
                with socket.create_connection((HOST, self.port), timeout=0.2):
                    return self
            except OSError:
                time.sleep(0.05)
        self.stop()
        raise BridgeError(f"bridge on {self.url}: not accepting connections after {timeout_s:g} s")

    def stop(self) -> None:
        """Stop the server (idempotent)."""
        p, self.process = self.process, None
        if p is not None:
            p.terminate()
            try:
                p.wait(5.0)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5.0)
        if self._log_file is not None:
            self._log_file.close()
            self._log_file = None

    def restart(self) -> None:
        """Stop the server and start it again on the same port (every client connection is lost)."""
        self.stop()
        self.start()

    def bench_file(self, bench: str | Path, out: str | Path) -> Path:
        """Write a copy of bench file ``bench`` to ``out`` whose bus is this bridge.

        The ``[bus]`` table's interface becomes ``remote`` and its channel :attr:`url`; relative paths of
        the ``[sim]`` table (the isolator) are made absolute so the copy works from anywhere.
        """
        src = Path(bench).resolve()
        text = src.read_text(encoding="utf-8")
        text = re.sub(r'(?m)^interface\s*=\s*"[^"]*"', 'interface = "remote"', text, count=1)
        text = re.sub(r'(?m)^channel\s*=\s*"[^"]*"', f'channel = "{self.url}"', text, count=1)

        def absolute(m: re.Match[str]) -> str:
            p = Path(m.group(2))
            return m.group(1) + (str(p) if p.is_absolute() else str((src.parent / p).resolve())) + '"'

        text = re.sub(r'(?m)^(isolator\s*=\s*")([^"]*)"', absolute, text)
        dest = Path(out)
        dest.write_text(text, encoding="utf-8")
        return dest

    def __enter__(self) -> LocalBridge:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
