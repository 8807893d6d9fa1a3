"""Device clocks tied to each other by the host heartbeat broadcast (reference-broadcast synchronisation).

Every device answers each fifth ``HOST_HEARTBEAT`` with a ``*_SYNC`` frame: the heartbeat's counter and
its own clock when the heartbeat came in (µs, and a sub-µs part where its clock has one).  One broadcast
reaches every device on a CAN bus at the same instant (within microseconds), so two devices' answers to
the same heartbeat are two readings of their clocks at one moment — however long the answers themselves
then take to reach the host.  Through a relay between processes or a busy host, arrival times wander by
tens of milliseconds; a clock map from arrivals (a lower envelope) is then milliseconds wrong between
nodes, which the least-squares platform motion turns into rotations the base never made.  The broadcast
readings are not touched by that.

:func:`sync_replies` collects the answers from a recording's raw frames; :func:`clock_relation` fits the
straight line between two devices' clocks from the heartbeats both answered.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, replace

import can
import numpy as np

from drivers.can.errors import ProtocolError
from drivers.can.protocol import Codec
from ident.linalg import FloatArray

#: A device's 32-bit µs clock (its status frames' and its answers' stamps) wraps every 2³² µs (s).
CLOCK_WRAP_S = 2.0**32 * 1e-6
#: The host heartbeat counter is 8 bits.
COUNTER_WRAP = 256
#: Frame names of the drives' answers → device name in the recording.
DRIVE_SYNC_FRAMES = {"SHAKER_SYNC": "shaker", "STAGE_SYNC": "stage"}
#: Sensor node n answers with ``SENSOR_SYNC_n``.
SENSOR_SYNC_PREFIX = "SENSOR_SYNC_"
#: Answers further than this from the fitted line are dropped before the final fit (s): a counter
#: matched to the wrong heartbeat, a garbled frame.  Latching jitter on a bus is microseconds.
OUTLIER_S = 1e-3
#: Least number of heartbeats two devices must both have answered for a relation.
MIN_COMMON = 3


@dataclass(frozen=True)
class SyncReplies:
    """One device's answers to host heartbeats, in the order they were recorded.

    Attributes
    ----------
    counter : (n,) int64 array
        ``HostCounter`` of each answer (8 bits).
    device_s : (n,) array
        The device's clock when that heartbeat came in, unwrapped (s).
    arrival_s : (n,) array
        Bench time the answer was recorded (s).
    """

    counter: np.ndarray
    device_s: FloatArray
    arrival_s: FloatArray


def sync_replies(frames: Iterable[can.Message], frame_names: Mapping[int, str],
                 codec: Codec | None = None) -> dict[str, SyncReplies]:
    """Device name → its answers, from raw frames (decoded with the DBC; unreadable frames are skipped).

    Parameters
    ----------
    frames
        Raw CAN frames of a recording (timestamps in bench time).
    frame_names
        Frame id of each device's ``*_SYNC`` frame → the device's name.
    codec
        The bench protocol (default: the shipped DBC).
    """
    db = codec or Codec()
    rows: dict[str, list[tuple[int, int, float, float]]] = {}
    for m in frames:
        name = frame_names.get(int(m.arbitration_id))
        if name is None or m.is_error_frame or m.is_remote_frame:
            continue
        try:
            s = db.decode(m).signals
        except ProtocolError:
            continue
        rows.setdefault(name, []).append((int(s["HostCounter"]), int(s["Timestamp"]),
                                          float(s["TimestampFraction"]), float(m.timestamp)))
    out = {}
    for name, r in rows.items():
        arr = np.array(r, dtype=float)
        dev = np.unwrap(arr[:, 1] * 1e-6, period=CLOCK_WRAP_S) + arr[:, 2] * 1e-6
        out[name] = SyncReplies(arr[:, 0].astype(np.int64), dev, arr[:, 3])
    return out


def wrap_shift(readings_s: FloatArray, expected_s: FloatArray) -> float:
    """The whole number of clock wraps (s, a multiple of :data:`CLOCK_WRAP_S`) to add to one device's
    readings, each unwrapped from its own sequence's first, to put them on another unwrapping of the same
    clock: ``expected_s`` is that clock as the other sequence gives it at the instants of the readings.

    Two sequences of one device's stamps (its streaming frames and its heartbeat answers, its status frames
    and its answers) start a few milliseconds apart; when the 32-bit µs clock wraps between their first
    stamps, each unwrapped on its own differs from the other by 2³² µs (71.6 min).  The readings and the
    expected values differ by transport delays, far less than a wrap.

    Parameters
    ----------
    readings_s, expected_s : (n,) arrays
        The readings (s) and the other sequence's clock at the same instants (s); non-finite pairs ignored.
    """
    diff = np.asarray(readings_s, float) - np.asarray(expected_s, float)
    diff = diff[np.isfinite(diff)]
    if diff.size == 0:
        return 0.0
    return -CLOCK_WRAP_S * float(np.rint(np.median(diff) / CLOCK_WRAP_S))


def on_frames_unwrapping(replies: SyncReplies, clock_s: FloatArray, arrival_s: FloatArray) -> SyncReplies:
    """A device's answers with their clock readings on the unwrapping its frames' stamps have.

    Parameters
    ----------
    replies
        The device's answers (each reading unwrapped from the first answer's).
    clock_s, arrival_s : (F,) arrays
        The device's clock stamped in its frames, unwrapped from the first frame's (s), and the bench time
        each frame arrived (s).
    """
    by_arrival = np.argsort(arrival_s, kind="stable")
    expected = np.interp(replies.arrival_s, np.asarray(arrival_s, float)[by_arrival],
                         np.asarray(clock_s, float)[by_arrival])
    return replace(replies, device_s=replies.device_s + wrap_shift(replies.device_s, expected))


def heartbeat_indices(counter: np.ndarray) -> np.ndarray:
    """Counters unwrapped into a running heartbeat number (the first answer's counter + 256 · wraps)."""
    c = np.asarray(counter, dtype=np.int64)
    if c.size == 0:
        return c
    step = np.diff(c)
    wraps = np.concatenate([[0], np.cumsum(step < -COUNTER_WRAP // 2)])
    return c + COUNTER_WRAP * wraps


def _aligned_indices(mine: SyncReplies, ref: SyncReplies, ref_index: np.ndarray) -> np.ndarray | None:
    """``mine``'s heartbeat numbers on ``ref``'s count: the whole number of counter wraps that puts each
    answer nearest the reference's answers in arrival time (arrivals differ by far less than a wrap)."""
    if ref.arrival_s.size < 2 or np.ptp(ref_index) == 0:
        return None
    slope, intercept = np.polyfit(ref_index.astype(float), ref.arrival_s, 1)
    if not slope > 0:
        return None
    idx = heartbeat_indices(mine.counter)
    predicted = (mine.arrival_s - intercept) / slope
    shift = np.rint(np.median(predicted - idx) / COUNTER_WRAP)
    return idx + COUNTER_WRAP * int(shift)


def clock_relation(mine: SyncReplies, ref: SyncReplies) -> tuple[float, float] | None:
    """``(c, e)`` with ref clock = c + e · my clock (s, -), from the heartbeats both answered.

    A least-squares line through the pairs of readings within :data:`OUTLIER_S` of a robust first
    line (median slope between readings half the record apart, median offset).  None when fewer than
    :data:`MIN_COMMON` heartbeats are shared or the rate is more than 1 % from 1.
    """
    ref_index = heartbeat_indices(ref.counter)
    idx = _aligned_indices(mine, ref, ref_index)
    if idx is None:
        return None
    _, ia, ib = np.intersect1d(idx, ref_index, return_indices=True)
    if ia.size < MIN_COMMON:
        return None
    x, y = mine.device_s[ia], ref.device_s[ib]
    x0 = float(x[0])
    x = x - x0
    # a start no outlier moves: the median slope between answers half the record apart, the median offset
    half = x.size // 2
    dx = x[half:half + half] - x[:half]
    if not np.any(dx > 0):
        return None
    e = float(np.median((y[half:half + half] - y[:half])[dx > 0] / dx[dx > 0]))
    c = float(np.median(y - e * x))
    keep = np.abs(y - (c + e * x)) <= OUTLIER_S
    if np.count_nonzero(keep) < MIN_COMMON or np.ptp(x[keep]) <= 0:
        return None
    e, c = (float(v) for v in np.polyfit(x[keep], y[keep], 1))
    if not 0.99 < e < 1.01:
        return None
    return c - e * x0, e
