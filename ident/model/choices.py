"""Names a file or the command line chooses from, importable without numpy: the model formulations.

See :mod:`ident.model.formulation` for what each formulation computes.
"""

from __future__ import annotations

from typing import Literal

Formulation = Literal["paper", "rigid-body"]
FORMULATIONS: tuple[Formulation, ...] = ("paper", "rigid-body")
DEFAULT_FORMULATION: Formulation = "rigid-body"
