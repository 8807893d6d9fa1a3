"""Health replays of recorded flights: one log → diagnosis, many logs on processes or a dask cluster.

:func:`replay_file` reads a ``.tlog``, PX4 ULog or DataFlash log and diagnoses it; :func:`replay_many`
does that for a fleet (in this process, on local worker processes or on dask.distributed), writing the
per-flight HTML reports of :mod:`procedures.health_report` when asked; :func:`diagnose_arrays` diagnoses a
simulated flight straight from its arrays.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from drivers.mavlink import ImuStream, TelemetryLog
from drivers.onboard import read_flight_log
from ident.errors import InputError
from ident.health.diagnosis import HealthResult, HypothesisBank, diagnose, severity_json
from ident.health.motion import AlignedImus, MotionChannels, align_imus, motion_channels
from ident.health.tracks import FrequencyTracks, frequency_tracks
from ident.model.formulation import system_matrices
from procedures.allocator import ALLOCATOR_ENV, tune_allocator
from procedures.flight_file import ROLES, FlightConfig, analysis_band, load_flight
from procedures.flight_quality import DataQuality, log_quality

NO_STREAM = "no base/payload IMU stream"


_BANKS: dict[tuple[int, float], tuple[FlightConfig, HypothesisBank]] = {}


def bank_for(flight: FlightConfig, rate_hz: float) -> HypothesisBank:
    """The hypothesis bank of ``flight`` at ``rate_hz`` (cached per process and configuration object).

    A bank is reused when the rate agrees to 1e-6 relative; otherwise one is built for that rate.
    """
    key = (id(flight), round(rate_hz, 3))
    hit = _BANKS.get(key)
    if hit is not None and hit[0] is flight and abs(hit[1].dt * rate_hz - 1) <= 1e-6:
        return hit[1]
    bank = HypothesisBank(flight.spec.isolator, flight.health, 1.0 / rate_hz)
    if len(_BANKS) > 16:
        _BANKS.clear()
    _BANKS[key] = (flight, bank)
    return bank


@dataclass(frozen=True)
class FlightAnalysis:
    """Everything one replay produced (the report's material).

    Attributes
    ----------
    file : str
    log : TelemetryLog
    finding : str
        One plain sentence.
    aligned : AlignedImus or None
    motion : MotionChannels or None
    result : HealthResult or None
    tracks : FrequencyTracks or None
    quality : DataQuality or None
        The data-quality verdict; when insufficient there is no result and the final state is unknown.
    """

    file: str
    log: TelemetryLog
    finding: str
    aligned: AlignedImus | None = None
    motion: MotionChannels | None = None
    result: HealthResult | None = None
    tracks: FrequencyTracks | None = None
    quality: DataQuality | None = None

    def to_json(self) -> dict[str, Any]:
        """``{"file", "events", "final", "finding", "duration_s", "counts", "streams", "data_quality"}``."""
        if self.result is None:
            events: list[dict[str, object]] = []
            final: dict[str, object] = {"state": "unknown", "leg": None, **severity_json(None)}
        else:
            events = [e.to_json() for e in self.result.events]
            f = self.result.final
            p = float(self.result.posterior[-1].max()) if self.result.posterior.size else 1.0
            final = {"state": f.state, "leg": f.leg, "probability": round(p, 6), **severity_json(self.result.severity)}
        streams = {}
        for role, s in self.log.streams.items():
            streams[role] = {"component_id": s.component_id, "imu_id": s.imu_id, "samples": len(s),
                             "rate_hz": round(s.rate_hz, 3) if np.isfinite(s.rate_hz) else None,
                             "duplicates": s.duplicates, "out_of_order": s.out_of_order, "gaps": len(s.gaps),
                             "lost": s.lost}
        return {"file": self.file, "events": events, "final": final, "finding": self.finding,
                "duration_s": round(self.log.duration_s, 3), "counts": self.log.counts.to_json(),
                "streams": streams, "data_quality": None if self.quality is None else self.quality.to_json()}


def _log_time(stream: ImuStream, offset: float) -> np.ndarray:
    return stream.time_s + offset


def analyse_log(log: TelemetryLog, flight: FlightConfig, with_tracks: bool = True, threads: int = 1) -> FlightAnalysis:
    """Diagnose a read log (see :func:`replay_file`); ``threads`` compute a long flight's evidence pieces
    (:func:`ident.health.diagnosis.diagnose`).

    The data-quality verdict (:mod:`procedures.flight_quality`) comes first: when it says the data are
    insufficient the diagnosis is not run and the finding says why.  BLAS runs on one thread: every product
    here is a long sample array times a small matrix, where BLAS threads cost up to ten times the work
    (and a fleet already runs one process per core).
    """
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        return _analyse_log(log, flight, with_tracks, threads)


def _analyse_log(log: TelemetryLog, flight: FlightConfig, with_tracks: bool, threads: int) -> FlightAnalysis:
    quality = log_quality(log, ROLES, flight.expected_rate_hz)

    def undecided(finding: str, **kw: Any) -> FlightAnalysis:
        q = quality if not quality.sufficient else dataclasses.replace(quality, sufficient=False,
                                                                       reasons=(finding,))
        return FlightAnalysis(file=log.source, log=log, finding=finding, quality=q, **kw)

    missing = log.missing(ROLES)
    if missing:
        fmt = str(getattr(log.counts, "format", "tlog"))
        want = ", ".join(flight.describe_stream(r, fmt) for r in missing)
        return undecided(f"{NO_STREAM} ({want} absent)")
    if not quality.sufficient:
        return FlightAnalysis(file=log.source, log=log, finding=quality.finding, quality=quality)
    base, pay = log.streams["base"], log.streams["payload"]
    off_b = base.clock_offset_s
    off_p = off_b if pay.component_id == base.component_id else pay.clock_offset_s
    try:
        aligned = align_imus(_log_time(base, off_b), base.accel, base.gyro, _log_time(pay, off_p), pay.accel,
                             pay.gyro)
    except InputError as exc:
        return undecided(f"{NO_STREAM} usable ({exc})")
    min_s = flight.health.settle_s + 2 * flight.health.block_s
    if aligned.time_s[-1] - aligned.time_s[0] < min_s:
        return undecided(f"{NO_STREAM} long enough (base and payload overlap less than {min_s:g} s)",
                         aligned=aligned)
    sm = system_matrices(flight.spec.isolator, flight.formulation)
    try:
        motion = motion_channels(aligned, flight.geometry["base"], flight.geometry["payload"],
                                 flight.spec.isolator.layout.height, sm.reference_point,
                                 analysis_band(flight.health.band_hz, aligned.rate_hz), with_payload_accel=with_tracks)
    except InputError as exc:  # e.g. a rate too low for the band: nothing can be decided
        return undecided(f"{NO_STREAM} usable ({exc})", aligned=aligned)
    bank = bank_for(flight, aligned.rate_hz)
    result = diagnose(motion, flight.spec.isolator, flight.health, bank, threads=threads)
    tracks = None
    if with_tracks:
        ts = flight.tracks
        tracks = frequency_tracks(motion, flight.spec.isolator, flight.formulation, ts.window_s, ts.hop_s,
                                  analysis_band(ts.band_hz, aligned.rate_hz))
    final = result.final
    if final.state == "intact":
        finding = "isolator intact" if not result.events else "isolator intact at the end of the log"
    else:
        p = float(result.posterior[-1].max())
        sev = result.severity
        word = "degrading" if final.state == "leg_degrading" else "degraded"
        what = "broken" if final.state == "leg_broken" else (
            word if sev is None else  # the hypothesis' fraction is no estimate
            f"{word} ({sev.fraction:.3f} of its stiffness, {sev.interval[0]:.3f}–{sev.interval[1]:.3f})")
        first = next(e for e in result.events if e.state == final.state and e.leg == final.leg)
        finding = f"leg {final.leg} {what} since t = {first.t_s:.2f} s (probability {p:.3f})"
    return FlightAnalysis(file=log.source, log=log, finding=finding, aligned=aligned, motion=motion,
                          result=result, tracks=tracks, quality=quality)


def replay_file(path: str | Path, flight: FlightConfig | None = None, with_tracks: bool = True,
                threads: int = 1) -> FlightAnalysis:
    """Read a .tlog, PX4 ULog or ArduPilot DataFlash log (told apart by content) as far as it goes; diagnose it
    (``threads``: see :func:`analyse_log`).

    Logs without both IMU streams give the counts and a plain "no base/payload IMU stream" finding that
    names where the missing stream was looked for (tlog message and ids, or onboard topic and instance);
    logs whose data-quality verdict is insufficient give "unknown: insufficient data (…)".

    Raises
    ------
    drivers.onboard.NotAFlightLog
        The file is none of a MAVLink tlog, a PX4 ULog or a DataFlash log (format detected from its
        content): one line naming it.
    """
    fl = flight or load_flight()
    return analyse_log(read_flight_log(path, fl.selection, fl.onboard)[1], fl, with_tracks, threads)


def evidence_threads() -> int:
    """Threads for one replay in a process of its own: the cores this process may use, at most 2."""
    import os

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(2, cores))


def _replay_job(path: str, flight_path: str | None, report_dir: str | None, threads: int = 1,
                folder_name: str | None = None) -> dict[str, Any]:
    """One fleet job (runs in a worker process or on a dask worker): JSON summary, report written there
    (in ``report_dir/folder_name``)."""
    flight = _flight_cached(flight_path)
    analysis = replay_file(path, flight, with_tracks=report_dir is not None, threads=threads)
    if report_dir is not None:
        from procedures.health_report import write_flight_report

        write_flight_report(analysis, Path(report_dir), window_s=flight.tracks.window_s, folder_name=folder_name)
    return analysis.to_json()


@lru_cache(maxsize=4)
def _flight_cached(flight_path: str | None) -> FlightConfig:
    return load_flight(flight_path)


LOCAL_DASK = "local"  # --dask local: a dask.distributed LocalCluster of worker processes on this machine


def replay_many(paths: Sequence[str | Path], flight_path: str | Path | None = None, workers: int = 1,
                dask_address: str | None = None, report_dir: str | Path | None = None,
                progress: Callable[[int, int], None] | None = None) -> list[dict[str, Any]]:
    """Replay many logs: in this process, on ``workers`` local processes, or on dask.distributed.

    ``dask_address`` is a scheduler address (a trusted cluster: it runs this code on the logs named), or
    ``"local"`` for a :class:`dask.distributed.LocalCluster` of ``workers`` single-threaded worker processes
    started for the call and closed after it.  Each job reads one log and returns only its JSON summary
    (a few kB), so the memory of the caller does not grow with the flights' data; a worker holds one
    flight at a time.  In this process, each flight's evidence pieces run on up to two threads
    (:func:`evidence_threads`); a worker process or a dask worker uses one.  ``progress(done, total)`` is
    called as each flight finishes (in finishing order).  With ``report_dir``, each flight's page goes in
    its own sub-folder (:func:`procedures.health_report.report_folders`: logs of the same name in different
    folders do not overwrite each other's pages).

    Returns the JSON summaries in the order of ``paths``.
    """
    fp = None if flight_path is None else str(flight_path)
    rd = None if report_dir is None else str(report_dir)
    _flight_cached(fp)  # configuration errors surface here, before any job starts
    items = [str(p) for p in paths]
    total = len(items)
    out: list[dict[str, Any] | None] = [None] * total
    if rd is None:
        folders: list[str | None] = [None] * total
    else:
        from procedures.health_report import report_folders

        folders = list(report_folders(items))
    if dask_address:
        return _replay_dask(items, fp, rd, folders, workers, dask_address, progress)
    if workers > 1 and total > 1:
        from concurrent.futures import ProcessPoolExecutor, as_completed

        with ProcessPoolExecutor(max_workers=min(workers, total), initializer=tune_allocator) as pool:
            futs = {pool.submit(_replay_job, p, fp, rd, folder_name=folders[i]): i for i, p in enumerate(items)}
            for done, f in enumerate(as_completed(futs), start=1):
                out[futs.pop(f)] = f.result()
                if progress:
                    progress(done, total)
        return [o for o in out if o is not None]
    threads = evidence_threads()  # one flight at a time here: its evidence pieces on the cores
    tune_allocator()
    for i, p in enumerate(items):
        out[i] = _replay_job(p, fp, rd, threads, folders[i])
        if progress:
            progress(i + 1, total)
    return [o for o in out if o is not None]


def local_cluster(workers: int) -> Any:
    """A dask ``LocalCluster`` of ``workers`` single-threaded worker processes, their allocator set as
    :func:`procedures.allocator.tune_allocator` sets this one's (through the environment they are spawned with)."""
    import dask
    from dask.distributed import LocalCluster

    spawn_env = {f"distributed.nanny.pre-spawn-environ.{k}": v for k, v in ALLOCATOR_ENV.items()}
    with dask.config.set(spawn_env):
        return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)


def _replay_dask(items: list[str], fp: str | None, rd: str | None, folders: list[str | None], workers: int,
                 address: str,
                 progress: Callable[[int, int], None] | None) -> list[dict[str, Any]]:
    """:func:`replay_many` on a dask.distributed scheduler (or a LocalCluster started here)."""
    try:
        from dask.distributed import Client, as_completed
    except ImportError:  # pragma: no cover - dask[distributed] is a dependency
        raise InputError("--dask: dask.distributed is not installed (pip install 'dask[distributed]')") from None
    cluster = None
    if address == LOCAL_DASK:
        cluster = local_cluster(workers)
        target: Any = cluster
    else:
        target = address
    try:
        try:
            client = Client(target, timeout="5s")
        except OSError as exc:
            raise InputError(f"--dask {address}: cannot connect ({exc})") from None
        try:
            futures = client.map(_replay_job, items, [fp] * len(items), [rd] * len(items), [1] * len(items), folders,
                                 pure=False)
            index = {f.key: i for i, f in enumerate(futures)}
            out: list[dict[str, Any] | None] = [None] * len(items)
            for done, f in enumerate(as_completed(futures), start=1):
                out[index[f.key]] = f.result()
                f.release()  # the summary is here now; the worker may forget it
                if progress:
                    progress(done, len(items))
            del futures
        finally:
            client.close()
    finally:
        if cluster is not None:
            cluster.close()
    return [o for o in out if o is not None]


def diagnose_arrays(flight_sim: Any, flight: FlightConfig | None = None, with_tracks: bool = False,
                    drop_lost: bool = True) -> tuple[HealthResult, FrequencyTracks | None]:
    """Diagnose a :class:`bench.sim.flight.SimulatedFlight` straight from its arrays (no tlog).

    The samples are taken at their sent time stamps (vehicle clock with jitter, shifted to the log's time
    base) and, with ``drop_lost``, thinned by the flight's own single-message loss probability, so the
    array path sees the same kind of data as a replay of the written log.
    """
    fl = flight or load_flight()
    cfg = flight_sim.config
    rng = np.random.default_rng([cfg.seed, 0xA77A])
    parts = []
    for trace in (flight_sim.base, flight_sim.payload):
        keep = rng.random(trace.time_s.size) >= (cfg.loss_probability if drop_lost else 0.0)
        parts.append((trace.stamp_s[keep] - cfg.boot_offset_s, trace.accel[keep], trace.gyro[keep]))
    aligned = align_imus(*parts[0], *parts[1])
    sm = system_matrices(fl.spec.isolator, fl.formulation)
    motion = motion_channels(aligned, fl.geometry["base"], fl.geometry["payload"], fl.spec.isolator.layout.height,
                             sm.reference_point, analysis_band(fl.health.band_hz, aligned.rate_hz))
    result = diagnose(motion, fl.spec.isolator, fl.health, bank_for(fl, aligned.rate_hz))
    tracks = None
    if with_tracks:
        ts = fl.tracks
        tracks = frequency_tracks(motion, fl.spec.isolator, fl.formulation, ts.window_s, ts.hop_s,
                                  analysis_band(ts.band_hz, aligned.rate_hz))
    return result, tracks
