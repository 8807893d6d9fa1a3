"""Rigid-body invariance, failure cases, unstable layouts, n-leg layouts."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ident.errors import GeometricallyUnstable
from ident.model.formulation import system_matrices
from ident.model.geometry import grouped_layout
from ident.model.isolator import Isolator
from ident.model.isolator_file import IsolatorSpec
from ident.model.mass import MassProperties
from ident.model.modes import modal_analysis


def _six_leg() -> Isolator:
    lay = grouped_layout(3, 0.3, 0.2, 0.25, np.radians(50), np.radians(10))
    mass = MassProperties(10.0, np.array([0, 0, 0.05]), np.diag([0.2, 0.2, 0.3]))
    return Isolator(lay, np.full(lay.n_legs, 20000.0), np.full(lay.n_legs, 50.0), mass, name="stewart")


@settings(max_examples=25, deadline=None)
@given(st.tuples(*[st.floats(-0.5, 0.5)] * 3))
def test_rigid_body_modes_do_not_depend_on_the_reference_point(paper_spec: IsolatorSpec, point: tuple) -> None:
    iso = paper_spec.isolator.with_degraded_leg(3, 0.7).with_base_misalignment(5, np.radians(2.0))
    ref = modal_analysis(system_matrices(iso, "rigid-body"))
    other = modal_analysis(system_matrices(iso, "rigid-body", reference="point", point=np.array(point)))
    for a, b in zip(ref.modes, other.modes, strict=True):
        assert b.damped_hz == pytest.approx(a.damped_hz, rel=1e-9)
        assert b.damping_ratio == pytest.approx(a.damping_ratio, rel=1e-8)


def test_broken_leg_contributes_neither_stiffness_nor_damping(paper_spec: IsolatorSpec) -> None:
    iso = paper_spec.isolator.with_broken_leg(6)
    sm = system_matrices(iso, "rigid-body")
    assert sm.leg_stiffness[5] == 0 and sm.leg_damping[5] == 0
    jac = np.delete(sm.jacobian, 5, axis=0)
    assert np.allclose(sm.stiffness, 17000.0 * jac.T @ jac)
    assert np.allclose(sm.damping, 120.0 * jac.T @ jac)
    assert iso.leg_state(6) == "broken" and iso.leg_state(1) == "intact"


def test_degraded_leg_keeps_its_damping(paper_spec: IsolatorSpec) -> None:
    iso = paper_spec.isolator.with_degraded_leg(2, 0.6)
    sm = system_matrices(iso)
    assert sm.leg_stiffness[1] == pytest.approx(0.6 * 17000.0)
    assert sm.leg_damping[1] == pytest.approx(120.0)
    assert iso.leg_state(2) == "degraded"


def test_mirror_image_legs_give_the_same_frequencies(paper_spec: IsolatorSpec) -> None:
    """Exactly with a diagonal inertia; the paper's products of inertia split them by up to 0.9 % (0.83 % measured)."""
    import dataclasses

    base = paper_spec.isolator
    diagonal = dataclasses.replace(base, mass=MassProperties(base.mass.mass, base.mass.com,
                                                             np.diag(np.diag(base.mass.inertia_com))))
    for iso, rtol in ((diagonal, 1e-9), (base, 9e-3)):
        for a, b in ((1, 6), (2, 5), (3, 8), (4, 7)):
            fa = [m.damped_hz for m in modal_analysis(system_matrices(iso.with_broken_leg(a))).modes]
            fb = [m.damped_hz for m in modal_analysis(system_matrices(iso.with_broken_leg(b))).modes]
            assert np.allclose(sorted(fa), sorted(fb), rtol=rtol)
    # and the leg pairs that are not mirror images do differ
    f1 = [m.damped_hz for m in modal_analysis(system_matrices(diagonal.with_broken_leg(1))).modes]
    f3 = [m.damped_hz for m in modal_analysis(system_matrices(diagonal.with_broken_leg(3))).modes]
    assert not np.allclose(sorted(f1), sorted(f3), rtol=1e-4)


def test_six_leg_layout_with_a_broken_leg_is_geometrically_unstable() -> None:
    iso = _six_leg()
    assert len(modal_analysis(system_matrices(iso)).modes) == 6
    with pytest.raises(GeometricallyUnstable) as info:
        modal_analysis(system_matrices(iso.with_broken_leg(1)))
    assert info.value.unconstrained  # names the DOFs
    assert "geometrically unstable" in str(info.value)
    assert all(d in ("Tx", "Ty", "Tz", "Rx", "Ry", "Rz") for d in info.value.unconstrained)


@pytest.mark.parametrize("groups", [3, 4, 5, 6])
def test_n_group_layouts_have_n_pairs_and_six_modes(groups: int) -> None:
    lay = grouped_layout(groups, 0.4, 0.3, 0.15, np.radians(40), np.radians(15))
    assert lay.n_legs == 2 * groups
    iso = Isolator(lay, np.full(lay.n_legs, 10000.0), np.full(lay.n_legs, 80.0),
                   MassProperties(20.0, np.array([0, 0, 0.08]), np.diag([0.4, 0.4, 0.3])))
    modes = modal_analysis(system_matrices(iso)).modes
    assert sorted(m.dof for m in modes) == sorted(["Tx", "Ty", "Tz", "Rx", "Ry", "Rz"])
    assert all(m.damped_hz > 0 for m in modes)


def test_explicit_point_layout_equals_grouped_one(paper_spec: IsolatorSpec) -> None:
    from ident.model.geometry import LegLayout

    lay = paper_spec.isolator.layout
    explicit = LegLayout(lay.base_points.copy(), lay.payload_points.copy(), lay.height)
    iso = Isolator(explicit, np.full(explicit.n_legs, 17000.0), np.full(explicit.n_legs, 120.0),
                   paper_spec.isolator.mass)
    a = modal_analysis(system_matrices(iso))
    b = modal_analysis(system_matrices(paper_spec.isolator))
    assert np.allclose(a.damped_hz(), b.damped_hz())


def test_misalignment_moves_the_base_point_counter_clockwise(paper_spec: IsolatorSpec) -> None:
    iso = paper_spec.isolator.with_base_misalignment(1, np.radians(2.0))
    b = iso.layout.base_points[0]
    assert np.degrees(np.arctan2(b[1], b[0])) == pytest.approx(22.0)
    assert np.linalg.norm(b) == pytest.approx(0.5)
    changed = modal_analysis(system_matrices(iso, "paper"))
    nominal = modal_analysis(system_matrices(paper_spec.isolator, "paper"))
    assert not np.allclose(changed.damped_hz(), nominal.damped_hz(), rtol=1e-6)


def test_overdamped_modes_are_reported_with_zero_damped_frequency() -> None:
    lay = grouped_layout(4, 0.5, 0.440993, 0.1, np.radians(35), np.radians(20))
    iso = Isolator(lay, np.full(lay.n_legs, 17000.0), np.full(lay.n_legs, 3000.0),
                   MassProperties(25.0, np.array([0, 0, 0.1]), np.diag([0.5, 0.45, 0.27])))
    modes = modal_analysis(system_matrices(iso)).modes
    over = [m for m in modes if m.damping_ratio > 1]
    assert over and all(m.damped_hz == 0.0 for m in over)
    assert sorted(m.dof for m in modes) == sorted(["Tx", "Ty", "Tz", "Rx", "Ry", "Rz"])
