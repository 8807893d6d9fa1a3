"""python-can buses built from configuration (interface, channel, bitrates, CAN FD)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import can

from drivers.can.errors import BusError

#: Interfaces whose python-can constructor takes the bit timing as ``bitrate`` / ``data_bitrate``
#: (the ``remote`` bridge's server opens its own bus with its own bit timing).
_NO_BITRATE = {"virtual", "socketcan", "remote"}


def _interface_errors() -> tuple[type[BaseException], ...]:
    errors: list[type[BaseException]] = [can.CanError, OSError]
    try:  # the python-can-remote bridge reports a closed connection with its own exception
        from can_remote.websocket import WebsocketClosed
    except ImportError:  # pragma: no cover - the bridge is optional
        pass
    else:
        errors.append(WebsocketClosed)
    return tuple(errors)


#: What an interface raises when the bus itself fails (adapter unplugged, bridge connection lost).
BUS_ERRORS: tuple[type[BaseException], ...] = _interface_errors()


def describe_bus_error(exc: BaseException, bus: can.BusABC | None = None) -> str:
    """One line naming a bus failure; on the python-can-remote bridge, a lost connection says so."""
    text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    bridged = bus is not None and type(bus).__module__.startswith("can_remote")
    if type(exc).__name__ == "WebsocketClosed" or (bridged and isinstance(exc, OSError)):
        return f"connection to the bridge lost ({text})"
    return text


@dataclass(frozen=True)
class BusConfig:
    """How to open the bench bus.

    Attributes
    ----------
    interface : str
        python-can interface name (``virtual``, ``socketcan``, ``pcan``, ``kvaser``, ``vector`` …).
    channel : str
        Interface channel (``can0``, ``PCAN_USBBUS1``, a virtual channel name …).
    bitrate : int
        Nominal (arbitration) bit rate (bit/s).
    data_bitrate : int
        CAN FD data-phase bit rate (bit/s).
    fd : bool
        Open the bus in CAN FD mode (the bench protocol needs it).
    options : dict
        Further keyword arguments passed to ``can.Bus`` unchanged.
    """

    interface: str = "virtual"
    channel: str = "isobench"
    bitrate: int = 1_000_000
    data_bitrate: int = 5_000_000
    fd: bool = True
    options: Mapping[str, Any] = field(default_factory=dict)

    def kwargs(self) -> dict[str, Any]:
        """Keyword arguments for ``can.Bus``."""
        kw: dict[str, Any] = {"interface": self.interface, "channel": self.channel, "fd": self.fd}
        if self.interface == "virtual":
            kw["protocol"] = can.CanProtocol.CAN_FD if self.fd else can.CanProtocol.CAN_20
            kw["preserve_timestamps"] = True
            kw.pop("fd")
        elif self.interface not in _NO_BITRATE:
            kw["bitrate"] = self.bitrate
            if self.fd:
                kw["data_bitrate"] = self.data_bitrate
        kw.update(self.options)
        return kw


def open_bus(config: BusConfig) -> can.BusABC:
    """Open the bus described by ``config`` (raises :class:`BusError` with one line on failure)."""
    errors: tuple[type[BaseException], ...] = (*BUS_ERRORS, ValueError, ImportError, TypeError)
    try:
        return can.Bus(**config.kwargs())
    except errors as exc:
        msg = str(exc).splitlines()[0] if str(exc) else exc.__class__.__name__
        raise BusError(f"bus {config.interface}:{config.channel}: cannot open ({msg})") from None


def close_bus(bus: can.BusABC) -> None:
    """Shut ``bus`` down; a bus already gone (adapter unplugged, bridge down) is only marked shut down.

    python-can shuts a bus down again when it is garbage-collected unless its own ``shutdown`` completed;
    marking it through :meth:`can.BusABC.shutdown` keeps a dead connection from failing a second time.
    """
    try:
        bus.shutdown()
    except BUS_ERRORS:
        can.BusABC.shutdown(bus)
