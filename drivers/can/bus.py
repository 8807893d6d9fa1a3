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


def open_bus(config: BusConfig) -> can.BusABC:
    """Open the bus described by ``config`` (raises :class:`BusError` with one line on failure)."""
    try:
        return can.Bus(**config.kwargs())
    except (*BUS_ERRORS, ValueError, ImportError, TypeError) as exc:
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
