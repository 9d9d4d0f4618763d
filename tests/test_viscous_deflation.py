"""The orthonormal basis of the viscous solve's deflation space (warp_rbc.viscous.orthonormal_columns).

Reference: Householder QR (LAPACK, numpy.linalg.qr) of the unit-normalised columns, with its
rule for a dependent column (|diagonal of R| ≤ 1e-10 of the largest: dropped). The basis must
span what that one spans (equal orthogonal projectors) and be orthonormal to round-off.
"""

from __future__ import annotations

import numpy as np
import pytest

from warp_rbc import viscous
from warp_rbc.viscous import DEPENDENT_COLUMN, orthonormal_columns


def _householder(R):
    q, tri = np.linalg.qr(R / np.maximum(np.linalg.norm(R, axis=0), 1e-300))
    d = np.abs(np.diag(tri))
    return q[:, d > DEPENDENT_COLUMN * d.max()]


def _columns(n=3000, k=14, seed=0):
    """Six rigid-motion-like columns (translations, rotations of points on a sphere) and eight
    smooth fields of very different norms, as in the solve."""
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((n, 3))
    x /= np.linalg.norm(x, axis=1)[:, None]
    modes = []
    for d in range(3):
        t = np.zeros((n, 3))
        t[:, d] = 1.0
        modes.append(t.ravel())
        modes.append(np.cross(np.eye(3)[d], x).ravel())
    other = [(10.0 ** rng.uniform(-6, 3)) * np.sin((j + 1) * x + rng.uniform(0, 3)).ravel() for j in range(k - 6)]
    return np.column_stack(modes + other)


def _check_same_span(Q, ref):
    assert Q.shape == ref.shape
    assert np.abs(Q.T @ Q - np.eye(Q.shape[1])).max() < 1e-13
    probe = np.random.default_rng(5).standard_normal((Q.shape[0], 4))
    assert np.abs(Q @ (Q.T @ probe) - ref @ (ref.T @ probe)).max() < 1e-12 * np.abs(probe).max()


def test_independent_columns_take_the_gram_path_and_span_what_householder_spans(monkeypatch):
    R = _columns()
    ref = _householder(R)

    def no_qr(*args, **kwargs):
        raise AssertionError("Householder QR was called for well-conditioned columns")

    monkeypatch.setattr(viscous.np.linalg, "qr", no_qr)
    _check_same_span(orthonormal_columns(R), ref)


@pytest.mark.parametrize("share", [0.0, 1e-13, 1e-9, 1e-4])
def test_a_nearly_dependent_column_is_kept_or_dropped_as_householder_does(share):
    """A recycled solution in the span (share 0), a hair off it (1e-13: dropped), off it but too
    ill-conditioned for a Gram matrix (1e-9: kept, by the Householder fallback) and clearly off
    it (1e-4: kept, on the Gram path)."""
    R = _columns()
    extra = R[:, :9] @ np.linspace(1.0, 2.0, 9)
    extra += share * np.linalg.norm(extra) * np.sin(7.0 * np.arange(len(extra)) / len(extra) + 0.3)
    R = np.column_stack([R[:, :9], extra, R[:, 9:]])
    ref = _householder(R)
    assert ref.shape[1] == (R.shape[1] - 1 if share < 1e-10 else R.shape[1])
    _check_same_span(orthonormal_columns(R), ref)

