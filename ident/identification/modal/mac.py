"""Modal assurance criterion between mode shapes (or participation vectors)."""

from __future__ import annotations

import numpy as np

from ident.linalg import ComplexArray, FloatArray


def mac(a: ComplexArray, b: ComplexArray) -> float:
    """Modal assurance criterion |aᴴb|² / (aᴴa bᴴb) of two vectors."""
    num = abs(np.vdot(a, b)) ** 2
    den = float(np.real(np.vdot(a, a) * np.vdot(b, b)))
    return float(num / den) if den > 0 else 0.0


def mac_matrix(a: ComplexArray, b: ComplexArray) -> FloatArray:
    """MAC between the columns of a (n, k) and b (n, l), shape (k, l)."""
    num = np.abs(np.conj(a).T @ b) ** 2
    den = np.real(np.einsum("ik,ik->k", np.conj(a), a))[:, None] * np.real(np.einsum("il,il->l", np.conj(b), b))
    return np.asarray(num / den, float)
