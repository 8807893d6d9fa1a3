"""Common machinery of the bench's command-driven devices: sequence numbers, ACK / NACK, status,
heartbeats and alarms.

A command frame carries a sequence number ``Seq``; the device answers with an ACK frame echoing it
(``Result`` ACK or NACK with a ``Reason``).  A lost command or answer is retried with the *same*
sequence number, which the device recognises and answers again without executing twice.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import can

from drivers.can.errors import (
    CommandRejected,
    CommandTimeout,
    DeviceAlarm,
    DeviceClosed,
    HeartbeatLost,
    ProtocolError,
)
from drivers.can.network import CanNetwork

#: (device, bench time (s), fields) → None
StatusListener = Callable[[str, float, dict[str, Any]], None]
#: (device, bench time (s), command name, fields) → None
CommandListener = Callable[[str, float, str, dict[str, Any]], None]


@dataclass(frozen=True)
class Ack:
    """A positive answer to a command.

    Attributes
    ----------
    device, command : str
    seq : int
    time_s : float
        Bench time at which the answer was received (s).
    detail : float
        The answer's ``Detail`` value (``PING``: the device's protocol version).
    """

    device: str
    command: str
    seq: int
    time_s: float
    detail: float = 0.0


@dataclass(frozen=True)
class Alarm:
    """An alarm frame.

    Attributes
    ----------
    device : str
    time_s : float
        Bench time of receipt (s).
    code : str
        DBC alarm code name (``OVER_TRAVEL``, ``OVER_ACCELERATION``, ``SENSOR_SATURATION`` …).
    severity : str
        ``INFO``, ``WARNING`` or ``ABORT``.
    axis : str
    active : bool
        Raised (True) or cleared.
    value, limit : float
        Measured value and the limit it crossed (unit of the code).
    """

    device: str
    time_s: float
    code: str
    severity: str
    axis: str
    active: bool
    value: float
    limit: float

    def error(self) -> DeviceAlarm:
        """The exception describing this alarm."""
        return DeviceAlarm(self.device, self.code, self.value, self.limit)


@dataclass
class _Answer:
    result: str
    reason: str
    detail: float
    time_s: float


class DeviceClient:
    """Client of one device on a :class:`CanNetwork`.

    Parameters
    ----------
    network : CanNetwork
    device : str
        Name used in messages and recordings (``"shaker"``, ``"stage"``, sensor name).
    command_frame, ack_frame, status_frame, heartbeat_frame, alarm_frame : str or None
        DBC message names of the device's frames.
    fixed : dict
        Signals every command frame carries (e.g. the sensor node ``Target``).
    ack_timeout_s : float
        Bench time to wait for each answer (s).
    retries : int
        Further attempts (same sequence number) after a timeout.
    heartbeat_period_s : float
        The device's nominal heartbeat period (s).
    """

    def __init__(self, network: CanNetwork, device: str, *, command_frame: str, ack_frame: str,
                 status_frame: str | None, heartbeat_frame: str | None, alarm_frame: str | None,
                 fixed: dict[str, Any] | None = None, ack_timeout_s: float = 0.1, retries: int = 2,
                 heartbeat_period_s: float = 0.05) -> None:
        self.network = network
        self.device = device
        self.codec = network.codec
        self.command_frame = command_frame
        self._fixed = dict(fixed or {})
        self.ack_timeout_s = float(ack_timeout_s)
        self.retries = int(retries)
        self.heartbeat_period_s = float(heartbeat_period_s)
        self._seq = 0
        self._answers: dict[int, _Answer] = {}
        self.status: dict[str, Any] = {}
        self.status_time_s: float | None = None
        self.heartbeat_state: str | None = None
        self.last_heartbeat_s: float | None = None
        self.alarms: list[Alarm] = []
        #: Frames of this device that could not be decoded (wrong length, undecodable payload).
        self.decode_errors = 0
        self.closed = False
        self._status_listeners: list[StatusListener] = []
        self._command_listeners: list[CommandListener] = []
        self._alarm_listeners: list[Callable[[Alarm], None]] = []
        c = self.codec
        self._ack_id = c.frame_id(ack_frame)
        self._ids: dict[int, Callable[[can.Message, float], None]] = {self._ack_id: self._on_ack}
        if status_frame:
            self._ids[c.frame_id(status_frame)] = self._on_status
        if heartbeat_frame:
            self._ids[c.frame_id(heartbeat_frame)] = self._on_heartbeat
        if alarm_frame:
            self._ids[c.frame_id(alarm_frame)] = self._on_alarm
        self._token = network.subscribe(self._ids, self._on_frames)

    # ------------------------------------------------------------------ listeners
    def add_status_listener(self, fn: StatusListener) -> None:
        """Call ``fn(device, time_s, fields)`` for every status frame."""
        self._status_listeners.append(fn)

    def add_command_listener(self, fn: CommandListener) -> None:
        """Call ``fn(device, time_s, command, fields)`` for every command sent."""
        self._command_listeners.append(fn)

    def add_alarm_listener(self, fn: Callable[[Alarm], None]) -> None:
        """Call ``fn(alarm)`` for every alarm frame."""
        self._alarm_listeners.append(fn)

    # ------------------------------------------------------------------ receive path
    def _on_frames(self, frames: list[can.Message], now: float) -> None:
        # a malformed frame (Codec.decode raises ProtocolError) is counted and skipped; anything else a
        # handler or a listener raises is a bug and propagates out of CanNetwork.poll
        for m in frames:
            try:
                self._ids[m.arbitration_id](m, now)
            except ProtocolError:
                self.decode_errors += 1

    def _on_ack(self, m: can.Message, now: float) -> None:
        s = self.codec.decode(m).signals
        self._answers[int(s["Seq"])] = _Answer(str(s["Result"]), str(s["Reason"]), float(s["Detail"]), now)

    def _on_status(self, m: can.Message, now: float) -> None:
        fields = self.status_fields(self.codec.decode(m).signals)
        t = self.network.frame_time(m)
        self.status = fields
        self.status_time_s = t
        for fn in self._status_listeners:
            fn(self.device, t, fields)

    def _on_heartbeat(self, m: can.Message, now: float) -> None:
        s = self.codec.decode(m).signals
        self.heartbeat_state = str(s["State"])
        self.note_alive(self.network.frame_time(m))

    def note_alive(self, time_s: float) -> None:
        """A sign of life at bench time ``time_s`` (a heartbeat, or a streaming frame of a sensor node)."""
        if self.last_heartbeat_s is None or time_s > self.last_heartbeat_s:
            self.last_heartbeat_s = time_s

    def _on_alarm(self, m: can.Message, now: float) -> None:
        s = self.codec.decode(m).signals
        alarm = Alarm(self.device, self.network.frame_time(m), str(s["Code"]), str(s["Severity"]), str(s["Axis"]),
                      bool(s["Active"]), float(s["Value"]), float(s["Limit"]))
        self.alarms.append(alarm)
        for fn in self._alarm_listeners:
            fn(alarm)

    def status_fields(self, signals: dict[str, Any]) -> dict[str, Any]:
        """Status frame signals → recorded fields (subclasses rename to the recording's names)."""
        return dict(signals)

    # ------------------------------------------------------------------ commands
    def _next_seq(self) -> int:
        self._seq = (self._seq + 1) % 256
        self._answers.pop(self._seq, None)
        return self._seq

    def _frame(self, seq: int, command: str, fields: dict[str, Any]) -> can.Message:
        return self.codec.encode(self.command_frame, {**self._fixed, **fields, "Seq": seq, "Command": command})

    def _notify_command(self, command: str, fields: dict[str, Any]) -> None:
        now = self.network.clock.now()
        for fn in self._command_listeners:
            fn(self.device, now, command, dict(fields))

    def command(self, command: str, **fields: Any) -> Ack:
        """Send a command and wait for its answer.

        Raises
        ------
        CommandRejected
            NACK (with the device's reason).
        CommandTimeout
            No answer after ``1 + retries`` attempts of ``ack_timeout_s`` each.
        """
        if self.closed:
            raise DeviceClosed(f"{self.device}: used after close")
        seq = self._next_seq()
        msg = self._frame(seq, command, fields)
        self._notify_command(command, fields)
        attempts = 0
        for _ in range(1 + self.retries):
            attempts += 1
            self.network.send(self._frame(seq, command, fields) if attempts > 1 else msg)
            if self.network.wait_until(lambda: seq in self._answers, self.ack_timeout_s):
                ans = self._answers.pop(seq)
                if ans.result != "ACK":
                    raise CommandRejected(self.device, command, seq, ans.reason, ans.detail)
                return Ack(self.device, command, seq, ans.time_s, ans.detail)
        raise CommandTimeout(self.device, command, seq, self.ack_timeout_s, attempts)

    def send_nowait(self, command: str, guarded: bool = True, **fields: Any) -> int:
        """Send a command without waiting for its answer (used for emergency ramp-downs); returns Seq."""
        if self.closed:
            raise DeviceClosed(f"{self.device}: used after close")
        seq = self._next_seq()
        self._notify_command(command, fields)
        self.network.send(self._frame(seq, command, fields), guarded=guarded)
        return seq

    def ping(self) -> Ack:
        """A command that does nothing but must be acknowledged (its ``detail``: the protocol version)."""
        return self.command("PING")

    # ------------------------------------------------------------------ health
    def heartbeat_age(self, now: float | None = None) -> float:
        """Bench time since the last heartbeat (s); infinite when none was ever received."""
        if self.last_heartbeat_s is None:
            return float("inf")
        t = self.network.clock.now() if now is None else now
        return t - self.last_heartbeat_s

    def check_heartbeat(self, periods: float = 3.0, now: float | None = None) -> None:
        """Raise :class:`HeartbeatLost` when no heartbeat came for ``periods`` nominal periods."""
        age = self.heartbeat_age(now)
        if age > periods * self.heartbeat_period_s:
            raise HeartbeatLost(self.device, age, self.heartbeat_period_s)

    def wait_heartbeat(self, timeout_s: float = 1.0) -> None:
        """Wait for the first heartbeat (raises :class:`HeartbeatLost` when none comes)."""
        if not self.network.wait_until(lambda: self.last_heartbeat_s is not None, timeout_s):
            raise HeartbeatLost(self.device, timeout_s, self.heartbeat_period_s)

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        """Unsubscribe from the network (idempotent).  Does not command the device."""
        if self.closed:
            return
        self.closed = True
        if not self.network.closed:
            self.network.unsubscribe(self._token)

    def __enter__(self) -> DeviceClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class HostHeartbeat:
    """Sends ``HOST_HEARTBEAT`` every ``period_s`` of bench time.

    Either when :meth:`tick` is called (a poll hook: the only way on a virtual clock), or from its own
    thread (:meth:`start`), so that nothing the polling thread does — recording, drawing progress,
    a long batch of frames — delays the heartbeat the devices' watchdog waits for.
    """

    def __init__(self, network: CanNetwork, period_s: float = 0.05) -> None:
        self.network = network
        self.period_s = period_s
        self._next = 0.0
        self._counter = 0
        self._t0 = network.clock.now()

        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    def _message(self, now: float) -> can.Message:
        self._counter = (self._counter + 1) % 256
        return self.network.codec.encode("HOST_HEARTBEAT", {"State": "ONLINE", "Counter": self._counter,
                                                            "Uptime": int((now - self._t0) * 1e3) & 0xFFFFFFFF})

    def tick(self, now: float) -> None:
        """Send a heartbeat when one is due (call from a poll hook or the session loop; no-op while threaded)."""
        if self._thread is not None or now + 1e-12 < self._next or self.network.closed:
            return
        self._next = now + self.period_s
        self.network.send(self._message(now), guarded=False)

    def start(self) -> None:
        """Send from a daemon thread every ``period_s`` of real time until :meth:`stop` (real clocks only)."""
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._loop, name="host-heartbeat", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        net = self.network
        next_t = net.clock.now()
        while not self._stop.is_set() and not net.closed:
            now = net.clock.now()
            if now >= next_t:
                net.send_from_thread(self._message(now))
                # on schedule; after a stall (the process was not scheduled) restart from now, no burst
                next_t = next_t + self.period_s if now - next_t < self.period_s else now + self.period_s
            self._stop.wait(max(0.0, next_t - net.clock.now()))

    def stop(self) -> None:
        """Stop the thread (idempotent); waits for it."""
        t, self._thread = self._thread, None
        if t is not None:
            self._stop.set()
            t.join(5.0)
