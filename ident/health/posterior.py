"""Hypothesis probabilities over time: block log-likelihoods through a Markov switching prior."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ident.errors import InputError
from ident.linalg import FloatArray


@dataclass(frozen=True)
class SwitchingPrior:
    """Markov prior over the hypotheses.

    Attributes
    ----------
    switch_probability : float
        Probability per block of leaving the present hypothesis (spread evenly over the others).
    initial_intact : float
        Prior probability of "intact" (hypothesis 0) at the first block.
    tempering : float
        Factor (0, 1] on the block log-likelihoods: innovations of neighbouring samples are not independent
        once the band-pass filter has coloured the noise, so the evidence is discounted accordingly.
    max_block_evidence : float
        Largest log-likelihood ratio (after tempering, nats) one block may contribute between any two
        hypotheses.  With the switching prior this means no single block, however odd (a transient after
        lost samples), can change the most probable state: a change needs consistent evidence over
        several consecutive blocks.
    """

    switch_probability: float = 1e-6
    initial_intact: float = 0.999
    tempering: float = 0.2
    max_block_evidence: float = 6.0

    def __post_init__(self) -> None:
        if not 0 < self.switch_probability < 0.5:
            raise InputError(f"switch_probability: must lie in (0, 0.5), got {self.switch_probability}")
        if not 0 < self.initial_intact < 1:
            raise InputError(f"initial_intact: must lie in (0, 1), got {self.initial_intact}")
        if not 0 < self.tempering <= 1:
            raise InputError(f"tempering: must lie in (0, 1], got {self.tempering}")
        if not self.max_block_evidence > 0:
            raise InputError(f"max_block_evidence: must be positive, got {self.max_block_evidence}")

    def initial_log(self, n: int) -> FloatArray:
        """Log prior over ``n`` hypotheses at the start."""
        p = np.full(n, (1 - self.initial_intact) / (n - 1))
        p[0] = self.initial_intact
        return np.log(p)


def forward(block_loglik: FloatArray, prior: SwitchingPrior, log_alpha0: FloatArray | None = None,
            ) -> tuple[FloatArray, FloatArray]:
    """Filtered posterior of each hypothesis after each block (HMM forward recursion).

    Parameters
    ----------
    block_loglik : (b, h) array
        Log-likelihood of each block under each hypothesis (before tempering).
    prior
        Switching prior.
    log_alpha0 : (h,) array, optional
        Normalised log posterior before the first block (default: the initial prior, not yet switched).

    Returns
    -------
    posterior : (b, h) array
        Probabilities after each block (rows sum to 1).
    log_alpha : (h,) array
        Normalised log posterior after the last block, to continue a later call.
    """
    b, h = block_loglik.shape
    move = prior.switch_probability / (h - 1)
    keep = 1.0 - prior.switch_probability - move  # switching: α⁻ = (1 − p) α + p/(h − 1) (1 − α) = keep α + move
    if log_alpha0 is None:
        alpha = np.exp(prior.initial_log(h))
    else:
        la0 = np.asarray(log_alpha0, float)
        alpha = np.exp(la0 - la0.max())
    alpha /= alpha.sum()
    first = log_alpha0 is None
    out = np.empty((b, h))
    ll = prior.tempering * np.asarray(block_loglik, float)
    if b:
        ll = np.maximum(ll - ll.max(axis=1, keepdims=True), -prior.max_block_evidence)
    # each block's likelihoods relative to its best lie in [exp(−max_block_evidence), 1] and every predicted
    # probability is at least p/(h − 1), so the recursion runs on probabilities (normalised each block) without
    # under- or overflow; the loop runs once per block, so its per-call overhead is the cost
    like = np.exp(ll)
    pred = np.empty(h)
    for i in range(b):
        if first:
            pred[:] = alpha
            first = False
        else:
            np.multiply(alpha, keep, out=pred)
            pred += move
        row = np.multiply(pred, like[i], out=out[i])
        row /= row.sum()
        alpha = row
    return out, np.log(alpha)
