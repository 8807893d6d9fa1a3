"""LabVIEW measurement text files (``.lvm``): channels, units and sample interval.

Reads the "Multi_Headings" text format that LabVIEW's *Write To Measurement File* writes, with either
decimal separator (the ``Decimal_Separator`` header field) and tab-separated columns.  Only the
first segment is read.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ident.errors import InputError
from ident.linalg import FloatArray


@dataclass(frozen=True)
class LvmRecord:
    """Channels of one LVM segment.

    Attributes
    ----------
    names, units : tuple of str
        Channel names and unit labels (``Y_Unit_Label``), one per channel.
    delta_s : float
        Sample interval (s).
    data : (n_samples, n_channels) array
    """

    names: tuple[str, ...]
    units: tuple[str, ...]
    delta_s: float
    data: FloatArray

    def channel(self, index: int) -> FloatArray:
        """Samples of channel ``index``, shape (n_samples,)."""
        return np.asarray(self.data[:, index], float)


def read_lvm(path: str | Path) -> LvmRecord:
    """Read the first segment of a LabVIEW ``.lvm`` text file.

    Raises
    ------
    InputError
        Not an LVM file, or its segment header lacks ``Delta_X`` or the channel names.
    """
    path = Path(path)
    try:
        lines = path.read_text(encoding="latin-1").splitlines()
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from exc
    if not lines or not lines[0].startswith("LabVIEW Measurement"):
        raise InputError(f"{path}: not a LabVIEW measurement file")
    comma = any(ln.split("\t")[:2] == ["Decimal_Separator", ","] for ln in lines[:20])
    ends = [i for i, ln in enumerate(lines) if ln.startswith("***End_of_Header***")]
    if len(ends) < 2:
        raise InputError(f"{path}: LVM segment header missing")
    fields = {ln.split("\t")[0]: [c for c in ln.split("\t")[1:]] for ln in lines[ends[0] + 1: ends[1]]}

    def num(text: str) -> float:
        return float(text.replace(",", ".") if comma else text)

    if "Delta_X" not in fields:
        raise InputError(f"{path}: LVM segment header has no Delta_X")
    heading = lines[ends[1] + 1].split("\t")
    names = tuple(c for c in heading[1:] if c and c != "Comment")
    n = len(names)
    units = tuple((fields.get("Y_Unit_Label", []) + [""] * n)[:n])
    rows = []
    for ln in lines[ends[1] + 2:]:
        if ln.startswith("***End_of_Header***") or ln.startswith("LabVIEW Measurement"):
            break
        cells = ln.split("\t")[1: 1 + n]
        if len(cells) == n and all(cells):
            rows.append([num(c) for c in cells])
    if not rows:
        raise InputError(f"{path}: LVM segment has no samples")
    return LvmRecord(names, units, num(fields["Delta_X"][0]), np.asarray(rows, float))
