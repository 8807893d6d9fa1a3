"""Sending MAVLink 2 messages down a link (UDP or a serial port), signed when the link is, bytes counted.

A :class:`MavlinkSender` packs pymavlink messages with one encoder (one sequence counter, one source
system / component), signs them (MAVLink 2 signing, wall-clock timestamps, the key's link id) when given a
key, hands each frame to a sink and counts what was sent: frames and bytes per message type.  The bytes
counted are the MAVLink frames themselves (header, payload, CRC, signature); a UDP/IP header or a radio's
own framing is not counted.

Sinks: the live endpoint's UDP socket (:class:`drivers.mavlink.udp.UdpTelemetry`, which sends to its reply
address or the last sender) or a serial port (:class:`SerialPort`, raw 8N1 at the stated baud rate, opened
with the standard library's ``termios``).
"""

from __future__ import annotations

import os
import termios
import time
import tty
from dataclasses import dataclass, field
from types import TracebackType
from typing import Any, Protocol

from drivers.mavlink.errors import TelemetryConfigError, TelemetryError
from drivers.mavlink.signing import SigningKey, advance_encoder_clock, setup_encoder_signing
from drivers.mavlink.writer import new_mavlink

DEFAULT_BAUD = 57600
BAUD_RATES = {b: getattr(termios, f"B{b}") for b in (9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600)
              if hasattr(termios, f"B{b}")}


class FrameSink(Protocol):
    """Where packed frames go."""

    def send_frame(self, frame: bytes) -> int:
        """Send one frame; returns the bytes sent (raises :class:`TelemetryError` when it cannot)."""
        ...


@dataclass(frozen=True)
class DownlinkTarget:
    """A parsed ``--downlink`` value.

    Attributes
    ----------
    kind : {"udp", "serial"}
    host, port : str, int
        UDP destination (``kind == "udp"``).
    device, baud : str, int
        Serial device and baud rate (``kind == "serial"``).
    """

    kind: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = DEFAULT_BAUD

    def describe(self) -> str:
        """``udp:HOST:PORT`` or ``serial:DEVICE:BAUD``."""
        return f"udp:{self.host}:{self.port}" if self.kind == "udp" else f"serial:{self.device}:{self.baud}"


def parse_downlink(text: str) -> DownlinkTarget:
    """``udp:HOST:PORT``, ``HOST:PORT`` or ``serial:DEVICE[:BAUD]`` → :class:`DownlinkTarget`.

    Raises :class:`TelemetryConfigError` naming the text.
    """
    from drivers.mavlink.udp import parse_address

    if text.startswith("serial:"):
        rest = text[len("serial:"):]
        device, sep, baud = rest.rpartition(":")
        if not sep or not baud.isdigit():
            device, baud = rest, str(DEFAULT_BAUD)
        if not device:
            raise TelemetryConfigError(f"downlink {text!r}: expected serial:DEVICE[:BAUD], "
                                       "e.g. serial:/dev/ttyUSB0:57600")
        if int(baud) not in BAUD_RATES:
            raise TelemetryConfigError(f"downlink {text!r}: baud {baud} not one of "
                                       f"{', '.join(str(b) for b in BAUD_RATES)}")
        return DownlinkTarget(kind="serial", device=device, baud=int(baud))
    host, port = parse_address(text.removeprefix("udp:"))
    return DownlinkTarget(kind="udp", host=host, port=port)


class SerialPort:
    """A serial port opened raw (8 data bits, no parity, 1 stop bit, no flow control) for writing frames.

    Parameters
    ----------
    device
        Path of the tty (e.g. ``/dev/ttyUSB0``, a telemetry radio).
    baud
        Baud rate (one of :data:`BAUD_RATES`).
    """

    def __init__(self, device: str, baud: int = DEFAULT_BAUD) -> None:
        if baud not in BAUD_RATES:
            raise TelemetryConfigError(f"serial {device}: baud {baud} not supported")
        try:
            self._fd = os.open(device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError as exc:
            raise TelemetryError(f"serial {device}: cannot open ({exc.strerror})") from None
        try:
            tty.setraw(self._fd)
            attrs = termios.tcgetattr(self._fd)
            attrs[2] = (attrs[2] & ~(termios.PARENB | termios.CSTOPB | termios.CSIZE)) | termios.CS8 | \
                termios.CLOCAL | termios.CREAD
            if hasattr(termios, "CRTSCTS"):
                attrs[2] &= ~termios.CRTSCTS
            attrs[4] = attrs[5] = BAUD_RATES[baud]
            termios.tcsetattr(self._fd, termios.TCSANOW, attrs)
        except termios.error as exc:
            os.close(self._fd)
            raise TelemetryError(f"serial {device}: not a serial port ({exc.args[-1]})") from None
        self.device = device
        self.baud = baud
        self._closed = False

    def send_frame(self, frame: bytes) -> int:
        """Write one frame (the whole of it: a full output buffer waits up to 1 s)."""
        done = 0
        deadline = time.monotonic() + 1.0
        while done < len(frame):
            try:
                done += os.write(self._fd, frame[done:])
            except BlockingIOError:
                if time.monotonic() > deadline:
                    raise TelemetryError(f"serial {self.device}: output blocked") from None
                time.sleep(0.001)
            except OSError as exc:
                raise TelemetryError(f"serial {self.device}: write failed ({exc.strerror})") from None
        return done

    def close(self) -> None:
        """Close the port (idempotent)."""
        if not self._closed:
            self._closed = True
            os.close(self._fd)

    def __enter__(self) -> SerialPort:
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


@dataclass
class SentCounts:
    """What a :class:`MavlinkSender` sent.

    Attributes
    ----------
    frames, bytes : dict of str to int
        Per message type (``"STATUSTEXT"``, ``"DEBUG_VECT"``, …): frames and MAVLink bytes sent.
    failures : int
        Messages not sent (no destination yet, a write error).
    """

    frames: dict[str, int] = field(default_factory=dict)
    bytes: dict[str, int] = field(default_factory=dict)
    failures: int = 0

    @property
    def total_bytes(self) -> int:
        """All MAVLink bytes sent."""
        return sum(self.bytes.values())


class MavlinkSender:
    """A MAVLink 2 encoder feeding a :class:`FrameSink`, signing when given a key, counting what it sent.

    Parameters
    ----------
    sink
        Where the frames go.
    system_id, component_id
        Source of the frames (a companion computer: the vehicle's system id, 191 = MAV_COMP_ID_ONBOARD_COMPUTER).
    signing
        Sign every frame with this key (timestamps from the wall clock, at least 1 more per frame).
    """

    def __init__(self, sink: FrameSink, system_id: int = 1, component_id: int = 191,
                 signing: SigningKey | None = None) -> None:
        self.sink = sink
        self.mav = new_mavlink(system_id, component_id)
        self.signed = signing is not None
        if signing is not None:
            setup_encoder_signing(self.mav, signing)
        self.counts = SentCounts()

    def pack(self, msg: Any) -> bytes:
        """The frame of ``msg`` (a pymavlink message), signed when this sender signs."""
        if self.signed:
            advance_encoder_clock(self.mav, time.time())
        frame: bytes = msg.pack(self.mav)
        return frame

    def send(self, msg: Any) -> bytes:
        """Pack and send ``msg``; returns the frame. Raises :class:`TelemetryError` when it could not be sent."""
        frame = self.pack(msg)
        try:
            n = self.sink.send_frame(frame)
        except TelemetryError:
            self.counts.failures += 1
            raise
        kind = msg.get_type()
        self.counts.frames[kind] = self.counts.frames.get(kind, 0) + 1
        self.counts.bytes[kind] = self.counts.bytes.get(kind, 0) + n
        return frame
