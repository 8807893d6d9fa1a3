"""Base-to-payload FRF (transmissibility) estimation from sensor samples.

Rooms
    :mod:`~ident.identification.frf.types`
        The data: :class:`MeasuredFRF` (the matrix every later stage takes), :class:`SineRunEstimate`
        (phasors of one sine run), :class:`DrivePhase` (instantaneous drive phase) and the transforms
        of the twists to the model's reference point.
    :mod:`~ident.identification.frf.sine`
        Swept and stepped sine: lock-in / tracking demodulation, the whole-sweep transform, and the
        matrix from single-axis runs.
    :mod:`~ident.identification.frf.welch`
        Random excitation: Welch cross-spectra accumulated chunk by chunk, H1, H2, Hv and H1 MIMO.

Three excitations:

* swept sine — tracking demodulation: the record is cut into consecutive blocks of at least
  ``1/bandwidth_hz`` seconds (and ``min_cycles`` drive cycles); on each block every channel is fitted by
  least squares to a cos φ(t) + b sin φ(t) + c0 + c1 t with φ the instantaneous drive phase, taken from
  the controller's frequency trace (integrated) or from a reference channel (Hilbert phase).  This is
  a tracking filter of bandwidth ≈ 1/T_block centred on the instantaneous drive frequency; samples lost
  to frame loss are simply absent from the fit.  Or the whole record transformed at once
  (:func:`~ident.identification.frf.sine.sweep_fft_run`), exact for a sweep that starts and ends at rest.
* stepped sine — the same lock-in over each dwell after a settling time.
* random — Welch cross-spectra (window, overlap, averages) accumulated chunk by chunk (bounded
  memory): H1, H2 and Hv with ordinary coherence per input/output pair, and H1 MIMO
  (S_yx S_xx⁻¹) with multiple coherence from multi-input runs.

Each channel's phasor (or FFT line) is turned into the platform's 6-DOF acceleration twist by the
least-squares kinematics of :mod:`ident.kinematics`, then written about the model's reference point
(payload centre at rest P0 = B + h e_z by default; ``reference_point`` in P otherwise).

Array axis order is (frequency, output, input) throughout.
"""
