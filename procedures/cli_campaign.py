"""``isobench campaign run|resume`` and ``isobench report``: acceptance campaigns from the command line."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from procedures.cli_keys import (
    add_sign_options,
    check_sign_key,
    plan_signing,
    sign_after_campaign,
    warn_stale_signature,
)

if TYPE_CHECKING:
    from procedures.test_record import TestRecord


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``campaign`` and ``report``."""
    camp = sub.add_parser("campaign", help="swept-sine campaigns and acceptance tests")
    csub = camp.add_subparsers(dest="campaign_command", required=True)
    run = csub.add_parser("run", help="run a procedure: every run recorded, identified, judged, reported")
    run.add_argument("procedure", type=Path, help="procedure file (TOML)")
    where = run.add_mutually_exclusive_group()
    where.add_argument("--bench", type=Path, metavar="FILE", help="real bench configuration")
    where.add_argument("--sim", action="store_true", help="simulated bench (the procedure's bench file)")
    run.add_argument("--fault", action="append", default=[], metavar="SPEC",
                     help="inject a fault into the simulated bench, e.g. broken-leg:6 (repeatable)")
    run.add_argument("--serial", default="SIM-0001", help="serial number of the unit under test")
    run.add_argument("--operator", default="unknown", help="operator name")
    run.add_argument("--variant", default=None, help="isolator variant whose limits apply")
    run.add_argument("--seed", type=int, default=1, help="seed of the simulated unit and bench")
    run.add_argument("--leg-spread", type=float, default=0.03,
                     help="simulated unit: relative spread of leg stiffness and damping (default 0.03)")
    run.add_argument("-o", "--output", type=Path, required=True, metavar="DIR", help="campaign directory")
    run.add_argument("--quiet", action="store_true", help="no progress bars")
    add_sign_options(run)
    run.set_defaults(func=run_campaign)
    res = csub.add_parser("resume", help="continue an interrupted campaign from its last completed run")
    res.add_argument("directory", type=Path)
    res.add_argument("--quiet", action="store_true", help="no progress bars")
    add_sign_options(res)
    res.set_defaults(func=resume_campaign)
    rep = sub.add_parser("report", help="re-render a campaign's HTML report from its records")
    rep.add_argument("directory", type=Path)
    rep.set_defaults(func=report)


def _summary(record: TestRecord, directory: Path) -> None:
    from procedures.campaign import REPORT_FILE
    from procedures.campaign_results import read_analysis

    print(f"verdict: {record.verdict}" + (f" ({record.abort_reason})" if record.abort_reason else ""))
    if (directory / "analysis.json").is_file() and record.verdict != "ABORTED":
        a = read_analysis(directory / "analysis.json")
        print(f"\n{'DOF':<4}{'model Hz':>10}{'measured Hz':>13}{'error':>9}{'model ζ':>9}{'meas. ζ':>9}{'MAC':>7}")
        for m in a.modes:
            print(f"{m.dof:<4}{m.model_hz:>10.3f}{m.measured_hz:>13.3f}{100 * m.relative_error:>8.2f}%"
                  f"{m.model_damping:>9.3f}{m.measured_damping:>9.3f}{m.mac:>7.3f}")
        print(f"model: {a.formulation}; better fit: {a.better_formulation} ({a.fit_metric} ×{a.fit_factor:.2f})")
    failed = record.failed()
    if failed:
        print(f"\n{len(failed)} failed measurement(s):")
        for f in failed:
            lim = " … ".join(f"{x:.4g}" if x is not None else "" for x in (f.low, f.high))
            print(f"  {f.name}: {f.value:.4g} {f.units} (limits {lim})")
    if record.failed_legs:
        print(f"legs named: {', '.join(map(str, record.failed_legs))}")
    print(f"\nreport: {directory / REPORT_FILE}")


def run_campaign(args: argparse.Namespace) -> int:
    """``isobench campaign run``."""
    from procedures.campaign import continue_campaign, start_campaign

    simulate = bool(args.sim) or args.bench is None
    check_sign_key(args.sign_key)  # a bad key is refused before anything runs
    out = start_campaign(args.procedure, args.output, simulate=simulate, bench=args.bench, faults=args.fault,
                         serial=args.serial, operator=args.operator, seed=args.seed, leg_spread=args.leg_spread,
                         variant=args.variant)
    plan = plan_signing(out, args.sign_key, args.signer)
    record = continue_campaign(out, progress=None if not args.quiet else False)
    _summary(record, out)
    sign_after_campaign(out, plan)
    return record.exit_code


def resume_campaign(args: argparse.Namespace) -> int:
    """``isobench campaign resume``."""
    from procedures.campaign import continue_campaign

    plan = plan_signing(args.directory, args.sign_key, args.signer)
    record = continue_campaign(args.directory, progress=None if not args.quiet else False)
    _summary(record, args.directory)
    sign_after_campaign(args.directory, plan)
    return record.exit_code


def report(args: argparse.Namespace) -> int:
    """``isobench report``."""
    from procedures.campaign import rerender_report

    path = rerender_report(args.directory)
    warn_stale_signature(args.directory, "sign again with 'isobench campaign resume DIR --sign-key FILE'")
    print(path, file=sys.stdout)
    return 0
