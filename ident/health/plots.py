"""Figures of a health replay: IMU spectrograms, frequency tracks, hypothesis probabilities.

Each function takes the data and returns a :class:`matplotlib.figure.Figure` built without pyplot, so
no backend is chosen or switched (the module is safe in a notebook); the caller shows or saves it
(``fig.savefig(path)``).
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure
from scipy.signal import spectrogram

from ident.health.diagnosis import HealthResult
from ident.health.motion import AlignedImus
from ident.health.tracks import FrequencyTracks


def spectrogram_figure(imus: AlignedImus, max_points: int = 2_000_000) -> Figure:
    """Spectrogram (sum of the three axes' PSDs, dB re 1 (m/s²)²/Hz) of the base and payload IMUs.

    At most the first ``max_points`` samples are shown.
    """
    fig = Figure(figsize=(10, 6.5), layout="tight")
    axes = fig.subplots(2, 1, sharex=True)
    n = min(imus.time_s.size, max_points)
    fs = imus.rate_hz
    nper = int(min(256, max(16, n // 8)))
    for ax, data, name in ((axes[0], imus.base_accel, "base IMU"), (axes[1], imus.payload_accel, "payload IMU")):
        x = data[:n] - data[:n].mean(axis=0)
        f, t, s = spectrogram(x, fs=fs, nperseg=nper, noverlap=nper // 2, axis=0)
        total = s.sum(axis=1)  # (f, t)
        img = ax.pcolormesh(t + imus.time_s[0], f, 10 * np.log10(np.maximum(total, 1e-12)), shading="auto",
                            cmap="viridis")
        ax.set_ylabel("frequency (Hz)")
        ax.set_title(f"{name}: specific force, all axes")
        fig.colorbar(img, ax=ax, label="dB re 1 (m/s²)²/Hz")
    axes[1].set_xlabel("time since the log's first message (s)")
    return fig


def tracks_figure(tracks: FrequencyTracks) -> Figure:
    """Identified modal frequencies (dots) with their Kalman-smoothed tracks, and leg stiffness fractions."""
    fig = Figure(figsize=(10, 7), layout="tight")
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    for j, dof in enumerate(tracks.dofs):
        line, = ax1.plot(tracks.time_s, tracks.frequency_smoothed_hz[:, j], label=dof)
        ax1.plot(tracks.time_s, tracks.frequency_hz[:, j], ".", color=line.get_color(), alpha=0.4, ms=3)
        ax1.axhline(tracks.nominal_hz[j], color=line.get_color(), ls=":", lw=0.8)
    ax1.set_ylabel("damped frequency (Hz)")
    ax1.set_title("in-flight modal frequencies (dotted: intact model)")
    ax1.legend(ncol=6, fontsize=8)
    for i in range(tracks.leg_fraction.shape[1]):
        ax2.plot(tracks.time_s, tracks.leg_fraction_smoothed[:, i], label=f"leg {i + 1}")
    ax2.axhline(1.0, color="k", ls=":", lw=0.8)
    ax2.set_ylim(-0.2, 1.4)
    ax2.set_ylabel("stiffness / nominal")
    ax2.set_xlabel("time since the log's first message (s)")
    ax2.set_title("identified leg stiffness")
    ax2.legend(ncol=8, fontsize=8)
    return fig


def probability_figure(result: HealthResult, top: int = 6) -> Figure:
    """Posterior probability of the hypotheses that were ever among the ``top`` most probable (others grey)."""
    fig = Figure(figsize=(10, 4), layout="tight")
    ax = fig.subplots()
    post = result.posterior
    if post.size:
        peak = post.max(axis=0)
        order = np.argsort(-peak)
        shown = set(order[:top].tolist()) | {0}
        for j in range(post.shape[1]):
            h = result.hypotheses[j]
            if j in shown:
                ax.plot(result.block_time_s, post[:, j], label=h.label, lw=1.5)
            else:
                ax.plot(result.block_time_s, post[:, j], color="0.8", lw=0.6)
        for e in result.events:
            ax.axvline(e.t_s, color="r", ls="--", lw=0.8)
        ax.legend(fontsize=8, ncol=4)
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("time since the log's first message (s)")
    ax.set_ylabel("probability")
    ax.set_title("hypothesis probabilities (dashed: state changes)")
    return fig
