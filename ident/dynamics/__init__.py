"""The simulation core: exact discretisation, time stepping and random-phase synthesis (pure arrays).

* :mod:`ident.dynamics.discretise` — ẋ = A x + B u discretised exactly for an input that is linear
  between samples (first-order hold) or a cubic Hermite interpolant of a position and its rate.
* :mod:`ident.dynamics.stepping` — the recursion x[k+1] = Φ x[k] + Γ0 u[k] + Γ1 u[k+1], run mode by
  mode (one complex first-order filter per mode) with a direct fallback.
* :mod:`ident.dynamics.synthesis` — Gaussian time signals with a given one-sided PSD (random-phase
  multisines on an FFT grid) and their exact derivatives / integrals.

The bench plant, the flight simulator, the health hypothesis bank and the model's time-domain checks
all use these; nothing here knows about isolators.
"""
