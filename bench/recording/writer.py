"""``SessionRecorder``: one chunked, compressed MCAP file per bench session.

Every completed chunk goes straight to the operating system (no user-space buffering), so a recorder
killed at any instant — SIGKILL included — leaves a file that :func:`bench.recording.read_recording`
reads up to its last completed chunk; ``fsync`` additionally protects against power loss.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import IO, TYPE_CHECKING, Any, Literal

from mcap.writer import CompressionType, Writer

from bench.errors import RecordingError
from bench.recording.schemas import (
    COMMAND_PREFIX,
    EVENTS_TOPIC,
    FORMAT_KEY,
    FORMAT_VERSION,
    FRAME_SCHEMA,
    FRAME_SCHEMA_NAME,
    FRAMES_TOPIC,
    KIND_KEY,
    METADATA_NAME,
    SAMPLE_JSON_SCHEMA,
    SAMPLE_JSON_SCHEMA_NAME,
    SAMPLE_SCHEMA,
    SAMPLE_SCHEMA_NAME,
    SENSOR_PREFIX,
    STATUS_PREFIX,
    encode_frames,
    encode_samples,
    encode_samples_json,
    json_schema,
    to_jsonable,
)
from drivers.samples import SampleBlock

if TYPE_CHECKING:
    import can  # only in annotations: python-can costs ~0.1 s to import

FsyncPolicy = Literal["chunk", "interval", "never"]
Compression = Literal["zstd", "lz4", "none"]

#: Default uncompressed chunk size (bytes): small, so a killed recorder loses little.
DEFAULT_CHUNK_SIZE = 128 * 1024
#: Frames per ``CanFrameBatch`` message at most.
MAX_FRAMES_PER_MESSAGE = 4096

_MEDIA_TYPES = {".toml": "application/toml", ".json": "application/json", ".txt": "text/plain",
                ".csv": "text/csv", ".dbc": "text/plain", ".unv": "text/plain", ".uff": "text/plain"}


def _time_ns(time_s: float) -> int:
    """Bench time (s) → MCAP log time (ns, clamped at 0)."""
    return max(0, int(round(float(time_s) * 1e9)))


def _isobench_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("isobench")
    except PackageNotFoundError:  # pragma: no cover
        return "unknown"


class _DurableFile:
    """Write-through file: every write reaches the OS at once; fsync by policy."""

    def __init__(self, path: Path, policy: FsyncPolicy, interval_s: float) -> None:
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self._pos = 0
        self._policy = policy
        self._interval = interval_s
        self._last_sync = time.monotonic()

    def write(self, data: bytes | bytearray | memoryview) -> int:
        view = memoryview(data)
        while view.nbytes:
            n = os.write(self._fd, view)
            view = view[n:]
            self._pos += n
        if self._policy == "chunk" or (self._policy == "interval"
                                       and time.monotonic() - self._last_sync >= self._interval):
            self.sync()
        return len(data)

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        pass

    def sync(self) -> None:
        os.fsync(self._fd)
        self._last_sync = time.monotonic()

    def close(self) -> None:
        if self._fd >= 0:
            os.fsync(self._fd)
            os.close(self._fd)
            self._fd = -1


class SessionRecorder:
    """Record one bench session into an MCAP file.

    Parameters
    ----------
    target : path or binary stream
        File to create (replaced if present) or a writable binary stream (``BytesIO`` …; left open).
    metadata : mapping of str to str (or JSON-able values)
        Session metadata (docs/contracts.md: ``isobench.kind``, ``bench_config``, ``isolator``,
        ``excitation``, ``faults``, ``sim``, ``sensors``); non-string values are stored as JSON.
        ``isobench.kind`` defaults to ``"bench-session"``.
    attachments : mapping of str to bytes or str
        Files stored whole (name → content), e.g. ``{"bench.toml": ..., "isolator.toml": ...}``.
    chunk_size : int
        Uncompressed chunk size (bytes) at which a chunk is compressed and written.
    compression : {"zstd", "lz4", "none"}
    fsync : {"interval", "chunk", "never"}
        When to ``fsync`` a file target: at most every ``fsync_interval_s`` (default), after every
        write, or only at close.  Data reaches the OS at every completed chunk whatever the policy.
    fsync_interval_s : float
    max_chunk_age_s : float or None
        Also close the open chunk when it is older than this (wall-clock seconds), so slow sessions
        still reach the disk regularly.  ``None`` keeps chunks open until full.
    sample_encoding : {"cdr", "json"}
        Sample blocks as ROS 2 CDR (``ros2msg`` schema; default, fast) or JSON (``jsonschema``; about
        20× slower to write, for tools that only read JSON).  Both are lossless and plot in Foxglove.

    Notes
    -----
    Use as a context manager; :meth:`close` is idempotent.  Times are bench time (s since session
    start), stored as MCAP log times in ns.
    """

    def __init__(self, target: str | os.PathLike[str] | IO[bytes], metadata: Mapping[str, Any] | None = None,
                 attachments: Mapping[str, bytes | str] | None = None, *, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 compression: Compression = "zstd", fsync: FsyncPolicy = "interval",
                 fsync_interval_s: float = 1.0, max_chunk_age_s: float | None = 2.0,
                 sample_encoding: Literal["cdr", "json"] = "cdr") -> None:
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
        if compression not in comp:
            raise RecordingError(f"recording compression: expected zstd, lz4 or none, got {compression!r}")
        if fsync not in ("interval", "chunk", "never"):
            raise RecordingError(f"recording fsync: expected interval, chunk or never, got {fsync!r}")
        if sample_encoding not in ("cdr", "json"):
            raise RecordingError(f"recording sample_encoding: expected cdr or json, got {sample_encoding!r}")
        self._sample_json = sample_encoding == "json"
        self._file: _DurableFile | None = None
        if isinstance(target, str | os.PathLike):
            self.path: Path | None = Path(target)
            try:
                self._file = _DurableFile(self.path, fsync, fsync_interval_s)
            except OSError as exc:
                raise RecordingError(f"{self.path}: cannot create recording: {exc.strerror}") from exc
            stream: Any = self._file
        else:
            self.path = None
            stream = target
        self._writer = Writer(stream, chunk_size=chunk_size, compression=comp[compression])
        self._writer.start(profile="", library=f"isobench {_isobench_version()}")
        self._closed = False
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._sequence: dict[int, int] = {}
        self._max_chunk_age = max_chunk_age_s
        self._chunk_opened: float | None = None
        self.frames_written = 0
        self.samples_written = 0
        self.messages_written = 0
        meta = {KIND_KEY: "bench-session"}
        for key, value in (metadata or {}).items():
            meta[str(key)] = value if isinstance(value, str) else json.dumps(to_jsonable(value))
        meta[FORMAT_KEY] = FORMAT_VERSION
        self._writer.add_metadata(METADATA_NAME, meta)
        for name, content in (attachments or {}).items():
            self.add_attachment(name, content)

    # ------------------------------------------------------------------ plumbing
    def _check_open(self) -> None:
        if self._closed:
            raise RecordingError(f"{self.path or 'recording'}: recorder is closed")

    def _schema(self, name: str, encoding: str, data: bytes) -> int:
        sid = self._schemas.get(name)
        if sid is None:
            sid = self._schemas[name] = self._writer.register_schema(name=name, encoding=encoding, data=data)
        return sid

    def _channel(self, topic: str, schema_name: str, schema_encoding: str, schema_data: bytes,
                 message_encoding: str) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            sid = self._schema(schema_name, schema_encoding, schema_data)
            cid = self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding=message_encoding, schema_id=sid)
            self._sequence[cid] = 0
        return cid

    def _add(self, channel: int, time_s: float, data: bytes) -> None:
        t = _time_ns(time_s)
        seq = self._sequence[channel]
        self._sequence[channel] = seq + 1
        self._writer.add_message(channel_id=channel, log_time=t, publish_time=t, data=data, sequence=seq)
        self.messages_written += 1
        if self._max_chunk_age is not None:
            now = time.monotonic()
            if self._chunk_opened is None:
                self._chunk_opened = now
            elif now - self._chunk_opened >= self._max_chunk_age:
                self.flush()

    def _json_channel(self, topic: str, title: str, example: dict[str, Any]) -> int:
        if topic not in self._channels:
            return self._channel(topic, title, "jsonschema", json_schema(title, example), "json")
        return self._channels[topic]

    # ------------------------------------------------------------------ public API
    def write_can_frames(self, messages: Sequence[can.Message], time_s: float | None = None) -> None:
        """Record raw frames, lossless, in the order given (any batching).

        Parameters
        ----------
        messages : sequence of can.Message
        time_s : float, optional
            Log time of the batch (s, bench time); default the first frame's timestamp.
        """
        self._check_open()
        if not messages:
            return
        cid = self._channel(FRAMES_TOPIC, FRAME_SCHEMA_NAME, "ros2msg", FRAME_SCHEMA.encode(), "cdr")
        for lo in range(0, len(messages), MAX_FRAMES_PER_MESSAGE):
            part = messages[lo:lo + MAX_FRAMES_PER_MESSAGE]
            self._add(cid, part[0].timestamp if time_s is None else time_s, encode_frames(part))
            self.frames_written += len(part)

    def write_samples(self, block: SampleBlock) -> None:
        """Record one decoded sample block on ``/sensors/<sensor>`` (log time: its first sample)."""
        self._check_open()
        if len(block) == 0 and block.lost_before == 0:
            return
        t0 = float(block.time_s[0]) if len(block) else 0.0
        if self._sample_json:
            cid = self._channel(SENSOR_PREFIX + block.sensor, SAMPLE_JSON_SCHEMA_NAME, "jsonschema",
                                SAMPLE_JSON_SCHEMA, "json")
            self._add(cid, t0, encode_samples_json(block))
        else:
            cid = self._channel(SENSOR_PREFIX + block.sensor, SAMPLE_SCHEMA_NAME, "ros2msg",
                                SAMPLE_SCHEMA.encode(), "cdr")
            self._add(cid, t0, encode_samples(block))
        self.samples_written += len(block)

    def write_status(self, device: str, time_s: float, fields: Mapping[str, Any]) -> None:
        """Device status (e.g. shaker ``frequency_hz``, ``amplitude``, ``axis``, ``state``) on ``/status/<device>``."""
        self._check_open()
        msg = {"time_s": float(time_s), **to_jsonable(dict(fields))}
        cid = self._json_channel(STATUS_PREFIX + device, f"isobench.Status.{device}", msg)
        self._add(cid, time_s, json.dumps(msg).encode())

    def write_command(self, device: str, time_s: float, name: str, fields: Mapping[str, Any]) -> None:
        """A command sent to ``device`` on ``/commands/<device>``."""
        self._check_open()
        msg = {"time_s": float(time_s), "name": name, "fields": to_jsonable(dict(fields))}
        cid = self._json_channel(COMMAND_PREFIX + device, "isobench.Command",
                                 {"time_s": 0.0, "name": "", "fields": {}})
        self._add(cid, time_s, json.dumps(msg).encode())

    def write_event(self, time_s: float, kind: str, message: str) -> None:
        """A session event (start, abort, fault, alarm, …) on ``/events``."""
        self._check_open()
        msg = {"time_s": float(time_s), "kind": kind, "message": message}
        cid = self._json_channel(EVENTS_TOPIC, "isobench.Event", msg)
        self._add(cid, time_s, json.dumps(msg).encode())

    def add_metadata(self, name: str, values: Mapping[str, Any]) -> None:
        """An extra metadata record (later records override earlier keys on reading)."""
        self._check_open()
        self._writer.add_metadata(name, {str(k): v if isinstance(v, str) else json.dumps(to_jsonable(v))
                                         for k, v in values.items()})

    def add_attachment(self, name: str, content: bytes | str, media_type: str | None = None,
                       time_s: float = 0.0) -> None:
        """Store a file whole (bench configuration, isolator TOML, DBC, …)."""
        self._check_open()
        data = content.encode() if isinstance(content, str) else bytes(content)
        media = media_type or _MEDIA_TYPES.get(Path(name).suffix.lower(), "application/octet-stream")
        t = _time_ns(time_s)
        self._writer.add_attachment(create_time=t, log_time=t, name=name, media_type=media, data=data)

    def flush(self) -> None:
        """Compress and write the open chunk now (it reaches the OS at once)."""
        self._check_open()
        finalize = getattr(self._writer, "_Writer__finalize_chunk", None)
        if finalize is not None:
            finalize()
        self._chunk_opened = None
        if self._file is not None:
            self._file.sync()

    def close(self) -> None:
        """Finish the file (summary, indexes, footer); idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
        finally:
            if self._file is not None:
                self._file.close()

    def __enter__(self) -> SessionRecorder:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
