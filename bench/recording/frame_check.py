"""Checking a recording's raw CAN frames against its sample blocks: decode the frames again, compare."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from bench.recording.reader import Recording, concat_blocks
from drivers.samples import SampleBlock

if TYPE_CHECKING:
    import can  # only in annotations: python-can costs ~0.1 s to import (isobench record info)


@dataclass(frozen=True)
class FrameCheck:
    """Result of decoding the raw frames again and comparing with the recorded blocks.

    Attributes
    ----------
    ok : bool
        Every sensor's samples agree exactly (counter, time, accel, gyro, lost count).
    frames : int
        Raw frames decoded.
    samples : dict of str to int
        Samples compared per sensor.
    mismatches : tuple of str
        One line per disagreement.
    """

    ok: bool
    frames: int
    samples: dict[str, int]
    mismatches: tuple[str, ...]


FrameDecoder = Callable[[Iterable["can.Message"]], Iterable[SampleBlock]]


def verify_raw_frames(recording: Recording, decode: FrameDecoder) -> FrameCheck:
    """Decode the recording's raw frames with ``decode`` and compare with the recorded sample blocks.

    Parameters
    ----------
    recording : Recording
    decode : callable
        Takes an iterable of ``can.Message`` (the raw frames, in order) and returns the decoded
        :class:`SampleBlock` s (any block boundaries) — the drivers' stream decoder.

    Notes
    -----
    Comparison is exact (bitwise equal arrays) per sensor after concatenation.  For a truncated
    recording, only the counters present in both are compared (raw frames and blocks of the lost
    tail may end at different places).
    """
    count = 0

    def frames() -> Iterator[can.Message]:
        nonlocal count
        for m in recording.raw_frames():
            count += 1
            yield m

    decoded: dict[str, list[SampleBlock]] = defaultdict(list)
    for block in decode(frames()):
        decoded[block.sensor].append(block)
    mismatches: list[str] = []
    samples: dict[str, int] = {}
    for sensor in sorted(set(decoded) | set(recording.block_sensors)):
        a = concat_blocks(decoded.get(sensor, []))
        b = concat_blocks(recording.sample_blocks(sensor))
        ca, cb = a.counter, b.counter
        if recording.truncated:
            common = np.intersect1d(ca, cb)
            ia, ib = np.searchsorted(ca, common), np.searchsorted(cb, common)
        else:
            if ca.size != cb.size or not np.array_equal(ca, cb):
                mismatches.append(f"{sensor}: decoded {ca.size} samples, recorded {cb.size} (counters differ)")
                continue
            if a.lost != b.lost:
                mismatches.append(f"{sensor}: decoded lost count {a.lost}, recorded {b.lost}")
            ia = ib = np.arange(ca.size)
        samples[sensor] = int(ia.size)
        for label, x, y in (("time_s", a.time_s, b.time_s), ("accel", a.accel, b.accel), ("gyro", a.gyro, b.gyro)):
            if (x is None) != (y is None):
                mismatches.append(f"{sensor}: {label} present in only one of decoded / recorded")
            elif x is not None and y is not None and not np.array_equal(x[ia], y[ib]):
                bad = int(np.count_nonzero(np.any((x[ia] != y[ib]).reshape(ia.size, -1), axis=1)))
                mismatches.append(f"{sensor}: {label} differs in {bad} samples")
    return FrameCheck(ok=not mismatches, frames=count, samples=samples, mismatches=tuple(mismatches))
