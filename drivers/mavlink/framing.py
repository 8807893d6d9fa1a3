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
CRC_BLOCK = 8_192  # frames of one length whose CRC runs together (their bytes stay in cache)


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


CANDIDATE_CHUNK = 1 << 18  # bytes searched for records at once (bounded temporary memory, stays in cache)
HEAD_BYTES = 18  # record bytes read per accepted record: 8 stamp bytes, then a MAVLink 2 header up to its msgid


def _accepted_records(raw: NDArray[np.uint8]) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.uint8]]:
    """The records a walk can stand on: offsets, ends and first HEAD_BYTES bytes (rows).

    A candidate is an offset p with a magic byte at p + 8 and room for the smallest frame after it; it is
    accepted when its record (by the frame's length byte) ends at the buffer's end or where the next
    record's magic byte follows.  The buffer is taken CANDIDATE_CHUNK bytes at a time, so that each piece
    is still in cache when its candidates' length bytes, the byte after them and their heads are read.
    """
    n = raw.size
    last = n - 8 - _MIN_FRAME  # largest p with p + 8 + _MIN_FRAME <= n
    if last < 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros((0, HEAD_BYTES), np.uint8)
    at_parts, end_parts, head_parts = [], [], []
    three = np.uint8(3)
    shifted = np.empty(min(CANDIDATE_CHUNK, last + 1), dtype=np.uint8)
    magic = np.empty(shifted.size, dtype=bool)
    for a in range(0, last + 1, CANDIDATE_CHUNK):
        b = min(a + CANDIDATE_CHUNK, last + 1)
        np.add(raw[a + 8:b + 8], three, out=shifted[:b - a])  # 0xFD + 3 = 0, 0xFE + 3 = 1 (uint8 wraps)
        np.less(shifted[:b - a], 2, out=magic[:b - a])
        cand = np.flatnonzero(magic[:b - a])
        cand += a
        end = cand + _record_size(window_rows(raw[8:], cand, 3))
        probe = end + 8  # where the next record's magic byte is (inside the buffer when probe + 2 <= n)
        inside = probe <= n - 2
        np.minimum(probe, n - 1, out=probe)
        accept = np.flatnonzero((end == n) | (inside & ((raw[probe] + three) < 2)))
        at_parts.append(cand[accept])
        end_parts.append(end[accept])
        head_parts.append(window_rows(raw, at_parts[-1], HEAD_BYTES))
    return np.concatenate(at_parts), np.concatenate(end_parts), np.concatenate(head_parts)


def _record_size(first: NDArray[np.uint8]) -> NDArray[np.int16]:
    """Bytes of the records (stamp and frame) whose frames start with the rows of ``first``.

    ``first`` holds each frame's magic, length and incompatibility-flags bytes, as (frames, 3) rows.
    """
    frame: NDArray[np.int16] = np.where(first[:, 0] == MAGIC_V2,
                                        np.where(first[:, 2] & 0x01, np.int16(12 + 13), np.int16(12)),
                                        np.int16(8))
    frame += first[:, 1]
    frame += 8
    return frame


def _windows(raw: NDArray[np.uint8], width: int) -> NDArray[np.void]:
    """Every ``width``-byte window of ``raw`` as one item of a (raw.size − width + 1,) array (no copy).

    Indexing it with an array of offsets copies whole rows at once, faster than a sliding window view.
    """
    return np.ndarray((raw.size - width + 1,), dtype=np.dtype((np.void, width)), buffer=raw, strides=(1,))


def window_rows(raw: NDArray[np.uint8], at: NDArray[np.int64], width: int) -> NDArray[np.uint8]:
    """Bytes ``raw[at[i] : at[i] + width]`` as rows of a (len(at), width) array, zero past the buffer's end.

    One gather of whole rows (no copy of the buffer); the few rows that run past the end come from a small
    zero-padded copy of the tail.  The result is always a new, writable, C-contiguous array.
    """
    if at.size == 0:
        return np.zeros((0, width), dtype=np.uint8)
    if raw.size >= width and int(at.max()) + width <= raw.size:
        return _windows(raw, width)[at].view(np.uint8).reshape(at.size, width)
    full = at + width <= raw.size
    out = np.zeros((at.size, width), dtype=np.uint8)
    if raw.size >= width:
        out[full] = _windows(raw, width)[at[full]].view(np.uint8).reshape(-1, width)
    if not full.all():
        lo = max(int(at[~full].min()), 0)
        tail = np.concatenate([raw[lo:], np.zeros(width, dtype=np.uint8)])
        out[~full] = _windows(tail, width)[at[~full] - lo].view(np.uint8).reshape(-1, width)
    return out


def _path_by_doubling(succ: NDArray[np.int64], first: int, stop: int) -> NDArray[np.int64]:
    """Nodes first, succ[first], succ[succ[first]], … up to (not including) ``stop``, by pointer doubling.

    ``succ`` maps every node to a later one or to ``stop`` (which maps to itself).
    """
    if first == stop:
        return np.zeros(0, dtype=np.int64)
    path = np.array([first], dtype=np.int64)
    jump = succ
    while path[-1] != stop:
        path = np.concatenate([path, jump[path]])  # path[k] = node k steps on: append k + 2^t
        jump = jump[jump]
    return path[: int(np.searchsorted(path == stop, True))] if (path == stop).any() else path


def _path_from(succ: NDArray[np.int64], first: int, stop: int, breaks: NDArray[np.int64]) -> NDArray[np.int64]:
    """Nodes first, succ[first], succ[succ[first]], … up to (not including) ``stop``.

    ``succ`` maps every node 0 … stop − 1 to a later one or to ``stop``; ``breaks`` are, in order, the
    nodes k with ``succ[k] != k + 1``.  Most nodes lead to the next one, so the walk is taken over the
    breaks only: from a break it runs through succ[break] and the nodes after it up to the next break,
    which the pointer doubling of :func:`_path_by_doubling` finds for all breaks at once; the runs in
    between are filled in as ranges.
    """
    if first == stop:
        return np.zeros(0, dtype=np.int64)
    then = succ[breaks]
    nxt = np.append(np.searchsorted(breaks, then), breaks.size)  # break reached next (breaks.size: none)
    run = _path_by_doubling(nxt, int(np.searchsorted(breaks, first)), breaks.size)
    entry = np.concatenate([np.array([first], dtype=np.int64), then[run]])  # where each run starts ...
    last = np.append(breaks[run], stop - 1)  # ... and ends (the last one at the end)
    if entry[-1] == stop:  # the walk left the last break for the end: no last run
        entry, last = entry[:-1], last[:-1]
    size = last - entry + 1
    path = np.ones(int(size.sum()), dtype=np.int64)  # steps of +1 inside a run, jumps between runs
    path[0] = first
    path[(np.cumsum(size) - size)[1:]] = entry[1:] - last[:-1]
    return np.cumsum(path, out=path)


def scan_tlog(buf: bytes) -> FrameIndex:
    """Find every record of a .tlog buffer.

    A record is accepted when its frame starts with a magic byte and the next record's frame starts with
    one too (or the buffer ends there): a corrupted length byte or stray magic byte does not line up with
    the record after it.  Otherwise the scan resyncs at the next magic byte preceded by a plausible stamp;
    the bytes skipped are counted as bad.

    The rule is applied record by record, but vectorised: for every magic byte of the buffer it is computed
    at once (numpy) which record a walk arriving there takes next (the following record, or the resync
    point after damage, or the end); the walk from the buffer's start is then read off that successor
    graph by pointer doubling over the records not simply followed by the next one (see :func:`_path_from`).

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
    raw = np.frombuffer(buf, dtype=np.uint8)
    three = np.uint8(3)
    at_acc, end, head = _accepted_records(raw)  # node k = accepted record k; node at_acc.size = the end
    stop = at_acc.size
    plausible = _plausible(head)
    resync_node = np.flatnonzero(plausible)
    resync_at = at_acc[resync_node]

    def node_at(pos: NDArray[np.int64], ends: bool) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """The node whose record starts at each offset of ``pos`` (−1 where none), and where it was searched.

        ``ends``: ``pos`` are the nodes' ends, so that node k is mostly followed by node k + 1 (tried first;
        the positions where that failed are returned as searched).
        """
        if stop == 0:
            return np.full(pos.size, -1, dtype=np.int64), np.arange(pos.size)
        if ends:
            node = np.arange(1, stop + 1)
            hit = np.zeros(stop, dtype=bool)
            np.equal(at_acc[1:], pos[:-1], out=hit[:-1])
            todo = np.flatnonzero(~hit)
            node[todo] = -1
        else:
            node = np.full(pos.size, -1, dtype=np.int64)
            todo = np.arange(pos.size)
        if todo.size:
            j = np.minimum(np.searchsorted(at_acc, pos[todo]), stop - 1)
            hit = at_acc[j] == pos[todo]
            node[todo[hit]] = j[hit]
        return node, todo

    def step(pos: NDArray[np.int64], ends: bool = False) -> tuple[NDArray[np.int64], NDArray[np.int64],
                                                                  NDArray[np.bool_], NDArray[np.int64]]:
        """Where a walk standing at record offsets ``pos`` goes.

        Returns the next node (or stop), the bad bytes skipped to get there, whether the record there is
        cut by the buffer's end, and the positions where :func:`node_at` had to search.
        """
        nxt, searched = node_at(pos, ends)  # an accepted record has room for a frame: live there
        rest = np.flatnonzero((nxt < 0) & (pos <= n - 8 - _MIN_FRAME))  # live, no accepted record there
        nxt[nxt < 0] = stop
        bad = np.zeros(pos.size, dtype=np.int64)
        cut = np.zeros(pos.size, dtype=bool)
        if rest.size:
            p = pos[rest]
            magic = (raw[p + 8] + three) < 2
            cut[rest] = magic & (p + _record_size(window_rows(raw, p + 8, 3)) > n)  # the last record is cut
            go = rest[~cut[rest]]
            r = np.searchsorted(resync_at, np.maximum(pos[go] + 1, 8) - 8)
            found = r < resync_node.size
            nxt[go[found]] = resync_node[r[found]]
            bad[go[found]] = resync_at[r[found]] - pos[go[found]]
        return nxt, bad, cut, searched

    succ, edge_bad, edge_cut, searched = step(end, ends=True)
    first, bad0, cut0, _ = step(np.zeros(1, dtype=np.int64))
    breaks = searched[succ[searched] != searched + 1]  # elsewhere node k + 1 follows node k
    path = _path_from(succ, int(first[0]), stop, breaks)
    if path.size:
        last = int(path[-1])
        final_pos = int(end[last])
        truncated = bool(edge_cut[last])
        bad = int(bad0[0]) + int((edge_bad[:last] if path.size == stop else edge_bad[path[:-1]]).sum())
    else:
        final_pos, truncated, bad = 0, bool(cut0[0]), int(bad0[0])
    if final_pos < n:
        bad += n - final_pos
        truncated = truncated or final_pos + 8 < n
    if path.size < stop:  # some nodes are off the walk (else path is 0, 1, …, stop − 1)
        head = window_rows(head.reshape(-1), path * HEAD_BYTES, HEAD_BYTES)
        plausible = plausible[path]
        at_acc = at_acc[path]
    st = np.minimum(_stamps(head), np.uint64(2**62)).view(np.int64)  # below 2**62: the same value
    if not plausible.all():  # a damaged stamp keeps the previous good one (0 before any)
        last_good = np.maximum.accumulate(np.where(plausible, np.arange(path.size), -1))
        st = np.where(last_good >= 0, st[np.maximum(last_good, 0)], 0).astype(np.int64)
        if st.size and st[0] == 0:
            good = np.flatnonzero(st)
            st[: good[0] if good.size else st.size] = st[good[0]] if good.size else 0
    return _index(buf, at_acc + 8, st, bad, truncated, head[:, 8:])


def _stamps(head: NDArray[np.uint8]) -> NDArray[np.uint64]:
    """The big-endian stamps (µs) that start the rows of ``head`` (records, HEAD_BYTES), without a copy."""
    return np.ndarray((head.shape[0],), dtype=">u8", buffer=head, strides=(HEAD_BYTES,))


def _plausible(head: NDArray[np.uint8]) -> NDArray[np.bool_]:
    """Whether the stamps of the rows of ``head`` read as wall-clock times in µs (between 1973 and 5138)."""
    stamp = _stamps(head)
    out: NDArray[np.bool_] = (stamp >= 10**14) & (stamp <= 10**17)
    return out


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
           truncated: bool, header: NDArray[np.uint8] | None = None) -> FrameIndex:
    """The index of complete frames at ``start``; ``header``: their first 10 bytes as rows, if already read."""
    raw = np.frombuffer(buf, dtype=np.uint8)
    if start.size == 0:
        z = np.zeros(0, dtype=np.int64)
        return FrameIndex(buf, z, z, np.zeros(0, np.uint8), z, z, z, z, z, z, bad, truncated)
    hd = window_rows(raw, start, 10) if header is None else header
    v2 = hd[:, 0] == MAGIC_V2
    every_v2 = bool(v2.all())
    no_v2 = not every_v2 and not v2.any()

    def at(off_v2: int, off_v1: int) -> NDArray[np.int64]:
        """Header byte ``off_v2`` of MAVLink 2 frames, ``off_v1`` of MAVLink 1 frames."""
        if every_v2 or no_v2:  # one framing version (the usual case): a plain column
            return hd[:, off_v2 if every_v2 else off_v1].astype(np.int64)
        return np.where(v2, hd[:, off_v2], hd[:, off_v1]).astype(np.int64)

    msgid = at(7, 5)
    if not no_v2:  # MAVLink 2 ids: 24 bits, little-endian
        id_bytes = np.zeros((start.size, 4), dtype=np.uint8)
        id_bytes[:, :3] = hd[:, 7:10]
        long_id = id_bytes.view("<u4")[:, 0].astype(np.int64)
        msgid = long_id if every_v2 else np.where(v2, long_id, msgid)
    return FrameIndex(
        buffer=buf, start=start, log_time_us=stamps, version=v2.astype(np.uint8) + np.uint8(1),
        payload_len=hd[:, 1].astype(np.int64), seq=at(4, 2), sysid=at(5, 3), compid=at(6, 4),
        msgid=msgid, header_len=np.where(v2, np.int64(10), np.int64(6)), bad_bytes=bad, truncated=truncated,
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


def _x25_pair_table() -> NDArray[np.uint16]:
    """Two bytes at once: after bytes b0, b1 the CRC is T2[crc ^ (b0 | b1 << 8)] (65 536 entries)."""
    v = np.arange(65536, dtype=np.uint32)
    t = _X25.astype(np.uint32)
    first = t[v & 0xFF]
    return ((first >> 8) ^ t[((v >> 8) ^ first) & 0xFF]).astype(np.uint16)


_X25_PAIR = _x25_pair_table()


def _x25_step(crc: NDArray[np.uint16], byte: NDArray[np.uint8] | NDArray[np.uint16]) -> NDArray[np.uint16]:
    out: NDArray[np.uint16] = (crc >> 8) ^ _X25[(crc ^ byte) & 0xFF]
    return out


def _crc_ok(start: NDArray[np.int64], covered: NDArray[np.int64], extra: NDArray[np.uint16],
            raw: NDArray[np.uint8]) -> NDArray[np.bool_]:
    """CRC check of the frames at ``start`` in ``raw``, frames of one covered length at a time.

    ``covered`` is each frame's byte count after the magic byte and before the CRC, ``extra`` its
    message's CRC extra byte.  Each group's bytes are gathered as rows, turned into little-endian byte
    pairs, transposed so that pair j of every frame is contiguous, and run through the two-byte table; an
    odd last byte and the CRC extra byte take one single-byte step each.
    """
    ok = np.empty(start.size, dtype=bool)
    by_length = np.argsort(covered.astype(np.int16), kind="stable")  # at most 264: a radix sort
    count = np.bincount(covered)
    lengths = np.flatnonzero(count)
    for length, group in zip(lengths.tolist(), np.split(by_length, np.cumsum(count[lengths])[:-1]), strict=True):
        cov = int(length)
        pairs = cov // 2
        width = 2 * pairs + 2 if cov % 2 == 0 else cov + 3  # even: the rows read as little-endian pairs
        for c0 in range(0, group.size, CRC_BLOCK):  # blocks that stay in cache
            sel = group[c0:c0 + CRC_BLOCK]
            rows = window_rows(raw, start[sel] + 1, width)  # covered bytes, then the stored CRC
            words = rows.view("<u2")  # (frames, width / 2)
            columns = words[:, :pairs].T.copy()  # (pairs, frames)
            crc = np.full(sel.size, 0xFFFF, dtype=np.uint16)
            for j in range(pairs):
                crc = np.take(_X25_PAIR, crc ^ columns[j])
            if cov % 2:
                crc = _x25_step(crc, rows[:, cov - 1])
                stored = rows[:, cov].astype(np.uint16) | (rows[:, cov + 1].astype(np.uint16) << 8)
            else:
                stored = words[:, pairs]
            ok[sel] = stored == _x25_step(crc, extra[sel])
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
    rows_all = None if todo.all() else np.flatnonzero(todo)  # all: chunks are slices, no gathers
    for c0 in range(0, n if rows_all is None else rows_all.size, CRC_CHUNK):  # bounded memory for long logs
        idx = slice(c0, c0 + CRC_CHUNK) if rows_all is None else rows_all[c0:c0 + CRC_CHUNK]
        valid[idx] = _crc_ok(index.start[idx], index.header_len[idx] - 1 + index.payload_len[idx],
                             table[mid[idx]].astype(np.uint16), raw)
    return valid, known
