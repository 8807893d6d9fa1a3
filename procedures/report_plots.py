"""Plots of a campaign's analysis for the acceptance report; each returns PNG bytes."""

from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.ticker import NullFormatter  # noqa: E402

from ident.dof import DOF_NAMES  # noqa: E402
from ident.linalg import FloatArray  # noqa: E402
from procedures.campaign_results import CampaignAnalysis  # noqa: E402

_LABELS = {"o": ("new", "0.7", "."), "f": ("stable frequency", "tab:blue", "x"),
           "d": ("frequency + damping", "tab:orange", "d"), "v": ("frequency + vector", "tab:purple", "v"),
           "s": ("stable", "tab:green", "o")}


def _png(fig: Figure) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    return buf.getvalue()


def _hz_axis(ax: Axes, f: FloatArray) -> None:
    """Log frequency axis labelled in plain numbers (1, 2, 5, 10, 20 …) without minor labels."""
    ticks = [t for t in (0.1, 0.2, 0.5, 1, 2, 5, 10, 20, 50, 100, 200, 500, 1000) if f.min() <= t <= f.max()]
    ax.set_xticks(ticks, [f"{t:g}" for t in ticks])
    ax.xaxis.set_minor_formatter(NullFormatter())


def frf_overlay_png(a: CampaignAnalysis) -> bytes:
    """Diagonal transmissibility terms: measured against both model formulations (dB)."""
    fig = Figure(figsize=(11, 6.5), layout="constrained")
    axes = fig.subplots(2, 3, sharex=True)
    f = a.frequencies_hz
    for j, ax in enumerate(axes.flat):
        with np.errstate(divide="ignore"):
            ax.semilogx(f, 20 * np.log10(np.abs(a.measured[:, j, j])), "k.", ms=2.5, label="measured")
            ax.semilogx(f, 20 * np.log10(np.abs(a.model[:, j, j])), "-", color="tab:blue",
                        label=f"model ({a.formulation})")
            ax.semilogx(f, 20 * np.log10(np.abs(a.other_model[:, j, j])), "--", color="tab:red",
                        label=f"model ({a.other_formulation})")
        ax.set_title(f"{DOF_NAMES[j]} / {DOF_NAMES[j]}")
        _hz_axis(ax, f)
        ax.grid(True, which="both", alpha=0.3)
        if j % 3 == 0:
            ax.set_ylabel("|H| (dB)")
        if j >= 3:
            ax.set_xlabel("frequency (Hz)")
    axes.flat[0].legend(fontsize="small")
    fig.suptitle("Transmissibility, measured and model (payload centre)")
    return _png(fig)


def stabilization_png(a: CampaignAnalysis) -> bytes:
    """Stabilization diagram (order against damped frequency) over the CMIF, identified modes marked."""
    fig = Figure(figsize=(10, 5.5), layout="constrained")
    ax = fig.subplots()
    st = a.stabilization
    fd, order, zeta = np.array(st.damped_hz), np.array(st.order), np.array(st.damping)
    label = np.array(st.label)
    lo, hi = st.band_hz
    ok = (fd >= lo) & (fd <= hi) & (zeta > 0) & (zeta < 1)
    for code, (name, colour, marker) in _LABELS.items():
        sel = ok & (label == code)
        if sel.any():
            ax.scatter(fd[sel], order[sel], marker=marker, color=colour, s=16, label=name)
    top = int(order.max()) if order.size else 1
    for m in a.modes:
        if np.isfinite(m.measured_hz):
            ax.axvline(m.measured_hz, color="k", lw=0.6, ls="--")
            ax.text(m.measured_hz, top + 0.8, m.dof, ha="center", fontsize=8)
    ax.set_xlim(lo, hi)
    ax.set_xlabel("damped frequency (Hz)")
    ax.set_ylabel("model order")
    ax.legend(loc="upper left", fontsize=8)
    twin = ax.twinx()
    twin.semilogy(a.frequencies_hz, a.cmif, color="0.55", lw=0.7)
    twin.set_ylabel("CMIF (singular values of H)")
    ax.set_title("pLSCF stabilization diagram")
    return _png(fig)


def mac_png(a: CampaignAnalysis) -> bytes:
    """MAC matrix between identified (rows) and model (columns) mode shapes."""
    fig = Figure(figsize=(5.8, 5), layout="constrained")
    ax = fig.subplots()
    mac = np.nan_to_num(a.mac, nan=0.0)
    im = ax.imshow(mac, vmin=0, vmax=1, cmap="viridis")
    for i in range(6):
        for j in range(6):
            ax.text(j, i, f"{mac[i, j]:.2f}", ha="center", va="center", fontsize=8,
                    color="white" if mac[i, j] < 0.6 else "black")
    ax.set_xticks(range(6), [f"{d}" for d in DOF_NAMES])
    ax.set_yticks(range(6), [f"{d}" for d in DOF_NAMES])
    ax.set_xlabel(f"model mode ({a.formulation})")
    ax.set_ylabel("identified mode")
    fig.colorbar(im, ax=ax, shrink=0.8, label="MAC")
    ax.set_title("MAC, identified against model")
    return _png(fig)


def leg_stiffness_png(a: CampaignAnalysis, tolerance: float) -> bytes:
    """Each leg's identified stiffness ratio k/k⁰ with its standard deviation and the tolerance band."""
    fig = Figure(figsize=(8, 4.5), layout="constrained")
    ax = fig.subplots()
    legs = [leg.leg for leg in a.legs]
    ratio = np.array([leg.stiffness_ratio for leg in a.legs])
    std = np.array([leg.stiffness_ratio_std for leg in a.legs])
    colours = ["tab:green" if abs(r - 1) <= tolerance else "tab:red" for r in ratio]
    ax.bar(legs, ratio, yerr=np.nan_to_num(std), color=colours, capsize=4)
    ax.axhspan(1 - tolerance, 1 + tolerance, color="tab:green", alpha=0.12, label=f"±{tolerance:.0%} of nominal")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xticks(legs)
    ax.set_xlabel("leg")
    ax.set_ylabel("identified stiffness / nominal")
    ax.set_ylim(0, max(1.3, float(np.nanmax(ratio)) + 0.1) if ratio.size else 1.3)
    ax.legend(fontsize="small")
    ax.set_title("Per-leg stiffness from model updating")
    return _png(fig)


def line_of_sight_png(a: CampaignAnalysis) -> bytes:
    """Predicted peak rotation per band against the tracking tolerance."""
    fig = Figure(figsize=(8, 4.2), layout="constrained")
    ax = fig.subplots()
    names = [b.band for b in a.line_of_sight]
    x = np.arange(len(names))
    for k, rot in enumerate(("Rx", "Ry", "Rz")):
        vals = [min(b.peak_rotation_urad[k], 1e9) for b in a.line_of_sight]
        ax.bar(x + (k - 1) * 0.25, vals, width=0.25, label=f"peak {rot}")
    for i, b in enumerate(a.line_of_sight):
        ax.hlines(b.tolerance_urad, i - 0.45, i + 0.45, color="k", lw=2, label="tolerance" if i == 0 else "_")
    ax.set_yscale("log")
    ax.set_xticks(x, names)
    ax.set_ylabel("µrad")
    ax.legend(fontsize="small")
    ax.set_title("Line-of-sight jitter (3σ, random vibration) predicted from the identified model")
    return _png(fig)
