"""The block Cholesky factor of the viscous step's operator (warp_rbc.band_cholesky).

Reference: a dense solve (LAPACK, numpy.linalg.solve) of the same symmetric positive definite
matrix; a matrix with a negative eigenvalue has no Cholesky factor.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from warp_rbc.band_cholesky import MIN_BLOCK, BandCholesky, band_order, bandwidth
from warp_rbc.build import build_terms
from warp_rbc.geometry import icosphere
from warp_rbc.model import Model
from warp_rbc.scene import MembraneSpec
from warp_rbc.viscous import MIRRORED_TERMS, StrainRates


def _operator(level=2):
    """τK_v + Γ of a bent, stretched sphere (the step's operator, pN·s/µm), scattered rows."""
    m = Model.build(icosphere(3.554, level), MembraneSpec(bending_modulus_pN_um=0.2, viscosity_pN_s_per_um=0.7))
    rates = StrainRates(m, [t for t in build_terms(m) if isinstance(t, MIRRORED_TERMS)])
    x = m.rest_vertices_um * np.array([1.2, 0.9, 1.0])
    a = 0.12 * rates.stiffness(x) + sp.diags(np.full(3 * m.n_vertices, 1e-4))
    p = np.random.default_rng(0).permutation(a.shape[0])  # the mesh's numbering scattered
    return a.tocsr()[p][:, p]


@pytest.mark.parametrize("dtype,tol", [(np.float64, 1e-10), (np.float32, 1e-3)])
def test_the_band_factor_solves_like_a_dense_solve(dtype, tol):
    a = _operator()
    order = band_order(a)
    assert bandwidth(a, order) < 0.5 * bandwidth(a, np.arange(a.shape[0]))  # the order narrows the band
    f = BandCholesky(a, order, dtype)
    assert len(f.starts) > 2  # several blocks: the block recursion is exercised
    b = np.random.default_rng(1).standard_normal((a.shape[0], 2))
    ref = np.linalg.solve(a.toarray(), b)
    x = f.solve(b)
    assert x.dtype == np.float64 and x.shape == b.shape
    assert np.abs(x - ref).max() < tol * np.abs(ref).max()
    assert np.abs(f.solve(b[:, 0]) - ref[:, 0]).max() < tol * np.abs(ref).max()  # one column alike


def test_a_matrix_that_is_not_positive_definite_is_refused():
    a = _operator().tolil()
    a[5, 5] = -1.0
    with pytest.raises(np.linalg.LinAlgError, match="not positive definite"):
        BandCholesky(a.tocsr())


def test_the_panels_hold_every_non_zero_and_the_triangles_half():
    """The column panels of a lower-triangular block, an upper-triangular one and an upper
    trapezoid (the last block row), reassembled, are the block exactly; a triangle's panels hold
    (PANELS + 1)/(2 PANELS) of it, to a row per panel."""
    from warp_rbc.band_cholesky import PANELS, _panels

    rng = np.random.default_rng(2)
    n = 200
    for block in (np.tril(rng.standard_normal((n, n))), np.triu(rng.standard_normal((n, n))),
                  np.triu(rng.standard_normal((70, n)))):
        full = np.zeros_like(block)
        held = 0
        for c0, c1, r0, r1, p in _panels(block):
            full[r0:r1, c0:c1] = p
            held += p.size
        assert np.array_equal(full, block)
        if block.shape[0] == n:
            assert held <= (PANELS + 1) / (2 * PANELS) * n * n + PANELS * n


def test_several_columns_and_blocks_wider_than_the_band():
    """Three right-hand sides (solved one by one, fewer than NARROW_COLUMNS) and five (together),
    on the operator and on a pentadiagonal matrix (band 2, blocks of MIN_BLOCK: the coupling
    blocks mostly zero rows), against the dense solve."""
    n = 300
    five = sp.diags([np.full(n - 2, -0.5), np.full(n - 1, -1.0), np.full(n, 4.0), np.full(n - 1, -1.0),
                     np.full(n - 2, -0.5)], [-2, -1, 0, 1, 2]).tocsr()
    for operator, blocks in ((five, -(-n // MIN_BLOCK)), (_operator(), None)):
        f = BandCholesky(operator)
        if blocks is not None:
            assert f.bandwidth == 2 and len(f.starts) - 1 == blocks
        for k in (3, 5):
            b = np.random.default_rng(3).standard_normal((operator.shape[0], k))
            ref = np.linalg.solve(operator.toarray(), b)
            assert np.abs(f.solve(b) - ref).max() < 1e-10 * np.abs(ref).max()
