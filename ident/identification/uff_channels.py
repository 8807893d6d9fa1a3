"""UFF channels and their mapping onto isolator DOFs (``--dof-map``).

A UFF channel is a (node, direction) pair: direction 0 is a scalar (e.g. a microphone or an
accelerometer whose direction was not recorded), ±1 … ±6 are ±X ±Y ±Z ±RX ±RY ±RZ.  A negative
direction is the same axis measured the other way round: its data are those of the positive direction
times −1.

Channel syntax (command line, map files and the labels isobench writes): ``NODE:DIR`` with DIR one of
``0``, ``+X`` ``-X`` ``+Y`` ``-Y`` ``+Z`` ``-Z`` ``+RX`` … ``-RZ`` (case-insensitive) or a signed number
``+3`` / ``-3``; for instance ``101:+X``, ``7:-Z``, ``12:0``.  When two time-history records hold the same
channel, ``@RECORD`` (1-based record number in the file) tells them apart: ``1:+Z@4``.

A DOF map assigns channels to isolator DOFs ``payload.Tx`` … ``base.Rz``:

* inline: ``101:+X=payload.Tx,102:-Z=payload.Tz,201:+X=base.Tx`` (comma-separated ``CHANNEL=SIDE.DOF``);
* ``none``: no channel is an isolator DOF (every channel keeps its name, also on nodes 1 and 2);
* a TOML file with a ``[payload]`` and/or a ``[base]`` table whose keys are DOF names and whose values
  are channels, as a string or a table of integers::

      reference = "base.Tx"          # optional: reference for time histories
      [payload]
      Tx = "101:+X"
      Tz = {node = 102, direction = -3}
      [base]
      Tx = "201:+X"

A map entry ``N:±d = side.DOF`` says that the isolator DOF points along node N's ±d axis; a record on
node N in direction ±d' (|d'| = d) is that DOF times sign(±d)·sign(±d').  Each DOF and each channel is
mapped at most once.  Without a map the convention holds: node 1 is the payload, node 2 the base,
directions 1–6 are Tx … Rz.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from ident.dof import DOF_NAMES
from ident.errors import InputError
from ident.toml_fields import Fields, load_toml

PAYLOAD_NODE = 1
BASE_NODE = 2
SIDES = ("payload", "base")
AXIS_NAMES = ("X", "Y", "Z", "RX", "RY", "RZ")
#: Largest node number accepted (UFF writes nodes in an I10 field).
MAX_NODE = 2**31 - 1
_CHANNEL = re.compile(r"^\s*(-?\d+)\s*:\s*([+-]?)\s*(\d|X|Y|Z|RX|RY|RZ)\s*(?:@\s*(\d+))?\s*$", re.IGNORECASE)


@dataclass(frozen=True, order=True)
class Channel:
    """One measured quantity: a node and a signed direction (0 scalar, ±1 … ±6).

    Attributes
    ----------
    node : int
    direction : int
        −6 … 6.
    record : int or None
        1-based record number, only to tell apart records that hold the same channel.
    """

    node: int
    direction: int
    record: int | None = None

    @property
    def axis(self) -> int:
        """Unsigned direction 0 … 6."""
        return abs(self.direction)

    @property
    def sign(self) -> int:
        """−1 for a negative direction, else +1 (a scalar counts as positive)."""
        return -1 if self.direction < 0 else 1

    def label(self) -> str:
        """``NODE:±AXIS`` for the positive direction (data of a negative one are sign-flipped)."""
        base = f"{self.node}:0" if self.axis == 0 else f"{self.node}:+{AXIS_NAMES[self.axis - 1]}"
        return base if self.record is None else f"{base}@{self.record}"


def parse_channel(text: str, what: str = "channel") -> Channel:
    """A :class:`Channel` from ``NODE:DIR[@RECORD]``; :class:`InputError` naming ``what`` otherwise."""
    m = _CHANNEL.match(text)
    if m is None:
        raise InputError(f"{what}: expected NODE:DIR (DIR 0, ±X ±Y ±Z ±RX ±RY ±RZ or ±1…±6), got {text!r}")
    node = int(m.group(1))
    sign = -1 if m.group(2) == "-" else 1
    token = m.group(3).upper()
    axis = int(token) if token.isdigit() else AXIS_NAMES.index(token) + 1
    if axis > 6:
        raise InputError(f"{what}: direction {token} outside 0…6 in {text!r}")
    if not 0 <= node <= MAX_NODE:
        raise InputError(f"{what}: node {node} outside 0…{MAX_NODE} in {text!r}")
    record = int(m.group(4)) if m.group(4) else None
    return Channel(node, sign * axis, record)


@dataclass(frozen=True)
class Target:
    """An isolator DOF: ``side`` ``"payload"`` or ``"base"`` and ``dof`` ``"Tx"`` … ``"Rz"``."""

    side: str
    dof: str

    def label(self) -> str:
        """``side.DOF``."""
        return f"{self.side}.{self.dof}"


def parse_target(text: str, what: str = "DOF") -> Target:
    """A :class:`Target` from ``payload.Tx`` … ``base.Rz``."""
    side, _, dof = text.strip().partition(".")
    if side not in SIDES or dof not in DOF_NAMES:
        raise InputError(f"{what}: expected payload.DOF or base.DOF with DOF one of {' '.join(DOF_NAMES)}, "
                         f"got {text!r}")
    return Target(side, dof)


class DofMap:
    """Channels → isolator DOFs.

    Parameters
    ----------
    entries
        ``(channel, target)`` pairs; each channel axis (node, |direction|) and each target at most once.
    source
        Where the map came from, for messages.
    reference
        Optional reference name for time histories (a target label or a channel).
    """

    def __init__(self, entries: list[tuple[Channel, Target]], source: str = "--dof-map",
                 reference: str | None = None) -> None:
        self.source = source
        self.reference = reference
        self._by_axis: dict[tuple[int, int], tuple[Target, int]] = {}
        self._by_target: dict[Target, Channel] = {}
        for ch, tg in entries:
            if ch.record is not None:
                raise InputError(f"{source}: {ch.label()}: a map entry names a channel, not a record")
            if tg in self._by_target:
                raise InputError(f"{source}: {tg.label()} mapped twice ({self._by_target[tg].label()} and "
                                 f"{ch.label()})")
            key = (ch.node, ch.axis)
            if key in self._by_axis:
                raise InputError(f"{source}: channel {ch.label()} mapped twice "
                                 f"({self._by_axis[key][0].label()} and {tg.label()})")
            self._by_axis[key] = (tg, ch.sign)
            self._by_target[tg] = ch

    @classmethod
    def convention(cls) -> DofMap:
        """Node 1 = payload, node 2 = base, directions 1–6 = Tx … Rz."""
        return cls([(Channel(node, d + 1), Target(side, dof)) for side, node in (("payload", PAYLOAD_NODE),
                                                                                  ("base", BASE_NODE))
                    for d, dof in enumerate(DOF_NAMES)], "the node-1/node-2 convention")

    def resolve(self, channel: Channel) -> tuple[Target, int] | None:
        """The DOF a record on ``channel`` measures and the sign to apply to its data, or None."""
        hit = self._by_axis.get((channel.node, channel.axis))
        if hit is None:
            return None
        target, sign = hit
        return target, sign * channel.sign

    def channel_of(self, target: Target) -> Channel | None:
        """The channel mapped to ``target``."""
        return self._by_target.get(target)


def parse_inline_map(text: str) -> DofMap:
    """``CHANNEL=SIDE.DOF,…`` → :class:`DofMap`."""
    entries = []
    for item in (s for s in text.split(",") if s.strip()):
        left, eq, right = item.partition("=")
        if not eq:
            raise InputError(f"--dof-map: expected CHANNEL=SIDE.DOF items separated by commas, got {item.strip()!r}")
        entries.append((parse_channel(left, "--dof-map"), parse_target(right, "--dof-map")))
    if not entries:
        raise InputError("--dof-map: empty map")
    return DofMap(entries, "--dof-map")


def load_map_file(path: str | Path) -> DofMap:
    """A TOML DOF map (see the module docstring); unknown keys are rejected with the nearest valid one."""
    p = Path(path)
    root = Fields(load_toml(p), str(p))
    root.reject_unknown(("reference",) + SIDES)
    entries: list[tuple[Channel, Target]] = []
    for side in SIDES:
        if not root.has(side):
            continue
        table = root.table(side)
        table.reject_unknown(DOF_NAMES)
        for dof in DOF_NAMES:
            if not table.has(dof):
                continue
            value = table.data[dof]
            if isinstance(value, str):
                ch = parse_channel(value, table.where(dof))
            else:
                sub = table.table(dof)
                sub.reject_unknown(("node", "direction"))
                ch = Channel(sub.integer("node", minimum=0, maximum=MAX_NODE),
                             sub.integer("direction", minimum=-6, maximum=6))
            entries.append((ch, Target(side, dof)))
    if not entries:
        raise InputError(f"{p}: no [payload] or [base] entry")
    reference = root.string("reference") if root.has("reference") else None
    return DofMap(entries, str(p), reference)


def load_dof_map(arg: str) -> DofMap:
    """``--dof-map`` value: ``none`` (no channel is an isolator DOF), an existing TOML file, else an inline
    ``CHANNEL=SIDE.DOF,…`` map."""
    if arg.strip().lower() == "none":
        return DofMap([], "the DOF map (none)")
    if Path(arg).is_file():
        return load_map_file(arg)
    if "=" in arg:
        return parse_inline_map(arg)
    raise InputError(f"--dof-map: {arg}: no such file (and not an inline CHANNEL=SIDE.DOF,… map)")
