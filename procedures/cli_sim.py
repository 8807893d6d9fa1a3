"""``isobench sim serve``: the simulated bench's devices in their own process, on the bench file's bus.

::

    isobench sim serve --bench FILE [--isolator FILE] [--fault SPEC]... [--seed N] [--summary FILE.json]

Runs in real time until SIGINT or SIGTERM; then every drive ramps down, and a summary (device-side
frame counters, each drive's last host heartbeat and ramp-down time, alarms) is printed, and written as
JSON with ``--summary``.  A line ``serving bench NAME on INTERFACE:CHANNEL`` on stdout says the devices
are on the bus.  Exit codes: 0 stopped when told, 1 the bus failed while serving (one line), 2 bad input.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from pathlib import Path
from types import FrameType


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``sim`` and its sub-commands."""
    sim = sub.add_parser("sim", help="simulated bench devices in their own process (hardware-in-the-loop rehearsal)")
    ssub = sim.add_subparsers(dest="sim_command", required=True)
    sv = ssub.add_parser("serve", help="serve the bench file's simulated devices on its bus, in real time")
    sv.add_argument("--bench", type=Path, required=True, metavar="FILE",
                    help="bench configuration TOML (its [bus] is where the devices answer)")
    sv.add_argument("--isolator", type=Path, default=None, metavar="FILE",
                    help="isolator TOML (default: the bench file's sim.isolator)")
    sv.add_argument("--fault", action="append", default=[], metavar="SPEC",
                    help="inject a fault, e.g. broken-leg:6, drop-frames:0.01, no-heartbeat:shaker@5 (repeatable)")
    sv.add_argument("--seed", type=int, default=0, help="simulation seed (default 0)")
    sv.add_argument("--summary", type=Path, default=None, metavar="FILE.json",
                    help="also write the summary as JSON")
    sv.set_defaults(func=run_serve)


def run_serve(args: argparse.Namespace) -> int:
    """Handler of ``isobench sim serve``."""
    from bench.config import load_bench_config
    from bench.faults import BENCH, parse_faults
    from bench.sim.serve import BenchServer
    from ident.model.isolator_file import load_isolator

    config = load_bench_config(args.bench)
    isolator = load_isolator(args.isolator if args.isolator is not None else config.sim.isolator)
    faults = parse_faults(args.fault, BENCH, isolator.isolator.n_legs)
    server = BenchServer(config, isolator, faults, seed=args.seed)
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        print(f"serving bench {config.name} on {server.where} "
              f"({', '.join(server.sim.devices)}); SIGINT or SIGTERM stops", flush=True)
        summary = server.serve(stop)
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
    print(summary.text(), flush=True)
    if args.summary is not None:
        args.summary.write_text(json.dumps(summary.as_json(), indent=1), encoding="utf-8")
    if summary.error:
        print(f"isobench: error: {summary.error}", file=sys.stderr)
        return 1
    return 0
