"""The chunked recursions (:mod:`ident.dynamics.chunked_recursion`) against ``scipy.signal.lfilter``, row by row."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

from ident.dynamics.chunked_recursion import SPARE, SecondOrderRows


def _rows(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Stable rows: complex root pairs of radius 0.3–0.995 (slow ones need every scan step), and real roots."""
    radius = rng.uniform(0.3, 0.995, n)
    angle = rng.uniform(0.05, 3.0, n)
    a1 = 2 * radius * np.cos(angle)
    a2 = -radius ** 2
    real = rng.random(n) < 0.3  # first-order rows
    a1[real] = rng.uniform(-0.95, 0.95, real.sum())
    a2[real] = 0.0
    return a1, a2


def _run_blocks(rec: SecondOrderRows, d: np.ndarray, sizes: list[int]) -> np.ndarray:
    """Advance ``rec`` over the drive d (R, n) in blocks of ``sizes`` (cycled); returns v (R, n)."""
    rng = np.random.default_rng(1)
    rows, n = d.shape
    chunk = rec.chunk
    out = np.empty_like(d)
    state = np.zeros((rows, 2))
    pos, i = 0, 0
    while pos < n:
        k = min(sizes[i % len(sizes)], n - pos)
        nc = rec.chunks(k)
        flat = rng.standard_normal((rows, nc * chunk)) * 1e6  # finite padding beyond the block must not matter
        flat[:, :k] = d[:, pos:pos + k]
        buf = np.full((rows, nc, chunk + SPARE), np.nan)  # nor what the work columns held
        buf[:, :, :chunk] = flat.reshape(rows, nc, chunk)
        res = rec.advance(buf, state, k)
        out[:, pos:pos + k] = res.reshape(rows, -1)[:, :k]
        pos, i = pos + k, i + 1
    return out


@pytest.mark.parametrize("chunk", [8, 32])
def test_rows_equal_lfilter_for_any_block_and_chunk_boundaries(chunk: int) -> None:
    rng = np.random.default_rng(5)
    a1, a2 = _rows(rng, 40)
    d = rng.standard_normal((40, 9000))
    want = np.array([lfilter([1.0], [1.0, -p, -q], x) for p, q, x in zip(a1, a2, d, strict=True)])
    rec = SecondOrderRows.build(a1, a2, chunk=chunk, max_chunks=8192 // chunk)
    for sizes in ([4096], [1, 2, 3, 31, 33, 700], [chunk], [5000 // chunk * chunk - 1]):
        got = _run_blocks(rec, d, sizes)
        assert np.abs(got - want).max() <= 1e-12 * np.abs(want).max(), sizes


def test_scan_stops_only_where_the_powers_are_negligible() -> None:
    fast = SecondOrderRows.build(np.array([0.5]), np.array([-0.1]), chunk=32)
    assert fast.powers.shape[0] <= 2 and fast.max_samples >= 10 ** 9  # any block length
    slow = SecondOrderRows.build(np.array([2 * 0.9995 * np.cos(0.01)]), np.array([-0.9995 ** 2]), chunk=32,
                                 max_chunks=128)
    assert slow.powers.shape[0] == 7 and slow.max_chunks == 128
    with pytest.raises(ValueError, match="at most 128"):
        slow.advance(np.zeros((1, 129, 34)), np.zeros((1, 2)), 129 * 32)


@pytest.mark.parametrize(("a1", "a2"), [(1.0, 0.0), (0.5, -1.0), (1.6, -0.5), (-2.0, -0.99)])
def test_unstable_rows_are_refused(a1: float, a2: float) -> None:
    with pytest.raises(ValueError, match="stable"):
        SecondOrderRows.build(np.array([0.1, a1]), np.array([0.0, a2]))
