"""Reading isobench recordings: an MCAP session file → :class:`Recording` (numpy arrays per sensor,
status columns, commands, events, raw frames).

The file is walked by the generic layer (:mod:`bench.recording.mcap_file`), so a file cut short is read
up to its last complete record and a damaged chunk is skipped; the isobench channels (docs/contracts.md)
are then decoded, and :attr:`Recording.quality` says what was lost.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from bench.errors import InsufficientData, RecordingError
from bench.recording.mcap_file import McapSource, McapSummary, read_mcap
from bench.recording.quality import DataQuality, assess
from bench.recording.schemas import (
    COMMAND_PREFIX,
    EVENTS_TOPIC,
    FRAME_SCHEMA_NAME,
    FRAMES_TOPIC,
    KIND_KEY,
    METADATA_NAME,
    SAMPLE_JSON_SCHEMA_NAME,
    SAMPLE_SCHEMA_NAME,
    SENSOR_PREFIX,
    STATUS_PREFIX,
    decode_frame_arrays,
    decode_frames,
    decode_samples,
    decode_samples_json,
)
from drivers.samples import SampleBlock

if TYPE_CHECKING:
    import can  # only in annotations: python-can costs ~0.1 s to import (isobench record info)

#: Largest recording an analysis reads (bytes): it holds every frame and sample block in memory at once
#: (about 3× the file); ≈ 4 hours of streaming at the bench's 800 frames/s.
MAX_RECORDING_BYTES = 2 * 2**30


@dataclass(frozen=True)
class Event:
    """A session event: bench time (s), kind (e.g. ``start``, ``abort``, ``fault``), one-line message."""

    time_s: float
    kind: str
    message: str


@dataclass(frozen=True)
class Command:
    """A command sent to a device: bench time (s), device, command name, its fields."""

    time_s: float
    device: str
    name: str
    fields: dict[str, Any]


@dataclass(frozen=True)
class SensorRecord:
    """All recorded samples of one sensor, concatenated in order.

    Attributes
    ----------
    name : str
    platform : {"base", "payload"} or ""
        From the ``sensors`` metadata ("" when the sensor is not described there).
    position_m : (3,) array
        Position in its platform's frame (m); NaN when not described.
    orientation : (3, 3) array
        Columns: sensor x, y, z axes in platform axes; NaN when not described.
    time_s : (n,) array
        Node clock of each sample (s).
    accel : (n, 3) array or None
        Specific force in sensor axes (m/s²).
    gyro : (n, 3) array or None
        Angular rate in sensor axes (rad/s).
    counter : (n,) int64 array
    lost : int
        Samples the decoder found missing (sum of the blocks' ``lost_before``).
    sample_rate_hz : float
        Nominal rate from the metadata, else estimated from the node clock (NaN when unknown).
    blocks : int
        Number of recorded blocks.
    """

    name: str
    platform: str
    position_m: NDArray[np.float64]
    orientation: NDArray[np.float64]
    time_s: NDArray[np.float64]
    accel: NDArray[np.float64] | None
    gyro: NDArray[np.float64] | None
    counter: NDArray[np.int64]
    lost: int
    sample_rate_hz: float
    blocks: int = 0

    @property
    def gaps(self) -> int:
        """Counter gaps (places where samples are missing)."""
        return int(np.count_nonzero(np.diff(self.counter) > 1)) if self.counter.size > 1 else 0



@dataclass(frozen=True)
class SampleArrays:
    """Sample blocks of one sensor concatenated in order.

    Attributes
    ----------
    counter : (n,) int64 array
    time_s : (n,) float64 array
        Node clock of each sample (s).
    accel, gyro : (n, 3) float64 arrays or None
        Specific force (m/s²) and angular rate (rad/s) in sensor axes; None when a block lacks them.
    lost : int
        Samples the decoder found missing (sum of the blocks' ``lost_before``).
    """

    counter: NDArray[np.int64]
    time_s: NDArray[np.float64]
    accel: NDArray[np.float64] | None
    gyro: NDArray[np.float64] | None
    lost: int


def concat_blocks(blocks: Sequence[SampleBlock]) -> SampleArrays:
    """Concatenate the blocks of one sensor (empty arrays, no accel / gyro, when there are none)."""
    counter = np.concatenate([b.counter for b in blocks]) if blocks else np.zeros(0, dtype=np.int64)
    time_s = np.concatenate([b.time_s for b in blocks]) if blocks else np.zeros(0)
    has_accel = bool(blocks) and all(b.accel is not None for b in blocks if len(b))
    has_gyro = bool(blocks) and all(b.gyro is not None for b in blocks if len(b))
    accel = np.concatenate([b.accel for b in blocks if b.accel is not None]).reshape(-1, 3) if has_accel else None
    gyro = np.concatenate([b.gyro for b in blocks if b.gyro is not None]).reshape(-1, 3) if has_gyro else None
    return SampleArrays(counter=counter.astype(np.int64), time_s=time_s.astype(np.float64), accel=accel, gyro=gyro,
                        lost=int(sum(b.lost_before for b in blocks)))


@dataclass(frozen=True)
class Recording:
    """An isobench session recording, read back (docs/contracts.md).

    Attributes
    ----------
    source : str
    metadata : dict of str to str
        The ``isobench`` metadata record(s), merged.
    sensors : dict of str to SensorRecord
    events : list of Event
    commands : list of Command
    attachments : dict of str to bytes
    summary : McapSummary
        Channels, counts, rates, extent (``summary.extent.truncated``, ``lost_bytes``).
    """

    source: str
    metadata: dict[str, str]
    sensors: dict[str, SensorRecord]
    events: list[Event]
    commands: list[Command]
    attachments: dict[str, bytes]
    summary: McapSummary
    _status: dict[str, list[dict[str, Any]]] = field(repr=False)
    _frame_payloads: list[bytes] = field(repr=False)
    _blocks: dict[str, list[SampleBlock]] = field(repr=False)

    @property
    def truncated(self) -> bool:
        """The file was cut short (recorder killed); it is read up to its last complete chunk."""
        return self.summary.extent.truncated

    @property
    def lost_bytes(self) -> int:
        """Bytes of the incomplete tail that could not be read."""
        return self.summary.extent.lost_bytes

    @cached_property
    def quality(self) -> DataQuality:
        """The data-quality verdict (lost chunks and time ranges, truncation, lost samples; thresholds in
        :mod:`bench.recording.quality`)."""
        ext = self.summary.extent
        return assess(ext.damage, ext.truncated, ext.lost_bytes, self.summary.start_s, self.summary.end_s,
                      {n: int(s.counter.size) for n, s in self.sensors.items()},
                      {n: s.lost for n, s in self.sensors.items()}, ext.summary_damaged,
                      self.summary.metadata.get("isobench.session"))

    def require_sufficient(self) -> DataQuality:
        """The data-quality verdict, raising when the data are insufficient for an analysis.

        Raises
        ------
        InsufficientData
            "unknown: insufficient data (why)" — exit code 3.
        """
        q = self.quality
        if not q.sufficient:
            raise InsufficientData(f"{self.source}: unknown: insufficient data ({q.why()})")
        return q

    @property
    def excitation(self) -> dict[str, Any]:
        """The parsed ``excitation`` metadata (empty when absent)."""
        return self._json("excitation", {})

    @property
    def faults(self) -> list[Any]:
        """The parsed ``faults`` metadata (empty when absent)."""
        return self._json("faults", [])

    def metadata_json(self, key: str, default: Any = None) -> Any:
        """A metadata value parsed as JSON (``default`` when absent); raises RecordingError when invalid."""
        return self._json(key, default)

    def _json(self, key: str, default: Any) -> Any:
        text = self.metadata.get(key)
        if not text:
            return default
        try:
            return json.loads(text)
        except json.JSONDecodeError as exc:
            raise RecordingError(f"{self.source}: metadata {key!r} is not valid JSON") from exc

    @property
    def devices(self) -> tuple[str, ...]:
        """Devices with status messages."""
        return tuple(self._status)

    def status(self, device: str) -> dict[str, NDArray[Any]]:
        """Status of ``device`` as columns (``time_s`` and one array per field; numbers as float64).

        Raises
        ------
        RecordingError
            When the recording has no status for ``device``.
        """
        rows = self._status.get(device)
        if rows is None:
            raise RecordingError(f"{self.source}: no status recorded for device {device!r}"
                                 f" (have: {', '.join(self._status) or 'none'})")
        keys: list[str] = []
        for r in rows:
            keys += [k for k in r if k not in keys]
        out: dict[str, NDArray[Any]] = {}
        for k in keys:
            col = [r.get(k) for r in rows]
            if all(isinstance(v, int | float) and not isinstance(v, bool) for v in col):
                out[k] = np.asarray(col, dtype=float)
            else:
                out[k] = np.asarray(col, dtype=object)
        return out

    @cached_property
    def frame_count(self) -> int:
        """Raw CAN frames recorded."""
        return int(sum(decode_frame_arrays(p)["timestamp"].size for p in self._frame_payloads))

    def raw_frames(self) -> Iterator[can.Message]:
        """Every recorded raw CAN frame, lossless, in bus order."""
        for payload in self._frame_payloads:
            yield from decode_frames(payload)

    @property
    def block_sensors(self) -> tuple[str, ...]:
        """Sensors with recorded sample blocks."""
        return tuple(self._blocks)

    def sample_blocks(self, sensor: str) -> list[SampleBlock]:
        """The blocks of ``sensor`` exactly as recorded."""
        return list(self._blocks.get(sensor, []))

    @property
    def duration_s(self) -> float:
        """Bench time covered by the messages (s)."""
        return self.summary.end_s if self.summary.messages else 0.0



def read_recording(source: McapSource) -> Recording:
    """Read an isobench recording (a truncated one up to its last complete chunk).

    Parameters
    ----------
    source : path or seekable binary stream

    Raises
    ------
    RecordingError
        Not MCAP, unreadable, an MCAP file from another writer ("not an isobench recording"), or larger
        than :data:`MAX_RECORDING_BYTES`.
    """
    if isinstance(source, str | os.PathLike) and os.path.isfile(source):
        size = os.path.getsize(source)
        if size > MAX_RECORDING_BYTES:
            raise RecordingError(f"{os.fspath(source)}: {size / 2**30:.2f} GiB, more than the "
                                 f"{MAX_RECORDING_BYTES / 2**30:g} GiB an analysis reads into memory "
                                 "(≈ 4 h of streaming at the bench's rate)")
    col = read_mcap(source, keep_payloads=True)
    name, extent = col.source, col.extent
    meta = col.metadata.get(METADATA_NAME, {})
    if KIND_KEY not in meta:
        assert col.header is not None
        if extent.damaged and col.header.library.startswith("isobench"):
            raise RecordingError(f"{name}: isobench recording whose metadata is damaged "
                                 f"({extent.damage[0].describe()})")
        if extent.truncated and col.header.library.startswith("isobench"):
            raise RecordingError(f"{name}: isobench recording truncated before its metadata "
                                 f"({extent.complete_end} of {extent.size} bytes readable)")
        raise RecordingError(f"{name}: not an isobench recording (no {KIND_KEY!r} metadata)")
    summary = col.summary()
    status: dict[str, list[dict[str, Any]]] = {}
    blocks: dict[str, list[SampleBlock]] = {}
    frames: list[bytes] = []
    events: list[Event] = []
    commands: list[Command] = []
    try:
        for cid, items in col.payloads.items():
            ch = col.channels[cid]
            sch = col.schemas.get(ch.schema_id)
            topic = ch.topic
            if topic == FRAMES_TOPIC and sch is not None and sch.name == FRAME_SCHEMA_NAME:
                frames += [p for _, p in items]
            elif topic.startswith(SENSOR_PREFIX) and sch is not None and sch.name == SAMPLE_SCHEMA_NAME:
                blocks[topic[len(SENSOR_PREFIX):]] = [decode_samples(p) for _, p in items]
            elif topic.startswith(SENSOR_PREFIX) and sch is not None and sch.name == SAMPLE_JSON_SCHEMA_NAME:
                blocks[topic[len(SENSOR_PREFIX):]] = [decode_samples_json(p) for _, p in items]
            elif topic.startswith(STATUS_PREFIX):
                status[topic[len(STATUS_PREFIX):]] = [json.loads(p) for _, p in items]
            elif topic.startswith(COMMAND_PREFIX):
                dev = topic[len(COMMAND_PREFIX):]
                for _, p in items:
                    d = json.loads(p)
                    commands.append(Command(float(d["time_s"]), dev, str(d["name"]), dict(d.get("fields", {}))))
            elif topic == EVENTS_TOPIC:
                for _, p in items:
                    d = json.loads(p)
                    events.append(Event(float(d["time_s"]), str(d["kind"]), str(d["message"])))
    except (ValueError, KeyError, TypeError) as exc:
        raise RecordingError(f"{name}: undecodable message on an isobench channel ({exc})") from exc
    events.sort(key=lambda e: e.time_s)
    commands.sort(key=lambda c: c.time_s)
    sensors = _sensor_records(name, meta, blocks)
    return Recording(source=name, metadata=dict(meta), sensors=sensors, events=events, commands=commands,
                     attachments={a.name: bytes(a.data) for a in col.attachments}, summary=summary,
                     _status=status, _frame_payloads=frames, _blocks=blocks)


def _sensor_records(name: str, meta: dict[str, str], blocks: dict[str, list[SampleBlock]]) -> dict[str, SensorRecord]:
    described: dict[str, dict[str, Any]] = {}
    if meta.get("sensors"):
        try:
            for s in json.loads(meta["sensors"]):
                described[str(s["name"])] = s
        except (json.JSONDecodeError, KeyError, TypeError) as exc:
            raise RecordingError(f"{name}: metadata 'sensors' is not a JSON list of sensors") from exc
    out: dict[str, SensorRecord] = {}
    for sensor in list(described) + [s for s in blocks if s not in described]:
        d = described.get(sensor, {})
        arrays = concat_blocks(blocks.get(sensor, []))
        counter, time_s, accel, gyro = arrays.counter, arrays.time_s, arrays.accel, arrays.gyro
        if not blocks.get(sensor):  # described but no samples (yet): empty arrays for its instruments
            accel = np.zeros((0, 3)) if d.get("accel", True) else None
            gyro = np.zeros((0, 3)) if d.get("gyro", False) else None
        rate = float(d["sample_rate_hz"]) if d.get("sample_rate_hz") else float("nan")
        if not np.isfinite(rate) and time_s.size > 1 and time_s[-1] > time_s[0]:
            rate = float((counter[-1] - counter[0]) / (time_s[-1] - time_s[0]))
        pos = np.asarray(d.get("position_m", [np.nan] * 3), dtype=float).reshape(3)
        ori = np.asarray(d.get("orientation", np.full((3, 3), np.nan)), dtype=float).reshape(3, 3)
        out[sensor] = SensorRecord(name=sensor, platform=str(d.get("platform", "")), position_m=pos,
                                   orientation=ori, time_s=time_s, accel=accel, gyro=gyro, counter=counter,
                                   lost=arrays.lost, sample_rate_hz=rate, blocks=len(blocks.get(sensor, [])))
    return out


