"""Live MAVLink telemetry over UDP: datagrams framed and decoded like a log, STATUSTEXT sent back."""

from __future__ import annotations

import dataclasses
import select
import socket
import time
from dataclasses import dataclass
from types import TracebackType

import numpy as np

from drivers.mavlink.errors import TelemetryConfigError, TelemetryError
from drivers.mavlink.framing import scan_stream
from drivers.mavlink.signing import SigningState
from drivers.mavlink.streams import ImuStream
from drivers.mavlink.tlog import TelemetryCounts, TelemetrySelection, decode_index
from drivers.mavlink.writer import new_mavlink

DEFAULT_ADDRESS = "127.0.0.1:14550"


def parse_address(text: str) -> tuple[str, int]:
    """``host:port`` → (host, port); raises :class:`TelemetryConfigError` naming the text."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise TelemetryConfigError(f"udp address {text!r}: expected HOST:PORT, e.g. {DEFAULT_ADDRESS}")
    return host, int(port)


@dataclass(frozen=True)
class LiveBatch:
    """What one :meth:`UdpTelemetry.poll` received.

    Attributes
    ----------
    streams : dict of str to ImuStream
        New samples per role, later than any sample delivered before (log time = s since the first
        datagram).
    counts : TelemetryCounts
        Counts over this batch's datagrams.
    late : int
        Samples dropped because they were not newer than samples already delivered.
    """

    streams: dict[str, ImuStream]
    counts: TelemetryCounts
    late: int


class UdpTelemetry:
    """A UDP MAVLink endpoint (bound to 127.0.0.1 unless told otherwise).

    Parameters
    ----------
    address
        ``host:port`` to bind.
    selection
        Streams to decode.
    reply_to
        ``host:port`` for what is sent back (STATUSTEXT, the downlink); default: the last sender of a datagram.
    system_id, component_id
        Source of the messages this endpoint sends.
    """

    def __init__(self, address: str = DEFAULT_ADDRESS, selection: TelemetrySelection | None = None,
                 reply_to: str | None = None, system_id: int = 255, component_id: int = 191) -> None:
        host, port = parse_address(address)
        self.selection = selection or TelemetrySelection()
        self._reply = parse_address(reply_to) if reply_to else None
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        except OSError:  # pragma: no cover - the OS keeps its default
            pass
        try:
            self._sock.bind((host, port))
        except OSError as exc:
            self._sock.close()
            raise TelemetryError(f"udp {address}: cannot bind ({exc.strerror})") from None
        self._sock.setblocking(False)
        self._mav = new_mavlink(system_id, component_id)
        self._sender: tuple[str, int] | None = None
        self._last_t: dict[str, float] = {}
        self._t0: float | None = None
        self._signing = SigningState.live() if self.selection.signing is not None else None
        self._closed = False

    @property
    def address(self) -> tuple[str, int]:
        """The bound (host, port)."""
        host, port = self._sock.getsockname()[:2]
        return str(host), int(port)

    def poll(self, timeout_s: float = 0.1, max_datagrams: int = 10_000) -> LiveBatch:
        """Receive what arrives within ``timeout_s`` (returns early once datagrams stop coming)."""
        chunks: list[bytes] = []
        stamps: list[float] = []
        deadline = time.monotonic() + timeout_s
        while len(chunks) < max_datagrams:
            wait = max(deadline - time.monotonic(), 0.0) if not chunks else 0.0
            ready, _, _ = select.select([self._sock], [], [], wait)
            if not ready:
                break
            try:
                data, sender = self._sock.recvfrom(65535)
            except BlockingIOError:
                continue
            now = time.time()
            if self._t0 is None:
                self._t0 = now
            self._sender = (str(sender[0]), int(sender[1]))
            chunks.append(data)
            stamps.append(now)
        return self._decode(chunks, stamps)

    def _decode(self, chunks: list[bytes], stamps: list[float]) -> LiveBatch:
        buf = b"".join(chunks)
        index = scan_stream(buf)
        if len(index):
            ends = np.cumsum([len(c) for c in chunks])
            which = np.searchsorted(ends, index.start, side="right")
            t0 = self._t0 or 0.0
            recv_us = (np.asarray(stamps)[which] * 1e6).astype(np.int64)
            # decode_index counts time from its first frame; shift so log time = s since first datagram
            first = int(round(t0 * 1e6))
            recv_us = np.concatenate([[first], recv_us])
            index = dataclasses.replace(index, log_time_us=recv_us[1:])
            log = decode_index(index, self.selection, "udp", self._signing)
            shift = (int(recv_us[1]) - first) * 1e-6
        else:
            log = decode_index(index, self.selection, "udp", self._signing)
            shift = 0.0
        streams: dict[str, ImuStream] = {}
        late = 0
        for role, s in log.streams.items():
            last = self._last_t.get(role, -np.inf)
            keep = s.time_s > last
            late += int((~keep).sum())
            if keep.any():
                streams[role] = dataclasses.replace(
                    s, time_s=s.time_s[keep], log_time_s=s.log_time_s[keep] + shift,
                    accel=s.accel[keep], gyro=s.gyro[keep])
                self._last_t[role] = float(s.time_s[keep][-1])
        return LiveBatch(streams=streams, counts=log.counts, late=late)

    def send_frame(self, frame: bytes) -> int:
        """Send an already packed frame to the reply address (default: the last sender); returns its length.

        Raises :class:`TelemetryError` when no destination is known yet or the socket refuses.
        """
        dest = self._reply or self._sender
        if dest is None:
            raise TelemetryError("udp: no destination yet (nothing received, no reply address)")
        try:
            return int(self._sock.sendto(frame, dest))
        except OSError as exc:
            raise TelemetryError(f"udp {dest[0]}:{dest[1]}: send failed ({exc.strerror})") from None

    def send_statustext(self, text: str, severity: int = 4) -> bytes:
        """Send an unsigned STATUSTEXT (``severity``: MAV_SEVERITY, 4 = WARNING) to the reply address.

        Returns the frame sent; raises :class:`TelemetryError` when no destination is known yet.
        (``health live`` sends through :class:`drivers.mavlink.downlink.MavlinkSender`, which signs.)
        """
        msg = self._mav.statustext_encode(severity, text.encode("utf-8")[:50])
        frame: bytes = msg.pack(self._mav)
        self.send_frame(frame)
        return frame

    def close(self) -> None:
        """Close the socket (idempotent)."""
        if not self._closed:
            self._closed = True
            self._sock.close()

    def __enter__(self) -> UdpTelemetry:
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
