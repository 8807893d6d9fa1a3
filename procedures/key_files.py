"""Secret key files: read only when nobody but their owner can read them.

A private key (an Ed25519 record-signing key, a MAVLink signing secret) in a file that the group or other
users may read or write is refused with one line naming the file and the ``chmod`` that fixes it.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from ident.errors import InputError

PRIVATE_MODE = 0o600


def check_private_file(path: str | Path) -> Path:
    """Raise :class:`InputError` unless ``path`` is a regular file with no group / other permissions."""
    p = Path(path)
    try:
        st = p.stat()
    except FileNotFoundError:
        raise InputError(f"{p}: no such key file") from None
    except OSError as exc:
        raise InputError(f"{p}: cannot read key file ({exc.strerror})") from None
    if not stat.S_ISREG(st.st_mode):
        raise InputError(f"{p}: not a regular file, expected a key file")
    mode = stat.S_IMODE(st.st_mode)
    if mode & 0o077:
        raise InputError(f"{p}: private key file is open to other users (mode {mode:04o}); "
                         f"refusing it — run: chmod 600 {p}")
    return p


def read_private_file(path: str | Path) -> bytes:
    """The bytes of a private key file, after :func:`check_private_file`."""
    p = check_private_file(path)
    try:
        return p.read_bytes()
    except OSError as exc:
        raise InputError(f"{p}: cannot read key file ({exc.strerror})") from None


def write_private_file(path: str | Path, data: bytes) -> Path:
    """Create ``path`` with mode 0600 (never readable by others, not even for an instant); no overwrite."""
    p = Path(path)
    try:
        fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, PRIVATE_MODE)
    except FileExistsError:
        raise InputError(f"{p}: already exists (not overwriting a key)") from None
    except OSError as exc:
        raise InputError(f"{p}: cannot create key file ({exc.strerror})") from None
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)
    os.chmod(p, PRIVATE_MODE)  # the umask may have removed bits, never added any: make it exact
    return p
