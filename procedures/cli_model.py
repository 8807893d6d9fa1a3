"""``isobench model …``: modal table, transmissibility, random vibration, wind, line-of-sight."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ident.errors import GeometricallyUnstable, InputError
from ident.model.choices import DEFAULT_FORMULATION, FORMULATIONS

if TYPE_CHECKING:
    from ident.model.isolator import Isolator
    from ident.model.isolator_file import IsolatorSpec

EXIT_UNSTABLE = 3


def leg_fault_specs(args: argparse.Namespace) -> list[str]:
    """The command line's leg faults in the common grammar (:mod:`bench.faults`).

    ``--misalign N:DEG``, ``--degraded-leg N:FRACTION`` and ``--broken-leg N`` become ``misalign:N:DEG``,
    ``degraded-leg:N:FRACTION`` and ``broken-leg:N``, in that order, then every ``--fault SPEC``.
    """
    return ([f"misalign:{t}" for t in args.misalign or []] + [f"degraded-leg:{t}" for t in args.degraded_leg or []]
            + [f"broken-leg:{t}" for t in args.broken_leg or []] + list(args.fault or []))


def apply_leg_options(isolator: Isolator, args: argparse.Namespace) -> tuple[Isolator, list[str]]:
    """Apply the leg faults of the command line; return the isolator and a description of each.

    Raises
    ------
    bench.faults.FaultSpecError
        A malformed spec, one the model does not take, or a leg the isolator does not have (one line).
    """
    from bench.faults import MODEL, apply_leg_faults, leg_faults, parse_faults

    faults = leg_faults(parse_faults(leg_fault_specs(args), MODEL, isolator.n_legs))
    return apply_leg_faults(isolator, faults), [f.description for f in faults]


def _add_common(p: argparse.ArgumentParser, suppress: bool) -> None:
    d: Any = argparse.SUPPRESS if suppress else None
    p.add_argument("--isolator", type=Path, default=d, metavar="FILE",
                   help="isolator description (default: procedures/isolators/paper.toml)")
    p.add_argument("--formulation", choices=FORMULATIONS, default=argparse.SUPPRESS if suppress
                   else DEFAULT_FORMULATION, help=f"model formulation (default {DEFAULT_FORMULATION})")
    p.add_argument("--broken-leg", action="append", default=d, metavar="N", help="leg N broken (repeatable)")
    p.add_argument("--degraded-leg", action="append", default=d, metavar="N:FRACTION",
                   help="leg N keeps FRACTION (0 < FRACTION < 1) of its stiffness (repeatable)")
    p.add_argument("--misalign", action="append", default=d, metavar="N:DEGREES",
                   help="shift leg N's base point by DEGREES along the base circle, CCW about +Z (repeatable)")
    p.add_argument("--fault", action="append", default=d, metavar="SPEC",
                   help="a leg fault: broken-leg:N, degraded-leg:N:FRACTION or misalign:N:DEG (repeatable)")
    p.add_argument("--json", action="store_true", default=argparse.SUPPRESS if suppress else False,
                   help="print exactly one JSON object")


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``model`` and its sub-commands."""
    model = sub.add_parser("model", help="the isolator model: modes, transmissibility, environments")
    _add_common(model, suppress=False)
    model.set_defaults(func=run_modes)
    msub = model.add_subparsers(dest="model_command")
    tr = msub.add_parser("transmissibility", help="6×6 transmissibility over the paper's band")
    _add_common(tr, suppress=True)
    tr.add_argument("--plot", type=Path, metavar="FILE.png", help="plot the diagonal terms (or --column)")
    tr.add_argument("--csv", type=Path, metavar="FILE", help="write all 36 terms (dB, deg)")
    tr.add_argument("--column", choices=("Tx", "Ty", "Tz", "Rx", "Ry", "Rz"),
                    help="plot one input's column instead of the diagonal")
    tr.add_argument("--overlay-intact", action="store_true",
                    help="overlay the intact isolator on the faulted one")
    tr.add_argument("--points", type=int, default=2000, help="log-spaced frequencies (default 2000)")
    tr.set_defaults(func=run_transmissibility)
    rv = msub.add_parser("random", help="random-vibration response to the isolator file's PSD")
    _add_common(rv, suppress=True)
    rv.add_argument("--interpolation", choices=("log-log", "linear"), help="override the PSD interpolation")
    rv.add_argument("--no-time-domain", action="store_true", help="skip the time-domain cross-check")
    rv.set_defaults(func=run_random)
    wd = msub.add_parser("wind", help="static and transient response to the wind case")
    _add_common(wd, suppress=True)
    wd.add_argument("--plot", type=Path, metavar="FILE.png", help="plot drag and response over time")
    wd.set_defaults(func=run_wind)
    op = msub.add_parser("optics", help="line-of-sight resolution, tolerance and jitter margins")
    _add_common(op, suppress=True)
    op.set_defaults(func=run_optics)


def _spec(args: argparse.Namespace) -> IsolatorSpec:
    from ident.model.isolator_file import load_isolator

    return load_isolator(args.isolator)


def _unstable(args: argparse.Namespace, exc: GeometricallyUnstable) -> int:
    if args.json:
        print(json.dumps({"error": "geometrically unstable", "unconstrained": list(exc.unconstrained)}))
    else:
        print(str(exc))
    return EXIT_UNSTABLE


def _title(spec: IsolatorSpec, notes: list[str]) -> str:
    return (f"isolator: {spec.isolator.name} ({spec.source}), {spec.isolator.n_legs} legs; "
            + ("; ".join(notes) if notes else "all legs intact"))


def run_modes(args: argparse.Namespace) -> int:
    """``isobench model``: the modal table."""
    from ident.model.formulation import system_matrices
    from ident.model.modes import modal_analysis
    from procedures import model_report

    spec = _spec(args)
    iso, notes = apply_leg_options(spec.isolator, args)
    try:
        result = modal_analysis(system_matrices(iso, args.formulation))
    except GeometricallyUnstable as exc:
        return _unstable(args, exc)
    if args.json:
        print(json.dumps(model_report.modes_json(result)))
    else:
        print(model_report.modes_table(result, _title(spec, notes)))
    return 0


def run_transmissibility(args: argparse.Namespace) -> int:
    """``isobench model transmissibility``."""
    from ident.model.formulation import system_matrices
    from ident.model.transmissibility import paper_band_hz, transmissibility_response
    from procedures import model_report

    spec = _spec(args)
    iso, notes = apply_leg_options(spec.isolator, args)
    if args.points < 2:
        raise InputError(f"--points: need at least 2, got {args.points}")
    freqs = paper_band_hz(args.points)
    try:
        responses = [transmissibility_response(system_matrices(iso, args.formulation), freqs,
                                               label="; ".join(notes) or "intact")]
    except GeometricallyUnstable as exc:
        return _unstable(args, exc)
    if args.overlay_intact and notes:
        responses.append(transmissibility_response(system_matrices(spec.isolator, args.formulation), freqs,
                                                   label="intact"))
    if args.csv:
        model_report.transmissibility_csv(responses, args.csv)
    if args.plot:
        from ident.plots.model import transmissibility_plot

        transmissibility_plot(responses, args.column).savefig(args.plot, dpi=120)
    if args.json:
        print(json.dumps({"formulation": args.formulation, "frequencies_hz": freqs.tolist(),
                          "cases": [{"case": r.label, "magnitude_db": r.magnitude_db().tolist()}
                                    for r in responses]}))
        return 0
    print(model_report.transmissibility_table(responses))
    for path in (args.csv, args.plot):
        if path:
            print(f"wrote {path}", file=sys.stderr)
    return 0


def run_random(args: argparse.Namespace) -> int:
    """``isobench model random``."""
    import dataclasses

    from ident.model.formulation import system_matrices
    from ident.model.random_vibration import random_response, random_response_time_domain
    from procedures import model_report

    spec = _spec(args)
    if spec.random_vibration is None:
        raise InputError(f"{spec.source}: random_vibration: missing (no PSD to apply)")
    psd = spec.random_vibration
    if args.interpolation:
        psd = dataclasses.replace(psd, interpolation=args.interpolation)
    iso, _ = apply_leg_options(spec.isolator, args)
    try:
        sm = system_matrices(iso, args.formulation)
        resp = random_response(sm, psd, peak_factor=spec.peak_factor)
    except GeometricallyUnstable as exc:
        return _unstable(args, exc)
    check = None if args.no_time_domain else random_response_time_domain(sm, psd)
    if args.json:
        print(json.dumps(model_report.random_json(resp, check)))
    else:
        print(model_report.random_table(resp, check))
    return 0


def run_wind(args: argparse.Namespace) -> int:
    """``isobench model wind``."""
    from ident.model.formulation import system_matrices
    from ident.model.wind import wind_response
    from procedures import model_report

    spec = _spec(args)
    if spec.wind is None:
        raise InputError(f"{spec.source}: wind: missing (no wind case)")
    iso, _ = apply_leg_options(spec.isolator, args)
    try:
        resp = wind_response(system_matrices(iso, args.formulation), spec.wind)
    except GeometricallyUnstable as exc:
        return _unstable(args, exc)
    if args.plot:
        from ident.plots.model import wind_plot

        wind_plot(resp).savefig(args.plot, dpi=120)
    if args.json:
        print(json.dumps(model_report.wind_json(resp, spec.wind.mean_drag())))
    else:
        print(model_report.wind_table(resp, spec.wind.mean_drag()))
    return 0


def run_optics(args: argparse.Namespace) -> int:
    """``isobench model optics``."""
    from ident.model.line_of_sight import line_of_sight_report
    from procedures import model_report

    spec = _spec(args)
    if not spec.optics:
        raise InputError(f"{spec.source}: optics.bands: missing (no optical band)")
    if spec.random_vibration is None:
        raise InputError(f"{spec.source}: random_vibration: missing (needed for the jitter)")
    iso, _ = apply_leg_options(spec.isolator, args)
    report = line_of_sight_report(iso, spec.optics, spec.tracking, spec.random_vibration,
                                  args.formulation, spec.peak_factor)
    if args.json:
        print(json.dumps(model_report.optics_json(report)))
    else:
        print(model_report.optics_table(report))
    return 0
