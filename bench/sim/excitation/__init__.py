"""Base-motion generators of the simulated shaker and rotary-stage controllers.

Each generator gives, at any instants, the base displacement, velocity and acceleration along or
about one axis, with the controller's status (instantaneous drive frequency and amplitude, state).

Amplitude regulation
    The reference amplitude is given in g (acceleration), mm (displacement) or deg (rotation), as a
    constant or as breakpoints against frequency (log-log interpolation, flat outside).  The
    controller regulates the drive so that the base moves with the reference amplitude at the
    instantaneous frequency: displacement amplitude D(f) = A(f)·g0/(2πf)² for g, A(f) for mm / deg.
Exactness
    Instantaneous frequency and phase are closed forms (log sweep f = f0·2^{r t/60}, r in octaves per
    minute; linear sweep; raised-cosine frequency transitions for stepped sine) and velocity and
    acceleration are the exact time derivatives of the displacement, envelope terms included
    (p = a(t) sin φ(t): ṗ = ȧ sin φ + a φ̇ cos φ, p̈ = (ä − a φ̇²) sin φ + (2 ȧ φ̇ + a φ̈) cos φ).
Ramps
    Start and stop ramps are raised cosines of the amplitude at the start / end frequency;
    :meth:`Excitation.ramp_down` is the controlled ramp-down on abort (amplitude to zero along a raised
    cosine from its level at the abort, the frequency programme carrying on smoothly meanwhile).
"""

from bench.sim.excitation.amplitude import AmplitudeProfile, parse_amplitude
from bench.sim.excitation.base import STATES, UNITS, BaseMotion, Excitation, ExcitationError, Unit
from bench.sim.excitation.random import RandomExcitation
from bench.sim.excitation.sine import SineSweep, SteppedSine, step_frequencies

__all__ = ["STATES", "UNITS", "AmplitudeProfile", "BaseMotion", "Excitation", "ExcitationError", "RandomExcitation",
           "SineSweep", "SteppedSine", "Unit", "parse_amplitude", "step_frequencies"]
