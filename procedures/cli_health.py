"""``isobench health``: replay, fleet, live and simulate.

Exit codes: 0 when every flight ends intact, 1 when at least one flight ends with a leg broken or degraded,
2 for bad input (a file that is no flight log), 3 when nothing could be decided for some flight (no base/payload
IMU stream, or a data-quality verdict of insufficient data, :mod:`procedures.flight_quality`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import signal
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

EXIT_OK, EXIT_FAIL, EXIT_UNKNOWN = 0, 1, 3


def register(subparsers: Any) -> None:
    """Add ``health`` and its sub-commands."""
    health = subparsers.add_parser(
        "health", help="in-flight leg health from MAVLink telemetry",
        description="In-flight leg health from MAVLink telemetry: replay, fleet, live and simulate. Exit codes: "
                    "0 when every flight ends intact, 1 when a flight ends with a leg broken or degraded, 2 for bad "
                    "input (not a flight log), 3 when nothing could be decided (no IMU stream, insufficient data).")
    sub = health.add_subparsers(dest="health_command", required=True, parser_class=type(health))

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("--flight", metavar="FILE", help="flight configuration TOML (default: the design's "
                       "convention on procedures/isolators/paper.toml, rigid-body)")

    def fleet_options(p: argparse.ArgumentParser) -> None:
        p.add_argument("logs", nargs="+", metavar="LOG", help="tlog, PX4 ULog or DataFlash files (told apart by "
                       "content), or directories: every file in them whose content is a flight log")
        common(p)
        p.add_argument("--json", action="store_true", help="print the result as JSON")
        p.add_argument("--report", metavar="DIR", help="write PNG plots and an HTML page per flight")
        p.add_argument("--workers", type=int, default=1, metavar="N", help="local worker processes")
        p.add_argument("--dask", metavar="ADDRESS", help="run on a dask.distributed scheduler at ADDRESS (a "
                       "trusted cluster only: it runs this code on the files named), or 'local' for a LocalCluster "
                       "of --workers processes on this machine")
        p.add_argument("--quiet", action="store_true", help="no progress bar (shown on a terminal, one step per "
                       "flight)")

    replay = sub.add_parser("replay", help="diagnose .tlog, PX4 ULog and DataFlash files")
    fleet_options(replay)
    replay.set_defaults(func=cmd_replay)
    fleet = sub.add_parser("fleet", help="diagnose many flight logs (files or directories) and summarise by "
                           "final state")
    fleet_options(fleet)
    fleet.add_argument("--plot", metavar="FILE", help="write the summary figure (every flight's final state and "
                       "severity) as a PNG (the --report fleet page shows it as DIR/fleet_summary.png)")
    fleet.set_defaults(func=cmd_fleet)

    live = sub.add_parser("live", help="monitor live UDP telemetry; print state changes, send compact results "
                          "down the link (STATUSTEXT on changes, a periodic DEBUG_VECT ISOHLTH)")
    common(live)
    live.add_argument("--udp", default="127.0.0.1:14550", metavar="HOST:PORT", help="address to bind")
    live.add_argument("--reply-to", metavar="HOST:PORT", help="UDP destination of what is sent down the link "
                      "(default: the sender of the telemetry)")
    live.add_argument("--downlink", metavar="TARGET", help="udp:HOST:PORT (as --reply-to) or serial:DEVICE[:BAUD] "
                      "(a telemetry radio, default 57600 baud) for what is sent down the link")
    live.add_argument("--downlink-period", type=float, metavar="S", help="period of the DEBUG_VECT ISOHLTH "
                      "message (0.5-60 s; default: the flight file's [live] downlink_period_s, 1 s)")
    live.add_argument("--statustext-interval", type=float, metavar="S", help="at most one STATUSTEXT per S seconds "
                      "(1-600 s; default: [live] statustext_interval_s, 2 s); changes in between are held")
    live.add_argument("--imu-rate", type=float, metavar="HZ", help="IMU rate the telemetry carries (overrides the "
                      "flight file's [telemetry] rate_hz, e.g. 50 or 100 for a radio link; 0: not stated)")
    live.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    live.add_argument("--idle-timeout", type=float, metavar="S", help="stop after S seconds without data")
    live.add_argument("--window", type=float, default=12.0, metavar="S", help="trailing analysis window (s)")
    live.set_defaults(func=cmd_live)

    sim = sub.add_parser("simulate", help="write a simulated flight as a real .tlog, ULog or DataFlash log")
    common(sim)
    sim.add_argument("--duration", type=float, metavar="S", help="flight length (required without --base-from; "
                     "default with it: the whole log)")
    sim.add_argument("--base-from", metavar="LOG", help="take the base platform's motion from this PX4 ULog or "
                     "ArduPilot DataFlash log's airframe IMU (instance 0, FRD) instead of the isolator's PSD")
    sim.add_argument("--imu-rate", type=float, metavar="HZ", help="rate of the simulated IMUs (default 200 Hz; "
                     "with --format ulog the log's own IMU rate)")
    sim.add_argument("--format", choices=("tlog", "ulog", "dataflash"), default="tlog",
                     help="tlog (default), ulog (the --base-from ULog plus the payload IMU as sensor_combined[1]) "
                          "or dataflash (IMU instances 0 = base, 1 = payload)")
    sim.add_argument("--fault", action="append", default=[], metavar="SPEC",
                     help="broken-leg:N[@T], degraded-leg:N:FRACTION[@T] or degrading-leg:N:FRACTION:RAMP[@T] "
                          "(a linear stiffness ramp over RAMP s), T in s (default 0; repeatable)")
    sim.add_argument("--seed", type=int, default=0, metavar="K")
    sim.add_argument("-o", "--output", required=True, metavar="FILE")
    sim.add_argument("--signing-key", metavar="FILE", help="sign every frame (MAVLink 2 signing) with this "
                     "32-byte secret (default: the flight file's [signing] key, if any)")
    sim.set_defaults(func=cmd_simulate)


def _workers(n: int) -> int:
    from ident.errors import InputError

    if n < 1:
        raise InputError(f"--workers {n}: must be ≥ 1")
    return n


def _replay(args: argparse.Namespace) -> list[dict[str, Any]]:
    from procedures.flight_replay import replay_many
    from procedures.health_report import write_fleet_index

    summaries = replay_many(flight_logs(args.logs), args.flight, workers=_workers(args.workers), dask_address=args.dask,
                            report_dir=args.report, progress=progress_printer(args.quiet))
    if args.report:
        write_fleet_index(summaries, Path(args.report))
    return summaries


def flight_logs(paths: list[str]) -> list[str]:
    """Files to replay: the files named, plus every file under a named directory whose content is a flight log.

    A directory's files are chosen by what they hold (MAVLink tlog, PX4 ULog or DataFlash, from their first
    bytes), not by their extension, in sorted path order.
    """
    from drivers.mavlink.errors import TelemetryError
    from drivers.onboard.detect import format_of, read_head
    from ident.errors import InputError

    out: list[str] = []
    for p in paths:
        d = Path(p)
        if not d.is_dir():
            out.append(p)
            continue
        for f in sorted(x for x in d.rglob("*") if x.is_file()):
            try:
                if format_of(read_head(f)[1]) is not None:
                    out.append(str(f))
            except TelemetryError:  # unreadable: not taken
                continue
    if not out:
        raise InputError(f"{' '.join(paths)}: no flight log (tlog, ULog, DataFlash) found")
    return out


def progress_printer(quiet: bool) -> Callable[[int, int], None] | None:
    """A tqdm-style progress callback to stderr, or None when quiet or not a TTY."""
    if quiet or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    bar = tqdm(total=0, file=sys.stderr, unit="flight", desc="flights", dynamic_ncols=True)

    def update(done: int, total: int) -> None:
        bar.total = total
        bar.n = done
        bar.refresh()
        if done >= total:
            bar.close()

    return update


def _code(summaries: list[dict[str, Any]]) -> int:
    """1 if any flight ends with a leg fault, else 3 if any is unknown, else 0."""
    states = {s["final"]["state"] for s in summaries}
    if states & {"leg_broken", "leg_degraded", "leg_degrading"}:
        return EXIT_FAIL
    return EXIT_UNKNOWN if "unknown" in states else EXIT_OK


def quality_line(q: dict[str, Any]) -> str:
    """Text of a ``data_quality`` object: its verdict and, when insufficient, why."""
    if q["verdict"] == "sufficient":
        return "  data quality: sufficient"
    return "  data quality: insufficient (" + "; ".join(q["reasons"]) + ")"


def signing_line(c: dict[str, int]) -> str:
    """Text of the signing counts of a replay."""
    return (f"{c['accepted']} frames correctly signed; rejected: {c['unsigned']} unsigned, "
            f"{c['bad_signature']} badly signed, {c['replayed']} replayed")


def cmd_replay(args: argparse.Namespace) -> int:
    """``isobench health replay``."""
    summaries = _replay(args)
    if args.json:
        print(json.dumps({"flights": summaries}))
    else:
        for s in summaries:
            c = s["counts"]
            print(f"{s['file']}: {s['finding']}")
            print(f"  {c['frames']} frames (MAVLink 1: {c['mavlink1']}, 2: {c['mavlink2']}), {c['crc_failures']} CRC "
                  f"failures, {c['bad_bytes']} bad bytes, {c['foreign_system']} from other systems, "
                  f"{s['duration_s']:.1f} s")
            comps: dict[str, int] = {}
            for key, count in c["sources"].items():
                comps[key.split()[0]] = comps.get(key.split()[0], 0) + count
            print("  components: " + ", ".join(f"{k} ({v})" for k, v in sorted(comps.items())))
            if c.get("signing"):
                print("  signing: " + signing_line(c["signing"]))
            if s.get("data_quality"):
                print(quality_line(s["data_quality"]))
            for role, st in s["streams"].items():
                print(f"  {role} IMU: {st['samples']} samples at {st['rate_hz']} Hz, {st['lost']} lost in "
                      f"{st['gaps']} gaps, {st['duplicates']} duplicates, {st['out_of_order']} out of order")
            for e in s["events"]:
                leg = f" leg {e['leg']}" if e["leg"] else ""
                print(f"  t = {e['t_s']:9.2f} s  {e['state']}{leg}  (p = {e['probability']:.3f})")
    return _code(summaries)


def cmd_fleet(args: argparse.Namespace) -> int:
    """``isobench health fleet``: replay, then a table of every flight's final state and severity, the tally by
    final state, and (``--plot`` / ``--report``) the summary figure."""
    from procedures.fleet_summary import fleet_rows, table_text, tally

    summaries = _replay(args)
    rows = fleet_rows(summaries)
    counts = tally(rows)
    if args.plot:  # (--report's fleet page draws the same figure as fleet_summary.png)
        from procedures.fleet_plots import write_fleet_figure

        write_fleet_figure(summaries, Path(args.plot))
    if args.json:
        print(json.dumps({"flights": summaries, "summary": counts}))
    else:
        print(table_text(rows))
        print("summary: " + ", ".join(f"{k}: {v}" for k, v in counts.items()))
    return _code(summaries)


def cmd_live(args: argparse.Namespace) -> int:
    """``isobench health live``."""
    from ident.errors import InputError
    from procedures.exposure import exposure_warning
    from procedures.flight_downlink import check_settings
    from procedures.flight_file import load_flight
    from procedures.flight_live import downlink_settings, live_monitor

    flight = load_flight(args.flight)
    if args.imu_rate is not None:
        if args.imu_rate != 0 and not 10.0 <= args.imu_rate <= 2000.0:
            raise InputError(f"--imu-rate {args.imu_rate:g}: expected 10 to 2000 Hz (or 0: not stated)")
        flight = dataclasses.replace(flight, expected_rate_hz=args.imu_rate or None)
    settings = downlink_settings(flight, args.downlink_period, args.statustext_interval)
    check_settings(settings, flight.selection.signing is not None)  # bad options refused before binding

    def ready(addr: tuple[str, int]) -> None:
        print(f"isobench: listening on {addr[0]}:{addr[1]}", file=sys.stderr, flush=True)
        warning = exposure_warning(addr[0], addr[1])
        if warning:
            print(warning, file=sys.stderr, flush=True)

    def stop(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, stop)
    try:  # SIGINT / SIGTERM end the session; live_monitor then returns what it saw
        summary = live_monitor(args.udp, flight, duration_s=args.duration, idle_timeout_s=args.idle_timeout,
                               window_s=args.window, reply_to=args.reply_to, ready=ready, downlink=settings,
                               downlink_to=args.downlink)
    finally:
        signal.signal(signal.SIGTERM, previous)
    d = summary.downlink or {}
    if d:
        print(f"isobench: downlink {d['target']}: {d['bytes']} bytes of MAVLink in {d['duration_s']:.1f} s = "
              f"{d['bit_rate_bps']:.0f} bit/s (worst case {d['bound_bps']:.0f} bit/s)", file=sys.stderr, flush=True)
    print(json.dumps({"final": summary.final, "frames": summary.frames, "crc_failures": summary.crc_failures,
                      "foreign_system": summary.foreign_system, "samples": summary.samples,
                      "signing": summary.signing, "interrupted": summary.interrupted,
                      "data_quality": None if summary.quality is None else summary.quality.to_json(),
                      "downlink": summary.downlink}), flush=True)
    return _code([{"final": summary.final}])


def _internal_rate(imu_rate_hz: float) -> float:
    """The physics rate: the smallest multiple of the IMU rate of at least 600 Hz."""
    import math

    return imu_rate_hz * max(1, math.ceil(600.0 / imu_rate_hz - 1e-9))


def cmd_simulate(args: argparse.Namespace) -> int:
    """``isobench health simulate``."""
    from bench.faults import FLIGHT, leg_faults, parse_faults
    from bench.sim.flight import FlightSimConfig, ImuModel, simulate_flight, write_flight_tlog
    from ident.errors import InputError
    from procedures.flight_file import load_flight

    flight = load_flight(args.flight)
    faults = leg_faults(parse_faults(args.fault, FLIGHT, flight.spec.isolator.n_legs))
    base = None
    native = None
    if args.format == "ulog" and not args.base_from:
        raise InputError("--format ulog: needs --base-from LOG.ulg (the real log the payload IMU is added to)")
    if args.base_from:
        from drivers.onboard import detect_format

        fmt = detect_format(args.base_from)
        if args.format == "ulog" and fmt != "ulog":
            raise InputError(f"--format ulog: --base-from {args.base_from} is a {fmt} log, not a PX4 ULog")
        if args.format == "ulog" and args.imu_rate is None:
            from drivers.onboard import airframe_motion_from_log

            native = airframe_motion_from_log(args.base_from).rate_hz
    elif args.duration is None:
        raise InputError("--duration: required without --base-from")
    rate = float(args.imu_rate or native or 200.0)
    if not 10.0 <= rate <= 2000.0:
        raise InputError(f"--imu-rate {rate:g}: expected 10 to 2000 Hz")
    internal = _internal_rate(rate)
    if args.base_from:
        from bench.sim.flight_base import BaseMotionError, airframe_base_motion

        try:
            base = airframe_base_motion(args.base_from, internal, args.duration)
        except BaseMotionError as exc:
            raise InputError(str(exc)) from None
    duration = args.duration if base is None or args.duration else float(base.time_s[-1])
    if duration is None or not duration > 0:
        raise InputError(f"--duration {duration}: must be positive")
    imus = {}
    for role in ("base", "payload"):
        g = flight.geometry[role]
        imus[role] = ImuModel(rate_hz=rate, position_m=tuple(float(v) for v in g.position_m),  # type: ignore[arg-type]
                              orientation=tuple(tuple(float(v) for v in row) for row in g.orientation))
    cfg = FlightSimConfig(duration_s=duration, faults=faults, seed=args.seed, base_imu=imus["base"],
                          payload_imu=imus["payload"], formulation=flight.formulation, internal_rate_hz=internal)
    if base is not None:  # one vehicle clock for the real and the simulated IMUs
        cfg = dataclasses.replace(cfg, clock_ppm=0.0)
    sim = simulate_flight(flight.spec, cfg, base=base)
    extra: dict[str, Any] = {"format": args.format, "imu_rate_hz": rate}
    if base is not None:
        extra.update({"base_from": base.source, "log_start_s": round(base.log_start_s, 6),
                      "assumptions": list(base.assumptions)})
    if args.format == "dataflash":
        from bench.sim.flight_logs import write_flight_dataflash

        frames = write_flight_dataflash(sim, args.output)
    elif args.format == "ulog":
        from bench.sim.flight_logs import write_flight_ulog

        frames = write_flight_ulog(sim, args.base_from, args.output)
        extra["note"] = "base IMU = the log's sensor_combined[0]; payload IMU added as sensor_combined[1]"
    else:
        frames = _write_tlog(sim, flight, args.output, args.signing_key, write_flight_tlog)
    print(json.dumps({"file": args.output, "frames": frames, "duration_s": duration, "seed": args.seed,
                      "faults": [f.spec for f in faults], **extra}))
    return EXIT_OK


def _write_tlog(sim: Any, flight: Any, output: str, signing_key: str | None, writer: Callable[..., int]) -> int:
    """The tlog of ``sim`` in ``flight``'s telemetry convention (HIGHRES_IMU from one component)."""
    sel = flight.selection
    if sel.message.message != "HIGHRES_IMU" or sel.streams["base"].component_id != sel.streams["payload"].component_id:
        from ident.errors import InputError

        raise InputError(f"{flight.source}: simulate writes HIGHRES_IMU from one component only")
    from procedures.flight_signing import simulate_signing

    return writer(sim, output, system_id=sel.system_id, component_id=sel.streams["base"].component_id,
                  base_id=sel.streams["base"].imu_id, payload_id=sel.streams["payload"].imu_id,
                  signing=simulate_signing(signing_key, sel.signing))
