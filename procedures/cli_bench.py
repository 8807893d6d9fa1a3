"""``isobench bench sweep``: run one excitation on the bench (or its simulation) and record it.

::

    isobench bench sweep --axis Tx --from 1 --to 100 --rate 2 --amplitude 0.5g [--bench FILE] [--sim]
                         [--fault SPEC]... [--stepped | --random DURATION] [--seed N] -o RUN.mcap

    isobench bench status  --bench FILE [--json]                  ping every device, measure the bus
    isobench bench stop    --bench FILE                           every drive to rest (STOP, then ABORT)
    isobench bench monitor --bench FILE [--record F.mcap] [--json] [--duration S] [--interval S]

Exit codes: 0 the excitation ran to its end (status: every device answered; stop: every drive
acknowledged), 2 bad input (one line; a command refused by the safety supervisor too: the recording left
behind says ``refused`` in its ``isobench.session`` metadata and events), 3 aborted by the bench's safety
supervisor or a device fault, or nothing useful recorded (the reason is printed and recorded; status: a
device did not answer; stop: a drive acknowledged neither STOP nor ABORT).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

DEFAULT_BENCH = Path(__file__).resolve().parent / "benches" / "sim.toml"
AXES = ("Tx", "Ty", "Tz", "Rx", "Ry", "Rz")


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not v > 0 or v != v or v == float("inf"):
        raise argparse.ArgumentTypeError(f"must be positive, got {text!r}")
    return v


def _non_negative(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not v >= 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"must be ≥ 0, got {text!r}")
    return v


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``bench`` and its sub-commands."""
    bench = sub.add_parser("bench", help="run excitations on the bench (or its simulation) and record them")
    bsub = bench.add_subparsers(dest="bench_command", required=True)
    sw = bsub.add_parser("sweep", help="sine sweep (or stepped sine / random) on one axis, recorded into one MCAP")
    sw.add_argument("--axis", required=True, choices=AXES, help="Tx, Ty, Tz (shaker) or Rx, Ry, Rz (rotary stage)")
    sw.add_argument("--from", dest="from_hz", type=_positive, required=True, metavar="HZ", help="start frequency")
    sw.add_argument("--to", dest="to_hz", type=_positive, required=True, metavar="HZ", help="end frequency")
    sw.add_argument("--rate", type=_positive, default=2.0, metavar="OCT_PER_MIN",
                    help="sweep rate in octaves per minute (default 2)")
    sw.add_argument("--amplitude", required=True, metavar="VALUE",
                    help="peak drive amplitude with its unit: 0.5g, 2mm (shaker), 1deg (stage); rms g for --random")
    sw.add_argument("--linear", action="store_true",
                    help="frequency linear in time (same duration as the log sweep of --rate)")
    mode = sw.add_mutually_exclusive_group()
    mode.add_argument("--stepped", action="store_true", help="stepped sine instead of a sweep")
    mode.add_argument("--random", type=_positive, metavar="DURATION_S",
                      help="random vibration of the isolator file's PSD (scaled by --amplitude in g) for DURATION_S")
    sw.add_argument("--steps-per-octave", type=_positive, default=6.0, help="stepped sine (default 6)")
    sw.add_argument("--dwell", type=_positive, default=1.0, metavar="S", help="stepped sine dwell (default 1 s)")
    sw.add_argument("--settle", type=_non_negative, default=0.5, metavar="S",
                    help="stepped sine settle (default 0.5 s)")
    sw.add_argument("--ramp", type=_non_negative, default=0.5, metavar="S", help="drive ramp up/down (default 0.5 s)")
    sw.add_argument("--bench", type=Path, default=None, metavar="FILE",
                    help=f"bench configuration TOML (default {DEFAULT_BENCH.name}, the simulated bench)")
    sw.add_argument("--isolator", type=Path, default=None, metavar="FILE",
                    help="isolator TOML (default: the bench file's sim.isolator, else the paper's)")
    sw.add_argument("--sim", action="store_true",
                    help="run against simulated devices (implied when the bench bus is 'virtual')")
    sw.add_argument("--realtime", action="store_true", help="simulate in real time (rehearsal) instead of fast")
    sw.add_argument("--fault", action="append", default=[], metavar="SPEC",
                    help="inject a fault into the simulation, e.g. broken-leg:6, degraded-leg:3:0.6, "
                         "drop-frames:0.01, no-heartbeat:shaker@5 (repeatable)")
    sw.add_argument("--seed", type=int, default=0, help="simulation seed (default 0)")
    sw.add_argument("--quiet", action="store_true", help="no progress bar")
    sw.add_argument("-o", "--output", type=Path, required=True, metavar="RUN.mcap", help="recording to write")
    sw.set_defaults(func=run_sweep)

    st = bsub.add_parser("status", help="ping every device: protocol, state, alarms, heartbeat age; bus load, errors")
    st.add_argument("--bench", type=Path, required=True, metavar="FILE", help="bench configuration TOML")
    st.add_argument("--listen", type=_positive, default=None, metavar="S",
                    help="listening window for the bus figures (default 5 heartbeat periods)")
    st.add_argument("--json", action="store_true", help="one JSON object on stdout")
    st.set_defaults(func=run_status)
    sp = bsub.add_parser("stop", help="every drive to rest now (STOP, then ABORT when a drive does not acknowledge)")
    sp.add_argument("--bench", type=Path, required=True, metavar="FILE", help="bench configuration TOML")
    sp.set_defaults(func=run_stop)
    mo = bsub.add_parser("monitor", help="live per-sensor RMS levels and drive state")
    mo.add_argument("--bench", type=Path, required=True, metavar="FILE", help="bench configuration TOML")
    mo.add_argument("--record", type=Path, default=None, metavar="FILE.mcap", help="record while monitoring")
    mo.add_argument("--json", action="store_true", help="one JSON line per refresh instead of the live display")
    mo.add_argument("--interval", type=_positive, default=0.25, metavar="S", help="refresh period (default 0.25 s)")
    mo.add_argument("--duration", type=_positive, default=None, metavar="S",
                    help="stop after S seconds (default: Ctrl-C)")
    mo.set_defaults(func=run_monitor)


def run_sweep(args: argparse.Namespace) -> int:
    """Handler of ``isobench bench sweep``."""
    from bench.config import load_bench_config
    from bench.faults import BENCH, parse_faults
    from bench.session import BenchSession, ExcitationRequest, SessionError
    from drivers.can.protocol import parse_amplitude
    from ident.model.isolator_file import load_isolator

    amplitude = parse_amplitude(args.amplitude)
    config = load_bench_config(args.bench or DEFAULT_BENCH)
    isolator = load_isolator(args.isolator if args.isolator is not None else config.sim.isolator)
    faults = parse_faults(args.fault, BENCH, isolator.isolator.n_legs)
    simulate = bool(args.sim) or config.bus.interface == "virtual"
    if args.output.exists() and args.output.is_dir():
        raise SessionError(f"{args.output}: is a directory, expected the recording's file name")
    kind = "random" if args.random is not None else "stepped" if args.stepped else "sweep"
    if kind != "random" and not args.to_hz > args.from_hz:
        raise SessionError(f"--to {args.to_hz:g} Hz: must be above --from {args.from_hz:g} Hz")
    request = ExcitationRequest(axis=args.axis, kind=kind, from_hz=args.from_hz, to_hz=args.to_hz,
                                rate_oct_per_min=args.rate, amplitude=amplitude,
                                spacing="linear" if args.linear else "log", steps_per_octave=args.steps_per_octave,
                                dwell_s=args.dwell, settle_s=args.settle,
                                duration_s=args.random if args.random is not None else 10.0, ramp_s=args.ramp)
    session = BenchSession(config, simulate=simulate, isolator=isolator, faults=faults, seed=args.seed,
                           realtime=args.realtime, progress=None if not args.quiet else False)
    result = session.run(request, args.output)
    lost = sum(result.lost_samples.values())
    samples = sum(result.samples.values())
    print(f"recorded {args.output}: {result.bench_duration_s:.1f} s of bench time in {result.wall_duration_s:.1f} s "
          f"({result.speedup:.0f}x real time), {result.frames} CAN frames, {samples} samples from "
          f"{len(result.samples)} sensors, {lost} lost")
    if result.aborted:
        print(f"isobench: aborted: {result.reason}", file=sys.stderr)
    elif result.insufficient:
        print(f"isobench: unknown: nothing useful recorded ({result.insufficient})", file=sys.stderr)
    return result.exit_code


def run_status(args: argparse.Namespace) -> int:
    """Handler of ``isobench bench status``."""
    import json

    from bench.config import load_bench_config
    from procedures.bench_commands import bench_status

    report = bench_status(load_bench_config(args.bench), args.listen)
    print(json.dumps(report.as_json()) if args.json else report.text())
    return 0 if report.all_answered else 3


def run_stop(args: argparse.Namespace) -> int:
    """Handler of ``isobench bench stop``."""
    from bench.config import load_bench_config
    from procedures.bench_commands import bench_stop

    result = bench_stop(load_bench_config(args.bench))
    print(result.text())
    return 0 if result.all_acknowledged else 3


def run_monitor(args: argparse.Namespace) -> int:
    """Handler of ``isobench bench monitor``."""
    import json

    from bench.config import load_bench_config
    from procedures import bench_commands

    monitor = bench_commands.BenchMonitor(load_bench_config(args.bench), args.interval, args.record)
    shown = 0

    def emit(reading: dict[str, object]) -> None:
        nonlocal shown
        if args.json:
            print(json.dumps(reading), flush=True)
            return
        lines = bench_commands.format_reading(reading)
        if shown:
            sys.stdout.write(f"\x1b[{shown}F")       # back to the first line of the previous display
        sys.stdout.write("".join(f"\x1b[2K{line}\n" for line in lines))
        sys.stdout.flush()
        shown = len(lines)

    bench_commands.run_monitor(monitor, args.duration, emit)
    if args.record is not None:
        print(f"recorded {args.record}", file=sys.stderr)
    return 0
