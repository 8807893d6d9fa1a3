"""pLSCF (PolyMAX) poles per model order, the stabilization diagram, the selection of physical poles.

Poles
    Poly-reference least-squares complex frequency-domain estimator, right matrix-fraction model
    H_o(ω) = β_o(z) α(z)⁻¹ per output row with real matrix coefficients on the z-domain basis
    z = e^{iωΔt}, Δt = 1/(2 f_max); the normal equations are reduced to the denominator (β
    eliminated), the highest coefficient is fixed to I, and the poles are the eigenvalues of the
    companion matrix (λ = ln z / Δt, participation vectors from its eigenvectors).  Every order
    p_min … p_max is solved from one factorisation (leading sub-blocks).  Poly-reference
    means an m-fold repeated pole appears as m poles with independent participation vectors.
Elimination of the numerator
    Per output, the weighted numerator basis X (real and imaginary parts stacked, columns by degree) is
    QR-factorised once, X = Q R; the first p + 1 columns of Q span order p's basis, so with G = Qᵀ Y and
    the residual Y⊥ = Y − Q G the reduced matrix of order p is Y⊥ᵀY⊥ + G_{>p}ᵀ G_{>p} (leading blocks):
    a sum of Gram matrices, with no inverse of the basis' Gram matrix XᵀX.  That Gram matrix is nearly
    singular when the band covers only part of the unit circle (``nyquist_factor`` 2: a quarter), and
    the textbook elimination T − Sᵀ R⁻¹ S then leaves the high orders' poles to rounding (the number of
    orders in which a pole is stable changed with the number of BLAS threads).
Stability
    A pole of model order p is *stable* when order p − 1 holds a pole within ``freq_tol`` (relative) in
    natural frequency, ``damping_tol`` (relative) in damping ratio and with a participation-vector MAC
    above ``mac_tol``.
Selection
    Physical poles are the clusters of stable poles that persist across at least ``min_fraction`` of
    the orders; a cluster that holds m poles at a typical order is an m-fold (repeated) pole.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.cluster.hierarchy import fcluster, linkage

from ident.errors import InputError
from ident.identification.frf.types import MeasuredFRF
from ident.identification.modal.mac import mac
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

    def points(self) -> StabilizationPoints:
        """The diagram flattened to plain numbers (what is plotted and stored)."""
        order: list[int] = []
        fd: list[float] = []
        zeta: list[float] = []
        label: list[str] = []
        for op, lab in zip(self.orders, self.labels, strict=True):
            order += [op.order] * op.eigenvalues.size
            fd += (op.eigenvalues.imag / (2 * np.pi)).tolist()
            zeta += op.damping.tolist()
            label += [str(x) for x in lab]
        lo, hi = self.band_hz
        return StabilizationPoints(tuple(order), tuple(fd), tuple(zeta), tuple(label), (float(lo), float(hi)))


@dataclass(frozen=True)
class StabilizationPoints:
    """Flattened stabilization diagram: one entry per pole per order (serialisable, plottable).

    Attributes
    ----------
    order : tuple of int
        Model order of each pole.
    damped_hz, damping : tuple of float
        Im λ/2π (Hz) and −Re λ/|λ| of each pole.
    label : tuple of str
        Stability label of each pole (see :class:`StabilizationDiagram`).
    band_hz : (lo, hi)
        Analysis band (Hz).
    """

    order: tuple[int, ...]
    damped_hz: tuple[float, ...]
    damping: tuple[float, ...]
    label: tuple[str, ...]
    band_hz: tuple[float, float]



def plscf(frf: MeasuredFRF, orders: Sequence[int], weights: FloatArray | None = None,
          nyquist_factor: float = 1.0) -> list[OrderPoles]:
    """pLSCF poles for each model order.

    Parameters
    ----------
    frf
        Measured FRFs (n_freq, n_out, n_in); all lines are used.
    orders
        Polynomial orders p (each gives p·n_in poles).
    weights : (n_freq, n_out) array, optional
        Per-line, per-output weights (e.g. 1/σ); default 1.  Rows holding a masked element
        (``frf.valid``) get weight 0; an output with fewer than p_max + 2 kept lines is left out.
    nyquist_factor
        The z-domain basis uses the sample interval Δt = 1/(2·nyquist_factor·f_max): 1 maps the band
        top to the Nyquist frequency (the usual choice); 2 leaves room above the band for a heavily
        damped pole whose natural frequency lies near or above the band top.

    Returns
    -------
    list of OrderPoles (upper half plane, 0 < ω_d), one per order.
    """
    h = frf.matrix
    nf, no, ni = h.shape
    pmax = int(max(orders))
    if min(orders) < 1:
        raise InputError("pLSCF: orders must be ≥ 1")
    if nf < pmax + 2:
        raise InputError(f"pLSCF: {nf} frequency lines are too few for order {pmax}")
    f = frf.frequencies_hz
    dt = 1.0 / (2.0 * float(f.max()) * nyquist_factor)
    omega = 2 * np.pi * f
    basis = np.exp(1j * omega[:, None] * dt * np.arange(pmax + 1)[None, :])  # (nf, p+1)
    w = np.ones((nf, no)) if weights is None else np.asarray(weights, float)
    if frf.valid is not None:
        w = w * frf.valid.all(axis=2)
    used = [o for o in range(no) if np.count_nonzero(w[:, o]) >= pmax + 2]
    if not used:
        raise InputError(f"pLSCF: no output has {pmax + 2} unmasked frequency lines for order {pmax}")
    n_a = (pmax + 1) * ni
    # per used output: G = Qᵀ Y (p_max + 1, n_a) and Y⊥ᵀ Y⊥ (n_a, n_a), real coefficients (Re/Im stacked)
    gg = np.empty((len(used), pmax + 1, n_a))
    perp = np.empty((len(used), n_a, n_a))
    for k, o in enumerate(used):
        x = w[:, o, None] * basis
        y = -(x[:, :, None] * h[:, o, None, :]).reshape(nf, n_a)
        if k == 0 or not np.array_equal(w[:, o], w[:, used[k - 1]]):  # uniform weights: one QR for all
            q, _ = np.linalg.qr(np.concatenate([x.real, x.imag]))
        y_re = np.concatenate([y.real, y.imag])
        gg[k] = q.T @ y_re
        y_perp = y_re - q @ gg[k]
        perp[k] = y_perp.T @ y_perp
    out: list[OrderPoles] = []
    for p in orders:
        na = (p + 1) * ni
        mm = np.zeros((na, na))
        for k in range(len(used)):
            tail = gg[k, p + 1:, :na]  # Y's part along the basis columns of degree > p
            mm += perp[k, :na, :na] + tail.T @ tail
        a_low = -np.linalg.solve(mm[: p * ni, : p * ni], mm[: p * ni, p * ni:])  # (p·ni, ni)
        comp = np.zeros((p * ni, p * ni))
        if p > 1:
            comp[: (p - 1) * ni, ni:] = np.eye((p - 1) * ni)
        comp[(p - 1) * ni:, :] = -np.hstack([a_low[r * ni:(r + 1) * ni] for r in range(p)])
        zs, vecs = np.linalg.eig(comp)
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = np.log(zs.astype(complex)) / dt
        keep = np.isfinite(lam) & (lam.imag > 1e-9)
        part = vecs[:ni, keep].T
        part = part / np.maximum(np.linalg.norm(part, axis=1, keepdims=True), 1e-300)
        lam_k = lam[keep]
        order_idx = np.argsort(lam_k.imag)
        out.append(OrderPoles(int(p), lam_k[order_idx], part[order_idx]))
    return out


def stabilization_diagram(frf: MeasuredFRF, max_order: int = 24, min_order: int = 2,
                          freq_tol: float = 0.01, damping_tol: float = 0.05, mac_tol: float = 0.95,
                          weights: FloatArray | None = None) -> StabilizationDiagram:
    """pLSCF over orders ``min_order`` … ``max_order`` with stability labels."""
    orders = plscf(frf, list(range(min_order, max_order + 1)), weights)
    labels = label_stability(orders, freq_tol, damping_tol, mac_tol)
    band = (float(frf.frequencies_hz.min()), float(frf.frequencies_hz.max()))
    return StabilizationDiagram(tuple(orders), tuple(labels), band, freq_tol, damping_tol, mac_tol)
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
