"""The ``[signing]`` table of a flight configuration: the MAVLink 2 signing secret the monitor requires.

::

    [signing]
    key_file = "vehicle.key"        # relative to the flight file; mode 0600
    # key_env = "ISOBENCH_MAVLINK_KEY"   # or an environment variable (instead of key_file)
    link_id = 0                     # link id of frames signed on this side (``health simulate``)

The secret is 32 bytes: a key file holds them raw or as 64 hexadecimal digits; an environment variable
holds 64 hexadecimal digits.  The secret lives only in memory: no output (JSON, text, report) holds it.
"""

from __future__ import annotations

import os
from pathlib import Path

from drivers.mavlink.signing import SECRET_BYTES, SigningKey
from ident.errors import InputError
from ident.toml_fields import Fields
from procedures.key_files import read_private_file

SIGNING_FIELDS = ("key_file", "key_env", "link_id")


def parse_secret(data: bytes, where: str) -> bytes:
    """32 raw bytes, or 64 hex digits (surrounding whitespace ignored) → the 32-byte secret."""
    if len(data) == SECRET_BYTES:
        return data
    text = data.strip()
    if len(text) == 2 * SECRET_BYTES:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    raise InputError(f"{where}: a MAVLink signing key is {SECRET_BYTES} bytes (raw) or {2 * SECRET_BYTES} "
                     f"hexadecimal digits, got {len(data)} bytes")


def read_secret_file(path: str | Path, link_id: int = 0) -> SigningKey:
    """A :class:`SigningKey` from a private key file (refused when others may read it)."""
    return SigningKey(parse_secret(read_private_file(path), str(path)), link_id)


def signing_from_flight(root: Fields, base_dir: Path) -> SigningKey | None:
    """The key named by the flight file's ``[signing]`` table (None without one)."""
    if not root.has("signing"):
        return None
    t = root.table("signing")
    t.reject_unknown(SIGNING_FIELDS)
    link = t.integer("link_id", 0, minimum=0)
    if link > 255:
        raise t.error("link_id", f"expected 0 to 255, got {link}")
    if t.has("key_file") == t.has("key_env"):
        raise t.error("key_file", "give exactly one of key_file and key_env")
    if t.has("key_file"):
        path = Path(t.string("key_file"))
        return read_secret_file(path if path.is_absolute() else base_dir / path, link)
    name = t.string("key_env")
    value = os.environ.get(name)
    if value is None:
        raise t.error("key_env", f"environment variable {name} is not set")
    return SigningKey(parse_secret(value.encode("utf-8", "replace"), f"environment variable {name}"), link)


def simulate_signing(key_file: str | None, flight_key: SigningKey | None) -> SigningKey | None:
    """The key ``health simulate`` signs with: ``--signing-key FILE``, else the flight file's, else none."""
    if key_file:
        return read_secret_file(key_file, flight_key.link_id if flight_key is not None else 0)
    return flight_key
