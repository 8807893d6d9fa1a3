"""The isolator model: geometry → J, K, C, M, the two formulations, modes, transmissibility, failure
and mounting-error cases, random and wind response, line-of-sight jitter, and the isolator TOML file."""
