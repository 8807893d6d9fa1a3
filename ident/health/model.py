"""The base-to-payload model in relative coordinates, discretised exactly for piecewise-linear input.

With z = q − p (payload twist relative to the base twist, both about the model's reference point),
M q̈ + C (q̇ − ṗ) + K (q − p) = 0 becomes

    M z̈ + C ż + K z = −M p̈,

a linear system with state x = [z, ż] (12) driven by the base acceleration twist u = p̈ (6), whose
payload acceleration is q̈ = −M⁻¹ (K z + C ż).  The hypothesis bank discretises it with a
first-order hold on u (:func:`ident.dynamics.discretise.foh_discretise`),
x[k+1] = Φ x[k] + B0 u[k] + B1 u[k+1].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ident.linalg import FloatArray
from ident.model.formulation import SystemMatrices


@dataclass(frozen=True)
class RelativeModel:
    """Continuous relative-coordinate model of one isolator condition.

    Attributes
    ----------
    a : (12, 12) array
        State matrix of x = [z, ż].
    b : (12, 6) array
        Input matrix of u = p̈ (m/s², rad/s²).
    accel_output : (6, 12) array
        q̈ = accel_output @ x (absolute payload acceleration twist).
    """

    a: FloatArray
    b: FloatArray
    accel_output: FloatArray


def relative_model(sm: SystemMatrices) -> RelativeModel:
    """The relative-coordinate model of ``sm`` (any formulation)."""
    minv_k = np.linalg.solve(sm.mass, sm.stiffness)
    minv_c = np.linalg.solve(sm.mass, sm.damping)
    a = np.block([[np.zeros((6, 6)), np.eye(6)], [-minv_k, -minv_c]])
    b = np.vstack([np.zeros((6, 6)), -np.eye(6)])
    return RelativeModel(a=a, b=b, accel_output=np.hstack([-minv_k, -minv_c]))
