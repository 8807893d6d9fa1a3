"""One entry point for every flight log: the format is detected from the content, then read."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from drivers.mavlink.errors import TelemetryError
from drivers.mavlink.tlog import TelemetryLog, TelemetrySelection, read_tlog
from drivers.onboard.dataflash import default_ardupilot_streams, read_dataflash
from drivers.onboard.detect import LogFormat, detect_format
from drivers.onboard.mapping import OnboardImu, check_streams
from drivers.onboard.ulog import default_px4_streams, read_ulog

#: Largest flight log a replay reads (bytes): ≈ 9 flight hours of two 200 Hz HIGHRES_IMU streams in a tlog
#: (119 MB an hour), about 7 GB of memory while it is analysed.  Longer logs are split first.
MAX_LOG_BYTES = 2**30


@dataclass(frozen=True)
class OnboardSelection:
    """The streams to read from each onboard format (a flight configuration gives both).

    Defaults: PX4 ``sensor_combined`` instance 0 = base, 1 = payload; ArduPilot ``IMU`` instance 0 =
    base, 1 = payload (the tlog convention's id 0 / id 1).
    """

    ulog: tuple[OnboardImu, ...] = field(default_factory=default_px4_streams)
    dataflash: tuple[OnboardImu, ...] = field(default_factory=default_ardupilot_streams)

    def __post_init__(self) -> None:
        check_streams(self.ulog)
        check_streams(self.dataflash)


def read_flight_log(source: str | Path | bytes, selection: TelemetrySelection | None = None,
                    onboard: OnboardSelection | None = None) -> tuple[LogFormat, TelemetryLog]:
    """Detect the format of ``source`` and read it.

    Parameters
    ----------
    source
        A .tlog, PX4 ULog or ArduPilot DataFlash file (or the bytes of a tlog or ULog).
    selection
        What to decode from a tlog (default: DESIGN.md §6's convention).
    onboard
        What to read from onboard logs (default :class:`OnboardSelection`).

    Returns
    -------
    (format, log)
        ``"tlog"``, ``"ulog"`` or ``"dataflash"``, and the log with the streams by role.

    Raises
    ------
    drivers.onboard.detect.NotAFlightLog
        Not one of the three formats (one line naming the file).
    TelemetryError
        The file cannot be read, or is larger than :data:`MAX_LOG_BYTES`.
    """
    if not isinstance(source, bytes | bytearray):
        try:
            size = Path(source).stat().st_size
        except OSError:
            size = 0  # detect_format names the file and says why it cannot be read
        if size > MAX_LOG_BYTES:
            raise TelemetryError(f"{source}: {size / 2**30:.2f} GiB, more than the {MAX_LOG_BYTES / 2**30:g} GiB "
                                 "a replay reads (≈ 9 h of 2 × 200 Hz telemetry); split the log")
    fmt = detect_format(source)
    sel = onboard or OnboardSelection()
    if fmt == "ulog":
        return fmt, read_ulog(source, sel.ulog)
    if fmt == "dataflash":
        if isinstance(source, bytes | bytearray):
            raise TypeError("DataFlash logs are read from a file (pymavlink maps it)")
        return fmt, read_dataflash(source, sel.dataflash)
    return fmt, read_tlog(source, selection)

