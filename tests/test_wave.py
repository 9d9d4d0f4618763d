"""Wave optics (GLMT) on a sphere against independent physics: miepython's plane-wave Mie theory,
the radiation force on a dipole computed from a direct angular-spectrum integral of the focus,
the boundary conditions, momentum conservation (surface traction against the far field), the
power of the beam, convergence, and the ray model on the shipped scenes."""

import miepython
import numpy as np
import pytest

import warp_rbc
from warp_rbc import mie, wave
from warp_rbc.errors import SceneError
from warp_rbc.geometry import face_normals_areas, icosphere, surface_of_cell
from warp_rbc.optics import OpticalTracer
from warp_rbc.scene import BeamSpec, OpticsSpec

N1, N2, RHO = 1.335, 1.378, 3.554  # the paper's buffer, cytosol, cell radius (µm)
C, EPS0 = 299_792_458.0, 8.8541878128e-12
SCENE = "scenes/paper_dual_trap_normal.toml"


def beam(focus=(0.0, 0.0, 0.0), pol="x", NA=1.25, fill=1.0, mapping="sine", power=89.0, direction=(0.0, 0.0, 1.0)):
    return BeamSpec(focus_um=tuple(focus), direction=tuple(direction), power_mW=power, NA=NA, fill_factor=fill,
                    aperture_mapping=mapping, polarization=pol)


def expand(sph, b, center=(0.0, 0.0, 0.0), quadrature=None):
    (share, p), = wave.polarization_components(b.polarization)
    return wave.beam_shape_coefficients(b, sph.n_medium, center, sph.n_max, p, share * b.power_mW, quadrature)


def go_plane_wave_qpr(m: float) -> float:
    """Geometric-optics Q_pr of a sphere in a plane wave: Ashkin's single-ray Q_s (s and p averaged)
    integrated over the impact parameter, Q_pr = ∫ 2 sin θ cos θ Q_s dθ (independent of the tracer)."""
    th = np.linspace(0.0, np.pi / 2, 400001)[1:-1]
    r = np.arcsin(np.sin(th) / m)
    ci, ct = np.cos(th), np.cos(r)
    q = 0.0
    for R in (((ci - m * ct) / (ci + m * ct)) ** 2, ((m * ci - ct) / (m * ci + ct)) ** 2):
        T = 1 - R
        q = q + 0.5 * (1 + R * np.cos(2 * th) - T**2 * (np.cos(2 * th - 2 * r) + R * np.cos(2 * th))
                       / (1 + R**2 + 2 * R * np.cos(2 * r)))
    return float(np.trapezoid(2 * np.sin(th) * np.cos(th) * q, th))


# ------------------------------------------------------------------------------ Mie limits


@pytest.mark.parametrize("x, n_cell", [(1.0, 1.378), (10.0, 1.378), (28.0, 1.378), (60.0, 1.378), (12.0, 1.6),
                                       (15.0, 1.2)])
def test_plane_wave_force_matches_miepython(x, n_cell):
    # Q_pr = F c / (n1 I π a²) of a plane wave, from the far-field momentum flux, vs miepython's Q_ext − g Q_sca
    radius = x / (2 * np.pi * N1 / 1.064)
    sph = wave.SphereWave(radius, N1, n_cell, 1064.0)
    a, b = wave.plane_wave_coefficients([0, 0, 1], [1.0, 0.0, 0.0], sph.n_max)
    force = sph.far_field_force_pN(a, b) * 1e-12
    intensity = 0.5 * C * EPS0 * N1
    q_pr = force[2] * C / (N1 * intensity * np.pi * (radius * 1e-6) ** 2)
    q_ext, q_sca, _, g = miepython.efficiencies(n_cell, 2 * radius, 1.064, n_env=N1)
    assert abs(q_pr - (q_ext - g * q_sca)) <= 1e-4 * (q_ext - g * q_sca)
    assert np.hypot(force[0], force[1]) < 1e-9 * force[2]


def test_narrow_beam_tends_to_the_plane_wave():
    # NA → 0: a sphere (x = 10) at the focus of a 1e-3 NA beam (waist ≈ 200 µm) sees a plane wave of the
    # focal intensity; the focal field is ∫ A ê dΩ, computed here from the aperture law directly
    sph = wave.SphereWave(10 / (2 * np.pi * N1 / 1.064), N1, N2, 1064.0)
    b = beam(NA=1e-3, fill="uniform")
    a_nm, b_nm = expand(sph, b)
    force = sph.far_field_force_pN(a_nm, b_nm)[2] * 1e-12
    theta_max = np.arcsin(1e-3 / N1)
    th = np.linspace(0, theta_max, 20001)
    # uniform aperture, sine mapping: dP/dΩ = P cos θ / (π sin²θ_max)
    amp = np.sqrt(89e-3 * np.cos(th) / (np.pi * np.sin(theta_max) ** 2) * 2 * (2 * np.pi * N1 / 1.064e-6) ** 2
                  / (C * EPS0 * N1 * (2 * np.pi) ** 2))
    e_x = np.pi * np.trapezoid(amp * (1 + np.cos(th)) * np.sin(th), th)  # x̂ part of ∫ A ê dΩ for x̂ input
    intensity = 0.5 * C * EPS0 * N1 * e_x**2
    q_pr = force * C / (N1 * intensity * np.pi * (sph.radius_um * 1e-6) ** 2)
    q_ext, q_sca, _, g = miepython.efficiencies(N2, 2 * sph.radius_um, 1.064, n_env=N1)
    assert abs(q_pr / (q_ext - g * q_sca) - 1) < 1e-4


def test_dipole_limit_in_the_focus():
    # x = 0.1 at the focus of the NA 1.25 beam: F = (ε_m/2) Re[α E_j ∂_z E_j*] with α = 4πa³(m²−1)/(m²+2),
    # radiation-corrected, and E, ∂_z E at the focus from a direct angular-spectrum integral (x̂ input)
    k = 2 * np.pi * N1 / 1.064e-6
    radius = 0.1 / k
    sph = wave.SphereWave(radius * 1e6, N1, N2, 1064.0)
    b = beam()
    f_wave = sph.far_field_force_pN(*expand(sph, b))[2] * 1e-12
    theta_max = np.arcsin(1.25 / N1)
    xg, wg = np.polynomial.legendre.leggauss(400)
    th = 0.5 * theta_max * (xg + 1)
    w = 0.5 * theta_max * wg * np.sin(th)
    s = N1 * np.sin(th) / 1.25
    dp = np.exp(-2 * s**2) * (N1 / 1.25) ** 2 * np.cos(th) / (2 * np.pi * 0.25 * (1 - np.exp(-2.0)))
    amp = np.sqrt(dp * 89e-3 * 2 * k**2 / (C * EPS0 * N1 * (2 * np.pi) ** 2))
    phi = 2 * np.pi * np.arange(64) / 64
    T, P = np.meshgrid(th, phi, indexing="ij")
    A = np.broadcast_to(amp[:, None], T.shape)
    W = np.broadcast_to(w[:, None], T.shape) * (2 * np.pi / 64)
    e_theta = np.stack([np.cos(T) * np.cos(P), np.cos(T) * np.sin(P), -np.sin(T)], -1)
    e_phi = np.stack([-np.sin(P), np.cos(P), np.zeros_like(P)], -1)
    efield = np.cos(P)[..., None] * e_theta - np.sin(P)[..., None] * e_phi
    E = np.einsum("ij,ijc->c", W * A, efield)
    dzE = np.einsum("ij,ijc->c", W * A * 1j * k * np.cos(T), efield)
    m2 = (N2 / N1) ** 2
    alpha0 = 4 * np.pi * radius**3 * (m2 - 1) / (m2 + 2)
    alpha = alpha0 / (1 - 1j * k**3 * alpha0 / (6 * np.pi))
    f_dipole = 0.5 * EPS0 * N1**2 * np.real(alpha * np.sum(E * np.conj(dzE)))
    assert abs(f_wave / f_dipole - 1) < 0.01


# ------------------------------------------------------------------- fields and conservation


def test_boundary_conditions_and_stress_jump():
    # inside (internal coefficients) vs outside fields at r = a: E_t continuous, n1² E_r,out = n2² E_r,in;
    # and σ equals T_rr(out) − T_rr(in) of the electric Maxwell stress built from both sides (H is
    # continuous, so its part cancels)
    sph = wave.SphereWave(RHO, N1, N2, 1064.0)
    a, b = expand(sph, beam(focus=(1.0, -0.5, 2.0), pol="circular"))
    rng = np.random.default_rng(3)
    th, ph = np.arccos(rng.uniform(-1, 1, 300)), rng.uniform(0, 2 * np.pi, 300)
    out = sph.surface_field(a, b, th, ph)
    inn = sph.internal_field(a, b, th, ph)
    scale = max(abs(c).max() for c in out)
    assert max(abs(out[1] - inn[1]).max(), abs(out[2] - inn[2]).max()) < 1e-9 * scale
    assert abs(N1**2 * out[0] - N2**2 * inn[0]).max() < 1e-9 * N1**2 * scale

    def t_rr(n, f):
        return 0.25 * EPS0 * n**2 * (abs(f[0]) ** 2 - abs(f[1]) ** 2 - abs(f[2]) ** 2)

    jump = t_rr(N1, out) - t_rr(N2, inn)
    sigma = sph.traction_Pa(a, b, th, ph)
    assert abs(sigma - jump).max() < 1e-9 * abs(sigma).max()
    assert sigma.min() > 0  # n2 > n1: the surface is pulled outward everywhere


@pytest.mark.parametrize("rule", ["midpoint", "gauss"])
def test_incident_field_matches_direct_angular_spectrum(rule):
    # the expansion's incident field at points on the sphere vs the sum of plane waves over the ray
    # model's own rays (its aperture grid, powers and E-fields: an independent quadrature of the
    # angular spectrum, A_i ΔΩ_i = sqrt(P_i ΔΩ_i · 2k²/(c ε0 n1 (2π)²))); the difference falls as
    # 1/N_rays on the midpoint rings, and is at the expansion's own truncation level already at 50 000
    # rays on the Gauss–Legendre rings
    from warp_rbc.beams import beam_rays

    sph = wave.SphereWave(RHO, N1, N2, 1064.0)
    k = 2 * np.pi * N1 / 1.064  # 1/µm
    rng = np.random.default_rng(5)
    th, ph = np.arccos(rng.uniform(-1, 1, 12)), rng.uniform(0, 2 * np.pi, 12)
    r_hat, t_hat, p_hat = mie.spherical_basis(th, ph)
    errors = []
    for n_rays in (50_000, 200_000):
        b = BeamSpec(focus_um=(0.8, 0.3, -1.2), power_mW=89.0, NA=1.25, fill_factor=1.0, aperture_mapping="sine",
                     polarization="y", rays=n_rays, aperture_rule=rule)
        rays = beam_rays(b, N1, 10.0)
        th_i = np.arccos(np.clip(rays.directions[:, 2], -1, 1))
        d_omega = rays.power_mW * 1e-3 / (wave.power_per_solid_angle(th_i, 1.25, N1, 1.0, "sine") * 89e-3)
        coef = np.sqrt(rays.power_mW * 1e-3 * d_omega * 2 * (k * 1e6) ** 2 / (C * EPS0 * N1 * (2 * np.pi) ** 2))
        phase = np.exp(1j * k * (RHO * r_hat - np.asarray(b.focus_um)) @ rays.directions.T)
        direct = (phase * coef) @ rays.efields
        er, et, ep = sph.surface_field(*expand(sph, b), th, ph, incident_only=True)
        expanded = er[:, None] * r_hat + et[:, None] * t_hat + ep[:, None] * p_hat
        errors.append(abs(expanded - direct).max() / abs(direct).max())
    if rule == "midpoint":
        assert errors[1] < 0.35 * errors[0] and errors[1] < 1e-2
    else:
        assert max(errors) < 1e-6


def test_aperture_law_matches_the_ray_powers():
    # the wave beam's power per solid angle is the ray model's: the power of each ring of rays (its
    # equal-area aperture cells, s from √(j/n_r) to √((j+1)/n_r)) against the law integrated over the
    # ring's θ range, for each mapping and fill (exact: e^{−2u/f²} over a ring of equal width in u = s² is
    # its centre value times one factor common to all rings)
    from warp_rbc.beams import aperture_grid, beam_rays, convergence_angle

    for fill, mapping in ((1.0, "sine"), ("uniform", "tangent"), (0.7, "tangent"), ("uniform", "sine")):
        b = BeamSpec(power_mW=1.0, NA=1.25, fill_factor=fill, aperture_mapping=mapping, rays=20_000,
                     aperture_rule="midpoint")
        rays = beam_rays(b, N1, 10.0)
        s_ray = aperture_grid(b.rays, rule="midpoint")[0]
        n_r = len(np.unique(s_ray))
        ring = np.floor(s_ray**2 * n_r).astype(int)
        ray_power = np.bincount(ring, weights=rays.power_mW, minlength=n_r)
        edges = convergence_angle(np.sqrt(np.arange(n_r + 1) / n_r), 1.25, N1, mapping)
        xg, wg = np.polynomial.legendre.leggauss(20)
        t = edges[:-1, None] + (edges[1:] - edges[:-1])[:, None] * (xg + 1) / 2
        law = np.pi * (edges[1:] - edges[:-1]) * np.sum(
            wg * np.sin(t) * wave.power_per_solid_angle(t, 1.25, N1, fill, mapping), axis=1)
        assert np.allclose(ray_power, law, rtol=1e-9, atol=0)
        assert abs(law.sum() - 1) < 1e-12
        # the Gauss–Legendre rings: the moments Σ P_i cos^j θ_i of the rays against the law's
        # ∫ cos^j θ dP over the aperture's θ range (smooth integrands: the rule is exact to round-off)
        rays = beam_rays(BeamSpec(power_mW=1.0, NA=1.25, fill_factor=fill, aperture_mapping=mapping, rays=5000), N1, 10.0)
        t_max = convergence_angle(np.ones(1), 1.25, N1, mapping)[0]
        xg, wg = np.polynomial.legendre.leggauss(200)
        t = 0.5 * t_max * (xg + 1)
        dp = 0.5 * t_max * wg * 2 * np.pi * np.sin(t) * wave.power_per_solid_angle(t, 1.25, N1, fill, mapping)
        for j in range(4):
            assert abs(np.sum(rays.power_mW * rays.directions[:, 2] ** j) - np.sum(dp * np.cos(t) ** j)) < 1e-9


def test_power_of_the_beam():
    # the far-field power carried in equals the power carried out (lossless sphere) and, for a smooth
    # aperture (fill 0.4: the rim at e^{-12.5}), the beam's power once the expansion holds the focus;
    # a hard-edged aperture's side lobes reach far, so its power creeps up to P as n_max grows
    for fill, mapping in ((0.4, "sine"), ("uniform", "tangent"), (1.0, "sine")):
        powers = []
        for n_max in (43, 70, 100):
            sph = wave.SphereWave(RHO, N1, N2, 1064.0, n_max=n_max)
            p_in, p_out = sph.powers_mW(*expand(sph, beam(fill=fill, mapping=mapping)))
            assert abs(p_out / p_in - 1) < 1e-9
            powers.append(p_in)
        assert powers[0] < powers[1] < powers[2] < 89.0 * (1 + 1e-12)
        if fill == 0.4:
            assert abs(powers[1] / 89.0 - 1) < 1e-6


@pytest.mark.parametrize("focus, pol", [((2.535, 0.0, 0.0), "y"), ((0.0, 0.0, 5.0), "circular"),
                                        ((1.0, -2.0, -3.554), "x"), ((0.3, 0.2, 0.1), "unpolarized")])
def test_surface_integral_equals_far_field_force(focus, pol):
    sph = wave.SphereWave(RHO, N1, N2, 1064.0)
    for share, p in wave.polarization_components(pol):
        b = beam(focus=focus, pol=pol)
        a, bb = wave.beam_shape_coefficients(b, N1, (0, 0, 0), sph.n_max, p, share * 89.0)
        far, surface = sph.far_field_force_pN(a, bb), sph.surface_force_pN(a, bb)
        assert np.linalg.norm(far - surface) <= 1e-6 * np.linalg.norm(far)


# --------------------------------------------------------------------------------- convergence


def test_convergence_in_multipole_order():
    # force of the dual-trap beam (focus 2.535 µm off axis) against n_max = 80: the error falls by orders
    # of magnitude past x = 28 and is below 1e-8 at Wiscombe's n_max = x + 4.05 x^{1/3} + 2 = 43
    b = beam(focus=(2.535, 0.0, 0.0))
    ref = wave.SphereWave(RHO, N1, N2, 1064.0, n_max=80)
    f_ref = ref.far_field_force_pN(*expand(ref, b))
    errors = {}
    for n_max in (24, 30, 36, 43):
        sph = wave.SphereWave(RHO, N1, N2, 1064.0, n_max=n_max)
        errors[n_max] = np.linalg.norm(sph.far_field_force_pN(*expand(sph, b)) - f_ref) / np.linalg.norm(f_ref)
    assert mie.wiscombe_order(ref.x) == 43
    assert errors[24] > 1e-2 and errors[30] < errors[24] / 10 and errors[36] < errors[30] / 100
    assert errors[43] < 1e-8


def test_convergence_in_angular_quadrature():
    # the beam-shape coefficients with the default rule vs twice its nodes in θ and in φ
    sph = wave.SphereWave(RHO, N1, N2, 1064.0)
    b = beam(focus=(2.535, 1.0, -4.0))
    k = sph.k_per_um
    n_theta, n_phi = wave.default_quadrature(sph.n_max, k, b.focus_um)
    a1, b1 = expand(sph, b, quadrature=(n_theta, n_phi))
    a2, b2 = expand(sph, b, quadrature=(2 * n_theta, 2 * n_phi))
    scale = max(abs(a2).max(), abs(b2).max())
    assert max(abs(a1 - a2).max(), abs(b1 - b2).max()) < 1e-10 * scale
    # half the nodes in θ or in φ: visibly wrong (the rule is not slack by orders of magnitude)
    for q in ((n_theta // 2, n_phi), (n_theta, n_phi // 2)):
        a3, b3 = expand(sph, b, quadrature=q)
        assert max(abs(a3 - a2).max(), abs(b3 - b2).max()) > 1e-6 * scale


def test_beam_direction_and_polarization_rotate_with_the_frame():
    # a beam along −x focused at (0, 1, 0.5) gives the rotated force of the same beam along +z
    # (beams.beam_frame maps +z to −x), the sphere being isotropic
    from warp_rbc.beams import beam_frame

    s = icosphere(RHO, 2)
    frame = beam_frame((-1.0, 0.0, 0.0))
    f_local = np.array([0.0, 1.0, 0.5]) @ frame  # the focus in the beam's frame
    w1 = wave.WaveOptics(s.vertices_um, s.faces, [beam(focus=f_local)], N1, N2)
    w2 = wave.WaveOptics(s.vertices_um, s.faces, [beam(focus=(0.0, 1.0, 0.5), direction=(-1.0, 0.0, 0.0))], N1, N2)
    assert np.allclose(frame @ w1.net_force_pN(), w2.net_force_pN(), atol=1e-9)


# ---------------------------------------------------------------------------- the scene's cell


def test_refuses_a_cell_that_is_not_a_sphere():
    s = icosphere(RHO, 3)
    squashed = s.vertices_um * np.array([1.0, 1.0, 0.98])
    with pytest.raises(SceneError) as err:
        wave.WaveOptics(squashed, s.faces, [beam()], N1, N2).trace()
    assert err.value.key == "optics.model"
    with pytest.raises(SceneError):
        wave.WaveOptics(s.vertices_um, s.faces, [beam(NA=1.4)], N1, N2)


def test_trace_lumps_the_exact_traction_onto_the_mesh():
    # vertex forces sum to the far-field force up to the mesh's midpoint rule (level 5: < 0.5 % of
    # the net force) and each face's force is normal; no torque about the centre; nothing untraced
    s = icosphere(RHO, 5)
    w = wave.WaveOptics(s.vertices_um + 0.25, s.faces, [beam(focus=(1.0, 0.5, 1.0))], N1, N2)
    f = w.trace()
    assert np.allclose(w.center_um, 0.25, atol=1e-9) and abs(w.radius_um - RHO) < 1e-6
    assert np.linalg.norm(f.vertex_force_pN.sum(0) - f.net_force_pN) < 5e-3 * np.linalg.norm(f.net_force_pN)
    n_f, area = face_normals_areas(s.vertices_um, s.faces)
    assert np.allclose(np.cross(f.face_force_pN, n_f), 0.0, atol=1e-12)
    assert np.all(f.face_traction_Pa > 0) and f.untraced_power_fraction == 0.0
    assert np.linalg.norm(f.net_torque_pN_um) < 1e-9
    assert np.allclose(f.momentum_out_pN, f.momentum_in_pN - f.net_force_pN)


@pytest.fixture(scope="module")
def dual_trap():
    """Ray and wave forces of the shipped dual trap at D = 0 and 5.07 µm (level 4, 2 × 20 000 rays)."""
    out = {}
    for d in (0.0, 5.07):
        scene = warp_rbc.load_scene(SCENE, overrides={"trap.separation_um": d})
        s = surface_of_cell(scene.cell)
        args = (s.vertices_um, s.faces, scene.beams, scene.medium.refractive_index, scene.cell.refractive_index)
        _, area = face_normals_areas(s.vertices_um, s.faces)
        out[d] = (OpticalTracer(*args, scene.optics).trace(), wave.WaveOptics(*args).trace(), area)
    return out


@pytest.mark.parametrize("d", [0.0, 5.07])
def test_integrated_normal_stress_ray_vs_wave(dual_trap, d):
    ray, wav, area = dual_trap[d]
    s_ray, s_wave = ray.face_traction_Pa @ area, wav.face_traction_Pa @ area
    assert abs(s_ray / s_wave - 1) < 0.02


def test_net_sideways_force_only_in_wave_optics(dual_trap):
    # D = 5.07: the x-polarised beam at −D/2 and the y-polarised one at +D/2 differ in wave optics only;
    # the README's "up to ±0.4 pN" sideways force, against a ray model whose two beams nearly cancel
    ray, wav, _ = dual_trap[5.07]
    assert 0.3 < abs(wav.net_force_pN[0]) < 0.5 and abs(ray.net_force_pN[0]) < 0.1
    assert abs(dual_trap[0.0][1].net_force_pN[0]) < 1e-9  # D = 0: the same focus, no sideways force


def test_net_forces_of_the_dual_trap_swing_with_the_radius():
    # README: at D = 0 the wave net axial force swings between ~0.03 and ~1.3 pN as the radius changes by
    # ±0.1 µm, and at D = 5.07 µm a sideways force between −0.1 and +0.44 pN appears (Mie resonances)
    forces = {}
    for d in (0.0, 5.07):
        scene = warp_rbc.load_scene(SCENE, overrides={"trap.separation_um": d})
        out = []
        for a in np.linspace(RHO - 0.1, RHO + 0.1, 11):
            s = icosphere(a, 1)
            out.append(wave.WaveOptics(s.vertices_um, s.faces, scene.beams, N1, N2).net_force_pN())
        forces[d] = np.array(out)
    fz = forces[0.0][:, 2]
    assert fz.min() < 0.05 and fz.max() > 1.2
    fx = forces[5.07][:, 0]
    assert fx.min() < -0.1 and 0.4 < fx.max() < 0.5
    assert np.abs(forces[0.0][:, :2]).max() < 1e-9


def test_focus_outside_ray_optics_is_too_weak():
    # README: with the focus 0.5–1.5 µm outside the cell ray optics is 15–35 % low axially and 35–55 %
    # low laterally (one 89 mW beam, level-5 mesh, 40 000 rays)
    s = icosphere(RHO, 5)

    def b(f):
        return BeamSpec(focus_um=f, power_mW=89.0, NA=1.25, fill_factor=1.0, aperture_mapping="sine",
                        polarization="x", rays=40_000)

    tracer = OpticalTracer(s.vertices_um, s.faces, [b((0, 0, 0))], N1, N2, OpticsSpec())
    wav = wave.WaveOptics(s.vertices_um, s.faces, [b((0, 0, 0))], N1, N2)
    for focus, axis, lo, hi in (((0.0, 0.0, -4.5), 2, 0.15, 0.35), ((0.0, 0.0, 5.0), 2, 0.15, 0.35),
                                ((4.5, 0.0, 0.0), 0, 0.35, 0.55), ((5.0, 0.0, 0.0), 0, 0.35, 0.55)):
        tracer.set_beams([b(focus)])
        wav.set_beams([b(focus)])
        deficit = 1 - tracer.trace().net_force_pN[axis] / wav.net_force_pN()[axis]
        assert lo < deficit < hi, (focus, deficit)


def test_plane_wave_ratio_to_geometric_optics():
    # README: Mie Q_pr / geometric-optics Q_pr = 0.88 at x = 28 and reaches 1 only near x ≈ 40–45
    m = N2 / N1
    go = go_plane_wave_qpr(m)
    ratio = {x: mie.mie_efficiencies(x, m)["Q_pr"] / go for x in (28.0, 40.0, 45.0)}
    assert abs(ratio[28.0] - 0.88) < 0.005
    assert ratio[40.0] < 1.0 < ratio[45.0]


def _axial_equilibrium_and_stiffness(force_z, lo=-1.5, hi=1.0, h=0.02):
    """Focus offset z_f (µm, focus − centre) where F_z = 0 by bisection, and k_z = dF_z/dz_f there."""
    f_lo = force_z(lo)
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        f_mid = force_z(mid)
        if (f_mid > 0) == (f_lo > 0):
            lo, f_lo = mid, f_mid
        else:
            hi = mid
        if hi - lo < 1e-4:
            break
    z = 0.5 * (lo + hi)
    return z, (force_z(z + h) - force_z(z - h)) / (2 * h)


def test_single_beam_trap_stiffness_ray_vs_wave():
    # README: with the focus inside the sphere the axial trap stiffness of ray optics is 3.3 % below
    # wave optics' (ray 2.095 pN/µm, the exact sphere's NumPy ray trace to 1e-4; the flat faces'
    # 2.178 was 4 % high), the lateral ones within 5 % each (wave optics is stiffer along the
    # polarisation) and their mean within 1 %
    s = icosphere(RHO, 5)
    b0 = BeamSpec(power_mW=89.0, NA=1.25, fill_factor=1.0, aperture_mapping="sine", polarization="x", rays=40_000)
    tracer = OpticalTracer(s.vertices_um, s.faces, [b0], N1, N2, OpticsSpec())
    wav = wave.WaveOptics(s.vertices_um, s.faces, [b0], N1, N2)

    def at(model, f):
        b = BeamSpec(focus_um=f, power_mW=89.0, NA=1.25, fill_factor=1.0, aperture_mapping="sine", polarization="x",
                     rays=40_000)
        model.set_beams([b])
        return model.trace().net_force_pN if model is tracer else model.net_force_pN()

    result = {}
    for model in (tracer, wav):
        z, k_z = _axial_equilibrium_and_stiffness(lambda z: at(model, (0.0, 0.0, z))[2])
        k_x = (at(model, (0.05, 0.0, z))[0] - at(model, (-0.05, 0.0, z))[0]) / 0.1
        k_y = (at(model, (0.0, 0.05, z))[1] - at(model, (0.0, -0.05, z))[1]) / 0.1
        result[model is wav] = (z, k_z, k_x, k_y)
    (_, kz_r, kx_r, ky_r), (_, kz_w, kx_w, ky_w) = result[False], result[True]
    assert -0.05 < kz_r / kz_w - 1 < -0.02
    assert abs(kx_r / kx_w - 1) < 0.05 and abs(ky_r / ky_w - 1) < 0.05
    assert abs((kx_r + ky_r) / (kx_w + ky_w) - 1) < 0.01
    assert kx_w / ky_w > 1.05 and abs(kx_r / ky_r - 1) < 0.03


def test_comparison_of_a_scene(tmp_path):
    # the ray-vs-wave comparison of a shipped scene: consistent differences, the exact profile equals
    # the traction at the profile's points, a figure written
    from warp_rbc.io import atomic_write_json
    from warp_rbc.wave_compare import compare_ray_wave, comparison_summary, comparison_table, write_comparison_figure

    scene = warp_rbc.load_scene("scenes/single_beam.toml", overrides={"cell.mesh_level": 3})
    r = compare_ray_wave(scene)
    assert np.allclose(r["difference"]["net_force_pN"], r["ray"]["net_force_pN"] - r["wave"]["net_force_pN"])
    assert abs(r["difference"]["integrated_normal_stress_relative"]) < 0.05
    assert r["size_parameters"] == [pytest.approx(28.018, abs=1e-3)] and r["n_max"] == [43]
    prof = r["profile"]
    assert np.all(prof["wave_exact_Pa"] > 0) and len(prof["ray_binned_Pa"]) == 72
    lines = comparison_table(r)
    assert any("integrated normal stress" in line for line in lines)
    atomic_write_json(tmp_path / "compare.json", comparison_summary(r))
    png = write_comparison_figure(r, tmp_path / "cmp.png", title="single beam")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
