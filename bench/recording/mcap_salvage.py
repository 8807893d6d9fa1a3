"""Salvaging walk over an MCAP file: every intact record read, every damaged one skipped and described.

An MCAP file is a sequence of length-prefixed records (opcode u8, length u64, body).  The walk reads
them one by one without the ``mcap`` library's stream reader, which stops at the first error:

* a chunk whose body does not parse, whose compressed data do not decompress, whose CRC does not
  match, or whose records do not parse is skipped whole and reported as a :class:`Damage` with the
  time range its messages covered (from the summary's chunk index, else from the chunk's own header,
  else between the neighbouring intact chunks);
* bytes that do not start a plausible record (a flipped length or opcode, inserted bytes) are skipped
  up to the next offset where a record starts that validates (:func:`_resync`), and reported too;
* a record running past the end of the file is the truncation left by a killed recorder.

The summary section (after the data-end record) is read when intact, for its chunk index only; a damaged
summary or footer costs nothing but the index (the data are always read by this linear scan).
"""

from __future__ import annotations

import io
import math
import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import lz4.frame
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Message,
    Metadata,
    Schema,
)

MCAP_MAGIC = b"\x89MCAP0\r\n"
_HEAD = struct.Struct("<BQ")
_KNOWN = {int(op) for op in Opcode}
#: Records accepted as a place to resume after damaged bytes (each validated beyond its length prefix).
_RESYNC_OPCODES = {Opcode.CHUNK, Opcode.METADATA, Opcode.ATTACHMENT, Opcode.DATA_END, Opcode.FOOTER,
                   Opcode.MESSAGE_INDEX, Opcode.CHUNK_INDEX, Opcode.SCHEMA, Opcode.CHANNEL, Opcode.STATISTICS}
_COMPRESSIONS = ("", "zstd", "lz4")
#: Largest uncompressed chunk accepted (bytes): a flipped size field must not allocate gigabytes.
MAX_CHUNK_BYTES = 256 * 2**20


class _Bad(Exception):
    """A record that does not validate (internal)."""


@dataclass(frozen=True)
class Damage:
    """A damaged stretch of an MCAP file, skipped by the reader.

    Attributes
    ----------
    offset : int
        Byte offset where the damaged stretch starts.
    length : int
        Bytes skipped.
    what : str
        ``"chunk"`` (a chunk record that did not validate) or ``"bytes"`` (no valid record there).
    reason : str
        Why, in a few words (``"CRC mismatch"``, ``"zstd: ..."``, ``"no valid record"``).
    start_s, end_s : float
        Time range (s, log time) of the messages lost with it; NaN when unknown.
    range_from : str
        Where the time range comes from: ``"chunk index"``, ``"chunk header"``, ``"neighbouring chunks"``
        or ``""`` (unknown).
    """

    offset: int
    length: int
    what: str
    reason: str
    start_s: float = math.nan
    end_s: float = math.nan
    range_from: str = ""

    @property
    def duration_s(self) -> float:
        """Length of the lost time range (s; 0 when unknown)."""
        d = self.end_s - self.start_s
        return d if math.isfinite(d) and d > 0 else 0.0

    def describe(self) -> str:
        """One line: what, where, why, which time range."""
        rng = (f"{self.start_s:.3f}-{self.end_s:.3f} s lost ({self.range_from})"
               if math.isfinite(self.start_s) and math.isfinite(self.end_s) else "time range unknown")
        return f"{self.what} at byte {self.offset} ({self.length} bytes): {self.reason}; {rng}"


@dataclass
class Walk:
    """What the salvaging walk found (filled by :func:`walk`).

    Attributes
    ----------
    damage : list of Damage
    compressions : dict of str to int
        Intact chunk count per compression ("" = uncompressed).
    chunks : int
        Intact chunks.
    complete_end : int
        Offset just past the last record read (intact or skipped).
    footer : bool
        A footer followed by the closing magic was read.
    data_end : bool
        The data-end record was read (the data section is complete even if the summary is damaged).
    cut_opcode, cut_length : int or None
        The record running past the end of the file, when the file is cut short.
    summary_damaged : bool
        Bytes of the summary section (after data end) did not validate.
    """

    damage: list[Damage]
    compressions: dict[str, int] = field(default_factory=dict)
    chunks: int = 0
    complete_end: int = len(MCAP_MAGIC)
    footer: bool = False
    data_end: bool = False
    cut_opcode: int | None = None
    cut_length: int | None = None
    summary_damaged: bool = False
    top_records: int = 0


def _stream(body: bytes) -> ReadDataStream:
    return ReadDataStream(io.BytesIO(body))


def _read_exact(opcode: int, body: bytes) -> Any:
    """Parse one top-level record body; raise _Bad unless it parses and uses every byte."""
    s = _stream(body)
    try:
        if opcode == Opcode.CHUNK:
            rec: Any = Chunk.read(s)
        elif opcode == Opcode.HEADER:
            rec = Header.read(s)
        elif opcode == Opcode.METADATA:
            rec = Metadata.read(s)
        elif opcode == Opcode.ATTACHMENT:
            if len(body) < 4 or (struct.unpack_from("<I", body, len(body) - 4)[0] not in
                                 (0, zlib.crc32(body[:-4]))):
                raise _Bad("attachment CRC mismatch")
            rec = Attachment.read(s)
        elif opcode == Opcode.CHUNK_INDEX:
            rec = ChunkIndex.read(s)
        elif opcode == Opcode.SCHEMA:
            rec = Schema.read(s)
        elif opcode == Opcode.CHANNEL:
            rec = Channel.read(s)
        elif opcode == Opcode.DATA_END:
            rec = DataEnd.read(s)
        elif opcode == Opcode.FOOTER:
            rec = Footer.read(s)
        elif opcode == Opcode.MESSAGE:
            rec = Message.read(s, len(body))
        elif opcode == Opcode.MESSAGE_INDEX:
            if len(body) < 6 or struct.unpack_from("<I", body, 2)[0] != len(body) - 6 or (len(body) - 6) % 16:
                raise _Bad("message index size mismatch")
            return None
        else:  # statistics, indexes, summary offsets: not needed, length-checked only
            return None
    except _Bad:
        raise
    except Exception as exc:  # struct.error, EndOfFile, UnicodeDecodeError, ...
        raise _Bad(f"unparseable {Opcode(opcode).name.lower()} record ({exc.__class__.__name__})") from exc
    if s.count != len(body):
        raise _Bad(f"{Opcode(opcode).name.lower()} record of inconsistent length")
    return rec


def chunk_records(chunk: Chunk) -> list[Any]:
    """The records of a chunk, decompressed and CRC-checked; raise _Bad with a reason when damaged."""
    if chunk.compression not in _COMPRESSIONS:
        raise _Bad(f"unknown compression {chunk.compression!r}")
    if chunk.uncompressed_size > MAX_CHUNK_BYTES:
        raise _Bad(f"implausible uncompressed size {chunk.uncompressed_size}")
    try:
        # streaming decompressors: the output is bounded by the data, never by a (possibly flipped) size field
        if chunk.compression == "zstd":
            data = zstandard.ZstdDecompressor().decompressobj().decompress(chunk.data)
        elif chunk.compression == "lz4":
            data = lz4.frame.LZ4FrameDecompressor().decompress(chunk.data, max_length=chunk.uncompressed_size + 1)
        else:
            data = chunk.data
    except Exception as exc:  # zstandard.ZstdError, lz4's RuntimeError
        raise _Bad(f"{chunk.compression} data do not decompress ({exc.__class__.__name__})") from exc
    if len(data) != chunk.uncompressed_size:
        raise _Bad("uncompressed size mismatch")
    if chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
        raise _Bad("CRC mismatch")
    out: list[Any] = []
    pos = 0
    while pos < len(data):
        if pos + _HEAD.size > len(data):
            raise _Bad("records inside do not parse")
        opcode, length = _HEAD.unpack_from(data, pos)
        end = pos + _HEAD.size + length
        if end > len(data):
            raise _Bad("records inside do not parse")
        body = data[pos + _HEAD.size:end]
        if opcode in (Opcode.MESSAGE, Opcode.SCHEMA, Opcode.CHANNEL):
            try:
                out.append(_read_exact(opcode, body))
            except _Bad as exc:
                raise _Bad(f"records inside do not parse ({exc})") from exc
        pos = end
    return out


def _plausible_head(data: bytes, pos: int) -> bool:
    """A known record header at ``pos`` whose body fits in the file, or the end of the file."""
    if pos == len(data):
        return True
    if pos + _HEAD.size > len(data):
        return False
    opcode, length = _HEAD.unpack_from(data, pos)
    return opcode in _KNOWN and pos + _HEAD.size + length <= len(data)


def _valid_at(data: bytes, pos: int) -> bool:
    """Whether a record that validates starts at ``pos`` (used to resume after damaged bytes)."""
    if pos + _HEAD.size > len(data):
        return False
    opcode, length = _HEAD.unpack_from(data, pos)
    end = pos + _HEAD.size + length
    if opcode not in _RESYNC_OPCODES or end > len(data):
        return False
    body = data[pos + _HEAD.size:end]
    if opcode == Opcode.FOOTER:
        return length == 20 and data[end:end + len(MCAP_MAGIC)] == MCAP_MAGIC
    if opcode == Opcode.DATA_END and length != 4:
        return False
    try:
        rec = _read_exact(opcode, body)
        if opcode == Opcode.CHUNK:
            chunk_records(rec)
            return True
    except _Bad:
        return False
    return opcode == Opcode.ATTACHMENT or _plausible_head(data, end)


def _resync(data: bytes, start: int) -> int | None:
    """First offset at or after ``start`` where a record that validates begins (None: none left)."""
    for pos in range(start, len(data) - _HEAD.size + 1):
        if data[pos] in _RESYNC_OPCODES and _valid_at(data, pos):
            return pos
    return None


def walk(data: bytes, sink: Callable[[Any], None]) -> Walk:
    """Walk an MCAP file (its bytes, magic already checked) and salvage every intact record.

    Parameters
    ----------
    data : bytes
        The whole file.
    sink : callable
        Called with every intact ``mcap`` record in file order (chunks broken up into their records).
    """
    w = Walk(damage=[])
    size = len(data)
    pos = len(MCAP_MAGIC)
    chunk_spans: list[tuple[int, int, int]] = []  # intact chunks: (offset, start ns, end ns)
    damaged_heads: dict[int, Chunk | None] = {}
    index: dict[int, ChunkIndex] = {}
    while pos < size:
        if pos + _HEAD.size > size:
            w.cut_opcode = None
            break
        opcode, length = _HEAD.unpack_from(data, pos)
        end = pos + _HEAD.size + length
        if opcode not in _KNOWN or end > size:
            nxt = _resync(data, pos + 1)
            if nxt is None:
                if opcode in _KNOWN and end > size:  # the record a killed recorder was writing
                    w.cut_opcode, w.cut_length = opcode, length
                elif w.data_end:
                    w.summary_damaged = True
                    pos = w.complete_end = size
                else:
                    w.damage.append(Damage(pos, size - pos, "bytes", "no valid record up to the end of the file"))
                    pos = size
                    w.complete_end = size
                break
            if w.data_end:
                w.summary_damaged = True
            elif w.damage and w.damage[-1].offset + w.damage[-1].length == pos:
                d = w.damage[-1]  # bytes right after a damaged record: the same damage (e.g. bytes inserted)
                w.damage[-1] = Damage(d.offset, nxt - d.offset, d.what, d.reason)
            else:
                w.damage.append(Damage(pos, nxt - pos, "bytes", "no valid record"))
                damaged_heads[len(w.damage) - 1] = None
            pos = w.complete_end = nxt
            continue
        body = data[pos + _HEAD.size:end]
        try:
            rec = _read_exact(opcode, body)
            if opcode == Opcode.CHUNK:
                for r in chunk_records(rec):
                    sink(r)
                w.chunks += 1
                chunk_spans.append((pos, rec.message_start_time, rec.message_end_time))
                w.compressions[rec.compression] = w.compressions.get(rec.compression, 0) + 1
            elif rec is not None:
                sink(rec)
                if isinstance(rec, ChunkIndex):
                    index[rec.chunk_start_offset] = rec
        except _Bad as exc:
            if w.data_end:  # the summary: only its index is lost
                w.summary_damaged = True
            else:
                head = None
                if opcode == Opcode.CHUNK:
                    try:
                        head = Chunk.read(_stream(body))
                    except Exception:  # noqa: BLE001 - the header itself is unreadable
                        head = None
                w.damage.append(Damage(pos, end - pos, "chunk" if opcode == Opcode.CHUNK else "record",
                                       str(exc)))
                damaged_heads[len(w.damage) - 1] = head
            # resume at the next record that validates: a corrupt length must not swallow good chunks
            nxt = _resync(data, pos + 1)
            if nxt is not None and nxt < end:
                if not w.data_end:
                    last = w.damage[-1]
                    w.damage[-1] = Damage(last.offset, nxt - pos, last.what, last.reason)
                pos = w.complete_end = nxt
                continue
        w.top_records += 1
        pos = w.complete_end = end
        if opcode == Opcode.DATA_END:
            w.data_end = True
        if opcode == Opcode.FOOTER:
            w.footer = data[end:end + len(MCAP_MAGIC)] == MCAP_MAGIC
            if w.footer:
                w.complete_end = end + len(MCAP_MAGIC)
            break
    w.damage = [_with_range(d, damaged_heads.get(i), index, chunk_spans) for i, d in enumerate(w.damage)]
    return w


def _with_range(d: Damage, head: Chunk | None, index: dict[int, ChunkIndex],
                spans: list[tuple[int, int, int]]) -> Damage:
    """The damage with the time range it lost (chunk index, chunk header, or between neighbours)."""
    before = [s for s in spans if s[0] < d.offset]
    after = [s for s in spans if s[0] > d.offset]
    lo = max((s[2] for s in before), default=None)
    hi = min((s[1] for s in after), default=None)
    lo_ok = min((s[1] for s in before), default=lo)
    hi_ok = max((s[2] for s in after), default=hi)

    def sane(a: int, b: int) -> bool:
        return a <= b and (lo_ok is None or a >= lo_ok) and (hi_ok is None or b <= hi_ok)

    found: tuple[int, int, str] | None = None
    ci = index.get(d.offset)
    if ci is not None and sane(ci.message_start_time, ci.message_end_time):
        found = (ci.message_start_time, ci.message_end_time, "chunk index")
    elif head is not None and sane(head.message_start_time, head.message_end_time):
        found = (head.message_start_time, head.message_end_time, "chunk header")
    elif lo is not None or hi is not None:
        a = lo if lo is not None else 0
        b = hi if hi is not None else None
        if b is None:
            return Damage(d.offset, d.length, d.what, d.reason, a * 1e-9, math.inf, "neighbouring chunks")
        found = (a, b, "neighbouring chunks")
    if found is None:
        return d
    return Damage(d.offset, d.length, d.what, d.reason, found[0] * 1e-9, found[1] * 1e-9, found[2])
