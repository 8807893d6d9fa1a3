"""Line-of-sight jitter margins: peak payload rotation against each band's tracking tolerance."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ident.dof import ROTATIONS
from ident.errors import GeometricallyUnstable
from ident.linalg import FloatArray
from ident.model.formulation import DEFAULT_FORMULATION, system_matrices
from ident.model.isolator import Isolator
from ident.model.optics import OpticalBand, TrackingWindow
from ident.model.psd import AccelerationPSD
from ident.model.random_vibration import random_response


@dataclass(frozen=True)
class BandLimits:
    """Angular figures of one optical band.

    Attributes
    ----------
    name : str
    pixel_ifov_rad, diffraction_limit_rad, resolution_rad, tolerance_rad : float
        Pixel IFOV p/f, Rayleigh limit 1.22 λmax/D, the coarser of the two, and the tracker's
        tolerance (max image motion × IFOV) (rad).
    limited_by : {"pixel", "diffraction"}
    """

    name: str
    pixel_ifov_rad: float
    diffraction_limit_rad: float
    resolution_rad: float
    tolerance_rad: float
    limited_by: str


@dataclass(frozen=True)
class JitterCase:
    """Peak rotations of one leg condition and the margins they leave.

    Attributes
    ----------
    label : str
        ``"intact"`` or ``"leg N broken"``.
    broken_leg : int or None
    unstable : tuple of str
        Unconstrained DOFs when the case is geometrically unstable (then no numbers).
    peak_rotation_rad : (3,) array or None
        Peak (peak factor × RMS) rotation about Rx, Ry, Rz (rad).
    margin_rad : (n_bands, 3) array or None
        Tolerance minus peak rotation for each band and rotation (rad); negative means loss of lock.
    """

    label: str
    broken_leg: int | None
    unstable: tuple[str, ...]
    peak_rotation_rad: FloatArray | None
    margin_rad: FloatArray | None


@dataclass(frozen=True)
class LineOfSightReport:
    """Margins of every band under random vibration, intact and with each leg broken."""

    formulation: str
    peak_factor: float
    bands: tuple[BandLimits, ...]
    cases: tuple[JitterCase, ...]


def band_limits(band: OpticalBand, tracking: TrackingWindow) -> BandLimits:
    """Angular resolution and tracking tolerance of ``band``."""
    return BandLimits(name=band.name, pixel_ifov_rad=band.pixel_ifov_rad,
                      diffraction_limit_rad=band.diffraction_limit_rad, resolution_rad=band.resolution_rad,
                      tolerance_rad=tracking.tolerance_rad(band), limited_by=band.limited_by)


def line_of_sight_report(
    isolator: Isolator,
    bands: tuple[OpticalBand, ...],
    tracking: TrackingWindow,
    psd: AccelerationPSD,
    formulation: str = DEFAULT_FORMULATION,
    peak_factor: float = 3.0,
    with_broken_legs: bool = True,
) -> LineOfSightReport:
    """Margins of each band for the intact isolator and, optionally, with each leg broken in turn."""
    limits = tuple(band_limits(b, tracking) for b in bands)
    tolerances = np.array([b.tolerance_rad for b in limits])
    cases = []
    variants: list[tuple[str, int | None, Isolator]] = [("intact", None, isolator)]
    if with_broken_legs:
        variants += [(f"leg {n} broken", n, isolator.with_broken_leg(n)) for n in range(1, isolator.n_legs + 1)]
    rot = [3 + ROTATIONS.index(r) for r in ROTATIONS]
    for label, leg, iso in variants:
        try:
            resp = random_response(system_matrices(iso, formulation), psd, peak_factor=peak_factor)
        except GeometricallyUnstable as exc:
            cases.append(JitterCase(label, leg, exc.unconstrained, None, None))
            continue
        peak = resp.displacement_peak[rot]
        cases.append(JitterCase(label, leg, (), peak, tolerances[:, None] - peak[None, :]))
    return LineOfSightReport(formulation=formulation, peak_factor=peak_factor, bands=limits, cases=tuple(cases))
