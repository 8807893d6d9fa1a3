"""What ``health live`` sends down the link, and when: a STATUSTEXT on each state change, a periodic DEBUG_VECT.

Messages (MAVLink 2, common dialect, signed when the flight file has a ``[signing]`` key; source: the
flight's system id, component 191 = MAV_COMP_ID_ONBOARD_COMPUTER):

* **STATUSTEXT** on each change of the most probable hypothesis, at most 50 characters, e.g.
  ``isobench: leg 3 broken p=1.00`` or ``isobench: leg 5 degraded k=0.62 p=0.97`` (``k``: the leg's
  estimated stiffness fraction, when the event carries one).  Severity: a broken leg
  ``[live] statustext_severity_broken`` (default 2, CRITICAL), a degraded or degrading leg
  ``statustext_severity`` (default 4, WARNING), back to intact ``statustext_severity_intact`` (default 6,
  INFO).  **Rate limit**: at most one STATUSTEXT per ``statustext_interval_s`` (default 2 s).  A change
  within the interval is held; when the interval has passed the latest held state is sent, unless it is
  the state last sent (the hypothesis flapped and came back), so the ground always ends on the current
  state and state flapping cannot flood the link.
* **DEBUG_VECT** named ``ISOHLTH`` every ``period_s`` (default 1 s, 0.5–60 s) of wall-clock time, from
  the start of the session (before any evidence it says "unknown"):

  ========== ============================================================================================
  field      meaning
  ========== ============================================================================================
  time_usec  data time of the newest sample analysed, µs since the session's first message (0 before data)
  x          hypothesis code 100 × state + leg: state 0 intact, 1 leg broken, 2 leg degraded,
             3 leg degrading, 9 another state; leg from 1 (0 when intact); −1 unknown (no evidence yet)
  y          posterior probability of that hypothesis (NaN when unknown)
  z          the leg's estimated stiffness fraction (from the latest event naming it; NaN when none)
  ========== ============================================================================================

Bandwidth: every byte sent is counted (MAVLink frames: header, payload, CRC, signature; no UDP/IP or radio
framing).  The worst case of a setting is bounded by ``8 × (largest STATUSTEXT frame / interval + largest
DEBUG_VECT frame / period)``; :func:`check_settings` refuses settings whose bound reaches
:data:`MAX_DOWNLINK_BPS`.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from drivers.mavlink.errors import TelemetryError
from drivers.mavlink.writer import new_mavlink
from ident.errors import InputError

MAX_DOWNLINK_BPS = 1000.0
PERIODIC_NAME = b"ISOHLTH"
STATUSTEXT_CHARS = 50
SIGNATURE_BYTES = 13
PERIOD_RANGE_S = (0.5, 60.0)
INTERVAL_RANGE_S = (1.0, 600.0)
STATE_CODES = {"intact": 0, "leg_broken": 1, "leg_degraded": 2, "leg_degrading": 3}
OTHER_STATE_CODE = 9
UNKNOWN_CODE = -1.0


@dataclass(frozen=True)
class DownlinkSettings:
    """When and how loud ``health live`` reports.

    Attributes
    ----------
    period_s : float
        Wall-clock period of the DEBUG_VECT ``ISOHLTH`` message (s).
    statustext_interval_s : float
        Shortest time between two STATUSTEXTs (s).
    severity_broken, severity_degraded, severity_intact : int
        MAV_SEVERITY of the STATUSTEXT naming a broken leg, a degraded (or degrading) leg, an intact isolator.
    """

    period_s: float = 1.0
    statustext_interval_s: float = 2.0
    severity_broken: int = 2
    severity_degraded: int = 4
    severity_intact: int = 6


def largest_frames(signed: bool) -> tuple[int, int]:
    """Bytes of the largest STATUSTEXT (50 characters) and DEBUG_VECT frame this module sends."""
    mav = new_mavlink(255, 255)
    status = len(mav.statustext_encode(0, b"~" * STATUSTEXT_CHARS, 65535, 255).pack(mav))
    vect = len(mav.debug_vect_encode(PERIODIC_NAME, 2**64 - 1, -1.5, 0.5, 0.25).pack(mav))
    extra = SIGNATURE_BYTES if signed else 0
    return status + extra, vect + extra


def worst_case_bps(settings: DownlinkSettings, signed: bool) -> float:
    """Upper bound of the long-run downlink bit rate (bit/s) of ``settings``, flapping states included."""
    status, vect = largest_frames(signed)
    return 8.0 * (status / settings.statustext_interval_s + vect / settings.period_s)


def check_settings(settings: DownlinkSettings, signed: bool) -> float:
    """Validate ``settings``; returns their worst-case bit rate. Raises :class:`InputError` naming the option."""
    lo, hi = PERIOD_RANGE_S
    if not lo <= settings.period_s <= hi:
        raise InputError(f"--downlink-period {settings.period_s:g}: expected {lo:g} to {hi:g} s")
    lo, hi = INTERVAL_RANGE_S
    if not lo <= settings.statustext_interval_s <= hi:
        raise InputError(f"--statustext-interval {settings.statustext_interval_s:g}: expected {lo:g} to {hi:g} s")
    for name, v in (("statustext_severity_broken", settings.severity_broken),
                    ("statustext_severity", settings.severity_degraded),
                    ("statustext_severity_intact", settings.severity_intact)):
        if not 0 <= v <= 7:
            raise InputError(f"live.{name}: MAV_SEVERITY is 0 to 7, got {v}")
    bound = worst_case_bps(settings, signed)
    if bound >= MAX_DOWNLINK_BPS:
        raise InputError(f"--downlink-period {settings.period_s:g} / --statustext-interval "
                         f"{settings.statustext_interval_s:g}: worst-case downlink {bound:.0f} bit/s, "
                         f"must stay under {MAX_DOWNLINK_BPS:.0f}")
    return bound


def state_code(state: str | None, leg: int | None) -> float:
    """The DEBUG_VECT ``x`` of a hypothesis: 100 × state code + leg, −1 when unknown."""
    if state is None or state == "unknown":
        return UNKNOWN_CODE
    return float(100 * STATE_CODES.get(state, OTHER_STATE_CODE) + (leg or 0))


def status_text(event: dict[str, Any]) -> str:
    """The STATUSTEXT of an event's JSON (at most 50 characters)."""
    state = str(event["state"])
    p = float(event["probability"])
    if state == "intact":
        text = f"isobench: isolator intact p={p:.2f}"
    else:
        frac = event.get("stiffness_fraction")
        k = f" k={float(frac):.2f}" if isinstance(frac, int | float) and math.isfinite(frac) else ""
        text = f"isobench: leg {event['leg']} {state.removeprefix('leg_')}{k} p={p:.2f}"
    return text[:STATUSTEXT_CHARS]


class DownlinkReporter:
    """Sends the STATUSTEXTs (rate-limited) and the periodic DEBUG_VECT of a live session.

    Parameters
    ----------
    sender
        A :class:`drivers.mavlink.downlink.MavlinkSender` (its counts are the bandwidth figures).
    settings
        Period, rate limit, severities.
    start_s
        Session start (monotonic clock, s).
    warn
        Called with a one-line warning when a STATUSTEXT could not be sent.
    """

    def __init__(self, sender: Any, settings: DownlinkSettings, start_s: float,
                 warn: Callable[[str], None] | None = None) -> None:
        self.sender = sender
        self.settings = settings
        self.start_s = start_s
        self.warn = warn or (lambda text: None)
        self.next_periodic = start_s
        self.last_status_s: float | None = None
        self.sent_state: tuple[str, int | None] = ("intact", None)  # what the ground last heard (nothing: intact)
        self.pending: dict[str, Any] | None = None
        self.changes = 0
        self.held = 0
        self.fraction: dict[int, float] = {}

    def state_changed(self, event: dict[str, Any], now_s: float) -> None:
        """A state change (an event's JSON): sent now, or held until the rate limit allows."""
        self.changes += 1
        leg = event.get("leg")
        frac = event.get("stiffness_fraction")
        if isinstance(leg, int) and isinstance(frac, int | float) and math.isfinite(frac):
            self.fraction[leg] = float(frac)
        if self.pending is not None:
            self.held += 1
        self.pending = event
        self._flush_status(now_s)

    def _flush_status(self, now_s: float) -> None:
        ev = self.pending
        if ev is None:
            return
        if self.last_status_s is not None and now_s - self.last_status_s < self.settings.statustext_interval_s:
            return
        key = (str(ev["state"]), ev.get("leg"))
        if key == self.sent_state:  # flapped back to what the ground already has
            self.pending = None
            self.held += 1
            return
        s = self.settings
        severity = s.severity_intact if key[0] == "intact" else (
            s.severity_broken if key[0] == "leg_broken" else s.severity_degraded)
        msg = self.sender.mav.statustext_encode(severity, status_text(ev).encode("utf-8"))
        try:
            self.sender.send(msg)
        except TelemetryError as exc:
            self.warn(f"isobench: warning: STATUSTEXT not sent ({exc})")
            return  # stays pending: sent once the link takes it
        self.pending = None
        self.sent_state = key
        self.last_status_s = now_s

    def tick(self, now_s: float, current: dict[str, Any] | None, data_time_s: float | None) -> None:
        """Send what is due at ``now_s``: a held STATUSTEXT, the periodic message.

        Parameters
        ----------
        now_s
            Monotonic clock (s).
        current
            ``{"state", "leg", "probability"}`` of the most probable hypothesis, None before any evidence.
        data_time_s
            Data time of the newest sample analysed (s since the session's first message), None before data.
        """
        self._flush_status(now_s)
        if now_s < self.next_periodic:
            return
        period = self.settings.period_s
        self.next_periodic += period
        if self.next_periodic <= now_s:  # fell behind (a long analysis): no burst, next one a period on
            self.next_periodic = now_s + period
        if current is None:
            x, y, z = UNKNOWN_CODE, math.nan, math.nan
        else:
            leg = current.get("leg")
            x = state_code(str(current["state"]), leg)
            y = float(current["probability"])
            z = self.fraction.get(leg, math.nan) if isinstance(leg, int) else math.nan
        usec = int(max(data_time_s or 0.0, 0.0) * 1e6)
        msg = self.sender.mav.debug_vect_encode(PERIODIC_NAME, usec, x, y, z)
        try:
            self.sender.send(msg)
        except TelemetryError:
            pass  # no destination yet (nothing received, no --downlink): counted in the sender's failures

    def summary(self, now_s: float, target: str, bound_bps: float) -> dict[str, Any]:
        """The ``downlink`` object of the live summary (bit rate from the bytes actually sent)."""
        c = self.sender.counts
        duration = max(now_s - self.start_s, 1e-9)
        return {"target": target, "signed": bool(self.sender.signed), "period_s": self.settings.period_s,
                "statustext_interval_s": self.settings.statustext_interval_s, "frames": dict(c.frames),
                "bytes": c.total_bytes, "duration_s": round(duration, 3),
                "bit_rate_bps": round(8.0 * c.total_bytes / duration, 1), "bound_bps": round(bound_bps, 1),
                "state_changes": self.changes, "statustext_held": self.held, "failures": c.failures}


class ReporterThread(threading.Thread):
    """Runs a :class:`DownlinkReporter` on its own thread, so the periodic message keeps its period while the
    monitor's thread analyses (a hypothesis bank built, a window filtered).

    The monitor calls :meth:`update` after each analysis and :meth:`state_changed` for each event; the thread
    ticks the reporter every ``tick_s`` on the monotonic clock.  :meth:`stop` ends the thread after a last tick.
    """

    def __init__(self, reporter: DownlinkReporter, tick_s: float = 0.01) -> None:
        super().__init__(name="isobench-downlink", daemon=True)
        self.reporter = reporter
        self.tick_s = tick_s
        self._lock = threading.Lock()
        self._halt = threading.Event()
        self._current: dict[str, Any] | None = None
        self._data_time: float | None = None

    def update(self, current: dict[str, Any] | None, data_time_s: float | None) -> None:
        """The most probable hypothesis now and the data time of the newest sample analysed (s)."""
        with self._lock:
            self._current, self._data_time = current, data_time_s

    def state_changed(self, event: dict[str, Any]) -> None:
        """A state change (an event's JSON), passed to the reporter at once."""
        with self._lock:
            self.reporter.state_changed(event, time.monotonic())

    def run(self) -> None:
        while not self._halt.wait(self.tick_s):
            with self._lock:
                self.reporter.tick(time.monotonic(), self._current, self._data_time)

    def stop(self) -> None:
        """End the thread (idempotent; also when it never started)."""
        self._halt.set()
        if self.is_alive():
            self.join()
