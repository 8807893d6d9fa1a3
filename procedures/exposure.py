"""Network exposure: what listens binds 127.0.0.1 unless told otherwise, and says so when told otherwise."""

from __future__ import annotations

import ipaddress
import socket


def is_loopback(host: str) -> bool:
    """Whether ``host`` (an address or a name) resolves to a loopback address only."""
    try:
        infos = socket.getaddrinfo(host, None, type=socket.SOCK_DGRAM)
    except (OSError, UnicodeError):
        return False
    addrs = {str(info[4][0]) for info in infos}
    try:
        return bool(addrs) and all(ipaddress.ip_address(a.split("%")[0]).is_loopback for a in addrs)
    except ValueError:
        return False


def exposure_warning(host: str, port: int, what: str = "telemetry") -> str | None:
    """A one-line warning when a socket bound to ``host:port`` is reachable from other machines."""
    if is_loopback(host):
        return None
    return (f"isobench: warning: listening on {host}:{port}, reachable from other machines: anyone on that "
            f"network can send {what} (require signed telemetry with a flight [signing] key)")
