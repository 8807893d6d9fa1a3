"""MCAP session recordings: round trips, the plain mcap reader, truncation, SIGKILL, other writers' files."""

from __future__ import annotations

import io
import json
import os
import signal
import struct
import subprocess
import sys
import textwrap
import threading
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import can
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from bench.errors import BenchError, RecordingError
from bench.recording import SessionRecorder, read_recording, summarize_mcap, verify_raw_frames
from drivers.samples import SampleBlock
from procedures.cli import main as cli_main

REPO = Path(__file__).resolve().parent.parent
SENSORS_META = [
    {"name": "base_x", "platform": "base", "position_m": [0.1, 0.0, 0.0], "orientation": np.eye(3).tolist(),
     "accel": True, "gyro": False, "sample_rate_hz": 1000.0},
    {"name": "pay_1", "platform": "payload", "position_m": [0.0, 0.1, 0.02],
     "orientation": [[0, 1, 0], [-1, 0, 0], [0, 0, 1]], "accel": True, "gyro": True, "sample_rate_hz": 1000.0},
]


# --------------------------------------------------------------------------- a toy stream protocol
# Frame id 0x300 + sensor index; data: u32 counter, f64 node time, then 3 or 6 float64 values.
SENSORS = ("base_x", "pay_1")


def encode_sample_frames(sensor: str, counter: np.ndarray, time_s: np.ndarray, accel: np.ndarray,
                         gyro: np.ndarray | None) -> list[can.Message]:
    idx = SENSORS.index(sensor)
    out = []
    for i in range(counter.size):
        vals = list(accel[i]) + ([] if gyro is None else list(gyro[i]))
        data = struct.pack(f"<Id{len(vals)}d", int(counter[i]), float(time_s[i]), *vals)
        out.append(can.Message(timestamp=float(time_s[i]), arbitration_id=0x300 + idx, data=data, is_fd=True,
                               bitrate_switch=True, is_extended_id=False, channel="vcan0"))
    return out


class ToyDecoder:
    """Frames → SampleBlocks per sensor, counting counter gaps as lost samples."""

    def __init__(self) -> None:
        self.next: dict[str, int] = {}

    def __call__(self, frames: Iterable[can.Message]) -> Iterator[SampleBlock]:
        for m in frames:
            if not 0x300 <= m.arbitration_id < 0x300 + len(SENSORS):
                continue
            sensor = SENSORS[m.arbitration_id - 0x300]
            n_vals = (len(m.data) - 12) // 8
            counter, t, *vals = struct.unpack(f"<Id{n_vals}d", bytes(m.data))
            lost = counter - self.next.get(sensor, counter)
            self.next[sensor] = counter + 1
            v = np.array(vals, dtype=float)
            yield SampleBlock(sensor=sensor, counter=np.array([counter], dtype=np.int64), time_s=np.array([t]),
                              accel=v[None, :3], gyro=v[None, 3:] if n_vals == 6 else None, lost_before=lost)


def merge(blocks: list[SampleBlock]) -> SampleBlock:
    return SampleBlock(sensor=blocks[0].sensor, counter=np.concatenate([b.counter for b in blocks]),
                       time_s=np.concatenate([b.time_s for b in blocks]),
                       accel=np.concatenate([b.accel for b in blocks]),
                       gyro=None if blocks[0].gyro is None else np.concatenate([b.gyro for b in blocks]),
                       lost_before=sum(b.lost_before for b in blocks))


def write_session(target, n_blocks: int = 20, per_block: int = 50, drop: set[int] | None = None,
                  **kwargs) -> dict[str, list[SampleBlock]]:
    """A session with the toy protocol; returns the blocks recorded per sensor."""
    rng = np.random.default_rng(4)
    decoder = ToyDecoder()
    recorded: dict[str, list[SampleBlock]] = {s: [] for s in SENSORS}
    meta = {"bench_config": "[bench]\nname = 'test'\n", "isolator": "[isolator]\n",
            "excitation": {"axis": "Tx", "kind": "sweep", "from_hz": 1.0, "to_hz": 100.0, "rate_oct_per_min": 2.0,
                           "amplitude": 0.5, "unit": "g"},
            "faults": [], "sim": {"formulation": "rigid-body"}, "sensors": SENSORS_META}
    with SessionRecorder(target, metadata=meta, attachments={"bench.toml": "[bench]\n", "isolator.toml": b"[x]\n"},
                         **kwargs) as rec:
        rec.write_command("shaker", 0.0, "start_sweep", {"axis": "Tx", "from_hz": 1.0})
        rec.write_event(0.0, "start", "sweep Tx 1–100 Hz")
        for b in range(n_blocks):
            frames: list[can.Message] = []
            for s_i, sensor in enumerate(SENSORS):
                c = np.arange(b * per_block, (b + 1) * per_block)
                t = c / 1000.0 + 1e-4 * s_i
                acc = rng.standard_normal((per_block, 3))
                gyr = rng.standard_normal((per_block, 3)) if sensor == "pay_1" else None
                frames += encode_sample_frames(sensor, c, t, acc, gyr)
            frames.sort(key=lambda m: m.timestamp)
            if drop:
                frames = [f for i, f in enumerate(frames) if (b * 1000 + i) not in drop]
            frames.append(can.Message(timestamp=b * 0.05, arbitration_id=0x1ABCDE, is_extended_id=True,
                                      is_remote_frame=True, dlc=4, data=b"", channel="vcan0"))
            frames.append(can.Message(timestamp=b * 0.05, arbitration_id=0x7, is_error_frame=True, data=b"\x01\x02",
                                      channel=None))
            rec.write_can_frames(frames)
            decoded: dict[str, list[SampleBlock]] = {}
            for blk in decoder(frames):
                decoded.setdefault(blk.sensor, []).append(blk)
            for sensor, blks in decoded.items():
                block = merge(blks)
                rec.write_samples(block)
                recorded[sensor].append(block)
            rec.write_status("shaker", b * 0.05, {"frequency_hz": 1.0 + b, "amplitude": 0.5, "axis": "Tx",
                                                  "state": "sweep"})
        rec.write_event(0.5, "abort", "heartbeat lost: shaker")
        rec.write_event(0.2, "note", "out of order on purpose")
    return recorded


def _frames_equal(a: can.Message, b: can.Message) -> bool:
    attrs = ("timestamp", "arbitration_id", "is_extended_id", "is_remote_frame", "is_error_frame", "is_fd",
             "bitrate_switch", "error_state_indicator", "is_rx", "dlc", "channel")
    return all(getattr(a, k) == getattr(b, k) for k in attrs) and bytes(a.data) == bytes(b.data)


# --------------------------------------------------------------------------- round trips
@pytest.mark.parametrize(("compression", "sample_encoding"),
                         [("zstd", "cdr"), ("lz4", "cdr"), ("none", "cdr"), ("zstd", "json")])
def test_round_trip_bytesio(compression, sample_encoding):
    buf = io.BytesIO()
    recorded = write_session(buf, compression=compression, chunk_size=8192, sample_encoding=sample_encoding)
    rec = read_recording(io.BytesIO(buf.getvalue()))
    assert not rec.truncated and rec.lost_bytes == 0
    enc = {c.topic: c.message_encoding for c in rec.summary.channels}
    assert enc["/sensors/pay_1"] == sample_encoding
    assert rec.metadata["isobench.kind"] == "bench-session"
    assert rec.excitation["axis"] == "Tx" and rec.excitation["rate_oct_per_min"] == 2.0
    assert json.loads(rec.metadata["sim"]) == {"formulation": "rigid-body"}
    assert rec.metadata["bench_config"].startswith("[bench]")
    assert rec.attachments == {"bench.toml": b"[bench]\n", "isolator.toml": b"[x]\n"}
    for sensor in SENSORS:
        s = rec.sensors[sensor]
        want = merge(recorded[sensor])
        assert np.array_equal(s.counter, want.counter) and np.array_equal(s.time_s, want.time_s)
        assert s.accel is not None and want.accel is not None and np.array_equal(s.accel, want.accel)
        assert (s.gyro is None) == (want.gyro is None)
        if want.gyro is not None:
            assert s.gyro is not None and np.array_equal(s.gyro, want.gyro)
        assert s.lost == 0 and s.sample_rate_hz == 1000.0 and s.blocks == 20
    p = rec.sensors["pay_1"]
    assert p.platform == "payload" and np.allclose(p.position_m, [0, 0.1, 0.02])
    assert np.array_equal(p.orientation, np.array([[0, 1, 0], [-1, 0, 0], [0, 0, 1]]))
    st = rec.status("shaker")
    assert np.array_equal(st["frequency_hz"], 1.0 + np.arange(20)) and np.allclose(st["time_s"], np.arange(20) * 0.05)
    assert list(st["state"]) == ["sweep"] * 20
    assert [e.kind for e in rec.events] == ["start", "note", "abort"]
    assert rec.commands[0].name == "start_sweep" and rec.commands[0].fields["from_hz"] == 1.0
    with pytest.raises(RecordingError, match="stage"):
        rec.status("stage")


def test_raw_frames_lossless(tmp_path):
    path = tmp_path / "run.mcap"
    buf = io.BytesIO()
    write_session(buf)
    write_session(path)
    for source in (io.BytesIO(buf.getvalue()), path):
        frames = list(read_recording(source).raw_frames())
        assert len(frames) == 20 * (2 * 50 + 2)
        remote = [f for f in frames if f.is_remote_frame]
        assert len(remote) == 20 and remote[0].dlc == 4 and remote[0].is_extended_id and remote[0].data == b""
        err = [f for f in frames if f.is_error_frame]
        assert err[0].channel is None and bytes(err[0].data) == b"\x01\x02"
        fd = [f for f in frames if f.is_fd]
        assert fd[0].bitrate_switch and fd[0].channel == "vcan0"
        assert {len(f.data) for f in fd} == {12 + 24, 12 + 48}
    # bit-exact against what was written
    rng_frames = []
    with SessionRecorder(tmp_path / "f.mcap") as rec:
        for i in range(300):
            m = can.Message(timestamp=i * 1.234567891e-4, arbitration_id=(i * 7919) & 0x1FFFFFFF,
                            is_extended_id=bool(i % 2), is_fd=bool(i % 3), bitrate_switch=bool(i % 3 == 1),
                            error_state_indicator=bool(i % 5 == 0), is_rx=bool(i % 4), channel=f"can{i % 3}",
                            data=bytes((i + j) & 0xFF for j in range(i % 9 if i % 3 == 0 else min(64, i % 65))))
            rng_frames.append(m)
        rec.write_can_frames(rng_frames[:100])
        rec.write_can_frames(rng_frames[100:])
    back = list(read_recording(tmp_path / "f.mcap").raw_frames())
    assert len(back) == 300 and all(_frames_equal(a, b) for a, b in zip(rng_frames, back, strict=True))


def test_decoding_raw_frames_again_gives_the_blocks(tmp_path):
    path = tmp_path / "run.mcap"
    write_session(path, drop={3, 4, 5, 1000 + 17})
    rec = read_recording(path)
    check = verify_raw_frames(rec, ToyDecoder())
    assert check.ok, check.mismatches
    assert check.frames == rec.frame_count
    assert check.samples["base_x"] + check.samples["pay_1"] == sum(s.counter.size for s in rec.sensors.values())
    assert sum(s.lost for s in rec.sensors.values()) == 4
    assert sum(s.gaps for s in rec.sensors.values()) >= 2
    # a recorded block that the frames do not support is caught
    blocks = rec.sample_blocks("base_x")
    assert blocks[2].accel is not None
    blocks[2] = SampleBlock(blocks[2].sensor, blocks[2].counter, blocks[2].time_s, blocks[2].accel * 1.0000001,
                            None, blocks[2].lost_before)
    rec._blocks["base_x"] = blocks
    bad = verify_raw_frames(rec, ToyDecoder())
    assert not bad.ok and any("base_x: accel differs" in m for m in bad.mismatches)


# --------------------------------------------------------------------------- other readers
def test_plain_mcap_reader_opens_our_files(tmp_path):
    path = tmp_path / "run.mcap"
    write_session(path)
    ours = summarize_mcap(path)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == ours.messages
        assert summary.statistics.chunk_count == ours.extent.chunks
        topics = {ch.topic for ch in summary.channels.values()}
        assert {"/can/frames", "/sensors/base_x", "/sensors/pay_1", "/status/shaker", "/events"} <= topics
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert meta["isobench"]["isobench.kind"] == "bench-session"
        assert {a.name for a in reader.iter_attachments()} == {"bench.toml", "isolator.toml"}
        checked = 0
        for schema, channel, message in reader.iter_messages():
            assert schema is not None
            if channel.message_encoding == "json":
                assert schema.encoding == "jsonschema"
                props = json.loads(schema.data)["properties"]
                body = json.loads(message.data)
                for k, v in body.items():  # numbers are JSON numbers, as the schema says
                    if props.get(k, {}).get("type") == "number":
                        assert isinstance(v, int | float)
            else:
                assert channel.message_encoding == "cdr" and schema.encoding == "ros2msg"
                fields = _parse_cdr_by_schema(schema.data.decode(), message.data)
                if channel.topic.startswith("/sensors/"):
                    n = len(fields["counter"])
                    assert len(fields["time_s"]) == n and len(fields["accel_x"]) == n and fields["has_accel"]
                    assert fields["sensor"] == channel.topic.split("/")[-1]
                else:
                    assert len(fields["data"]) == 64 * len(fields["timestamp"])
                checked += 1
        assert checked > 40


def _parse_cdr_by_schema(schema: str, data: bytes) -> dict[str, Any]:
    """Independent XCDR1 little-endian parse driven by the ros2msg text (as Foxglove does)."""
    assert data[:4] == b"\x00\x01\x00\x00"
    body = data[4:]
    off = 0
    sizes = {"float64": ("d", 8), "int64": ("q", 8), "uint32": ("I", 4), "uint8": ("B", 1), "bool": ("?", 1)}

    def align(n: int) -> None:
        nonlocal off
        off += (-off) % n

    def prim(t: str) -> Any:
        nonlocal off
        code, n = sizes[t]
        align(n)
        (v,) = struct.unpack_from("<" + code, body, off)
        off += n
        return v

    def string() -> str:
        nonlocal off
        n = int(prim("uint32"))
        s = body[off:off + n - 1].decode()
        off += n
        return s

    out: dict[str, Any] = {}
    for line in schema.splitlines():
        line = line.split("#")[0].strip()
        if not line:
            continue
        typ, name = line.split()
        if typ.endswith("[]"):
            count = int(prim("uint32"))
            base = typ[:-2]
            out[name] = [string() if base == "string" else prim(base) for _ in range(count)]
        else:
            out[name] = string() if typ == "string" else prim(typ)
    assert off == len(body), "trailing bytes"
    return out


# --------------------------------------------------------------------------- truncation and kills
def test_every_truncation_reads_a_prefix(tmp_path):
    buf = io.BytesIO()
    write_session(buf, n_blocks=30, chunk_size=4096)
    data = buf.getvalue()
    full = read_recording(io.BytesIO(data))
    # end of the records before the first chunk (header, metadata, attachments): a cut there is unreadable
    pos, first_chunk = 8, None
    while first_chunk is None:
        opcode, length = struct.unpack_from("<BQ", data, pos)
        if opcode == 0x06:  # chunk
            first_chunk = pos
        pos += 9 + length
    previous = -1
    cuts = list(range(8, first_chunk + 200, 37)) + list(range(first_chunk, len(data), max(1, len(data) // 97)))
    for cut in cuts + [len(data) - 1]:
        try:
            rec = read_recording(io.BytesIO(data[:cut]))
        except RecordingError as exc:
            assert cut <= first_chunk, (cut, exc)  # only a cut before the first chunk is unreadable
            assert "\n" not in str(exc) and ("truncated" in str(exc) or "header" in str(exc)), str(exc)
            continue
        assert rec.truncated and rec.lost_bytes >= 0
        n = rec.sensors["base_x"].counter.size
        assert np.array_equal(rec.sensors["base_x"].counter, full.sensors["base_x"].counter[:n])
        acc, acc_full = rec.sensors["base_x"].accel, full.sensors["base_x"].accel
        assert acc is not None and acc_full is not None and np.array_equal(acc, acc_full[:n])
        assert n >= previous
        previous = n
    assert previous > 0


def test_flush_makes_data_durable_while_recording(tmp_path):
    path = tmp_path / "live.mcap"
    rec = SessionRecorder(path, metadata={"sensors": SENSORS_META}, chunk_size=1 << 20, max_chunk_age_s=None)
    c = np.arange(100)
    rec.write_samples(SampleBlock("base_x", c, c / 1e3, np.ones((100, 3)), None))
    assert read_recording(path).sensors["base_x"].counter.size == 0  # still in the open chunk
    rec.flush()
    live = read_recording(path)
    assert live.truncated and np.array_equal(live.sensors["base_x"].counter, c)
    rec.close()
    rec.close()  # idempotent
    assert not read_recording(path).truncated
    with pytest.raises(RecordingError, match="closed"):
        rec.write_event(0.0, "x", "y")


CHILD = textwrap.dedent("""
    import os, sys
    import can
    import numpy as np
    from bench.recording import SessionRecorder
    from drivers.samples import SampleBlock
    rec = SessionRecorder(sys.argv[1], metadata={"sensors": []}, chunk_size=16384, fsync="never")
    k = 0
    while True:
        c = np.arange(k * 100, (k + 1) * 100)
        rec.write_samples(SampleBlock("b1", c, c / 1000.0, np.column_stack([c, -c, 2 * c]).astype(float), None))
        rec.write_can_frames([can.Message(timestamp=i / 1e4, arbitration_id=i % 2048,
                                          data=(i % 2**32).to_bytes(4, "little"))
                              for i in range(k * 50, (k + 1) * 50)])
        k += 1
        if k % 25 == 0:
            rec.flush()
            print(k * 100, os.path.getsize(sys.argv[1]), flush=True)
""")


def test_sigkill_mid_write_leaves_a_readable_file(tmp_path):
    path = tmp_path / "killed.mcap"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(path)], stdout=subprocess.PIPE, env=env, text=True)
    guard = threading.Timer(60.0, proc.kill)  # never hang the suite
    guard.start()
    try:
        lines = [proc.stdout.readline() for _ in range(4)]  # type: ignore[union-attr]
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        guard.cancel()
    assert proc.returncode == -signal.SIGKILL
    flushed, size_at_flush = (int(x) for x in lines[-1].split())
    rec = read_recording(path)
    assert rec.truncated
    assert rec.summary.extent.complete_end >= size_at_flush  # every chunk completed before the kill
    s = rec.sensors["b1"]
    assert s.counter.size >= flushed
    assert np.array_equal(s.counter, np.arange(s.counter.size))
    assert s.accel is not None
    assert np.array_equal(s.accel, np.column_stack([s.counter, -s.counter, 2 * s.counter]).astype(float))
    frames = list(rec.raw_frames())
    assert len(frames) >= flushed // 2
    assert all(int.from_bytes(f.data, "little") == i for i, f in enumerate(frames))


# --------------------------------------------------------------------------- foreign and bad files
def test_other_writers_files(shared_data):
    files = sorted((shared_data / "mcap").glob("*.mcap"))
    assert len(files) >= 5
    for path in files:
        s = summarize_mcap(path)
        assert not s.is_isobench
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
        assert summary is not None and summary.statistics is not None
        stats = summary.statistics
        assert s.messages == stats.message_count
        counts = {c.topic: c.messages for c in s.channels}
        assert sum(counts.values()) == stats.message_count
        with pytest.raises(RecordingError, match="not an isobench recording"):
            read_recording(path)
    wrong = summarize_mcap(shared_data / "mcap" / "wrong_rmw_test_0.mcap")
    assert {c.message_encoding for c in wrong.channels} == {"wrong_format"}
    assert summarize_mcap(shared_data / "mcap" / "topics_and_services.mcap").metadata.get("rosbag2")
    assert {k for p in files for k in summarize_mcap(p).chunk_compressions} == {"", "zstd"}


@pytest.mark.parametrize("content", [b"", b"\x89MCA", b"hello world, not mcap at all" * 10,
                                     b"\x89MCAP0\r\n" + b"\xff" * 5])
def test_garbage_is_a_one_line_error(tmp_path, content):
    path = tmp_path / "bad.mcap"
    path.write_bytes(content)
    with pytest.raises(RecordingError) as info:
        read_recording(path)
    assert "\n" not in str(info.value) and str(path) in str(info.value)
    assert isinstance(info.value, BenchError)


def test_corrupt_chunk_is_reported(tmp_path):
    buf = io.BytesIO()
    write_session(buf, chunk_size=4096, compression="none")
    intact = read_recording(io.BytesIO(buf.getvalue()))
    data = bytearray(buf.getvalue())
    data[len(data) // 3] ^= 0xFF  # inside some chunk: its CRC no longer matches
    rec = read_recording(io.BytesIO(bytes(data)))  # skipped, the rest read (tests/test_damaged_recordings.py)
    assert rec.quality.corrupt_chunks == 1 and "CRC mismatch" in rec.quality.damage[0].reason
    assert rec.summary.extent.chunks == intact.summary.extent.chunks - 1


# --------------------------------------------------------------------------- record info
def test_record_info_cli(tmp_path, capsys, shared_data):
    path = tmp_path / "run.mcap"
    write_session(path, drop={7})
    assert cli_main(["record", "info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "isobench recording" in out and "/sensors/pay_1" in out and "heartbeat lost" in out
    assert "bench_config" in out and "bench.toml" in out
    assert cli_main(["record", "info", str(path), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    sensors = {s["name"]: s for s in d["sensors"]}
    assert sensors["base_x"]["sample_rate_hz"] == 1000.0 and sum(s["lost_samples"] for s in d["sensors"]) == 1
    assert {c["topic"]: c["messages"] for c in d["channels"]}["/status/shaker"] == 20
    assert d["raw_frames"] == 20 * 102 - 1 and not d["truncated"]
    # other writers: summarised, plainly not isobench, exit 0
    assert cli_main(["record", "info", str(shared_data / "mcap" / "wrong_rmw_test_0.mcap")]) == 0
    out = capsys.readouterr().out
    assert "not an isobench recording" in out and "wrong_format" in out
    # truncated: summary, then a one-line error and exit 2
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size * 2 // 3])
    assert cli_main(["record", "info", str(cut)]) == 2
    cap = capsys.readouterr()
    assert "TRUNCATED" in cap.out and cap.err.count("\n") == 1 and "truncated" in cap.err
    # garbage: one line, exit 2, no traceback
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x00" * 100)
    assert cli_main(["record", "info", str(bad)]) == 2
    cap = capsys.readouterr()
    assert cap.err.startswith("isobench: error:") and cap.err.count("\n") == 1 and "Traceback" not in cap.err
    assert cli_main(["record", "info", str(tmp_path / "missing.mcap")]) == 2
    assert "missing.mcap" in capsys.readouterr().err


def test_sample_block_encoding_is_plain_cdr():
    """The fast SampleBlock encoder writes exactly what a field-by-field CDR writer writes."""
    from bench.recording.cdr import CdrWriter
    from bench.recording.schemas import decode_samples, encode_samples

    rng = np.random.default_rng(5)
    for name in ("a", "ab", "abc", "abcd", "payload_1", "x" * 13):
        for n in (0, 1, 7, 64):
            for has_a, has_g in ((True, False), (False, True), (True, True)):
                block = SampleBlock(name, np.arange(n, dtype=np.int64) + 9, rng.random(n),
                                    rng.random((n, 3)) if has_a else None, rng.random((n, 3)) if has_g else None, 2)
                w = CdrWriter()
                w.string(name)
                w.uint32(2)
                w.sequence(block.counter, "<i8")
                w.sequence(block.time_s, "<f8")
                for arr in (block.accel, block.gyro):
                    for axis in range(3):
                        w.sequence(np.zeros(0) if arr is None else arr[:, axis], "<f8")
                w.boolean(has_a)
                w.boolean(has_g)
                assert encode_samples(block) == w.bytes(), (name, n, has_a, has_g)
                back = decode_samples(encode_samples(block))
                assert np.array_equal(back.counter, block.counter) and back.lost_before == 2
                assert (back.gyro is None) == (not has_g)


_frame = st.builds(
    lambda ts, ext, ident, fd, brs, esi, rx, rtr, err, data, ch: can.Message(
        timestamp=ts, is_extended_id=ext, arbitration_id=ident if ext else ident & 0x7FF, is_fd=fd,
        bitrate_switch=brs and fd, error_state_indicator=esi and fd, is_rx=rx, is_remote_frame=rtr and not fd,
        is_error_frame=err, dlc=len(data) if not (rtr and not fd) else min(len(data), 8),
        data=b"" if (rtr and not fd) else data, channel=ch, check=False),
    st.floats(min_value=0, max_value=1e6, allow_nan=False), st.booleans(), st.integers(0, 0x1FFFFFFF),
    st.booleans(), st.booleans(), st.booleans(), st.booleans(), st.booleans(), st.booleans(),
    st.binary(max_size=64), st.sampled_from([None, "vcan0", "can1", 3]))


@settings(max_examples=60, deadline=None)
@given(st.lists(_frame, min_size=1, max_size=40))
def test_frame_batches_round_trip_any_frames(frames):
    from bench.recording.schemas import decode_frames, encode_frames

    back = decode_frames(encode_frames(frames))
    assert len(back) == len(frames)
    for a, b in zip(frames, back, strict=True):
        want_channel = None if a.channel is None else str(a.channel)  # channels are stored as text
        assert b.channel == want_channel
        b.channel = a.channel
        assert _frames_equal(a, b)


def test_drive_status_times_follow_the_drive_clock_not_the_arrival() -> None:
    """A bridge delays status frames by 0–150 ms; the drive's own clock, lowered onto the earliest, gives bench time."""
    from bench.recording.analysis import device_clock_times
    from bench.recording.clock_sync import CLOCK_WRAP_S

    rng = np.random.default_rng(3)
    sent_bench = np.arange(0.0, 12.0, 0.02)                       # sent every 20 ms of bench time
    device = (CLOCK_WRAP_S - 4.0) + sent_bench * (1 + 30e-6)  # the drive's clock: 30 ppm fast, wraps at 4 s
    device_wrapped = np.mod(device, CLOCK_WRAP_S)
    delay = rng.exponential(0.03, sent_bench.size)
    delay[::50] = 0.0                                              # now and then a frame goes straight through
    delay[100:110] += 0.15                                         # a stall
    arrived = sent_bench + delay
    t = device_clock_times(arrived, device_wrapped)
    assert np.max(np.abs(t - sent_bench)) < 2e-4
    assert np.all(np.diff(t) > 0)
    # unusable clocks leave the arrival times alone
    assert np.array_equal(device_clock_times(arrived, np.zeros_like(arrived)), arrived)
    assert np.array_equal(device_clock_times(arrived[:1], device_wrapped[:1]), arrived[:1])
