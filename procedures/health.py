"""Health replays of flights: flight configuration, one log → diagnosis, fleets, live monitoring, reports.

A flight configuration (TOML, ``procedures/flights/default.toml`` by default) names the isolator file and
formulation, the telemetry convention (system id, IMU message and fields, which component / IMU id is the
base and which the payload), each IMU's position and axes, and the diagnosis settings.
"""

from __future__ import annotations

import dataclasses
import html
import json
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from drivers.mavlink import (
    ImuMessageSpec,
    ImuStream,
    StreamSource,
    TelemetryLog,
    TelemetrySelection,
    UdpTelemetry,
    read_tlog,
)
from ident.errors import InputError
from ident.health.bank import NoiseModel
from ident.health.diagnosis import HealthConfig, HealthMonitor, HealthResult, HypothesisBank, diagnose
from ident.health.motion import AlignedImus, ImuGeometry, MotionChannels, align_imus, motion_channels
from ident.health.posterior import SwitchingPrior
from ident.health.tracks import FrequencyTracks, frequency_tracks
from ident.model.formulation import check_formulation, system_matrices
from ident.model.isolator_file import IsolatorSpec, load_isolator
from ident.toml_fields import Fields, load_toml
from procedures.flight_signing import signing_from_flight

ROLES = ("base", "payload")
NO_STREAM = "no base/payload IMU stream"


def default_flight_path() -> Path:
    """``procedures/flights/default.toml``."""
    return Path(__file__).resolve().parent / "flights" / "default.toml"


@dataclass(frozen=True)
class TrackSettings:
    """Window settings of the frequency tracks (s, s, Hz)."""

    window_s: float = 4.0
    hop_s: float = 2.0
    band_hz: tuple[float, float] = (3.0, 35.0)


@dataclass(frozen=True)
class FlightConfig:
    """A parsed flight configuration.

    Attributes
    ----------
    source : str
    spec : IsolatorSpec
    formulation : str
    selection : TelemetrySelection
    geometry : dict of role → ImuGeometry
    health : HealthConfig
    tracks : TrackSettings
    severity : int
        MAV_SEVERITY of the STATUSTEXT sent in live mode.
    """

    source: str
    spec: IsolatorSpec
    formulation: str
    selection: TelemetrySelection
    geometry: dict[str, ImuGeometry]
    health: HealthConfig
    tracks: TrackSettings
    severity: int = 4


def _band(f: Fields, key: str, default: tuple[float, float]) -> tuple[float, float]:
    v = f.vector(key, 2, default=list(default))
    if not 0 < v[0] < v[1]:
        raise f.error(key, f"expected [low, high] with 0 < low < high, got {list(v)}")
    return float(v[0]), float(v[1])


def _axes(f: Fields) -> np.ndarray:
    if not f.has("axes"):
        return np.eye(3)
    rows = f.matrix("axes", 3)
    if rows.shape != (3, 3):
        raise f.error("axes", "expected three axes [x, y, z], each 3 numbers")
    r = rows.T  # columns are the sensor axes
    if not np.allclose(r.T @ r, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
        raise f.error("axes", "the three axes must be orthonormal and right-handed")
    return r


def load_flight(path: str | Path | None = None) -> FlightConfig:
    """Read a flight configuration (default ``procedures/flights/default.toml``).

    Raises
    ------
    InputError
        One line naming the file and field.
    """
    p = default_flight_path() if path is None else Path(path)
    root = Fields(load_toml(p), str(p))
    root.reject_unknown(("name", "description", "isolator", "telemetry", "imu", "diagnosis", "tracks", "live",
                         "signing"))
    iso = root.table("isolator", {})
    iso_file = iso.string("file", "")
    spec = load_isolator((p.parent / iso_file) if iso_file else None)
    formulation = iso.string("formulation", "rigid-body", choices=("rigid-body", "paper"))
    tel = root.table("telemetry", {})
    id_field = tel.string("id_field", "id")
    fields3 = {}
    for key, default in (("accel_fields", ["xacc", "yacc", "zacc"]), ("gyro_fields", ["xgyro", "ygyro", "zgyro"])):
        names = tel.strings(key, default)
        if len(names) != 3:
            raise tel.error(key, f"expected three field names, got {len(names)}")
        fields3[key] = (names[0], names[1], names[2])
    message = ImuMessageSpec(
        message=tel.string("message", "HIGHRES_IMU"), time_field=tel.string("time_field", "time_usec"),
        time_scale_s=tel.number("time_scale_s", 1e-6, positive=True),
        accel_fields=fields3["accel_fields"], accel_scale=tel.number("accel_scale", 1.0),
        gyro_fields=fields3["gyro_fields"], gyro_scale=tel.number("gyro_scale", 1.0),
        id_field=id_field or None)
    try:
        message.layout()
    except Exception as exc:  # pymavlink does not know the message / field
        raise tel.error("message", str(exc)) from None
    imu = root.table("imu", {})
    streams: dict[str, StreamSource] = {}
    geometry: dict[str, ImuGeometry] = {}
    for role, default_id in (("base", 0), ("payload", 1)):
        t = imu.table(role, {})
        streams[role] = StreamSource(component_id=t.integer("component_id", 154, minimum=0),
                                     imu_id=t.integer("imu_id", default_id, minimum=0))
        geometry[role] = ImuGeometry(position_m=t.vector("position_m", 3, default=[0.0, 0.0, 0.0]),
                                     orientation=_axes(t))
    if streams["base"] == streams["payload"]:
        raise imu.error("payload", "base and payload IMU name the same component and IMU id")
    d = root.table("diagnosis", {})
    frac = d.number("degraded_fraction", 0.5, minimum=0.0, maximum=1.0)
    noise = NoiseModel(input_sigma=d.vector("input_sigma", 6, default=[0.03] * 3 + [0.15] * 3),
                       output_sigma=d.vector("output_sigma", 6, default=[0.03] * 3 + [0.0015] * 3))
    if np.any(noise.input_sigma <= 0) or np.any(noise.output_sigma <= 0):
        raise d.error("input_sigma", "every noise value must be positive")
    try:
        prior = SwitchingPrior(switch_probability=d.number("switch_probability", 1e-6),
                               initial_intact=d.number("initial_intact", 0.999),
                               tempering=d.number("tempering", 0.2),
                               max_block_evidence=d.number("max_block_evidence", 6.0))
    except InputError as exc:
        raise d.error("switch_probability", str(exc)) from None
    health = HealthConfig(formulation=check_formulation(formulation),
                          degraded_fraction=frac if 0 < frac < 1 else None,
                          block_s=d.number("block_s", 0.25, positive=True), band_hz=_band(d, "band_hz", (2.0, 40.0)),
                          noise=noise, prior=prior, settle_s=d.number("settle_s", 1.0, minimum=0.0),
                          gap_settle_s=d.number("gap_settle_s", 0.05, minimum=0.0),
                          robust_dof=d.number("robust_dof", 4.0, minimum=0.0) or None)
    tr = root.table("tracks", {})
    tracks = TrackSettings(window_s=tr.number("window_s", 4.0, positive=True), hop_s=tr.number("hop_s", 2.0,
                                                                                               positive=True),
                           band_hz=_band(tr, "band_hz", (3.0, 35.0)))
    live = root.table("live", {})
    return FlightConfig(source=str(p), spec=spec, formulation=formulation,
                        selection=TelemetrySelection(system_id=tel.integer("system_id", 1, minimum=0),
                                                     message=message, streams=streams,
                                                     signing=signing_from_flight(root, p.parent)),
                        geometry=geometry, health=health, tracks=tracks,
                        severity=live.integer("statustext_severity", 4, minimum=0))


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
    """

    file: str
    log: TelemetryLog
    finding: str
    aligned: AlignedImus | None = None
    motion: MotionChannels | None = None
    result: HealthResult | None = None
    tracks: FrequencyTracks | None = None

    def to_json(self) -> dict[str, Any]:
        """``{"file", "events", "final", "finding", "duration_s", "counts", "streams"}``."""
        if self.result is None:
            events: list[dict[str, object]] = []
            final: dict[str, object] = {"state": "unknown", "leg": None}
        else:
            events = [e.to_json() for e in self.result.events]
            f = self.result.final
            p = float(self.result.posterior[-1].max()) if self.result.posterior.size else 1.0
            final = {"state": f.state, "leg": f.leg, "probability": round(p, 6)}
        streams = {}
        for role, s in self.log.streams.items():
            streams[role] = {"component_id": s.component_id, "imu_id": s.imu_id, "samples": len(s),
                             "rate_hz": round(s.rate_hz, 3) if np.isfinite(s.rate_hz) else None,
                             "duplicates": s.duplicates, "out_of_order": s.out_of_order, "gaps": len(s.gaps),
                             "lost": s.lost}
        return {"file": self.file, "events": events, "final": final, "finding": self.finding,
                "duration_s": round(self.log.duration_s, 3), "counts": self.log.counts.to_json(),
                "streams": streams}


def _log_time(stream: ImuStream, offset: float) -> np.ndarray:
    return stream.time_s + offset


def analyse_log(log: TelemetryLog, flight: FlightConfig, with_tracks: bool = True) -> FlightAnalysis:
    """Diagnose a read log (see :func:`replay_file`)."""
    missing = log.missing(ROLES)
    sel = flight.selection
    if missing:
        want = ", ".join(f"{r}: {sel.message.message} from {sel.system_id}/{sel.streams[r].component_id}"
                         f" id {sel.streams[r].imu_id}" for r in missing)
        return FlightAnalysis(file=log.source, log=log, finding=f"{NO_STREAM} ({want} absent)")
    base, pay = log.streams["base"], log.streams["payload"]
    off_b = base.clock_offset_s
    off_p = off_b if pay.component_id == base.component_id else pay.clock_offset_s
    try:
        aligned = align_imus(_log_time(base, off_b), base.accel, base.gyro, _log_time(pay, off_p), pay.accel,
                             pay.gyro)
    except InputError as exc:
        return FlightAnalysis(file=log.source, log=log, finding=f"{NO_STREAM} usable ({exc})")
    min_s = flight.health.settle_s + 2 * flight.health.block_s
    if aligned.time_s[-1] - aligned.time_s[0] < min_s:
        return FlightAnalysis(file=log.source, log=log, aligned=aligned,
                              finding=f"{NO_STREAM} long enough (base and payload overlap less than {min_s:g} s)")
    sm = system_matrices(flight.spec.isolator, flight.formulation)
    motion = motion_channels(aligned, flight.geometry["base"], flight.geometry["payload"],
                             flight.spec.isolator.layout.height, sm.reference_point, flight.health.band_hz)
    bank = bank_for(flight, aligned.rate_hz)
    result = diagnose(motion, flight.spec.isolator, flight.health, bank)
    tracks = None
    if with_tracks:
        ts = flight.tracks
        tracks = frequency_tracks(motion, flight.spec.isolator, flight.formulation, ts.window_s, ts.hop_s, ts.band_hz)
    final = result.final
    if final.state == "intact":
        finding = "isolator intact" if not result.events else "isolator intact at the end of the log"
    else:
        p = float(result.posterior[-1].max())
        what = "broken" if final.state == "leg_broken" else f"degraded (about {final.fraction:.0%} stiffness)"
        first = next(e for e in result.events if e.state == final.state and e.leg == final.leg)
        finding = f"leg {final.leg} {what} since t = {first.t_s:.2f} s (probability {p:.3f})"
    return FlightAnalysis(file=log.source, log=log, finding=finding, aligned=aligned, motion=motion,
                          result=result, tracks=tracks)


def replay_file(path: str | Path, flight: FlightConfig | None = None, with_tracks: bool = True) -> FlightAnalysis:
    """Read a .tlog as far as it goes and diagnose it.

    Logs without both IMU streams give the counts and a plain "no base/payload IMU stream" finding.
    """
    fl = flight or load_flight()
    return analyse_log(read_tlog(path, fl.selection), fl, with_tracks)


def _replay_job(path: str, flight_path: str | None, report_dir: str | None) -> dict[str, Any]:
    """One fleet job (runs in a worker process or on a dask worker): JSON summary, report written there."""
    flight = _flight_cached(flight_path)
    analysis = replay_file(path, flight, with_tracks=report_dir is not None)
    if report_dir is not None:
        write_flight_report(analysis, Path(report_dir))
    return analysis.to_json()


@lru_cache(maxsize=4)
def _flight_cached(flight_path: str | None) -> FlightConfig:
    return load_flight(flight_path)


def replay_many(paths: Sequence[str | Path], flight_path: str | Path | None = None, workers: int = 1,
                dask_address: str | None = None, report_dir: str | Path | None = None,
                progress: Callable[[int, int], None] | None = None) -> list[dict[str, Any]]:
    """Replay many logs: in this process, on ``workers`` local processes, or on a dask.distributed cluster.

    Returns the JSON summaries in the order of ``paths``.
    """
    fp = None if flight_path is None else str(flight_path)
    rd = None if report_dir is None else str(report_dir)
    _flight_cached(fp)  # configuration errors surface here, before any job starts
    items = [str(p) for p in paths]
    out: list[dict[str, Any]] = []
    if dask_address:
        from dask.distributed import Client

        try:
            client = Client(dask_address, timeout="5s")
        except OSError as exc:
            raise InputError(f"--dask {dask_address}: cannot connect ({exc})") from None
        try:
            futures = client.map(_replay_job, items, [fp] * len(items), [rd] * len(items), pure=False)
            out = client.gather(futures)
        finally:
            client.close()
        return out
    if workers > 1 and len(items) > 1:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=workers) as pool:
            futs = [pool.submit(_replay_job, p, fp, rd) for p in items]
            for i, f in enumerate(futs):
                out.append(f.result())
                if progress:
                    progress(i + 1, len(items))
        return out
    for i, p in enumerate(items):
        out.append(_replay_job(p, fp, rd))
        if progress:
            progress(i + 1, len(items))
    return out


def write_flight_report(analysis: FlightAnalysis, report_dir: Path) -> Path:
    """PNG plots (spectrogram of both IMUs, frequency tracks, hypothesis probabilities) and index.html.

    Returns the flight's report folder ``report_dir/<log stem>``.
    """
    from ident.health import plots

    folder = report_dir / Path(analysis.file).stem
    folder.mkdir(parents=True, exist_ok=True)
    figures: list[tuple[str, str]] = []
    if analysis.aligned is not None:
        plots.spectrogram_figure(analysis.aligned, folder / "spectrogram.png")
        figures.append(("spectrogram.png", "Spectrogram of the base and payload IMUs (specific force)"))
    if analysis.tracks is not None:
        plots.tracks_figure(analysis.tracks, folder / "tracks.png")
        figures.append(("tracks.png", "In-flight identified modal frequencies and leg stiffnesses (Kalman-smoothed)"))
    if analysis.result is not None:
        plots.probability_figure(analysis.result, folder / "probabilities.png")
        figures.append(("probabilities.png", "Probability of each hypothesis"))
    summary = analysis.to_json()
    rows = "".join(f"<tr><td>{e['t_s']}</td><td>{e['state']}</td><td>{e['leg']}</td><td>{e['probability']}</td></tr>"
                   for e in summary["events"])
    imgs = "".join(f"<figure><img src='{f}' width='900'><figcaption>{html.escape(c)}</figcaption></figure>"
                   for f, c in figures)
    page = (f"<!doctype html><html><head><meta charset='utf-8'><title>isobench health: "
            f"{html.escape(Path(analysis.file).name)}</title></head><body>"
            f"<h1>Health replay: {html.escape(Path(analysis.file).name)}</h1>"
            f"<p><b>Finding:</b> {html.escape(analysis.finding)}</p>"
            f"<table border='1'><tr><th>t (s)</th><th>state</th><th>leg</th><th>probability</th></tr>{rows}</table>"
            f"<h2>Counts</h2><pre>{html.escape(json.dumps(summary['counts'], indent=1))}</pre>"
            f"<h2>Streams</h2><pre>{html.escape(json.dumps(summary['streams'], indent=1))}</pre>{imgs}"
            f"</body></html>")
    (folder / "index.html").write_text(page, encoding="utf-8")
    return folder


def write_fleet_index(summaries: Sequence[dict[str, Any]], report_dir: Path) -> Path:
    """``report_dir/index.html`` linking every flight's report."""
    report_dir.mkdir(parents=True, exist_ok=True)
    rows = "".join(
        f"<tr><td><a href='{html.escape(Path(s['file']).stem)}/index.html'>{html.escape(Path(s['file']).name)}</a>"
        f"</td><td>{s['final']['state']}</td><td>{s['final']['leg']}</td><td>{html.escape(s['finding'])}</td></tr>"
        for s in summaries)
    page = ("<!doctype html><html><head><meta charset='utf-8'><title>isobench health fleet</title></head><body>"
            "<h1>Health replays</h1><table border='1'><tr><th>log</th><th>final state</th><th>leg</th>"
            f"<th>finding</th></tr>{rows}</table></body></html>")
    path = report_dir / "index.html"
    path.write_text(page, encoding="utf-8")
    return path


# ---------------------------------------------------------------------------------------------- live


@dataclass
class _Buffer:
    time: list[np.ndarray] = dataclasses.field(default_factory=list)
    accel: list[np.ndarray] = dataclasses.field(default_factory=list)
    gyro: list[np.ndarray] = dataclasses.field(default_factory=list)

    def add(self, t: np.ndarray, a: np.ndarray, g: np.ndarray) -> None:
        self.time.append(t)
        self.accel.append(a)
        self.gyro.append(g)

    def window(self, start: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.concatenate(self.time) if self.time else np.zeros(0)
        a = np.concatenate(self.accel) if self.accel else np.zeros((0, 3))
        g = np.concatenate(self.gyro) if self.gyro else np.zeros((0, 3))
        keep = t >= start
        self.time, self.accel, self.gyro = [t[keep]], [a[keep]], [g[keep]]
        return t[keep], a[keep], g[keep]

    @property
    def last(self) -> float:
        return float(self.time[-1][-1]) if self.time and self.time[-1].size else -np.inf


@dataclass(frozen=True)
class LiveSummary:
    """What a live session saw: events, counts of frames, the final state."""

    events: list[dict[str, object]]
    frames: int
    crc_failures: int
    foreign_system: int
    samples: dict[str, int]
    final: dict[str, object]
    signing: dict[str, int] | None = None


def live_monitor(address: str, flight: FlightConfig | None = None, duration_s: float | None = None,
                 idle_timeout_s: float | None = None, window_s: float = 12.0, update_s: float = 1.0,
                 reply_to: str | None = None, emit: Callable[[dict[str, object]], None] | None = None,
                 ready: Callable[[tuple[str, int]], None] | None = None) -> LiveSummary:
    """Monitor live telemetry on UDP ``address``; print state changes and send a STATUSTEXT for each.

    The diagnosis runs every ``update_s`` of new data on the trailing ``window_s`` of samples; evidence
    accumulates block by block across updates (:class:`ident.health.diagnosis.HealthMonitor`).

    Parameters
    ----------
    duration_s
        Stop after this long (wall clock); None runs until interrupted or idle.
    idle_timeout_s
        Stop when nothing arrived for this long (once something has arrived).
    emit
        Called with each event's JSON (default: print one JSON line to stdout).
    ready
        Called with the bound address once listening.
    """
    fl = flight or load_flight()
    say = emit or (lambda ev: print(json.dumps(ev), flush=True))
    buffers = {r: _Buffer() for r in ROLES}
    offsets: dict[str, float] = {}
    monitor: HealthMonitor | None = None
    events: list[dict[str, object]] = []
    frames = crc = foreign = 0
    samples = dict.fromkeys(ROLES, 0)
    signing: dict[str, int] = {}
    sm = system_matrices(fl.spec.isolator, fl.formulation)
    start = time.monotonic()
    last_data = start
    next_update = -np.inf
    with UdpTelemetry(address, fl.selection, reply_to=reply_to) as link:
        if ready:
            ready(link.address)
        while True:
            now = time.monotonic()
            if duration_s is not None and now - start >= duration_s:
                break
            if idle_timeout_s is not None and frames and now - last_data >= idle_timeout_s:
                break
            batch = link.poll(timeout_s=0.05)
            if batch.counts.frames:
                last_data = time.monotonic()
            frames += batch.counts.frames
            crc += batch.counts.crc_failures
            foreign += batch.counts.foreign_system
            if batch.counts.signing is not None:
                signing = {k: signing.get(k, 0) + v for k, v in batch.counts.signing.items()}
            for role, s in batch.streams.items():
                if role not in offsets:
                    offsets[role] = s.clock_offset_s
                off = offsets["base"] if role == "payload" and "base" in offsets and \
                    fl.selection.streams["payload"].component_id == fl.selection.streams["base"].component_id \
                    else offsets[role]
                buffers[role].add(s.time_s + off, s.accel, s.gyro)
                samples[role] += len(s)
            newest = min(buffers[r].last for r in ROLES)
            if not np.isfinite(newest) or newest < next_update:
                continue
            next_update = newest + update_s
            tb, ab, gb = buffers["base"].window(newest - window_s)
            tp, ap, gp = buffers["payload"].window(newest - window_s)
            try:
                aligned = align_imus(tb, ab, gb, tp, ap, gp)
            except InputError:
                continue
            if aligned.time_s[-1] - aligned.time_s[0] < 2.0 * fl.health.settle_s + fl.health.block_s:
                continue
            motion = motion_channels(aligned, fl.geometry["base"], fl.geometry["payload"],
                                     fl.spec.isolator.layout.height, sm.reference_point, fl.health.band_hz)
            if monitor is None:
                monitor = HealthMonitor(bank_for(fl, aligned.rate_hz), origin_s=float(aligned.time_s[0]))
            for ev in monitor.update(motion):
                item = ev.to_json()
                events.append(item)
                say(item)
                what = "intact" if ev.state == "intact" else (
                    f"leg {ev.leg} {'broken' if ev.state == 'leg_broken' else 'degraded'}")
                try:
                    link.send_statustext(f"isobench: {what} p={ev.probability:.2f}", fl.severity)
                except Exception as exc:  # noqa: BLE001 - a lost STATUSTEXT must not stop monitoring
                    print(f"isobench: warning: STATUSTEXT not sent ({exc})", file=sys.stderr)
    final: dict[str, object] = {"state": "unknown", "leg": None}
    if monitor is not None and monitor.best is not None:
        h = monitor.best
        final = {"state": h.state, "leg": h.leg}
    return LiveSummary(events=events, frames=frames, crc_failures=crc, foreign_system=foreign, samples=samples,
                       final=final, signing=signing if fl.selection.signing is not None else None)


def progress_printer(quiet: bool) -> Callable[[int, int], None] | None:
    """A tqdm-style progress callback to stderr, or None when quiet or not a TTY."""
    if quiet or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    bar = tqdm(total=0, file=sys.stderr, unit="log")

    def update(done: int, total: int) -> None:
        bar.total = total
        bar.n = done
        bar.refresh()
        if done >= total:
            bar.close()

    return update


def cpu_count() -> int:
    """Usable CPUs."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


__all__ = ["FlightAnalysis", "FlightConfig", "LiveSummary", "NO_STREAM", "TrackSettings",
           "analyse_log", "bank_for", "default_flight_path", "live_monitor", "load_flight", "replay_file",
           "replay_many", "write_fleet_index", "write_flight_report", "diagnose_arrays"]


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
                             sm.reference_point, fl.health.band_hz)
    result = diagnose(motion, fl.spec.isolator, fl.health, bank_for(fl, aligned.rate_hz))
    tracks = None
    if with_tracks:
        ts = fl.tracks
        tracks = frequency_tracks(motion, fl.spec.isolator, fl.formulation, ts.window_s, ts.hop_s, ts.band_hz)
    return result, tracks
