"""Channels, schemas and message codecs of an isobench recording.

Topics
------
``/can/frames``
    Raw CAN / CAN FD frames in bus order, batched (schema ``isobench_msgs/msg/CanFrameBatch``, CDR).
``/sensors/<name>``
    Decoded sample blocks of one sensor node (``isobench_msgs/msg/SampleBlock``, CDR).
``/status/<device>``, ``/commands/<device>``, ``/events``
    JSON messages with a JSON schema (``jsonschema``), numeric fields as numbers.

The binary channels use ROS 2 message definitions (schema encoding ``ros2msg``, message encoding
``cdr``), which Foxglove decodes and plots, and which carry whole numpy arrays losslessly at memory
speed (JSON text would cost ~0.4 µs per number, too slow for a saturated bus).  Sample blocks can also
be written as JSON with a JSON schema (``SessionRecorder(..., sample_encoding="json")``), the same
fields, floats in their shortest exact repr; the reader takes either.

In Foxglove, a sensor's time series is the Plot panel with the x axis set to "path (accumulated)":
x ``/sensors/<name>.time_s[:]``, y ``/sensors/<name>.accel_x[:]`` (and so on).
"""

from __future__ import annotations

import json
import struct
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from bench.recording.cdr import HEADER, CdrReader, CdrWriter
from drivers.samples import SampleBlock

if TYPE_CHECKING:
    import can  # imported where frames are decoded: python-can costs ~0.1 s to import

FRAMES_TOPIC = "/can/frames"
SENSOR_PREFIX = "/sensors/"
STATUS_PREFIX = "/status/"
COMMAND_PREFIX = "/commands/"
EVENTS_TOPIC = "/events"

FRAME_SCHEMA_NAME = "isobench_msgs/msg/CanFrameBatch"
SAMPLE_SCHEMA_NAME = "isobench_msgs/msg/SampleBlock"
SAMPLE_JSON_SCHEMA_NAME = "isobench.SampleBlock"
METADATA_NAME = "isobench"
KIND_KEY = "isobench.kind"
FORMAT_KEY = "isobench.format"
FORMAT_VERSION = "1"

FRAME_SCHEMA = """\
# Raw CAN / CAN FD frames in bus order, lossless (one entry per frame in every array).
float64[] timestamp      # python-can Message.timestamp (s, bench time)
uint32[] arbitration_id
uint8[] flags            # bit 0 extended id, 1 remote, 2 error, 3 CAN FD, 4 bit-rate switch, 5 ESI, 6 received
uint8[] dlc              # python-can Message.dlc
uint8[] length           # data bytes used
uint8[] data             # 64 bytes per frame, zero padded
string[] channels        # bus channel names used in this batch
uint8[] channel_index    # per frame, index into channels
"""

SAMPLE_SCHEMA = """\
# Consecutive samples of one sensor node, decoded from its streaming frames.
string sensor
uint32 lost_before       # samples missing before this block (counter gap), never interpolated
int64[] counter          # unwrapped sample counter
float64[] time_s         # node clock (s)
float64[] accel_x        # specific force along the sensor axes (m/s^2); empty without accelerometer
float64[] accel_y
float64[] accel_z
float64[] gyro_x         # angular rate about the sensor axes (rad/s); empty without gyro
float64[] gyro_y
float64[] gyro_z
bool has_accel
bool has_gyro
"""

FRAME_DATA_BYTES = 64
_FRAME_HEAD = np.dtype([("t", "<f8"), ("id", "<u4"), ("flags", "u1"), ("dlc", "u1")])

def json_schema(title: str, example: dict[str, Any]) -> bytes:
    """A JSON schema (draft 2020-12) describing ``example``'s fields by type (numbers stay numbers)."""

    def kind(v: Any) -> dict[str, Any]:
        if isinstance(v, bool):
            return {"type": "boolean"}
        if isinstance(v, int | float):
            return {"type": "number"}
        if isinstance(v, str):
            return {"type": "string"}
        if isinstance(v, dict):
            return {"type": "object", "properties": {k: kind(x) for k, x in v.items()}}
        if isinstance(v, list | tuple):
            return {"type": "array", "items": kind(v[0]) if v else {}}
        return {}

    schema = {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title, "type": "object",
              "properties": {k: kind(v) for k, v in example.items()}, "additionalProperties": True}
    return json.dumps(schema).encode()


def to_jsonable(value: Any) -> Any:
    """numpy scalars / arrays → plain Python for JSON."""
    if isinstance(value, float | int | str | bool) or value is None:
        return value
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_jsonable(v) for v in value]
    return value


# ---------------------------------------------------------------------------------------- frames
def encode_frames(messages: Sequence[can.Message]) -> bytes:
    """Pack frames into one ``CanFrameBatch`` CDR message.

    Lossless for timestamp, arbitration id, every flag (extended, remote, error, FD, BRS, ESI, rx),
    dlc and data; the bus channel is kept as text (an integer channel 3 comes back as ``"3"``).
    """
    n = len(messages)
    head = np.array([(m.timestamp, m.arbitration_id,
                      m.is_extended_id | m.is_remote_frame << 1 | m.is_error_frame << 2 | m.is_fd << 3
                      | m.bitrate_switch << 4 | m.error_state_indicator << 5 | m.is_rx << 6, m.dlc)
                     for m in messages], dtype=_FRAME_HEAD)
    ts, ids, flags, dlc = head["t"], head["id"], head["flags"], head["dlc"]
    datas = [bytes(m.data or b"") for m in messages]
    length = np.fromiter(map(len, datas), dtype=np.uint8, count=n)
    data = b"".join([d.ljust(FRAME_DATA_BYTES, b"\x00") for d in datas])
    names: list[str] = []
    index = np.zeros(n, dtype=np.uint8)
    lookup: dict[str, int] = {}
    for i, m in enumerate(messages):
        ch = "" if m.channel is None else str(m.channel)
        j = lookup.get(ch)
        if j is None:
            j = lookup[ch] = len(names)
            names.append(ch)
        if j:
            index[i] = j
    w = CdrWriter()
    w.sequence(ts, "<f8")
    w.sequence(ids, "<u4")
    w.sequence(flags, "u1")
    w.sequence(dlc, "u1")
    w.sequence(length, "u1")
    w.sequence(np.frombuffer(data, dtype=np.uint8), "u1")
    w.string_sequence(names)
    w.sequence(index, "u1")
    return w.bytes()


def decode_frame_arrays(payload: bytes) -> dict[str, Any]:
    """``CanFrameBatch`` → arrays: timestamp, arbitration_id, flags, dlc, length, data (n, 64), channels…"""
    r = CdrReader(payload)
    out: dict[str, Any] = {"timestamp": r.sequence("<f8"), "arbitration_id": r.sequence("<u4"),
                           "flags": r.sequence("u1"), "dlc": r.sequence("u1"), "length": r.sequence("u1")}
    n = out["timestamp"].size
    data = r.sequence("u1")
    if data.size != n * FRAME_DATA_BYTES or any(out[k].size != n for k in ("arbitration_id", "flags", "dlc", "length")):
        raise ValueError("inconsistent CanFrameBatch arrays")
    out["data"] = data.reshape(n, FRAME_DATA_BYTES)
    out["channels"] = r.string_sequence()
    out["channel_index"] = r.sequence("u1")
    return out


def decode_frames(payload: bytes) -> list[can.Message]:
    """``CanFrameBatch`` → python-can messages, exactly as written."""
    import can

    a = decode_frame_arrays(payload)
    chans: list[str | None] = [c if c else None for c in a["channels"]] or [None]
    cidx = a["channel_index"] if a["channel_index"].size else np.zeros(a["timestamp"].size, dtype=np.uint8)
    out = []
    data = a["data"]
    for i in range(a["timestamp"].size):
        f = int(a["flags"][i])
        out.append(can.Message(
            timestamp=float(a["timestamp"][i]), arbitration_id=int(a["arbitration_id"][i]),
            is_extended_id=bool(f & 1), is_remote_frame=bool(f & 2), is_error_frame=bool(f & 4),
            is_fd=bool(f & 8), bitrate_switch=bool(f & 16), error_state_indicator=bool(f & 32),
            is_rx=bool(f & 64), dlc=int(a["dlc"][i]), data=bytes(data[i, :int(a["length"][i])]),
            channel=chans[int(cidx[i])], check=False))
    return out


# ---------------------------------------------------------------------------------------- samples
def encode_samples(block: SampleBlock) -> bytes:
    """One ``SampleBlock`` CDR message.

    Same bytes as writing the fields one by one with :class:`CdrWriter` (u32 counts 4-aligned, the
    values of a non-empty sequence 8-aligned), but the arrays go through one numpy buffer.
    """
    name = block.sensor.encode("utf-8") + b"\x00"
    parts: list[bytes | memoryview] = [HEADER, struct.pack("<I", len(name)), name]
    off = 4 + len(name)  # body offset
    pad = (-off) % 4
    parts.append(b"\x00" * pad)
    off += pad
    parts.append(struct.pack("<I", int(block.lost_before)))
    off += 4
    n = len(block)
    has_a, has_g = block.accel is not None, block.gyro is not None
    present = (True, True, has_a, has_a, has_a, has_g, has_g, has_g)
    buf = np.empty((sum(present), n), dtype="<f8")
    buf.view("<i8")[0] = block.counter
    buf[1] = block.time_s
    row = 2
    for arr, has in ((block.accel, has_a), (block.gyro, has_g)):
        if has:
            buf[row:row + 3] = np.asarray(arr, dtype=float).T
            row += 3
    view = memoryview(buf.tobytes())
    count = struct.pack("<I", n)
    size = 8 * n
    row = 0
    for has in present:
        if not has or n == 0:
            parts.append(b"\x00\x00\x00\x00")
            off += 4
            row += has
            continue
        parts.append(count)
        off += 4
        pad = (-off) % 8
        if pad:
            parts.append(b"\x00" * pad)
            off += pad
        parts.append(view[row * size:(row + 1) * size])
        off += size
        row += 1
    parts.append(b"\x01" if has_a else b"\x00")
    parts.append(b"\x01" if has_g else b"\x00")
    return b"".join(parts)


SAMPLE_JSON_SCHEMA = json.dumps({
    "$schema": "https://json-schema.org/draft/2020-12/schema", "title": SAMPLE_JSON_SCHEMA_NAME,
    "type": "object",
    "properties": {
        "sensor": {"type": "string"}, "lost_before": {"type": "integer"},
        **{k: {"type": "array", "items": {"type": "integer" if k == "counter" else "number"}}
           for k in ("counter", "time_s", "accel_x", "accel_y", "accel_z", "gyro_x", "gyro_y", "gyro_z")},
        "has_accel": {"type": "boolean"}, "has_gyro": {"type": "boolean"}},
}).encode()


def encode_samples_json(block: SampleBlock) -> bytes:
    """One sample block as JSON (same fields as the CDR schema; floats exact via their repr)."""
    d: dict[str, Any] = {"sensor": block.sensor, "lost_before": int(block.lost_before),
                         "counter": block.counter.tolist(), "time_s": np.asarray(block.time_s, dtype=float).tolist()}
    for prefix, arr in (("accel", block.accel), ("gyro", block.gyro)):
        a = None if arr is None else np.asarray(arr, dtype=float)
        for i, axis in enumerate("xyz"):
            d[f"{prefix}_{axis}"] = [] if a is None else a[:, i].tolist()
    d["has_accel"], d["has_gyro"] = block.accel is not None, block.gyro is not None
    return json.dumps(d).encode()


def decode_samples_json(payload: bytes) -> SampleBlock:
    """Inverse of :func:`encode_samples_json`."""
    d = json.loads(payload)
    counter = np.asarray(d["counter"], dtype=np.int64)
    time_s = np.asarray(d["time_s"], dtype=float)
    n = counter.size
    accel = np.column_stack([np.asarray(d[f"accel_{a}"], dtype=float) for a in "xyz"]).reshape(n, 3) \
        if d["has_accel"] else None
    gyro = np.column_stack([np.asarray(d[f"gyro_{a}"], dtype=float) for a in "xyz"]).reshape(n, 3) \
        if d["has_gyro"] else None
    if time_s.size != n:
        raise ValueError("inconsistent SampleBlock arrays")
    return SampleBlock(sensor=str(d["sensor"]), counter=counter, time_s=time_s, accel=accel, gyro=gyro,
                       lost_before=int(d["lost_before"]))


def decode_samples(payload: bytes) -> SampleBlock:
    """``SampleBlock`` CDR message → :class:`drivers.samples.SampleBlock`."""
    r = CdrReader(payload)
    sensor = r.string()
    lost = r.uint32()
    counter = r.sequence("<i8").astype(np.int64)
    time_s = r.sequence("<f8").astype(np.float64)
    cols = [r.sequence("<f8").astype(np.float64) for _ in range(6)]
    has_accel, has_gyro = r.boolean(), r.boolean()
    n = counter.size
    if time_s.size != n:
        raise ValueError("inconsistent SampleBlock arrays")
    accel = np.column_stack(cols[:3]) if has_accel else None
    gyro = np.column_stack(cols[3:]) if has_gyro else None
    for arr in (accel, gyro):
        if arr is not None and arr.shape != (n, 3):
            raise ValueError("inconsistent SampleBlock arrays")
    return SampleBlock(sensor=sensor, counter=counter, time_s=time_s, accel=accel, gyro=gyro, lost_before=lost)
