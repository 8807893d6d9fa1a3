"""Stabilization diagram, measured against synthesized FRFs, MAC matrix, FRF overlays."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ident.identification.frf.types import MeasuredFRF  # noqa: E402
from ident.identification.modal.estimate import ModalEstimate  # noqa: E402
from ident.identification.modal.peaks import cmif  # noqa: E402
from ident.linalg import ComplexArray, FloatArray  # noqa: E402

_MARKERS = {"o": ("o", "0.7", "new"), "f": ("x", "tab:orange", "stable f"), "d": ("+", "tab:blue", "stable f, ζ"),
            "v": ("^", "tab:purple", "stable f, vector"), "s": ("s", "tab:green", "stable f, ζ, vector")}


def plot_stabilization(estimate: ModalEstimate, path: str | Path) -> Path:
    """Stabilization diagram (model order against frequency) over the CMIF, selected poles marked."""
    diagram = estimate.diagram
    fig, ax = plt.subplots(figsize=(9, 5.5))
    seen: set[str] = set()
    lo, hi = diagram.band_hz
    for op, lab in zip(diagram.orders, diagram.labels, strict=True):
        fd = op.eigenvalues.imag / (2 * np.pi)
        ok = (fd >= lo) & (fd <= hi) & (op.damping > 0) & (op.damping < 1)
        for code, (mk, col, name) in _MARKERS.items():
            sel = ok & (lab == code)
            if np.any(sel):
                ax.scatter(fd[sel], np.full(sel.sum(), op.order), marker=mk, c=col, s=18,
                           label=None if code in seen else name, linewidths=1)
                seen.add(code)
    for m in estimate.modes:
        ax.axvline(m.damped_hz, color="k", lw=0.6, ls="--")
        ax.text(m.damped_hz, diagram.orders[-1].order + 0.6, m.dof, ha="center", fontsize=8)
    ax.set_xlabel("damped frequency (Hz)")
    ax.set_ylabel("model order")
    ax.set_xlim(lo, hi)
    ax2 = ax.twinx()
    sv = cmif(estimate.frf)
    ax2.semilogy(estimate.frf.frequencies_hz, sv, color="0.5", lw=0.7)
    ax2.set_ylabel("CMIF (singular values of H)")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title("pLSCF stabilization diagram")
    return _save(fig, path)


def plot_synthesis(estimate: ModalEstimate, path: str | Path, elements: Sequence[tuple[int, int]] | None = None
                   ) -> Path:
    """Measured against synthesized FRFs (magnitude and phase), diagonal elements by default."""
    frf = estimate.frf
    syn = estimate.synthesized()
    if elements is None:
        elements = [(frf.outputs.index(d), j) for j, d in enumerate(frf.inputs) if d in frf.outputs]
    return plot_overlay(frf.frequencies_hz, {"measured": frf.matrix, "synthesized": syn}, frf.outputs,
                        frf.inputs, path, elements, "measured vs synthesized transmissibility")


def plot_overlay(frequencies_hz: FloatArray, curves: Mapping[str, ComplexArray], outputs: Sequence[str],
                 inputs: Sequence[str], path: str | Path, elements: Sequence[tuple[int, int]],
                 title: str = "transmissibility") -> Path:
    """Overlay of several FRF matrices (each (n_freq, n_out, n_in)) on the listed (out, in) elements."""
    n = len(elements)
    cols = min(n, 3)
    rows = -(-n // cols)
    fig, axes = plt.subplots(2 * rows, cols, figsize=(4.2 * cols, 4.2 * rows), squeeze=False, sharex=True)
    for k, (o, i) in enumerate(elements):
        axm = axes[2 * (k // cols), k % cols]
        axp = axes[2 * (k // cols) + 1, k % cols]
        for (name, h), ls in zip(curves.items(), ["-", "--", ":", "-."] * 4, strict=False):
            axm.loglog(frequencies_hz, np.abs(h[:, o, i]), ls, label=name, lw=1)
            axp.semilogx(frequencies_hz, np.degrees(np.angle(h[:, o, i])), ls, lw=1)
        axm.set_title(f"{outputs[o]} / {inputs[i]}", fontsize=9)
        axp.set_xlabel("frequency (Hz)")
        axp.set_ylabel("phase (°)")
        axm.set_ylabel("|H|")
    axes[0, 0].legend(fontsize=8)
    for k in range(n, rows * cols):
        axes[2 * (k // cols), k % cols].axis("off")
        axes[2 * (k // cols) + 1, k % cols].axis("off")
    fig.suptitle(title)
    return _save(fig, path)


def plot_mac(mac: FloatArray, row_labels: Sequence[str], col_labels: Sequence[str], path: str | Path,
             title: str = "MAC") -> Path:
    """MAC matrix as an annotated heat map."""
    fig, ax = plt.subplots(figsize=(5.5, 4.8))
    im = ax.imshow(mac, vmin=0, vmax=1, cmap="viridis")
    ax.set_xticks(range(len(col_labels)), col_labels)
    ax.set_yticks(range(len(row_labels)), row_labels)
    for a in range(mac.shape[0]):
        for b in range(mac.shape[1]):
            ax.text(b, a, f"{mac[a, b]:.2f}", ha="center", va="center", fontsize=7,
                    color="w" if mac[a, b] < 0.5 else "k")
    ax.set_xlabel("model mode")
    ax.set_ylabel("identified mode")
    fig.colorbar(im, ax=ax)
    ax.set_title(title)
    return _save(fig, path)


def plot_frf(frf: MeasuredFRF, path: str | Path) -> Path:
    """All elements' magnitude of one FRF matrix, one panel per input."""
    ni = len(frf.inputs)
    fig, axes = plt.subplots(1, ni, figsize=(3.6 * ni, 3.6), squeeze=False, sharey=True)
    for i in range(ni):
        ax = axes[0, i]
        for o, name in enumerate(frf.outputs):
            ax.loglog(frf.frequencies_hz, np.abs(frf.matrix[:, o, i]), lw=0.9, label=name)
        ax.set_title(f"base {frf.inputs[i]}", fontsize=9)
        ax.set_xlabel("frequency (Hz)")
    axes[0, 0].set_ylabel("|H|")
    axes[0, 0].legend(fontsize=7)
    return _save(fig, path)


def _save(fig: plt.Figure, path: str | Path) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p
