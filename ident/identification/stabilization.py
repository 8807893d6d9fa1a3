"""Stabilization diagram data and the automatic selection of physical poles.

A pole of model order p is *stable* when order p − 1 holds a pole within ``freq_tol`` (relative) in
natural frequency, ``damping_tol`` (relative) in damping ratio and with a participation-vector MAC
above ``mac_tol``.  Physical poles are the clusters of stable poles that persist across at least
``min_fraction`` of the orders; a cluster that holds m poles at a typical order is an m-fold (repeated)
pole.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.cluster.hierarchy import fcluster, linkage

from ident.linalg import ComplexArray, FloatArray


@dataclass(frozen=True)
class OrderPoles:
    """Poles of one model order (upper half plane only).

    Attributes
    ----------
    order : int
        Polynomial order p.
    eigenvalues : (n,) complex array
        λ = σ + iω_d (rad/s).
    participation : (n, n_in) complex array
        Participation vectors (unit norm).
    """

    order: int
    eigenvalues: ComplexArray
    participation: ComplexArray

    @property
    def natural_hz(self) -> FloatArray:
        """|λ|/2π (Hz)."""
        return np.abs(self.eigenvalues) / (2 * np.pi)

    @property
    def damping(self) -> FloatArray:
        """−Re λ / |λ|."""
        return -self.eigenvalues.real / np.abs(self.eigenvalues)


@dataclass(frozen=True)
class StabilizationDiagram:
    """Poles of every order and their stability labels.

    Attributes
    ----------
    orders : tuple of OrderPoles
    labels : tuple of (n,) str arrays
        Per pole: ``"o"`` new, ``"f"`` stable frequency, ``"d"`` frequency and damping, ``"v"``
        frequency and vector, ``"s"`` all three.
    band_hz : (lo, hi)
    freq_tol, damping_tol, mac_tol : float
    """

    orders: tuple[OrderPoles, ...]
    labels: tuple[np.ndarray, ...]
    band_hz: tuple[float, float]
    freq_tol: float
    damping_tol: float
    mac_tol: float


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


def label_stability(orders: list[OrderPoles], freq_tol: float, damping_tol: float, mac_tol: float
                    ) -> list[np.ndarray]:
    """Stability label of every pole against the previous order."""
    labels: list[np.ndarray] = []
    prev: OrderPoles | None = None
    for op in orders:
        lab = np.full(op.eigenvalues.size, "o", dtype="<U1")
        if prev is not None and prev.eigenvalues.size:
            fn, zeta = op.natural_hz, op.damping
            pfn, pz = prev.natural_hz, prev.damping
            for i in range(op.eigenvalues.size):
                g = float(np.clip(zeta[i] / 0.15, 1.0, 6.0))  # looser for heavily damped poles
                df = np.abs(pfn - fn[i]) / fn[i]
                near = np.flatnonzero(df <= freq_tol * g)
                if near.size == 0:
                    continue
                dz = np.abs(pz[near] - zeta[i]) / max(zeta[i], 1e-6) / g
                macs = np.array([mac(op.participation[i], prev.participation[j]) for j in near])
                d_ok = bool(np.any(dz <= damping_tol))
                v_ok = bool(np.any(macs >= mac_tol))
                both = bool(np.any((dz <= damping_tol) & (macs >= mac_tol)))
                lab[i] = "s" if both else "d" if d_ok else "v" if v_ok else "f"
        labels.append(lab)
        prev = op
    return labels


@dataclass(frozen=True)
class PoleCluster:
    """A physical pole (or m-fold repeated pole) selected from the diagram.

    Attributes
    ----------
    eigenvalues : (m,) complex array
        Representative λ of each of the m coincident poles (median over orders), ascending ω_d.
    std_natural_hz, std_damping : (m,) arrays
        Spread (standard deviation) over the stable orders.
    participation : (m, n_in) complex array
        Participation vectors at the representative order.
    members : int
        Stable poles in the cluster.
    n_orders : int
        Orders in which the cluster appears.
    per_order : dict[int, ComplexArray]
        The cluster's poles at each order (sorted by ω_d), for per-order re-estimation.
    """

    eigenvalues: ComplexArray
    std_natural_hz: FloatArray
    std_damping: FloatArray
    participation: ComplexArray
    members: int
    n_orders: int
    per_order: dict[int, ComplexArray]

    @property
    def multiplicity(self) -> int:
        """m."""
        return int(self.eigenvalues.size)


def select_physical_poles(diagram: StabilizationDiagram, min_fraction: float = 0.5,
                          cluster_tol: float = 0.01, max_damping: float = 0.99) -> list[PoleCluster]:
    """Automatic selection of physical poles.

    Stable poles (label ``"d"`` or ``"s"``, i.e. stable in frequency and damping) with
    0 < ζ < ``max_damping`` inside the band are clustered hierarchically (single linkage: chains of poles
    across orders) on the distance (|Δ ln f_n| + 0.2 |Δ ln ζ|)/g, g = clip(ζ/0.15, 1, 6), with threshold
    ``cluster_tol``; clusters present in
    at least ``min_fraction`` of the orders are kept.  A cluster's multiplicity m is the median
    number of its poles per order.

    Returns
    -------
    list of PoleCluster, ascending in damped frequency.
    """
    lo, hi = diagram.band_hz
    recs: list[tuple[int, complex, ComplexArray]] = []
    for op, lab in zip(diagram.orders, diagram.labels, strict=True):
        fd = op.eigenvalues.imag / (2 * np.pi)
        for i in range(op.eigenvalues.size):
            if lab[i] in ("d", "s") and 0 < op.damping[i] < max_damping and lo <= fd[i] <= hi:
                recs.append((op.order, complex(op.eigenvalues[i]), op.participation[i]))
    if len(recs) < 2:
        return []
    lam = np.array([r[1] for r in recs])
    fn = np.abs(lam) / (2 * np.pi)
    zeta = -lam.real / np.abs(lam)
    # Log-frequency difference ≈ relative frequency difference; tolerances widen with damping
    # (a heavily damped pole is less well determined), by g = clip(ζ/0.15, 1, 6).
    g = np.clip(zeta / 0.15, 1.0, 6.0)
    feats = np.column_stack([np.log(fn) / g, 0.2 * np.log(zeta) / g])
    z = linkage(feats, method="single", metric="cityblock")
    ids = fcluster(z, t=cluster_tol, criterion="distance")
    n_orders_total = len(diagram.orders)
    out: list[PoleCluster] = []
    for cid in np.unique(ids):
        idx = np.flatnonzero(ids == cid)
        orders_in = np.array([recs[i][0] for i in idx])
        uniq, counts = np.unique(orders_in, return_counts=True)
        if uniq.size < min_fraction * n_orders_total:
            continue
        m = int(np.round(np.median(counts)))
        per_order: dict[int, ComplexArray] = {}
        parts: dict[int, ComplexArray] = {}
        for o in uniq:
            sel = idx[orders_in == o]
            if sel.size != m:
                continue
            order_sel = sel[np.argsort(lam[sel].imag)]
            per_order[int(o)] = lam[order_sel]
            parts[int(o)] = np.array([recs[i][2] for i in order_sel])
        if not per_order:
            continue
        stack = np.array(list(per_order.values()))  # (n_orders, m)
        med = np.median(stack.real, axis=0) + 1j * np.median(stack.imag, axis=0)
        fn_s = np.abs(stack) / (2 * np.pi)
        z_s = -stack.real / np.abs(stack)
        rep = min(per_order, key=lambda o: float(np.abs(per_order[o] - med).sum()))
        out.append(PoleCluster(eigenvalues=med, std_natural_hz=fn_s.std(axis=0), std_damping=z_s.std(axis=0),
                               participation=parts[rep], members=int(idx.size), n_orders=int(uniq.size),
                               per_order=per_order))
    out.sort(key=lambda c: float(c.eigenvalues[0].imag))
    return out
