"""Computation on arrays for 6-DOF passive isolators: model, kinematics, FRFs, modal, updating, health.

Nothing here touches a device or a bus, and nothing imports the rest of the project, so the package is
usable alone in a notebook.
"""
