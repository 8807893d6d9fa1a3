"""The ArduPilot DataFlash binary format: format characters, message formats, records as numpy dtypes.

A DataFlash log is a sequence of records, each ``0xA3 0x95 <type id>`` followed by the packed
little-endian fields of that type.  The record types are defined in the log itself by FMT records
(type 128, format ``BBnNZ``: Type, Length, Name[4], Format[16], Columns[64]; the first record of a log
is the FMT of FMT itself).  Optional UNIT / MULT / FMTU records give each column's unit and multiplier
(FMTU's unit string marks the instance column with ``#``).  Format characters, from ArduPilot's
``AP_Logger/LogStructure.h`` and pymavlink's ``DFReader.FORMAT_TO_STRUCT``:

``a`` int16[32], ``b`` int8, ``B`` uint8, ``g`` float16, ``h`` int16, ``H`` uint16, ``i`` int32,
``I`` uint32, ``f`` float32, ``d`` float64, ``n`` char[4], ``N`` char[16], ``Z`` char[64],
``c`` int16 × 0.01, ``C`` uint16 × 0.01, ``e`` int32 × 0.01, ``E`` uint32 × 0.01,
``L`` int32 × 1e-7 (latitude / longitude), ``M`` int8 (flight mode), ``q`` int64, ``Q`` uint64.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from drivers.mavlink.errors import TelemetryConfigError

HEAD = b"\xa3\x95"
FMT_TYPE = 0x80
FMT_LENGTH = 89

# format character → (numpy dtype, shape, scale applied on reading: stored × scale = value)
FORMAT_CHARS: dict[str, tuple[str, int, float | None]] = {
    "a": ("<i2", 32, None), "b": ("i1", 1, None), "B": ("u1", 1, None), "g": ("<f2", 1, None),
    "h": ("<i2", 1, None), "H": ("<u2", 1, None), "i": ("<i4", 1, None), "I": ("<u4", 1, None),
    "f": ("<f4", 1, None), "d": ("<f8", 1, None), "n": ("S4", 1, None), "N": ("S16", 1, None),
    "Z": ("S64", 1, None), "c": ("<i2", 1, 0.01), "C": ("<u2", 1, 0.01), "e": ("<i4", 1, 0.01),
    "E": ("<u4", 1, 0.01), "L": ("<i4", 1, 1e-7), "M": ("i1", 1, None), "q": ("<i8", 1, None),
    "Q": ("<u8", 1, None),
}


def record_dtype(fmt: str, columns: tuple[str, ...], where: str) -> np.dtype[Any]:
    """Packed numpy dtype of a record body (header excluded) with one field per column.

    Raises
    ------
    TelemetryConfigError
        Unknown format character, or as many columns as format characters not given.
    """
    if len(columns) != len(fmt):
        raise TelemetryConfigError(f"{where}: {len(fmt)} format characters but {len(columns)} columns")
    fields: list[tuple[str, str] | tuple[str, str, tuple[int]]] = []
    for c, col in zip(fmt, columns, strict=True):
        if c not in FORMAT_CHARS:
            raise TelemetryConfigError(f"{where}: unknown DataFlash format character {c!r}")
        code, count, _ = FORMAT_CHARS[c]
        fields.append((col, code, (count,)) if count > 1 else (col, code))
    return np.dtype(fields)


def scale_of(char: str) -> float | None:
    """Multiplier a reader applies to a stored value of format character ``char`` (None: none)."""
    return FORMAT_CHARS[char][2]


@dataclass(frozen=True)
class DataFlashFormat:
    """One record type: its id, name, format characters, columns and (optional) units and multipliers.

    Attributes
    ----------
    type_id : int
        Record type byte (0..255; 128 is FMT).
    name : str
        Up to 4 characters.
    format : str
        Up to 16 format characters, one per column.
    columns : tuple of str
        Column names (joined with commas: at most 64 characters).
    units, multipliers : str
        FMTU unit and multiplier ids, one character per column (``#`` marks the instance column); empty
        strings: no FMTU record for this type.
    """

    type_id: int
    name: str
    format: str
    columns: tuple[str, ...]
    units: str = ""
    multipliers: str = ""

    def __post_init__(self) -> None:
        where = f"DataFlash format {self.name!r}"
        if not 0 <= self.type_id <= 255:
            raise TelemetryConfigError(f"{where}: type id must be 0..255, got {self.type_id}")
        if not 1 <= len(self.name) <= 4 or not self.name.isascii():
            raise TelemetryConfigError(f"{where}: name must be 1..4 ASCII characters")
        if len(self.format) > 16 or len(",".join(self.columns)) > 64:
            raise TelemetryConfigError(f"{where}: at most 16 format characters and 64 characters of columns")
        if len(set(self.columns)) != len(self.columns):
            raise TelemetryConfigError(f"{where}: a column is named twice")
        dt = record_dtype(self.format, self.columns, where)
        if dt.itemsize + 3 > 255:
            raise TelemetryConfigError(f"{where}: a record is {dt.itemsize + 3} bytes, at most 255")
        for key, ids in (("units", self.units), ("multipliers", self.multipliers)):
            if ids and len(ids) != len(self.columns):
                raise TelemetryConfigError(f"{where}: {key} needs one character per column")

    @property
    def dtype(self) -> np.dtype[Any]:
        """Packed dtype of the body."""
        return record_dtype(self.format, self.columns, f"DataFlash format {self.name!r}")

    @property
    def length(self) -> int:
        """Record length including the 3 header bytes."""
        return int(self.dtype.itemsize) + 3


FMT = DataFlashFormat(FMT_TYPE, "FMT", "BBnNZ", ("Type", "Length", "Name", "Format", "Columns"))
# ids of the helper and IMU types below are this writer's choice (ArduPilot's numbers differ between
# versions); readers go by the FMT records, never by the numbers.
UNIT = DataFlashFormat(129, "UNIT", "QbZ", ("TimeUS", "Id", "Label"))
FMTU = DataFlashFormat(130, "FMTU", "QBNN", ("TimeUS", "FmtType", "UnitIds", "MultIds"))
MULT = DataFlashFormat(131, "MULT", "Qbd", ("TimeUS", "Id", "Mult"))
IMU = DataFlashFormat(132, "IMU", "QBffffffIIfBBHH",
                      ("TimeUS", "I", "GyrX", "GyrY", "GyrZ", "AccX", "AccY", "AccZ", "EG", "EA", "T", "GH", "AH",
                       "GHz", "AHz"), "s#EEEooo--O--zz", "F-000000-----00")
ACC = DataFlashFormat(133, "ACC", "QBQfff", ("TimeUS", "I", "SampleUS", "AccX", "AccY", "AccZ"), "s#sooo", "F-F000")
GYR = DataFlashFormat(134, "GYR", "QBQfff", ("TimeUS", "I", "SampleUS", "GyrX", "GyrY", "GyrZ"), "s#sEEE", "F-F000")

# ArduPilot's unit and multiplier ids used by the formats above (AP_Logger/LogStructure.h)
UNIT_LABELS = {"-": "", "#": "instance", "s": "s", "E": "rad/s", "o": "m/s/s", "O": "degC", "z": "Hz"}
MULTIPLIERS = {"-": 0.0, "0": 1.0, "F": 1e-6}
