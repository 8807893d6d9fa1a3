"""Size limits on UFF input, checked before pyuff parses or allocates anything.

pyuff reads the whole file, then splits every record into lines (also to read only its header), and
turns a record's values into Python floats before NumPy sees them.  The limits keep that bounded:

=========================  =====================  ==============================================
limit                      value                  checked
=========================  =====================  ==============================================
file size                  256 MiB                ``stat`` before the file is opened
records                    10 000                 scan for record delimiters (pyuff's rule)
lines per record           2²² = 4 194 304        the same scan (line breaks as pyuff splits them,
                                                  in binary records too)
points per record          2²³ = 8 388 608        the header's count and what the record's bytes
                                                  can hold, before the data are parsed
=========================  =====================  ==============================================

Points are samples for a time history and frequency lines for an FRF.  Going over any limit is bad
input (one line naming the file, the record and the limit; exit 2).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ident.errors import InputError

MAX_FILE_BYTES = 256 * 2**20
MAX_RECORDS = 10_000
MAX_LINES_PER_RECORD = 2**22
MAX_POINTS_PER_RECORD = 2**23
_DELIM = b"    -1"
_BLANKS = b" " * 74


@dataclass(frozen=True)
class RecordExtent:
    """Where one record lies in the file.

    Attributes
    ----------
    start, end : int
        Byte offsets of its opening ``-1`` line and of the byte before its closing one.
    lines : int
        Lines pyuff's ``splitlines`` makes of it.
    binary : bool
        A ``58b`` (binary) record.
    """

    start: int
    end: int
    lines: int
    binary: bool

    @property
    def n_bytes(self) -> int:
        """Length in bytes."""
        return self.end - self.start + 1


def scan_records(path: Path) -> list[RecordExtent]:
    """The records of a UFF file, found as pyuff finds them, with every limit but the points checked.

    Raises
    ------
    InputError
        The file is larger than :data:`MAX_FILE_BYTES`, has more than :data:`MAX_RECORDS` records, or
        a record has more than :data:`MAX_LINES_PER_RECORD` lines.
    """
    size = path.stat().st_size
    if size > MAX_FILE_BYTES:
        raise InputError(f"{path}: {size} bytes, more than the UFF file size limit of {MAX_FILE_BYTES} bytes "
                         f"({MAX_FILE_BYTES // 2**20} MiB)")
    data = path.read_bytes()
    n = len(data)
    marks: list[int] = []
    pos = data.find(_DELIM)
    while pos != -1:
        after = pos + 6
        if after == n or (after < n and data[after] in (10, 13)) or data[after:pos + 80] == _BLANKS:
            marks.append(pos)
            if len(marks) > 2 * MAX_RECORDS + 1:
                raise InputError(f"{path}: more than {MAX_RECORDS} records, the UFF record limit")
        pos = data.find(_DELIM, pos + 1)
    extents = []
    for k in range(len(marks) // 2):
        start, end = marks[2 * k], marks[2 * k + 1] - 1
        second = data.find(b"\n", start + 6, end + 1)
        binary = second != -1 and data[second + 1:second + 8].rstrip().lower().endswith(b"b")
        # pyuff splits every record into lines (bytes.splitlines: \n, \r and \r\n), binary ones too.
        lines = (data.count(b"\n", start, end + 1) + data.count(b"\r", start, end + 1)
                 - data.count(b"\r\n", start, end + 1))
        if lines > MAX_LINES_PER_RECORD:
            raise InputError(f"{path}: record {k + 1} has {lines} lines, more than the limit of "
                             f"{MAX_LINES_PER_RECORD} lines per UFF record")
        extents.append(RecordExtent(start, end, lines, binary))
    return extents


def check_points(path: Path, record: int, extent: RecordExtent, header: dict[str, object]) -> int:
    """Points in a dataset-58 record (from its header and its size), within :data:`MAX_POINTS_PER_RECORD`.

    Parameters
    ----------
    record
        1-based record number, for the message.
    header
        pyuff's header-only parse of the record.

    Returns
    -------
    int
        The larger of the header's point count and the most points the record's bytes can hold.
    """
    claimed = _int(header.get("num_pts"))
    ord_type = _int(header.get("ord_data_type"))
    even = _int(header.get("abscissa_spacing")) == 1
    complex_ = ord_type in (5, 6)
    if extent.binary:
        value_bytes = 4 if ord_type in (2, 5) else 8
        values = extent.n_bytes // value_bytes
    else:
        # Values per line of pyuff's formats: 6E13.5 (single precision), 4E20.12 (double, evenly
        # spaced), 2(E13.5,E20.12) (real, uneven), E13.5,2E20.12 (complex, uneven).
        per_line = 6 if ord_type in (2, 5) else (3 if ord_type == 6 and not even else 4)
        values = per_line * max(extent.lines - 13, 0)
    per_point = (2 if complex_ else 1) + (0 if even else 1)
    held = values // per_point
    points = max(claimed, held)
    if points > MAX_POINTS_PER_RECORD:
        what = f"claims {claimed}" if claimed >= held else f"can hold up to {held}"
        raise InputError(f"{path}: record {record} {what} points, more than the limit of "
                         f"{MAX_POINTS_PER_RECORD} points per UFF record")
    return points


def _int(value: object) -> int:
    try:
        return int(value)  # type: ignore[call-overload]
    except (TypeError, ValueError):
        return 0
