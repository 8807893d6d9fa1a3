"""Which topic / message, instance and fields of an onboard log carry each named IMU stream.

A stream (``base``, ``payload``, …) is an accelerometer source and a gyro source.  Both may be the same
record (PX4 ``sensor_combined``, ArduPilot ``IMU``) or two records merged by time (PX4 ``sensor_accel`` /
``sensor_gyro`` multi-instances, ArduPilot ``ACC`` / ``GYR`` batch messages).  The mapping says where
the numbers are and how to scale them to SI units; where the sensor sits and how its axes are turned
(position, axes sign and permutation) belongs to the flight configuration's IMU geometry, which the
replay applies to every stream alike.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from drivers.mavlink.errors import TelemetryConfigError

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_FIELD = re.compile(r"^[A-Za-z_][A-Za-z0-9_.]*(\[[0-9]+\])?$")

PX4_COMBINED_ACCEL = ("accelerometer_m_s2[0]", "accelerometer_m_s2[1]", "accelerometer_m_s2[2]")
PX4_COMBINED_GYRO = ("gyro_rad[0]", "gyro_rad[1]", "gyro_rad[2]")
ARDUPILOT_ACCEL = ("AccX", "AccY", "AccZ")
ARDUPILOT_GYRO = ("GyrX", "GyrY", "GyrZ")


@dataclass(frozen=True)
class SensorSource:
    """Where one three-axis quantity (specific force or angular rate) is in an onboard log.

    Attributes
    ----------
    topic : str
        PX4 ULog topic (``sensor_combined``) or DataFlash message name (``IMU``, ``ACC``, ``GYR``).
    fields : tuple of 3 str
        The x, y, z fields (ULog array elements as pyulog names them: ``gyro_rad[0]``).
    instance : int
        ULog multi-instance id, or DataFlash instance (value of ``instance_field``; for old logs without
        that column, instance k is read from message ``topic`` (k = 0) or ``topic`` + str(k + 1)).
    time_field : str
        Sample time field; ``time_scale_s`` converts it to seconds (µs → 1e-6).
    scale : float
        Factor to SI units (m/s² for an accelerometer, rad/s for a gyro).
    instance_field : str or None
        DataFlash column telling instances apart (``"I"``); None for ULog (instances are multi-ids).
    time_offset_field : str or None
        Field added to ``time_field`` (same unit) to give this quantity's own sample time, e.g. PX4
        ``sensor_combined.accelerometer_timestamp_relative``; the value −2³¹ (PX4's "invalid") drops
        the sample.
    """

    topic: str
    fields: tuple[str, str, str]
    instance: int = 0
    time_field: str = "timestamp"
    time_scale_s: float = 1e-6
    scale: float = 1.0
    instance_field: str | None = None
    time_offset_field: str | None = None

    def __post_init__(self) -> None:
        where = f"onboard source {self.topic!r}"
        if not isinstance(self.topic, str) or not _NAME.match(self.topic):
            raise TelemetryConfigError(f"{where}: topic must be a plain name (letters, digits, _)")
        if len(self.fields) != 3 or not all(isinstance(f, str) and _FIELD.match(f) for f in self.fields):
            raise TelemetryConfigError(f"{where}: expected three field names, got {list(self.fields)}")
        if len(set(self.fields)) != 3:
            raise TelemetryConfigError(f"{where}: the three fields must differ, got {list(self.fields)}")
        if isinstance(self.instance, bool) or not isinstance(self.instance, int) or not 0 <= self.instance <= 255:
            raise TelemetryConfigError(f"{where}: instance must be an integer 0..255, got {self.instance!r}")
        for name, value in (("time_field", self.time_field), ("instance_field", self.instance_field),
                            ("time_offset_field", self.time_offset_field)):
            if value is not None and (not isinstance(value, str) or not _FIELD.match(value)):
                raise TelemetryConfigError(f"{where}: {name} must be a field name, got {value!r}")
        if not (math.isfinite(self.time_scale_s) and self.time_scale_s > 0):
            raise TelemetryConfigError(f"{where}: time_scale_s must be positive, got {self.time_scale_s!r}")
        if not (math.isfinite(self.scale) and self.scale != 0):
            raise TelemetryConfigError(f"{where}: scale must be finite and non-zero, got {self.scale!r}")

    @property
    def label(self) -> str:
        """``topic[instance]``, as in counts and messages."""
        return f"{self.topic}[{self.instance}]"

    def same_record(self, other: SensorSource) -> bool:
        """Whether ``other`` is read from the same records with the same sample time."""
        return (self.topic, self.instance, self.time_field, self.instance_field, self.time_offset_field) == (
            other.topic, other.instance, other.time_field, other.instance_field, other.time_offset_field)


@dataclass(frozen=True)
class OnboardImu:
    """One named IMU stream of an onboard log: its accelerometer and gyro sources.

    Attributes
    ----------
    name : str
        Role of the stream (``"base"``, ``"payload"``).
    accel : SensorSource
        Specific force along the sensor's x, y, z (m/s² after ``accel.scale``).
    gyro : SensorSource
        Angular rate about the sensor's x, y, z (rad/s after ``gyro.scale``).
    """

    name: str
    accel: SensorSource
    gyro: SensorSource

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not _NAME.match(self.name):
            raise TelemetryConfigError(f"onboard stream {self.name!r}: name must be a plain name")

    @property
    def combined(self) -> bool:
        """Whether accelerometer and gyro come from the same records (no merge by time)."""
        return self.accel.same_record(self.gyro)

    @classmethod
    def px4_sensor_combined(cls, name: str, instance: int = 0) -> OnboardImu:
        """PX4 ``sensor_combined`` (gyro time ``timestamp``, accel time + ``accelerometer_timestamp_relative``)."""
        return cls(name, SensorSource("sensor_combined", PX4_COMBINED_ACCEL, instance,
                                      time_offset_field="accelerometer_timestamp_relative"),
                   SensorSource("sensor_combined", PX4_COMBINED_GYRO, instance))

    @classmethod
    def px4_sensor_accel_gyro(cls, name: str, instance: int = 0) -> OnboardImu:
        """PX4 ``sensor_accel`` / ``sensor_gyro`` multi-instance ``instance``, by ``timestamp_sample``."""
        return cls(name, SensorSource("sensor_accel", ("x", "y", "z"), instance, time_field="timestamp_sample"),
                   SensorSource("sensor_gyro", ("x", "y", "z"), instance, time_field="timestamp_sample"))

    @classmethod
    def ardupilot_imu(cls, name: str, instance: int = 0) -> OnboardImu:
        """ArduPilot DataFlash ``IMU`` instance ``instance`` (``I`` column; IMU / IMU2 / IMU3 in old logs)."""
        return cls(name, SensorSource("IMU", ARDUPILOT_ACCEL, instance, "TimeUS", instance_field="I"),
                   SensorSource("IMU", ARDUPILOT_GYRO, instance, "TimeUS", instance_field="I"))

    @classmethod
    def ardupilot_batch(cls, name: str, instance: int = 0) -> OnboardImu:
        """ArduPilot DataFlash ``ACC`` / ``GYR`` messages of ``instance``, by their ``SampleUS`` time."""
        return cls(name, SensorSource("ACC", ARDUPILOT_ACCEL, instance, "SampleUS", instance_field="I"),
                   SensorSource("GYR", ARDUPILOT_GYRO, instance, "SampleUS", instance_field="I"))


PRESETS = {
    "px4_sensor_combined": OnboardImu.px4_sensor_combined,
    "px4_sensor_accel_gyro": OnboardImu.px4_sensor_accel_gyro,
    "ardupilot_imu": OnboardImu.ardupilot_imu,
    "ardupilot_batch": OnboardImu.ardupilot_batch,
}
_TABLE_KEYS = ("preset", "instance", "topic", "accel_fields", "gyro_topic", "gyro_fields", "gyro_instance",
               "time_field", "time_scale_s", "instance_field", "accel_scale", "gyro_scale")


def check_streams(streams: Sequence[OnboardImu]) -> tuple[OnboardImu, ...]:
    """Validate a set of streams: names unique, no two streams reading the same accelerometer records.

    Raises
    ------
    TelemetryConfigError
        One line naming the stream.
    """
    names: set[str] = set()
    accels: dict[tuple[str, int], str] = {}
    for s in streams:
        if not isinstance(s, OnboardImu):
            raise TelemetryConfigError(f"onboard streams: expected OnboardImu, got {type(s).__name__}")
        if s.name in names:
            raise TelemetryConfigError(f"onboard stream {s.name!r}: named twice")
        names.add(s.name)
        key = (s.accel.topic, s.accel.instance)
        if key in accels:
            raise TelemetryConfigError(f"onboard stream {s.name!r}: reads {s.accel.label}, as {accels[key]!r} does")
        accels[key] = s.name
    return tuple(streams)


def _unknown_key(where: str, key: str, known: Sequence[str], what: str = "key") -> TelemetryConfigError:
    near = difflib.get_close_matches(key, known, n=1)
    hint = f" (did you mean {near[0]!r}?)" if near else f" (expected one of {', '.join(known)})"
    return TelemetryConfigError(f"{where}: unknown {what} {key!r}{hint}")


def _fields3(where: str, key: str, value: object) -> tuple[str, str, str]:
    if not isinstance(value, list | tuple) or len(value) != 3 or not all(isinstance(v, str) for v in value):
        raise TelemetryConfigError(f"{where}: {key} must be three field names, got {value!r}")
    return (value[0], value[1], value[2])


def _integer(at: str, key: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise TelemetryConfigError(f"{at}: {key} must be an integer, got {value!r}")
    return value


def _number(at: str, key: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TelemetryConfigError(f"{at}: {key} must be a number, got {value!r}")
    return float(value)


def _text(at: str, key: str, value: object) -> str:
    if not isinstance(value, str):
        raise TelemetryConfigError(f"{at}: {key} must be a string, got {value!r}")
    return value


def onboard_imu_from_table(name: str, table: Mapping[str, object], where: str = "") -> OnboardImu:
    """Build a stream from a configuration table (a flight TOML's ``[imu.<name>.ulog]``, say).

    Either ``preset`` (``px4_sensor_combined``, ``px4_sensor_accel_gyro``, ``ardupilot_imu``,
    ``ardupilot_batch``) with an optional ``instance``, or an explicit ``topic`` with ``accel_fields`` and
    ``gyro_fields`` (``gyro_topic`` / ``gyro_instance`` when the gyro is in other records).  Optional in
    both cases, overriding the preset: ``time_field``, ``time_scale_s``, ``instance_field`` ("" for none),
    ``accel_scale``, ``gyro_scale``, and (with a topic) the field lists.

    Raises
    ------
    TelemetryConfigError
        One line: ``where``, the key and what was expected (unknown keys name the nearest valid one).
    """
    at = where or f"onboard stream {name!r}"
    for key in table:
        if key not in _TABLE_KEYS:
            raise _unknown_key(at, key, _TABLE_KEYS)
    instance = _integer(at, "instance", table.get("instance", 0))
    try:
        preset = table.get("preset")
        if preset is not None:
            if not isinstance(preset, str) or preset not in PRESETS:
                raise _unknown_key(at, str(preset), tuple(PRESETS), "preset")
            base = PRESETS[preset](name, instance)
        elif "topic" in table:
            topic = _text(at, "topic", table["topic"])
            base = OnboardImu(name, SensorSource(topic, _fields3(at, "accel_fields", table.get("accel_fields")),
                                                 instance),
                              SensorSource(_text(at, "gyro_topic", table.get("gyro_topic", topic)),
                                           _fields3(at, "gyro_fields", table.get("gyro_fields")),
                                           _integer(at, "gyro_instance", table.get("gyro_instance", instance))))
        else:
            raise TelemetryConfigError(f"{at}: give a preset or a topic")
        common: dict[str, Any] = {}
        if "time_field" in table:
            common["time_field"] = _text(at, "time_field", table["time_field"])
        if "time_scale_s" in table:
            common["time_scale_s"] = _number(at, "time_scale_s", table["time_scale_s"])
        if "instance_field" in table:
            common["instance_field"] = _text(at, "instance_field", table["instance_field"]) or None
        accel = dataclasses.replace(base.accel, **common)
        gyro = dataclasses.replace(base.gyro, **common)
        if preset is not None:
            if "accel_fields" in table:
                accel = dataclasses.replace(accel, fields=_fields3(at, "accel_fields", table["accel_fields"]))
            if "gyro_fields" in table:
                gyro = dataclasses.replace(gyro, fields=_fields3(at, "gyro_fields", table["gyro_fields"]))
        if "accel_scale" in table:
            accel = dataclasses.replace(accel, scale=_number(at, "accel_scale", table["accel_scale"]))
        if "gyro_scale" in table:
            gyro = dataclasses.replace(gyro, scale=_number(at, "gyro_scale", table["gyro_scale"]))
        return OnboardImu(name, accel, gyro)
    except TelemetryConfigError as exc:
        msg = str(exc)
        raise TelemetryConfigError(msg if msg.startswith(at) else f"{at}: {msg}") from None
