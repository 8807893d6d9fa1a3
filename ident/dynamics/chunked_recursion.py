"""Many real second-order recursions, one per row, advanced together by batched Toeplitz products.

Each row r runs v_r[k] = a1_r v_r[k−1] + a2_r v_r[k−2] + d_r[k] (a first-order row has a2_r = 0).  Rather
than one ``scipy.signal.lfilter`` call per row and block (whose inner loop costs about 10 ns a sample and
whose calls add up to tens of thousands an hour for a hypothesis bank), every row is advanced by the same
three array operations per block:

1. the block is cut into chunks of :data:`CHUNK` samples; each chunk's response from rest is the product
   of its drive with the row's lower-triangular Toeplitz matrix of the impulse response g
   (g[0] = 1, g[1] = a1, g[i] = a1 g[i−1] + a2 g[i−2]) — one batched matrix product for all rows and chunks;
2. the state entering each chunk, (v[−1], v[−2]) relative to it, follows s_{c+1} = M s_c + e_c with M the
   row's chunk transition and e_c the chunk's response from rest at its last two samples; this linear
   recurrence over the chunks is a prefix scan (Hillis–Steele: ⌈log2 C⌉ steps for C chunks, each one 2×2
   product per row and chunk with a power M^(2^t); it stops at the first power below :data:`NEGLIGIBLE`, four
   steps for a hypothesis bank at 200 Hz, whose slowest root is 0.90 a sample, so 0.034 a chunk);
3. each chunk's state enters its samples through the impulse-response columns p[i] = g[i+1] (of v[−1]) and
   q[i] = a2 g[i] (of v[−2]); both ride as two extra columns of the same Toeplitz product as step 1, so that
   the response from rest is formed twice (once for the chunk ends, once in full) and nothing else is.

Every term is a product of decaying impulse responses and powers of a stable M, so the result equals the
sequential recursion to rounding (about 1e-13 of scale), whatever the block and chunk boundaries.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ident.linalg import FloatArray

CHUNK = 32
"""Samples per chunk: the Toeplitz product costs 2·CHUNK flops a sample and row, the scan ⌈log2 C⌉ steps of
C = block / CHUNK chunks (32 is the fastest of 16–64 for 4 096-sample blocks)."""
NEGLIGIBLE = 1e-20
"""Powers of the chunk transition below this (every entry) add nothing a float64 sum of unit-scale terms keeps."""
MAX_ANY = 2 ** 40
"""``max_chunks`` when the scan's powers become negligible: any block length works."""
SPARE = 2
"""Work columns after each chunk's drive in the buffers of :meth:`SecondOrderRows.advance` (the entering state)."""


@dataclass(frozen=True)
class SecondOrderRows:
    """The tables that advance the rows' recursions chunk by chunk (see the module docstring).

    Attributes
    ----------
    a1, a2 : (R,) arrays
        Recursion coefficients of each row.
    chunk : int
        Samples per chunk L.
    taps : (R, L + 2, L) array
        Per row, the transposed Toeplitz matrix of g (rows 0 … L−1: ``taps[r, j, i] = g[i−j]`` for i ≥ j), then
        p (row L) and q (row L + 1): a chunk's samples are ``[drive, v[−1], v[−2]] @ taps[r]``.
    end_taps : (R, L, 2) array
        ``taps[:, :L, [L−1, L−2]]``: a chunk's response from rest at its last and last-but-one sample.
    powers : (T, 4, R, 1) array
        M^(2^t), t = 0 … T−1, as its entries (m00, m01, m10, m11) per row; the scan stops at the first power
        whose entries are all below :data:`NEGLIGIBLE` (its terms and all later ones lie below rounding).
    max_chunks : int
        Chunks one :meth:`advance` may take (2^T, or any number once the powers become negligible).
    """

    a1: FloatArray
    a2: FloatArray
    chunk: int
    taps: FloatArray
    end_taps: FloatArray
    powers: FloatArray
    max_chunks: int

    @staticmethod
    def build(a1: FloatArray, a2: FloatArray, chunk: int = CHUNK, max_chunks: int = 4096) -> SecondOrderRows:
        """Tables for rows with coefficients ``a1``, ``a2`` (R,) of stable recursions (roots inside the unit
        circle), advancing up to ``max_chunks`` chunks a call.

        Raises
        ------
        ValueError
            When a recursion is not stable.
        """
        a1 = np.asarray(a1, float)
        a2 = np.asarray(a2, float)
        # v² − a1 v − a2 has its roots inside the unit circle (Jury): |a2| < 1 and |a1| < 1 − a2
        if not (np.all(np.abs(a2) < 1) and np.all(np.abs(a1) < 1 - a2)):
            raise ValueError("SecondOrderRows: every recursion must be stable")
        rows = a1.size
        g = np.zeros((rows, chunk + 1))
        g[:, 0] = 1.0
        g[:, 1] = a1
        for i in range(2, chunk + 1):
            g[:, i] = a1 * g[:, i - 1] + a2 * g[:, i - 2]
        taps = np.zeros((rows, chunk + SPARE, chunk))
        for j in range(chunk):
            taps[:, j, j:] = g[:, :chunk - j]
        taps[:, chunk] = g[:, 1:]  # p[i] = g[i+1]: response to v[−1]
        taps[:, chunk + 1] = a2[:, None] * g[:, :chunk]  # q[i] = a2 g[i]: response to v[−2]
        m = np.empty((rows, 2, 2))  # (v[L−1], v[L−2]) = M (v[−1], v[−2]) from rest
        m[:, 0, 0], m[:, 0, 1] = taps[:, chunk, chunk - 1], taps[:, chunk + 1, chunk - 1]
        m[:, 1, 0], m[:, 1, 1] = taps[:, chunk, chunk - 2], taps[:, chunk + 1, chunk - 2]
        steps = max(int(np.ceil(np.log2(max(max_chunks, 2)))), 1)
        kept: list[FloatArray] = []
        mp = m
        for _ in range(steps):
            if np.abs(mp).max() < NEGLIGIBLE:
                max_chunks = MAX_ANY
                break
            kept.append(mp.reshape(rows, 4).T[:, :, None])
            mp = mp @ mp
        else:
            max_chunks = 2 ** steps
        powers = np.array(kept).reshape(len(kept), 4, rows, 1)
        end = np.ascontiguousarray(taps[:, :chunk, [chunk - 1, chunk - 2]])
        return SecondOrderRows(a1=a1, a2=a2, chunk=chunk, taps=taps, end_taps=end, powers=powers,
                               max_chunks=max_chunks)

    @property
    def max_samples(self) -> int:
        """Samples one :meth:`advance` may take."""
        return self.max_chunks * self.chunk

    @property
    def rows(self) -> int:
        """Number of rows R."""
        return self.a1.size

    def chunks(self, samples: int) -> int:
        """Chunks that hold ``samples`` samples (the last one padded)."""
        return -(-samples // self.chunk)

    def advance(self, buf: FloatArray, state: FloatArray, samples: int, out: FloatArray | None = None,
                ) -> FloatArray:
        """Run every row over one block.

        Parameters
        ----------
        buf : (R, C, L + 2) array
            Each chunk's drive d in ``buf[:, c, :L]`` (C = :meth:`chunks` of ``samples``); what lies beyond
            ``samples`` is ignored but must be finite (a zero Toeplitz entry times a NaN is still a NaN).
            Columns L and L + 1 are work space, overwritten.
        state : (R, 2) array
            (v[−1], v[−2]) of every row before the block; updated in place to the last two samples of the block.
        samples : int
            Samples in the block (≥ 1).
        out : (R, C, L) array, optional
            Where to put the result.

        Returns
        -------
        (R, C, L) array
            v of every row: sample k of the block is ``[:, k // L, k % L]`` (padded samples beyond ``samples``
            hold values that mean nothing).
        """
        chunk = self.chunk
        nc = buf.shape[1]
        if nc > self.max_chunks:
            raise ValueError(f"advance: {nc} chunks, tables built for at most {self.max_chunks}")
        # entering states: scan[:, c] = (v[−1], v[−2]) before chunk c; scan[:, 0] is the block's state
        scan = np.empty((2, self.rows, nc))
        scan[:, :, 0] = state.T
        if nc > 1:
            ends = np.matmul(buf[:, :nc - 1, :chunk], self.end_taps)  # (R, C−1, 2) responses from rest
            scan[0, :, 1:] = ends[:, :, 0]
            scan[1, :, 1:] = ends[:, :, 1]
        step = 1
        for m00, m01, m10, m11 in self.powers:
            if step >= nc:
                break
            s0, s1 = scan[0, :, :-step], scan[1, :, :-step]
            add0 = m00 * s0 + m01 * s1
            add1 = m10 * s0 + m11 * s1
            scan[0, :, step:] += add0
            scan[1, :, step:] += add1
            step *= 2
        buf[:, :, chunk] = scan[0]
        buf[:, :, chunk + 1] = scan[1]
        res = np.matmul(buf, self.taps, out=out)
        last = samples - 1
        flat = res.reshape(self.rows, nc * chunk)
        state[:, 0] = flat[:, last]
        state[:, 1] = flat[:, last - 1] if last >= 1 else scan[0, :, 0]
        return res
