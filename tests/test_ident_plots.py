"""Identification plots: Figures from plain data, no backend switch, one set for the CLI and the report."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ident.dof import DOF_NAMES
from ident.identification.frf.types import MeasuredFRF
from ident.identification.modal.estimate import estimate_modes
from ident.identification.modal.peaks import cmif
from ident.identification.modal.plscf import StabilizationPoints
from ident.model.formulation import system_matrices
from ident.model.isolator_file import IsolatorSpec
from ident.model.transmissibility import transmissibility_response
from ident.plots.modal_plots import plot_frf_overlay, plot_mac, plot_stabilization

ROOT = Path(__file__).resolve().parent.parent


def test_importing_the_plot_modules_leaves_the_backend_alone() -> None:
    """A notebook's backend survives ``import ident.plots…`` and the report plots; pyplot is not loaded."""
    code = ("import sys, matplotlib; matplotlib.use('svg'); import ident.plots.modal_plots, ident.plots.model, "
            "procedures.report_plots; print(matplotlib.get_backend(), 'matplotlib.pyplot' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert out.stdout.split() == ["svg", "False"]


def test_stabilization_plot_from_a_live_estimate_and_from_stored_points(paper_spec: IsolatorSpec) -> None:
    sm = system_matrices(paper_spec.isolator, "rigid-body")
    f = np.linspace(0.5, 40.0, 300)
    frf = MeasuredFRF(f, transmissibility_response(sm, f).matrix)
    est = estimate_modes(frf, max_order=8)
    points = est.diagram.points()
    assert len(points.order) == sum(op.eigenvalues.size for op in est.diagram.orders)
    stored = StabilizationPoints(tuple(points.order), tuple(points.damped_hz), tuple(points.damping),
                                 tuple(points.label), points.band_hz)  # as read back from analysis.json
    marks = [(m.dof, m.damped_hz) for m in est.modes]
    for p in (points, stored):
        fig = plot_stabilization(p, f, cmif(frf), marks)
        assert isinstance(fig, Figure)
        ax = fig.axes[0]
        assert sum(np.asarray(c.get_offsets()).shape[0] for c in ax.collections) > 0  # poles drawn
        assert sorted(t.get_text() for t in ax.texts) == sorted(DOF_NAMES)  # every mode marked


def test_mac_and_overlay_figures() -> None:
    mac = np.eye(6)
    mac[5] = np.nan  # a mode not found
    fig = plot_mac(mac, DOF_NAMES, DOF_NAMES, "MAC")
    texts = [t.get_text() for t in fig.axes[0].texts]
    assert len(texts) == 30 and texts.count("1.00") == 5  # the missing row is left blank
    f = np.logspace(0, 1.5, 50)
    h = np.ones((50, 6, 2), dtype=np.complex128) / (1 + 1j * f[:, None, None])
    fig = plot_frf_overlay(f, {"measured": h, "model": 1.1 * h}, DOF_NAMES, ("Tx", "Ty"), [(0, 0), (1, 1)],
                           phase=True)
    assert len([a for a in fig.axes if a.has_data()]) == 4  # magnitude and phase for each element
    assert [len(a.lines) for a in fig.axes if a.has_data()] == [2, 2, 2, 2]
