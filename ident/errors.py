"""Exceptions raised by the model and the estimators."""

from __future__ import annotations


class InputError(ValueError):
    """Bad user input: the message is one line and names the field, file or value at fault."""


class NoModeFound(InputError):
    """The modal estimator found no stable physical pole in the FRF (the message says why, one line).

    An :class:`InputError` for the ``ident`` commands (the user's band or order, exit 2); a campaign whose
    recordings are complete ends as unknown/aborted instead (exit 3, :mod:`procedures.campaign`).
    """


class GeometricallyUnstable(Exception):
    """A leg configuration that leaves at least one rigid-body DOF without stiffness.

    Parameters
    ----------
    unconstrained
        Names of the DOFs (``Tx`` … ``Rz``) that take part in the unconstrained motion.
    """

    def __init__(self, unconstrained: tuple[str, ...]) -> None:
        self.unconstrained = unconstrained
        super().__init__("geometrically unstable: DOF " + ", ".join(unconstrained) + " unconstrained")
