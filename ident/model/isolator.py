"""The isolator: a leg layout, each leg's spring and damper and its condition, and the carried body."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from ident.errors import InputError
from ident.linalg import FloatArray
from ident.model.geometry import LegLayout
from ident.model.mass import MassProperties

LegState = Literal["intact", "degraded", "broken"]


@dataclass(frozen=True)
class Isolator:
    """Passive n-leg isolator.

    Attributes
    ----------
    layout : LegLayout
        Attachment points.
    stiffness : (n,) array
        Nominal axial stiffness k_i of each leg (N/m).
    damping : (n,) array
        Nominal axial damping c_i of each leg (N·s/m).
    mass : MassProperties
        The isolated body.
    stiffness_fraction : (n,) array
        Fraction of k_i each leg keeps: 1 intact, (0, 1) degraded, 0 broken (a broken leg also
        loses its damping).
    name : str
        Label used in reports.
    """

    layout: LegLayout
    stiffness: FloatArray
    damping: FloatArray
    mass: MassProperties
    stiffness_fraction: FloatArray | None = None
    name: str = "isolator"

    def __post_init__(self) -> None:
        n = self.layout.n_legs
        k = np.broadcast_to(np.asarray(self.stiffness, dtype=float), (n,)).copy()
        c = np.broadcast_to(np.asarray(self.damping, dtype=float), (n,)).copy()
        if np.any(k <= 0):
            raise InputError(f"legs.stiffness_n_per_m: leg {int(np.argmin(k)) + 1} is not positive")
        if np.any(c < 0):
            raise InputError(f"legs.damping_n_s_per_m: leg {int(np.argmin(c)) + 1} is negative")
        frac = np.ones(n) if self.stiffness_fraction is None else np.asarray(self.stiffness_fraction, float)
        if frac.shape != (n,) or np.any(frac < 0) or np.any(frac > 1):
            raise InputError("stiffness fraction: each leg's fraction must lie in [0, 1]")
        object.__setattr__(self, "stiffness", k)
        object.__setattr__(self, "damping", c)
        object.__setattr__(self, "stiffness_fraction", frac.copy())

    @property
    def n_legs(self) -> int:
        """Number of legs."""
        return self.layout.n_legs

    @property
    def fractions(self) -> FloatArray:
        """Stiffness fraction of each leg, shape (n,)."""
        assert self.stiffness_fraction is not None
        return self.stiffness_fraction

    def effective_stiffness(self) -> FloatArray:
        """Axial stiffness of each leg in its present condition, shape (n,) (N/m)."""
        return self.stiffness * self.fractions

    def effective_damping(self) -> FloatArray:
        """Axial damping of each leg in its present condition, shape (n,) (N·s/m); 0 when broken."""
        return np.where(self.fractions > 0, self.damping, 0.0)

    def leg_state(self, leg: int) -> LegState:
        """Condition of leg ``leg`` (numbered from 1)."""
        f = self.fractions[self.layout._check_leg(leg)]
        return "broken" if f == 0 else "degraded" if f < 1 else "intact"

    def with_broken_leg(self, leg: int) -> Isolator:
        """Copy with leg ``leg`` broken: no stiffness and no damping."""
        return self.with_degraded_leg(leg, 0.0)

    def with_degraded_leg(self, leg: int, fraction: float) -> Isolator:
        """Copy with leg ``leg`` keeping ``fraction`` (0 … 1) of its stiffness."""
        i = self.layout._check_leg(leg)
        if not 0.0 <= fraction <= 1.0:
            raise InputError(f"leg {leg}: stiffness fraction must lie in [0, 1], got {fraction}")
        frac = self.fractions.copy()
        frac[i] = fraction
        return replace(self, stiffness_fraction=frac)

    def with_base_misalignment(self, leg: int, angle_rad: float) -> Isolator:
        """Copy with leg ``leg``'s base mounting point shifted by ``angle_rad`` along the base circle."""
        return replace(self, layout=self.layout.with_base_point_rotated(leg, angle_rad))

    def with_payload_misalignment(self, leg: int, angle_rad: float) -> Isolator:
        """Copy with leg ``leg``'s payload mounting point shifted by ``angle_rad`` along its circle."""
        return replace(self, layout=self.layout.with_payload_point_rotated(leg, angle_rad))

    def with_leg_properties(self, stiffness: FloatArray, damping: FloatArray) -> Isolator:
        """Copy with new nominal per-leg stiffness (N/m) and damping (N·s/m), shape (n,) each."""
        return replace(self, stiffness=np.asarray(stiffness, float), damping=np.asarray(damping, float))
