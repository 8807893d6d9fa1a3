"""Isolator description files (TOML): geometry, legs, mass properties, optics, environments.

The paper's isolator ships as ``procedures/isolators/paper.toml``; see that file for every field.

Every table rejects unknown keys (with the nearest valid key suggested), and every number is checked
for finiteness and for a physically plausible range before it reaches linear algebra:

==========================  =====================================
groups (grouped layout)     3 … 64 (so at most 128 legs)
explicit leg points         at most 128 legs
radii, height, positions    |x| ≤ 100 m (radii and height > 0)
angles                      |θ| ≤ 360°
leg stiffness               1e-3 … 1e12 N/m
leg damping                 0 … 1e9 N·s/m
mass                        1e-3 … 1e6 kg
inertia components          |I| ≤ 1e9 kg·m²
==========================  =====================================
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np

from ident.dof import DOF_NAMES
from ident.errors import InputError
from ident.model.geometry import LegLayout, grouped_layout
from ident.model.isolator import Isolator
from ident.model.mass import MassProperties
from ident.model.optics import OpticalBand, TrackingWindow
from ident.model.psd import AccelerationPSD, Interpolation
from ident.model.wind import WindCase
from ident.toml_fields import REQUIRED, Fields, load_toml

#: Bounds on the isolator file's numbers (see the module docstring).
MAX_GROUPS = 64
MAX_LEGS = 2 * MAX_GROUPS
MAX_LENGTH_M = 100.0
MAX_ANGLE_DEG = 360.0
STIFFNESS_RANGE_N_PER_M = (1e-3, 1e12)
MAX_DAMPING_N_S_PER_M = 1e9
MASS_RANGE_KG = (1e-3, 1e6)
MAX_INERTIA_KG_M2 = 1e9

ROOT_KEYS = ("name", "description", "geometry", "legs", "mass", "optics", "random_vibration", "wind")
GEOMETRY_KEYS = ("layout", "height_m", "groups", "base_radius_m", "payload_radius_m", "payload_angle_deg",
                 "base_angle_deg", "base_points_m", "payload_points_m")
LEG_KEYS = ("stiffness_n_per_m", "damping_n_s_per_m")
MASS_KEYS = ("mass_kg", "com_m", "inertia_kg_m2")
INERTIA_KEYS = ("xx", "yy", "zz", "xy", "xz", "yz")
OPTICS_KEYS = ("bands", "tracking")
BAND_KEYS = ("name", "pixels", "pixel_pitch_m", "focal_length_m", "aperture_m", "wavelength_min_m",
             "wavelength_max_m")
TRACKING_KEYS = ("template_px", "tolerance_px")
RANDOM_KEYS = ("frequencies_hz", "psd_g2_per_hz", "axes", "interpolation", "peak_factor")
WIND_KEYS = ("altitude_m", "air_density_kg_m3", "airspeed_m_s", "gust_amplitude_m_s", "gust_frequency_hz",
             "drag_coefficient", "frontal_area_m2", "application_point_m", "duration_s", "time_step_s")


@dataclass(frozen=True)
class IsolatorSpec:
    """Everything an isolator description file says.

    Attributes
    ----------
    isolator : Isolator
        The nominal (intact) isolator.
    optics : tuple of OpticalBand
    tracking : TrackingWindow
    random_vibration : AccelerationPSD or None
    peak_factor : float
        Peak / RMS statistic used for random-vibration peaks (3 for 3σ).
    wind : WindCase or None
    source : str
        File it came from.
    raw : dict
        The parsed TOML, kept so that recordings can embed the description verbatim.
    """

    isolator: Isolator
    optics: tuple[OpticalBand, ...]
    tracking: TrackingWindow
    random_vibration: AccelerationPSD | None
    peak_factor: float
    wind: WindCase | None
    source: str
    raw: dict[str, Any]


def default_isolator_path() -> Path:
    """Path of the shipped paper isolator, ``procedures/isolators/paper.toml``."""
    return Path(__file__).resolve().parents[2] / "procedures" / "isolators" / "paper.toml"


def _points(geo: Fields, key: str) -> np.ndarray:
    points = geo.matrix(key, 3)
    if len(points) > MAX_LEGS:
        raise geo.error(key, f"at most {MAX_LEGS} legs, got {len(points)}")
    if not np.all(np.isfinite(points)) or np.any(np.abs(points) > MAX_LENGTH_M):
        raise geo.error(key, f"every coordinate must be finite and within ±{MAX_LENGTH_M:g} m")
    return points


def _layout(geo: Fields) -> LegLayout:
    geo.reject_unknown(GEOMETRY_KEYS)
    kind = geo.string("layout", choices=("grouped", "points"))
    height = geo.number("height_m", positive=True, maximum=MAX_LENGTH_M)
    if kind == "grouped":
        return grouped_layout(
            n_groups=geo.integer("groups", minimum=3, maximum=MAX_GROUPS),
            base_radius=geo.number("base_radius_m", positive=True, maximum=MAX_LENGTH_M),
            payload_radius=geo.number("payload_radius_m", positive=True, maximum=MAX_LENGTH_M),
            height=height,
            payload_angle_rad=np.radians(geo.number("payload_angle_deg", minimum=-MAX_ANGLE_DEG,
                                                    maximum=MAX_ANGLE_DEG)),
            base_angle_rad=np.radians(geo.number("base_angle_deg", minimum=-MAX_ANGLE_DEG,
                                                 maximum=MAX_ANGLE_DEG)),
        )
    base = _points(geo, "base_points_m")
    payload = _points(geo, "payload_points_m")
    if payload.shape != base.shape:
        raise geo.error("payload_points_m", f"expected {base.shape[0]} points to match base_points_m")
    try:
        return LegLayout(base_points=base, payload_points=payload, height=height)
    except InputError as exc:
        raise geo.error("base_points_m", str(exc)) from None


def _per_leg(legs: Fields, key: str, n: int) -> np.ndarray:
    value = legs.data.get(key)
    if isinstance(value, list):
        arr = legs.vector(key, n)
    else:
        arr = np.full(n, legs.number(key))
    return arr


def parse_isolator(data: dict[str, Any], source: str = "<isolator>") -> IsolatorSpec:
    """Build an :class:`IsolatorSpec` from a parsed TOML mapping (see :func:`load_isolator`)."""
    root = Fields(data, source)
    root.reject_unknown(ROOT_KEYS)
    layout = _layout(root.table("geometry"))
    legs = root.table("legs")
    legs.reject_unknown(LEG_KEYS)
    stiffness = _per_leg(legs, "stiffness_n_per_m", layout.n_legs)
    damping = _per_leg(legs, "damping_n_s_per_m", layout.n_legs)
    k_lo, k_hi = STIFFNESS_RANGE_N_PER_M
    if np.any(stiffness < k_lo) or np.any(stiffness > k_hi):
        raise legs.error("stiffness_n_per_m", f"every leg's stiffness must be within {k_lo:g} … {k_hi:g} N/m")
    if np.any(damping < 0) or np.any(damping > MAX_DAMPING_N_S_PER_M):
        raise legs.error("damping_n_s_per_m", f"every leg's damping must be within 0 … {MAX_DAMPING_N_S_PER_M:g} N·s/m")
    mass_t = root.table("mass")
    mass_t.reject_unknown(MASS_KEYS)
    inertia_t = mass_t.table("inertia_kg_m2")
    inertia_t.reject_unknown(INERTIA_KEYS)
    comps = {k: inertia_t.number(k, 0.0 if k[0] != k[1] else REQUIRED, minimum=-MAX_INERTIA_KG_M2,
                                 maximum=MAX_INERTIA_KG_M2)
             for k in INERTIA_KEYS}
    inertia = np.array([[comps["xx"], comps["xy"], comps["xz"]],
                        [comps["xy"], comps["yy"], comps["yz"]],
                        [comps["xz"], comps["yz"], comps["zz"]]])
    try:
        com = mass_t.vector("com_m", 3)
        if np.any(np.abs(com) > MAX_LENGTH_M):
            raise mass_t.error("com_m", f"every coordinate must be within ±{MAX_LENGTH_M:g} m")
        mass = MassProperties(mass=mass_t.number("mass_kg", minimum=MASS_RANGE_KG[0], maximum=MASS_RANGE_KG[1]),
                              com=com, inertia_com=inertia)
    except InputError as exc:
        raise InputError(f"{source}: {exc}") from None
    isolator = Isolator(layout=layout, stiffness=stiffness, damping=damping, mass=mass,
                        name=root.string("name", Path(source).stem))

    optics_t = root.table("optics", {})
    optics_t.reject_unknown(OPTICS_KEYS)
    bands = []
    for bt in optics_t.tables("bands"):
        bt.reject_unknown(BAND_KEYS)
        px = bt.vector("pixels", 2)
        try:
            bands.append(OpticalBand(
                name=bt.string("name"), pixels=(int(px[0]), int(px[1])),
                pixel_pitch_m=bt.number("pixel_pitch_m", positive=True),
                focal_length_m=bt.number("focal_length_m", positive=True),
                aperture_m=bt.number("aperture_m", positive=True),
                wavelength_min_m=bt.number("wavelength_min_m", positive=True),
                wavelength_max_m=bt.number("wavelength_max_m", positive=True)))
        except InputError as exc:
            raise InputError(f"{source}: {exc}") from None
    tr = optics_t.table("tracking", {})
    tr.reject_unknown(TRACKING_KEYS)
    try:
        tracking = TrackingWindow(template_px=tr.integer("template_px", 64, minimum=1),
                                  tolerance_px=tr.integer("tolerance_px", 192, minimum=2))
    except InputError as exc:
        raise InputError(f"{source}: {exc}") from None

    psd = None
    peak_factor = 3.0
    if root.has("random_vibration"):
        rv = root.table("random_vibration")
        rv.reject_unknown(RANDOM_KEYS)
        axes = tuple(rv.strings("axes", ["Tx", "Ty", "Tz"]))
        for a in axes:
            if a not in DOF_NAMES:
                raise rv.error("axes", f"unknown DOF {a!r}")
        interp = cast(Interpolation, rv.string("interpolation", "log-log", choices=("log-log", "linear")))
        peak_factor = rv.number("peak_factor", 3.0, positive=True)
        try:
            psd = AccelerationPSD(frequencies_hz=rv.vector("frequencies_hz"),
                                  psd_g2_per_hz=rv.vector("psd_g2_per_hz"), interpolation=interp, axes=axes)
        except InputError as exc:
            raise InputError(f"{source}: {exc}") from None

    wind = None
    if root.has("wind"):
        w = root.table("wind")
        w.reject_unknown(WIND_KEYS)
        try:
            wind = WindCase(
                air_density_kg_m3=w.number("air_density_kg_m3", positive=True),
                airspeed_m_s=w.number("airspeed_m_s", minimum=0.0),
                gust_amplitude_m_s=w.number("gust_amplitude_m_s", 0.0, minimum=0.0),
                gust_frequency_hz=w.number("gust_frequency_hz", 0.0, minimum=0.0),
                drag_coefficient=w.number("drag_coefficient", positive=True),
                frontal_area_m2=w.number("frontal_area_m2", positive=True),
                application_point_m=w.vector("application_point_m", 3, list(mass.com)),
                duration_s=w.number("duration_s", 10.0, positive=True),
                time_step_s=w.number("time_step_s", 0.001, positive=True))
        except InputError as exc:
            raise InputError(f"{source}: {exc}") from None
    return IsolatorSpec(isolator=isolator, optics=tuple(bands), tracking=tracking, random_vibration=psd,
                        peak_factor=peak_factor, wind=wind, source=source, raw=data)


def load_isolator(path: str | Path | None = None) -> IsolatorSpec:
    """Read and validate an isolator description file (default: the paper's isolator).

    Raises
    ------
    InputError
        One line naming the file and the field at fault.
    """
    p = default_isolator_path() if path is None else Path(path)
    return parse_isolator(load_toml(p), str(p))
