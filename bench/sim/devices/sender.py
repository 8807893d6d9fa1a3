"""The simulated devices' end of the bus: a virtual channel in-process, any python-can bus across processes.

The simulated bench sends through one interface, :class:`FrameSender` (python-can's ``recv`` /
``shutdown`` plus ``send_many``).  Two peers implement it: :class:`SenderBus`, the in-process fast path
that hands frames straight to the receivers' queues of a virtual channel, and :class:`BusSender`, which
sends through any open python-can bus (the ``remote`` bridge, SocketCAN, PCAN, Kvaser …) when the
devices run in their own process (``isobench sim serve``).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from typing import Protocol

import can
from can.interfaces.virtual import VirtualBus

from drivers.can.bus import close_bus


class FrameSender(Protocol):
    """What the simulated bench needs of its bus."""

    def send_many(self, msgs: Sequence[can.Message]) -> None:
        """Send frames in order."""
        ...

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The next frame received (None after ``timeout`` s)."""
        ...

    def shutdown(self) -> None:
        """Disconnect (idempotent)."""
        ...


class BusSender:
    """The devices' end of an ordinary python-can bus, counting every frame sent by arbitration id.

    Parameters
    ----------
    bus : can.BusABC
        An open bus (owned: :meth:`shutdown` shuts it down).

    Attributes
    ----------
    sent : collections.Counter
        Arbitration id → frames sent.
    """

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self.sent: Counter[int] = Counter()
        self._closed = False

    def send_many(self, msgs: Sequence[can.Message]) -> None:
        """Send frames in order through the bus (errors of the interface propagate: the bus is gone)."""
        send = self.bus.send
        sent = self.sent
        for msg in msgs:
            send(msg)
            sent[msg.arbitration_id] += 1

    def recv(self, timeout: float | None = None) -> can.Message | None:
        return self.bus.recv(timeout)

    def shutdown(self) -> None:
        if not self._closed:
            self._closed = True
            close_bus(self.bus)


class SenderBus(VirtualBus):
    """A virtual bus that hands each frame to the other ends of its channel without copying it.

    python-can's :class:`~can.interfaces.virtual.VirtualBus` deep-copies every frame for every
    receiver; the simulated devices never touch a frame after sending it, so the copy is skipped.
    Receivers are ordinary ``can.Bus(interface="virtual")`` instances on the same channel.  The
    receivers' queues are the ``channel`` list that :class:`VirtualBus` keeps (one
    :class:`queue.Queue` per bus on the channel, ``queue`` being this bus's own).
    """

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send one frame to every other bus on the channel (blocking up to ``timeout`` per full queue)."""
        self._check_if_open()
        msg.channel = self.channel_id
        msg.is_rx = True
        for bus_queue in self.channel:
            if bus_queue is not self.queue:
                bus_queue.put(msg, block=True, timeout=timeout)

    def send_many(self, msgs: Sequence[can.Message]) -> None:
        """Send frames in order, handing them to each unbounded receiver's queue in one locked step."""
        self._check_if_open()
        for msg in msgs:
            msg.channel = self.channel_id
            msg.is_rx = True
        for bus_queue in self.channel:
            if bus_queue is self.queue:
                continue
            if bus_queue.maxsize > 0:   # bounded receiver: let the queue apply its policy frame by frame
                for msg in msgs:
                    bus_queue.put(msg)
                continue
            # Not Queue.put() per frame: ~0.6 µs a frame (a lock and a notify each), ~0.1 s of the ~4 s CPU of a
            # 200 s simulated sweep that sits at its 50x target; one extend under the queue's own lock (its
            # undocumented deque ``queue``, ``not_empty``, ``unfinished_tasks``) costs ~0.02 µs a frame.
            with bus_queue.not_empty:
                bus_queue.queue.extend(msgs)
                bus_queue.unfinished_tasks += len(msgs)
                bus_queue.not_empty.notify(len(msgs))
