"""Fault specifications: one grammar and one parser for the model, the bench, the campaign and flights.

Grammar (N a leg number from 1; T a time in s from the start of the run or flight)

=================================  ===================================================================
``broken-leg:N[@T]``               leg N has no stiffness and no damping (from T s)
``degraded-leg:N:FRACTION[@T]``    leg N keeps FRACTION of its stiffness, 0 < FRACTION < 1 (from T s)
``degrading-leg:N:FRACTION:RAMP[@T]``  leg N's stiffness falls linearly from its value at T s (1 when
                                   intact) to FRACTION over RAMP s (> 0), then stays there
``misalign:N:DEG``                 leg N's base mounting point shifted DEG degrees along its circle
                                   (CCW about +Z), −180 ≤ DEG ≤ 180
``drop-frames:P``                  each sensor streaming frame is lost with probability P (0 ≤ P ≤ 1)
``duplicate-frames:P``             … sent twice with probability P
``delay-frames:P:D``               … delayed by D (``5ms``, ``0.005s``, ``500us``) with probability P
``corrupt-frames:P``               … has one bit flipped with probability P (caught by its CRC)
``silent:DEVICE[@T]``              DEVICE (``shaker``, ``stage``, a sensor name) sends nothing at all (from
                                   T s); it still obeys the commands it receives
``no-heartbeat:DEVICE[@T]``        DEVICE stops sending heartbeats (from T s) and goes on otherwise (a
                                   sensor node's streaming frames are its heartbeat: they stop too)
``over-travel:T``                  the drive raises an OVER_TRAVEL alarm at bench time T (s)
``saturate:SENSOR``                SENSOR's accelerometer saturates (its range drops to a tenth)
=================================  ===================================================================

Every number must be finite (``nan`` and ``inf`` are refused) and in its range; times are ≥ 0.

Why FRACTION lies strictly between 0 and 1
    A degraded leg is a leg whose spring has lost part of its stiffness while its damper still works
    (:meth:`ident.model.isolator.Isolator.with_degraded_leg` keeps the damping).  The two ends are not
    degradations but other conditions: at 0 the leg carries no load, which is a broken leg
    (``broken-leg:N``, which loses its damping too — the leg is disconnected, not a damper without a
    spring); at 1 the leg is intact, and a "fault" that changes nothing would be labelled
    ``leg_degraded`` in a simulated flight's truth although no detector could see it.  Above 1 the leg
    would be stiffer than built, which wear and damage do not produce.

Why DEG lies in [−180, 180]
    A shift by DEG and by DEG ± 360 puts the mounting point at the same place; the interval names every
    place once (±180 coincide).

Leg numbers are checked against the isolator's leg count wherever the isolator is known (``n_legs``).
A leg takes at most one stiffness fault (``broken-leg``, ``degraded-leg``, ``degrading-leg``) and one ``misalign`` per
onset: two would contradict each other (a flight may degrade a leg at one T and break it at a later one).

Where each fault applies (:class:`FaultScope`)

==========================  ===========================================================================
:data:`MODEL`               ``isobench model …``: the leg faults; no ``@T`` (the model has no time)
:data:`BENCH`               ``isobench bench sweep --sim``, ``isobench campaign run --sim``: every fault but
                            ``degrading-leg``; leg faults without ``@T`` (the simulated bench builds its
                            plant once per run, so a leg cannot break or wear part-way through it)
:data:`FLIGHT`              ``isobench health simulate``: ``broken-leg``, ``degraded-leg`` and
                            ``degrading-leg``, with ``@T`` (default 0); a flight has no CAN bus, no bench
                            devices, no misalignment model
==========================  ===========================================================================

Every error is a :class:`FaultSpecError` of one line, ``fault 'SPEC': why`` (exit code 2 at the command line).
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from bench.errors import BenchError
from ident.model.isolator import Isolator


class FaultSpecError(BenchError):
    """A fault specification that is malformed, out of range or does not apply; the message names it."""


@dataclass(frozen=True)
class LegFault:
    """A mechanical fault of one leg: ``kind`` is ``broken-leg``, ``degraded-leg``, ``degrading-leg`` or ``misalign``.

    Attributes
    ----------
    kind : str
    leg : int
        Leg number (from 1).
    fraction : float
        Stiffness fraction the leg keeps (0 for ``broken-leg``; the end of the ramp of ``degrading-leg``;
        unused by ``misalign``).
    angle_deg : float
        Base-point shift of ``misalign`` (deg).
    time_s : float
        Onset (s from the start of the run or flight; 0 = from the start).
    ramp_s : float
        Length of the linear stiffness ramp of ``degrading-leg`` (s; 0 otherwise).
    """

    kind: str
    leg: int
    fraction: float = 0.0
    angle_deg: float = 0.0
    time_s: float = 0.0
    ramp_s: float = 0.0

    def fraction_at(self, time_s: float, before: float = 1.0) -> float:
        """The leg's stiffness fraction at ``time_s`` under this fault (``before``: its fraction before the onset)."""
        if time_s < self.time_s:
            return before
        if self.kind == "degrading-leg":
            progress = min((time_s - self.time_s) / self.ramp_s, 1.0)
            return before + (self.fraction - before) * progress
        return self.fraction
    @classmethod
    def stiffness_fault(cls, leg: int, fraction: float, time_s: float = 0.0) -> LegFault:
        """Leg ``leg`` keeping ``fraction`` of its stiffness from ``time_s`` (0 = ``broken-leg``), validated."""
        at = f"@{time_s!r}" if time_s else ""
        fault = parse_fault(f"broken-leg:{leg}{at}" if fraction == 0 else f"degraded-leg:{leg}:{fraction!r}{at}")
        assert isinstance(fault, LegFault)
        return fault

    @property
    def state(self) -> str:
        """The health state the fault puts the isolator in: ``leg_broken``, ``leg_degraded``, ``leg_misaligned``."""
        return {"broken-leg": "leg_broken", "degraded-leg": "leg_degraded",
                "degrading-leg": "leg_degrading"}.get(self.kind, "leg_misaligned")

    @property
    def description(self) -> str:
        """In words: ``leg 6 broken``, ``leg 3 at 0.6 of its stiffness``, ``leg 2 base point shifted +1.5°``."""
        at = f" from {self.time_s:g} s" if self.time_s else ""
        if self.kind == "broken-leg":
            return f"leg {self.leg} broken{at}"
        if self.kind == "degraded-leg":
            return f"leg {self.leg} at {self.fraction:g} of its stiffness{at}"
        if self.kind == "degrading-leg":
            return f"leg {self.leg} losing stiffness down to {self.fraction:g} over {self.ramp_s:g} s{at}"
        return f"leg {self.leg} base point shifted {self.angle_deg:+g}°"

    @property
    def spec(self) -> str:
        at = f"@{self.time_s:g}" if self.time_s else ""
        if self.kind == "broken-leg":
            return f"broken-leg:{self.leg}{at}"
        if self.kind == "degraded-leg":
            return f"degraded-leg:{self.leg}:{self.fraction:g}{at}"
        if self.kind == "degrading-leg":
            return f"degrading-leg:{self.leg}:{self.fraction:g}:{self.ramp_s:g}{at}"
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

FORMS: dict[str, str] = {
    "broken-leg": "broken-leg:N[@T]", "degraded-leg": "degraded-leg:N:FRACTION[@T]",
    "degrading-leg": "degrading-leg:N:FRACTION:RAMP[@T]", "misalign": "misalign:N:DEG",
    "drop-frames": "drop-frames:P", "duplicate-frames": "duplicate-frames:P", "delay-frames": "delay-frames:P:D",
    "corrupt-frames": "corrupt-frames:P", "silent": "silent:DEVICE[@T]", "no-heartbeat": "no-heartbeat:DEVICE[@T]",
    "over-travel": "over-travel:T", "saturate": "saturate:SENSOR",
}
"""Every fault kind and its syntax."""
KINDS = tuple(FORMS)
LEG_KINDS = ("broken-leg", "degraded-leg", "misalign")
"""The leg faults of a model, which has no time (a ramp needs one)."""


@dataclass(frozen=True)
class FaultScope:
    """Where faults are injected and which of them make sense there.

    Attributes
    ----------
    name : str
        What the faults are injected into, as errors name it (``the model``).
    kinds : tuple of str
        The fault kinds it takes.
    refusal : str
        Why it does not take the others (one clause).
    leg_onset : bool
        Leg faults may begin part-way (``@T`` with T > 0).
    onset_refusal : str
        Why they may not (one clause), when ``leg_onset`` is False.
    """

    name: str
    kinds: tuple[str, ...]
    refusal: str = ""
    leg_onset: bool = False
    onset_refusal: str = ""


MODEL = FaultScope("the model", LEG_KINDS, "it has no bench, bus or devices", False, "has no time")
BENCH = FaultScope("the simulated bench", tuple(k for k in KINDS if k != "degrading-leg"),
                   "its plant is built once per run, so a leg cannot wear part-way through it", False,
                   "builds its plant once per run, so a leg fault applies from the start")
FLIGHT = FaultScope("a simulated flight", ("broken-leg", "degraded-leg", "degrading-leg"),
                    "it has no CAN bus, no bench devices and no misalignment model", True)

_NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_\-]*$")
_LEG_RE = re.compile(r"^[0-9]+$")
_DURATION_RE = re.compile(r"^([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)(ms|us|s)?$")


def _bad(text: str, why: str) -> FaultSpecError:
    return FaultSpecError(f"fault {text!r}: {why}")


def _leg(text: str, value: str) -> int:
    if not _LEG_RE.match(value) or int(value) < 1:
        raise _bad(text, f"leg must be a number from 1, got {value!r}")
    return int(value)


def _number(text: str, value: str, what: str) -> float:
    try:
        x = float(value)
    except ValueError:
        raise _bad(text, f"{what} must be a number, got {value!r}") from None
    if not math.isfinite(x):
        raise _bad(text, f"{what} must be a finite number, got {value!r}")
    return x


def _time(text: str, value: str) -> float:
    t = _number(text, value, "time T (s)")
    if t < 0:
        raise _bad(text, f"time T must be ≥ 0, got {value}")
    return t


def _probability(text: str, value: str) -> float:
    p = _number(text, value, "probability P")
    if not 0.0 <= p <= 1.0:
        raise _bad(text, f"probability P must lie in [0, 1], got {value}")
    return p


def _duration(text: str, value: str) -> float:
    m = _DURATION_RE.match(value.strip())
    if not m:
        raise _bad(text, f"delay D must be a duration like 5ms, 0.005s or 500us, got {value!r}")
    d = float(m.group(1)) * {"ms": 1e-3, "us": 1e-6, "s": 1.0, None: 1.0}[m.group(2)]
    if not math.isfinite(d):
        raise _bad(text, f"delay D must be finite, got {value!r}")
    return d


def _name(text: str, value: str, what: str) -> str:
    if not _NAME_RE.match(value):
        raise _bad(text, f"{what} must be a name, got {value!r}")
    return value


def _syntax(text: str) -> Fault:
    """The fault ``text`` names, every number checked against its range (no scope, no leg count)."""
    body, at, when = text.strip().partition("@")
    parts = body.split(":")
    kind, args = parts[0].lower(), parts[1:]
    if kind not in FORMS:
        raise _bad(text, f"unknown fault {parts[0]!r} (expected one of {', '.join(KINDS)})")
    form = FORMS[kind]
    if at and "[@T]" not in form:
        raise _bad(text, f"{kind} takes no @T (expected {form})")
    if len(args) != form.count(":") or any(not a for a in args) or (at and not when):
        raise _bad(text, f"expected {form}")
    t = _time(text, when) if at else 0.0
    if kind == "broken-leg":
        return LegFault(kind, _leg(text, args[0]), time_s=t)
    if kind == "degraded-leg":
        leg, frac = _leg(text, args[0]), _number(text, args[1], "FRACTION")
        if not 0.0 < frac < 1.0:
            raise _bad(text, f"FRACTION must lie strictly between 0 and 1, got {args[1]} "
                             "(0 is broken-leg:N, 1 the intact leg)")
        return LegFault(kind, leg, fraction=frac, time_s=t)
    if kind == "degrading-leg":
        leg, frac, ramp = _leg(text, args[0]), _number(text, args[1], "FRACTION"), _number(text, args[2], "RAMP (s)")
        if not 0.0 <= frac < 1.0:
            raise _bad(text, f"FRACTION must lie in [0, 1), got {args[1]} (the stiffness fraction the ramp ends at)")
        if not ramp > 0:
            raise _bad(text, f"RAMP must be a positive time in s, got {args[2]}")
        return LegFault(kind, leg, fraction=frac, time_s=t, ramp_s=ramp)
    if kind == "misalign":
        leg, deg = _leg(text, args[0]), _number(text, args[1], "angle DEG")
        if not -180.0 <= deg <= 180.0:
            raise _bad(text, f"angle DEG must lie in [-180, 180], got {args[1]}")
        return LegFault(kind, leg, angle_deg=deg)
    if kind == "delay-frames":
        return FrameFault(kind, _probability(text, args[0]), _duration(text, args[1]))
    if kind.endswith("-frames"):
        return FrameFault(kind, _probability(text, args[0]))
    if kind in ("silent", "no-heartbeat"):
        return DeviceFault(kind, _name(text, args[0], "DEVICE"), t)
    if kind == "over-travel":
        return TimedFault(kind, _time(text, args[0]))
    return SensorFault(kind, _name(text, args[0], "SENSOR"))


def _admit(fault: Fault, text: str, scope: FaultScope | None, n_legs: int | None) -> None:
    """Raise unless ``fault`` (written ``text``) applies to ``scope`` and to an isolator of ``n_legs`` legs."""
    if isinstance(fault, LegFault) and n_legs is not None and fault.leg > n_legs:
        raise _bad(text, f"no leg {fault.leg}, the isolator has {n_legs} legs")
    if scope is None:
        return
    if fault.kind not in scope.kinds:
        why = f" ({scope.refusal})" if scope.refusal else ""
        raise _bad(text, f"{scope.name} takes only {', '.join(scope.kinds)}{why}")
    if isinstance(fault, LegFault) and fault.time_s > 0 and not scope.leg_onset:
        raise _bad(text, f"{scope.name} {scope.onset_refusal}: drop '@{fault.time_s:g}'")


def parse_fault(text: str, scope: FaultScope | None = None, n_legs: int | None = None) -> Fault:
    """Parse one specification.

    Parameters
    ----------
    text
        The specification (see the module docstring).
    scope
        Where the fault goes (:data:`MODEL`, :data:`BENCH`, :data:`FLIGHT`); None: anywhere.
    n_legs
        The isolator's leg count, when known.

    Raises
    ------
    FaultSpecError
        One line naming ``text``.
    """
    fault = _syntax(text)
    _admit(fault, text, scope, n_legs)
    return fault


def _one_per_leg(faults: Sequence[Fault], texts: Sequence[str]) -> None:
    """Raise when two leg faults of the same group (stiffness or misalignment) name one leg at one onset."""
    seen: dict[tuple[int, bool, float], str] = {}
    for f, text in zip(faults, texts, strict=True):
        if isinstance(f, LegFault):
            key = (f.leg, f.kind == "misalign", f.time_s)
            if key in seen:
                what = "misalignment" if key[1] else "stiffness fault"
                raise _bad(text, f"leg {f.leg} already has {seen[key]!r} (one {what} per leg"
                                 + (f" at {f.time_s:g} s)" if f.time_s else ")"))
            seen[key] = text


def parse_faults(texts: Iterable[str], scope: FaultScope | None = None, n_legs: int | None = None,
                 ) -> tuple[Fault, ...]:
    """Parse several specifications (see :func:`parse_fault`); at most one stiffness fault
    (``broken-leg``, ``degraded-leg``) and one ``misalign`` per leg and onset."""
    texts = list(texts)
    faults = tuple(parse_fault(t, scope, n_legs) for t in texts)
    _one_per_leg(faults, texts)
    return faults


def check_faults(faults: Iterable[Fault], scope: FaultScope | None = None, n_legs: int | None = None) -> None:
    """The checks of :func:`parse_faults` on faults already parsed (errors name their canonical ``spec``)."""
    faults = list(faults)
    for f in faults:
        _admit(f, f.spec, scope, n_legs)
    _one_per_leg(faults, [f.spec for f in faults])


def leg_faults(faults: Iterable[Fault]) -> tuple[LegFault, ...]:
    """The leg faults among ``faults``, in order."""
    return tuple(f for f in faults if isinstance(f, LegFault))


def apply_leg_faults(isolator: Isolator, faults: Sequence[Fault]) -> Isolator:
    """The isolator with every leg fault applied in order, whatever its onset (other faults ignored).

    Raises
    ------
    FaultSpecError
        A leg the isolator does not have.
    """
    check_faults(faults, n_legs=isolator.n_legs)
    out = isolator
    for f in faults:
        if not isinstance(f, LegFault):
            continue
        if f.kind == "broken-leg":
            out = out.with_broken_leg(f.leg)
        elif f.kind in ("degraded-leg", "degrading-leg"):  # a ramp: where it ends
            out = out.with_degraded_leg(f.leg, f.fraction)
        else:
            out = out.with_base_misalignment(f.leg, math.radians(f.angle_deg))
    return out
