"""MAVLink 1 / 2 framing of telemetry logs (.tlog) on a whole buffer, with vectorised CRC checks.

A .tlog is a sequence of records: an 8-byte big-endian timestamp (µs since 1970, the ground station's
receive time) followed by one MAVLink frame.  :func:`scan_tlog` walks the records in one pass, resyncing
on bad bytes (a record is accepted only when its frame starts with a MAVLink magic byte and its timestamp
is plausible), and :func:`check_crc` verifies every frame's CRC-16/MCRF4XX (with the message's CRC extra
byte from pymavlink's dialect) for all frames at once, column by column.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD
_MIN_FRAME = 8  # smallest MAVLink 1 frame (empty payload)
MAX_FRAME = 12 + 255 + 13  # largest MAVLink 2 frame (signed)
CRC_CHUNK = 262_144  # frames checked at once


@dataclass(frozen=True)
class FrameIndex:
    """Where the frames of a buffer are, and their header fields (one entry per frame, file order).

    Attributes
    ----------
    buffer : bytes
        The scanned bytes.
    start : (n,) int64 array
        Offset of each frame's magic byte in ``buffer``.
    log_time_us : (n,) int64 array
        The record's tlog timestamp (µs since 1970); 0 for raw streams.
    version : (n,) uint8 array
        1 or 2.
    payload_len, seq, sysid, compid : (n,) int arrays
        Header fields.
    msgid : (n,) int64 array
        Message id (24 bit in MAVLink 2, 8 bit in MAVLink 1).
    header_len : (n,) int64 array
        Bytes before the payload (6 in MAVLink 1, 10 in MAVLink 2).
    bad_bytes : int
        Bytes skipped because no plausible record started there (including a cut final record).
    truncated : bool
        Whether the buffer ends inside a record.
    """

    buffer: bytes
    start: NDArray[np.int64]
    log_time_us: NDArray[np.int64]
    version: NDArray[np.uint8]
    payload_len: NDArray[np.int64]
    seq: NDArray[np.int64]
    sysid: NDArray[np.int64]
    compid: NDArray[np.int64]
    msgid: NDArray[np.int64]
    header_len: NDArray[np.int64]
    bad_bytes: int
    truncated: bool

    def __len__(self) -> int:
        return int(self.start.size)


def _frame_length(buf: bytes, at: int) -> int:
    """Length of the frame whose magic byte is at ``at`` (0 when ``buf[at]`` is not a magic byte)."""
    m = buf[at]
    if m == MAGIC_V2:
        return 12 + buf[at + 1] + (13 if buf[at + 2] & 0x01 else 0)
    if m == MAGIC_V1:
        return 8 + buf[at + 1]
    return 0


def _next_magic(buf: bytes, start: int) -> int:
    """Offset of the next MAVLink magic byte at or after ``start`` (−1 when there is none)."""
    a = buf.find(b"\xfd", start)
    b = buf.find(b"\xfe", start)
    if a < 0:
        return b
    if b < 0:
        return a
    return min(a, b)


def _plausible_stamp(buf: bytes, at: int) -> bool:
    """Whether the 8 bytes at ``at`` read as a wall-clock stamp in µs (between 1973 and 5138)."""
    return 10**14 <= int.from_bytes(buf[at:at + 8], "big") <= 10**17


def scan_tlog(buf: bytes) -> FrameIndex:
    """Find every record of a .tlog buffer.

    A record is accepted when its frame starts with a magic byte and the next record's frame starts with
    one too (or the buffer ends there): a corrupted length byte or stray magic byte does not line up with
    the record after it.  Otherwise the scan resyncs at the next magic byte preceded by a plausible stamp;
    the bytes skipped are counted as bad.

    Parameters
    ----------
    buf
        The whole file.

    Returns
    -------
    FrameIndex
        Frames in file order; CRCs are not checked yet (see :func:`check_crc`).
    """
    n = len(buf)
    starts: list[int] = []
    stamps: list[int] = []
    bad = 0
    truncated = False
    pos = 0
    from_bytes = int.from_bytes
    while pos + 8 + _MIN_FRAME <= n:
        m = buf[pos + 8]
        if m == MAGIC_V2:
            flen = 12 + buf[pos + 9] + (13 if buf[pos + 10] & 0x01 else 0)
        elif m == MAGIC_V1:
            flen = 8 + buf[pos + 9]
        else:
            flen = 0
        end = pos + 8 + flen
        if flen and (end == n or (end + 10 <= n and (buf[end + 8] == MAGIC_V2 or buf[end + 8] == MAGIC_V1))):
            ts = from_bytes(buf[pos:pos + 8], "big")
            if not 10**14 <= ts <= 10**17:  # a damaged stamp: keep the previous one (0 = none yet)
                ts = stamps[-1] if stamps else 0
            starts.append(pos + 8)
            stamps.append(ts)
            pos = end
            continue
        if flen and end > n and pos == (starts[-1] + _frame_length(buf, starts[-1]) if starts else 0):
            truncated = True  # the last record is cut
            break
        # resync at the next magic byte that has a plausible stamp before it and lines up with a next record
        search = pos + 1
        while True:
            m = _next_magic(buf, max(search, 8))
            if m < 0 or m + _MIN_FRAME > n:
                m = -1
                break
            flen = _frame_length(buf, m) if m + 2 < n else 0
            end = m + flen
            if flen and _plausible_stamp(buf, m - 8) and (
                    end == n or (end + 10 <= n and buf[end + 8] in (MAGIC_V1, MAGIC_V2))):
                break
            search = m + 1
        if m < 0:
            break
        bad += m - 8 - pos
        pos = m - 8
    if pos < n:
        bad += n - pos
        truncated = truncated or pos + 8 < n
    st = np.asarray(stamps, dtype=np.int64)
    if st.size and st[0] == 0:
        good = np.flatnonzero(st)
        st[: good[0] if good.size else st.size] = st[good[0]] if good.size else 0
    return _index(buf, np.asarray(starts, dtype=np.int64), st, bad, truncated)


def scan_stream(buf: bytes) -> FrameIndex:
    """Find the frames of a raw MAVLink byte stream (no tlog timestamps), e.g. one UDP datagram."""
    n = len(buf)
    starts: list[int] = []
    bad = 0
    pos = 0
    truncated = False
    while pos < n:
        m = _next_magic(buf, pos)
        if m < 0:
            bad += n - pos
            break
        bad += m - pos
        if m + 2 >= n:
            bad += n - m
            truncated = True
            break
        end = m + _frame_length(buf, m)
        if end > n:
            bad += n - m
            truncated = True
            break
        starts.append(m)
        pos = end
    arr = np.asarray(starts, dtype=np.int64)
    return _index(buf, arr, np.zeros(arr.size, dtype=np.int64), bad, truncated)


def _index(buf: bytes, start: NDArray[np.int64], stamps: NDArray[np.int64], bad: int,
           truncated: bool) -> FrameIndex:
    raw = np.frombuffer(buf, dtype=np.uint8)
    if start.size == 0:
        z = np.zeros(0, dtype=np.int64)
        return FrameIndex(buf, z, z, np.zeros(0, np.uint8), z, z, z, z, z, z, bad, truncated)
    magic = raw[start]
    v2 = magic == MAGIC_V2

    def at(off_v2: int, off_v1: int) -> NDArray[np.int64]:
        idx = np.where(v2, start + off_v2, start + off_v1)
        return raw[np.minimum(idx, raw.size - 1)].astype(np.int64)

    msgid = np.where(v2, at(7, 5) | (at(8, 5) << 8) | (at(9, 5) << 16), at(7, 5))
    return FrameIndex(
        buffer=buf, start=start, log_time_us=stamps, version=np.where(v2, 2, 1).astype(np.uint8),
        payload_len=raw[start + 1].astype(np.int64), seq=at(4, 2), sysid=at(5, 3), compid=at(6, 4),
        msgid=msgid, header_len=np.where(v2, 10, 6).astype(np.int64), bad_bytes=bad, truncated=truncated,
    )


@lru_cache(maxsize=1)
def crc_extra_table() -> NDArray[np.int64]:
    """CRC extra byte of every message id pymavlink's ardupilotmega dialect knows (−1 when unknown).

    Returns
    -------
    (max id + 1,) int64 array
        Index = message id, value = CRC extra (−1 for ids the dialect does not define).
    """
    from pymavlink.dialects.v20 import ardupilotmega as dialect

    ids = list(dialect.mavlink_map.keys())
    table = np.full(max(ids) + 1, -1, dtype=np.int64)
    for mid, cls in dialect.mavlink_map.items():
        table[mid] = cls.crc_extra
    return table


def _x25_table() -> NDArray[np.uint16]:
    """CRC-16/MCRF4XX (MAVLink's x25) byte table: crc' = (crc >> 8) ^ T[(crc ^ byte) & 0xFF]."""
    tab = np.zeros(256, dtype=np.uint16)
    for b in range(256):
        tmp = b
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        tab[b] = ((tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return tab


_X25 = _x25_table()


def _x25_step(crc: NDArray[np.uint16], byte: NDArray[np.uint8] | NDArray[np.uint16]) -> NDArray[np.uint16]:
    out: NDArray[np.uint16] = (crc >> 8) ^ _X25[(crc ^ byte) & 0xFF]
    return out


def _crc_ok(index: FrameIndex, idx: NDArray[np.int64], table: NDArray[np.int64],
            padded: NDArray[np.uint8]) -> NDArray[np.bool_]:
    """CRC check of frames ``idx`` (all with known ids); ``padded`` is the buffer plus MAX_FRAME zeros."""
    mid = index.msgid
    covered = index.header_len[idx] - 1 + index.payload_len[idx]  # bytes after the magic, before the CRC
    order = np.argsort(covered, kind="stable")
    cov_sorted = covered[order]
    start_s = index.start[idx][order] + 1
    extra_s = table[mid[idx][order]].astype(np.uint16)
    longest = int(cov_sorted[-1])
    width = longest + 2
    # every frame's bytes (and its stored CRC) as rows, columns contiguous: column j = byte j of each frame
    rows = np.lib.stride_tricks.sliding_window_view(padded, width)[start_s]
    cols = np.ascontiguousarray(rows.T)
    crc_s = np.full(idx.size, 0xFFFF, dtype=np.uint16)
    # column j: frames whose covered length is j take their CRC extra, longer ones take byte j
    for j in range(longest + 1):
        lo = int(np.searchsorted(cov_sorted, j, "left"))
        hi = int(np.searchsorted(cov_sorted, j, "right"))
        if hi > lo:
            crc_s[lo:hi] = _x25_step(crc_s[lo:hi], extra_s[lo:hi])
        if hi < idx.size:
            crc_s[hi:] = _x25_step(crc_s[hi:], cols[j, hi:])
    r = np.arange(idx.size)
    stored = rows[r, cov_sorted].astype(np.uint16) | (rows[r, cov_sorted + 1].astype(np.uint16) << 8)
    ok = np.empty(idx.size, dtype=bool)
    ok[order] = stored == crc_s
    return ok


def check_crc(index: FrameIndex, select: NDArray[np.bool_] | None = None) -> tuple[NDArray[np.bool_],
                                                                                   NDArray[np.bool_]]:
    """Verify the CRC of frames (all of them, or those where ``select`` is true).

    Returns
    -------
    valid : (n,) bool array
        CRC correct (false for unchecked, unknown or failed frames).
    known : (n,) bool array
        The message id is known to the dialect (its CRC could be checked).
    """
    n = len(index)
    table = crc_extra_table()
    mid = index.msgid
    known = (mid < table.size) & (table[np.minimum(mid, table.size - 1)] >= 0)
    valid = np.zeros(n, dtype=bool)
    todo = known if select is None else known & select
    if not todo.any():
        return valid, known
    raw = np.frombuffer(index.buffer, dtype=np.uint8)
    padded = np.concatenate([raw, np.zeros(MAX_FRAME, dtype=np.uint8)])
    rows_all = np.flatnonzero(todo)
    for c0 in range(0, rows_all.size, CRC_CHUNK):  # bounded memory for long logs
        idx = rows_all[c0:c0 + CRC_CHUNK]
        valid[idx] = _crc_ok(index, idx, table, padded)
    return valid, known
