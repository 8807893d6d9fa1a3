"""Typed access to TOML tables with one-line errors that name the file and the field.

Used by every description file of the project (isolator, bench, flight, procedure files).
"""

from __future__ import annotations

import difflib
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ident.errors import InputError
from ident.linalg import FloatArray

REQUIRED = object()


def load_toml(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file; a missing file or a syntax error raises :class:`InputError` naming it."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise InputError(f"{p}: no such file") from None
    except IsADirectoryError:
        raise InputError(f"{p}: is a directory, expected a TOML file") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{p}: not valid TOML ({exc})") from None
    except UnicodeDecodeError:
        raise InputError(f"{p}: not a text file") from None


class Fields:
    """A TOML table with its location, for validated reads.

    Parameters
    ----------
    data
        The table.
    source
        File name used in messages.
    path
        Dotted path of this table inside the file ("" for the root).
    """

    def __init__(self, data: Any, source: str, path: str = "") -> None:
        if not isinstance(data, dict):
            raise InputError(f"{source}: {path or 'root'}: expected a table")
        self.data: dict[str, Any] = data
        self.source = source
        self.path = path

    def where(self, key: str) -> str:
        """``file: table.key`` for messages."""
        return f"{self.source}: {self.path + '.' if self.path else ''}{key}"

    def error(self, key: str, message: str) -> InputError:
        """An :class:`InputError` about ``key``."""
        return InputError(f"{self.where(key)}: {message}")

    def has(self, key: str) -> bool:
        """Whether ``key`` is present."""
        return key in self.data

    def _get(self, key: str, default: Any) -> Any:
        if key in self.data:
            return self.data[key]
        if default is REQUIRED:
            raise self.error(key, "missing")
        return default

    def table(self, key: str, default: Any = REQUIRED) -> Fields:
        """Sub-table ``key``."""
        value = self._get(key, default)
        return Fields(value, self.source, f"{self.path + '.' if self.path else ''}{key}")

    def tables(self, key: str) -> list[Fields]:
        """Array of tables ``key`` (``[[key]]``)."""
        value = self._get(key, [])
        if not isinstance(value, list):
            raise self.error(key, "expected an array of tables")
        return [Fields(v, self.source, f"{self.path + '.' if self.path else ''}{key}[{i}]")
                for i, v in enumerate(value)]

    def number(self, key: str, default: Any = REQUIRED, *, positive: bool = False,
               minimum: float | None = None, maximum: float | None = None) -> float:
        """A real number, optionally checked for sign and range."""
        value = self._get(key, default)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error(key, f"expected a number, got {value!r}")
        x = float(value)
        if not np.isfinite(x):
            raise self.error(key, f"must be finite, got {value!r}")
        if positive and not x > 0:
            raise self.error(key, f"must be positive, got {value!r}")
        if minimum is not None and x < minimum:
            raise self.error(key, f"must be ≥ {minimum:g}, got {value!r}")
        if maximum is not None and x > maximum:
            raise self.error(key, f"must be ≤ {maximum:g}, got {value!r}")
        return x

    def integer(self, key: str, default: Any = REQUIRED, *, minimum: int | None = None,
                maximum: int | None = None) -> int:
        """An integer, optionally with lower and upper bounds."""
        value = self._get(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"expected an integer, got {value!r}")
        if minimum is not None and value < minimum:
            raise self.error(key, f"must be ≥ {minimum}, got {value}")
        if maximum is not None and value > maximum:
            raise self.error(key, f"must be ≤ {maximum}, got {value}")
        return int(value)

    def string(self, key: str, default: Any = REQUIRED, *, choices: Sequence[str] | None = None) -> str:
        """A string, optionally one of ``choices``."""
        value = self._get(key, default)
        if not isinstance(value, str):
            raise self.error(key, f"expected a string, got {value!r}")
        if choices is not None and value not in choices:
            raise self.error(key, f"expected one of {', '.join(choices)}, got {value!r}")
        return value

    def boolean(self, key: str, default: Any = REQUIRED) -> bool:
        """A boolean."""
        value = self._get(key, default)
        if not isinstance(value, bool):
            raise self.error(key, f"expected true or false, got {value!r}")
        return value

    def vector(self, key: str, length: int | None = None, default: Any = REQUIRED) -> FloatArray:
        """An array of numbers, optionally of a given length."""
        value = self._get(key, default)
        if not isinstance(value, list) or not all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in value
        ):
            raise self.error(key, f"expected an array of numbers, got {value!r}")
        if length is not None and len(value) != length:
            raise self.error(key, f"expected {length} numbers, got {len(value)}")
        out = np.array(value, dtype=float)
        if not np.all(np.isfinite(out)):
            raise self.error(key, "every value must be finite")
        return out

    def matrix(self, key: str, columns: int) -> FloatArray:
        """An array of rows of ``columns`` numbers each, shape (n, columns)."""
        value = self._get(key, REQUIRED)
        if not isinstance(value, list) or not value:
            raise self.error(key, f"expected an array of [{columns} numbers] rows")
        rows = []
        for i, row in enumerate(value):
            if not isinstance(row, list) or len(row) != columns or not all(
                isinstance(v, int | float) and not isinstance(v, bool) for v in row
            ):
                raise self.error(f"{key}[{i}]", f"expected {columns} numbers, got {row!r}")
            rows.append(row)
        return np.array(rows, dtype=float)

    def strings(self, key: str, default: Any = REQUIRED) -> list[str]:
        """An array of strings."""
        value = self._get(key, default)
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise self.error(key, f"expected an array of strings, got {value!r}")
        return list(value)

    def reject_unknown(self, allowed: Sequence[str]) -> None:
        """Fail on keys that are not in ``allowed`` (catches typos), suggesting the nearest valid key."""
        for key in self.data:
            if key not in allowed:
                near = difflib.get_close_matches(key, list(allowed), n=1, cutoff=0.6)
                hint = f"did you mean {near[0]!r}? " if near else ""
                raise self.error(key, f"unknown field ({hint}expected one of {', '.join(allowed)})")
