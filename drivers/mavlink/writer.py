"""Writing .tlog files with pymavlink's encoder: each frame prefixed by its 8-byte big-endian µs stamp."""

from __future__ import annotations

import struct
from pathlib import Path
from types import TracebackType
from typing import Any, BinaryIO

from drivers.mavlink.errors import TelemetryError
from drivers.mavlink.signing import SigningKey, advance_encoder_clock, setup_encoder_signing


def new_mavlink(system_id: int, component_id: int) -> Any:
    """A pymavlink MAVLink 2 encoder (ardupilotmega dialect) for one system / component."""
    from pymavlink.dialects.v20 import ardupilotmega as dialect

    return dialect.MAVLink(None, srcSystem=system_id, srcComponent=component_id)


class TlogWriter:
    """Context manager writing a .tlog.

    Parameters
    ----------
    target
        File path (created / truncated) or a binary stream.
    signing
        Sign every frame packed by :meth:`write_message` (MAVLink 2 signing, the key's link id); each
        frame's signing timestamp follows its log stamp (and increases by at least 1 per frame).
    """

    def __init__(self, target: str | Path | BinaryIO, signing: SigningKey | None = None) -> None:
        self._signing = signing
        self._own = isinstance(target, str | Path)
        if isinstance(target, str | Path):
            try:
                self._fh: BinaryIO = Path(target).open("wb")
            except OSError as exc:
                raise TelemetryError(f"{target}: cannot write telemetry log ({exc.strerror})") from None
        else:
            self._fh = target
        self._encoders: dict[tuple[int, int], Any] = {}
        self._closed = False
        self.frames = 0

    def encoder(self, system_id: int, component_id: int) -> Any:
        """The pymavlink encoder of ``system_id / component_id`` (one sequence counter per source)."""
        key = (system_id, component_id)
        if key not in self._encoders:
            self._encoders[key] = new_mavlink(system_id, component_id)
            if self._signing is not None:
                setup_encoder_signing(self._encoders[key], self._signing, 0.0)
        return self._encoders[key]

    def write_message(self, msg: Any, system_id: int, component_id: int, log_time_unix_s: float) -> bytes:
        """Pack ``msg`` (a pymavlink message object) from ``system_id/component_id``; returns the frame."""
        enc = self.encoder(system_id, component_id)
        if self._signing is not None:
            advance_encoder_clock(enc, log_time_unix_s)
        frame: bytes = msg.pack(enc)
        self.write_frame(frame, log_time_unix_s)
        return frame

    def write_frame(self, frame: bytes, log_time_unix_s: float) -> None:
        """Write an already packed frame with its receive stamp (s since 1970)."""
        self._fh.write(struct.pack(">Q", int(round(log_time_unix_s * 1e6))) + frame)
        self.frames += 1

    def close(self) -> None:
        """Flush and close (idempotent; a stream passed in is flushed, not closed)."""
        if self._closed:
            return
        self._closed = True
        self._fh.flush()
        if self._own:
            self._fh.close()

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
