"""What every simulated bench device does: command answers, heartbeats, silence.

A device decodes the host's command frames, looks the command up in its class's
:attr:`SimDevice.handlers` table (command name → method) and answers ACK / NACK with the frame's
sequence number; a retried frame (same sequence number and payload) is answered again without being
executed twice.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any, ClassVar, NamedTuple

import can

from bench.sim.excitation import ExcitationError
from drivers.can.errors import ProtocolError
from ident.errors import InputError

if TYPE_CHECKING:
    from bench.sim.devices.bench import SimulatedBench

#: Reaction time of a simulated device to a command (s).
COMMAND_LATENCY_S = 2e-4
#: A device answers every host heartbeat whose ``Counter`` is a multiple of this with its ``*_SYNC`` frame.
SYNC_EVERY = 5


class Reply(NamedTuple):
    """A device's answer to a command: the DBC ``Reason`` (``"NONE"`` = ACK) and its ``Detail`` value."""

    reason: str
    detail: float = 0.0


#: The positive answer.
OK = Reply("NONE")

#: (device, command signals, bench time (s)) → answer
CommandHandler = Callable[[Any, dict[str, Any], float], Reply]


class SimDevice:
    """Common behaviour: command answers with sequence-number dedupe, heartbeats, status, silence.

    Subclasses name their frames and fill :attr:`handlers`; a command without a handler is answered
    ``UNKNOWN_COMMAND``.
    """

    command_frame = ""
    ack_frame = ""
    heartbeat_frame = ""
    status_frame = ""
    alarm_frame = ""
    #: Frame answering host heartbeats with the device clock at their receipt ("" = none).
    sync_frame = ""
    #: Command name → handler (an unbound method of the class).
    handlers: ClassVar[Mapping[str, CommandHandler]] = {}

    def __init__(self, bench: SimulatedBench, name: str) -> None:
        self.bench = bench
        self.name = name
        self.codec = bench.codec
        self.heartbeat_period_s = bench.config.timing.heartbeat_period_s
        self.silent_from = math.inf
        self.no_heartbeat_from = math.inf
        self._last: tuple[int, bytes, dict[str, Any]] | None = None
        self._hb_counter = 0
        self._next_hb = 0.0
        self.host_heartbeat_s: float | None = None
        #: Every command frame this device accepted for execution: (bench time, signals).
        self.received: list[tuple[float, dict[str, Any]]] = []

    def silent(self, t: float) -> bool:
        """Whether the device's transmitter is dead at bench time ``t``."""
        return t >= self.silent_from

    def send(self, t: float, name: str, signals: dict[str, Any]) -> None:
        """Send frame ``name`` stamped ``t`` (nothing when silent)."""
        if not self.silent(t):
            self.bench.emit(self.codec.encode(name, signals, timestamp=t))

    # ------------------------------------------------------------------ commands
    def on_command(self, msg: can.Message, t: float) -> None:
        """Execute a command frame received at bench time ``t`` and answer it."""
        # a silent device has lost its transmitter: it still obeys what it receives but answers nothing
        try:
            s = self.codec.decode(msg).signals
        except ProtocolError:
            return  # a real device ignores a frame it cannot read; the host times out
        data = bytes(msg.data)
        seq = int(s["Seq"])
        if self._last is not None and self._last[0] == seq and self._last[1] == data:
            self.send(t + COMMAND_LATENCY_S, self.ack_frame, self._last[2])  # retry: answer again, once executed
            return
        self.received.append((t, s))
        try:
            reason, detail = self.execute(str(s["Command"]), s, t)
        except (ExcitationError, InputError, ValueError) as exc:
            reason, detail = "BAD_PARAMETER", 0.0
            self.bench.log(t, f"{self.name}: {exc}")
        command = s["Command"]
        ack = {"Seq": seq, "Command": int(self.codec.message(self.command_frame).get_signal_by_name("Command")
                                          .conversion.choice_to_number(command))
               if isinstance(command, str) else int(command),
               "Result": "ACK" if reason == "NONE" else "NACK", "Reason": reason, "Detail": float(detail)}
        self._last = (seq, data, ack)
        self.send(t + COMMAND_LATENCY_S, self.ack_frame, ack)

    def execute(self, command: str, s: dict[str, Any], t: float) -> Reply:
        """Run the handler of ``command`` with the frame's signals ``s`` at bench time ``t``."""
        handler = self.handlers.get(command)
        if handler is None:
            return Reply("UNKNOWN_COMMAND")
        return handler(self, s, t)

    def ping(self, s: dict[str, Any], t: float) -> Reply:
        """``PING``: nothing to do but answer, with the protocol version as ``Detail``."""
        return Reply("NONE", self.codec.protocol_version)

    def on_host_heartbeat(self, t: float, counter: int | None = None) -> None:
        """A ``HOST_HEARTBEAT`` (its ``Counter``) reached the device at bench time ``t``.

        For every :data:`SYNC_EVERY`-th counter the device answers with its :attr:`sync_frame`: its own
        clock when the heartbeat came in.  One broadcast reaches every device on a bus at the same
        instant (within microseconds), so these answers tie the devices' clocks to each other whatever
        delays the frames meet on their way to the host (a bridge between processes, a busy host).
        """
        self.host_heartbeat_s = t
        if counter is not None and self.sync_frame and counter % SYNC_EVERY == 0:
            us = self.clock_s(t) * 1e6
            whole = math.floor(us)
            frac = min(int(round((us - whole) * 65536)), 65535)
            self.send(t + COMMAND_LATENCY_S, self.sync_frame, {"HostCounter": counter,
                                                               "Timestamp": int(whole) & 0xFFFFFFFF,
                                                               "TimestampFraction": frac / 65536})

    def clock_s(self, t: float) -> float:
        """The device's own clock at bench time ``t`` (s): the clock that stamps its status frames."""
        return t

    def clock_us(self, t: float) -> int:
        """:meth:`clock_s` as its frames carry it: µs, 32 bits."""
        return int(round(self.clock_s(t) * 1e6)) & 0xFFFFFFFF

    # ------------------------------------------------------------------ periodic
    def heartbeat_state(self, t: float) -> str:
        return "READY"

    def heartbeats(self, t0: float, t1: float) -> None:
        """Send the heartbeats due up to bench time ``t1``."""
        p = self.heartbeat_period_s
        while self._next_hb <= t1:
            tk = self._next_hb
            self._next_hb += p
            if tk < self.no_heartbeat_from and self.wants_heartbeat(tk):
                self._hb_counter = (self._hb_counter + 1) % 256
                self.send(tk, self.heartbeat_frame, {"State": self.heartbeat_state(tk), "Counter": self._hb_counter,
                                                     "Uptime": int(tk * 1e3) & 0xFFFFFFFF})

    def wants_heartbeat(self, t: float) -> bool:
        return True
