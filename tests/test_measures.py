"""Smooth-fit extents and modal amplitudes (warp_rbc/measures.py).

References: an ellipsoid x²/a² + y²/b² + z²/c² = 1 has extents 2a, 2b, 2c; orthonormality of
the real spherical harmonics (∫ Y Y' dΩ = δ); Legendre least squares recovers a field built
from known P_n.
"""

from __future__ import annotations

import numpy as np
import pytest

from warp_rbc.geometry import icosphere, signed_volume_um3
from warp_rbc.measures import (_trig_part, area_um2, fit_degree_for, fit_radius_sh, force_residual,
                               legendre_amplitudes, legendre_factors, real_sph_harm, smooth_extents_um,
                               volume_um3)


@pytest.mark.parametrize("level", [3, 5])
def test_ellipsoid_extents(level):
    # reference: extents of an ellipsoid with semi-axes (1.1, 1.0, 0.95)·ρ are 2× those
    rho = 3.554
    v = icosphere(rho, level).vertices_um * np.array([1.1, 1.0, 0.95]) + np.array([0.3, -0.2, 0.1])
    ext = smooth_extents_um(v)
    assert ext["major_axis_um"] == pytest.approx(2.2 * rho, rel=2e-6)
    assert ext["minor_axis_um"] == pytest.approx(2.0 * rho, rel=2e-6)
    assert ext["z_extent_um"] == pytest.approx(1.9 * rho, rel=2e-6)
    assert ext["major_axis_vertices_um"] == pytest.approx(2.2 * rho, rel=1e-12)


def test_smooth_fit_ignores_a_single_vertex_spike():
    # reference: docs/physics.md §8 — one displaced vertex is a mesh artifact, not a shape change
    s = icosphere(3.554, 4)
    v = s.vertices_um.copy()
    i = int(np.argmax(v[:, 0]))
    v[i, 0] += 0.3
    ext = smooth_extents_um(v)
    assert ext["major_axis_vertices_um"] == pytest.approx(7.108 + 0.3, rel=1e-12)
    assert abs(ext["major_axis_um"] - 7.108) < 0.03


def test_real_spherical_harmonics_are_orthonormal():
    # reference: ∫ Y_lm Y_l'm' dΩ = δ, by Gauss–Legendre × uniform-φ quadrature (exact to degree 12)
    xg, wg = np.polynomial.legendre.leggauss(20)
    phi = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    th, ph = np.meshgrid(np.arccos(xg), phi, indexing="ij")
    w = (wg[:, None] * np.full_like(phi, 2 * np.pi / 40)[None, :]).ravel()
    y = real_sph_harm(th.ravel(), ph.ravel(), 12)
    gram = (y * w[:, None]).T @ y
    assert np.abs(gram - np.eye(len(gram))).max() < 1e-12


def test_fit_degree_is_lowered_on_coarse_meshes():
    assert fit_degree_for(10 * 4 ** 3 + 2) == 12
    assert fit_degree_for(162) == 8


def test_legendre_amplitudes_recover_a_known_field():
    # reference: w(θ) = Σ a_n P_n(cos θ) radially, recovered by least squares
    s = icosphere(3.554, 4)
    X = s.vertices_um
    n_hat = X / np.linalg.norm(X, axis=1)[:, None]
    a_true = np.array([0.01, 0.0, -0.02, 0.005, 0.003])
    w = np.polynomial.legendre.legval(n_hat[:, 2], a_true)
    a = legendre_amplitudes(X, X + w[:, None] * n_hat, degree=6)
    assert np.allclose(a[:5], a_true, atol=1e-12)
    assert np.allclose(a[5:], 0, atol=1e-12)


def test_volume_area_residual_helpers():
    # reference: inscribed icosphere → 4πρ³/3 and 4πρ² from below, converging
    s = icosphere(2.0, 5)
    assert volume_um3(s.vertices_um, s.faces) == pytest.approx(4 / 3 * np.pi * 8, rel=2e-3)
    assert volume_um3(s.vertices_um, s.faces) == signed_volume_um3(s.vertices_um, s.faces)
    assert area_um2(s.vertices_um, s.faces) == pytest.approx(4 * np.pi * 4, rel=2e-3)
    f = np.zeros((5, 3))
    f[2] = [3.0, 4.0, 0.0]
    assert force_residual(f, 2.0, 0.5) == pytest.approx(5.0)


def full_grid_extents(center, coef, degree, n_theta=361, n_phi=720):
    """The extents of the fitted surface the plain way: every coordinate on the whole (θ, φ)
    grid (r = Σ_k c_k Θ_k(θ) Φ_k(φ), the real harmonics' two factors), each extreme refined by a
    parabola through its grid neighbours."""
    theta = np.linspace(0.0, np.pi, n_theta)
    phi = np.linspace(-np.pi, np.pi, n_phi, endpoint=False)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    r = (legendre_factors(theta, degree) * coef[None, :]) @ _trig_part(phi, degree).T
    out = []
    for g in (center[0] + r * np.sin(t) * np.cos(p), center[1] + r * np.sin(t) * np.sin(p),
              center[2] + r * np.cos(t)):
        ends = []
        for sign in (1.0, -1.0):
            h = sign * g
            i, j = np.unravel_index(np.argmax(h), h.shape)
            best, corr = h[i, j], 0.0
            pairs = [(h[i, (j - 1) % n_phi], h[i, (j + 1) % n_phi])]
            if 0 < i < n_theta - 1:
                pairs.append((h[i - 1, j], h[i + 1, j]))
            for a, b in pairs:
                if a - 2 * best + b < 0:
                    corr += -0.125 * (b - a) ** 2 / (a - 2 * best + b)
            ends.append(sign * (best + corr))
        out.append(ends[0] - ends[1])
    return np.array(out)


def test_smooth_extents_search_the_grid_as_a_full_evaluation_would():
    # measures evaluates the grid only around the coarse extremes: the same extents as the
    # whole grid, on tilted, bumped and axisymmetric shapes (the poles' rows among them)
    rng = np.random.default_rng(3)
    base = icosphere(3.5, 4).vertices_um
    shapes = [base * [1.1, 1.0, 0.9], base * [1.0, 1.0, 1.2]]
    for _ in range(6):
        v = base @ (np.eye(3) + 0.15 * rng.standard_normal((3, 3))).T
        u = v / np.linalg.norm(v, axis=1)[:, None]
        bumps = sum(0.1 * rng.standard_normal() * np.exp(-8 * (1 - u @ (d / np.linalg.norm(d))))
                    for d in rng.standard_normal((4, 3)))
        shapes.append(v * (1 + bumps)[:, None] + rng.standard_normal(3))
    for v in shapes:
        center, coef, degree, _ = fit_radius_sh(v)
        ext = smooth_extents_um(v)
        got = [ext["major_axis_um"], ext["minor_axis_um"], ext["z_extent_um"]]
        np.testing.assert_allclose(got, full_grid_extents(center, coef, degree), rtol=0, atol=1e-9)


def test_vertex_normals_and_areas_against_a_face_loop():
    # area-weighted normals and a third of each face's area, gathered by a plain loop over faces
    # (the independent reference); on a sphere the normals point out radially and the areas sum
    # to the mesh's area (the area weights are not exact on a sphere, unlike Max's: within 1.4° at level 3)
    from warp_rbc.geometry import face_normals_areas, vertex_normals_areas

    s = icosphere(3, 2.0)
    v = s.vertices_um * [1.3, 1.0, 0.8]
    normals, areas = vertex_normals_areas(v, s.faces)
    n_f, a_f = face_normals_areas(v, s.faces)
    ref_n, ref_a = np.zeros_like(v), np.zeros(len(v))
    for face, n, a in zip(s.faces, n_f, a_f):
        for i in face:
            ref_n[i] += a * n
            ref_a[i] += a / 3
    ref_n /= np.linalg.norm(ref_n, axis=1)[:, None]
    assert np.abs(normals - ref_n).max() < 1e-14 and np.abs(areas / ref_a - 1).max() < 1e-14
    sphere_n, sphere_a = vertex_normals_areas(s.vertices_um, s.faces)
    radial = s.vertices_um / np.linalg.norm(s.vertices_um, axis=1)[:, None]
    assert np.einsum("ij,ij->i", sphere_n, radial).min() > np.cos(np.radians(1.5))
    assert abs(sphere_a.sum() / face_normals_areas(s.vertices_um, s.faces)[1].sum() - 1) < 1e-14


def test_transverse_caliper_equals_every_vertex_projected():
    # reference: the widest projection over the 360 directions computed on every vertex (the
    # filtered point set of measures._widths must hold every extreme point: the same floats)
    from warp_rbc.measures import _widths, pull_diameters_um

    rng = np.random.default_rng(5)
    for k in range(6):
        v = icosphere(3.554, 4).vertices_um * (1.0 + 0.2 * rng.standard_normal(3)) + 0.02 * rng.standard_normal((2562, 3))
        axis = rng.standard_normal(3) if k % 2 else np.array([1.0, 0.0, 0.0])
        out = pull_diameters_um(v, axis)
        a = axis / np.linalg.norm(axis)
        e1 = np.cross(a, [0.0, 0.0, 1.0] if abs(a[2]) < 0.9 else [1.0, 0.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(a, e1)
        ang = np.linspace(0.0, np.pi, 360, endpoint=False)
        proj = v @ (np.cos(ang)[:, None] * e1 + np.sin(ang)[:, None] * e2).T
        width = proj.max(axis=0) - proj.min(axis=0)
        assert np.array_equal(_widths(v, e1, e2, ang), width)  # every direction, not only the widest
        assert out["transverse_diameter_um"] == np.max(width)


def test_trig_rows_match_cos_and_sin_to_degree_40():
    # reference: numpy's cos(mφ), sin(|m|φ) against the Chebyshev recurrences of measures._trig_part
    phi = np.random.default_rng(6).uniform(-np.pi, np.pi, 3000)
    m = np.array([mm for l in range(41) for mm in range(-l, l + 1)])
    ref = np.where(m[None, :] >= 0, np.cos(np.abs(m)[None, :] * phi[:, None]), np.sin(np.abs(m)[None, :] * phi[:, None]))
    assert np.abs(_trig_part(phi, 40) - ref).max() < 1e-12
