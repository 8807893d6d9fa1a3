"""Campaign procedure files (TOML): isolator and bench used, runs, acceptance limits.

See ``procedures/paper_acceptance.toml`` for every field.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from drivers.can.errors import InvalidSetpoint
from drivers.can.protocol import Amplitude, parse_amplitude
from ident.dof import DOF_NAMES
from ident.errors import InputError
from ident.model.formulation import FORMULATIONS
from ident.toml_fields import Fields, load_toml

EXCITATIONS = ("sweep", "stepped", "random")
SHAKER_AXES = ("Tx", "Ty", "Tz")


@dataclass(frozen=True)
class RunSpec:
    """One excitation run of a campaign.

    Attributes
    ----------
    name : str
        Unique run name (also the recording's file stem).
    axis : str
        Excited base DOF: Tx/Ty/Tz on the shaker, Rx/Ry/Rz on the rotary stage.
    excitation : {"sweep", "stepped", "random"}
    from_hz, to_hz : float
        Band (Hz).
    rate_oct_per_min : float
        Sweep rate (sweeps).
    spacing : {"log", "linear"}
        Sweep spacing.
    steps_per_octave, dwell_s : float
        Stepped sine: frequency steps per octave and dwell per step (s).
    duration_s : float
        Random: run length (s).
    amplitude : Amplitude
        Drive amplitude with its unit (g or mm for the shaker, deg for the stage).
    settle_s : float
        Settling time before recording the response (s).
    repeat : int
        Repetition index (1 …) when a run is repeated.
    """

    name: str
    axis: str
    excitation: str
    from_hz: float
    to_hz: float
    rate_oct_per_min: float
    spacing: str
    steps_per_octave: float
    dwell_s: float
    duration_s: float
    amplitude: Amplitude
    settle_s: float
    repeat: int = 1

    @property
    def device(self) -> str:
        """``"shaker"`` or ``"stage"``."""
        return "shaker" if self.axis in SHAKER_AXES else "stage"


@dataclass(frozen=True)
class EnvelopeLimit:
    """Transmissibility envelope: |H[output, input]| ≤ ``max_db`` from ``from_hz`` to ``to_hz``."""

    output: str
    input: str
    from_hz: float
    to_hz: float
    max_db: float


@dataclass(frozen=True)
class AcceptanceLimits:
    """Acceptance limits; defaults as in the issue.

    Attributes
    ----------
    frequency_tolerance : float
        Natural frequency of each mode within ±this fraction of the model (0.05).
    damping_tolerance : float
        Damping ratio within ±this fraction of the model (0.25).
    mac_min : float
        MAC of each mode with the model's at least this (0.9).
    leg_stiffness_tolerance : float
        Each leg's identified stiffness within ±this fraction of nominal (0.10).
    cross_coupling_max_db : float or None
        Largest off-diagonal transmissibility peak allowed (dB), None to skip.
    envelopes : tuple of EnvelopeLimit
    """

    frequency_tolerance: float = 0.05
    damping_tolerance: float = 0.25
    mac_min: float = 0.9
    leg_stiffness_tolerance: float = 0.10
    cross_coupling_max_db: float | None = None
    envelopes: tuple[EnvelopeLimit, ...] = field(default=())


#: ``[analysis] sweep_method`` values.
SWEEP_METHODS = ("tracking", "fft")


@dataclass(frozen=True)
class Procedure:
    """A parsed procedure file.

    Attributes
    ----------
    path : Path
    sha256 : str
        Hash of the file's bytes.
    name, description : str
    isolator : Path
        Isolator description file (resolved relative to the procedure file).
    bench : Path or None
        Bench configuration (relative paths resolved likewise).
    formulation : str
        Model formulation the verdict is judged against.
    runs : tuple of RunSpec
        Expanded: a run with ``repeats = n`` appears n times.
    limits : AcceptanceLimits
        For the selected variant.
    variants : tuple of str
        Variant names the file defines.
    sweep_method : str
        How swept runs become FRFs (``[analysis] sweep_method``): ``"tracking"`` (the tracking filter,
        the paper's way; biased by fast sweeps) or ``"fft"`` (each run transformed whole: exact at any
        sweep rate).
    """

    path: Path
    sha256: str
    name: str
    description: str
    isolator: Path
    bench: Path | None
    formulation: str
    runs: tuple[RunSpec, ...]
    limits: AcceptanceLimits
    variant: str
    variants: tuple[str, ...]
    sweep_method: str = "tracking"


def _path(root: Fields, key: str, base: Path, default: Any = None) -> Path | None:
    if not root.has(key) and default is None:
        return None
    p = Path(root.string(key, default))
    p = p if p.is_absolute() else (base / p)
    if not p.is_file():
        raise root.error(key, f"no such file: {p}")
    return p


def _limits(t: Fields, base: AcceptanceLimits, *, variant: bool = False) -> AcceptanceLimits:
    t.reject_unknown(("frequency_tolerance", "damping_tolerance", "mac_min", "leg_stiffness_tolerance",
                      "cross_coupling_max_db", "envelopes") + (() if variant else ("variants",)))
    envelopes = base.envelopes
    if t.has("envelopes"):
        envs = []
        for e in t.tables("envelopes"):
            e.reject_unknown(("output", "input", "from_hz", "to_hz", "max_db"))
            envs.append(EnvelopeLimit(output=e.string("output", choices=DOF_NAMES),
                                      input=e.string("input", choices=DOF_NAMES),
                                      from_hz=e.number("from_hz", positive=True),
                                      to_hz=e.number("to_hz", 1e9, positive=True), max_db=e.number("max_db")))
        envelopes = tuple(envs)
    return replace(
        base,
        frequency_tolerance=t.number("frequency_tolerance", base.frequency_tolerance, positive=True),
        damping_tolerance=t.number("damping_tolerance", base.damping_tolerance, positive=True),
        mac_min=t.number("mac_min", base.mac_min, minimum=0.0, maximum=1.0),
        leg_stiffness_tolerance=t.number("leg_stiffness_tolerance", base.leg_stiffness_tolerance, positive=True),
        cross_coupling_max_db=t.number("cross_coupling_max_db", base.cross_coupling_max_db)
        if t.has("cross_coupling_max_db") else base.cross_coupling_max_db,
        envelopes=envelopes,
    )


def _runs(root: Fields) -> tuple[RunSpec, ...]:
    defaults = root.table("defaults", {})
    defaults.reject_unknown(("excitation", "from_hz", "to_hz", "rate_oct_per_min", "spacing", "steps_per_octave",
                             "dwell_s", "duration_s", "amplitude", "settle_s", "repeats"))
    specs: list[RunSpec] = []
    names: set[str] = set()
    tables = root.tables("runs")
    if not tables:
        raise root.error("runs", "at least one [[runs]] table is needed")
    for t in tables:
        def source(key: str, t: Fields = t) -> Fields:
            """The run's own table when it sets ``key``, else ``[defaults]`` when that does."""
            return t if t.has(key) or not defaults.has(key) else defaults

        def get_num(key: str, fallback: float, **kw: Any) -> float:
            return source(key).number(key, fallback, **kw)

        t.reject_unknown(("name", "axis", "excitation", "from_hz", "to_hz", "rate_oct_per_min", "spacing",
                          "steps_per_octave", "dwell_s", "duration_s", "amplitude", "settle_s", "repeats"))
        axis = t.string("axis", choices=DOF_NAMES)
        name = t.string("name", axis)
        excitation = source("excitation").string("excitation", "sweep", choices=EXCITATIONS)
        lo, hi = get_num("from_hz", 1.0, positive=True), get_num("to_hz", 30.0, positive=True)
        if hi <= lo:
            raise t.error("to_hz", f"must exceed from_hz ({lo:g} Hz)")
        try:
            amplitude = parse_amplitude(source("amplitude").string("amplitude"))
        except InvalidSetpoint as exc:
            raise source("amplitude").error("amplitude", str(exc)) from None
        expected_units = ("g", "mm") if axis in SHAKER_AXES else ("deg",)
        if amplitude.unit not in expected_units:
            raise t.error("amplitude", f"{axis} runs take {' or '.join(expected_units)}, got {amplitude}")
        repeats = source("repeats").integer("repeats", 1, minimum=1)
        for k in range(1, repeats + 1):
            run_name = name if repeats == 1 else f"{name}-{k}"
            if run_name in names:
                raise t.error("name", f"duplicate run name {run_name!r}")
            names.add(run_name)
            specs.append(RunSpec(
                name=run_name, axis=axis, excitation=excitation, from_hz=lo, to_hz=hi,
                rate_oct_per_min=get_num("rate_oct_per_min", 2.0, positive=True),
                spacing=source("spacing").string("spacing", "log", choices=("log", "linear")),
                steps_per_octave=get_num("steps_per_octave", 12.0, positive=True),
                dwell_s=get_num("dwell_s", 2.0, positive=True), duration_s=get_num("duration_s", 60.0, positive=True),
                amplitude=amplitude, settle_s=get_num("settle_s", 1.0, minimum=0.0), repeat=k))
    return tuple(specs)



def load_procedure(path: str | Path, variant: str | None = None) -> Procedure:
    """Read and validate a procedure file.

    Parameters
    ----------
    path
        The TOML file.
    variant
        Isolator variant whose limits apply (a key of ``[acceptance.variants]``); default: the
        isolator's name if the file defines it as a variant, else the base limits.

    Raises
    ------
    InputError
        One line naming the file and the field.
    """
    p = Path(path)
    data = load_toml(p)
    root = Fields(data, str(p))
    root.reject_unknown(("name", "description", "isolator", "bench", "formulation", "defaults", "runs",
                         "acceptance", "analysis"))
    analysis = root.table("analysis", {})
    analysis.reject_unknown(("sweep_method",))
    sweep_method = analysis.string("sweep_method", "tracking", choices=SWEEP_METHODS)
    base = p.resolve().parent
    isolator = _path(root, "isolator", base, "isolators/paper.toml")
    assert isolator is not None
    acc = root.table("acceptance", {})
    limits = _limits(acc, AcceptanceLimits())
    variants_t = acc.table("variants", {})
    variants = tuple(variants_t.data)
    chosen = variant or ""
    if variant is not None and variant not in variants:
        raise InputError(f"{p}: acceptance.variants: no variant {variant!r} (defined: {', '.join(variants) or 'none'})")
    if not chosen and isolator.stem in variants:
        chosen = isolator.stem
    # Every variant is validated, not only the one chosen: a typo in another variant is still a typo.
    variant_limits = {name: _limits(variants_t.table(name), limits, variant=True) for name in variants}
    if chosen:
        limits = variant_limits[chosen]
    return Procedure(
        path=p, sha256=hashlib.sha256(p.read_bytes()).hexdigest(), name=root.string("name", p.stem),
        description=root.string("description", ""), isolator=isolator, bench=_path(root, "bench", base),
        formulation=root.string("formulation", "rigid-body", choices=FORMULATIONS), runs=_runs(root),
        limits=limits, variant=chosen, variants=variants, sweep_method=sweep_method,
    )
