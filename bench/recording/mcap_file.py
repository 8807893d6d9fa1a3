"""Reading any MCAP file, generically: where its complete part ends, its records, a summary.

The file is walked record by record (:func:`scan_extent`, :mod:`bench.recording.mcap_salvage`): a file
cut short — a recorder killed mid-write — is read up to its last complete record, a damaged chunk or
damaged bytes are skipped and described with the time range they lost, and a damaged summary or footer
costs nothing (the data are read by the linear scan).  :func:`read_mcap` collects the records once, for
:func:`summarize_mcap` and for the isobench reader (:mod:`bench.recording.reader`).
"""

from __future__ import annotations

import os
import struct
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass
from typing import IO, Any

from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema

from bench.errors import RecordingError
from bench.recording.mcap_salvage import MCAP_MAGIC, Damage, Walk, walk
from bench.recording.schemas import KIND_KEY, METADATA_NAME

MAGIC_SIZE = len(MCAP_MAGIC)
_RECORD_HEADER = struct.Struct("<BQ")

#: A file to read: a path or a seekable binary stream.
McapSource = str | os.PathLike[str] | IO[bytes]

@dataclass(frozen=True)
class Extent:
    """Where the complete part of an MCAP file ends.

    Attributes
    ----------
    size : int
        File size (bytes).
    complete_end : int
        Offset just past the last complete record (intact or skipped as damaged).
    footer : bool
        Whether the file ends with a footer and closing magic (written by a finished writer).
    records : int
        Intact records at top level.
    chunks : int
        Intact chunk records.
    incomplete_opcode, incomplete_length : int or None
        The record cut by the end of the file.
    damage : tuple of Damage
        Damaged stretches of the data section that were skipped, with the time ranges they lost.
    data_end : bool
        The data-end record was read: the data section is complete.
    summary_damaged : bool
        The summary section after the data end did not validate (its chunk index is then not used).
    """

    size: int
    complete_end: int
    footer: bool
    records: int
    chunks: int
    incomplete_opcode: int | None = None
    incomplete_length: int | None = None
    damage: tuple[Damage, ...] = ()
    data_end: bool = False
    summary_damaged: bool = False

    @property
    def truncated(self) -> bool:
        """The file ends inside a record or without its footer (a damaged summary or footer after an intact
        data-end record is :attr:`summary_damaged`, not a truncation)."""
        return not self.footer and not (self.data_end and self.summary_damaged)

    @property
    def corrupt_chunks(self) -> int:
        """Damaged chunks skipped."""
        return sum(1 for d in self.damage if d.what == "chunk")

    @property
    def damaged(self) -> bool:
        """Some stretch of the data section was skipped (:attr:`damage`)."""
        return bool(self.damage)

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


def scan_extent(stream: IO[bytes], name: str = "<stream>", sink: Callable[[Any], None] = lambda r: None
                ) -> tuple[Extent, Walk]:
    """Walk an MCAP file's records, salvaging every intact one (:func:`~bench.recording.mcap_salvage.walk`);
    ``sink`` is called with each.

    Raises
    ------
    RecordingError
        When the stream does not start with the MCAP magic.
    """
    stream.seek(0)
    data = stream.read()
    size = len(data)
    magic = data[:MAGIC_SIZE]
    if magic != MCAP_MAGIC:
        if MCAP_MAGIC.startswith(magic) and magic:
            raise RecordingError(f"{name}: truncated MCAP file ({size} bytes, no complete header)")
        raise RecordingError(f"{name}: not an MCAP file (bad magic)")
    w = walk(data, sink)
    extent = Extent(size=size, complete_end=w.complete_end, footer=w.footer, records=w.top_records,
                    chunks=w.chunks, incomplete_opcode=w.cut_opcode, incomplete_length=w.cut_length,
                    damage=tuple(w.damage), data_end=w.data_end, summary_damaged=w.summary_damaged)
    return extent, w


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




class McapContents:
    """The records of an MCAP file's complete part, collected in one walk (:func:`read_mcap`).

    Attributes
    ----------
    source : str
        Name of the file or stream.
    extent : Extent
    header : Header or None
    schemas, channels : dict of int to mcap Schema / Channel
        By id.
    counts : dict of int to int
        Messages per channel id.
    first, last : dict of int to int
        First and latest log time per channel id (ns).
    metadata : dict of str to dict of str to str
        Metadata records by name (later records with the same name merged in).
    attachments : list of mcap Attachment
    compressions : dict of str to int
        Chunk count per compression ("" = uncompressed).
    payloads : dict of int to list of (log time ns, bytes)
        Messages per channel id, when kept.
    """

    def __init__(self, source: str, extent: Extent, keep_payloads: bool) -> None:
        self.source = source
        self.extent = extent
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
        """Take one record into account."""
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
        """One summary per channel, by channel id."""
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



    def summary(self) -> McapSummary:
        """The generic summary of what was collected."""
        chans = self.channel_summaries()
        firsts = [c.first_s for c in chans if c.messages]
        lasts = [c.last_s for c in chans if c.messages]
        assert self.header is not None
        return McapSummary(
            source=self.source, profile=self.header.profile, library=self.header.library, extent=self.extent,
            channels=chans, metadata=self.metadata,
            attachments=tuple((a.name, a.media_type, len(a.data)) for a in self.attachments),
            chunk_compressions=dict(self.compressions),
            start_s=min(firsts) if firsts else float("nan"), end_s=max(lasts) if lasts else float("nan"))


def read_mcap(source: McapSource, keep_payloads: bool = False) -> McapContents:
    """Walk the complete part of an MCAP file once and collect its records.

    Parameters
    ----------
    source : path or seekable binary stream
    keep_payloads : bool
        Keep every message's payload (:attr:`McapContents.payloads`).

    Raises
    ------
    RecordingError
        When the file cannot be opened, is not MCAP, has no complete header, or a complete record is
        corrupt.
    """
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
        col = McapContents(name, Extent(0, 0, False, 0, 0), keep_payloads)  # extent set after the walk
        extent, w = scan_extent(stream, name, col.feed)
        col.extent = extent
        col.compressions.update(w.compressions)
        if col.header is None:
            raise RecordingError(f"{name}: MCAP file without a header record")
        return col
    finally:
        if opened is not None:
            opened.close()


def summarize_mcap(source: McapSource) -> McapSummary:
    """Summarise any MCAP file (channels, counts, rates, metadata, attachments), truncated or not.

    Raises
    ------
    RecordingError
        When the file is not MCAP, has no complete header, or a complete record is corrupt.
    """
    return read_mcap(source).summary()
