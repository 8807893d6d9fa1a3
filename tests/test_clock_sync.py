"""Device clocks tied together by their answers to the host heartbeat broadcast (``*_SYNC`` frames).

The truth of every check is set in the test: clock rates and offsets chosen here (synthetic answers,
encoded with cantools from the DBC), or the bench file's ``clock_ppm`` of each simulated node.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import can
import cantools
import numpy as np
import pytest

from bench.recording import read_recording
from bench.recording.analysis import clock_maps, device_clock_times
from bench.recording.clock_sync import (
    SyncReplies,
    clock_relation,
    heartbeat_indices,
    on_frames_unwrapping,
    sync_replies,
    wrap_shift,
)
from bench.sim.devices.device import SYNC_EVERY

ROOT = Path(__file__).resolve().parent.parent
DBC = ROOT / "drivers" / "can" / "isobench.dbc"
SIM_BENCH = ROOT / "procedures" / "benches" / "sim.toml"
PERIOD_S = 0.05


def _dbc() -> cantools.database.can.Database:
    db = cantools.database.load_file(DBC)
    assert isinstance(db, cantools.database.can.Database)
    return db


def _answers(db: cantools.database.can.Database, name: str, beats_s: np.ndarray, counters: np.ndarray,
             clock: tuple[float, float], delay_s: np.ndarray) -> list[can.Message]:
    """``name`` frames answering heartbeats received at ``beats_s`` by a device whose clock reads
    offset + rate · t, recorded after ``delay_s``."""
    msg = db.get_message_by_name(name)
    offset, rate = clock
    out = []
    for t, c, d in zip(beats_s, counters, delay_s, strict=True):
        us = (offset + rate * t) * 1e6
        whole = int(np.floor(us))
        out.append(can.Message(arbitration_id=msg.frame_id, is_extended_id=False, timestamp=float(t + d),
                               data=msg.encode({"HostCounter": int(c), "Timestamp": whole & 0xFFFFFFFF,
                                                "TimestampFraction": min(round((us - whole) * 65536), 65535) / 65536})))
    return out


def test_heartbeat_counters_unwrap_across_their_8_bit_wrap() -> None:
    c = np.array([250, 255, 4, 9, 254, 3])
    assert heartbeat_indices(c).tolist() == [250, 255, 260, 265, 510, 515]


def test_two_clocks_are_related_exactly_whatever_the_transport_delays() -> None:
    """Answers delayed by a wandering 25-80 ms (a relay on a busy computer), some lost, one device joining
    late and its 32-bit µs clock wrapping: the relation between the clocks is exact to the stamps' resolution."""
    db = _dbc()
    rng = np.random.default_rng(3)
    n = 1200                                          # 60 s of heartbeats: the counter wraps four times
    beats = 2.0 + PERIOD_S * np.arange(n) + rng.normal(0, 2e-3, n)   # host jitter: same for both devices
    counters = np.arange(n) % 256
    sel = counters % SYNC_EVERY == 0
    wander = 0.025 + 0.055 * (0.5 + 0.5 * np.sin(np.arange(n) / 37.0))          # slow wander of the floor
    ref_clock = (12.0, 1.0 + 20e-6)
    dev_clock = (4294.0, 1.0 - 30e-6)                 # 4294 s: wraps 2³² µs (4294.97 s) after ~1 s
    ref_delay = wander + rng.exponential(0.01, n)
    dev_delay = wander[::-1] + rng.exponential(0.01, n)
    keep_ref = sel & (rng.random(n) > 0.1)
    keep_dev = sel & (rng.random(n) > 0.1) & (np.arange(n) > 300)  # joins 15 s late
    frames = (_answers(db, "SENSOR_SYNC_1", beats[keep_ref], counters[keep_ref], ref_clock, ref_delay[keep_ref])
              + _answers(db, "SENSOR_SYNC_3", beats[keep_dev], counters[keep_dev], dev_clock, dev_delay[keep_dev]))
    frames.sort(key=lambda m: m.timestamp)
    ids = {db.get_message_by_name("SENSOR_SYNC_1").frame_id: "ref",
           db.get_message_by_name("SENSOR_SYNC_3").frame_id: "dev"}
    replies = sync_replies(frames, ids)
    assert set(replies) == {"ref", "dev"}
    assert replies["ref"].counter.size == np.count_nonzero(keep_ref)
    rel = clock_relation(replies["dev"], replies["ref"])
    assert rel is not None
    c, e = rel
    # truth: ref = r0 + r1 t, dev = d0 + d1 t  ⇒  ref = r0 + r1 (dev − d0) / d1 (dev unwrapped as recorded)
    r0, r1 = ref_clock
    d0, d1 = dev_clock
    t = beats[keep_dev]
    dev_s = replies["dev"].device_s
    truth = r0 + r1 * t
    assert e == pytest.approx(r1 / d1, abs=1e-9)
    assert np.max(np.abs(c + e * dev_s - truth)) < 1e-9
    # the arrival times alone (what a lower envelope would use) are tens of ms off each other
    assert np.ptp(replies["dev"].arrival_s - t) > 0.04


def test_an_answer_matched_to_the_wrong_heartbeat_is_left_out() -> None:
    t = PERIOD_S * SYNC_EVERY * np.arange(40)
    counters = (SYNC_EVERY * np.arange(40)) % 256
    ref = SyncReplies(counters, 100.0 + t, t + 0.03)
    dev_s = 7.0 + t * (1 + 1e-5)
    dev_s[17] += 0.25                                   # a garbled stamp
    dev = SyncReplies(counters, dev_s, t + 0.05)
    c, e = clock_relation(dev, ref) or (np.nan, np.nan)
    assert e == pytest.approx(1 / (1 + 1e-5), abs=1e-9)
    assert c + e * 7.0 == pytest.approx(100.0, abs=1e-6)


def test_too_few_shared_heartbeats_give_no_relation() -> None:
    t = np.array([0.0, 0.25])
    ref = SyncReplies(np.array([0, 5]), t, t)
    assert clock_relation(SyncReplies(np.array([0, 5]), t + 1, t), ref) is None
    assert clock_relation(SyncReplies(np.array([10, 15]), t + 1, t + 0.5), ref) is None


@pytest.mark.slow
def test_simulated_devices_answer_heartbeats_on_their_own_clocks(tmp_path: Path) -> None:
    """A simulated sweep: every node and drive answers each fifth host heartbeat, and the node clocks
    mapped through those answers run at the rates the bench file gives them (``clock_ppm``)."""
    from procedures.cli import main

    out = tmp_path / "tz.mcap"
    assert main(["bench", "sweep", "--sim", "--axis", "Tz", "--from", "4", "--to", "8", "--rate", "20",
                 "--amplitude", "1mm", "--quiet", "-o", str(out)]) == 0
    rec = read_recording(out)
    db = _dbc()
    names = {db.get_message_by_name(n).frame_id: n for n in ("SHAKER_SYNC", "STAGE_SYNC")}
    cfg = tomllib.loads(SIM_BENCH.read_text(encoding="utf-8"))
    for s in cfg["sensors"]:
        names[db.get_message_by_name(f"SENSOR_SYNC_{s['node']}").frame_id] = s["name"]
    replies = sync_replies(rec.raw_frames(), names)
    assert set(replies) == {"SHAKER_SYNC", "STAGE_SYNC", *(s["name"] for s in cfg["sensors"])}
    for r in replies.values():
        # the virtual clock's host sends a heartbeat per poll step (0.25 s here): an answer every 1.25 s
        assert r.counter.size >= 3 and np.all(r.counter % SYNC_EVERY == 0)
    maps = clock_maps(rec)
    assert set(maps.synchronised) == {s["name"] for s in cfg["sensors"]} | {"shaker", "stage"}
    ppm = {s["name"]: float(s.get("clock_ppm", 0.0)) for s in cfg["sensors"]}
    ref = next(iter(ppm))
    a_r, b_r = maps.sensors[ref]
    # the answers carry stamps of 1/65536 µs: over the span they cover, a rate is known to that / span
    span = min(float(np.ptp(r.device_s)) for r in replies.values())
    rate_tol = 1e-10 / span
    for name, p in ppm.items():
        a, b = maps.sensors[name]
        # node clock = t (1 + ppm·1e-6) from bench time 0: bench = node / (1 + ppm·1e-6)
        assert b / b_r == pytest.approx((1 + ppm[ref] * 1e-6) / (1 + p * 1e-6), abs=rate_tol), name
        assert a - a_r == pytest.approx(0.0, abs=1e-9 + rate_tol * 10), name
    for drive in ("shaker", "stage"):        # drive status clocks read bench time
        a, b = maps.drives[drive]
        assert b / b_r == pytest.approx(1 + ppm[ref] * 1e-6, abs=rate_tol), drive
        assert a - a_r == pytest.approx(0, abs=1e-9 + rate_tol * 10), drive


WRAP_S = 2.0**32 * 1e-6  # the devices' 32-bit µs clock


def test_wrap_shift_puts_a_sequence_on_the_other_unwrapping() -> None:
    rng = np.random.default_rng(3)
    clock = 100.0 + np.sort(rng.uniform(0, 60, 200))       # one device's clock (s)
    delay = rng.uniform(0.0, 0.08, clock.size)              # transport delays of the other sequence's frames
    for wraps in (-2, -1, 0, 1):
        assert wrap_shift(clock + wraps * WRAP_S, clock + delay) == -wraps * WRAP_S
    assert wrap_shift(np.array([]), np.array([])) == 0.0


def test_drive_stamps_unwrapped_after_the_wrap_map_onto_the_answers_line() -> None:
    """The drive's answers begin just before its clock wraps, its status frames just after: each unwrapped on its
    own, the status stamps are 2³² µs below the clock the answers' line maps.  The bench times come out right."""
    a, b = 3.0, 1.0 + 25e-6                                  # bench = a + b · clock, the clock of the answers
    clock = WRAP_S + 0.02 + np.arange(0, 5.0, 0.02)          # the status frames, all after the wrap
    bench = a + b * clock
    stamps = np.floor(clock * 1e6) % 2**32 * 1e-6            # as the frames carry them: 32-bit µs
    arrival = bench + np.random.default_rng(4).uniform(0.001, 0.03, clock.size)
    got = device_clock_times(arrival, stamps, (a, b))
    assert np.max(np.abs(got - bench)) < 2e-6               # the µs truncation, not 71.6 minutes


def test_node_answers_before_the_wrap_join_its_frames_after_it() -> None:
    """A node's first heartbeat answer comes just before its clock wraps, its first streaming frame just after:
    each unwrapped on its own, the answers read 2³² µs above the frames; on the frames' unwrapping they agree."""
    t = np.arange(0.0, 3.0, 0.008)                           # bench time of the frames' last samples
    clock = t + 2e-3                                          # the node clock, unwrapped from the first frame
    arrival = t + np.random.default_rng(5).uniform(0.001, 0.05, t.size)
    t_answer = np.arange(0.0, 3.0, 0.25)
    answers = SyncReplies(np.arange(t_answer.size) * 5 % 256, t_answer + 2e-3 + WRAP_S, t_answer + 0.004)
    aligned = on_frames_unwrapping(answers, clock, arrival)
    assert np.allclose(aligned.device_s, t_answer + 2e-3, atol=1e-9)
    assert on_frames_unwrapping(aligned, clock, arrival).device_s.tolist() == aligned.device_s.tolist()
