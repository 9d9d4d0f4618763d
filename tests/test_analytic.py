"""The analytic (membrane-theory) mode against the closed forms of docs/physics.md §5."""

import numpy as np
import pytest
from scipy.special import eval_legendre

from warp_rbc.analytic import degree_of_columns, sph_harm_with_gradient, sphere_response, stiffness_Pa_per_um
from warp_rbc.geometry import icosphere, vertex_normals_areas
from warp_rbc.measures import real_sph_harm

RHO, EH, NU = 3.0, 15.0, 0.5


def traction_forces(surface, traction):
    """Vertex forces (pN) of an outward traction (Pa) given at the vertices."""
    n, a = vertex_normals_areas(surface.vertices_um, surface.faces)
    return (traction * a)[:, None] * n


@pytest.fixture(scope="module")
def sphere():
    return icosphere(RHO, 5)


def test_guck_cos2_closed_form(sphere):
    # Guck's stretcher load σ0 cos²θ, free volume, no bending: w = ρ²σ0/(4Eh)[(5+ν)cos²θ − 1 − ν] and
    # u_θ = −(1+ν)ρ²σ0/(2Eh) cosθ sinθ (from u = (1+ν)ρ²/[Eh(n−1)(n+2)] ∇_Ω p_2, p_2 = ⅔σ0 P2).
    s0 = 0.05
    v = sphere.vertices_um
    ct = v[:, 2] / RHO
    r = sphere_response(v, traction_forces(sphere, s0 * ct**2), RHO, EH, NU, 0.0, volume_conserved=False, degree=12)
    w_ref = RHO**2 * s0 / (4 * EH) * ((5 + NU) * ct**2 - 1 - NU)
    assert np.abs(r.radial_um - w_ref).max() < 5e-3 * np.abs(w_ref).max()
    st = np.sqrt(1 - ct**2)
    ph = np.arctan2(v[:, 1], v[:, 0])
    e_theta = np.stack([ct * np.cos(ph), ct * np.sin(ph), -st], axis=1)
    u = r.vertices_um - v - r.radial_um[:, None] * v / RHO
    u_ref = -(1 + NU) * RHO**2 * s0 / (2 * EH) * ct * st
    assert np.abs(np.einsum("ij,ij->i", u, e_theta) - u_ref).max() < 5e-3 * np.abs(u_ref).max()


@pytest.mark.parametrize("n", [2, 3, 4, 6])
@pytest.mark.parametrize("kappa", [0.0, 0.2])
def test_legendre_degree_response_with_bending(sphere, n, kappa):
    # p = A P_n(cosθ), volume conserved: w = A P_n / [Eh(n−1)(n+2)/(ρ²(n²+n−1+ν)) + κ(n−1)²(n+2)²/ρ⁴]
    amp = 0.02
    ct = sphere.vertices_um[:, 2] / RHO
    r = sphere_response(sphere.vertices_um, traction_forces(sphere, amp * eval_legendre(n, ct)), RHO, EH, NU,
                        kappa, volume_conserved=True, degree=12)
    k = EH * (n - 1) * (n + 2) / (RHO**2 * (n**2 + n - 1 + NU)) + kappa * (n - 1) ** 2 * (n + 2) ** 2 / RHO**4
    w_ref = amp * eval_legendre(n, ct) / k
    assert np.abs(r.radial_um - w_ref).max() < 1e-2 * np.abs(w_ref).max()


def test_uniform_pressure_cancelled_by_conserved_volume(sphere):
    # n = 0: w = (1−ν)ρ²p/(2Eh) with the volume free; 0 with it conserved (interior pressure).
    p = 0.01
    f = traction_forces(sphere, np.full(sphere.n_vertices, p))
    free = sphere_response(sphere.vertices_um, f, RHO, EH, NU, 0.0, volume_conserved=False, degree=8)
    held = sphere_response(sphere.vertices_um, f, RHO, EH, NU, 0.0, volume_conserved=True, degree=8)
    assert free.radial_um.mean() == pytest.approx((1 - NU) * RHO**2 * p / (2 * EH), rel=2e-3)
    assert np.abs(held.radial_um).max() < 1e-3 * free.radial_um.mean()


def test_net_force_degree_removed(sphere):
    # n = 1 is a net force, balanced by the constraints: a uniform body force gives no displacement.
    _, area = vertex_normals_areas(sphere.vertices_um, sphere.faces)
    body = 0.01 * area[:, None] * np.array([0.0, 0.0, 1.0])  # a uniform force per area, Pa
    r = sphere_response(sphere.vertices_um, body, RHO, EH, NU, 0.2, volume_conserved=True, degree=8)
    ct = sphere.vertices_um[:, 2] / RHO
    p2 = sphere_response(sphere.vertices_um, traction_forces(sphere, 0.01 * eval_legendre(2, ct)), RHO, EH, NU, 0.2,
                         volume_conserved=True, degree=8)
    assert np.abs(r.radial_um).max() < 1e-3 * np.abs(p2.radial_um).max()


def test_basis_matches_measures_and_gradient_is_tangent():
    # the same columns as measures.real_sph_harm; ∇_Ω Y ⟂ r̂; ∫|∇_Ω Y|² dΩ = n(n+1) (orthonormal Y)
    s = icosphere(1.0, 5)
    unit = s.vertices_um
    y, g = sph_harm_with_gradient(unit, 6)
    theta = np.arccos(np.clip(unit[:, 2], -1, 1))
    phi = np.arctan2(unit[:, 1], unit[:, 0])
    assert np.allclose(y, real_sph_harm(theta, phi, 6), atol=1e-12)
    assert np.abs(np.einsum("vkc,vc->vk", g, unit)).max() < 1e-6
    _, area = vertex_normals_areas(s.vertices_um, s.faces)
    energy = np.einsum("vkc,vkc,v->k", g, g, area)
    n = degree_of_columns(6)
    assert np.allclose(energy, n * (n + 1), rtol=5e-3, atol=1e-3)


def test_stiffness_of_degree_two_paper_cell():
    # docs/physics.md §5: bending relative to membrane stiffness for the paper's cell (Eh 15.99, ρ 3.554,
    # κ 0.2, ν 0.5) is 2 %, 35 % and 164 % at n = 2, 4, 6.
    m, b = stiffness_Pa_per_um(np.array([2, 4, 6]), 3.554, 15.99, 0.5, 0.2)
    assert list(np.round(100 * b / m)) == [2, 35, 164]


def test_legendre_factors_against_scipy():
    # the recurrences of measures._legendre_rows against scipy's normalized associated Legendre
    # functions (Condon–Shortley phase) and their derivative, poles and random angles, degree 40
    from scipy.special import assoc_legendre_p_all

    from warp_rbc.measures import _lm, legendre_factors

    degree = 40
    theta = np.concatenate([np.random.default_rng(3).uniform(0.0, np.pi, 500), [0.0, np.pi, 1e-7, np.pi - 1e-7]])
    y, dy = legendre_factors(theta, degree, derivative=True)
    z = np.clip(np.cos(theta), -1.0 + 1e-15, 1.0 - 1e-15)
    p = assoc_legendre_p_all(degree, degree, z, norm=True, diff_n=1)
    l, m = _lm(degree)
    scale = np.where(m == 0, 1.0, np.sqrt(2.0) * (-1.0) ** np.abs(m)) / np.sqrt(2.0 * np.pi)
    ref_y = (p[0][l, np.abs(m)] * scale[:, None]).T
    ref_dy = (-p[1][l, np.abs(m)] * np.sqrt(1.0 - z * z)[None, :] * scale[:, None]).T
    assert np.abs(y - ref_y).max() < 1e-12 * np.abs(ref_y).max()
    assert np.abs(dy - ref_dy).max() < 1e-12 * np.abs(ref_dy).max()
