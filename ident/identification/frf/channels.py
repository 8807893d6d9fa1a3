"""H1 FRFs between plain channels (time histories from other tools), through the project's Welch estimator.

:class:`~ident.identification.frf.welch.CrossSpectra` turns each line's channel spectra into platform
twists with a least-squares kinematics solver before accumulating S_xx, S_yx, S_yy.  Channels that are
not sensors of a platform (a force gauge, one accelerometer of a UFF file) take a solver that passes
each channel through as its own row: the reference channel is the single input row, up to six
response channels are the output rows of one pass.  The spectra, H1 and coherence are then exactly
Welch's on the raw channels (no mean removal: lines 0 and 1 are dropped as for bench data).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ident.dof import DOF_NAMES
from ident.errors import InputError
from ident.identification.frf.welch import CrossSpectra
from ident.kinematics import PlatformKinematics
from ident.kinematics.sensors import Platform
from ident.linalg import ComplexArray, FloatArray

_ROWS = len(DOF_NAMES)


class _PassThrough(PlatformKinematics):
    """``n`` channels as the first ``n`` twist rows (no sensors, no tilt, always observable)."""

    def __init__(self, n_channels: int, platform: Platform) -> None:  # noqa: D107 - no sensors to store
        self.sensors = ()
        self.platform = platform
        self.n_channels = n_channels

    def check(self, omega: float) -> None:
        """Every row is observed."""

    def solver(self, omega: FloatArray, gravity_factor: ComplexArray | None = None) -> ComplexArray:
        """(n_freq, 6, n_channels) selection: channel c → row c."""
        w = np.atleast_1d(np.asarray(omega, float))
        sel = np.zeros((w.size, _ROWS, self.n_channels), complex)
        sel[:, np.arange(self.n_channels), np.arange(self.n_channels)] = 1.0
        return sel


@dataclass(frozen=True)
class ChannelFRF:
    """H1 of every response channel against one reference channel.

    Attributes
    ----------
    frequencies_hz : (n_freq,) array
    h1 : (n_freq, n_responses) complex array
        S_yx / S_xx (response per unit reference).
    coherence : (n_freq, n_responses) array
        Ordinary coherence |S_yx|² / (S_xx S_yy).
    n_averages : int
        Welch segments averaged.
    """

    frequencies_hz: FloatArray
    h1: ComplexArray
    coherence: FloatArray
    n_averages: int


def channel_h1(reference: FloatArray, responses: FloatArray, sample_rate_hz: float, *, nperseg: int,
               overlap: float = 0.5, window: str = "hann") -> ChannelFRF:
    """H1 and coherence from sampled channels.

    Parameters
    ----------
    reference : (n_samples,) array
        Input channel.
    responses : (n_samples, n_responses) array
        Output channels on the same sample grid.
    sample_rate_hz
        Sample rate (Hz).
    nperseg, overlap, window
        Welch parameters (segment length in samples, fraction of overlap, :func:`scipy.signal.get_window` name).

    Raises
    ------
    InputError
        Shapes disagree, or no complete segment fits the record.
    """
    x = np.asarray(reference, float)
    y = np.asarray(responses, float)
    if y.ndim != 2 or x.ndim != 1 or y.shape[0] != x.size or y.shape[1] == 0:
        raise InputError(f"channel FRF: reference {x.shape} and responses {y.shape} do not match")
    if x.size < nperseg:
        raise InputError(f"channel FRF: {x.size} samples, fewer than one Welch segment of {nperseg}")
    h_parts, c_parts = [], []
    freqs: FloatArray | None = None
    n_avg = 0
    for start in range(0, y.shape[1], _ROWS):
        group = y[:, start:start + _ROWS]
        acc = CrossSpectra(_PassThrough(1, "base"), _PassThrough(group.shape[1], "payload"), sample_rate_hz,
                           nperseg, overlap=overlap, window=window, height=0.0, inputs=DOF_NAMES[:1],
                           gyro_tilt=False)
        acc.add_channel_major(np.vstack([x[None, :], group.T]))
        res = acc.result()
        h_parts.append(res.h1[:, :group.shape[1], 0])
        c_parts.append(res.coherence[:, :group.shape[1], 0])
        freqs, n_avg = res.frequencies_hz, res.n_averages
    assert freqs is not None
    return ChannelFRF(freqs, np.concatenate(h_parts, axis=1), np.concatenate(c_parts, axis=1), n_avg)
