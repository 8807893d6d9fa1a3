"""The paper's isolator: geometry, A = JᵀJ, Table 2 in the paper formulation, mass matrices."""

from __future__ import annotations

import numpy as np
import pytest

from ident.dof import DOF_NAMES
from ident.errors import InputError
from ident.model.formulation import geometry_matrix, system_matrices
from ident.model.geometry import grouped_layout, layout_condition_radii
from ident.model.isolator_file import IsolatorSpec
from ident.model.modes import modal_analysis

TABLE_2 = {  # paper formulation: damped frequency (Hz), damping ratio, as printed
    "frequencies": [6.23, 6.24, 6.87, 14.04, 15.13, 20.07],
    "damping": [0.14, 0.14, 0.15, 0.33, 0.36, 0.85],
}
TABLE_A = [2.5969, 2.5969, 2.8062, 0.2469, 0.2469, 0.9139]


def _angles_deg(points: np.ndarray) -> np.ndarray:
    return np.degrees(np.arctan2(points[:, 1], points[:, 0]))


def test_leg_numbering_follows_the_design(paper_spec: IsolatorSpec) -> None:
    lay = paper_spec.isolator.layout
    wp, wb = _angles_deg(lay.payload_points), _angles_deg(lay.base_points)
    expected = [(35, 20), (-35, -20), (125, 110), (55, 70), (215, 200), (145, 160), (305, 290), (235, 250)]
    for i, (p, b) in enumerate(expected):
        assert np.isclose((wp[i] - p + 180) % 360 - 180, 0, atol=1e-9), f"leg {i + 1} payload angle"
        assert np.isclose((wb[i] - b + 180) % 360 - 180, 0, atol=1e-9), f"leg {i + 1} base angle"
    assert np.allclose(np.linalg.norm(lay.base_points, axis=1), 0.5)
    assert np.allclose(np.linalg.norm(lay.payload_points, axis=1), 0.440993)


def test_A_is_diagonal_with_the_papers_values(paper_spec: IsolatorSpec) -> None:
    a = geometry_matrix(paper_spec.isolator, "paper")
    assert np.round(np.diag(a), 4).tolist() == TABLE_A
    off = a - np.diag(np.diag(a))
    assert np.abs(off).max() < 1e-5 * np.abs(a).max()


def test_layout_condition_gives_the_papers_payload_radius() -> None:
    larger, smaller = layout_condition_radii(0.5, 0.1, 0.1, np.radians(15.0))
    assert larger == pytest.approx(0.440993, abs=5e-7)
    assert 0 < smaller < larger
    # at the smaller root A15 vanishes too; away from both it does not
    for r, vanishes in ((smaller, True), (0.47, False)):
        lay = grouped_layout(4, 0.5, r, 0.1, np.radians(35), np.radians(20))
        from ident.model.formulation import jacobian

        j = jacobian(lay, np.array([0, 0, 0.1]))
        a15 = (j.T @ j)[0, 4]
        assert (abs(a15) < 1e-9) == vanishes


def test_layout_condition_without_real_solution_is_a_clear_error() -> None:
    with pytest.raises(InputError, match="no real payload radius"):
        layout_condition_radii(0.5, 0.1, 0.1, np.radians(40.0))


def test_table_2_to_every_printed_digit(paper_spec: IsolatorSpec) -> None:
    modes = modal_analysis(system_matrices(paper_spec.isolator, "paper")).modes
    assert [round(m.damped_hz, 2) for m in modes] == TABLE_2["frequencies"]
    assert [round(m.damping_ratio, 2) for m in modes] == TABLE_2["damping"]
    # the paper's "natural frequency" is the damped one: |λ| is larger
    assert all(m.undamped_hz > m.damped_hz for m in modes)
    assert [m.dof for m in modes[2:]] == ["Tz", "Rx", "Ry", "Rz"]


def test_the_lowest_paper_mode_moves_along_y(paper_spec: IsolatorSpec) -> None:
    """Table 2 labels 6.23 Hz "Tx" and 6.24 Hz "Ty"; the shapes say the reverse.

    The paper's M couples Ty with Rx (inertia 0.5441 + m e²) and Tx with Ry (0.4558 + m e²); the
    larger rotary inertia lowers the Ty–Rx mode.  Labels here follow the dominant DOF.
    """
    sm = system_matrices(paper_spec.isolator, "paper")
    low, high = modal_analysis(sm).modes[:2]
    assert (low.dof, high.dof) == ("Ty", "Tx")
    energy = np.abs(low.shape) ** 2 * np.diag(sm.mass)
    assert energy[1] / energy.sum() > 0.9


def test_mass_matrix_signs(paper_spec: IsolatorSpec) -> None:
    mp = paper_spec.isolator.mass
    m, e = mp.mass, mp.com[2]
    tx, ty, rx, ry = (DOF_NAMES.index(d) for d in ("Tx", "Ty", "Rx", "Ry"))
    consistent = mp.mass_matrix(np.zeros(3))
    assert consistent[tx, ry] == pytest.approx(m * e) and consistent[ty, rx] == pytest.approx(-m * e)
    printed = mp.paper_mass_matrix()
    assert printed[tx, ry] == pytest.approx(-m * e) and printed[ty, rx] == pytest.approx(m * e)
    about_com = mp.mass_matrix(mp.com)
    assert np.allclose(about_com[:3, 3:], 0) and np.allclose(about_com[3:, 3:], mp.inertia_com)
    for mat in (consistent, printed):
        assert np.allclose(mat, mat.T)


def test_rigid_body_differs_from_the_paper_by_up_to_six_percent(paper_spec: IsolatorSpec) -> None:
    rb = modal_analysis(system_matrices(paper_spec.isolator, "rigid-body"))
    pa = modal_analysis(system_matrices(paper_spec.isolator, "paper"))
    assert rb.by_dof("Tx").damped_hz == pytest.approx(6.61, abs=0.01)
    rel = np.abs(rb.damped_hz() / pa.damped_hz() - 1)
    assert 0.05 < rel.max() < 0.065
    assert rb.formulation == "rigid-body" and pa.formulation == "paper"


def test_rigid_body_tx_ry_coupling_vanishes_about_the_com(paper_spec: IsolatorSpec) -> None:
    sm = system_matrices(paper_spec.isolator, "rigid-body", reference="com")
    tx, ry = DOF_NAMES.index("Tx"), DOF_NAMES.index("Ry")
    assert abs(sm.stiffness[tx, ry]) < 1e-6 * sm.stiffness[tx, tx]
    assert abs(sm.mass[tx, ry]) < 1e-12
    about_p = system_matrices(paper_spec.isolator, "rigid-body")
    assert abs(about_p.mass[tx, ry]) > 1.0  # kinematic coupling at the platform
