"""Identification from measurements: FRF estimation, modal parameters (pLSCF, LSFD, the structured
second-order fit), test-versus-model comparison, per-leg model updating, and the UFF 58 exchange format."""
