"""Writing ArduPilot DataFlash (.bin) logs: FMT records first, then UNIT / MULT / FMTU, then data records.

The layout is the one ArduPilot's logger writes and pymavlink's ``DFReader_binary`` and ``mavlogdump.py``
read (see :mod:`drivers.onboard.dataflash_format`).  Records are packed in bulk with numpy.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import BinaryIO

import numpy as np
from numpy.typing import ArrayLike

from drivers.mavlink.errors import TelemetryConfigError, TelemetryError
from drivers.onboard.dataflash_format import (
    FMT,
    FMTU,
    HEAD,
    IMU,
    MULT,
    MULTIPLIERS,
    UNIT,
    UNIT_LABELS,
    DataFlashFormat,
    scale_of,
)


def _record_array(fmt: DataFlashFormat, n: int) -> np.ndarray:
    dt = np.dtype([("_h1", "u1"), ("_h2", "u1"), ("_id", "u1"), *[(k, fmt.dtype.fields[k][0])  # type: ignore[index]
                                                                  for k in fmt.columns]])
    rec = np.zeros(n, dtype=dt)
    rec["_h1"], rec["_h2"], rec["_id"] = HEAD[0], HEAD[1], fmt.type_id
    return rec


class DataFlashWriter:
    """Context manager writing a DataFlash log.

    Parameters
    ----------
    target
        File path (created / truncated) or a binary stream.
    formats
        Record types to declare (default: ArduPilot's ``IMU``).  Their FMT records are written at once,
        after the FMT of FMT; with ``units`` the UNIT, MULT and FMTU records follow (for types that
        give units and multipliers).
    units
        Write UNIT / MULT / FMTU records (as ArduPilot does; they tell readers the instance column).
    start_us
        ``TimeUS`` of those records: when logging started (µs since boot).  Readers count times from
        the first timestamped record, so data records should not be older.
    """

    def __init__(self, target: str | Path | BinaryIO, formats: Sequence[DataFlashFormat] = (IMU,),
                 units: bool = True, start_us: int = 0) -> None:
        self._own = isinstance(target, str | Path)
        if isinstance(target, str | Path):
            try:
                self._fh: BinaryIO = Path(target).open("wb")
            except OSError as exc:
                raise TelemetryError(f"{target}: cannot write DataFlash log ({exc.strerror})") from None
        else:
            self._fh = target
        declared = [FMT, *((UNIT, MULT, FMTU) if units else ()), *formats]
        ids = [f.type_id for f in declared]
        names = [f.name for f in declared]
        if len(set(ids)) != len(ids) or len(set(names)) != len(names):
            raise TelemetryConfigError("DataFlash writer: two formats share a type id or a name")
        self.formats: dict[str, DataFlashFormat] = {f.name: f for f in declared}
        self.records = 0
        self._closed = False
        self.write_rows("FMT", {"Type": [f.type_id for f in declared], "Length": [f.length for f in declared],
                                "Name": [f.name for f in declared], "Format": [f.format for f in declared],
                                "Columns": [",".join(f.columns) for f in declared]})
        if units:
            with_units = [f for f in formats if f.units]
            used_u = sorted({c for f in with_units for c in f.units})
            used_m = sorted({c for f in with_units for c in f.multipliers})
            for c in used_u + used_m:
                if c not in UNIT_LABELS and c not in MULTIPLIERS:
                    raise TelemetryConfigError(f"DataFlash writer: unit or multiplier id {c!r} not known")
            if used_u:
                self.write_rows("UNIT", {"TimeUS": start_us, "Id": [ord(c) for c in used_u],
                                         "Label": [UNIT_LABELS[c] for c in used_u]})
            if used_m:
                self.write_rows("MULT", {"TimeUS": start_us, "Id": [ord(c) for c in used_m],
                                         "Mult": [MULTIPLIERS[c] for c in used_m]})
            if with_units:
                self.write_rows("FMTU", {"TimeUS": start_us, "FmtType": [f.type_id for f in with_units],
                                         "UnitIds": [f.units for f in with_units],
                                         "MultIds": [f.multipliers for f in with_units]})

    def write_rows(self, name: str, columns: Mapping[str, ArrayLike]) -> int:
        """Write records of type ``name``, one per row of ``columns`` (in the given order).

        Parameters
        ----------
        name
            A declared format's name.
        columns
            Column name → values (scalars broadcast; omitted columns are 0 / empty).  Values are physical:
            columns with a scaled format character (``c C e E L``) are divided by their scale and rounded.

        Returns
        -------
        int
            Records written.
        """
        if self._closed:
            raise TelemetryError("DataFlash writer: already closed")
        fmt = self.formats.get(name)
        if fmt is None:
            raise TelemetryConfigError(f"DataFlash writer: format {name!r} not declared")
        for key in columns:
            if key not in fmt.columns:
                raise TelemetryConfigError(f"DataFlash writer: {name} has no column {key!r}")
        values = {k: np.asarray(v) for k, v in columns.items()}
        sizes = {v.shape[0] for k, v in values.items()
                 if v.ndim > (1 if fmt.format[fmt.columns.index(k)] == "a" else 0)}
        if len(sizes) > 1:
            raise TelemetryConfigError(f"DataFlash writer: {name} columns of different lengths {sorted(sizes)}")
        n = sizes.pop() if sizes else 1
        rec = _record_array(fmt, n)
        for k, v in values.items():
            char = fmt.format[fmt.columns.index(k)]
            scale = scale_of(char)
            if char in "nNZ":
                v = np.char.encode(v.astype(str), "ascii") if v.dtype.kind == "U" else v
            elif scale is not None:
                v = np.rint(v.astype(np.float64) / scale)
            rec[k] = v
        self._fh.write(rec.tobytes())
        self.records += n
        return n

    def write_merged(self, name: str, blocks: Sequence[Mapping[str, ArrayLike]], time_column: str = "TimeUS") -> int:
        """Write several column sets of one type (e.g. IMU instances 0 and 1) interleaved by ``time_column``.

        Rows are sorted by time, stably: at equal times the blocks keep their order.
        """
        fmt = self.formats.get(name)
        if fmt is None:
            raise TelemetryConfigError(f"DataFlash writer: format {name!r} not declared")
        if not blocks:
            return 0
        lengths = [np.asarray(b[time_column]).size for b in blocks]
        merged: dict[str, np.ndarray] = {}
        for col in fmt.columns:
            if any(col in b for b in blocks):
                merged[col] = np.concatenate([np.broadcast_to(np.asarray(b.get(col, 0)), (m,))
                                              for b, m in zip(blocks, lengths, strict=True)])
        order = np.argsort(merged[time_column], kind="stable")
        return self.write_rows(name, {k: v[order] for k, v in merged.items()})

    def close(self) -> None:
        """Flush and close (the stream too when the writer opened it)."""
        if not self._closed:
            self._closed = True
            self._fh.flush()
            if self._own:
                self._fh.close()

    def __enter__(self) -> DataFlashWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def imu_block(instance: int, time_s: ArrayLike, accel: ArrayLike, gyro: ArrayLike,
              start_us: int = 0) -> dict[str, np.ndarray]:
    """Columns of ArduPilot ``IMU`` records of one instance.

    Parameters
    ----------
    instance
        The ``I`` column.
    time_s : (n,) array
        Sample times (s); ``TimeUS`` = ``start_us`` + round(time_s × 1e6).
    accel, gyro : (n, 3) arrays
        Specific force (m/s²) and angular rate (rad/s) along the sensor's x, y, z.
    """
    t = np.asarray(time_s, dtype=np.float64)
    a = np.asarray(accel, dtype=np.float64)
    g = np.asarray(gyro, dtype=np.float64)
    if a.shape != (t.size, 3) or g.shape != (t.size, 3):
        raise TelemetryConfigError(f"IMU block: expected (n, 3) accel and gyro for {t.size} times")
    out: dict[str, np.ndarray] = {"TimeUS": (start_us + np.rint(t * 1e6)).astype(np.uint64),
                                  "I": np.full(t.size, instance, np.uint8)}
    for i, ax in enumerate("XYZ"):
        out[f"Acc{ax}"] = a[:, i]
        out[f"Gyr{ax}"] = g[:, i]
    return out


def write_imu_log(target: str | Path | BinaryIO, imus: Mapping[int, tuple[ArrayLike, ArrayLike, ArrayLike]],
                  start_us: int = 0) -> int:
    """Write a DataFlash log of ArduPilot ``IMU`` records, the instances interleaved by time.

    Parameters
    ----------
    target
        File path or binary stream.
    imus
        Instance → (time_s (n,) s since ``start_us``, accel (n, 3) m/s², gyro (n, 3) rad/s).
    start_us
        Boot time (µs) at which logging starts: the UNIT / MULT / FMTU records' ``TimeUS``.

    Returns
    -------
    int
        Records written, FMT and unit records included.
    """
    with DataFlashWriter(target, (IMU,), start_us=start_us) as w:
        w.write_merged("IMU", [imu_block(k, t, a, g, start_us) for k, (t, a, g) in sorted(imus.items())])
        return w.records
