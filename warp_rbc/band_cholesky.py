"""Cholesky factor of a sparse symmetric positive definite matrix in a bandwidth-reducing order,
held as dense blocks: the viscous step's operator (warp_rbc.viscous) couples each vertex to its
2-ring only, so after the reverse Cuthill–McKee ordering its bandwidth b is small (503 of 7 674
unknowns at level 4) and the matrix is block tridiagonal in blocks of size b. Block Cholesky
(Golub & Van Loan, *Matrix Computations*, §4.5) on those blocks runs as dense BLAS-3 products:

    S₀ = A₀₀;  L_i = chol(S_i),  M_i = A_{i+1,i} L_i⁻ᵀ,  S_{i+1} = A_{i+1,i+1} − M_i M_iᵀ,

and a solve is two sweeps of dense products with the diagonal blocks' inverses L_i⁻¹ (held
explicitly: a product reads them faster than a triangular solve does):

    y_i = L_i⁻¹ (b_i − M_{i−1} y_{i−1}),   x_i = L_i⁻ᵀ (y_i − M_iᵀ x_{i+1}).

Both kinds of block are triangular — L_i⁻¹ lower; M_i upper, as A_{i+1,i} is when the block is
at least b wide (a row of block i+1 reaches b columns back) and L_i⁻ᵀ is — so each is held as
PANELS column panels, each cut to its rows that hold a non-zero: a sweep reads about
(PANELS + 1)/(2 PANELS) of the full blocks (a solve is bound by the bytes it reads), the zeros
left out are exact, and the products are the same up to the order of the sums.

The factor is computed in float64; ``dtype`` float32 keeps a float32 copy of it for the solves
(half the memory a sweep reads), for use as a preconditioner.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sl
import scipy.sparse as sp
from scipy.sparse.csgraph import reverse_cuthill_mckee

#: smallest block (a narrower band is grouped into blocks this wide: fewer, larger products)
MIN_BLOCK = 64
#: column panels each block is held in (its all-zero rows left out of each): 4 reads 5/8 of a
#: triangular block, in 4 products
PANELS = 4
#: right-hand sides fewer than this are solved one by one: BLAS's products with 2 or 3 columns
#: are slower than as many matrix-vector products (level 4, float32: one column 1.7–1.9 ms, two
#: 5.0 ms together against 3.6–3.9 ms apart, three 6.4 against 5.6 ms, four together 5.6 ms)
NARROW_COLUMNS = 4


def bandwidth(a: sp.spmatrix, order: np.ndarray) -> int:
    """max |i − j| over the non-zeros of ``a`` in the order ``order``."""
    c = a.tocoo()
    inv = np.empty_like(order)
    inv[order] = np.arange(len(order))
    return int(np.max(np.abs(inv[c.row] - inv[c.col]))) if c.nnz else 0


def band_order(a: sp.spmatrix) -> np.ndarray:
    """The reverse Cuthill–McKee order of the symmetric pattern of ``a``."""
    return reverse_cuthill_mckee(sp.csr_matrix(a), symmetric_mode=True).astype(np.int64)


class BandCholesky:
    """A = L Lᵀ of the sparse SPD matrix ``a`` (n × n) in the order ``order`` (default: reverse
    Cuthill–McKee); :meth:`solve` gives A⁻¹ b for one column or several. A matrix that is not
    positive definite raises numpy.linalg.LinAlgError naming the block."""

    def __init__(self, a: sp.spmatrix, order: np.ndarray | None = None, dtype=np.float64):
        a = sp.csr_matrix(a, dtype=np.float64)
        n = a.shape[0]
        self.order = band_order(a) if order is None else np.asarray(order, dtype=np.int64)
        self.bandwidth = bandwidth(a, self.order)
        block = min(n, max(self.bandwidth, MIN_BLOCK))
        self.starts = np.append(np.arange(0, n, block), n)
        ap = a[self.order][:, self.order].tocsr()
        s = self.starts
        nb = len(s) - 1
        self._inv, self._below = [], []  # L_i⁻¹ and M_i = L_{i+1,i}, as column panels (_panels)
        schur = ap[s[0]:s[1], s[0]:s[1]].toarray()
        for i in range(nb):
            try:
                low = sl.cholesky(schur, lower=True, check_finite=False)
            except np.linalg.LinAlgError as exc:
                raise np.linalg.LinAlgError(f"the matrix is not positive definite (block {i} of {nb}): {exc}") from None
            inv, info = sl.lapack.dtrtri(low, lower=1)
            if info != 0:
                raise np.linalg.LinAlgError(f"singular Cholesky block {i} of {nb}")
            inv = np.tril(inv)
            self._inv.append(_panels(inv.astype(dtype)))
            if i + 1 < nb:
                m = np.asarray(ap[s[i + 1]:s[i + 2], s[i]:s[i + 1]] @ inv.T)  # the sparse block times L_i⁻ᵀ
                self._below.append(_panels(m.astype(dtype)))
                schur = ap[s[i + 1]:s[i + 2], s[i + 1]:s[i + 2]].toarray() - m @ m.T
        self.dtype = np.dtype(dtype)
        self.shape = (n, n)
        #: entries held (the blocks), for the memory it takes
        self.stored = int(sum(p.size for blk in self._inv + self._below for *_, p in blk))

    def solve(self, b: np.ndarray) -> np.ndarray:
        """A⁻¹ b (float64, the shape of ``b``: (n,) or (n, k)); fewer than NARROW_COLUMNS columns
        one by one."""
        if np.ndim(b) == 2 and np.shape(b)[1] < NARROW_COLUMNS:
            return np.column_stack([self.solve(b[:, j]) for j in range(np.shape(b)[1])])
        s, inv, below = self.starts, self._inv, self._below
        y = np.asarray(b, dtype=np.float64)[self.order].astype(self.dtype)
        for i in range(len(inv)):  # y_i = L_i⁻¹ (b_i − M_{i−1} y_{i−1})
            r = y[s[i]:s[i + 1]]
            if i > 0:
                prev = y[s[i - 1]:s[i]]
                for c0, c1, r0, r1, p in below[i - 1]:
                    r[r0:r1] -= p @ prev[c0:c1]
            out = np.zeros_like(r)
            for c0, c1, r0, r1, p in inv[i]:
                out[r0:r1] += p @ r[c0:c1]
            r[...] = out
        for i in reversed(range(len(inv))):  # x_i = L_i⁻ᵀ (y_i − M_iᵀ x_{i+1})
            r = y[s[i]:s[i + 1]]
            if i + 1 < len(inv):
                nxt = y[s[i + 1]:s[i + 2]]
                for c0, c1, r0, r1, p in below[i]:
                    r[c0:c1] -= p.T @ nxt[r0:r1]
            out = np.empty_like(r)
            for c0, c1, r0, r1, p in inv[i]:
                out[c0:c1] = p.T @ r[r0:r1]
            r[...] = out
        x = np.empty(y.shape, dtype=np.float64)
        x[self.order] = y
        return x


def _panels(block: np.ndarray, count: int | None = None) -> list[tuple[int, int, int, int, np.ndarray]]:
    """``block`` as ``count`` (default PANELS) column panels (c0, c1, r0, r1, block[r0:r1, c0:c1]),
    [r0, r1) the rows of the panel that hold a non-zero (an all-zero panel keeps one row)."""
    edges = np.unique(np.linspace(0, block.shape[1], (count or PANELS) + 1).round().astype(int))
    out = []
    for c0, c1 in zip(edges[:-1], edges[1:]):
        rows = np.flatnonzero(np.any(block[:, c0:c1] != 0, axis=1))
        r0, r1 = (int(rows[0]), int(rows[-1]) + 1) if rows.size else (0, 1)
        out.append((int(c0), int(c1), r0, r1, np.ascontiguousarray(block[r0:r1, c0:c1])))
    return out
