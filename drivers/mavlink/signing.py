"""MAVLink 2 message signing: checking the signatures of a whole framed buffer, and signing what is sent.

A signed MAVLink 2 frame has bit 0 of its incompatibility flags set and ends with 13 bytes: the link id
(1 byte), a 48-bit little-endian timestamp in units of 10 µs since 2015-01-01 00:00 UTC, and the first
6 bytes of SHA-256(secret ‖ frame from the magic byte to the end of the timestamp), where the secret is
32 bytes shared by every node of the network (pymavlink's ``MAVLink_message.sign_packet``).

Acceptance rule applied by :func:`check_signatures` (a frame here is one that passed its CRC and comes
from the configured system):

* **unsigned** – no signature (MAVLink 1 frames cannot carry one): rejected and counted.
* **badly signed** – the 6 signature bytes differ from the hash with our secret (another key, an edited
  frame, a changed link id or timestamp): rejected and counted, whatever its timestamp.
* **replayed** – correctly signed, but its timestamp breaks the protocol's timestamp rule:

  - per stream (system id, component id, link id), once the stream has an accepted frame, a frame is
    accepted only when its timestamp is strictly greater than the last accepted one (an exact copy of a
    frame, e.g. a radio duplicate, is therefore a replay too);
  - a frame that would open a new stream is accepted only when its timestamp is at most one minute
    (6 000 000 units) behind the monitor's current timestamp, the largest of the initial timestamp and
    every timestamp accepted so far on any stream.  A replay of a log starts the clock at 0 (a log is
    judged against its own timestamps, not today's clock); a live link starts it at the wall clock, as
    pymavlink's ``setup_signing`` does.

This is the rule of the MAVLink signing specification and of pymavlink 2.4's ``check_signature``, with one
deliberate difference: pymavlink stores a new stream's timestamp *before* it checks the signature, so a
single forged frame with a far-future timestamp shuts the genuine stream out; here only an accepted frame
moves any state.  The check is vectorised except for the hash itself (one ``hashlib`` call per signed
frame, about 0.5 µs); the timestamp rule is a per-stream running maximum.
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from drivers.mavlink.errors import TelemetryConfigError
from drivers.mavlink.framing import MAGIC_V2, FrameIndex

SECRET_BYTES = 32
SIGNATURE_BYTES = 13  # link id + 48-bit timestamp + 6-byte signature
IFLAG_SIGNED = 0x01
EPOCH_2015_UNIX_S = 1_420_070_400
ONE_MINUTE = 6_000_000  # in 10 µs units
_CHUNK = 262_144


def signing_timestamp(unix_s: float) -> int:
    """MAVLink signing timestamp (10 µs units since 2015-01-01 UTC) of a wall-clock time (s since 1970)."""
    return int(max(unix_s - EPOCH_2015_UNIX_S, 0.0) * 100_000)


@dataclass(frozen=True)
class SigningKey:
    """A MAVLink 2 signing secret and the link id used when sending.

    Attributes
    ----------
    secret : bytes
        The 32-byte shared secret (never shown in a repr or written to any output).
    link_id : int
        Link id written into frames this side signs (0–255); received frames may carry any link id.
    """

    secret: bytes = field(repr=False)
    link_id: int = 0

    def __post_init__(self) -> None:
        if len(self.secret) != SECRET_BYTES:
            raise TelemetryConfigError(f"MAVLink signing key: expected {SECRET_BYTES} bytes, got {len(self.secret)}")
        if not 0 <= self.link_id <= 255:
            raise TelemetryConfigError(f"MAVLink signing link id {self.link_id}: expected 0 to 255")


@dataclass
class SigningState:
    """What the timestamp rule remembers between batches (live links keep one across polls).

    Attributes
    ----------
    timestamp : int
        Current timestamp (10 µs units since 2015): the initial value, then the largest accepted.
    streams : dict
        ``(system id, component id, link id) → last accepted timestamp``.
    """

    timestamp: int = 0
    streams: dict[tuple[int, int, int], int] = field(default_factory=dict)

    @classmethod
    def live(cls) -> SigningState:
        """A state whose clock starts at the wall clock now (as pymavlink's ``setup_signing``)."""
        return cls(timestamp=signing_timestamp(time.time()))


@dataclass(frozen=True)
class SignatureCheck:
    """Outcome of :func:`check_signatures` for one framed buffer.

    Attributes
    ----------
    accepted : (n,) bool array
        Candidate frames correctly signed and within the timestamp rule (one entry per frame).
    unsigned, bad_signature, replayed : int
        Candidate frames rejected, by reason.
    """

    accepted: NDArray[np.bool_]
    unsigned: int
    bad_signature: int
    replayed: int

    def to_json(self) -> dict[str, int]:
        """``{"accepted", "unsigned", "bad_signature", "replayed"}``."""
        return {"accepted": int(self.accepted.sum()), "unsigned": self.unsigned,
                "bad_signature": self.bad_signature, "replayed": self.replayed}


def _signatures_ok(buf: bytes, starts: NDArray[np.int64], ends: NDArray[np.int64], secret: bytes,
                   raw: NDArray[np.uint8]) -> NDArray[np.bool_]:
    """Whether each frame ``buf[start:end]`` carries the signature of ``secret`` (end = after the signature)."""
    ok = np.zeros(starts.size, dtype=bool)
    sha256 = hashlib.sha256
    six = np.arange(6)
    for c0 in range(0, starts.size, _CHUNK):
        s_l = starts[c0:c0 + _CHUNK]
        e_l = ends[c0:c0 + _CHUNK]
        # whole digests joined, then the first 6 bytes of each row: cheaper than slicing every digest
        joined = b"".join([sha256(secret + buf[s:e]).digest() for s, e in zip(s_l.tolist(), (e_l - 6).tolist(),
                                                                               strict=True)])
        mine = np.frombuffer(joined, dtype=np.uint8).reshape(-1, 32)[:, :6]
        theirs = raw[(e_l - 6)[:, None] + six]
        ok[c0:c0 + _CHUNK] = (mine == theirs).all(axis=1)
    return ok


def _timestamp_rule(keys: NDArray[np.int64], ts: NDArray[np.int64], state: SigningState) -> NDArray[np.bool_]:
    """Accepted frames among correctly signed ones (file order); updates ``state``.

    Rejected frames never exceed the running maximum of accepted ones, so the monitor's clock before a
    frame is the running maximum of every earlier signed frame, and a stream's last accepted timestamp
    is the running maximum of its frames since it opened.
    """
    n = ts.size
    accepted = np.zeros(n, dtype=bool)
    if n == 0:
        return accepted
    before = np.empty(n, dtype=np.int64)
    before[0] = state.timestamp
    before[1:] = np.maximum(np.maximum.accumulate(ts)[:-1], state.timestamp)
    may_open = ts + ONE_MINUTE >= before
    for key in np.unique(keys).tolist():
        rows = np.flatnonzero(keys == key)
        skey = (key >> 16, (key >> 8) & 0xFF, key & 0xFF)
        last = state.streams.get(skey)
        if last is None:
            opening = np.flatnonzero(may_open[rows])
            if opening.size == 0:
                continue
            first = rows[opening[0]]
            accepted[first] = True
            last = int(ts[first])
            rows = rows[opening[0] + 1:]
        if rows.size:
            t = ts[rows]
            prior = np.empty(rows.size, dtype=np.int64)
            prior[0] = last
            prior[1:] = np.maximum(np.maximum.accumulate(t)[:-1], last)
            accepted[rows] = t > prior
            last = max(last, int(t.max()))
        state.streams[skey] = last
    if accepted.any():
        state.timestamp = max(state.timestamp, int(ts[accepted].max()))
    return accepted


def check_signatures(index: FrameIndex, candidates: NDArray[np.bool_], key: SigningKey,
                     state: SigningState | None = None) -> SignatureCheck:
    """Check the signature and timestamp of every candidate frame of a framed buffer.

    Parameters
    ----------
    index
        The framed buffer (frames in arrival order).
    candidates
        (n,) bool: frames to judge (valid CRC, configured system); the others are neither accepted nor counted.
    key
        The shared secret.
    state
        Timestamp memory, updated in place (None: a fresh one whose clock starts at 0, for a log replay).

    Returns
    -------
    SignatureCheck
    """
    st = SigningState() if state is None else state
    n = len(index)
    accepted = np.zeros(n, dtype=bool)
    if n == 0 or not candidates.any():
        return SignatureCheck(accepted, 0, 0, 0)
    raw = np.frombuffer(index.buffer, dtype=np.uint8)
    start = index.start
    flags = raw[np.minimum(start + 2, raw.size - 1)]
    signed = candidates & (raw[start] == MAGIC_V2) & ((flags & IFLAG_SIGNED) != 0)
    unsigned = int((candidates & ~signed).sum())
    rows = np.flatnonzero(signed)
    if rows.size == 0:
        return SignatureCheck(accepted, unsigned, 0, 0)
    s = start[rows]
    e = s + 12 + index.payload_len[rows] + SIGNATURE_BYTES
    good = _signatures_ok(index.buffer, s, e, key.secret, raw)
    bad = int((~good).sum())
    rows, e = rows[good], e[good]
    ts = np.zeros(rows.size, dtype=np.int64)
    for k in range(6):
        ts |= raw[e - 12 + k].astype(np.int64) << (8 * k)
    link = raw[e - 13].astype(np.int64)
    keys = (index.sysid[rows] << 16) | (index.compid[rows] << 8) | link
    ok = _timestamp_rule(keys, ts, st)
    accepted[rows[ok]] = True
    return SignatureCheck(accepted, unsigned, bad, int((~ok).sum()))


def setup_encoder_signing(encoder: Any, key: SigningKey, unix_s: float | None = None) -> None:
    """Make a pymavlink ``MAVLink`` encoder sign what it packs (``unix_s``: clock of its first frame)."""
    encoder.signing.secret_key = key.secret
    encoder.signing.sign_outgoing = True
    encoder.signing.link_id = key.link_id
    encoder.signing.timestamp = signing_timestamp(time.time() if unix_s is None else unix_s)


def advance_encoder_clock(encoder: Any, unix_s: float) -> None:
    """Move a signing encoder's timestamp up to ``unix_s`` (pymavlink adds 1 per frame, never less)."""
    encoder.signing.timestamp = max(int(encoder.signing.timestamp), signing_timestamp(unix_s))
