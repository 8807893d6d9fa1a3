"""Plain-JSON values of the identification results: an unknown number (NaN or ±inf) is ``null``."""

from __future__ import annotations

import math
from typing import Any


def nan_to_none(value: Any) -> Any:
    """``value`` with every non-finite float replaced by None, through dicts, lists and tuples (as lists)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: nan_to_none(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [nan_to_none(v) for v in value]
    return value
