"""Leg layouts: where each leg attaches to the base and to the payload platform.

Frames (DESIGN.md §2): base frame B at the base platform centre, payload frame P at the payload
platform centre, P = B + [0, 0, h] at rest with parallel axes.  Legs are numbered from 1.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ident.errors import InputError
from ident.linalg import FloatArray, rotation_z


@dataclass(frozen=True)
class LegLayout:
    """Attachment points of n legs.

    Attributes
    ----------
    base_points : (n, 3) array
        Base attachment points b_i in frame B (m).
    payload_points : (n, 3) array
        Payload attachment points p_i in frame P (m).
    height : float
        Height h of P above B at rest (m).
    """

    base_points: FloatArray
    payload_points: FloatArray
    height: float

    def __post_init__(self) -> None:
        b = np.asarray(self.base_points, dtype=float)
        p = np.asarray(self.payload_points, dtype=float)
        if b.ndim != 2 or b.shape[1] != 3:
            raise InputError(f"base points: expected an (n, 3) array, got shape {b.shape}")
        if p.shape != b.shape:
            raise InputError(f"payload points: expected shape {b.shape} to match the base points, got {p.shape}")
        if b.shape[0] < 6:
            raise InputError(f"legs: a 6-DOF isolator needs at least 6 legs, got {b.shape[0]}")
        object.__setattr__(self, "base_points", b)
        object.__setattr__(self, "payload_points", p)
        lengths = np.linalg.norm(self.leg_vectors(), axis=1)
        if np.any(lengths < 1e-9):
            bad = int(np.argmin(lengths)) + 1
            raise InputError(f"leg {bad}: zero length (payload point coincides with base point)")

    @property
    def n_legs(self) -> int:
        """Number of legs."""
        return int(self.base_points.shape[0])

    def leg_vectors(self) -> FloatArray:
        """Leg vectors l_i = p_i + [0, 0, h] − b_i, shape (n, 3), in B axes (m)."""
        return self.payload_points + np.array([0.0, 0.0, self.height]) - self.base_points

    def unit_vectors(self) -> FloatArray:
        """Unit leg vectors s_i, shape (n, 3)."""
        lv = self.leg_vectors()
        return lv / np.linalg.norm(lv, axis=1, keepdims=True)

    def leg_lengths(self) -> FloatArray:
        """Leg lengths |l_i|, shape (n,) (m)."""
        return np.linalg.norm(self.leg_vectors(), axis=1)

    def _check_leg(self, leg: int) -> int:
        if not 1 <= leg <= self.n_legs:
            raise InputError(f"leg {leg}: no such leg (legs are numbered 1 to {self.n_legs})")
        return leg - 1

    def with_base_point_rotated(self, leg: int, angle_rad: float) -> LegLayout:
        """Layout with leg ``leg``'s base point shifted by ``angle_rad`` along its circle (about +Z)."""
        i = self._check_leg(leg)
        b = self.base_points.copy()
        b[i] = rotation_z(angle_rad) @ b[i]
        return replace(self, base_points=b)

    def with_payload_point_rotated(self, leg: int, angle_rad: float) -> LegLayout:
        """Layout with leg ``leg``'s payload point shifted by ``angle_rad`` along its circle (about +Z)."""
        i = self._check_leg(leg)
        p = self.payload_points.copy()
        p[i] = rotation_z(angle_rad) @ p[i]
        return replace(self, payload_points=p)


def grouped_layout(
    n_groups: int,
    base_radius: float,
    payload_radius: float,
    height: float,
    payload_angle_rad: float,
    base_angle_rad: float,
) -> LegLayout:
    """Layout of n groups of two legs, as in DESIGN.md §2.

    Group g (g = 0 … n_groups−1) has its centre line at φg = 2π g / n_groups and holds leg 2g+1
    (payload angle φg + ωP, base angle φg + ωB) and leg 2g+2 (φg − ωP, φg − ωB).  Four groups give
    the paper's eight-leg isolator; three give the classic six-leg Stewart layout.

    Parameters
    ----------
    n_groups
        Number of leg pairs (≥ 3).
    base_radius, payload_radius
        Radii r_B and r_P of the attachment circles (m).
    height
        Platform separation h at rest (m).
    payload_angle_rad, base_angle_rad
        ωP1 and ωB1 (rad).
    """
    if n_groups < 3:
        raise InputError(f"geometry.groups: need at least 3 groups of two legs, got {n_groups}")
    for name, value in (("base_radius_m", base_radius), ("payload_radius_m", payload_radius),
                        ("height_m", height)):
        if not value > 0:
            raise InputError(f"geometry.{name}: must be positive, got {value}")
    wp, wb = [], []
    for g in range(n_groups):
        phi = 2.0 * np.pi * g / n_groups
        wp += [phi + payload_angle_rad, phi - payload_angle_rad]
        wb += [phi + base_angle_rad, phi - base_angle_rad]
    wp_a, wb_a = np.array(wp), np.array(wb)
    base = base_radius * np.column_stack([np.cos(wb_a), np.sin(wb_a), np.zeros_like(wb_a)])
    payload = payload_radius * np.column_stack([np.cos(wp_a), np.sin(wp_a), np.zeros_like(wp_a)])
    return LegLayout(base_points=base, payload_points=payload, height=height)


def layout_condition_radii(
    base_radius: float, height: float, com_height: float, angle_difference_rad: float
) -> tuple[float, float]:
    """Payload radii r_P that make A = JᵀJ (about the CoM) diagonal.

    Solves r_P²(h+e) + r_B² e − r_P r_B (h+2e) cos Δ = 0 (DESIGN.md §2):
    r_P = r_B [(h+2e) cos Δ ± √((h+2e)² cos² Δ − 4e(h+e))] / (2(h+e)).

    Parameters
    ----------
    base_radius
        r_B (m).
    height
        h (m).
    com_height
        e, height of the centre of mass above the payload platform (m).
    angle_difference_rad
        Δ = ωP − ωB (rad).

    Returns
    -------
    (larger, smaller) : tuple of float
        Both roots (m), larger first.

    Raises
    ------
    InputError
        When the square root's argument is negative: no real payload radius satisfies the condition.
    """
    h, e, rb = height, com_height, base_radius
    cos_d = np.cos(angle_difference_rad)
    disc = (h + 2 * e) ** 2 * cos_d**2 - 4 * e * (h + e)
    if disc < 0 or h + e <= 0:
        raise InputError(
            f"layout condition: no real payload radius for h={h} m, e={e} m, Δ={np.degrees(angle_difference_rad):g}°"
            f" ((h+2e)²cos²Δ − 4e(h+e) = {disc:.4g} < 0)"
        )
    root = np.sqrt(disc)
    return (float(rb * ((h + 2 * e) * cos_d + root) / (2 * (h + e))),
            float(rb * ((h + 2 * e) * cos_d - root) / (2 * (h + e))))
