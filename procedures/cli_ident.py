"""``isobench ident``: FRFs, modal parameters, comparison with the model, per-leg updating.

FILE arguments are one UFF file (dataset 58, base-to-payload transmissibility) or one or more MCAP
recordings of the bench (one per driven axis, or one multi-input random run).
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ident.dof import DOF_NAMES
from ident.errors import InputError
from ident.model.choices import DEFAULT_FORMULATION, FORMULATIONS

if TYPE_CHECKING:
    import numpy as np

    from ident.identification.frf.types import MeasuredFRF
    from ident.identification.modal.estimate import ModalEstimate
    from ident.model.isolator_file import IsolatorSpec

if TYPE_CHECKING:
    from matplotlib.figure import Figure

MCAP_MAGIC = b"\x89MCAP0\r\n"


def _band(text: str | None) -> tuple[float, float] | None:
    if text is None:
        return None
    try:
        lo, hi = (float(x) for x in text.split(":"))
    except ValueError:
        raise InputError(f"--band: expected LO:HI in Hz, got {text!r}") from None
    if not 0 <= lo < hi:
        raise InputError(f"--band: need 0 ≤ LO < HI, got {text!r}")
    return lo, hi


#: Default --min-coherence (the same as ident.identification.frf.welch.DEFAULT_COHERENCE_THRESHOLD, kept
#: here so that building the parser imports no numpy; tests/test_ident_coherence.py checks they agree).
DEFAULT_MIN_COHERENCE = 0.8


def _coherence(text: str) -> float:
    """--min-coherence: 0 < γ² < 1 (argparse type; a bad value exits 2 naming the option)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number 0 < γ² < 1, got {text!r}") from None
    if not 0.0 < value < 1.0:
        raise argparse.ArgumentTypeError(f"expected 0 < γ² < 1, got {text!r}")
    return value


def _is_mcap(path: Path) -> bool:
    try:
        with open(path, "rb") as fh:
            return fh.read(8) == MCAP_MAGIC
    except OSError:
        return False


def load_frf(files: list[str], band: tuple[float, float] | None, quiet: bool = True,
             bandwidth_hz: float = 1.0, sweep_method: str = "fft", dof_map: str | None = None,
             reference: str | None = None, nperseg: int | None = None,
             min_coherence: float = DEFAULT_MIN_COHERENCE) -> tuple[MeasuredFRF, list[Any]]:
    """The FRF matrix of FILE...: a UFF file (``dof_map``, ``reference`` and ``nperseg`` apply to it), or
    MCAP recordings (analysed)."""
    frf, runs, _ = load_frf_quality(files, band, quiet, bandwidth_hz, sweep_method, dof_map, reference, nperseg,
                                    min_coherence)
    return frf, runs


def load_frf_quality(files: list[str], band: tuple[float, float] | None, quiet: bool = True,
                     bandwidth_hz: float = 1.0, sweep_method: str = "fft", dof_map: str | None = None,
                     reference: str | None = None, nperseg: int | None = None,
                     min_coherence: float = DEFAULT_MIN_COHERENCE) -> tuple[MeasuredFRF, list[Any], Any]:
    """:func:`load_frf` plus the joint data-quality verdict (``RecordingsFRF``; None for a UFF file)."""
    from ident.identification.uff import read_uff
    from ident.identification.uff_channels import load_dof_map

    paths = [Path(f) for f in files]
    for p in paths:
        if not p.is_file():
            raise InputError(f"{p}: no such file")
    mcaps = [p for p in paths if _is_mcap(p)]
    if not mcaps:
        if len(paths) != 1:
            raise InputError("give one UFF file, or one or more MCAP recordings")
        dmap = load_dof_map(dof_map) if dof_map is not None else None
        with warnings.catch_warnings():  # pyuff warns on damaged numbers; read_uff's own checks say what is wrong
            warnings.simplefilter("ignore", RuntimeWarning)
            frf = read_uff(paths[0], dmap, reference, nperseg=nperseg, coherence_threshold=min_coherence)
        return (frf.band(*band) if band else frf), [], None
    for opt, value in (("--dof-map", dof_map), ("--reference", reference), ("--nperseg", nperseg)):
        if value is not None:
            raise InputError(f"{opt}: applies to a UFF file, not to MCAP recordings")
    if len(mcaps) != len(paths):
        bad = next(p for p in paths if p not in mcaps)
        raise InputError(f"{bad}: not an MCAP recording (mixing UFF and MCAP files is not supported)")
    from tqdm import tqdm

    from bench.recording.analysis import CutShortWarning, analyse_recordings

    show = not quiet and sys.stderr.isatty()
    with (tqdm(total=len(paths), desc="analysing recordings", disable=not show, file=sys.stderr) as bar,
          warnings.catch_warnings(record=True) as caught):
        warnings.simplefilter("always", CutShortWarning)
        res = analyse_recordings([str(p) for p in paths], band_hz=band, bandwidth_hz=bandwidth_hz,
                                 sweep_method=sweep_method, coherence_threshold=min_coherence)
        bar.update(len(paths))
    for w in caught:
        if issubclass(w.category, CutShortWarning):
            print(f"isobench: warning: {w.message}", file=sys.stderr)
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return res.frf, res.runs, res


def _spec(args: argparse.Namespace) -> IsolatorSpec:
    from ident.model.isolator_file import load_isolator

    if getattr(args, "isolator", None):
        return load_isolator(args.isolator)
    mcaps = [f for f in args.files if _is_mcap(Path(f))]
    if mcaps:
        from bench.recording.analysis import recording_spec

        return recording_spec(mcaps)
    return load_isolator()


def _save(fig: Figure, path: Path) -> None:
    """Write a plot (PNG), creating its folder."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def _diagonal(frf: MeasuredFRF) -> list[tuple[int, int]]:
    """(output, input) indices of the elements whose output DOF is the input DOF; for channels that are
    not DOFs (no such element) the first 12 elements."""
    diag = [(frf.outputs.index(d), j) for j, d in enumerate(frf.inputs) if d in frf.outputs]
    return diag or [(o, i) for i in range(len(frf.inputs)) for o in range(len(frf.outputs))][:12]


def _label_weights(spec: IsolatorSpec) -> np.ndarray:
    import numpy as np

    return np.diag(spec.isolator.mass.mass_matrix(np.zeros(3))).copy()


def _load(args: argparse.Namespace) -> tuple[MeasuredFRF, list[Any]]:
    """:func:`load_frf` with the command's options."""
    return load_frf(args.files, _band(args.band), args.quiet, args.bandwidth, args.sweep_method,
                    args.dof_map, args.reference, args.nperseg, args.min_coherence)


def frf_json(frf: MeasuredFRF) -> dict[str, object]:
    """What the FRF is: shape labels, quantity and units (``ident modal --json`` key ``frf``)."""
    return {"outputs": list(frf.outputs), "inputs": list(frf.inputs), "kind": frf.kind,
            "quantity": frf.quantity or None,
            "units": [u or None for u in frf.units], "method": frf.method or None,
            "lines": int(frf.frequencies_hz.size)}


def _estimate(args: argparse.Namespace) -> tuple[ModalEstimate, MeasuredFRF, IsolatorSpec]:
    from ident.identification.modal.estimate import estimate_modes

    frf, _ = _load(args)
    spec = _spec(args)
    weights = None  # channel names (not DOFs): equal weights
    if all(o in DOF_NAMES for o in frf.outputs):
        weights = _label_weights(spec)[[DOF_NAMES.index(o) for o in frf.outputs]]  # a UFF may hold fewer outputs
    est = estimate_modes(frf, max_order=args.max_order, label_weights=weights)
    return est, frf, spec


def run_modal(args: argparse.Namespace) -> int:
    """``isobench ident modal``."""
    from ident.identification.modal.estimate import real_shape

    est, frf, spec = _estimate(args)
    if args.plot:
        from ident.identification.modal.peaks import cmif
        from ident.plots.modal_plots import plot_frf_overlay, plot_stabilization

        data = est.frf
        _save(plot_stabilization(est.diagram.points(), data.frequencies_hz, cmif(data),
                                 [(m.dof, m.damped_hz) for m in est.modes]), Path(args.plot) / "stabilization.png")
        _save(plot_frf_overlay(data.frequencies_hz, {"measured": data.matrix, "synthesized": est.synthesized()},
                               data.outputs, data.inputs, _diagonal(data),
                               f"measured vs synthesized {data.quantity or 'FRF'}",
                               phase=True), Path(args.plot) / "synthesis.png")
    if args.json:
        print(json.dumps(dict(est.to_json(), frf=frf_json(frf))))
        return 0
    print(f"identified modes ({frf.method or 'FRF'}, {_what(frf)}, {frf.frequencies_hz[0]:.3g}–"
          f"{frf.frequencies_hz[-1]:.3g} Hz, {len(frf.inputs)} input(s))")
    width = max([5] + [len(m.dof) + 1 for m in est.modes])
    print(f"{'DOF':<{width}}{'f_d Hz':>10}{'± Hz':>8}{'f_n Hz':>10}{'ζ':>8}{'± ζ':>8}  shape ({' '.join(frf.outputs)})")
    for m in est.modes:
        shape = " ".join(f"{v:+.3f}" for v in real_shape(m.shape))
        print(f"{m.dof:<{width}}{m.damped_hz:>10.4f}{m.std_damped_hz:>8.4f}{m.undamped_hz:>10.4f}"
              f"{m.damping_ratio:>8.4f}{m.std_damping:>8.4f}  {shape}")
    if est.peaks:
        print("peak picking (CMIF, half-power damping): " + ", ".join(
            f"{p.frequency_hz:.3f} Hz ζ≈{p.damping_ratio:.3f}" for p in est.peaks))
    return 0


def _what(frf: MeasuredFRF) -> str:
    """``accelerance (g/N)`` / ``transmissibility`` / ``FRF``: the quantity and units for messages."""
    units = f" ({frf.units[0] or '?'}/{frf.units[1] or '?'})" if any(frf.units) else ""
    return (frf.quantity or "FRF of unknown quantity") + units


def run_update(args: argparse.Namespace) -> int:
    """``isobench ident update``."""
    from ident.identification.updating import BROKEN_BELOW, DEGRADED_BELOW, update_legs
    from ident.model.isolator_file import load_isolator

    frf, _ = _load(args)
    spec = load_isolator(args.isolator)
    res = update_legs(frf, spec.isolator, args.formulation)
    if args.json:
        print(json.dumps(res.to_json()))
        return 0
    print(f"per-leg updating ({args.formulation} formulation, residual RMS {res.residual_rms:.4f};"
          f" broken < {BROKEN_BELOW:.0%}, degraded < {DEGRADED_BELOW:.0%} of nominal stiffness)")
    print(f"{'leg':>4}{'k/k0':>9}{'±':>8}{'c/c0':>9}{'±':>8}  state")
    for leg in res.legs:
        extra = f" by {leg.degradation_percent:.1f} %" if leg.state == "degraded" else ""
        print(f"{leg.leg:>4}{leg.stiffness_ratio:>9.4f}{leg.stiffness_ratio_std:>8.4f}"
              f"{leg.damping_ratio_to_nominal:>9.4f}{leg.damping_ratio_std:>8.4f}  {leg.state}{extra}")
    ident = res.identifiability
    print(f"identifiability: condition {ident.condition:.3g}; singular values "
          + " ".join(f"{s:.3g}" for s in ident.singular_values))
    if ident.correlated_pairs:
        print("strongly correlated parameters: " + ", ".join(f"{a}/{b} ({r:+.2f})"
                                                             for a, b, r in ident.correlated_pairs))
    return 0


def run_compare(args: argparse.Namespace) -> int:
    """``isobench ident compare``."""
    from ident.identification.comparison import (
        compare_formulations,
        model_shapes_at_payload_centre,
        model_transmissibility_at_payload_centre,
    )

    est, frf, spec = _estimate(args)
    if not all(d in DOF_NAMES for d in frf.outputs + frf.inputs):
        raise InputError("ident compare: the FRF's channels are not isolator DOFs ("
                         + ", ".join((frf.outputs + frf.inputs)[:4]) + " …); map them with --dof-map")
    cmp = compare_formulations(est, spec.isolator, frf)
    if args.plot:
        from ident.plots.modal_plots import plot_frf_overlay, plot_mac

        out = Path(args.plot)
        for form, fres in cmp.results.items():
            _save(plot_mac(fres.mac, [m.dof for m in est.modes], DOF_NAMES, f"MAC: identified vs {form} model"),
                  out / f"mac_{form}.png")
        curves = {"measured": frf.matrix}
        oi = [DOF_NAMES.index(d) for d in frf.outputs]
        ii = [DOF_NAMES.index(d) for d in frf.inputs]
        for form in FORMULATIONS:
            h = model_transmissibility_at_payload_centre(spec.isolator, form, frf.frequencies_hz)
            curves[form] = h[:, oi][:, :, ii]
        _save(plot_frf_overlay(frf.frequencies_hz, curves, frf.outputs, frf.inputs, _diagonal(frf),
                               "measured vs model transmissibility", phase=True), out / "frf_overlay.png")
    if args.json:
        print(json.dumps(cmp.to_json()))
    else:
        print(cmp.table())
        for form in FORMULATIONS:
            _, res = model_shapes_at_payload_centre(spec.isolator, form)
            mac = cmp.results[form].mac
            diag = [float(mac[k, DOF_NAMES.index(m.dof)]) for k, m in enumerate(est.modes)]
            print(f"MAC (identified vs {form}, matched by label): " + " ".join(
                f"{m.dof} {d:.3f}" for m, d in zip(est.modes, diag, strict=True)))
    return 0


def run_frf(args: argparse.Namespace) -> int:
    """``isobench ident frf``."""
    from ident.identification.uff import write_csv, write_uff

    if args.output is None and args.csv is None and not args.json:
        raise InputError("ident frf: give -o FRF.uff, --csv FILE and/or --json")
    frf, _, res = load_frf_quality(args.files, _band(args.band), args.quiet, args.bandwidth, args.sweep_method,
                                   args.dof_map, args.reference, args.nperseg, args.min_coherence)
    if args.output is not None:
        write_uff(args.output, frf)
    if args.csv is not None:
        write_csv(args.csv, frf)
    if args.json:
        print(json.dumps(_frf_json(frf, res)))
        return 0
    print(f"FRF {len(frf.outputs)}×{len(frf.inputs)} ({frf.method}, {_what(frf)}), {frf.frequencies_hz.size} lines "
          f"{frf.frequencies_hz[0]:.3g}–{frf.frequencies_hz[-1]:.3g} Hz"
          + (f" → {args.output}" if args.output else "") + (f", {args.csv}" if args.csv else ""))
    return 0


def _frf_json(frf: MeasuredFRF, res: Any) -> dict[str, Any]:
    """``ident frf --json``: the FRF, its coherence and mask, and the data-quality verdict."""
    import numpy as np

    from ident.identification.json_values import nan_to_none

    def cplx(a: np.ndarray) -> list[Any]:
        return np.stack([a.real, a.imag], axis=-1).tolist()

    out: dict[str, Any] = {
        "outputs": list(frf.outputs), "inputs": list(frf.inputs), "kind": frf.kind, "method": frf.method,
        "quantity": frf.quantity or None, "units": [u or None for u in frf.units],
        "reference": frf.reference, "frequencies_hz": frf.frequencies_hz.tolist(), "matrix": cplx(frf.matrix),
        "coherence": None if frf.coherence is None else nan_to_none(frf.coherence.tolist()),
        "coherence_threshold": frf.coherence_threshold, "valid": frf.mask.tolist(),
        "data_quality": None if res is None else res.quality_json()}
    return dict(nan_to_none(out))


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("files", nargs="+", metavar="FILE", help="a UFF file or MCAP recording(s)")
    p.add_argument("--band", metavar="LO:HI", help="analysis band (Hz)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--sweep-method", choices=("fft", "tracking"), default="fft",
                   help="swept-sine recordings: whole-record transform (fft, default: exact, no sweep-rate lag)"
                        " or tracking demodulation at the drive frequency")
    p.add_argument("--bandwidth", type=float, default=1.0, help="tracking filter bandwidth (Hz, default 1)")
    p.add_argument("--dof-map", metavar="MAP", default=None,
                   help="UFF: channels → isolator DOFs, a TOML file or inline NODE:DIR=SIDE.DOF,… "
                        "(e.g. 101:+X=payload.Tx,201:-Z=base.Tz; default node 1 payload, node 2 base)")
    p.add_argument("--reference", metavar="CHANNEL", default=None,
                   help="UFF time histories: reference channel NODE:DIR[@RECORD] or a mapped SIDE.DOF; "
                        "FRFs (H1) are estimated against it")
    p.add_argument("--nperseg", type=int, default=None, metavar="N",
                   help="UFF time histories: Welch segment length (default the largest power of two ≤ n/8, ≤ 4096)")
    p.add_argument("--min-coherence", type=_coherence, default=DEFAULT_MIN_COHERENCE, metavar="GAMMA2",
                   help="random-excitation recordings: FRF elements with coherence γ² below this are masked"
                        f" (0 < γ² < 1, default {DEFAULT_MIN_COHERENCE})")


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``ident`` and its sub-commands."""
    ident = sub.add_parser("ident", help="identification: FRFs, modal parameters, model comparison, updating")
    isub = ident.add_subparsers(dest="ident_command", required=True)
    md = isub.add_parser("modal", help="modal parameters (pLSCF stabilization diagram; full 6×6: structured"
                                       " second-order fit, else LSFD)")
    _common(md)
    md.add_argument("--json", action="store_true")
    md.add_argument("--plot", metavar="DIR", help="write stabilization.png and synthesis.png there")
    md.add_argument("--max-order", type=int, default=None,
                    help="highest pLSCF order (default: automatic, grown until the stabilization diagram settles)")
    md.add_argument("--isolator", metavar="ISOLATOR.toml", help="for mass-weighted mode labels")
    md.set_defaults(func=run_modal)
    up = isub.add_parser("update", help="fit every leg's stiffness and damping to the FRF matrix")
    _common(up)
    up.add_argument("--isolator", required=True, metavar="ISOLATOR.toml", help="nominal isolator")
    up.add_argument("--formulation", choices=FORMULATIONS, default=DEFAULT_FORMULATION)
    up.add_argument("--json", action="store_true")
    up.set_defaults(func=run_update)
    cp = isub.add_parser("compare", help="identified modes against both model formulations")
    _common(cp)
    cp.add_argument("--isolator", metavar="ISOLATOR.toml", help="model isolator (default: the recording's)")
    cp.add_argument("--json", action="store_true")
    cp.add_argument("--plot", metavar="DIR", help="write MAC matrices and FRF overlays there")
    cp.add_argument("--max-order", type=int, default=None, help="highest pLSCF order (default: automatic)")
    cp.set_defaults(func=run_compare)
    fr = isub.add_parser("frf", help="FRF matrix of recordings → UFF 58 / CSV")
    _common(fr)
    fr.add_argument("-o", "--output", metavar="FRF.uff", help="UFF file to write")
    fr.add_argument("--csv", metavar="FILE.csv", help="CSV file to write")
    fr.add_argument("--json", action="store_true",
                    help="print the FRF, its coherence, mask and data-quality verdict as JSON")
    fr.set_defaults(func=run_frf)
