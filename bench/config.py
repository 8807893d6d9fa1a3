"""The bench configuration file (TOML): bus, devices, sensors on base and payload, limits, simulation.

Validated with :class:`ident.toml_fields.Fields`: every mistake is one line naming the file and the
field.  See ``procedures/benches/sim.toml`` for a complete example.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drivers.can.bus import BusConfig
from drivers.can.protocol import MAX_SENSOR_NODES
from ident.errors import InputError
from ident.linalg import FloatArray
from ident.toml_fields import Fields, load_toml

PLATFORMS = ("base", "payload")


@dataclass(frozen=True)
class TimingConfig:
    """Protocol timing.

    Attributes
    ----------
    heartbeat_period_s : float
        Nominal heartbeat period of every device (s).
    heartbeat_loss_periods : float
        Heartbeat declared lost after this many periods without one.
    ack_timeout_s : float
        Wait for each command answer (s).
    retries : int
        Further attempts after a timeout (same sequence number).
    status_rate_hz : float
        Shaker / stage status rate (Hz, ≥ 50).
    """

    heartbeat_period_s: float = 0.05
    heartbeat_loss_periods: float = 3.0
    ack_timeout_s: float = 0.1
    retries: int = 2
    status_rate_hz: float = 100.0


@dataclass(frozen=True)
class ShakerLimits:
    """What the bench lets the shaker do (peak values).

    Attributes
    ----------
    frequency_min_hz, frequency_max_hz : float
    acceleration_g : float
        Largest drive acceleration (g peak) of any command, at any frequency of the command.
    displacement_mm : float
        Largest table displacement (mm peak) of any command, at any frequency of the command.
    """

    frequency_min_hz: float = 1.0
    frequency_max_hz: float = 2000.0
    acceleration_g: float = 10.0
    displacement_mm: float = 25.0


@dataclass(frozen=True)
class StageLimits:
    """What the bench lets the rotary stage do (peak values)."""

    frequency_min_hz: float = 0.1
    frequency_max_hz: float = 30.0
    angle_deg: float = 5.0
    rate_deg_s: float = 200.0


@dataclass(frozen=True)
class ShakerConfig:
    """The shaker: its axes, command limits and measured abort limits."""

    axes: tuple[str, ...] = ("Tx", "Ty", "Tz")
    limits: ShakerLimits = field(default_factory=ShakerLimits)
    abort_acceleration_g: float = 12.0
    abort_displacement_mm: float = 27.0


@dataclass(frozen=True)
class StageConfig:
    """The rotary stage: axes, centre (frame B, m), command limits and measured abort limits."""

    axes: tuple[str, ...] = ("Rx", "Ry", "Rz")
    centre_m: FloatArray = field(default_factory=lambda: np.zeros(3))
    limits: StageLimits = field(default_factory=StageLimits)
    abort_angle_deg: float = 6.0
    abort_rate_deg_s: float = 240.0


@dataclass(frozen=True)
class SafetyConfig:
    """Supervisor settings.

    Attributes
    ----------
    ramp_down_s : float
        Ramp-down time the supervisor commands on a trip (s).
    payload_abort_g : float or None
        Trip when any payload accelerometer reads beyond this (g, gravity removed); None: no check.
    """

    ramp_down_s: float = 0.2
    payload_abort_g: float | None = None


@dataclass(frozen=True)
class SensorConfig:
    """One sensor node.

    Attributes
    ----------
    name : str
    node : int
        Node number on the bus (1 … 8).
    platform : str
        ``"base"`` or ``"payload"``.
    position_m : (3,) array
        Position in the platform frame about its centre (m).
    orientation : (3, 3) array
        Columns: the sensor's x, y, z axes in platform axes.
    gyro : bool
        Gyro fitted (IMU node).
    sample_rate_hz : float
        Nominal sample rate.
    accel_range_g, gyro_range_deg_s : float
        Full scale (peak).
    accel_noise_m_s2, gyro_noise_rad_s : float
        White noise (rms per sample).
    accel_bias_m_s2, gyro_bias_rad_s : (3,) arrays
        Constant bias along the sensor axes.
    clock_ppm : float
        The node clock's rate error (ppm; +100 → runs fast by 100 µs per s).
    """

    name: str
    node: int
    platform: str
    position_m: FloatArray
    orientation: FloatArray
    gyro: bool = False
    sample_rate_hz: float = 1000.0
    accel_range_g: float = 16.0
    gyro_range_deg_s: float = 375.0
    accel_noise_m_s2: float = 0.002
    gyro_noise_rad_s: float = 1e-4
    accel_bias_m_s2: FloatArray = field(default_factory=lambda: np.zeros(3))
    gyro_bias_rad_s: FloatArray = field(default_factory=lambda: np.zeros(3))
    clock_ppm: float = 0.0

    def as_json(self) -> dict[str, object]:
        """The entry of the recording's ``sensors`` metadata (docs/contracts.md)."""
        return {"name": self.name, "platform": self.platform, "position_m": self.position_m.tolist(),
                "orientation": self.orientation.tolist(), "accel": True, "gyro": self.gyro,
                "sample_rate_hz": self.sample_rate_hz, "node": self.node}


@dataclass(frozen=True)
class SimConfig:
    """The simulated bench.

    Attributes
    ----------
    isolator : Path or None
        Isolator description simulated (None: the paper's isolator).
    formulation : str
        ``rigid-body`` or ``paper``.
    plant_rate_hz : float
        Plant grid rate (Hz).
    control_loop_hz : float
        Rate of the simulated controllers' amplitude regulation.
    """

    isolator: Path | None = None
    formulation: str = "rigid-body"
    plant_rate_hz: float = 4000.0
    control_loop_hz: float = 100.0


@dataclass(frozen=True)
class SigningConfig:
    """The ``[signing]`` table: who signs this bench's test records, with which Ed25519 private key.

    Attributes
    ----------
    key : Path
        Private key file (PEM; relative paths from the bench file's folder; must be mode 0600).
    signer : str
        Name shown as the signer ("" : the campaign's operator).
    """

    key: Path
    signer: str = ""


@dataclass(frozen=True)
class BenchConfig:
    """A whole bench."""

    name: str
    source: str
    text: str
    bus: BusConfig
    timing: TimingConfig
    shaker: ShakerConfig | None
    stage: StageConfig | None
    safety: SafetyConfig
    sensors: tuple[SensorConfig, ...]
    sim: SimConfig
    signing: SigningConfig | None = None

    def sensor(self, name: str) -> SensorConfig:
        """The sensor called ``name`` (raises :class:`InputError`)."""
        for s in self.sensors:
            if s.name == name:
                return s
        raise InputError(f"{self.source}: no sensor called {name!r}")

    def sensors_on(self, platform: str) -> tuple[SensorConfig, ...]:
        return tuple(s for s in self.sensors if s.platform == platform)


def _orientation(f: Fields) -> FloatArray:
    if not f.has("orientation"):
        return np.eye(3)
    rows = f.matrix("orientation", 3)
    if rows.shape != (3, 3):
        raise f.error("orientation", "expected 3 rows of 3 numbers")
    r = rows
    if not np.allclose(r.T @ r, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
        raise f.error("orientation", "must be a rotation (orthonormal, right-handed)")
    return r


def _vec3_or_scalar(f: Fields, key: str) -> FloatArray:
    if not f.has(key):
        return np.zeros(3)
    v = f.data[key]
    if isinstance(v, int | float) and not isinstance(v, bool):
        return np.full(3, f.number(key))
    return f.vector(key, 3)


def _sensor(f: Fields) -> SensorConfig:
    f.reject_unknown(("name", "node", "platform", "position_m", "orientation", "gyro", "sample_rate_hz",
                      "accel_range_g", "gyro_range_deg_s", "accel_noise_m_s2", "gyro_noise_rad_s",
                      "accel_bias_m_s2", "gyro_bias_rad_s", "clock_ppm"))
    node = f.integer("node", minimum=1)
    if node > MAX_SENSOR_NODES:
        raise f.error("node", f"must be ≤ {MAX_SENSOR_NODES}, got {node}")
    rate = f.number("sample_rate_hz", 1000.0, minimum=100.0, maximum=10000.0)
    return SensorConfig(
        name=f.string("name"), node=node, platform=f.string("platform", choices=PLATFORMS),
        position_m=f.vector("position_m", 3), orientation=_orientation(f), gyro=f.boolean("gyro", False),
        sample_rate_hz=rate, accel_range_g=f.number("accel_range_g", 16.0, positive=True),
        gyro_range_deg_s=f.number("gyro_range_deg_s", 375.0, positive=True),
        accel_noise_m_s2=f.number("accel_noise_m_s2", 0.002, minimum=0.0),
        gyro_noise_rad_s=f.number("gyro_noise_rad_s", 1e-4, minimum=0.0),
        accel_bias_m_s2=_vec3_or_scalar(f, "accel_bias_m_s2"), gyro_bias_rad_s=_vec3_or_scalar(f, "gyro_bias_rad_s"),
        clock_ppm=f.number("clock_ppm", 0.0, minimum=-1000.0, maximum=1000.0))


def _axes(f: Fields, allowed: tuple[str, ...]) -> tuple[str, ...]:
    axes = f.strings("axes", list(allowed))
    for a in axes:
        if a not in allowed:
            raise f.error("axes", f"expected some of {', '.join(allowed)}, got {a!r}")
    if not axes:
        raise f.error("axes", "must name at least one axis")
    return tuple(axes)


def _band(f: Fields, lo_default: float, hi_default: float) -> tuple[float, float]:
    lo = f.number("frequency_min_hz", lo_default, positive=True)
    hi = f.number("frequency_max_hz", hi_default, positive=True)
    if hi <= lo:
        raise f.error("frequency_max_hz", f"must exceed frequency_min_hz ({lo:g})")
    return lo, hi


def _shaker(f: Fields) -> ShakerConfig:
    f.reject_unknown(("axes", "limits", "abort"))
    lim = f.table("limits", {})
    lim.reject_unknown(("frequency_min_hz", "frequency_max_hz", "acceleration_g", "displacement_mm"))
    lo, hi = _band(lim, 1.0, 2000.0)
    limits = ShakerLimits(lo, hi, lim.number("acceleration_g", 10.0, positive=True),
                          lim.number("displacement_mm", 25.0, positive=True))
    ab = f.table("abort", {})
    ab.reject_unknown(("acceleration_g", "displacement_mm"))
    acc = ab.number("acceleration_g", 1.2 * limits.acceleration_g, positive=True)
    disp = ab.number("displacement_mm", 1.1 * limits.displacement_mm, positive=True)
    if acc < limits.acceleration_g:
        raise ab.error("acceleration_g", f"must be ≥ limits.acceleration_g ({limits.acceleration_g:g})")
    if disp < limits.displacement_mm:
        raise ab.error("displacement_mm", f"must be ≥ limits.displacement_mm ({limits.displacement_mm:g})")
    return ShakerConfig(_axes(f, ("Tx", "Ty", "Tz")), limits, acc, disp)


def _stage(f: Fields) -> StageConfig:
    f.reject_unknown(("axes", "centre_m", "limits", "abort"))
    lim = f.table("limits", {})
    lim.reject_unknown(("frequency_min_hz", "frequency_max_hz", "angle_deg", "rate_deg_s"))
    lo, hi = _band(lim, 0.1, 30.0)
    limits = StageLimits(lo, hi, lim.number("angle_deg", 5.0, positive=True),
                         lim.number("rate_deg_s", 200.0, positive=True))
    ab = f.table("abort", {})
    ab.reject_unknown(("angle_deg", "rate_deg_s"))
    ang = ab.number("angle_deg", 1.2 * limits.angle_deg, positive=True)
    rate = ab.number("rate_deg_s", 1.2 * limits.rate_deg_s, positive=True)
    if ang < limits.angle_deg:
        raise ab.error("angle_deg", f"must be ≥ limits.angle_deg ({limits.angle_deg:g})")
    if rate < limits.rate_deg_s:
        raise ab.error("rate_deg_s", f"must be ≥ limits.rate_deg_s ({limits.rate_deg_s:g})")
    centre = f.vector("centre_m", 3) if f.has("centre_m") else np.zeros(3)
    return StageConfig(_axes(f, ("Rx", "Ry", "Rz")), centre, limits, ang, rate)


def _signing(root: Fields, base_dir: Path | None) -> SigningConfig | None:
    if not root.has("signing"):
        return None
    f = root.table("signing")
    f.reject_unknown(("key", "signer"))
    key = Path(f.string("key"))
    if not key.is_absolute() and base_dir is not None:
        key = base_dir / key
    return SigningConfig(key=key, signer=f.string("signer", ""))


def parse_bench_config(data: dict[str, object], source: str, text: str = "",
                       base_dir: Path | None = None) -> BenchConfig:
    """Validate a parsed bench TOML (see :func:`load_bench_config`)."""
    root = Fields(data, source)
    root.reject_unknown(("name", "description", "bus", "timing", "shaker", "stage", "safety", "sensors", "sim",
                         "signing"))
    bus_f = root.table("bus", {})
    bus_f.reject_unknown(("interface", "channel", "bitrate", "data_bitrate", "fd", "options"))
    opts = bus_f.table("options", {})
    for key, value in opts.data.items():   # interface-specific keyword arguments of can.Bus (PCAN FD timing …)
        if not isinstance(value, (str, int, float, bool)):
            raise opts.error(key, "expected a string, number or boolean")
    bus = BusConfig(interface=bus_f.string("interface", "virtual"), channel=bus_f.string("channel", "isobench"),
                    bitrate=bus_f.integer("bitrate", 1_000_000, minimum=10_000),
                    data_bitrate=bus_f.integer("data_bitrate", 5_000_000, minimum=10_000),
                    fd=bus_f.boolean("fd", True), options=dict(opts.data))
    if not bus.fd:
        raise bus_f.error("fd", "the bench protocol is CAN FD (64-byte frames): set fd = true")
    t = root.table("timing", {})
    t.reject_unknown(("heartbeat_period_s", "heartbeat_loss_periods", "ack_timeout_s", "retries", "status_rate_hz"))
    timing = TimingConfig(heartbeat_period_s=t.number("heartbeat_period_s", 0.05, minimum=0.005, maximum=1.0),
                          heartbeat_loss_periods=t.number("heartbeat_loss_periods", 3.0, minimum=1.0),
                          ack_timeout_s=t.number("ack_timeout_s", 0.1, minimum=0.001, maximum=10.0),
                          retries=t.integer("retries", 2, minimum=0),
                          status_rate_hz=t.number("status_rate_hz", 100.0, minimum=50.0, maximum=1000.0))
    shaker = _shaker(root.table("shaker")) if root.has("shaker") else None
    stage = _stage(root.table("stage")) if root.has("stage") else None
    s = root.table("safety", {})
    s.reject_unknown(("ramp_down_s", "payload_abort_g"))
    safety = SafetyConfig(ramp_down_s=s.number("ramp_down_s", 0.2, minimum=0.0, maximum=10.0),
                          payload_abort_g=s.number("payload_abort_g", positive=True) if s.has("payload_abort_g")
                          else None)
    sensors = tuple(_sensor(f) for f in root.tables("sensors"))
    if not sensors:
        raise root.error("sensors", "at least one [[sensors]] entry is needed")
    for key, values in (("name", [x.name for x in sensors]), ("node", [str(x.node) for x in sensors])):
        dup = sorted({v for v in values if values.count(v) > 1})
        if dup:
            raise root.error("sensors", f"{key} {dup[0]} used twice")
    sim_f = root.table("sim", {})
    sim_f.reject_unknown(("isolator", "formulation", "plant_rate_hz", "control_loop_hz"))
    iso: Path | None = None
    if sim_f.has("isolator"):
        iso = Path(sim_f.string("isolator"))
        if not iso.is_absolute() and base_dir is not None:
            iso = base_dir / iso
    sim = SimConfig(isolator=iso, formulation=sim_f.string("formulation", "rigid-body",
                                                          choices=("rigid-body", "paper")),
                    plant_rate_hz=sim_f.number("plant_rate_hz", 4000.0, minimum=200.0, maximum=100_000.0),
                    control_loop_hz=sim_f.number("control_loop_hz", 100.0, minimum=1.0, maximum=10_000.0))
    for sc in sensors:
        if sim.plant_rate_hz < sc.sample_rate_hz:
            raise sim_f.error("plant_rate_hz", f"must be ≥ the sample rate of sensor {sc.name} ({sc.sample_rate_hz:g})")
    return BenchConfig(name=root.string("name", Path(source).stem), source=source, text=text, bus=bus,
                       timing=timing, shaker=shaker, stage=stage, safety=safety, sensors=sensors, sim=sim,
                       signing=_signing(root, base_dir))


def load_bench_config(path: str | Path) -> BenchConfig:
    """Read and validate a bench configuration file (raises ``InputError`` with one line)."""
    p = Path(path)
    data = load_toml(p)
    return parse_bench_config(data, str(p), p.read_text(encoding="utf-8"), p.parent)
