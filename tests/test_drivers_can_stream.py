"""SensorStream: counters unwrapped, lost frames detected and counted (never interpolated), duplicated,
late and corrupt frames counted, and nothing in the receive path raises because of a frame; a bug in a
handler or listener does surface."""

from __future__ import annotations

from collections.abc import Iterator

import can
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.can import CanNetwork, StreamCodec
from drivers.can.stream import SensorNode, SensorStream
from drivers.samples import SampleBlock

NODE = 3


def _frames(gyro: bool, n: int, first_counter: int = 0, t0_us: int = 0, period_us: float = 1000.0,
            seed: int = 0) -> tuple[list[can.Message], np.ndarray]:
    codec = StreamCodec.for_node(NODE, gyro)
    s = codec.samples_per_frame
    rng = np.random.default_rng(seed)
    acc = np.round(rng.normal(0, 5, (n, s, 3)) / codec.accel_scale) * codec.accel_scale
    gy = np.round(rng.normal(0, 1, (n, s, 3)) / codec.gyro_scale) * codec.gyro_scale if gyro else None  # type: ignore[operator]
    counter = first_counter + np.arange(n) * s
    data = codec.encode(counter, t0_us + np.rint(np.arange(n) * s * period_us).astype(np.int64), period_us, acc, gy)
    msgs = [can.Message(arbitration_id=codec.frame_id, data=bytes(row), is_fd=True, is_extended_id=False,
                        timestamp=i * 0.008) for i, row in enumerate(data)]
    return msgs, acc


#: Networks :func:`_stream` opened in the running test; closed (their buses shut down) after it.
_OPENED: list[CanNetwork] = []


@pytest.fixture(autouse=True)
def _close_opened_networks() -> Iterator[None]:
    yield
    while _OPENED:
        _OPENED.pop().close()


def _stream(gyro: bool = False, reorder: int = 4) -> SensorStream:
    bus = can.Bus(interface="virtual", channel="stream-test-unused")
    net = CanNetwork(bus, owns_bus=True)
    _OPENED.append(net)
    return SensorStream(net, [SensorNode("s", NODE, gyro)], reorder_frames=reorder)


def _cat(blocks: list[SampleBlock]) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    c = np.concatenate([b.counter for b in blocks])
    t = np.concatenate([b.time_s for b in blocks])
    a = np.concatenate([b.accel for b in blocks if b.accel is not None])
    return c, t, a, sum(b.lost_before for b in blocks)


def test_contiguous_frames_give_every_sample_in_order() -> None:
    msgs, acc = _frames(False, 50)
    s = _stream()
    blocks = s.feed(msgs[:20]) + s.feed(msgs[20:]) + s.flush()
    c, t, a, lost = _cat(blocks)
    assert np.array_equal(c, np.arange(400)) and lost == 0
    assert np.allclose(t, np.arange(400) * 1e-3)
    assert np.array_equal(a, acc.reshape(-1, 3))
    st_ = s.stats["s"]
    assert st_.frames == 50 and st_.samples == 400 and st_.lost_samples == 0 and st_.corrupt_frames == 0
    s.close()
    s.close()  # idempotent


def test_lost_frame_is_counted_and_not_interpolated() -> None:
    msgs, acc = _frames(True, 30)
    s = _stream(gyro=True)
    blocks = s.feed(msgs[:10] + msgs[12:]) + s.flush()
    c, _, a, lost = _cat(blocks)
    assert lost == 8 and s.stats["s"].lost_samples == 8 and s.stats["s"].lost_frames == 2
    assert c.size == 120 - 8
    assert not np.isin(np.arange(40, 48), c).any()          # the gap stays a gap
    assert np.array_equal(a, np.delete(acc.reshape(-1, 3), np.arange(40, 48), axis=0))
    gap_block = next(b for b in blocks if b.lost_before)
    assert gap_block.counter[0] == 48


def test_duplicates_reordering_and_late_frames() -> None:
    msgs, _ = _frames(False, 40)
    s = _stream(reorder=3)
    order = msgs[:5] + [msgs[6], msgs[5]] + msgs[7:20] + [msgs[10], msgs[10]] + msgs[20:]
    blocks = s.feed(order[:25]) + s.feed(order[25:]) + s.flush()
    c, _, _, lost = _cat(blocks)
    assert np.array_equal(c, np.arange(320)) and lost == 0     # swapped pair put back in order
    assert s.stats["s"].duplicate_frames == 2
    # a frame arriving after the stream moved past its place is late, never inserted
    s2 = _stream(reorder=0)
    blocks = s2.feed(msgs[:3] + msgs[4:10]) + s2.feed([msgs[3]]) + s2.flush()
    c, _, _, lost = _cat(blocks)
    assert lost == 8 and s2.stats["s"].late_frames == 1 and not np.isin(np.arange(24, 32), c).any()


def test_counter_and_timestamp_wrap_are_unwrapped() -> None:
    msgs, _ = _frames(False, 20, first_counter=2**32 - 40, t0_us=2**32 - 30_000)
    s = _stream()
    c, t, _, lost = _cat(s.feed(msgs) + s.flush())
    assert lost == 0
    assert np.array_equal(np.diff(c), np.ones(c.size - 1)) and c[0] == 2**32 - 40
    assert np.allclose(np.diff(t), 1e-3)


def test_short_frame_carries_fewer_samples() -> None:
    codec = StreamCodec.for_node(NODE, False)
    data = codec.encode([0, 8], [0, 8000], 1000.0, np.ones((2, 8, 3)), nsamples=[8, 3])
    msgs = [can.Message(arbitration_id=codec.frame_id, data=bytes(r), is_fd=True, is_extended_id=False) for r in data]
    s = _stream()
    c, _, _, _ = _cat(s.feed(msgs) + s.flush())
    assert np.array_equal(c, np.arange(11))


def test_corrupt_frames_are_counted_and_dropped() -> None:
    msgs, _ = _frames(False, 30)
    bad = bytearray(msgs[7].data)
    bad[20] ^= 0x10
    msgs[7] = can.Message(arbitration_id=msgs[7].arbitration_id, data=bad, is_fd=True, is_extended_id=False)
    msgs[9] = can.Message(arbitration_id=msgs[9].arbitration_id, data=bytes(12), is_fd=True, is_extended_id=False)
    s = _stream()
    c, _, _, lost = _cat(s.feed(msgs) + s.flush())
    assert s.stats["s"].corrupt_frames == 2 and lost == 16 and c.size == 240 - 16


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 39), st.integers(0, 3), st.integers(0, 63), st.integers(0, 255)),
                max_size=60),
       st.lists(st.binary(max_size=70), max_size=8), st.booleans())
def test_random_and_corrupted_frames_never_raise_and_are_counted(
        ops: list[tuple[int, int, int, int]], junk: list[bytes], gyro: bool) -> None:
    """Any mix of good, repeated, reordered, bit-flipped and random frames: no exception, every frame counted."""
    msgs, _ = _frames(gyro, 40)
    fid = msgs[0].arbitration_id
    feed: list[can.Message] = []
    for idx, action, byte, value in ops:
        data = bytearray(msgs[idx].data)
        if action == 1:
            data[byte] ^= value or 1
        elif action == 2:
            data = data[: byte + 1]
        feed.append(can.Message(arbitration_id=fid, data=data, is_fd=True, is_extended_id=False))
    feed += [can.Message(arbitration_id=fid, data=j, is_fd=True, is_extended_id=False) for j in junk]
    s = _stream(gyro=gyro, reorder=2)
    blocks = []
    for lo in range(0, len(feed), 7):
        blocks += s.feed(feed[lo:lo + 7])
    blocks += s.flush()
    stats = s.stats["s"]
    assert stats.frames + stats.corrupt_frames + stats.duplicate_frames + stats.late_frames == len(feed)
    assert s.receive_errors == 0
    c = np.concatenate([b.counter for b in blocks]) if blocks else np.zeros(0, dtype=np.int64)
    assert np.all(np.diff(c) > 0)                       # strictly increasing, never a repeated sample
    assert stats.samples == c.size


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.sampled_from([0x020, 0x101, 0x111, 0x143, 0x203, 0x213, 0x300, 0x301, 0x313, 0x701,
                                           0x713, 0x7FF, 0x555]),
                          st.binary(max_size=64)), max_size=80))
def test_random_frames_on_the_bus_never_raise_out_of_poll(frames: list[tuple[int, bytes]]) -> None:
    """Garbage on every id the host listens to: poll() returns, and every frame is accounted for."""
    from drivers.can import RotaryStage, ShakerController

    channel = f"junk-{np.random.default_rng().integers(1 << 30)}"
    tx = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    net = CanNetwork(can.Bus(interface="virtual", channel=channel), owns_bus=True)
    sh, sg = ShakerController(net), RotaryStage(net)
    stream = SensorStream(net, [SensorNode("a", 3, False)])
    for fid, data in frames:
        tx.send(can.Message(arbitration_id=fid, data=data, is_fd=True, is_extended_id=False))
    while net.poll(0.0):
        pass
    stream.flush()
    st_ = stream.stats["a"]
    n_stream = sum(1 for fid, _ in frames if fid == 0x203)
    assert st_.frames + st_.corrupt_frames + st_.duplicate_frames + st_.late_frames == n_stream
    assert net.frames_received == len(frames)
    assert net.handler_errors == 0 and stream.receive_errors == 0
    assert net.unhandled_frames >= sum(1 for fid, _ in frames if fid in (0x7FF, 0x555, 0x213))
    assert sh.decode_errors + sg.decode_errors <= len(frames)
    tx.shutdown()
    net.close()


# --------------------------------------------------------------------------- malformed frames vs bugs
def _bus_pair(name: str) -> tuple[can.BusABC, CanNetwork]:
    channel = f"{name}-{np.random.default_rng().integers(1 << 30)}"
    tx = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    return tx, CanNetwork(can.Bus(interface="virtual", channel=channel), owns_bus=True)


def test_malformed_device_frame_is_counted_and_a_listener_bug_propagates() -> None:
    """A status frame too short to decode is a decode error; a status listener's TypeError reaches the caller
    of poll() (python-can Notifier semantics: an unhandled listener error is re-raised, not swallowed)."""
    from drivers.can import ShakerController

    tx, net = _bus_pair("bug")
    sh = ShakerController(net)
    status = net.codec.encode("SHAKER_STATUS", {"State": "RUNNING", "FrequencyHz": 10.0, "Amplitude": 0.5})
    tx.send(can.Message(arbitration_id=status.arbitration_id, data=bytes(status.data[:5]), is_fd=True,
                        is_extended_id=False))
    assert net.poll(0.0) == 1
    assert sh.decode_errors == 1 and sh.status == {} and net.handler_errors == 0
    calls: list[float] = []

    def buggy_listener(device: str, t: float, fields: dict[str, object]) -> None:
        calls.append(t)
        raise TypeError("a bug in a status listener")

    sh.add_status_listener(buggy_listener)
    tx.send(status)
    with pytest.raises(TypeError, match="a bug in a status listener"):
        net.poll(0.0)
    assert len(calls) == 1 and sh.decode_errors == 1 and sh.status["state"] == "RUNNING"
    tx.shutdown()
    net.close()


def test_malformed_stream_frame_is_counted_and_a_block_listener_bug_propagates() -> None:
    msgs, _ = _frames(False, 3)
    tx, net = _bus_pair("stream-bug")
    stream = SensorStream(net, [SensorNode("s", NODE, False)], reorder_frames=0)
    bad = bytearray(msgs[0].data)
    bad[30] ^= 0x01
    tx.send(can.Message(arbitration_id=msgs[0].arbitration_id, data=bad, is_fd=True, is_extended_id=False))
    net.poll(0.0)
    assert stream.stats["s"].corrupt_frames == 1 and stream.stats["s"].frames == 0

    def buggy_listener(block: SampleBlock) -> None:
        block.no_such_field  # type: ignore[attr-defined]  # noqa: B018 - the bug under test

    stream.add_block_listener(buggy_listener)
    tx.send(msgs[0])
    with pytest.raises(AttributeError, match="no_such_field"):
        net.poll(0.0)
    assert stream.stats["s"].frames == 1 and stream.receive_errors == 0
    tx.shutdown()
    net.close()


def test_network_counts_a_protocol_error_a_handler_lets_through_and_propagates_others() -> None:
    from drivers.can.errors import ProtocolError

    tx, net = _bus_pair("handler")

    def lax(frames: list[can.Message], now: float) -> None:
        raise ProtocolError("frame 0x123: cannot decode")

    def buggy(frames: list[can.Message], now: float) -> None:
        raise NameError("name 'undefined' is not defined")

    net.subscribe([0x123], lax)
    tx.send(can.Message(arbitration_id=0x123, data=bytes(8), is_extended_id=False))
    assert net.poll(0.0) == 1
    assert net.handler_errors == 1 and net.last_handler_error == "ProtocolError: frame 0x123: cannot decode"
    net.subscribe([0x124], buggy)
    tx.send(can.Message(arbitration_id=0x124, data=bytes(8), is_extended_id=False))
    with pytest.raises(NameError):
        net.poll(0.0)
    assert net.handler_errors == 1
    tx.shutdown()
    net.close()
