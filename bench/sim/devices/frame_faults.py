"""Bus faults of the sensor streaming frames: dropped, duplicated, delayed and corrupted frames.

Each :class:`~bench.faults.FrameFault` hits a frame with its probability; the faults act in the order
given, so a frame can be duplicated and then corrupted, while a dropped or delayed frame goes no
further.
"""

from __future__ import annotations

import heapq
from collections.abc import Callable, Sequence

import can
import numpy as np

from bench.faults import FrameFault
from ident.errors import InputError


class FrameFaultInjector:
    """Applies frame faults to streaming frames on their way to the bus.

    Parameters
    ----------
    faults : sequence of FrameFault
    rng : numpy Generator
        Draws which frames are hit and which bit is flipped.

    Attributes
    ----------
    dropped, duplicated, delayed, corrupted : int
        Frames hit by each kind of fault so far.
    """

    def __init__(self, faults: Sequence[FrameFault], rng: np.random.Generator) -> None:
        self.faults = tuple(faults)
        for f in self.faults:
            if f.kind not in _ACTIONS:
                raise InputError(f"frame fault {f.spec!r}: unknown kind (known: {', '.join(_ACTIONS)})")
        self.rng = rng
        self.dropped = self.duplicated = self.delayed = self.corrupted = 0
        self._delayed: list[tuple[float, int, can.Message]] = []
        self._delay_seq = 0

    def __bool__(self) -> bool:
        return bool(self.faults)

    def apply(self, msg: can.Message, out: list[can.Message]) -> None:
        """Put ``msg`` (and any duplicate) in ``out`` unless a fault drops or delays it."""
        for f in self.faults:
            if self.rng.random() >= f.probability:
                continue
            if not _ACTIONS[f.kind](self, f, msg, out):
                return
        out.append(msg)

    def release(self, t: float, out: list[can.Message]) -> None:
        """Put the delayed frames due by bench time ``t`` in ``out``."""
        while self._delayed and self._delayed[0][0] <= t:
            out.append(heapq.heappop(self._delayed)[2])

    # ------------------------------------------------------------------ the faults (True: the frame goes on)
    def _drop(self, f: FrameFault, msg: can.Message, out: list[can.Message]) -> bool:
        self.dropped += 1
        return False

    def _duplicate(self, f: FrameFault, msg: can.Message, out: list[can.Message]) -> bool:
        self.duplicated += 1
        out.append(can.Message(arbitration_id=msg.arbitration_id, data=bytes(msg.data), is_fd=True,
                               bitrate_switch=True, is_extended_id=False, timestamp=msg.timestamp + 1e-5))
        return True

    def _delay(self, f: FrameFault, msg: can.Message, out: list[can.Message]) -> bool:
        self.delayed += 1
        msg.timestamp += f.delay_s
        self._delay_seq += 1
        heapq.heappush(self._delayed, (msg.timestamp, self._delay_seq, msg))
        return False

    def _corrupt(self, f: FrameFault, msg: can.Message, out: list[can.Message]) -> bool:
        self.corrupted += 1
        data = bytearray(msg.data)
        bit = int(self.rng.integers(len(data) * 8))
        data[bit // 8] ^= 1 << (bit % 8)
        msg.data = data
        return True


#: Frame fault kind → what it does to a frame hit.
_ACTIONS: dict[str, Callable[[FrameFaultInjector, FrameFault, can.Message, list[can.Message]], bool]] = {
    "drop-frames": FrameFaultInjector._drop,
    "duplicate-frames": FrameFaultInjector._duplicate,
    "delay-frames": FrameFaultInjector._delay,
    "corrupt-frames": FrameFaultInjector._corrupt,
}
