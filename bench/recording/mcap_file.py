"""Reading any MCAP file, generically: where its complete part ends, its records, a summary.

The file is first walked record by record (opcode, length) without decoding anything, to find where
the last complete record ends (:func:`scan_extent`); a file cut short — a recorder killed mid-write —
is then read by the ``mcap`` library's non-seeking stream reader up to that point
(:func:`iter_complete_records`), and what was lost is counted.  :func:`read_mcap` collects the
records once, for :func:`summarize_mcap` and for the isobench reader (:mod:`bench.recording.reader`).
"""

from __future__ import annotations

import io
import os
import struct
from collections import defaultdict
from collections.abc import Iterator
from dataclasses import dataclass
from typing import IO, Any

from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema
from mcap.stream_reader import MAGIC_SIZE, StreamReader

from bench.errors import RecordingError
from bench.recording.schemas import KIND_KEY, METADATA_NAME

MCAP_MAGIC = b"\x89MCAP0\r\n"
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
        extent = scan_extent(stream, name)
        col = McapContents(name, extent, keep_payloads)
        for record in iter_complete_records(stream, extent, name):
            col.feed(record)
        # chunk compressions from the top-level records, without decompressing twice
        _count_compressions(stream, extent, col)
        if col.header is None:
            raise RecordingError(f"{name}: MCAP file without a header record")
        return col
    finally:
        if opened is not None:
            opened.close()


def _count_compressions(stream: IO[bytes], extent: Extent, col: McapContents) -> None:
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




def summarize_mcap(source: McapSource) -> McapSummary:
    """Summarise any MCAP file (channels, counts, rates, metadata, attachments), truncated or not.

    Raises
    ------
    RecordingError
        When the file is not MCAP, has no complete header, or a complete record is corrupt.
    """
    return read_mcap(source).summary()
