"""Test support: the tlog record walk written record by record in plain Python (the reference framing).

This is the documented rule of :func:`drivers.mavlink.framing.scan_tlog`, one record at a time: a record
is taken when its frame starts with a magic byte and the next record's frame starts with one too (or the
buffer ends there); otherwise the walk resyncs at the next magic byte preceded by a plausible stamp whose
frame lines up with a next record.  The vectorised scan must give the same records, stamps and counts.
"""

from __future__ import annotations

MAGIC_V1, MAGIC_V2, MIN_FRAME = 0xFE, 0xFD, 8


def _frame_length(buf: bytes, at: int) -> int:
    m = buf[at]
    if m == MAGIC_V2:
        return 12 + buf[at + 1] + (13 if buf[at + 2] & 0x01 else 0)
    if m == MAGIC_V1:
        return 8 + buf[at + 1]
    return 0


def _next_magic(buf: bytes, start: int) -> int:
    a, b = buf.find(b"\xfd", start), buf.find(b"\xfe", start)
    if a < 0:
        return b
    if b < 0:
        return a
    return min(a, b)


def _plausible(buf: bytes, at: int) -> bool:
    return 10**14 <= int.from_bytes(buf[at:at + 8], "big") <= 10**17


def reference_scan(buf: bytes) -> tuple[list[int], list[int], int, bool]:
    """(frame starts, stamps in µs, bad bytes, truncated) of a tlog buffer, record by record."""
    n = len(buf)
    starts: list[int] = []
    stamps: list[int] = []
    bad, truncated, pos = 0, False, 0
    while pos + 8 + MIN_FRAME <= n:
        flen = _frame_length(buf, pos + 8)
        end = pos + 8 + flen
        if flen and (end == n or (end + 10 <= n and buf[end + 8] in (MAGIC_V1, MAGIC_V2))):
            ts = int.from_bytes(buf[pos:pos + 8], "big")
            if not 10**14 <= ts <= 10**17:
                ts = stamps[-1] if stamps else 0
            starts.append(pos + 8)
            stamps.append(ts)
            pos = end
            continue
        if flen and end > n and pos == (starts[-1] + _frame_length(buf, starts[-1]) if starts else 0):
            truncated = True
            break
        search = pos + 1
        while True:
            m = _next_magic(buf, max(search, 8))
            if m < 0 or m + MIN_FRAME > n:
                m = -1
                break
            flen = _frame_length(buf, m) if m + 2 < n else 0
            end = m + flen
            if flen and _plausible(buf, m - 8) and (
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
    if stamps and stamps[0] == 0:
        good = [s for s in stamps if s]
        fill = good[0] if good else 0
        for i, s in enumerate(stamps):
            if s:
                break
            stamps[i] = fill
    return starts, stamps, bad, truncated
