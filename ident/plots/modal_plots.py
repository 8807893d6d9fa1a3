"""Plots of modal identification: the stabilization diagram, the MAC matrix, FRF overlays.

Each function takes plain arrays (or the serialisable
:class:`~ident.identification.modal.plscf.StabilizationPoints`), which both a live
:class:`~ident.identification.modal.estimate.ModalEstimate` and a stored campaign analysis provide,
and returns a :class:`matplotlib.figure.Figure` built without pyplot or a backend switch; the caller
saves it (``fig.savefig(path)``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.ticker import NullFormatter

from ident.identification.modal.plscf import StabilizationPoints
from ident.linalg import ComplexArray, FloatArray

# Stability label → (legend text, colour, marker); labels as in StabilizationDiagram.
_STABILITY_STYLE = {"o": ("new", "0.7", "."), "f": ("stable frequency", "tab:blue", "x"),
                    "d": ("frequency + damping", "tab:orange", "d"), "v": ("frequency + vector", "tab:purple", "v"),
                    "s": ("stable", "tab:green", "o")}


def hz_axis(ax: Axes, frequencies_hz: FloatArray) -> None:
    """Log frequency axis labelled in plain numbers (1, 2, 5, 10, 20 …) without minor labels."""
    f = np.asarray(frequencies_hz, float)
    ticks = [t for t in (0.1, 0.2, 0.5, 1, 2, 5, 10, 20, 50, 100, 200, 500, 1000) if f.min() <= t <= f.max()]
    ax.set_xticks(ticks, [f"{t:g}" for t in ticks])
    ax.xaxis.set_minor_formatter(NullFormatter())


def plot_stabilization(points: StabilizationPoints, frequencies_hz: FloatArray, cmif: FloatArray,
                       modes: Sequence[tuple[str, float]] = (), title: str = "pLSCF stabilization diagram"
                       ) -> Figure:
    """Stabilization diagram (model order against damped frequency) over the CMIF, modes marked.

    Parameters
    ----------
    points
        Every pole of every order with its stability label.
    frequencies_hz : (n_freq,) array
    cmif : (n_freq, k) array
        Singular values of the measured matrix per line.
    modes
        ``(label, damped frequency in Hz)`` of each identified mode (non-finite ones are skipped).
    """
    fig = Figure(figsize=(10, 5.5), layout="constrained")
    ax = fig.subplots()
    fd, order, zeta = np.array(points.damped_hz), np.array(points.order), np.array(points.damping)
    label = np.array(points.label)
    lo, hi = points.band_hz
    ok = (fd >= lo) & (fd <= hi) & (zeta > 0) & (zeta < 1)
    for code, (name, colour, marker) in _STABILITY_STYLE.items():
        sel = ok & (label == code)
        if sel.any():
            ax.scatter(fd[sel], order[sel], marker=marker, color=colour, s=16, label=name)
    top = int(order.max()) if order.size else 1
    for dof, hz in modes:
        if np.isfinite(hz):
            ax.axvline(hz, color="k", lw=0.6, ls="--")
            ax.text(hz, top + 0.8, dof, ha="center", fontsize=8)
    ax.set_xlim(lo, hi)
    ax.set_xlabel("damped frequency (Hz)")
    ax.set_ylabel("model order")
    ax.legend(loc="upper left", fontsize=8)
    twin = ax.twinx()
    twin.semilogy(frequencies_hz, cmif, color="0.55", lw=0.7)
    twin.set_ylabel("CMIF (singular values of H)")
    ax.set_title(title)
    return fig


def plot_mac(mac: FloatArray, row_labels: Sequence[str], col_labels: Sequence[str], title: str = "MAC",
             xlabel: str = "model mode", ylabel: str = "identified mode") -> Figure:
    """MAC matrix (rows × columns) as an annotated heat map; NaN entries (no mode) are left blank."""
    mac = np.asarray(mac, float)
    fig = Figure(figsize=(5.8, 5), layout="constrained")
    ax = fig.subplots()
    im = ax.imshow(np.ma.masked_invalid(mac), vmin=0, vmax=1, cmap="viridis")
    for i in range(mac.shape[0]):
        for j in range(mac.shape[1]):
            if np.isfinite(mac[i, j]):
                ax.text(j, i, f"{mac[i, j]:.2f}", ha="center", va="center", fontsize=8,
                        color="white" if mac[i, j] < 0.6 else "black")
    ax.set_xticks(range(len(col_labels)), list(col_labels))
    ax.set_yticks(range(len(row_labels)), list(row_labels))
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    fig.colorbar(im, ax=ax, shrink=0.8, label="MAC")
    ax.set_title(title)
    return fig


def plot_frf_overlay(frequencies_hz: FloatArray, curves: Mapping[str, ComplexArray], outputs: Sequence[str],
                     inputs: Sequence[str], elements: Sequence[tuple[int, int]], title: str = "transmissibility",
                     phase: bool = False) -> Figure:
    """Overlay of FRF matrices on the listed elements: magnitude (dB), and phase when ``phase``.

    Parameters
    ----------
    frequencies_hz : (n_freq,) array
    curves
        Name → (n_freq, n_out, n_in) complex matrix on those lines; the first is drawn as points
        (the measurement), the others as lines.
    outputs, inputs
        DOF names of the matrices' axes.
    elements
        ``(output index, input index)`` of each panel.
    """
    f = np.asarray(frequencies_hz, float)
    n = len(elements)
    cols = min(n, 3)
    rows = -(-n // cols)
    per = 2 if phase else 1
    fig = Figure(figsize=(11 if cols == 3 else 3.8 * cols, (3.3 if phase else 3.2) * rows * per),
                 layout="constrained")
    axes = np.asarray(fig.subplots(per * rows, cols, sharex=True, squeeze=False))
    styles = [("-", "tab:blue"), ("--", "tab:red"), (":", "tab:green"), ("-.", "tab:purple")]
    for k, (o, i) in enumerate(elements):
        axm = axes[per * (k // cols), k % cols]
        for c, (name, h) in enumerate(curves.items()):
            with np.errstate(divide="ignore"):
                db = 20 * np.log10(np.abs(h[:, o, i]))
            if c == 0:
                axm.semilogx(f, db, "k.", ms=2.5, label=name)
            else:
                ls, colour = styles[(c - 1) % len(styles)]
                axm.semilogx(f, db, ls, color=colour, lw=1, label=name)
            if phase:
                axp = axes[per * (k // cols) + 1, k % cols]
                deg = np.degrees(np.angle(h[:, o, i]))
                if c == 0:
                    axp.semilogx(f, deg, "k.", ms=2.5)
                else:
                    axp.semilogx(f, deg, ls, color=colour, lw=1)
        axm.set_title(f"{outputs[o]} / {inputs[i]}")
        for r in range(per):
            ax = axes[per * (k // cols) + r, k % cols]
            hz_axis(ax, f)
            ax.grid(True, which="both", alpha=0.3)
        if k % cols == 0:
            axm.set_ylabel("|H| (dB)")
            if phase:
                axes[per * (k // cols) + 1, 0].set_ylabel("phase (°)")
        if k >= n - cols:
            axes[per * (k // cols) + per - 1, k % cols].set_xlabel("frequency (Hz)")
    for k in range(n, rows * cols):
        for r in range(per):
            axes[per * (k // cols) + r, k % cols].axis("off")
    axes[0, 0].legend(fontsize="small")
    fig.suptitle(title)
    return fig
