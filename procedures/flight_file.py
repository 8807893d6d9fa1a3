"""Flight configuration files: telemetry convention, IMU geometry and diagnosis settings of a flight.

A flight configuration (TOML, ``procedures/flights/default.toml`` by default) names the isolator file and
formulation, the telemetry convention (system id, IMU message and fields, which component / IMU id is the
base and which the payload), each IMU's position and axes, and the diagnosis settings.  For onboard
logs, ``[imu.<role>.ulog]`` and ``[imu.<role>.dataflash]`` say which PX4 topic / ArduPilot message and
instance carry that IMU (:func:`drivers.onboard.onboard_imu_from_table`); the position and axes of
``[imu.<role>]`` apply whatever the log's format.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drivers.mavlink import ImuMessageSpec, StreamSource, TelemetrySelection
from drivers.mavlink.errors import TelemetryConfigError
from drivers.onboard import OnboardImu, OnboardSelection, onboard_imu_from_table
from ident.errors import InputError
from ident.health.bank import NoiseModel
from ident.health.diagnosis import HealthConfig
from ident.health.motion import ImuGeometry
from ident.health.posterior import SwitchingPrior
from ident.model.formulation import check_formulation
from ident.model.isolator_file import IsolatorSpec, load_isolator
from ident.toml_fields import Fields, load_toml
from procedures.flight_signing import signing_from_flight

ROLES = ("base", "payload")


def default_flight_path() -> Path:
    """``procedures/flights/default.toml``."""
    return Path(__file__).resolve().parent / "flights" / "default.toml"


@dataclass(frozen=True)
class TrackSettings:
    """Window settings of the frequency tracks (s, s, Hz)."""

    window_s: float = 4.0
    hop_s: float = 2.0
    band_hz: tuple[float, float] = (3.0, 35.0)


@dataclass(frozen=True)
class FlightConfig:
    """A parsed flight configuration.

    Attributes
    ----------
    source : str
    spec : IsolatorSpec
    formulation : str
    selection : TelemetrySelection
    geometry : dict of role → ImuGeometry
    health : HealthConfig
    tracks : TrackSettings
    severity : int
        MAV_SEVERITY of the STATUSTEXT sent in live mode for a degraded (or degrading) leg
        (``[live] statustext_severity``, default 4 = WARNING).
    severity_broken, severity_intact : int
        The same for a broken leg (``statustext_severity_broken``, default 2 = CRITICAL) and for a return to
        intact (``statustext_severity_intact``, default 6 = INFO).
    downlink_period_s, statustext_interval_s : float
        Period of the live monitor's DEBUG_VECT ``ISOHLTH`` and shortest time between its STATUSTEXTs
        (``[live] downlink_period_s``, ``statustext_interval_s``; s; :mod:`procedures.flight_downlink`).
    expected_rate_hz : float or None
        The IMU rate the telemetry should carry (``[telemetry] rate_hz``, Hz); None: not stated (the data-quality
        verdict then skips its rate-drift check, :mod:`procedures.flight_quality`).
    onboard : OnboardSelection
        The base and payload IMU streams of PX4 ULogs and ArduPilot DataFlash logs.
    """

    source: str
    spec: IsolatorSpec
    formulation: str
    selection: TelemetrySelection
    geometry: dict[str, ImuGeometry]
    health: HealthConfig
    tracks: TrackSettings
    severity: int = 4
    severity_broken: int = 2
    severity_intact: int = 6
    downlink_period_s: float = 1.0
    statustext_interval_s: float = 2.0
    expected_rate_hz: float | None = None
    onboard: OnboardSelection = field(default_factory=OnboardSelection)

    def describe_stream(self, role: str, log_format: str) -> str:
        """Where the ``role`` IMU is looked for in a log of ``log_format`` (for findings)."""
        if log_format in ("ulog", "dataflash"):
            imu = next(s for s in getattr(self.onboard, log_format) if s.name == role)
            gyro = "" if imu.combined else f" + {imu.gyro.label}"
            return f"{role}: {'PX4 ULog' if log_format == 'ulog' else 'DataFlash'} {imu.accel.label}{gyro}"
        sel = self.selection
        return (f"{role}: {sel.message.message} from {sel.system_id}/{sel.streams[role].component_id}"
                f" id {sel.streams[role].imu_id}")


ONBOARD_DEFAULTS = {"ulog": OnboardImu.px4_sensor_combined, "dataflash": OnboardImu.ardupilot_imu}


def analysis_band(band_hz: tuple[float, float], rate_hz: float) -> tuple[float, float]:
    """The pre-filter band used on a stream of ``rate_hz``: the configured band, its top capped at 0.4 × rate.

    A 50 Hz stream is analysed in 2–20 Hz, 100 Hz and above in the configured 2–40 Hz.
    """
    return band_hz[0], min(band_hz[1], 0.4 * rate_hz)


def _band(f: Fields, key: str, default: tuple[float, float]) -> tuple[float, float]:
    v = f.vector(key, 2, default=list(default))
    if not 0 < v[0] < v[1]:
        raise f.error(key, f"expected [low, high] with 0 < low < high, got {list(v)}")
    return float(v[0]), float(v[1])


def _axes(f: Fields) -> np.ndarray:
    if not f.has("axes"):
        return np.eye(3)
    rows = f.matrix("axes", 3)
    if rows.shape != (3, 3):
        raise f.error("axes", "expected three axes [x, y, z], each 3 numbers")
    r = rows.T  # columns are the sensor axes
    if not np.allclose(r.T @ r, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
        raise f.error("axes", "the three axes must be orthonormal and right-handed")
    return r


def load_flight(path: str | Path | None = None) -> FlightConfig:
    """Read a flight configuration (default ``procedures/flights/default.toml``).

    Raises
    ------
    InputError
        One line naming the file and field.
    """
    p = default_flight_path() if path is None else Path(path)
    root = Fields(load_toml(p), str(p))
    root.reject_unknown(("name", "description", "isolator", "telemetry", "imu", "diagnosis", "tracks", "live",
                         "signing"))
    iso = root.table("isolator", {})
    iso_file = iso.string("file", "")
    spec = load_isolator((p.parent / iso_file) if iso_file else None)
    formulation = iso.string("formulation", "rigid-body", choices=("rigid-body", "paper"))
    tel = root.table("telemetry", {})
    id_field = tel.string("id_field", "id")
    fields3 = {}
    for key, default in (("accel_fields", ["xacc", "yacc", "zacc"]), ("gyro_fields", ["xgyro", "ygyro", "zgyro"])):
        names = tel.strings(key, default)
        if len(names) != 3:
            raise tel.error(key, f"expected three field names, got {len(names)}")
        fields3[key] = (names[0], names[1], names[2])
    message = ImuMessageSpec(
        message=tel.string("message", "HIGHRES_IMU"), time_field=tel.string("time_field", "time_usec"),
        time_scale_s=tel.number("time_scale_s", 1e-6, positive=True),
        accel_fields=fields3["accel_fields"], accel_scale=tel.number("accel_scale", 1.0),
        gyro_fields=fields3["gyro_fields"], gyro_scale=tel.number("gyro_scale", 1.0),
        id_field=id_field or None)
    try:
        message.layout()
    except Exception as exc:  # pymavlink does not know the message / field
        raise tel.error("message", str(exc)) from None
    imu = root.table("imu", {})
    streams: dict[str, StreamSource] = {}
    geometry: dict[str, ImuGeometry] = {}
    imu.reject_unknown(ROLES)
    onboard: dict[str, list[OnboardImu]] = {"ulog": [], "dataflash": []}
    for role, default_id in (("base", 0), ("payload", 1)):
        t = imu.table(role, {})
        t.reject_unknown(("component_id", "imu_id", "position_m", "axes", "ulog", "dataflash"))
        for fmt, preset in ONBOARD_DEFAULTS.items():
            sub = t.table(fmt, {})
            try:
                onboard[fmt].append(onboard_imu_from_table(role, sub.data, t.where(fmt)) if sub.data
                                    else preset(role, default_id))
            except TelemetryConfigError as exc:
                raise InputError(str(exc)) from None
        streams[role] = StreamSource(component_id=t.integer("component_id", 154, minimum=0),
                                     imu_id=t.integer("imu_id", default_id, minimum=0))
        geometry[role] = ImuGeometry(position_m=t.vector("position_m", 3, default=[0.0, 0.0, 0.0]),
                                     orientation=_axes(t))
    if streams["base"] == streams["payload"]:
        raise imu.error("payload", "base and payload IMU name the same component and IMU id")
    try:
        onboard_sel = OnboardSelection(ulog=tuple(onboard["ulog"]), dataflash=tuple(onboard["dataflash"]))
    except TelemetryConfigError as exc:
        raise imu.error("payload", str(exc)) from None
    d = root.table("diagnosis", {})
    frac = d.number("degraded_fraction", 0.5, minimum=0.0, maximum=1.0)
    frac_ing = d.number("degrading_fraction", 0.85, minimum=0.0, maximum=1.0)
    if 0 < frac < 1 and 0 < frac_ing < 1 and not frac < frac_ing:
        raise d.error("degrading_fraction", f"must be above degraded_fraction ({frac:g}), got {frac_ing:g}")
    noise = NoiseModel(input_sigma=d.vector("input_sigma", 6, default=[0.03] * 3 + [0.15] * 3),
                       output_sigma=d.vector("output_sigma", 6, default=[0.03] * 3 + [0.0015] * 3))
    if np.any(noise.input_sigma <= 0) or np.any(noise.output_sigma <= 0):
        raise d.error("input_sigma", "every noise value must be positive")
    try:
        prior = SwitchingPrior(switch_probability=d.number("switch_probability", 1e-6),
                               initial_intact=d.number("initial_intact", 0.999),
                               tempering=d.number("tempering", 0.2),
                               max_block_evidence=d.number("max_block_evidence", 6.0))
    except InputError as exc:
        raise d.error("switch_probability", str(exc)) from None
    health = HealthConfig(formulation=check_formulation(formulation),
                          degraded_fraction=frac if 0 < frac < 1 else None,
                          degrading_fraction=frac_ing if 0 < frac_ing < 1 else None,
                          min_separation=d.number("min_separation", 2.5, minimum=0.0),
                          block_s=d.number("block_s", 0.25, positive=True), band_hz=_band(d, "band_hz", (2.0, 40.0)),
                          noise=noise, prior=prior, settle_s=d.number("settle_s", 1.0, minimum=0.0),
                          gap_settle_s=d.number("gap_settle_s", 0.05, minimum=0.0),
                          robust_dof=d.number("robust_dof", 4.0, minimum=0.0) or None)
    tr = root.table("tracks", {})
    tracks = TrackSettings(window_s=tr.number("window_s", 4.0, positive=True), hop_s=tr.number("hop_s", 2.0,
                                                                                               positive=True),
                           band_hz=_band(tr, "band_hz", (3.0, 35.0)))
    live = root.table("live", {})
    live.reject_unknown(("statustext_severity", "statustext_severity_broken", "statustext_severity_intact",
                         "downlink_period_s", "statustext_interval_s"))
    return FlightConfig(source=str(p), spec=spec, formulation=formulation,
                        selection=TelemetrySelection(system_id=tel.integer("system_id", 1, minimum=0),
                                                     message=message, streams=streams,
                                                     signing=signing_from_flight(root, p.parent)),
                        geometry=geometry, health=health, tracks=tracks,
                        severity=live.integer("statustext_severity", 4, minimum=0, maximum=7),
                        severity_broken=live.integer("statustext_severity_broken", 2, minimum=0, maximum=7),
                        severity_intact=live.integer("statustext_severity_intact", 6, minimum=0, maximum=7),
                        downlink_period_s=live.number("downlink_period_s", 1.0, positive=True),
                        statustext_interval_s=live.number("statustext_interval_s", 2.0, positive=True),
                        expected_rate_hz=tel.number("rate_hz", 0.0, minimum=0.0, maximum=1e6) or None,
                        onboard=onboard_sel)
