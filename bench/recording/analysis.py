"""From bench recordings (MCAP) to identification inputs: sensors, drive phase, FRF matrices.

A recording carries everything its analysis needs (docs/contracts.md): the sensors' geometry
(``sensors`` metadata), the isolator (``isolator`` metadata, TOML text), the excitation
(``excitation`` metadata: axis, kind sweep|stepped|random, band) and the drive controller's status
trace (device ``shaker`` for Tx/Ty/Tz, ``stage`` for Rx/Ry/Rz, field ``frequency_hz``).
"""

from __future__ import annotations

import tomllib
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import can
import numpy as np
from scipy.optimize import linprog
from scipy.stats import theilslopes

from bench.errors import InsufficientData, RecordingError
from bench.recording.clock_sync import (
    CLOCK_WRAP_S,
    DRIVE_SYNC_FRAMES,
    SENSOR_SYNC_PREFIX,
    clock_relation,
    on_frames_unwrapping,
    sync_replies,
    wrap_shift,
)
from bench.recording.quality import DataQuality
from bench.recording.reader import Recording, read_recording
from drivers.can.protocol import Codec
from drivers.can.stream_codec import StreamCodec
from drivers.errors import DriverError
from ident.dof import DOF_NAMES
from ident.errors import InputError
from ident.identification.frf.quality import FRFQuality, assess_frf, random_excited_band, sine_excited_fraction
from ident.identification.frf.sine import sine_run, sweep_fft_run, transmissibility_from_runs
from ident.identification.frf.types import DrivePhase, MeasuredFRF, SineRunEstimate
from ident.identification.frf.welch import DEFAULT_COHERENCE_THRESHOLD, random_frf
from ident.identification.signals import SensorSamples
from ident.kinematics import Sensor
from ident.linalg import FloatArray
from ident.model.isolator_file import IsolatorSpec, load_isolator, parse_isolator

DRIVE_DEVICES = ("shaker", "stage")


@dataclass(frozen=True)
class RunInputs:
    """What one recording gives the estimators.

    Attributes
    ----------
    source : str
    samples : list of SensorSamples
    axis : str
        Driven DOF (or ``"multi"``).
    kind : str
        ``"sweep"``, ``"stepped"`` or ``"random"``.
    drive : DrivePhase or None
        For sine runs.
    spec : IsolatorSpec or None
        The isolator recorded with the run.
    band_hz : (lo, hi) or None
        The excitation band.
    truth : dict
        The ``sim`` metadata (simulated truth) when present.
    quality : DataQuality or None
        The recording's data-quality verdict (lost chunks, truncation, lost samples).
    """

    source: str
    samples: list[SensorSamples]
    axis: str
    kind: str
    drive: DrivePhase | None
    spec: IsolatorSpec | None
    band_hz: tuple[float, float] | None
    truth: dict[str, object]
    quality: DataQuality | None = None


def _recording(path: str | Path) -> Recording:
    try:
        rec = read_recording(path)
        rec.require_sufficient()  # InsufficientData: too damaged to analyse (exit 3)
        return rec
    except RecordingError:
        raise
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: cannot read recording ({exc})") from exc


def _spec_from_text(text: str, source: str) -> IsolatorSpec:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{source}: metadata 'isolator' is not valid TOML ({exc})") from exc
    return parse_isolator(data, f"{source} [isolator]")


@dataclass(frozen=True)
class ClockMaps:
    """Bench time = a + b · device clock, per sensor node and per drive, from a recording's raw frames.

    Attributes
    ----------
    sensors : dict
        Sensor name → (a, b) (s, -) for its node clock (the stamps of its samples).
    drives : dict
        Drive device name (``shaker``, ``stage``) → (a, b) for the clock of its status frames, where its
        host-heartbeat answers tie it to the reference node (otherwise absent).
    synchronised : tuple of str
        Sensors and drives mapped through the host-heartbeat broadcast (:mod:`bench.recording.clock_sync`).
    """

    sensors: dict[str, tuple[float, float]]
    drives: dict[str, tuple[float, float]]
    synchronised: tuple[str, ...] = ()


def node_clock_maps(rec: Recording) -> dict[str, tuple[float, float]]:
    """Per sensor, bench time = a + b · node time (:func:`clock_maps` ``.sensors``)."""
    return clock_maps(rec).sensors


def clock_maps(rec: Recording) -> ClockMaps:
    """Per sensor node (and drive), bench time = a + b · device clock, from the raw frames.

    Each streaming frame carries its node's clock at its first sample and arrives at a bench time
    (the recorded frame timestamp) just after its last sample.  The straight line of bench time against
    the node time of the last sample that lies under every frame (the transport latency only ever delays
    a frame) and closest to them all (:func:`lower_envelope_line`) gives the reference node's (the one
    with most frames) rate error and offset; where that line cannot be found, a least-squares line
    lowered onto the earliest frame.

    Every other node, and each drive, is tied to the reference node by the answers both gave to the same
    host heartbeats (:func:`bench.recording.clock_sync.clock_relation`: one broadcast reaches every
    device at once), which no transport delay touches.  A node without such answers (a recording made
    before devices answered, a device that does not) is tied by :func:`relative_clock_maps`, which a
    wandering transport delay leaves milliseconds wrong.  Sensors whose frames cannot be found are left
    out (their node clock is then used as it is).
    """
    described = rec._json("sensors", [])
    codecs: dict[int, tuple[str, StreamCodec]] = {}
    sync_names: dict[int, str] = {}
    db = Codec()
    for d in described if isinstance(described, list) else []:
        try:
            codec = StreamCodec.for_node(int(d["node"]), bool(d.get("gyro", False)))
            sync_names[db.frame_id(f"{SENSOR_SYNC_PREFIX}{int(d['node'])}")] = str(d["name"])
        except (KeyError, TypeError, ValueError, DriverError):
            continue
        codecs[codec.frame_id] = (str(d["name"]), codec)
    if not codecs:
        return ClockMaps({}, {})
    for frame, device in DRIVE_SYNC_FRAMES.items():
        sync_names[db.frame_id(frame)] = device
    stamps: dict[int, list[float]] = {k: [] for k in codecs}
    payloads: dict[int, list[bytes]] = {k: [] for k in codecs}
    sync_frames: list[can.Message] = []
    for msg in rec.raw_frames():
        fid = int(msg.arbitration_id)
        if fid in stamps:
            stamps[fid].append(float(msg.timestamp))
            payloads[fid].append(bytes(msg.data))
        elif fid in sync_names:
            sync_frames.append(msg)
    out: dict[str, tuple[float, float]] = {}
    frames: dict[str, tuple[FloatArray, FloatArray]] = {}
    for fid, (name, codec) in codecs.items():
        if len(stamps[fid]) < 2:
            continue
        fr = codec.decode(codec.as_array(payloads[fid]))
        ok = fr.crc_ok
        if np.count_nonzero(ok) < 2:
            continue
        first_us = np.unwrap(fr.timestamp_us[ok].astype(float), period=2.0**32)
        t_node = (first_us + (fr.nsamples[ok] - 1) * fr.period_us[ok]) * 1e-6
        t_bench = np.asarray(stamps[fid], float)[ok]
        line = lower_envelope_line(t_node, t_bench)
        if line is None:
            design = np.column_stack([np.ones_like(t_node), t_node])
            (a, b), *_ = np.linalg.lstsq(design, t_bench, rcond=None)
            a += float(np.min(t_bench - design @ np.array([a, b])))
            line = (float(a), float(b))
        out[name] = line
        frames[name] = (t_node, t_bench)
    sensors = relative_clock_maps(out, frames)
    replies = sync_replies(sync_frames, sync_names, db)
    for name, rep in replies.items():  # a node's answers on the same unwrapping of its clock as its frames
        if name in frames:
            replies[name] = on_frames_unwrapping(rep, *frames[name])
    answering = [n for n in frames if n in replies]
    if not answering:
        return ClockMaps(sensors, {})
    ref = max(answering, key=lambda n: frames[n][0].size)
    a_r, b_r = out[ref]
    sensors[ref] = out[ref]
    synced = [ref]
    drives: dict[str, tuple[float, float]] = {}
    for name, rep in replies.items():
        if name == ref:
            continue
        rel = clock_relation(rep, replies[ref])
        if rel is None:
            continue
        c, e = rel
        line = (a_r + b_r * c, b_r * e)
        if name in out:
            sensors[name] = line
        elif name in DRIVE_SYNC_FRAMES.values():
            drives[name] = line
        else:
            continue
        synced.append(name)
    return ClockMaps(sensors, drives, tuple(synced))


#: Window over which the transport's least delay is taken as constant, for :func:`relative_clock_maps` (s).
FLOOR_WINDOW_S = 0.5


def relative_clock_maps(lines: dict[str, tuple[float, float]], frames: dict[str, tuple[FloatArray, FloatArray]],
                        window_s: float = FLOOR_WINDOW_S) -> dict[str, tuple[float, float]]:
    """Clock maps of nodes sharing one transport, each relative to a reference node's.

    A lower envelope (:func:`lower_envelope_line`) assumes the transport's least delay is the same all
    run long.  Through a relay between processes on a busy computer it is not: it wanders by tens of ms
    for seconds at a time, and each node's envelope then rests on different frames and tilts by hundreds
    of ppm — milliseconds between nodes, degrees of phase at the modes.  The wander is the same for every
    node on the same path, so it cancels in a difference: the reference (the node with most frames) keeps
    its envelope line; every other node's map is the reference's plus a straight line fitted
    (Theil–Sen, :func:`scipy.stats.theilslopes`) to the difference, window by window of bench time, of the
    two nodes' least ``arrival − reference map(node clock)``.  Nodes sharing fewer than 4 windows with the
    reference keep their own envelope.

    Parameters
    ----------
    lines : dict
        Node name → (a, b) of its own envelope (s, -).
    frames : dict
        Node name → (node clock of each frame's last sample, arrival bench time) arrays, (F,) each (s).
    window_s : float
        Window length (s).
    """
    if len(frames) < 2:
        return dict(lines)
    ref = max(frames, key=lambda n: frames[n][0].size)
    a_r, b_r = lines[ref]
    t_ref, y_ref = frames[ref]
    origin = float(y_ref.min())

    def floors(name: str) -> dict[int, tuple[float, float]]:
        """Window → (least excess, node clock of that frame)."""
        tau, y = frames[name]
        excess = y - (a_r + b_r * tau)      # for the reference: its delay above its own envelope
        w = np.floor((y - origin) / window_s).astype(np.int64)
        order = np.lexsort((excess, w))
        first = np.ones(order.size, bool)
        first[1:] = w[order][1:] != w[order][:-1]
        sel = order[first]
        return {int(k): (float(e), float(t)) for k, e, t in zip(w[sel], excess[sel], tau[sel], strict=True)}

    base = floors(ref)
    out = dict(lines)
    for name in frames:
        if name == ref:
            continue
        mine = floors(name)
        common = sorted(set(mine) & set(base))
        if len(common) < 4:
            continue
        diff = np.array([mine[k][0] - base[k][0] for k in common])
        clock = np.array([mine[k][1] for k in common])        # the correction is linear in the node's clock
        slope, intercept, _lo, _hi = theilslopes(diff, clock)
        out[name] = (a_r + float(intercept), b_r + float(slope))
    return out


def run_inputs(path: str | Path, align_clocks: bool = True) -> RunInputs:
    """Read one recording into :class:`RunInputs`.

    Sample times are moved from each node's clock to bench time (:func:`node_clock_maps`) unless
    ``align_clocks`` is false: a few tens of ppm between two nodes are milliseconds after a minute,
    a tenth of a radian at the isolator's modes.

    Raises
    ------
    RecordingError / InputError
        Not an isobench recording, sensors not described, no drive trace for a sine run.
    """
    rec = _recording(path)
    src = str(path)
    maps = clock_maps(rec) if align_clocks else ClockMaps({}, {})
    clocks = maps.sensors
    samples: list[SensorSamples] = []
    for name, s in rec.sensors.items():
        if s.platform not in ("base", "payload"):
            raise InputError(f"{src}: sensor {name} is not described in the 'sensors' metadata")
        if s.time_s.size < 16:
            continue
        if not np.all(np.isfinite(s.position_m)) or not np.all(np.isfinite(s.orientation)):
            raise InputError(f"{src}: sensor {name} has no position/orientation in the 'sensors' metadata")
        sensor = Sensor(name, s.platform, s.position_m, s.orientation,  # type: ignore[arg-type]
                        accel=s.accel is not None, gyro=s.gyro is not None)
        order = np.argsort(s.time_s, kind="stable")
        a, b = clocks.get(name, (0.0, 1.0))
        samples.append(SensorSamples(sensor, a + b * s.time_s[order],
                                     None if s.accel is None else s.accel[order],
                                     None if s.gyro is None else s.gyro[order], s.lost))
    exc = rec.excitation
    axis = str(exc.get("axis", ""))
    kind = str(exc.get("kind", ""))
    if axis not in DOF_NAMES and axis != "multi":
        raise InputError(f"{src}: excitation axis {axis!r} is not one of {', '.join(DOF_NAMES)} or multi")
    if kind not in ("sweep", "stepped", "random"):
        raise InputError(f"{src}: excitation kind {kind!r} is not sweep, stepped or random")
    band = None
    if exc.get("from_hz") is not None and exc.get("to_hz") is not None:
        band = (float(exc["from_hz"]), float(exc["to_hz"]))
    drive = None
    if kind in ("sweep", "stepped"):
        drive = _drive_phase(rec, axis, samples, src, maps.drives)
    spec = _spec_from_text(rec.metadata["isolator"], src) if rec.metadata.get("isolator") else None
    truth = rec._json("sim", {})
    return RunInputs(src, samples, axis, kind, drive, spec, band, truth if isinstance(truth, dict) else {},
                     rec.quality)


def lower_envelope_line(clock_s: FloatArray, arrival_s: FloatArray) -> tuple[float, float] | None:
    """``(a, b)`` of arrival = a + b · clock for frames a transport only ever delays (s).

    The line under every frame that is closest to all of them, a linear programme (maximise
    Σ(a + b·clock) subject to a + b·clock_i ≤ arrival_i): it rests on the least-delayed frames, so a
    stall or a burst of late frames neither raises nor tilts it (a least-squares fit would).  None when
    there are fewer than two frames, the programme fails, or the rate b is more than 1 % from 1.
    """
    c = np.asarray(clock_s, float)
    y = np.asarray(arrival_s, float)
    if c.size < 2 or c.shape != y.shape:
        return None
    c0 = float(c[0])
    x = c - c0  # conditioning
    fit = linprog(c=[-float(x.size), -float(x.sum())], A_ub=np.column_stack([np.ones_like(x), x]), b_ub=y,
                  bounds=[(None, None), (None, None)], method="highs")
    if not fit.success:
        return None
    a, b = (float(v) for v in fit.x)
    if not 0.99 < b < 1.01:
        return None
    return a - b * c0, b


def device_clock_times(time_s: FloatArray, device_time_s: FloatArray,
                       line: tuple[float, float] | None = None) -> FloatArray:
    """Bench times of a drive's status frames, from the clock the drive stamped them with.

    The recorded time of a frame is when it reached the host: a bus delays it little, a bridge between
    processes or a busy host by a varying amount (tens to a hundred ms), and a drive phase integrated over
    such times is wrong by as much (72° at 20 Hz for 10 ms).  Each status carries the drive's own clock at
    sending (``device_time_s``); the straight line of bench time against it that lies under every frame
    (transport only ever delays) and closest to them all — it rests on the least-delayed frames, so a
    stall does not tilt the rate — maps it to bench time.  ``time_s`` is returned unchanged when the
    device clock cannot be used (fewer than two finite stamps, not increasing, or a rate more than 1 % off).

    Parameters
    ----------
    time_s, device_time_s : (n,) arrays
        Recorded (bench) time and device clock of each status frame (s).
    line : (a, b), optional
        Bench time = a + b · device clock, known from elsewhere (the drive's host-heartbeat answers,
        :func:`clock_maps`); used instead of the envelope of these frames.
    """
    t = np.asarray(time_s, float)
    dev = np.asarray(device_time_s, float)
    ok = np.isfinite(t) & np.isfinite(dev)
    if np.count_nonzero(ok) < 2:
        return t
    d = np.unwrap(dev[ok], period=CLOCK_WRAP_S)
    if not np.all(np.diff(d) > 0):
        return t
    if line is None:
        line = lower_envelope_line(d, t[ok])
        if line is None:
            return t
    else:  # the stamps on the unwrapping of the clock the given line was fitted to
        d = d + wrap_shift(d, (t[ok] - line[0]) / line[1])
    a, b = line
    out = t.copy()
    out[ok] = a + b * d
    return out


def _drive_phase(rec: Recording, axis: str, samples: Sequence[SensorSamples], src: str,
                 drive_clocks: dict[str, tuple[float, float]] | None = None) -> DrivePhase:
    preferred = ["shaker", "stage"] if axis.startswith("T") else ["stage", "shaker"]
    for dev in preferred + [d for d in rec.devices if d not in DRIVE_DEVICES]:
        if dev not in rec.devices:
            continue
        st = rec.status(dev)
        if "frequency_hz" not in st or st["frequency_hz"].dtype == object:
            continue
        if "axis" in st and st["axis"].dtype == object:
            sel = np.array([a in (axis, None, "") for a in st["axis"]])
        else:
            sel = np.ones(st["time_s"].size, dtype=bool)
        times = st["time_s"]
        if "device_time_s" in st and st["device_time_s"].dtype != object:
            line = (drive_clocks or {}).get(dev)
            times = device_clock_times(times, st["device_time_s"], line)
        t, f = times[sel], st["frequency_hz"][sel]
        good = np.isfinite(t) & np.isfinite(f)
        if np.count_nonzero(good) >= 2:
            return DrivePhase(t[good], f[good])
    # Fall back on the base reference channel along the drive axis.
    j = DOF_NAMES.index(axis)
    base = [s for s in samples if s.sensor.platform == "base"]
    for s in base:
        if j >= 3 and s.gyro is not None:
            return DrivePhase.from_reference(s.time_s, (s.gyro @ s.sensor.orientation.T)[:, j - 3])
        if j < 3 and s.accel is not None:
            return DrivePhase.from_reference(s.time_s, (s.accel @ s.sensor.orientation.T)[:, j])
    raise InputError(f"{src}: no drive frequency trace (status shaker/stage frequency_hz) and no reference channel")


def recording_spec(paths: Sequence[str | Path], isolator: str | Path | None = None) -> IsolatorSpec:
    """The isolator to analyse with: the ``--isolator`` file, else the first recording's, else the paper's."""
    if isolator is not None:
        return load_isolator(isolator)
    for p in paths:
        if str(p).endswith(".mcap"):
            rec = _recording(p)
            if rec.metadata.get("isolator"):
                return _spec_from_text(rec.metadata["isolator"], str(p))
    return load_isolator()


@dataclass(frozen=True)
class RecordingsFRF:
    """What :func:`analyse_recordings` gives: the FRF, the runs and the data-quality verdicts.

    Attributes
    ----------
    frf : MeasuredFRF
    runs : list of RunInputs
    frf_quality : tuple of FRFQuality
        One per run (its own column(s): kept lines, excited band).
    """

    frf: MeasuredFRF
    runs: list[RunInputs]
    frf_quality: tuple[FRFQuality, ...]

    @property
    def verdict(self) -> str:
        """Worst of the recordings' and the FRFs' verdicts (``good`` < ``degraded`` < ``insufficient``)."""
        order = ("good", "degraded", "insufficient")
        vs = [q.verdict for q in self.frf_quality] + [r.quality.verdict for r in self.runs if r.quality is not None]
        return max(vs, key=order.index) if vs else "good"

    def quality_json(self) -> dict[str, object]:
        """The joint data-quality verdict: overall, then per recording (recording and FRF)."""
        return {"verdict": self.verdict, "runs": [
            {"source": r.source, "recording": None if r.quality is None else r.quality.verdict,
             "recording_reasons": [] if r.quality is None else list(r.quality.reasons), "frf": q.to_json()}
            for r, q in zip(self.runs, self.frf_quality, strict=True)]}


def frf_from_recordings(paths: Sequence[str | Path], *, band_hz: tuple[float, float] | None = None,
                        bandwidth_hz: float = 1.0, estimator: str = "H1", sweep_method: str = "tracking",
                        height: float | None = None, coherence_threshold: float = DEFAULT_COHERENCE_THRESHOLD
                        ) -> tuple[MeasuredFRF, list[RunInputs]]:
    """FRF matrix from one or more recordings (:func:`analyse_recordings` without the verdicts)."""
    res = analyse_recordings(paths, band_hz=band_hz, bandwidth_hz=bandwidth_hz, estimator=estimator,
                             sweep_method=sweep_method, height=height, coherence_threshold=coherence_threshold)
    return res.frf, res.runs


def analyse_recordings(paths: Sequence[str | Path], *, band_hz: tuple[float, float] | None = None,
                       bandwidth_hz: float = 1.0, estimator: str = "H1", sweep_method: str = "tracking",
                       height: float | None = None, coherence_threshold: float = DEFAULT_COHERENCE_THRESHOLD
                       ) -> RecordingsFRF:
    """FRF matrix from one or more recordings, with the data-quality verdict of each.

    Sine runs (one per driven DOF) are tracked/locked-in (``sweep_method="tracking"``, tracking filter
    ``bandwidth_hz``) or, for sweeps, transformed whole (``"fft"``, :func:`ident.identification.frf.sine.sweep_fft_run`:
    exact, no sweep-rate lag) and combined by
    :func:`ident.identification.frf.sine.transmissibility_from_runs` (full 6×6 when all six axes are present).  A random
    run with axis ``multi`` gives H1-MIMO over all six base DOFs; single-axis random runs give one
    column each (``estimator`` H1, H2 or Hv), combined side by side; their elements with a coherence
    below ``coherence_threshold`` are masked.

    Raises
    ------
    InsufficientData
        A recording's verdict, or its FRF's (:func:`ident.identification.frf.quality.assess_frf`: too few
        kept lines, too little of the commanded band excited), is insufficient: "unknown: insufficient
        data (why)", exit code 3.
    """
    if not paths:
        raise InputError("no recording given")
    runs = [run_inputs(p) for p in paths]
    h = height
    if h is None:
        spec = next((r.spec for r in runs if r.spec is not None), None) or load_isolator()
        h = float(spec.isolator.layout.height)
    sine: list[SineRunEstimate] = []
    random_cols: list[MeasuredFRF] = []
    quality: list[FRFQuality] = []
    for r in runs:
        if r.kind in ("sweep", "stepped"):
            assert r.drive is not None
            excited = excited_band(r)
            lo_hi = band_hz or inner_band(excited)
            if r.kind == "sweep" and sweep_method == "fft":
                lo_hi = band_hz or excited  # the whole transient is transformed: ramps do no harm
                if lo_hi is None:
                    raise InputError(f"{r.source}: no sweep band in the excitation metadata; give --band")
                sine.append(sweep_fft_run(r.samples, r.axis, h, band_hz=lo_hi))
            else:
                sine.append(sine_run(r.samples, r.drive, r.axis, h, stepped=r.kind == "stepped",
                                     bandwidth_hz=bandwidth_hz, band_hz=lo_hi))
            quality.append(assess_frf(sine[-1].column(), excited_band_hz=excited, commanded_band_hz=r.band_hz,
                                      excited_fraction=sine_excited_fraction(excited, r.band_hz), source=r.source))
        else:
            inputs = DOF_NAMES if r.axis == "multi" else (r.axis,)
            rf = random_frf(r.samples, h, band_hz=band_hz or r.band_hz, inputs=inputs)
            random_cols.append(rf.estimate("H1-MIMO" if r.axis == "multi" else estimator, coherence_threshold))
            excited_rand, frac = random_excited_band(rf.frequencies_hz, rf.input_psd)
            quality.append(assess_frf(random_cols[-1], excited_band_hz=excited_rand, commanded_band_hz=r.band_hz,
                                      excited_fraction=frac, source=r.source))
    for q in quality:
        if not q.sufficient:
            raise InsufficientData(f"unknown: insufficient data ({q.why()})")
    if sine and random_cols:
        raise InputError("recordings mix sine and random runs; analyse them separately")
    if sine:
        return RecordingsFRF(transmissibility_from_runs(sine), runs, tuple(quality))
    if len(random_cols) == 1:
        return RecordingsFRF(random_cols[0], runs, tuple(quality))
    f0 = random_cols[0].frequencies_hz
    if any(c.frequencies_hz.shape != f0.shape or not np.allclose(c.frequencies_hz, f0) for c in random_cols):
        raise InputError("random runs are on different frequency lines (sample rate or segment length)")
    inputs_all = [i for c in random_cols for i in c.inputs]
    if len(set(inputs_all)) != len(inputs_all):
        raise InputError("two random runs drive the same DOF")
    order = sorted(range(len(inputs_all)), key=lambda k: DOF_NAMES.index(inputs_all[k]))
    mat = np.concatenate([c.matrix for c in random_cols], axis=2)[:, :, order]
    coh = np.concatenate([c.coherence for c in random_cols if c.coherence is not None], axis=2)[:, :, order]
    valid = np.concatenate([c.mask for c in random_cols], axis=2)[:, :, order]
    frf = MeasuredFRF(f0, mat, DOF_NAMES, tuple(inputs_all[k] for k in order), coh, method=random_cols[0].method,
                      valid=valid, coherence_threshold=random_cols[0].coherence_threshold)
    return RecordingsFRF(frf, runs, tuple(quality))


class CutShortWarning(UserWarning):
    """A sine run whose drive did not cover its commanded band (a killed or interrupted run)."""


def excited_band(run: RunInputs) -> tuple[float, float] | None:
    """The band the drive actually covered: the commanded band cut to the recorded drive frequencies.

    The drive trace is the controller's recorded status (or the reference channel).  When the drive
    stopped short of the commanded end (by more than 2 %), a :class:`CutShortWarning` names the swept
    band; the FRF is then computed over what was swept only.
    """
    if run.drive is None or run.band_hz is None:
        return run.band_hz
    lo, hi = run.band_hz
    f = run.drive.frequency_hz[np.isfinite(run.drive.frequency_hz) & (run.drive.frequency_hz > 0)]
    if f.size < 2:
        return run.band_hz
    f_lo, f_hi = max(lo, float(f.min())), min(hi, float(f.max()))
    if f_hi <= f_lo:
        raise InputError(f"{run.source}: the drive never reached the commanded band {lo:g}–{hi:g} Hz")
    if f_hi < hi * 0.98 or f_lo > lo * 1.02:
        warnings.warn(f"{run.source}: recording cut short: the drive swept {f_lo:.4g}–{f_hi:.4g} Hz of the "
                      f"commanded {lo:g}–{hi:g} Hz; FRF over the swept band only", CutShortWarning, stacklevel=2)
    return f_lo, f_hi


def inner_band(band: tuple[float, float] | None) -> tuple[float, float] | None:
    """The sweep band without its ends (ramps): 5 % inside in log frequency."""
    if band is None:
        return None
    lo, hi = band
    if lo <= 0:
        lo = hi / 1000
    ratio = (hi / lo) ** 0.05
    return (lo * ratio, hi / ratio)
