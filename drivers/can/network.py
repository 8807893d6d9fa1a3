"""One CAN bus shared by the bench's clients: dispatch by frame id, raw-frame taps, send guards.

A real bench has one bus; every client (shaker, stage, sensor streams) and the recorder needs its
frames.  :class:`CanNetwork` owns the reading: :meth:`CanNetwork.poll` drains the bus in batches and
hands each client the frames of its ids, every tap (the recorder) the whole batch, then runs the poll
hooks (the bench's safety watchdog).  Every frame sent goes through the send guards first (the bench's
safety supervisor refuses setpoints beyond its limits there) and is shown to the taps.

Errors on the receive path: a malformed frame (the :class:`~drivers.can.errors.ProtocolError` a
decoder raises for a payload it cannot read) is counted and dropped, by the client or, when a handler
lets one through, by :attr:`CanNetwork.handler_errors`.  Any other exception of a handler, a listener,
a tap or a poll hook — a programming error — propagates out of :meth:`CanNetwork.poll`, as an unhandled
listener error stops python-can's ``Notifier`` and is re-raised: the frames of that batch not yet
dispatched are then not delivered.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from itertools import count

import can

from drivers.can.bus import BUS_ERRORS, close_bus, describe_bus_error
from drivers.can.clock import Clock, MonotonicClock
from drivers.can.errors import BusError, DeviceClosed, ProtocolError
from drivers.can.protocol import Codec

#: (frames of the subscribed ids in arrival order, bench time of receipt (s)) → None
Handler = Callable[[list[can.Message], float], None]
#: Called with every batch of frames received or sent (raw, unchanged).
Tap = Callable[[Sequence[can.Message]], None]
#: Called with every frame about to be sent; raises to refuse it.
SendGuard = Callable[[can.Message], None]
#: Called with the bench time after every poll.
PollHook = Callable[[float], None]


class CanNetwork:
    """The bench bus with its clients.

    Parameters
    ----------
    bus : can.BusABC
        An open python-can bus (real interface or ``virtual``).
    clock : Clock, optional
        Bench time and waiting; defaults to :class:`MonotonicClock`.
    codec : Codec, optional
        Frame codec (defaults to the shipped DBC).
    owns_bus : bool
        Shut the bus down on :meth:`close`.
    max_batch : int
        Most frames drained by one :meth:`poll`.
    rebase_timestamps : bool
        Rewrite every received frame's timestamp into bench time (:meth:`frame_time`) before anyone
        sees it — for real interfaces, whose timestamps are on the host's or the adapter's clock, so that
        recordings carry bench time.  Simulated devices already stamp their frames with bench time.
    """

    def __init__(self, bus: can.BusABC, clock: Clock | None = None, codec: Codec | None = None,
                 owns_bus: bool = False, max_batch: int = 8192, rebase_timestamps: bool = False) -> None:
        self.rebase_timestamps = rebase_timestamps
        self.bus = bus
        self.clock: Clock = clock or MonotonicClock()
        self.codec = codec or Codec()
        self.owns_bus = owns_bus
        self.max_batch = max_batch
        self._handlers: dict[int, list[tuple[int, Handler]]] = {}
        self._taps: list[Tap] = []
        self._guards: list[SendGuard] = []
        self._hooks: list[PollHook] = []
        self._tokens = count(1)
        self._in_hooks = False
        self.closed = False
        #: Frames received whose id no client subscribed to.
        self.unhandled_frames = 0
        #: Malformed frames (ProtocolError) that a handler let through (counted, never propagated).
        self.handler_errors = 0
        self.last_handler_error: str | None = None
        self.frames_received = 0
        self.frames_sent = 0
        #: Smallest (receipt bench time − frame timestamp) seen: maps frame timestamps to bench time.
        self._ts_offset = float("inf")
        #: Serialises sends (the poll thread's and :meth:`send_from_thread`'s) on the interface.
        self._send_lock = threading.Lock()
        #: Frames sent by another thread, shown to the taps on the next :meth:`poll` (taps are not thread-safe).
        self._sent_elsewhere: deque[can.Message] = deque()
        #: The last send failure of :meth:`send_from_thread` (one line), if any.
        self.thread_send_error: str | None = None

    # ------------------------------------------------------------------ registration
    def subscribe(self, frame_ids: Iterable[int], handler: Handler) -> int:
        """Deliver frames of ``frame_ids`` to ``handler``; returns a token for :meth:`unsubscribe`."""
        token = next(self._tokens)
        for fid in frame_ids:
            self._handlers.setdefault(int(fid), []).append((token, handler))
        return token

    def unsubscribe(self, token: int) -> None:
        """Remove every subscription made with ``token`` (unknown tokens are ignored)."""
        for fid in list(self._handlers):
            self._handlers[fid] = [(t, h) for t, h in self._handlers[fid] if t != token]
            if not self._handlers[fid]:
                del self._handlers[fid]

    def add_tap(self, tap: Tap) -> None:
        """Show every received and sent frame to ``tap`` (e.g. the recorder)."""
        self._taps.append(tap)

    def remove_tap(self, tap: Tap) -> None:
        if tap in self._taps:
            self._taps.remove(tap)

    def add_guard(self, guard: SendGuard) -> None:
        """Check every frame before it is sent; the guard raises to refuse it."""
        self._guards.append(guard)

    def add_poll_hook(self, hook: PollHook) -> None:
        """Run ``hook(now)`` after every :meth:`poll`."""
        self._hooks.append(hook)

    # ------------------------------------------------------------------ I/O
    def send(self, message: can.Message, guarded: bool = True) -> None:
        """Send one frame, stamped with bench time, after the send guards accepted it.

        Raises
        ------
        BusError
            The interface refused the frame.
        Exception
            Whatever a send guard raises to refuse the frame (nothing is sent then).
        """
        if self.closed:
            raise DeviceClosed("CAN network: used after close")
        if guarded:
            for guard in self._guards:
                guard(message)
        with self._send_lock:
            message.timestamp = self.clock.now()
            try:
                self.bus.send(message)
            except BUS_ERRORS as exc:
                why = describe_bus_error(exc, self.bus)
                raise BusError(f"frame 0x{message.arbitration_id:03X}: send failed ({why})") from None
            self.frames_sent += 1
        for tap in self._taps:
            tap((message,))

    def send_from_thread(self, message: can.Message) -> bool:
        """Send one unguarded frame from a thread other than the one polling (e.g. the host heartbeat's).

        The frame goes out now, stamped with bench time; the taps see it on the next :meth:`poll` of the
        polling thread.  Never raises: returns whether it was sent (the failure is kept in
        :attr:`thread_send_error`; the polling thread meets a dead bus on its own).
        """
        with self._send_lock:
            if self.closed:
                return False
            message.timestamp = self.clock.now()
            try:
                self.bus.send(message)
            except BUS_ERRORS as exc:
                self.thread_send_error = f"frame 0x{message.arbitration_id:03X}: send failed " \
                                         f"({describe_bus_error(exc, self.bus)})"
                return False
            self.frames_sent += 1
            self._sent_elsewhere.append(message)
        return True

    def poll(self, timeout_s: float = 0.0) -> int:
        """Receive what the bus has (waiting up to ``timeout_s`` for the first frame) and dispatch it.

        Returns the number of frames received.  Never raises because of a frame's content; an
        exception of a handler, listener, tap or hook other than a ProtocolError (a bug) propagates.
        """
        if self.closed:
            raise DeviceClosed("CAN network: used after close")
        batch: list[can.Message] = []
        try:
            first = self.clock.recv(self.bus, timeout_s)
            if first is not None:
                batch.append(first)
                recv = self.bus.recv
                while len(batch) < self.max_batch:
                    m = recv(0.0)
                    if m is None:
                        break
                    batch.append(m)
        except BUS_ERRORS as exc:
            raise BusError(f"bus receive failed ({describe_bus_error(exc, self.bus)})") from None
        now = self.clock.now()
        if self._sent_elsewhere:
            sent = []
            while self._sent_elsewhere:
                sent.append(self._sent_elsewhere.popleft())
            for tap in self._taps:
                tap(sent)
        if batch:
            self._dispatch(batch, now)
        if self._hooks and not self._in_hooks:
            self._in_hooks = True
            try:
                for hook in self._hooks:
                    hook(now)
            finally:
                self._in_hooks = False
        return len(batch)

    def frame_time(self, message: can.Message) -> float:
        """Bench time (s) at which ``message`` was on the bus, from its timestamp.

        Interfaces stamp frames on their own clock (a virtual bus of the simulator with bench time, a
        real interface with the host's epoch or its hardware clock); the offset to bench time is
        learnt as the smallest receipt delay seen, and the result is never later than now.  With
        ``rebase_timestamps`` the frames received already carry bench time.
        """
        now = self.clock.now()
        if self.rebase_timestamps:  # already rewritten into bench time on receipt
            return min(now, message.timestamp)
        t = message.timestamp + self._ts_offset
        return now if not t <= now else t

    def _dispatch(self, batch: list[can.Message], now: float) -> None:
        self.frames_received += len(batch)
        lag = now - batch[-1].timestamp
        if lag < self._ts_offset:
            self._ts_offset = lag
        if self.rebase_timestamps:
            off = self._ts_offset
            for m in batch:
                m.timestamp = min(now, m.timestamp + off)
        for tap in self._taps:
            tap(batch)
        groups: dict[int, tuple[Handler, list[can.Message]]] = {}
        handlers = self._handlers
        for m in batch:
            hs = handlers.get(m.arbitration_id)
            if hs is None or m.is_error_frame or m.is_remote_frame:
                self.unhandled_frames += 1
                continue
            for token, h in hs:
                g = groups.get(token)
                if g is None:
                    groups[token] = (h, [m])
                else:
                    g[1].append(m)
        for h, frames in groups.values():
            try:
                h(frames, now)
            except ProtocolError as exc:  # a malformed frame never stops the receive path: count it
                self.handler_errors += 1
                self.last_handler_error = f"{type(exc).__name__}: {exc}"

    def wait_until(self, predicate: Callable[[], bool], timeout_s: float, poll_s: float = 0.002) -> bool:
        """Poll until ``predicate()`` holds or ``timeout_s`` of bench time passed; returns whether it held."""
        deadline = self.clock.now() + timeout_s
        while True:
            if predicate():
                return True
            left = deadline - self.clock.now()
            if left <= 0:
                return bool(predicate())
            self.poll(min(poll_s, left))

    def run_for(self, duration_s: float, poll_s: float = 0.01) -> None:
        """Keep polling for ``duration_s`` of bench time."""
        deadline = self.clock.now() + duration_s
        while (left := deadline - self.clock.now()) > 0:
            self.poll(min(poll_s, left))

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        """Stop using the bus (idempotent); shuts it down when ``owns_bus``."""
        with self._send_lock:  # no thread is sending while the bus closes
            if self.closed:
                return
            self.closed = True
        self._handlers.clear()
        if self.owns_bus:
            close_bus(self.bus)

    def __enter__(self) -> CanNetwork:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
