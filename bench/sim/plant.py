"""The simulated isolator: the base-excited model M, C, K in absolute coordinates, stepped exactly.

The model (DESIGN.md §2) is M q̈ + C (q̇ − ṗ) + K (q − p) = 0 with q the payload twist and p the base
twist, both about the model's reference point.  In state form, x = [q, q̇] (12,), u = [p, ṗ] (12,):

    ẋ = A x + B u,   A = [[0, I], [−M⁻¹K, −M⁻¹C]],   B = [[0, 0], [M⁻¹K, M⁻¹C]].

This is built here from M, K, C directly, independently of the estimators' models (the health bank's
relative-coordinate model, the transmissibility); the bench and the simulated flights both drive it.
Between grid instants the base motion is interpolated, and for that interpolated input the
discretisation is exact (:mod:`ident.dynamics.discretise`): x[k+1] = Φ x[k] + Γ0 u[k] + Γ1 u[k+1].

``hold="hermite"`` (default)
    p is the cubic Hermite interpolant of the samples of p and ṗ, and the rate input is its exact
    derivative; the response to a sampled sine then equals H(ω) to O((ω dt)⁴) (3.5·10⁻⁷ relative at
    80 Hz with dt = 0.25 ms).
``hold="foh"``
    p and ṗ each piecewise linear (first-order hold); a sampled sine is then seen through
    sinc²(ω dt / 2) (0.13 % low at 80 Hz with dt = 0.25 ms).

The recursion is :class:`ident.dynamics.stepping.LtiStepper` (modal, Toeplitz products for short
blocks): a 200-step block costs ~0.1 ms, so a 4 kHz plant advanced in 50 ms blocks runs a few hundred
times faster than real time.  :meth:`IsolatorPlant.switch_matrices` changes the model (a fault) with the
state continuous.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from ident.dynamics.discretise import foh_discretise, hermite_discretise
from ident.dynamics.stepping import LtiStepper
from ident.kinematics.frames import reference_offset, shift_twist
from ident.linalg import FloatArray
from ident.model.formulation import SystemMatrices

Hold = Literal["hermite", "foh"]


@dataclass(frozen=True)
class PlantResponse:
    """Payload motion over one block of plant steps.

    Attributes
    ----------
    time_s : (n,) array
        Grid instants k·dt of the samples (s, bench time).
    twist : (n, 6) array
        Payload twist q about the model's reference point (m, rad), DOF order Tx … Rz.
    rate : (n, 6) array
        q̇ (m/s, rad/s).
    accel : (n, 6) array
        q̈ (m/s², rad/s²).
    jerk : (n, 6) array or None
        d q̈ / dt (m/s³, rad/s³), when the base acceleration was given.
    """

    time_s: FloatArray
    twist: FloatArray
    rate: FloatArray
    accel: FloatArray
    jerk: FloatArray | None

    def about_point(self, offset_m: ArrayLike) -> PlantResponse:
        """The same response about another payload point (``offset_m`` = new − reference, frame P)."""
        if not np.any(np.asarray(offset_m, dtype=float)):
            return self
        return PlantResponse(time_s=self.time_s, twist=shift_twist(self.twist, offset_m),
                             rate=shift_twist(self.rate, offset_m), accel=shift_twist(self.accel, offset_m),
                             jerk=None if self.jerk is None else shift_twist(self.jerk, offset_m))


class IsolatorPlant:
    """Payload of a base-excited isolator, advanced exactly on a fixed time grid.

    Parameters
    ----------
    matrices : SystemMatrices
        The model in its present condition (broken / degraded legs, misalignment already applied to
        the Isolator it was built from), any formulation.
    dt : float
        Grid step (s).
    height_m : float, optional
        Platform separation h (m), used by :meth:`base_input` to move a twist about B to the model's
        reference point.  Needed only for that helper.
    check_constrained : bool
        Refuse a model with an unconstrained DOF (raises ``ident.errors.GeometricallyUnstable``).
    hold : {"hermite", "foh"}
        Interpolation of the base input between grid instants (module docstring).
    modal : bool
        Use the modal recursion when possible (default); False forces the direct 12-state recursion.

    Notes
    -----
    The plant starts at rest at t = 0 with zero input.  Each :meth:`advance` call gives the base
    input at the next n grid instants and returns the payload response at those instants.
    """

    def __init__(self, matrices: SystemMatrices, dt: float, height_m: float | None = None,
                 check_constrained: bool = True, hold: Hold = "hermite", modal: bool = True) -> None:
        if not dt > 0:
            raise ValueError(f"dt must be positive, got {dt!r}")
        if hold not in ("hermite", "foh"):
            raise ValueError(f"hold must be 'hermite' or 'foh', got {hold!r}")
        self.hold: Hold = hold
        self.dt = float(dt)
        self.height_m = height_m
        self._check_constrained = check_constrained
        self._use_modal = modal
        self._x: FloatArray = np.zeros(12)
        self._u: FloatArray = np.zeros(12)
        self._step = 0
        self._set_model(matrices)

    def _set_model(self, matrices: SystemMatrices) -> None:
        """Discretise ``matrices``; the stepper starts from the present state and input."""
        if self._check_constrained:
            matrices.require_constrained()
        self.matrices = matrices
        self._offset = None if self.height_m is None else reference_offset(self.height_m, matrices.reference_point)
        m = matrices.mass
        self._minv_k = np.linalg.solve(m, matrices.stiffness)
        self._minv_c = np.linalg.solve(m, matrices.damping)
        z6 = np.zeros((6, 6))
        a = np.block([[z6, np.eye(6)], [-self._minv_k, -self._minv_c]])
        b = np.block([[z6, z6], [self._minv_k, self._minv_c]])
        model = (foh_discretise(a, b, self.dt) if self.hold == "foh"
                 else hermite_discretise(a, b[:, :6], b[:, 6:], self.dt))
        self._stepper = LtiStepper(model, modal=self._use_modal)
        self._stepper.reset(self._x, self._u)

    def switch_matrices(self, matrices: SystemMatrices) -> None:
        """Change the model from the present instant on (a fault); the state x = [q, q̇] is continuous."""
        self._x = self._stepper.state
        self._u = self._stepper.last_input
        self._set_model(matrices)

    # ------------------------------------------------------------------ state
    def reset(self, state: ArrayLike | None = None, base_input: ArrayLike | None = None) -> None:
        """Return to t = 0 with the given state x = [q, q̇] (12,) and input u = [p, ṗ] (12,) (default rest)."""
        self._stepper.reset(state, base_input)
        self._step = 0

    @property
    def time_s(self) -> float:
        """Time of the present state (s)."""
        return self._step * self.dt

    @property
    def steps(self) -> int:
        """Grid steps taken since the start."""
        return self._step

    @property
    def state(self) -> FloatArray:
        """Present state x = [q, q̇] (12,) (m, rad, m/s, rad/s)."""
        return self._stepper.state

    @property
    def uses_modal_recursion(self) -> bool:
        """Whether the fast modal path is in use (False: direct state recursion)."""
        return self._stepper.uses_modal_recursion

    # ------------------------------------------------------------------ helpers
    def base_input(self, base_twist_b: ArrayLike) -> FloatArray:
        """Base twist (or rate / acceleration) about B (..., 6) → about the model's reference point."""
        if self._offset is None:
            raise ValueError("IsolatorPlant.base_input needs height_m")
        return shift_twist(base_twist_b, self._offset)

    def payload_about_centre(self, response: PlantResponse) -> PlantResponse:
        """Response about the payload platform centre (frame P origin) instead of the reference point."""
        return response.about_point(-np.asarray(self.matrices.reference_point, dtype=float))

    # ------------------------------------------------------------------ stepping
    def advance(self, p: ArrayLike, p_dot: ArrayLike, p_ddot: ArrayLike | None = None) -> PlantResponse:
        """Advance over the next n grid instants.

        Parameters
        ----------
        p, p_dot : (n, 6) arrays
            Base twist and its rate about the model's reference point at t_{k+1} … t_{k+n}
            (m, rad; m/s, rad/s).
        p_ddot : (n, 6) array, optional
            Base acceleration at the same instants; when given the payload jerk is returned too.

        Returns
        -------
        PlantResponse
            Payload twist, rate, acceleration (and jerk) at those n instants.
        """
        pp = np.atleast_2d(np.asarray(p, dtype=float))
        pv = np.atleast_2d(np.asarray(p_dot, dtype=float))
        if pp.shape != pv.shape or pp.shape[-1] != 6:
            raise ValueError(f"p and p_dot must both be (n, 6), got {pp.shape} and {pv.shape}")
        n = pp.shape[0]
        pa = None if p_ddot is None else np.atleast_2d(np.asarray(p_ddot, dtype=float))
        if pa is not None and pa.shape != pp.shape:
            raise ValueError(f"p_ddot must be (n, 6) like p, got {pa.shape}")
        kt, ct = self._minv_k.T, self._minv_c.T
        x = self._stepper.advance(np.concatenate([pp, pv], axis=1))
        q, qd = x[:, :6], x[:, 6:]
        acc = (pp - q) @ kt + (pv - qd) @ ct
        jerk = None if pa is None else (pv - qd) @ kt + (pa - acc) @ ct
        self._step += n
        t = (self._step - n + 1 + np.arange(n)) * self.dt
        return PlantResponse(time_s=t, twist=q, rate=qd, accel=acc, jerk=jerk)
