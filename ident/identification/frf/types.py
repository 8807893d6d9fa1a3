"""The FRF data types: the measured matrix, one sine run's phasors, the drive phase, the reference point.

Array axis order is (frequency, output, input) throughout.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import hilbert

from ident.dof import DOF_NAMES
from ident.errors import InputError
from ident.kinematics import shift_matrix
from ident.linalg import ComplexArray, FloatArray
from ident.model.transmissibility import FrequencyResponse


@dataclass(frozen=True)
class MeasuredFRF:
    """A measured frequency response matrix.

    Attributes
    ----------
    frequencies_hz : (n_freq,) array
    matrix : (n_freq, n_out, n_in) complex array
        Payload DOF ``outputs[o]`` per base DOF ``inputs[i]``, both about the reference point.
    outputs, inputs : tuple of str
        DOF names (``"Tx"`` … ``"Rz"``).  For single-axis column estimates the input is the driven
        base DOF (other base DOFs' small cross-axis motion not removed).
    coherence : (n_freq, n_out, n_in) array or None
        Ordinary coherence γ² (single-input estimators) or multiple coherence (H1-MIMO, the same value
        repeated over the inputs) when estimated from random data.
    kind : str
        ``"transmissibility"`` (payload motion per base motion, UFF function type 5) or ``"frf"``.
    method : str
        Estimator that produced it (``"swept-sine"``, ``"stepped-sine"``, ``"H1"``, …).
    reference : str
        Point the twists are written about.
    quantity : str
        ``"transmissibility"`` (same quantity over same quantity), ``"accelerance"``
        (acceleration / force), ``"mobility"`` (velocity / force), ``"receptance"`` (displacement /
        force), or ``""`` when unknown; a transmissibility ``kind`` implies ``"transmissibility"``.
    units : (str, str)
        Unit labels of the response and of the reference (as a UFF file gave them, e.g.
        ``("g", "N")``); ``""`` when unknown.
    valid : (n_freq, n_out, n_in) bool array or None
        Elements kept for estimation (None: all).  False where the coherence is below the threshold
        (random excitation) or where no measurement stands behind the value (a sine run's lines that a
        lost stretch of the recording took).  Modal estimation and updating give masked elements zero
        weight and drop lines with no kept element (:meth:`kept_lines`).
    coherence_threshold : float or None
        γ² below which elements were masked (random excitation), None otherwise.
    """

    frequencies_hz: FloatArray
    matrix: ComplexArray
    outputs: tuple[str, ...] = DOF_NAMES
    inputs: tuple[str, ...] = DOF_NAMES
    coherence: FloatArray | None = None
    kind: str = "transmissibility"
    method: str = ""
    reference: str = "payload-centre"
    quantity: str = ""
    units: tuple[str, str] = ("", "")
    valid: np.ndarray | None = None
    coherence_threshold: float | None = None

    def __post_init__(self) -> None:
        f = np.asarray(self.frequencies_hz, float)
        h = np.asarray(self.matrix, complex)
        if h.shape != (f.size, len(self.outputs), len(self.inputs)):
            raise InputError(f"FRF: matrix shape {h.shape} does not match "
                             f"({f.size}, {len(self.outputs)}, {len(self.inputs)})")
        object.__setattr__(self, "frequencies_hz", f)
        object.__setattr__(self, "matrix", h)
        if self.kind == "transmissibility" and not self.quantity:
            object.__setattr__(self, "quantity", "transmissibility")
        if self.valid is not None:
            v = np.broadcast_to(np.asarray(self.valid, bool), h.shape).copy()
            object.__setattr__(self, "valid", v)

    @property
    def mask(self) -> np.ndarray:
        """(n_freq, n_out, n_in) bool: the elements kept for estimation (all True without a mask)."""
        return np.ones(self.matrix.shape, bool) if self.valid is None else self.valid

    @property
    def masked(self) -> bool:
        """Whether any element is masked."""
        return self.valid is not None and not bool(self.valid.all())

    def _select(self, sel: np.ndarray) -> MeasuredFRF:
        coh = None if self.coherence is None else self.coherence[sel]
        valid = None if self.valid is None else self.valid[sel]
        return MeasuredFRF(self.frequencies_hz[sel], self.matrix[sel], self.outputs, self.inputs, coh,
                           self.kind, self.method, self.reference, self.quantity, self.units, valid,
                           self.coherence_threshold)

    def band(self, lo_hz: float, hi_hz: float) -> MeasuredFRF:
        """The lines with lo_hz ≤ f ≤ hi_hz."""
        sel = (self.frequencies_hz >= lo_hz) & (self.frequencies_hz <= hi_hz)
        if np.count_nonzero(sel) < 4:
            raise InputError(f"band {lo_hz}:{hi_hz} Hz: fewer than 4 frequency lines in it")
        return self._select(sel)

    def kept_lines(self) -> MeasuredFRF:
        """The lines that hold at least one kept element (what the estimators receive).

        Raises
        ------
        InputError
            Fewer than 4 such lines.
        """
        if self.valid is None:
            return self
        sel = np.asarray(np.any(self.valid, axis=(1, 2)), bool)
        if np.count_nonzero(sel) < 4:
            why = (f"below the coherence threshold γ² = {self.coherence_threshold:g}"
                   if self.coherence_threshold is not None else "masked")
            raise InputError(f"FRF: fewer than 4 frequency lines left once the lines {why} are masked")
        return self if bool(sel.all()) else self._select(sel)

    def to_frequency_response(self, label: str = "measured") -> FrequencyResponse:
        """As the model's :class:`FrequencyResponse` (needs the full 6×6 matrix in DOF order)."""
        if self.outputs != DOF_NAMES or self.inputs != DOF_NAMES:
            raise InputError("FRF: the full 6×6 matrix (all base DOFs) is needed here")
        return FrequencyResponse(self.frequencies_hz, self.matrix, "measured", self.reference, label)

    def element(self, output: str, input: str) -> ComplexArray:
        """H[:, output, input] by DOF names, shape (n_freq,)."""
        return self.matrix[:, self.outputs.index(output), self.inputs.index(input)]


@dataclass(frozen=True)
class SineRunEstimate:
    """Base and payload phasors of one sine run (swept or stepped), per analysis block.

    Attributes
    ----------
    frequencies_hz : (n_blocks,) array
        Mean drive frequency of each block (Hz).
    base, payload : (n_blocks, 6) complex arrays
        Acceleration-twist phasors about the reference point (m/s², rad/s²), relative to the drive
        phase e^{iφ(t)}.
    axis : str
        Driven DOF.
    method : str
        ``"swept-sine"`` or ``"stepped-sine"``.
    reestimated : (n_blocks,) bool array or None
        Blocks with a lost stretch of the recording in them, estimated from the samples present (their
        frequency is the mean drive frequency of those samples).
    lost : (n_blocks,) bool array or None
        Blocks with too few samples left to estimate (phasors NaN): lines the recording lost.
    """

    frequencies_hz: FloatArray
    base: ComplexArray
    payload: ComplexArray
    axis: str
    method: str
    reestimated: np.ndarray | None = None
    lost: np.ndarray | None = None

    @property
    def lost_mask(self) -> np.ndarray:
        """(n_blocks,) bool: blocks without an estimate."""
        return np.zeros(self.frequencies_hz.size, bool) if self.lost is None else np.asarray(self.lost, bool)

    def column(self) -> MeasuredFRF:
        """Payload response per unit base motion in the driven DOF, (n_blocks, 6, 1); lost blocks masked."""
        d = DOF_NAMES.index(self.axis)
        lost = self.lost_mask
        with np.errstate(invalid="ignore", divide="ignore"):
            h = np.where(lost[:, None], 0.0, self.payload / self.base[:, d : d + 1])
        return MeasuredFRF(self.frequencies_hz, h[:, :, None], DOF_NAMES, (self.axis,), None,
                           method=self.method, valid=None if not lost.any() else ~lost[:, None, None])


class DrivePhase:
    """Instantaneous drive phase φ(t) (rad) from a frequency trace, by trapezoidal integration.

    Parameters
    ----------
    time_s, frequency_hz : (n,) arrays
        Controller status trace (bench time, Hz), at least two points.
    """

    def __init__(self, time_s: FloatArray, frequency_hz: FloatArray) -> None:
        t = np.asarray(time_s, float)
        f = np.asarray(frequency_hz, float)
        if t.size < 2 or t.shape != f.shape:
            raise InputError("drive trace: need at least two (time_s, frequency_hz) points")
        order = np.argsort(t, kind="stable")
        self.time_s, self.frequency_hz = t[order], f[order]
        inc = 0.5 * (self.frequency_hz[1:] + self.frequency_hz[:-1]) * np.diff(self.time_s)
        self._cycles = np.concatenate([[0.0], np.cumsum(inc)])

    @classmethod
    def from_reference(cls, time_s: FloatArray, signal: FloatArray) -> DrivePhase:
        """Phase from a reference channel (e.g. the base accelerometer along the drive axis).

        The channel is resampled to a uniform grid, its analytic signal (Hilbert) gives the phase, and
        the instantaneous frequency is the smoothed derivative of the unwrapped phase.
        """
        t = np.asarray(time_s, float)
        y = np.asarray(signal, float)
        fs = (t.size - 1) / (t[-1] - t[0])
        grid = np.arange(t[0], t[-1], 1.0 / fs)
        yg = np.interp(grid, t, y - np.mean(y))
        phase = np.unwrap(np.angle(hilbert(yg)))
        n = max(int(fs * 0.2), 1)
        kernel = np.ones(n) / n
        freq = np.gradient(phase, grid) / (2 * np.pi)
        freq = np.convolve(freq, kernel, mode="same")
        return cls(grid, np.abs(freq))

    def phase(self, t: FloatArray) -> FloatArray:
        """φ(t) (rad) at times ``t`` (s), exact between trace points for a linear frequency ramp."""
        t = np.asarray(t, float)
        i = np.clip(np.searchsorted(self.time_s, t, side="right") - 1, 0, self.time_s.size - 2)
        t0 = self.time_s[i]
        f0 = self.frequency_hz[i]
        slope = (self.frequency_hz[i + 1] - f0) / np.maximum(self.time_s[i + 1] - t0, 1e-300)
        dt = t - t0
        return 2 * np.pi * (self._cycles[i] + f0 * dt + 0.5 * slope * dt * dt)

    def frequency(self, t: FloatArray) -> FloatArray:
        """Instantaneous frequency (Hz) at times ``t``."""
        return np.interp(t, self.time_s, self.frequency_hz)



def reference_transforms(height: float, reference_point: FloatArray | None) -> tuple[FloatArray, FloatArray]:
    """Twist transforms (6, 6) that write the base and payload twists about the model's reference point.

    Parameters
    ----------
    height
        Platform separation h (m): the base twist, measured about B, is moved to P0 = B + h e_z (plus
        ``reference_point``).
    reference_point : (3,) array or None
        Model reference point in P (m); default the payload centre.

    Returns
    -------
    (t_base, t_payload): base twist about the reference = t_base @ twist about B; likewise the payload.
    """
    ref = np.zeros(3) if reference_point is None else np.asarray(reference_point, float)
    t_base = shift_matrix(np.zeros(3), np.array([0.0, 0.0, height]) + ref)
    t_payload = shift_matrix(np.zeros(3), ref)
    return t_base, t_payload

