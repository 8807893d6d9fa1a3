"""Live health monitoring of UDP MAVLink telemetry: state changes printed, compact results sent down the link.

What is sent and when (STATUSTEXT on each state change, rate-limited; a periodic DEBUG_VECT ``ISOHLTH``):
:mod:`procedures.flight_downlink`.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from drivers.mavlink import UdpTelemetry
from drivers.mavlink.downlink import MavlinkSender, SerialPort, parse_downlink
from ident.errors import InputError
from ident.health.diagnosis import HealthMonitor
from ident.health.motion import align_imus, motion_channels
from ident.model.formulation import system_matrices
from procedures.flight_downlink import DownlinkReporter, DownlinkSettings, ReporterThread, check_settings
from procedures.flight_file import ROLES, FlightConfig, analysis_band, load_flight
from procedures.flight_quality import DataQuality, StreamFigures, assess
from procedures.flight_replay import bank_for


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
    """What a live session saw: events, counts of frames, the final state and the data-quality verdict.

    ``final`` is ``{"state": "unknown", "leg": None}`` when nothing was decided or when ``quality`` says
    the data are insufficient; ``interrupted`` is True when SIGINT (or SIGTERM, see ``health live``) ended it.
    ``downlink`` is what was sent down the link (:meth:`procedures.flight_downlink.DownlinkReporter.summary`:
    frames per message, MAVLink bytes, the bit rate they make over the session, the worst-case bound).
    """

    events: list[dict[str, object]]
    frames: int
    crc_failures: int
    foreign_system: int
    samples: dict[str, int]
    final: dict[str, object]
    signing: dict[str, int] | None = None
    quality: DataQuality | None = None
    interrupted: bool = False
    downlink: dict[str, object] | None = None


def downlink_settings(flight: FlightConfig, period_s: float | None = None,
                      statustext_interval_s: float | None = None) -> DownlinkSettings:
    """The downlink settings of ``flight``'s ``[live]`` table, with the command line's overrides."""
    return DownlinkSettings(period_s=flight.downlink_period_s if period_s is None else period_s,
                            statustext_interval_s=flight.statustext_interval_s if statustext_interval_s is None
                            else statustext_interval_s, severity_broken=flight.severity_broken,
                            severity_degraded=flight.severity, severity_intact=flight.severity_intact)


def live_monitor(address: str, flight: FlightConfig | None = None, duration_s: float | None = None,
                 idle_timeout_s: float | None = None, window_s: float = 12.0, update_s: float = 1.0,
                 reply_to: str | None = None, emit: Callable[[dict[str, object]], None] | None = None,
                 ready: Callable[[tuple[str, int]], None] | None = None,
                 downlink: DownlinkSettings | None = None, downlink_to: str | None = None) -> LiveSummary:
    """Monitor live telemetry on UDP ``address``; print state changes and send compact results down the link.

    The diagnosis runs every ``update_s`` of new data on the trailing ``window_s`` of samples; evidence
    accumulates block by block across updates (:class:`ident.health.diagnosis.HealthMonitor`).

    A KeyboardInterrupt (SIGINT) ends the session like a timeout: the summary of what was seen is returned.

    Parameters
    ----------
    duration_s
        Stop after this long (wall clock); None runs until interrupted or idle.
    idle_timeout_s
        Stop when nothing arrived for this long (once something has arrived).
    reply_to
        ``host:port`` the UDP downlink goes to (default: the last sender of a datagram).
    emit
        Called with each event's JSON (default: print one JSON line to stdout).
    ready
        Called with the bound address once listening.
    downlink
        Period and rate limit of what is sent (default: the flight file's ``[live]`` table); validated, with
        a worst-case bit rate under 1000 bit/s (:func:`procedures.flight_downlink.check_settings`).
    downlink_to
        ``udp:HOST:PORT`` (same as ``reply_to``) or ``serial:DEVICE[:BAUD]`` (a telemetry radio); default:
        back over the UDP socket.
    """
    fl = flight or load_flight()
    settings = downlink or downlink_settings(fl)
    signing_key = fl.selection.signing
    bound = check_settings(settings, signing_key is not None)
    target = parse_downlink(downlink_to) if downlink_to else None
    if target is not None and target.kind == "udp":
        if reply_to:
            raise InputError("--downlink and --reply-to: give one destination")
        reply_to = f"{target.host}:{target.port}"
    serial = SerialPort(target.device, target.baud) if target is not None and target.kind == "serial" else None
    where = target.describe() if target is not None else (f"udp:{reply_to}" if reply_to else "udp: the sender")
    say = emit or (lambda ev: print(json.dumps(ev), flush=True))
    buffers = {r: _Buffer() for r in ROLES}
    offsets: dict[str, float] = {}
    monitor: HealthMonitor | None = None
    events: list[dict[str, object]] = []
    frames = crc = foreign = 0
    samples = dict.fromkeys(ROLES, 0)
    signing: dict[str, int] = {}
    span = {r: [np.inf, -np.inf] for r in ROLES}
    rates: dict[str, list[float]] = {r: [] for r in ROLES}
    interrupted = False
    sm = system_matrices(fl.spec.isolator, fl.formulation)
    start = time.monotonic()
    last_data = start
    next_update = -np.inf
    try:
        link = UdpTelemetry(address, fl.selection, reply_to=reply_to)
    except BaseException:
        if serial is not None:
            serial.close()
        raise
    sender = MavlinkSender(serial if serial is not None else link, system_id=fl.selection.system_id,
                           component_id=191, signing=signing_key)
    reporter = DownlinkReporter(sender, settings, start, warn=lambda text: print(text, file=sys.stderr))
    downlink_thread = ReporterThread(reporter)
    with link:
        if ready:
            ready(link.address)
        try:
            downlink_thread.start()
            while True:
                now = time.monotonic()
                if duration_s is not None and now - start >= duration_s:
                    break
                batch = link.poll(timeout_s=0.05)
                if batch.counts.frames:
                    last_data = time.monotonic()
                elif idle_timeout_s is not None and frames and time.monotonic() - last_data >= idle_timeout_s:
                    break  # idle only when a poll found nothing (an analysis longer than the timeout is not idle)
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
                    if len(s):
                        span[role] = [min(span[role][0], float(s.time_s[0])), max(span[role][1], float(s.time_s[-1]))]
                    if len(s) >= 16 and np.isfinite(s.rate_hz):
                        rates[role].append(s.rate_hz)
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
                                         fl.spec.isolator.layout.height, sm.reference_point,
                                         analysis_band(fl.health.band_hz, aligned.rate_hz))
                if monitor is None:
                    monitor = HealthMonitor(bank_for(fl, aligned.rate_hz), origin_s=float(aligned.time_s[0]))
                for ev in monitor.update(motion):
                    item = ev.to_json()
                    events.append(item)
                    say(item)
                    downlink_thread.state_changed(item)
                if monitor.best is not None:
                    h = monitor.best
                    downlink_thread.update({"state": h.state, "leg": h.leg,
                                            "probability": float(monitor.posterior[-1][monitor.best_index])},
                                           float(aligned.time_s[-1]))
        except KeyboardInterrupt:
            interrupted = True
        finally:
            downlink_thread.stop()
            if serial is not None:
                serial.close()
    sent = reporter.summary(time.monotonic(), where, bound)
    figs = {r: StreamFigures(samples=samples[r], span_s=max(span[r][1] - span[r][0], 0.0),
                             rate_hz=float(np.median(rates[r])) if rates[r] else float("nan"), lost_in_gaps=0)
            for r in ROLES if samples[r]}
    sig = signing if fl.selection.signing is not None else None
    quality = assess(frames, crc, figs, fl.expected_rate_hz, sig, tuple(r for r in ROLES if not samples[r]))
    final: dict[str, object] = {"state": "unknown", "leg": None, "stiffness_fraction": None, "stiffness_interval": None}
    if monitor is not None and monitor.best is not None and quality.sufficient:
        h = monitor.best
        final = {"state": h.state, "leg": h.leg, "stiffness_fraction": None, "stiffness_interval": None}
        last = next((e for e in reversed(events) if (e.get("state"), e.get("leg")) == (h.state, h.leg)), None)
        if last is not None:  # the severity estimated when the state was last announced
            final.update({k: last.get(k) for k in ("stiffness_fraction", "stiffness_interval")})
    return LiveSummary(events=events, frames=frames, crc_failures=crc, foreign_system=foreign, samples=samples,
                       final=final, signing=sig, quality=quality, interrupted=interrupted,
                       downlink=sent)
