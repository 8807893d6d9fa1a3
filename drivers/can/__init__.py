"""The bench's CAN FD protocol (``isobench.dbc``) and its device clients.

- :mod:`drivers.can.protocol` — the DBC, frame encode / decode with cantools, CRC, units.
- :mod:`drivers.can.stream_codec` — vectorised batch codec of the sensor streaming frames.
- :mod:`drivers.can.bus` — python-can buses from configuration.
- :mod:`drivers.can.network` — one bus shared by several clients (dispatch, taps, send guards).
- :mod:`drivers.can.shaker`, :mod:`drivers.can.stage`, :mod:`drivers.can.stream` — device clients.
"""

from drivers.can.bus import BusConfig, open_bus
from drivers.can.clock import Clock, MonotonicClock
from drivers.can.errors import (
    BusError,
    CanError,
    CommandRejected,
    CommandTimeout,
    DeviceAlarm,
    DeviceClosed,
    HeartbeatLost,
    InvalidSetpoint,
    ProtocolError,
)
from drivers.can.network import CanNetwork
from drivers.can.protocol import Amplitude, Codec, load_database, parse_amplitude
from drivers.can.shaker import ShakerController
from drivers.can.stage import RotaryStage
from drivers.can.stream import SensorStream, StreamStats
from drivers.can.stream_codec import StreamCodec

__all__ = [
    "Amplitude", "BusConfig", "BusError", "CanError", "CanNetwork", "Clock", "Codec", "CommandRejected",
    "CommandTimeout", "DeviceAlarm", "DeviceClosed", "HeartbeatLost", "InvalidSetpoint", "MonotonicClock",
    "ProtocolError", "RotaryStage", "SensorStream", "ShakerController", "StreamCodec", "StreamStats",
    "load_database", "open_bus", "parse_amplitude",
]
