"""Rigid-body 6-DOF motion of a platform from triaxial accelerometers and gyros (least squares).

The readings follow the sensor model of :mod:`ident.kinematics.sensors` (docs/contracts.md).  The
motion is solved in the frequency domain, one frequency line at a time: for a harmonic line
e^{iωt} (ω ≠ 0) θ = −θ̈/ω² and θ̇ = θ̈/(iω), so every reading is linear in the acceleration twist
A = [ẍ, θ̈]:  F = Rᵀ [I, −S(r + (g0/ω²) e_z)] A  and  G = Rᵀ [0, I/(iω)] A.  The gravity term makes
a tilt visible to accelerometers, more so at low frequency.  The weighted least-squares solution is
rank-checked: a layout that cannot see a DOF raises :class:`InputError` naming the DOF.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ident.dof import DOF_NAMES
from ident.errors import InputError
from ident.kinematics.sensors import Platform, Sensor, accelerometer_matrices
from ident.linalg import ComplexArray, FloatArray


def observation_matrix(sensors: Sequence[Sensor], omega: FloatArray, weighted: bool = True,
                       gravity_factor: ComplexArray | None = None) -> ComplexArray:
    """Readings per acceleration twist at each angular frequency.

    Parameters
    ----------
    sensors
        Sensors of one platform; channel order: each sensor's accel x y z, then gyro x y z.
    omega : (n_freq,) array
        Angular frequencies (rad/s), non-zero.
    weighted
        Divide each row by the channel's noise standard deviation.
    gravity_factor : (n_freq,) complex array, optional
        Multiplies the tilt term (default 1): the part of the tilt still in the readings, e.g.
        1 − H_hp(ω) after a gyro-derived tilt (through the high-pass H_hp) has been subtracted.

    Returns
    -------
    (n_freq, n_channels, 6) complex array
    """
    w = np.atleast_1d(np.asarray(omega, dtype=float))
    if np.any(w == 0):
        raise InputError("kinematics: frequency 0 cannot be solved (gravity tilt term)")
    gf = np.ones(w.size, complex) if gravity_factor is None else np.asarray(gravity_factor, complex)
    blocks: list[np.ndarray] = []
    for s in sensors:
        rt = s.orientation.T
        if s.accel:
            # θ = −θ̈/ω² on a harmonic line: the tilt term joins the angular-acceleration columns
            acc = accelerometer_matrices(s.position_m, s.orientation)
            rows = np.empty((w.size, 3, 6), dtype=complex)
            rows[:, :, :3] = acc.linear
            rows[:, :, 3:] = acc.angular[None] - acc.tilt[None] * (gf / w**2)[:, None, None]
            blocks.append(rows / (s.accel_noise if weighted else 1.0))
        if s.gyro:
            rows = np.zeros((w.size, 3, 6), dtype=complex)
            rows[:, :, 3:] = rt[None] / (1j * w[:, None, None])
            blocks.append(rows / (s.gyro_noise if weighted else 1.0))
    if not blocks:
        raise InputError("kinematics: no sensors on this platform")
    return np.concatenate(blocks, axis=1)


def unseen_dofs(matrix: ComplexArray, rtol: float = 1e-9) -> tuple[str, ...]:
    """DOFs taking part in a motion that the (n_channels, 6) observation matrix cannot see."""
    _, sv, vt = np.linalg.svd(matrix, full_matrices=True)
    full = np.zeros(6)
    full[: sv.size] = sv
    null = np.conj(vt[full <= rtol * max(float(full.max()), 1e-300)])
    names: list[str] = []
    for v in null:
        big = np.abs(v) >= 0.1 * np.abs(v).max()
        names += [DOF_NAMES[j] for j in np.flatnonzero(big) if DOF_NAMES[j] not in names]
    return tuple(sorted(names, key=DOF_NAMES.index))


class PlatformKinematics:
    """Least-squares 6-DOF motion of one platform from its sensors.

    Parameters
    ----------
    sensors
        The platform's sensors (all with the same ``platform``).
    """

    def __init__(self, sensors: Sequence[Sensor]) -> None:
        if not sensors:
            raise InputError("kinematics: no sensors on this platform")
        plats = {s.platform for s in sensors}
        if len(plats) != 1:
            raise InputError("kinematics: sensors of one platform expected, got base and payload")
        self.sensors = tuple(sensors)
        self.platform: Platform = self.sensors[0].platform
        self.n_channels = sum(s.n_channels for s in self.sensors)

    def check(self, omega: float) -> None:
        """Raise :class:`InputError` naming the DOFs this layout cannot see at ``omega`` (rad/s)."""
        unseen = unseen_dofs(observation_matrix(self.sensors, np.array([omega]))[0])
        if unseen:
            raise InputError(f"kinematics: {self.platform} sensor layout cannot see DOF {', '.join(unseen)}")

    def solver(self, omega: FloatArray, gravity_factor: ComplexArray | None = None) -> ComplexArray:
        """Weighted least-squares solver matrices.

        Returns
        -------
        (n_freq, 6, n_channels) complex array
            Multiply the unweighted channel phasors (n_freq, n_channels) to get acceleration twists.

        Raises
        ------
        InputError
            When some DOF is unobservable at one of the frequencies (the DOF is named).
        """
        w = np.atleast_1d(np.asarray(omega, dtype=float))
        obs = observation_matrix(self.sensors, w, gravity_factor=gravity_factor)
        u, sv, vh = np.linalg.svd(obs, full_matrices=False)
        bad = sv[:, -1] <= 1e-9 * sv[:, 0] if sv.shape[1] == 6 else np.ones(w.size, dtype=bool)
        if np.any(bad):
            i = int(np.flatnonzero(bad)[0])
            unseen = unseen_dofs(obs[i]) or DOF_NAMES
            raise InputError(f"kinematics: {self.platform} sensor layout cannot see DOF {', '.join(unseen)}"
                             f" at {w[i] / (2 * np.pi):.3g} Hz")
        pinv = np.einsum("fji,fj,fkj->fik", np.conj(vh), 1.0 / sv, np.conj(u))
        weights = np.concatenate([np.full(3, 1.0 / (s.accel_noise if k == "a" else s.gyro_noise))
                                  for s in self.sensors for k in ("a" * s.accel + "g" * s.gyro)])
        return pinv * weights[None, None, :]

    def acceleration_twist(self, omega: FloatArray, phasors: ComplexArray) -> ComplexArray:
        """Acceleration twists (n_freq, 6) from channel phasors (n_freq, n_channels) (m/s², rad/s²)."""
        return np.einsum("fic,fc->fi", self.solver(omega), phasors)
