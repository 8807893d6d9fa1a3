"""Reading MCAP files: any writer's, generically, and isobench recordings into numpy arrays.

The file is first walked record by record (opcode, length) without decoding anything, to find where
the last complete record ends; a file cut short — a recorder killed mid-write — is then read by the
``mcap`` library's non-seeking stream reader up to that point, and what was lost is counted.
"""

from __future__ import annotations

import io
import json
import os
import struct
from collections import defaultdict
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from functools import cached_property
from typing import IO, TYPE_CHECKING, Any

import numpy as np
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema
from mcap.stream_reader import MAGIC_SIZE, StreamReader
from numpy.typing import NDArray

from bench.errors import RecordingError
from bench.recording.schemas import (
    COMMAND_PREFIX,
    EVENTS_TOPIC,
    FRAME_SCHEMA_NAME,
    FRAMES_TOPIC,
    KIND_KEY,
    METADATA_NAME,
    SAMPLE_JSON_SCHEMA_NAME,
    SAMPLE_SCHEMA_NAME,
    SENSOR_PREFIX,
    STATUS_PREFIX,
    decode_frame_arrays,
    decode_frames,
    decode_samples,
    decode_samples_json,
)
from drivers.samples import SampleBlock

if TYPE_CHECKING:
    import can  # only in annotations: python-can costs ~0.1 s to import (isobench record info)

MCAP_MAGIC = b"\x89MCAP0\r\n"
_RECORD_HEADER = struct.Struct("<BQ")


# ============================================================================ generic MCAP layer
@dataclass(frozen=True)
class Extent:
    """Where the complete part of an MCAP file ends.

    Attributes
    ----------
    size : int
        File size (bytes).
    complete_end : int
        Offset just past the last complete record.
    footer : bool
        Whether the file ends with a footer and closing magic (written by a finished writer).
    records : int
        Complete records at top level.
    chunks : int
        Complete chunk records.
    """

    size: int
    complete_end: int
    footer: bool
    records: int
    chunks: int
    incomplete_opcode: int | None = None
    incomplete_length: int | None = None

    @property
    def truncated(self) -> bool:
        """The file ends inside a record or without its footer."""
        return not self.footer

    @property
    def lost_bytes(self) -> int:
        """Bytes after the last complete record (a partial record that was being written)."""
        return self.size - self.complete_end

    @property
    def incomplete_record(self) -> str:
        """What was cut: e.g. ``"CHUNK of 131 kB, 20 kB present"`` ("" when nothing, "record header" when
        even the 9-byte record header is cut)."""
        if self.lost_bytes == 0:
            return ""
        if self.incomplete_opcode is None:
            return "record header"
        try:
            name = Opcode(self.incomplete_opcode).name
        except ValueError:
            name = f"opcode 0x{self.incomplete_opcode:02x}"
        have = self.lost_bytes - _RECORD_HEADER.size
        return f"{name} of {self.incomplete_length} bytes, {max(have, 0)} present"


def _name(source: Any) -> str:
    return str(source) if isinstance(source, str | os.PathLike) else getattr(source, "name", "<stream>")


def scan_extent(stream: IO[bytes], name: str = "<stream>") -> Extent:
    """Walk an MCAP file's top-level records by their length prefixes (nothing is decoded).

    Raises
    ------
    RecordingError
        When the stream does not start with the MCAP magic.
    """
    stream.seek(0, io.SEEK_END)
    size = stream.tell()
    stream.seek(0)
    magic = stream.read(MAGIC_SIZE)
    if magic != MCAP_MAGIC:
        if MCAP_MAGIC.startswith(magic) and magic:
            raise RecordingError(f"{name}: truncated MCAP file ({size} bytes, no complete header)")
        raise RecordingError(f"{name}: not an MCAP file (bad magic)")
    pos = MAGIC_SIZE
    records = chunks = 0
    footer = False
    cut_opcode: int | None = None
    cut_length: int | None = None
    while pos + _RECORD_HEADER.size <= size:
        stream.seek(pos)
        opcode, length = _RECORD_HEADER.unpack(stream.read(_RECORD_HEADER.size))
        end = pos + _RECORD_HEADER.size + length
        if end > size:
            cut_opcode, cut_length = opcode, length
            break
        pos = end
        records += 1
        if opcode == Opcode.CHUNK:
            chunks += 1
        if opcode == Opcode.FOOTER:
            stream.seek(pos)
            footer = stream.read(MAGIC_SIZE) == MCAP_MAGIC
            if footer:
                pos += MAGIC_SIZE
            break
    stream.seek(0)
    return Extent(size=size, complete_end=pos, footer=footer, records=records, chunks=chunks,
                  incomplete_opcode=cut_opcode, incomplete_length=cut_length)


class _Bounded(io.RawIOBase):
    """Read-only view of the first ``limit`` bytes of a stream."""

    def __init__(self, stream: IO[bytes], limit: int) -> None:
        self._s = stream
        self._limit = limit
        self._pos = 0

    def readable(self) -> bool:
        return True

    def read(self, n: int = -1) -> bytes:
        left = self._limit - self._pos
        n = left if n is None or n < 0 else min(n, left)
        data = self._s.read(n) if n > 0 else b""
        self._pos += len(data)
        return data

    def readinto(self, b: Any) -> int:
        data = self.read(len(b))
        b[:len(data)] = data
        return len(data)


def iter_complete_records(stream: IO[bytes], extent: Extent, name: str = "<stream>") -> Iterator[Any]:
    """Records of the complete part of the file, chunks broken up (CRCs checked), via ``mcap``.

    Raises
    ------
    RecordingError
        When a complete record is corrupt (CRC mismatch, undecodable chunk).
    """
    from mcap.exceptions import EndOfFile

    stream.seek(0)
    reader = StreamReader(_Bounded(stream, extent.complete_end), validate_crcs=True,
                          record_size_limit=None)
    try:
        yield from reader.records
    except EndOfFile:
        if extent.footer:
            raise RecordingError(f"{name}: unexpected end of MCAP data") from None
    except (McapError, ValueError, struct.error, EOFError) as exc:
        raise RecordingError(f"{name}: corrupt MCAP record ({exc.__class__.__name__}: {exc})") from exc
    except Exception as exc:  # decompressor errors (zstandard.ZstdError, lz4 RuntimeError)
        raise RecordingError(f"{name}: corrupt MCAP chunk ({exc.__class__.__name__}: {exc})") from exc


@dataclass(frozen=True)
class ChannelSummary:
    """One channel of an MCAP file.

    Attributes
    ----------
    topic, message_encoding, schema_name, schema_encoding : str
    messages : int
    first_s, last_s : float
        First and last log time (s; NaN without messages).
    """

    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str
    messages: int
    first_s: float
    last_s: float

    @property
    def rate_hz(self) -> float:
        """Mean message rate (Hz) between first and last message (0 with fewer than two)."""
        span = self.last_s - self.first_s
        return (self.messages - 1) / span if self.messages > 1 and span > 0 else 0.0


@dataclass(frozen=True)
class McapSummary:
    """What any MCAP file holds, from its records (works on files from any writer).

    Attributes
    ----------
    source : str
    profile, library : str
        From the header.
    extent : Extent
    channels : tuple of ChannelSummary
    metadata : dict of str to dict of str to str
        Metadata records by name (later records with the same name merged in).
    attachments : tuple of (name, media_type, size)
    chunk_compressions : dict of str to int
        Chunk count per compression ("" = uncompressed).
    start_s, end_s : float
        Earliest and latest message log time (s; NaN without messages).
    """

    source: str
    profile: str
    library: str
    extent: Extent
    channels: tuple[ChannelSummary, ...]
    metadata: dict[str, dict[str, str]]
    attachments: tuple[tuple[str, str, int], ...]
    chunk_compressions: dict[str, int]
    start_s: float
    end_s: float

    @property
    def messages(self) -> int:
        return sum(c.messages for c in self.channels)

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s if self.messages else 0.0

    @property
    def is_isobench(self) -> bool:
        """Whether the file declares itself an isobench recording."""
        return KIND_KEY in self.metadata.get(METADATA_NAME, {})


class _Collector:
    """Walks the records once, for both the generic summary and the isobench reader."""

    def __init__(self, keep_payloads: bool) -> None:
        self.keep = keep_payloads
        self.header: Header | None = None
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.counts: dict[int, int] = defaultdict(int)
        self.first: dict[int, int] = {}
        self.last: dict[int, int] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.attachments: list[Attachment] = []
        self.compressions: dict[str, int] = defaultdict(int)
        self.payloads: dict[int, list[tuple[int, bytes]]] = defaultdict(list)

    def feed(self, record: Any) -> None:
        if isinstance(record, Message):
            cid = record.channel_id
            self.counts[cid] += 1
            t = record.log_time
            if cid not in self.first:
                self.first[cid] = t
            self.last[cid] = max(self.last.get(cid, t), t)
            if self.keep:
                self.payloads[cid].append((t, bytes(record.data)))
        elif isinstance(record, Channel):
            self.channels[record.id] = record
        elif isinstance(record, Schema):
            self.schemas[record.id] = record
        elif isinstance(record, Metadata):
            self.metadata.setdefault(record.name, {}).update(record.metadata)
        elif isinstance(record, Attachment):
            self.attachments.append(record)
        elif isinstance(record, Header):
            self.header = record

    def channel_summaries(self) -> tuple[ChannelSummary, ...]:
        out = []
        for cid, ch in sorted(self.channels.items()):
            sch = self.schemas.get(ch.schema_id)
            n = self.counts.get(cid, 0)
            out.append(ChannelSummary(
                topic=ch.topic, message_encoding=ch.message_encoding,
                schema_name=sch.name if sch else "", schema_encoding=sch.encoding if sch else "",
                messages=n, first_s=self.first[cid] * 1e-9 if n else float("nan"),
                last_s=self.last[cid] * 1e-9 if n else float("nan")))
        return tuple(out)


def _walk(source: str | os.PathLike[str] | IO[bytes], keep_payloads: bool) -> tuple[_Collector, Extent, str]:
    name = _name(source)
    opened: IO[bytes] | None = None
    try:
        if isinstance(source, str | os.PathLike):
            try:
                opened = open(source, "rb")  # noqa: SIM115 - closed below
            except OSError as exc:
                raise RecordingError(f"{name}: cannot open: {exc.strerror}") from exc
            stream: IO[bytes] = opened
        else:
            stream = source
        extent = scan_extent(stream, name)
        col = _Collector(keep_payloads)
        # Count chunk compressions from the top-level records without decompressing twice.
        for record in iter_complete_records(stream, extent, name):
            col.feed(record)
        _count_compressions(stream, extent, col)
        if col.header is None:
            raise RecordingError(f"{name}: MCAP file without a header record")
        return col, extent, name
    finally:
        if opened is not None:
            opened.close()


def _count_compressions(stream: IO[bytes], extent: Extent, col: _Collector) -> None:
    stream.seek(MAGIC_SIZE)
    pos = MAGIC_SIZE
    while pos + _RECORD_HEADER.size <= extent.complete_end:
        stream.seek(pos)
        opcode, length = _RECORD_HEADER.unpack(stream.read(_RECORD_HEADER.size))
        if opcode == Opcode.CHUNK:
            # Chunk: start, end (u64), uncompressed size (u64), crc (u32), compression (prefixed str)
            head = stream.read(8 + 8 + 8 + 4 + 4)
            (clen,) = struct.unpack_from("<I", head, 28)
            col.compressions[stream.read(clen).decode("utf-8", "replace")] += 1
        elif opcode == Opcode.FOOTER:
            break
        pos += _RECORD_HEADER.size + length


def summarize_mcap(source: str | os.PathLike[str] | IO[bytes]) -> McapSummary:
    """Summarise any MCAP file (channels, counts, rates, metadata, attachments), truncated or not.

    Raises
    ------
    RecordingError
        When the file is not MCAP, has no complete header, or a complete record is corrupt.
    """
    col, extent, name = _walk(source, keep_payloads=False)
    chans = col.channel_summaries()
    firsts = [c.first_s for c in chans if c.messages]
    lasts = [c.last_s for c in chans if c.messages]
    assert col.header is not None
    return McapSummary(
        source=name, profile=col.header.profile, library=col.header.library, extent=extent, channels=chans,
        metadata=col.metadata,
        attachments=tuple((a.name, a.media_type, len(a.data)) for a in col.attachments),
        chunk_compressions=dict(col.compressions),
        start_s=min(firsts) if firsts else float("nan"), end_s=max(lasts) if lasts else float("nan"))


# ============================================================================ isobench recordings
@dataclass(frozen=True)
class Event:
    """A session event: bench time (s), kind (e.g. ``start``, ``abort``, ``fault``), one-line message."""

    time_s: float
    kind: str
    message: str


@dataclass(frozen=True)
class Command:
    """A command sent to a device: bench time (s), device, command name, its fields."""

    time_s: float
    device: str
    name: str
    fields: dict[str, Any]


@dataclass(frozen=True)
class SensorRecord:
    """All recorded samples of one sensor, concatenated in order.

    Attributes
    ----------
    name : str
    platform : {"base", "payload"} or ""
        From the ``sensors`` metadata ("" when the sensor is not described there).
    position_m : (3,) array
        Position in its platform's frame (m); NaN when not described.
    orientation : (3, 3) array
        Columns: sensor x, y, z axes in platform axes; NaN when not described.
    time_s : (n,) array
        Node clock of each sample (s).
    accel : (n, 3) array or None
        Specific force in sensor axes (m/s²).
    gyro : (n, 3) array or None
        Angular rate in sensor axes (rad/s).
    counter : (n,) int64 array
    lost : int
        Samples the decoder found missing (sum of the blocks' ``lost_before``).
    sample_rate_hz : float
        Nominal rate from the metadata, else estimated from the node clock (NaN when unknown).
    blocks : int
        Number of recorded blocks.
    """

    name: str
    platform: str
    position_m: NDArray[np.float64]
    orientation: NDArray[np.float64]
    time_s: NDArray[np.float64]
    accel: NDArray[np.float64] | None
    gyro: NDArray[np.float64] | None
    counter: NDArray[np.int64]
    lost: int
    sample_rate_hz: float
    blocks: int = 0

    @property
    def gaps(self) -> int:
        """Counter gaps (places where samples are missing)."""
        return int(np.count_nonzero(np.diff(self.counter) > 1)) if self.counter.size > 1 else 0


def _concat_blocks(blocks: list[SampleBlock]) -> tuple[Any, Any, Any, Any, int]:
    counter = np.concatenate([b.counter for b in blocks]) if blocks else np.zeros(0, dtype=np.int64)
    time_s = np.concatenate([b.time_s for b in blocks]) if blocks else np.zeros(0)
    has_accel = bool(blocks) and all(b.accel is not None for b in blocks if len(b))
    has_gyro = bool(blocks) and all(b.gyro is not None for b in blocks if len(b))
    accel = np.concatenate([b.accel for b in blocks if b.accel is not None]).reshape(-1, 3) if has_accel else None
    gyro = np.concatenate([b.gyro for b in blocks if b.gyro is not None]).reshape(-1, 3) if has_gyro else None
    lost = int(sum(b.lost_before for b in blocks))
    return counter.astype(np.int64), time_s.astype(np.float64), accel, gyro, lost


@dataclass(frozen=True)
class Recording:
    """An isobench session recording, read back (docs/contracts.md).

    Attributes
    ----------
    source : str
    metadata : dict of str to str
        The ``isobench`` metadata record(s), merged.
    sensors : dict of str to SensorRecord
    events : list of Event
    commands : list of Command
    attachments : dict of str to bytes
    summary : McapSummary
        Channels, counts, rates, extent (``summary.extent.truncated``, ``lost_bytes``).
    """

    source: str
    metadata: dict[str, str]
    sensors: dict[str, SensorRecord]
    events: list[Event]
    commands: list[Command]
    attachments: dict[str, bytes]
    summary: McapSummary
    _status: dict[str, list[dict[str, Any]]] = field(repr=False)
    _frame_payloads: list[bytes] = field(repr=False)
    _blocks: dict[str, list[SampleBlock]] = field(repr=False)

    @property
    def truncated(self) -> bool:
        """The file was cut short (recorder killed); it is read up to its last complete chunk."""
        return self.summary.extent.truncated

    @property
    def lost_bytes(self) -> int:
        """Bytes of the incomplete tail that could not be read."""
        return self.summary.extent.lost_bytes

    @property
    def excitation(self) -> dict[str, Any]:
        """The parsed ``excitation`` metadata (empty when absent)."""
        return self._json("excitation", {})

    @property
    def faults(self) -> list[Any]:
        """The parsed ``faults`` metadata (empty when absent)."""
        return self._json("faults", [])

    def metadata_json(self, key: str, default: Any = None) -> Any:
        """A metadata value parsed as JSON (``default`` when absent); raises RecordingError when invalid."""
        return self._json(key, default)

    def _json(self, key: str, default: Any) -> Any:
        text = self.metadata.get(key)
        if not text:
            return default
        try:
            return json.loads(text)
        except json.JSONDecodeError as exc:
            raise RecordingError(f"{self.source}: metadata {key!r} is not valid JSON") from exc

    @property
    def devices(self) -> tuple[str, ...]:
        """Devices with status messages."""
        return tuple(self._status)

    def status(self, device: str) -> dict[str, NDArray[Any]]:
        """Status of ``device`` as columns (``time_s`` and one array per field; numbers as float64).

        Raises
        ------
        RecordingError
            When the recording has no status for ``device``.
        """
        rows = self._status.get(device)
        if rows is None:
            raise RecordingError(f"{self.source}: no status recorded for device {device!r}"
                                 f" (have: {', '.join(self._status) or 'none'})")
        keys: list[str] = []
        for r in rows:
            keys += [k for k in r if k not in keys]
        out: dict[str, NDArray[Any]] = {}
        for k in keys:
            col = [r.get(k) for r in rows]
            if all(isinstance(v, int | float) and not isinstance(v, bool) for v in col):
                out[k] = np.asarray(col, dtype=float)
            else:
                out[k] = np.asarray(col, dtype=object)
        return out

    @cached_property
    def frame_count(self) -> int:
        """Raw CAN frames recorded."""
        return int(sum(decode_frame_arrays(p)["timestamp"].size for p in self._frame_payloads))

    def raw_frames(self) -> Iterator[can.Message]:
        """Every recorded raw CAN frame, lossless, in bus order."""
        for payload in self._frame_payloads:
            yield from decode_frames(payload)

    def sample_blocks(self, sensor: str) -> list[SampleBlock]:
        """The blocks of ``sensor`` exactly as recorded."""
        return list(self._blocks.get(sensor, []))

    @property
    def duration_s(self) -> float:
        """Bench time covered by the messages (s)."""
        return self.summary.end_s if self.summary.messages else 0.0


def read_recording(source: str | os.PathLike[str] | IO[bytes]) -> Recording:
    """Read an isobench recording (a truncated one up to its last complete chunk).

    Parameters
    ----------
    source : path or seekable binary stream

    Raises
    ------
    RecordingError
        Not MCAP, unreadable, or an MCAP file from another writer ("not an isobench recording").
    """
    col, extent, name = _walk(source, keep_payloads=True)
    meta = col.metadata.get(METADATA_NAME, {})
    if KIND_KEY not in meta:
        assert col.header is not None
        if extent.truncated and col.header.library.startswith("isobench"):
            raise RecordingError(f"{name}: isobench recording truncated before its metadata "
                                 f"({extent.complete_end} of {extent.size} bytes readable)")
        raise RecordingError(f"{name}: not an isobench recording (no {KIND_KEY!r} metadata)")
    chans = col.channel_summaries()
    firsts = [c.first_s for c in chans if c.messages]
    lasts = [c.last_s for c in chans if c.messages]
    assert col.header is not None
    summary = McapSummary(
        source=name, profile=col.header.profile, library=col.header.library, extent=extent, channels=chans,
        metadata=col.metadata, attachments=tuple((a.name, a.media_type, len(a.data)) for a in col.attachments),
        chunk_compressions=dict(col.compressions),
        start_s=min(firsts) if firsts else float("nan"), end_s=max(lasts) if lasts else float("nan"))
    status: dict[str, list[dict[str, Any]]] = {}
    blocks: dict[str, list[SampleBlock]] = {}
    frames: list[bytes] = []
    events: list[Event] = []
    commands: list[Command] = []
    try:
        for cid, items in col.payloads.items():
            ch = col.channels[cid]
            sch = col.schemas.get(ch.schema_id)
            topic = ch.topic
            if topic == FRAMES_TOPIC and sch is not None and sch.name == FRAME_SCHEMA_NAME:
                frames += [p for _, p in items]
            elif topic.startswith(SENSOR_PREFIX) and sch is not None and sch.name == SAMPLE_SCHEMA_NAME:
                blocks[topic[len(SENSOR_PREFIX):]] = [decode_samples(p) for _, p in items]
            elif topic.startswith(SENSOR_PREFIX) and sch is not None and sch.name == SAMPLE_JSON_SCHEMA_NAME:
                blocks[topic[len(SENSOR_PREFIX):]] = [decode_samples_json(p) for _, p in items]
            elif topic.startswith(STATUS_PREFIX):
                status[topic[len(STATUS_PREFIX):]] = [json.loads(p) for _, p in items]
            elif topic.startswith(COMMAND_PREFIX):
                dev = topic[len(COMMAND_PREFIX):]
                for _, p in items:
                    d = json.loads(p)
                    commands.append(Command(float(d["time_s"]), dev, str(d["name"]), dict(d.get("fields", {}))))
            elif topic == EVENTS_TOPIC:
                for _, p in items:
                    d = json.loads(p)
                    events.append(Event(float(d["time_s"]), str(d["kind"]), str(d["message"])))
    except (ValueError, KeyError, TypeError) as exc:
        raise RecordingError(f"{name}: undecodable message on an isobench channel ({exc})") from exc
    events.sort(key=lambda e: e.time_s)
    commands.sort(key=lambda c: c.time_s)
    sensors = _sensor_records(name, meta, blocks)
    return Recording(source=name, metadata=dict(meta), sensors=sensors, events=events, commands=commands,
                     attachments={a.name: bytes(a.data) for a in col.attachments}, summary=summary,
                     _status=status, _frame_payloads=frames, _blocks=blocks)


def _sensor_records(name: str, meta: dict[str, str], blocks: dict[str, list[SampleBlock]]) -> dict[str, SensorRecord]:
    described: dict[str, dict[str, Any]] = {}
    if meta.get("sensors"):
        try:
            for s in json.loads(meta["sensors"]):
                described[str(s["name"])] = s
        except (json.JSONDecodeError, KeyError, TypeError) as exc:
            raise RecordingError(f"{name}: metadata 'sensors' is not a JSON list of sensors") from exc
    out: dict[str, SensorRecord] = {}
    for sensor in list(described) + [s for s in blocks if s not in described]:
        d = described.get(sensor, {})
        counter, time_s, accel, gyro, lost = _concat_blocks(blocks.get(sensor, []))
        if not blocks.get(sensor):  # described but no samples (yet): empty arrays for its instruments
            accel = np.zeros((0, 3)) if d.get("accel", True) else None
            gyro = np.zeros((0, 3)) if d.get("gyro", False) else None
        rate = float(d["sample_rate_hz"]) if d.get("sample_rate_hz") else float("nan")
        if not np.isfinite(rate) and time_s.size > 1 and time_s[-1] > time_s[0]:
            rate = float((counter[-1] - counter[0]) / (time_s[-1] - time_s[0]))
        pos = np.asarray(d.get("position_m", [np.nan] * 3), dtype=float).reshape(3)
        ori = np.asarray(d.get("orientation", np.full((3, 3), np.nan)), dtype=float).reshape(3, 3)
        out[sensor] = SensorRecord(name=sensor, platform=str(d.get("platform", "")), position_m=pos,
                                   orientation=ori, time_s=time_s, accel=accel, gyro=gyro, counter=counter,
                                   lost=lost, sample_rate_hz=rate, blocks=len(blocks.get(sensor, [])))
    return out


# ============================================================================ frames → blocks check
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
    for sensor in sorted(set(decoded) | set(recording._blocks)):
        a = _concat_blocks(decoded.get(sensor, []))
        b = _concat_blocks(recording._blocks.get(sensor, []))
        ca, cb = a[0], b[0]
        if recording.truncated:
            common = np.intersect1d(ca, cb)
            ia, ib = np.searchsorted(ca, common), np.searchsorted(cb, common)
        else:
            if ca.size != cb.size or not np.array_equal(ca, cb):
                mismatches.append(f"{sensor}: decoded {ca.size} samples, recorded {cb.size} (counters differ)")
                continue
            if a[4] != b[4]:
                mismatches.append(f"{sensor}: decoded lost count {a[4]}, recorded {b[4]}")
            ia = ib = np.arange(ca.size)
        samples[sensor] = int(ia.size)
        for label, x, y in (("time_s", a[1], b[1]), ("accel", a[2], b[2]), ("gyro", a[3], b[3])):
            if (x is None) != (y is None):
                mismatches.append(f"{sensor}: {label} present in only one of decoded / recorded")
            elif x is not None and y is not None and not np.array_equal(x[ia], y[ib]):
                bad = int(np.count_nonzero(np.any((x[ia] != y[ib]).reshape(ia.size, -1), axis=1)))
                mismatches.append(f"{sensor}: {label} differs in {bad} samples")
    return FrameCheck(ok=not mismatches, frames=count, samples=samples, mismatches=tuple(mismatches))
