"""Swept-sine campaigns: run every run of a procedure on the bench, record, identify, judge, report.

A campaign directory holds::

    campaign.json        how it was started and which runs are complete (written after each run)
    runs/<run>.mcap      one recording per completed run
    runs/<run>.partial-N.mcap   what an interrupted run recorded (kept, never reused, listed)
    runs/<run>.aborted.mcap     what an aborted run recorded (kept, listed)
    record.json          the frozen test record (measurements, verdict)
    analysis.json        identification, comparison and updating results (what the report shows)
    report.html          self-contained report

An interrupted or aborted campaign keeps everything it recorded and says why it stopped; the state and
the record count the interruptions (a killed campaign's are counted when it is resumed, from the partial
recordings it left) and list every partial recording kept;
:func:`resume_campaign` continues from the last completed run with the same settings.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import json
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from bench.config import load_bench_config
from bench.errors import BenchError, InsufficientData, SessionAborted, SessionInterrupted
from bench.faults import BENCH, parse_faults
from bench.recording.analysis import frf_from_recordings, inner_band
from bench.session import BenchSession, ExcitationRequest
from ident.errors import InputError, NoModeFound
from ident.model.isolator_file import IsolatorSpec, load_isolator
from procedures.acceptance import analyse, judge_analysis
from procedures.acceptance_report import write_report
from procedures.campaign_results import read_analysis, write_analysis
from procedures.procedure_file import Procedure, RunSpec, load_procedure
from procedures.test_record import (
    PartialRef,
    RecordingRef,
    TestRecord,
    Verdict,
    read_record,
    sha256_file,
    write_record,
)

STATE_FILE = "campaign.json"
RECORD_FILE = "record.json"
ANALYSIS_FILE = "analysis.json"
REPORT_FILE = "report.html"


class CampaignError(BenchError):
    """A campaign directory that cannot be used (missing, not a campaign, procedure changed)."""


@dataclass(frozen=True)
class CampaignSettings:
    """How a campaign was started; stored in ``campaign.json`` so a resume repeats it exactly.

    Attributes
    ----------
    procedure : str
        Path of the procedure file; ``procedure_sha256`` its hash when started.
    simulate : bool
        Simulated bench.
    bench : str
        Bench configuration file used.
    faults : tuple of str
        Fault specs injected into the simulation.
    serial, operator : str
    seed : int
        Base seed of the simulation (run k uses seed·1000 + k).
    leg_spread : float
        Relative standard deviation of the simulated unit's leg stiffness and damping (a plausibly
        built unit); 0 for the nominal isolator.
    variant : str or None
        Isolator variant whose limits apply.
    started_utc : str
    """

    procedure: str
    procedure_sha256: str
    simulate: bool
    bench: str
    faults: tuple[str, ...]
    serial: str
    operator: str
    seed: int
    leg_spread: float
    variant: str | None
    started_utc: str


def _now() -> str:
    return dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def software_version() -> str:
    """Installed isobench version."""
    try:
        return version("isobench")
    except PackageNotFoundError:  # pragma: no cover
        return "unknown"


def _read_state(directory: Path) -> dict[str, Any]:
    path = directory / STATE_FILE
    if not path.is_file():
        raise CampaignError(f"{directory}: not a campaign directory (no {STATE_FILE})")
    try:
        state = json.loads(path.read_text())
        CampaignSettings(**state["settings"])
    except (ValueError, KeyError, TypeError) as exc:
        raise CampaignError(f"{path}: unreadable campaign state ({exc})") from None
    return state


def _write_state(directory: Path, state: dict[str, Any]) -> None:
    tmp = directory / (STATE_FILE + ".tmp")
    tmp.write_text(json.dumps(state, indent=2))
    tmp.replace(directory / STATE_FILE)


def built_unit(spec: IsolatorSpec, spread: float, seed: int) -> IsolatorSpec:
    """The simulated unit: nominal legs scattered by ``spread`` (relative, normal), reproducibly."""
    if spread <= 0:
        return spec
    rng = np.random.default_rng(seed)
    iso = spec.isolator
    k = iso.stiffness * (1 + spread * rng.standard_normal(iso.n_legs))
    c = iso.damping * (1 + spread * rng.standard_normal(iso.n_legs))
    return dataclasses.replace(spec, isolator=iso.with_leg_properties(k, c))


def _request(run: RunSpec) -> ExcitationRequest:
    return ExcitationRequest(axis=run.axis, kind=run.excitation, from_hz=run.from_hz, to_hz=run.to_hz,
                             rate_oct_per_min=run.rate_oct_per_min, amplitude=run.amplitude, spacing=run.spacing,
                             steps_per_octave=run.steps_per_octave, dwell_s=run.dwell_s, settle_s=run.settle_s,
                             duration_s=run.duration_s)


def start_campaign(procedure_path: str | Path, directory: str | Path, *, simulate: bool,
                   bench: str | Path | None = None, faults: Sequence[str] = (), serial: str = "SIM-0001",
                   operator: str = "unknown", seed: int = 1, leg_spread: float = 0.03,
                   variant: str | None = None) -> Path:
    """Create a campaign directory with its settings (nothing is run yet)."""
    proc = load_procedure(procedure_path, variant)
    parse_faults(faults, BENCH, load_isolator(proc.isolator).isolator.n_legs)  # validate before anything is written
    if faults and not simulate:
        raise InputError("--fault: faults can only be injected into the simulated bench (--sim)")
    bench_path = Path(bench) if bench is not None else proc.bench
    if bench_path is None:
        raise InputError(f"{proc.path}: bench: missing (and no --bench given)")
    load_bench_config(bench_path)
    out = Path(directory)
    if (out / STATE_FILE).exists():
        raise CampaignError(f"{out}: already holds a campaign (use 'isobench campaign resume {out}')")
    (out / "runs").mkdir(parents=True, exist_ok=True)
    settings = CampaignSettings(procedure=str(Path(procedure_path).resolve()), procedure_sha256=proc.sha256,
                                simulate=simulate, bench=str(bench_path.resolve()), faults=tuple(faults),
                                serial=serial, operator=operator, seed=seed,
                                leg_spread=leg_spread if simulate else 0.0, variant=variant, started_utc=_now())
    _write_state(out, {"settings": dataclasses.asdict(settings), "completed": [], "status": "started",
                       "reason": "", "interruptions": 0})
    return out


def continue_campaign(directory: str | Path, *, progress: bool | None = None,
                      stop_after: int | None = None) -> TestRecord:
    """Run the remaining runs of a campaign, then identify, judge and report.

    Parameters
    ----------
    directory
        A directory made by :func:`start_campaign`.
    progress
        Progress bars on stderr (None: when stderr is a terminal).
    stop_after
        Stop (as if interrupted) after this many newly completed runs — for tests and rehearsals.

    Returns
    -------
    TestRecord
        With verdict PASS/FAIL, or ABORTED when a run was aborted by the bench's safety supervisor
        or interrupted (the record then says why, and the campaign can be resumed).
    """
    out = Path(directory)
    state = _read_state(out)
    settings = CampaignSettings(**{**state["settings"], "faults": tuple(state["settings"]["faults"])})
    proc = load_procedure(settings.procedure, settings.variant)
    if proc.sha256 != settings.procedure_sha256:
        raise CampaignError(f"{settings.procedure}: the procedure file changed since the campaign started")
    spec = load_isolator(proc.isolator)
    bench = load_bench_config(settings.bench)
    unit = built_unit(spec, settings.leg_spread, settings.seed)
    faults = parse_faults(settings.faults, BENCH, spec.isolator.n_legs)
    _adopt_orphans(out, state)
    done = {c["run"] for c in state["completed"]}
    show = sys.stderr.isatty() if progress is None else progress
    overall = tqdm(total=len(proc.runs), initial=len(done), desc="campaign", unit="run", disable=not show,
                   file=sys.stderr, position=0)
    newly = 0
    try:
        for index, run in enumerate(proc.runs):
            if run.name in done:
                continue
            if stop_after is not None and newly >= stop_after:
                return _stop(out, state, settings, proc, "interrupted", "stopped on request after "
                             f"{newly} run(s)")
            target = out / "runs" / f"{run.name}.mcap"
            partial = _fresh_partial(out / "runs", run.name)
            overall.set_postfix_str(f"{run.name}: {run.axis} {run.excitation} {run.from_hz:g}-{run.to_hz:g} Hz")
            session = BenchSession(bench, simulate=settings.simulate, isolator=unit, faults=faults,
                                   seed=settings.seed * 1000 + index, progress=show)
            try:
                result = session.run(_request(run), partial)
            except KeyboardInterrupt as exc:  # SIGINT / SIGTERM: the session stopped the drives, kept the recording
                state["interruptions"] = state.get("interruptions", 0) + 1
                signal_name = exc.signal_name if isinstance(exc, SessionInterrupted) else "SIGINT"
                _keep_partial(out, state, run.name, partial, f"interrupted ({signal_name})")
                _write_state(out, state)
                return _stop(out, state, settings, proc, "interrupted", f"interrupted during run {run.name}")
            except SessionAborted as exc:  # a device fault, a unit that cannot stand: nothing to judge
                aborted = out / "runs" / f"{run.name}.aborted.mcap"
                if partial.exists():
                    partial.replace(aborted)
                    _keep_partial(out, state, run.name, aborted, str(exc))
                return _stop(out, state, settings, proc, "aborted", f"run {run.name} {exc}")
            if result.aborted or result.insufficient:
                aborted = out / "runs" / f"{run.name}.aborted.mcap"
                partial.replace(aborted)
                why = (f"aborted by the bench: {result.reason}" if result.aborted
                       else f"recorded nothing useful: {result.insufficient}")
                _keep_partial(out, state, run.name, aborted, why)
                return _stop(out, state, settings, proc, "aborted", f"run {run.name} {why}")
            partial.replace(target)
            state["completed"].append({"run": run.name, "path": str(target.relative_to(out)),
                                       "sha256": sha256_file(target)})
            state["status"] = "running"
            _write_state(out, state)
            newly += 1
            overall.update(1)
    finally:
        overall.close()
    return _finish(out, state, settings, proc, spec)


def _keep_partial(out: Path, state: dict[str, Any], run: str, path: Path, why: str) -> None:
    """List a partial recording kept in the campaign directory (campaign.json ``partials``)."""
    rel = str(path.relative_to(out))
    kept = state.setdefault("partials", [])
    if path.is_file() and all(p["path"] != rel for p in kept):
        kept.append({"run": run, "path": rel, "sha256": sha256_file(path), "why": why})


def _adopt_orphans(out: Path, state: dict[str, Any]) -> None:
    """Partial recordings not yet listed were left by a campaign killed mid-run: count and list them."""
    listed = {p["path"] for p in state.get("partials", [])}
    orphans = sorted(p for p in (out / "runs").glob("*.partial-*.mcap") if str(p.relative_to(out)) not in listed)
    for p in orphans:
        state["interruptions"] = state.get("interruptions", 0) + 1
        _keep_partial(out, state, p.name.split(".partial-")[0], p, "interrupted (the campaign was killed)")
    if orphans:
        _write_state(out, state)


def _fresh_partial(runs: Path, name: str) -> Path:
    """``<name>.partial-N.mcap`` with N past every earlier attempt's, so no attempt is overwritten."""
    n = 1
    while (runs / f"{name}.partial-{n}.mcap").exists():
        n += 1
    return runs / f"{name}.partial-{n}.mcap"


def _base_record(state: dict[str, Any], settings: CampaignSettings, proc: Procedure, verdict: Verdict,
                 reason: str, measurements: tuple[Any, ...] = (), failed_legs: tuple[int, ...] = ()) -> TestRecord:
    spec_name = Path(proc.isolator).stem
    return TestRecord(
        serial=settings.serial, operator=settings.operator, started_utc=settings.started_utc,
        finished_utc=_now(), software_version=software_version(), procedure=settings.procedure,
        procedure_sha256=settings.procedure_sha256, isolator=spec_name, variant=proc.variant,
        formulation=proc.formulation, bench="simulated" if settings.simulate else settings.bench,
        faults=settings.faults,
        recordings=tuple(RecordingRef(c["run"], c["path"], c["sha256"]) for c in state["completed"]),
        measurements=measurements, verdict=verdict, abort_reason=reason, failed_legs=failed_legs,
        interruptions=int(state.get("interruptions", 0)),
        partials=tuple(PartialRef(p["run"], p["path"], p["sha256"], p["why"]) for p in state.get("partials", [])))


def _stop(out: Path, state: dict[str, Any], settings: CampaignSettings, proc: Procedure, status: str,
          reason: str) -> TestRecord:
    state["status"], state["reason"] = status, reason
    _write_state(out, state)
    record = _base_record(state, settings, proc, "ABORTED", reason)
    write_record(record, out / RECORD_FILE)
    write_report(out / REPORT_FILE, record, None, proc.limits.leg_stiffness_tolerance)
    return record


def _band(proc: Procedure) -> tuple[float, float] | None:
    """The band every run covers, without the sweeps' ramps (as the FRF estimate trims each run)."""
    return inner_band((max(r.from_hz for r in proc.runs), min(r.to_hz for r in proc.runs)))


def _finish(out: Path, state: dict[str, Any], settings: CampaignSettings, proc: Procedure,
            spec: IsolatorSpec) -> TestRecord:
    paths = [out / c["path"] for c in state["completed"]]
    for c, p in zip(state["completed"], paths, strict=True):
        if sha256_file(p) != c["sha256"]:
            raise CampaignError(f"{p}: recording changed since it was recorded (hash mismatch)")
    # The recordings are the campaign's own: whatever stops their analysis is a verdict on the data
    # (unknown, exit 3, recorded), never a user's bad input.
    try:
        frf, _ = frf_from_recordings(paths, height=float(spec.isolator.layout.height),
                                     sweep_method=proc.sweep_method)
    except InsufficientData as exc:  # a recording too damaged to judge: unknown, never PASS
        return _stop(out, state, settings, proc, "aborted", str(exc))
    except InputError as exc:  # e.g. runs whose swept ranges do not overlap, too few lines left
        return _stop(out, state, settings, proc, "aborted", f"unknown: insufficient data ({exc})")
    try:
        analysis = analyse(frf, spec, proc.formulation, band_hz=_band(proc))
    except NoModeFound as exc:  # complete recordings in which no mode can be identified: unknown, never PASS
        return _stop(out, state, settings, proc, "aborted", f"unknown: no modes identified ({exc})")
    except InputError as exc:  # e.g. fewer than 4 lines in the procedure's band once masked
        return _stop(out, state, settings, proc, "aborted", f"unknown: insufficient data ({exc})")
    measurements, failed_legs = judge_analysis(analysis, proc.limits)
    verdict: Verdict = "FAIL" if any(m.outcome == "FAIL" for m in measurements) else "PASS"
    record = _base_record(state, settings, proc, verdict, "", tuple(measurements), tuple(failed_legs))
    write_analysis(analysis, out / ANALYSIS_FILE)
    write_record(record, out / RECORD_FILE)
    write_report(out / REPORT_FILE, record, analysis, proc.limits.leg_stiffness_tolerance)
    state["status"], state["reason"] = "complete", ""
    _write_state(out, state)
    return record


def rerender_report(directory: str | Path) -> Path:
    """Re-render ``report.html`` from ``record.json`` and ``analysis.json`` alone."""
    out = Path(directory)
    if not (out / RECORD_FILE).is_file():
        raise CampaignError(f"{out}: no {RECORD_FILE} (not a finished or stopped campaign)")
    try:
        record = read_record(out / RECORD_FILE)
    except (ValueError, KeyError, TypeError) as exc:
        raise CampaignError(f"{out / RECORD_FILE}: unreadable test record ({exc})") from None
    analysis = read_analysis(out / ANALYSIS_FILE) if (out / ANALYSIS_FILE).is_file() else None
    tolerance = 0.10
    for m in record.measurements:
        if m.group == "leg_stiffness" and m.high is not None:
            tolerance = m.high - 1.0
            break
    return write_report(out / REPORT_FILE, record, analysis, tolerance)
