"""Fault specifications: one syntax for the command line, tests, the simulated bench and health runs.

=============================  ==========================================================
``broken-leg:N``               leg N (from 1) has no stiffness and no damping
``degraded-leg:N:F``           leg N keeps the fraction F (0-1) of its stiffness
``misalign:N:DEG``             leg N's base mounting point shifted DEG degrees along its circle
``drop-frames:P``              each sensor streaming frame is lost with probability P
``duplicate-frames:P``         … sent twice with probability P
``delay-frames:P:D``           … delayed by D (``5ms``, ``0.005s``, ``500us``) with probability P
``corrupt-frames:P``           … has one bit flipped with probability P (caught by its CRC)
``silent:DEVICE[@T]``          DEVICE (``shaker``, ``stage``, a sensor name) sends nothing at all (from T
                               s); it still obeys the commands it receives
``no-heartbeat:DEVICE[@T]``    DEVICE stops sending heartbeats (from T s) and goes on otherwise (a
                               sensor node's streaming frames are its heartbeat: they stop too)
``over-travel:T``              the drive raises an OVER_TRAVEL alarm at bench time T (s)
``saturate:SENSOR``            SENSOR's accelerometer saturates (its range drops to a tenth)
=============================  ==========================================================
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from bench.errors import BenchError
from ident.model.isolator import Isolator


class FaultSpecError(BenchError):
    """A fault specification that cannot be parsed; the message names it."""


@dataclass(frozen=True)
class LegFault:
    """A mechanical fault of one leg: ``kind`` is ``broken-leg``, ``degraded-leg`` or ``misalign``."""

    kind: str
    leg: int
    fraction: float = 0.0
    angle_deg: float = 0.0

    @property
    def spec(self) -> str:
        if self.kind == "broken-leg":
            return f"broken-leg:{self.leg}"
        if self.kind == "degraded-leg":
            return f"degraded-leg:{self.leg}:{self.fraction:g}"
        return f"misalign:{self.leg}:{self.angle_deg:g}"


@dataclass(frozen=True)
class FrameFault:
    """A bus fault of the sensor streaming frames (``drop-frames`` … ``corrupt-frames``)."""

    kind: str
    probability: float
    delay_s: float = 0.0

    @property
    def spec(self) -> str:
        if self.kind == "delay-frames":
            return f"delay-frames:{self.probability:g}:{self.delay_s * 1e3:g}ms"
        return f"{self.kind}:{self.probability:g}"


@dataclass(frozen=True)
class DeviceFault:
    """A device that stops answering (``silent``) or stops its heartbeat (``no-heartbeat``).

    ``time_s`` is when the fault starts (bench time, s; 0 = from the start).
    """

    kind: str
    device: str
    time_s: float = 0.0

    @property
    def spec(self) -> str:
        return f"{self.kind}:{self.device}" + (f"@{self.time_s:g}" if self.time_s else "")


@dataclass(frozen=True)
class TimedFault:
    """An event at a given bench time (``over-travel``)."""

    kind: str
    time_s: float

    @property
    def spec(self) -> str:
        return f"{self.kind}:{self.time_s:g}"


@dataclass(frozen=True)
class SensorFault:
    """A sensor fault (``saturate``)."""

    kind: str
    sensor: str

    @property
    def spec(self) -> str:
        return f"{self.kind}:{self.sensor}"


Fault = LegFault | FrameFault | DeviceFault | TimedFault | SensorFault

KINDS = ("broken-leg", "degraded-leg", "misalign", "drop-frames", "duplicate-frames", "delay-frames",
         "corrupt-frames", "silent", "no-heartbeat", "over-travel", "saturate")
_NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_\-]*$")
_DURATION_RE = re.compile(r"^([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)(ms|us|s)?$")


def _bad(text: str, why: str) -> FaultSpecError:
    return FaultSpecError(f"fault {text!r}: {why}")


def _leg(text: str, value: str) -> int:
    if not value.isdigit() or int(value) < 1:
        raise _bad(text, f"leg must be a number from 1, got {value!r}")
    return int(value)


def _number(text: str, value: str, what: str) -> float:
    try:
        x = float(value)
    except ValueError:
        raise _bad(text, f"{what} must be a number, got {value!r}") from None
    if not math.isfinite(x):
        raise _bad(text, f"{what} must be finite")
    return x


def _probability(text: str, value: str) -> float:
    p = _number(text, value, "probability")
    if not 0.0 <= p <= 1.0:
        raise _bad(text, f"probability must lie in [0, 1], got {value}")
    return p


def _duration(text: str, value: str) -> float:
    m = _DURATION_RE.match(value.strip())
    if not m:
        raise _bad(text, f"delay must be a duration like 5ms, got {value!r}")
    scale = {"ms": 1e-3, "us": 1e-6, "s": 1.0, None: 1.0}[m.group(2)]
    return float(m.group(1)) * scale


def _name(text: str, value: str, what: str) -> str:
    if not _NAME_RE.match(value):
        raise _bad(text, f"{what} must be a name, got {value!r}")
    return value


def parse_fault(text: str) -> Fault:
    """Parse one specification (raises :class:`FaultSpecError` with one line)."""
    parts = text.strip().split(":")
    kind, args = parts[0].lower(), parts[1:]
    if kind not in KINDS:
        raise _bad(text, f"unknown fault (expected one of {', '.join(KINDS)})")
    nargs = {"broken-leg": 1, "degraded-leg": 2, "misalign": 2, "delay-frames": 2}.get(kind, 1)
    if len(args) != nargs or any(not a for a in args):
        raise _bad(text, f"{kind} takes {nargs} argument{'s' if nargs > 1 else ''}")
    if kind == "broken-leg":
        return LegFault(kind, _leg(text, args[0]))
    if kind == "degraded-leg":
        frac = _number(text, args[1], "stiffness fraction")
        if not 0.0 <= frac <= 1.0:
            raise _bad(text, f"stiffness fraction must lie in [0, 1], got {args[1]}")
        return LegFault(kind, _leg(text, args[0]), fraction=frac)
    if kind == "misalign":
        return LegFault(kind, _leg(text, args[0]), angle_deg=_number(text, args[1], "angle (deg)"))
    if kind == "delay-frames":
        return FrameFault(kind, _probability(text, args[0]), _duration(text, args[1]))
    if kind.endswith("-frames"):
        return FrameFault(kind, _probability(text, args[0]))
    if kind in ("silent", "no-heartbeat"):
        dev, _, when = args[0].partition("@")
        t = _number(text, when, "start time (s)") if when else 0.0
        if t < 0:
            raise _bad(text, "start time must be ≥ 0")
        return DeviceFault(kind, _name(text, dev, "device"), t)
    if kind == "over-travel":
        t = _number(text, args[0], "time (s)")
        if t < 0:
            raise _bad(text, "time must be ≥ 0")
        return TimedFault(kind, t)
    return SensorFault(kind, _name(text, args[0], "sensor"))


def parse_faults(specs: Iterable[str]) -> list[Fault]:
    """Parse several specifications."""
    return [parse_fault(s) for s in specs]


def apply_leg_faults(isolator: Isolator, faults: Sequence[Fault]) -> Isolator:
    """The isolator with every leg fault applied (other faults ignored); bad leg numbers raise."""
    out = isolator
    for f in faults:
        if not isinstance(f, LegFault):
            continue
        if f.leg > isolator.n_legs:
            raise FaultSpecError(f"fault {f.spec!r}: the isolator has {isolator.n_legs} legs")
        if f.kind == "broken-leg":
            out = out.with_broken_leg(f.leg)
        elif f.kind == "degraded-leg":
            out = out.with_degraded_leg(f.leg, f.fraction)
        else:
            out = out.with_base_misalignment(f.leg, math.radians(f.angle_deg))
    return out
