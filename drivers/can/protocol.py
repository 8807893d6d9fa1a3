"""The bench's CAN FD protocol: the DBC file, frame encode / decode with cantools, units.

Every frame of the bench is defined in ``isobench.dbc`` (shipped as package data).  Identifier plan
(11-bit, lower is higher priority):

=========  ==========================================================
0x020-3F   alarms (``SHAKER_ALARM``, ``STAGE_ALARM``, ``SENSOR_ALARM_n``)
0x100-12F  host commands (``SHAKER_CMD``, ``STAGE_CMD``, ``SENSOR_CMD``)
0x101...   acknowledgements (``SHAKER_ACK``, ``STAGE_ACK``, ``SENSOR_ACK_n`` at 0x140+n)
0x200-21F  sensor streaming (``SENSOR_ACC_n`` 0x200+n, ``SENSOR_IMU_n`` 0x210+n)
0x300-31F  status (``SHAKER_STATUS``, ``STAGE_STATUS`` at ≥ 50 Hz, ``SENSOR_STATUS_n`` at 1 Hz)
0x700-71F  heartbeats (``HOST_HEARTBEAT``, ``SHAKER_HEARTBEAT``, ``STAGE_HEARTBEAT``, ``SENSOR_HEARTBEAT_n``)
=========  ==========================================================

Sensor nodes are numbered 1 … :data:`MAX_SENSOR_NODES`.
"""

from __future__ import annotations

import binascii
import re
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

import can
import cantools
from cantools.database.can import Database
from cantools.database.can import Message as DbcMessage

from drivers.can.errors import InvalidSetpoint, ProtocolError

#: Number of sensor node slots in the DBC.
MAX_SENSOR_NODES = 8
#: Bytes covered by the streaming frames' CRC (the CRC itself occupies bytes 62-63).
CRC_BYTES = 62

UNITS = ("g", "mm", "deg")
_AMPLITUDE_RE = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(g|mm|deg)\s*$")


def dbc_path() -> Path:
    """Path of the shipped ``isobench.dbc``."""
    return Path(str(resources.files("drivers.can").joinpath("isobench.dbc")))


@lru_cache(maxsize=4)
def load_database(path: str | None = None) -> Database:
    """The bench DBC loaded with cantools (cached; ``path`` None → the shipped file)."""
    db = cantools.database.load_file(str(path or dbc_path()))
    if not isinstance(db, Database):  # pragma: no cover - a DBC always gives a CAN database
        raise ProtocolError(f"{path or dbc_path()}: not a CAN database")
    return db


def crc16(data: bytes | bytearray | memoryview) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) of the first :data:`CRC_BYTES` bytes."""
    return binascii.crc_hqx(bytes(data[:CRC_BYTES]), 0xFFFF)


def sensor_frame_name(kind: str, node: int) -> str:
    """DBC message name of a sensor node frame, e.g. ``sensor_frame_name("ACC", 3) == "SENSOR_ACC_3"``."""
    if not 1 <= node <= MAX_SENSOR_NODES:
        raise InvalidSetpoint(f"sensor node {node}: must be 1..{MAX_SENSOR_NODES}")
    return f"SENSOR_{kind}_{node}"


def _plain(value: Any) -> Any:
    """cantools' NamedSignalValue → its name; numbers unchanged."""
    name = getattr(value, "name", None)
    return name if isinstance(name, str) else value


@dataclass(frozen=True)
class Frame:
    """One decoded frame.

    Attributes
    ----------
    name : str
        DBC message name.
    signals : dict
        Signal name → physical value (enumerations as their names).
    timestamp : float
        The frame's timestamp (s, as the bus gave it).
    """

    name: str
    signals: dict[str, Any]
    timestamp: float


class Codec:
    """Encode and decode the bench's frames with cantools.

    Parameters
    ----------
    database : cantools Database, optional
        Defaults to the shipped DBC.
    """

    def __init__(self, database: Database | None = None) -> None:
        self.db = database or load_database()
        self._by_id: dict[int, DbcMessage] = {m.frame_id: m for m in self.db.messages}
        self._by_name: dict[str, DbcMessage] = {m.name: m for m in self.db.messages}
        self._defaults: dict[str, dict[str, Any]] = {m.name: {s.name: 0 for s in m.signals} for m in self.db.messages}

    @property
    def protocol_version(self) -> float:
        """The protocol's version: the DBC's ``VERSION`` (``"1.0"`` → 1.0; 0.0 when it names none)."""
        try:
            return float(self.db.version or 0.0)
        except ValueError:
            return 0.0

    def message(self, name: str) -> DbcMessage:
        """The DBC message ``name`` (raises :class:`ProtocolError` when unknown)."""
        try:
            return self.db.get_message_by_name(name)
        except KeyError:
            raise ProtocolError(f"frame {name}: not in the DBC") from None

    def frame_id(self, name: str) -> int:
        """Arbitration id of message ``name``."""
        return int(self.message(name).frame_id)

    def by_id(self, frame_id: int) -> DbcMessage | None:
        """The DBC message with this arbitration id, or None."""
        return self._by_id.get(frame_id)

    def encode(self, name: str, signals: Mapping[str, Any], timestamp: float = 0.0) -> can.Message:
        """A CAN FD frame of message ``name``; signals not given are 0.

        Enumerated signals take their choice name (``"SINE_SWEEP"``) or the raw integer.
        """
        msg = self._by_name.get(name)
        if msg is None:
            raise ProtocolError(f"frame {name}: not in the DBC")
        values = dict(self._defaults[name])
        n = len(values)
        values.update(signals)
        if len(values) != n:
            unknown = set(values) - set(self._defaults[name])
            raise ProtocolError(f"frame {name}: unknown signal(s) {', '.join(sorted(unknown))}")
        try:
            data = msg.encode(values, strict=False)
        except (cantools.database.EncodeError, KeyError, ValueError, TypeError, OverflowError) as exc:
            raise ProtocolError(f"frame {name}: cannot encode ({exc})") from None
        return can.Message(arbitration_id=msg.frame_id, data=data, is_fd=True, bitrate_switch=True,
                           is_extended_id=False, timestamp=timestamp)

    def decode(self, message: can.Message) -> Frame:
        """Decode one received frame (raises :class:`ProtocolError` for an unknown id or bad payload)."""
        msg = self._by_id.get(message.arbitration_id)
        if msg is None or message.is_extended_id:
            raise ProtocolError(f"frame 0x{message.arbitration_id:03X}: not in the DBC")
        data = bytes(message.data)
        if len(data) < msg.length:
            raise ProtocolError(f"frame {msg.name}: {len(data)} bytes, expected {msg.length}")
        try:
            raw = msg.decode(data, decode_choices=True, allow_truncated=False)
        except cantools.database.DecodeError as exc:  # cantools wraps bitstruct's unpacking errors in it
            raise ProtocolError(f"frame {msg.name}: cannot decode ({exc})") from None
        assert isinstance(raw, dict)
        return Frame(msg.name, {k: _plain(v) for k, v in raw.items()}, float(message.timestamp))


@dataclass(frozen=True)
class Amplitude:
    """A drive amplitude with its unit.

    Attributes
    ----------
    value : float
        Peak amplitude in ``unit``.
    unit : str
        ``"g"`` (acceleration, shaker), ``"mm"`` (displacement, shaker) or ``"deg"`` (angle, stage).
    """

    value: float
    unit: str

    def __post_init__(self) -> None:
        if self.unit not in UNITS:
            raise InvalidSetpoint(f"amplitude unit {self.unit!r}: expected one of {', '.join(UNITS)}")
        if not (self.value > 0 and self.value < float("inf")):
            raise InvalidSetpoint(f"amplitude {self.value!r}{self.unit}: must be positive and finite")

    def __str__(self) -> str:
        return f"{self.value:g}{self.unit}"

    @property
    def dbc_unit(self) -> str:
        """The DBC's ``Unit`` choice name."""
        return self.unit.upper()


def parse_amplitude(text: str) -> Amplitude:
    """``"0.5g"``, ``"2mm"``, ``"1deg"`` → :class:`Amplitude` (raises :class:`InvalidSetpoint`)."""
    m = _AMPLITUDE_RE.match(text)
    if not m:
        raise InvalidSetpoint(f"amplitude {text!r}: expected a number with unit g, mm or deg (e.g. 0.5g)")
    return Amplitude(float(m.group(1)), m.group(2))
