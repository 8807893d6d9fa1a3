"""Declared measurements with limits and units, and their outcomes (OpenHTF's idea, made small)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Literal

Outcome = Literal["PASS", "FAIL"]


@dataclass(frozen=True)
class Measurement:
    """One judged quantity.

    Attributes
    ----------
    name : str
        Stable identifier, e.g. ``"mode.Tx.frequency"`` or ``"leg.3.stiffness_ratio"``.
    group : str
        What kind of check: ``frequency``, ``damping``, ``mac``, ``transmissibility``, ``coupling``,
        ``leg_stiffness``, ``identification``.
    subject : str
        What it is about, e.g. ``"Tx"`` or ``"leg 3"``.
    value : float
        Measured value (``units``); NaN when it could not be measured (then the outcome is FAIL).
    low, high : float or None
        Inclusive limits (``units``); None for an open side.
    units : str
    outcome : {"PASS", "FAIL"}
    expected : float or None
        The model's value it was compared with, where there is one.
    description : str
    """

    name: str
    group: str
    subject: str
    value: float
    low: float | None
    high: float | None
    units: str
    outcome: Outcome
    expected: float | None = None
    description: str = ""

    def to_json(self) -> dict[str, Any]:
        """Plain dict (NaN written as null)."""
        d = asdict(self)
        for key in ("value", "expected", "low", "high"):
            if isinstance(d[key], float) and not math.isfinite(d[key]):
                d[key] = None
        return d

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Measurement:
        """Inverse of :meth:`to_json`."""
        d = dict(data)
        d["value"] = float("nan") if d["value"] is None else float(d["value"])
        return cls(**d)


def judge(name: str, group: str, subject: str, value: float, *, low: float | None = None,
          high: float | None = None, units: str = "", expected: float | None = None,
          description: str = "") -> Measurement:
    """Measurement with its outcome: PASS when ``low ≤ value ≤ high`` (open sides ignored)."""
    ok = math.isfinite(value) and (low is None or value >= low) and (high is None or value <= high)
    return Measurement(name=name, group=group, subject=subject, value=float(value), low=low, high=high,
                       units=units, outcome="PASS" if ok else "FAIL", expected=expected, description=description)


def relative_band(name: str, group: str, subject: str, value: float, expected: float, tolerance: float,
                  units: str, description: str = "") -> Measurement:
    """Measurement judged against ``expected × (1 ± tolerance)``."""
    lo, hi = sorted((expected * (1 - tolerance), expected * (1 + tolerance)))
    return judge(name, group, subject, value, low=lo, high=hi, units=units, expected=expected,
                 description=description or f"within ±{tolerance:.0%} of the model")
