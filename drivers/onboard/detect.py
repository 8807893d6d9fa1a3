"""Which kind of flight log a file is, from its content (never its name).

* PX4 ULog: the file starts with the magic ``ULog`` 0x01 0x12 0x35 (then a version byte and the
  header timestamp).
* ArduPilot DataFlash: the file starts with a FMT record — ``0xA3 0x95 0x80`` — whose Length byte is at
  least 3 and whose Name is printable ASCII (ArduPilot writes the FMT of FMT first).
* MAVLink telemetry log (.tlog): the records of the first 64 KiB, framed by
  :func:`drivers.mavlink.framing.scan_tlog` (8-byte big-endian µs stamp, then a 0xFD / 0xFE frame that
  lines up with the next record), hold at least one frame whose CRC is right.

Anything else (an empty file, /dev/null, a picture) is refused with one line naming the file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from drivers.mavlink.errors import TelemetryError
from drivers.mavlink.framing import check_crc, scan_tlog
from drivers.onboard.dataflash_format import FMT_TYPE, HEAD

LogFormat = Literal["tlog", "ulog", "dataflash"]
ULOG_MAGIC = b"ULog\x01\x12\x35"
HEAD_BYTES = 65_536
NOT_A_LOG = "not a MAVLink tlog, PX4 ULog or DataFlash log"


class NotAFlightLog(TelemetryError):
    """The file is none of the log formats the replay reads."""


def read_head(source: str | Path | bytes, size: int = HEAD_BYTES) -> tuple[str, bytes]:
    """(name, first ``size`` bytes) of a file or byte string.

    Raises
    ------
    TelemetryError
        The file is missing, a directory or unreadable (one line naming it).
    """
    if isinstance(source, bytes | bytearray):
        return "<bytes>", bytes(source[:size])
    name = str(source)
    try:
        with Path(source).open("rb") as fh:
            return name, fh.read(size)
    except FileNotFoundError:
        raise TelemetryError(f"{name}: no such log file") from None
    except IsADirectoryError:
        raise TelemetryError(f"{name}: is a directory, expected a log file") from None
    except OSError as exc:
        raise TelemetryError(f"{name}: cannot read ({exc.strerror})") from None


def format_of(head: bytes) -> LogFormat | None:
    """The format of a file whose first bytes are ``head`` (None: none of them)."""
    if head.startswith(ULOG_MAGIC):
        return "ulog"
    if len(head) >= 8 and head[:2] == HEAD and head[2] == FMT_TYPE and head[4] >= 3:
        name = head[5:9].rstrip(b"\0")
        if name and all(32 < b < 127 for b in name):
            return "dataflash"
    if len(head) >= 16:
        index = scan_tlog(head)
        if len(index) and check_crc(index)[0].any():
            return "tlog"
    return None


def detect_format(source: str | Path | bytes) -> LogFormat:
    """The format of a log file (or its bytes), from its content.

    Raises
    ------
    NotAFlightLog
        ``"<file>: not a MAVLink tlog, PX4 ULog or DataFlash log (…)"``.
    TelemetryError
        The file cannot be read.
    """
    name, head = read_head(source)
    fmt = format_of(head)
    if fmt is None:
        what = "empty file" if not head else f"starts with {head[:8].hex(' ')}"
        raise NotAFlightLog(f"{name}: {NOT_A_LOG} ({what})")
    return fmt
