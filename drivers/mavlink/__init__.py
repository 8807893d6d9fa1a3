"""MAVLink telemetry: .tlog reading (fast whole-buffer framing), live UDP, .tlog writing (pymavlink)."""

from drivers.mavlink.errors import TelemetryConfigError, TelemetryError
from drivers.mavlink.imu import ImuMessageSpec, message_layout
from drivers.mavlink.streams import Gap, ImuStream
from drivers.mavlink.tlog import (
    StreamSource,
    TelemetryCounts,
    TelemetryLog,
    TelemetrySelection,
    read_tlog,
)
from drivers.mavlink.udp import DEFAULT_ADDRESS, LiveBatch, UdpTelemetry, parse_address
from drivers.mavlink.writer import TlogWriter, new_mavlink

__all__ = [
    "DEFAULT_ADDRESS", "Gap", "ImuMessageSpec", "ImuStream", "LiveBatch", "StreamSource", "TelemetryConfigError",
    "TelemetryCounts", "TelemetryError", "TelemetryLog", "TelemetrySelection", "TlogWriter", "UdpTelemetry",
    "message_layout", "new_mavlink", "parse_address", "read_tlog",
]
