"""The ray tracer against physics: Fresnel/Minkowski momentum rules, conservation of momentum,
Ashkin's (1992) published efficiencies, an exact-sphere NumPy reference and trimesh's ray casts."""

import numpy as np
import pytest
import trimesh

from reference_tracer import PN_PER_MW, sphere_intersector, trace as reference_trace
from warp_rbc.beams import RaySet
from warp_rbc.geometry import Surface, face_normals_areas, icosphere, mean_edge_length_um
from warp_rbc.optics import OpticalTracer
from warp_rbc.scene import BeamSpec, OpticsSpec, beams_of_trap, TrapSpec

N1, N2 = 1.335, 1.378  # buffer, cytosol (paper)


def paper_beams(separation_um=5.07, rays=4000, power_mW=89.0):
    return beams_of_trap(TrapSpec(separation_um=separation_um, rays_per_beam=rays, power_mW=power_mW))


def tracer(surface, beams, n_medium=N1, n_cell=N2, **optics):
    return OpticalTracer(surface.vertices_um, surface.faces, beams, n_medium, n_cell, OpticsSpec(**optics))


@pytest.fixture(scope="module")
def sphere4():
    return icosphere(3.86, 4)


# ---------------------------------------------------------------- the force of one event (docs/physics.md §4)


@pytest.mark.parametrize("normals", ["smooth", "flat"])
@pytest.mark.parametrize("n_cell, outward", [(1.378, True), (1.30, False), (1.635, True)])
def test_event_forces_are_normal_and_point_to_lower_index(sphere4, n_cell, outward, normals):
    # Tangential momentum n·sinθ is conserved at an interface, so F is along the normal the event
    # sees; it points from the higher index to the lower one (Bareil 2006): outward when
    # n_cell > n_medium. Flat faces: normal to the face hit. Smooth surface: on an icosphere it is
    # the sphere (vertex normals radial), so every event's force is radial and no ray exerts a
    # torque about the centre (the flat faces' forces do: up to 2 % of n1·P·ρ/c a ray).
    t = tracer(sphere4, paper_beams(rays=4000), n_cell=n_cell, normals=normals)
    r = t.trace()
    n_f, _ = face_normals_areas(sphere4.vertices_um, sphere4.faces)
    ff = r.face_force_pN
    mag = np.linalg.norm(ff, axis=1)
    lit = mag > 1e-6 * mag.max()
    normal_part = np.einsum("ij,ij->i", ff, n_f)
    tangential = np.linalg.norm(ff - normal_part[:, None] * n_f, axis=1)
    assert lit.sum() > 1000
    if normals == "flat":
        assert np.max(tangential[lit] / mag[lit]) < 1e-4
    else:
        torque = np.linalg.norm(t._ray_torque.numpy(), axis=1)  # about the volume centroid: the centre
        assert np.max(torque / (N1 * PN_PER_MW * t.rays.power_mW * 3.86)) < 1e-4
    if outward:
        assert np.all(normal_part[lit] > 0)
    else:
        assert np.all(normal_part[lit] < 0)


def test_index_matched_cell_feels_no_force(sphere4):
    # n_cell = n_medium: no interface, R = 0, d_t = d, so F = n d − n d = 0 at every event.
    r = tracer(sphere4, paper_beams(rays=4000), n_cell=N1).trace()
    assert np.abs(r.vertex_force_pN).max() < 1e-6 * N1 * PN_PER_MW * 89.0
    assert np.linalg.norm(r.net_force_pN) < 1e-6 * N1 * PN_PER_MW * 178.0


def test_momentum_bookkeeping(sphere4):
    # Newton's third law for light: force on the cell = momentum flux in − momentum flux out.
    for beams in (paper_beams(5.07), paper_beams(0.0), paper_beams(6.34)):
        r = tracer(sphere4, beams).trace()
        scale = N1 * PN_PER_MW * sum(b.power_mW for b in beams)
        balance = r.momentum_in_pN - r.momentum_out_pN - r.net_force_pN
        assert np.linalg.norm(balance) < 1e-4 * scale
        # the vertex deposits carry the same total as the per-ray sums
        assert np.allclose(r.vertex_force_pN.sum(axis=0), r.net_force_pN, atol=1e-5 * scale)
        assert 0 <= r.untraced_power_fraction < 1e-3


def test_rays_that_miss_exert_nothing():
    # Foci 6ρ apart: the NA 1.25 cones (half-angle 69.4°) pass beside a cell of radius ρ.
    rho = 1.0
    beams = paper_beams(separation_um=12.0 * rho, rays=2000)
    r = tracer(icosphere(rho, 3), beams).trace()
    assert r.interface_events == 0
    assert np.all(r.vertex_force_pN == 0.0)
    assert np.allclose(r.momentum_out_pN, r.momentum_in_pN, rtol=1e-6)


# ------------------------------------------------------------------------------ Ashkin 1992


def ashkin_q(theta, n_rel, pol):
    """Ashkin (1992) eqs. for one ray on a sphere, all internal reflections summed: (Q_s, Q_g)."""
    r = np.arcsin(np.sin(theta) / n_rel)
    ci, ct = np.cos(theta), np.cos(r)
    if pol == "s":
        refl = ((ci - n_rel * ct) / (ci + n_rel * ct)) ** 2
    else:
        refl = ((n_rel * ci - ct) / (n_rel * ci + ct)) ** 2
    t = 1 - refl
    den = 1 + refl**2 + 2 * refl * np.cos(2 * r)
    qs = 1 + refl * np.cos(2 * theta) - t**2 * (np.cos(2 * theta - 2 * r) + refl * np.cos(2 * theta)) / den
    qg = refl * np.sin(2 * theta) - t**2 * (np.sin(2 * theta - 2 * r) + refl * np.sin(2 * theta)) / den
    return qs, qg


@pytest.fixture(scope="module")
def fine_unit_sphere():
    return icosphere(1.0, 6)


def single_ray_q(surface, theta, pol, n_rel, n1=1.33, n_azimuths=64):
    """Tracer's Q for rays parallel to +z at impact parameter sinθ (unit sphere), averaged over
    azimuths (each hits different facets): Q_s along the ray, Q_g toward the ray's side."""
    phi = 2 * np.pi * (np.arange(n_azimuths) + 0.5) / n_azimuths
    radial = np.stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)], axis=1)
    azimuthal = np.stack([-np.sin(phi), np.cos(phi), np.zeros_like(phi)], axis=1)
    origins = np.sin(theta) * radial + np.array([0.0, 0.0, -5.0])
    d = np.tile([0.0, 0.0, 1.0], (n_azimuths, 1))
    e = azimuthal if pol == "s" else radial
    rays = RaySet(origins, d, e, np.ones(n_azimuths), np.zeros(n_azimuths, dtype=np.int32))
    t = tracer(surface, [], n_medium=n1, n_cell=n1 * n_rel, max_events=32, min_power_fraction=1e-12)
    t.use_rays(rays)
    f = t.trace().ray_force_pN / (n1 * PN_PER_MW)
    return f[:, 2].mean(), -np.einsum("ij,ij->i", f, radial).mean()


@pytest.mark.parametrize("theta_deg", [10, 30, 50, 60, 72])
@pytest.mark.parametrize("pol", ["s", "p"])
def test_single_ray_matches_ashkin_closed_form(fine_unit_sphere, theta_deg, pol):
    # Ashkin 1992, Biophys. J. 61:569, eqs. (1)-(2), n = 1.2; facet normals differ from the sphere's
    # by O(h), averaged over 64 azimuths.
    theta = np.radians(theta_deg)
    qs_ref, qg_ref = ashkin_q(theta, 1.2, pol)
    qs, qg = single_ray_q(fine_unit_sphere, theta, pol, 1.2)
    assert abs(qs - qs_ref) < 3e-3
    assert abs(qg - qg_ref) < 3e-3


def test_single_ray_grazing_converges_first_order(fine_unit_sphere):
    # Near grazing (80°) Q changes fast with θ, so the O(h) facet-normal error shows: it must halve
    # with each level (h halves) toward Ashkin's closed form.
    theta = np.radians(80.0)
    qs_ref, _ = ashkin_q(theta, 1.2, "s")
    errors = [abs(single_ray_q(icosphere(1.0, level), theta, "s", 1.2)[0] - qs_ref) for level in (4, 5)]
    errors.append(abs(single_ray_q(fine_unit_sphere, theta, "s", 1.2)[0] - qs_ref))
    print("grazing errors, levels 4-6:", errors)
    assert errors[2] < errors[1] < errors[0]
    assert errors[2] < 0.01 * qs_ref


@pytest.mark.parametrize("n_rel, q_max, theta_max_deg", [(1.2, 0.506, 72), (1.1, 0.429, 79), (1.6, 0.570, 60)])
def test_single_ray_gradient_maximum_published(fine_unit_sphere, n_rel, q_max, theta_max_deg):
    # Ashkin 1992, Fig. 3 / text, circular polarization (mean of the s and p Q's):
    # max |Q_g| = 0.506 at 72° (n = 1.2), 0.429 at 79° (n = 1.1), 0.570 at 60° (n = 1.6).
    thetas = np.radians(np.arange(theta_max_deg - 4, theta_max_deg + 5, 2.0))
    qg = np.array([np.mean([single_ray_q(fine_unit_sphere, t, pol, n_rel, n_azimuths=32)[1] for pol in "sp"])
                   for t in thetas])
    k = int(np.argmax(np.abs(qg)))
    assert abs(np.abs(qg).max() - q_max) < 0.006
    assert abs(np.degrees(thetas[k]) - theta_max_deg) <= 2.0
    if n_rel == 1.2:  # the scattering part at the maximum: Q_s = 0.341
        qs = np.mean([single_ray_q(fine_unit_sphere, np.radians(72), pol, 1.2, n_azimuths=32)[0] for pol in "sp"])
        assert abs(qs - 0.341) < 0.006


def ashkin_beam(focus, rays=20000):
    return BeamSpec(focus_um=tuple(focus), power_mW=1.0, NA=1.25, fill_factor="uniform",
                    aperture_mapping="tangent", polarization="circular", rays=rays)


def test_ashkin_uniformly_filled_aperture(fine_unit_sphere):
    # Ashkin 1992, Figs. 7-8: uniformly filled, tangent-mapped NA 1.25 aperture, n1 = 1.33, n = 1.2.
    # Axial: most negative Q = −0.276 with the sphere centre 1.01 r beyond the focus.
    # Transverse: largest |Q| = 0.313 at 0.98 r (transverse part ≈ −0.297, axial ≈ +0.099).
    t = tracer(fine_unit_sphere, [], n_medium=1.33, n_cell=1.33 * 1.2, max_events=16, min_power_fraction=1e-7)

    def q(focus):
        t.set_beams([ashkin_beam(focus)])
        return t.trace().net_force_pN / (1.33 * PN_PER_MW)

    # Q(z) has a kink where the focus crosses the surface: scan on a 0.01 r grid, no smooth fit
    offsets = np.linspace(0.97, 1.05, 9)
    axial = np.array([q((0, 0, -z))[2] for z in offsets])
    k = int(np.argmin(axial))
    print("axial Q:", dict(zip(offsets.round(2), axial.round(4))))
    assert abs(axial[k] - (-0.276)) < 0.006
    assert abs(offsets[k] - 1.01) <= 0.02

    sideways = np.linspace(0.94, 1.02, 9)
    qs = np.array([q((-x, 0, 0)) for x in sideways])
    mag = np.linalg.norm(qs, axis=1)
    k = int(np.argmax(mag))
    print("transverse |Q|:", dict(zip(sideways.round(2), mag.round(4))), "at max:", qs[k])
    assert abs(mag[k] - 0.313) < 0.006
    assert abs(sideways[k] - 0.98) <= 0.02
    assert abs(qs[k, 0] - (-0.297)) < 0.006
    assert abs(qs[k, 2] - 0.099) < 0.006


def test_sine_mapping_gives_weaker_axial_trap(fine_unit_sphere):
    # docs/physics.md §4: with the sine (aplanatic) mapping the same sphere gives ≈ −0.144 axially.
    t = tracer(fine_unit_sphere, [], n_medium=1.33, n_cell=1.33 * 1.2, max_events=16, min_power_fraction=1e-7)
    best = 0.0
    for z in np.linspace(0.9, 1.2, 7):
        beam = BeamSpec(focus_um=(0, 0, -z), power_mW=1.0, NA=1.25, fill_factor="uniform",
                        aperture_mapping="sine", polarization="circular", rays=20000)
        t.set_beams([beam])
        best = min(best, t.trace().net_force_pN[2] / (1.33 * PN_PER_MW))
    assert abs(best - (-0.144)) < 0.01


# ----------------------------------------------------- convergence to the exact sphere (NumPy reference)


def test_mesh_convergence_to_exact_sphere():
    # Independent NumPy tracer on the exact sphere (analytic roots and normals), the same rays.
    # Flat faces: the mean per-ray force error falls as O(h) (facet normals are O(h) off), the net
    # force faster. Smooth surface: on an icosphere it is the sphere to O(h⁴) in height and O(h³)
    # in its normal, so the per-ray error falls at least as O(h²) and far below the flat faces'.
    rho = 3.86
    beams = paper_beams(5.07, rays=3000)
    levels = [2, 3, 4, 5]
    f_ref = h = None
    errors = {}
    for normals in ("flat", "smooth"):
        per_ray, net, h = [], [], []
        for level in levels:
            s = icosphere(rho, level)
            t = tracer(s, beams, normals=normals)
            r = t.trace()
            rays = t.rays
            if f_ref is None:
                f_ref, _, _, _ = reference_trace(sphere_intersector((0, 0, 0), rho), rays.origins_um, rays.directions,
                                                 rays.efields, rays.power_mW, N1, N2)
            scale = N1 * PN_PER_MW * rays.power_mW.sum()
            h.append(mean_edge_length_um(s.vertices_um, s.faces))
            per_ray.append(np.abs(r.ray_force_pN - f_ref).sum(axis=1).sum() / scale)
            net.append(np.linalg.norm(r.net_force_pN - f_ref.sum(axis=0)) / scale)
        order = np.polyfit(np.log(h), np.log(per_ray), 1)[0]
        net_order = np.polyfit(np.log(h), np.log(net), 1)[0]
        print(f"{normals}: per-ray error {per_ray}, order {order:.2f}; net error {net}, order {net_order:.2f}")
        errors[normals] = per_ray, net, order, net_order
    per_ray, net, order, net_order = errors["flat"]
    assert 0.85 < order < 1.3
    # facet errors of different rays partly cancel: the net force is far closer than the rays are
    assert all(n < 0.05 * p for n, p in zip(net, per_ray))
    assert net_order > 0.5 and net[-1] < net[0] / 3
    per_ray_s, net_s, order_s, net_order_s = errors["smooth"]
    assert order_s > 2.0
    assert all(s < p / 50 for s, p in zip(per_ray_s, per_ray))
    assert all(s < p / 10 for s, p in zip(net_s, net)) and net_order_s > 1.0


@pytest.mark.parametrize("normals", ["smooth", "flat"])
def test_tracer_matches_reference_on_concave_mesh(normals, monkeypatch):
    # Nothing may assume a sphere: a dented (non-convex) closed surface, traced by the kernel and by
    # the NumPy algorithm on trimesh's ray casts, gives the same per-ray forces (the kernel's walk
    # certified against the dent, which a trace of this few rays would not use for speed).
    monkeypatch.setattr("warp_rbc.optics.POCKET_RAYS_PER_VERTEX", 0.0)
    s = icosphere(3.0, 4)
    v = s.vertices_um.copy()
    r = np.linalg.norm(v, axis=1)
    theta = np.arccos(v[:, 2] / r)
    v *= (1.0 - 0.35 * np.exp(-((theta - 0.0) / 0.6) ** 2))[:, None]  # a deep dimple at +z
    dented = Surface(v, s.faces)
    mesh = trimesh.Trimesh(v, s.faces, process=False)
    assert not mesh.is_convex
    beams = paper_beams(2.0, rays=1500)
    t = tracer(dented, beams, normals=normals)
    out = t.trace()
    assert t.walk == "pockets"
    rays = t.rays
    from reference_tracer import trimesh_intersector

    caster = trimesh.ray.ray_triangle.RayMeshIntersector(mesh)
    f_ref, mom_out, _, events = reference_trace(trimesh_intersector(mesh, caster, normals=normals), rays.origins_um,
                                                rays.directions,
                                                rays.efields, rays.power_mW, N1, N2,
                                                offset_um=t.offset_um)
    scale = N1 * PN_PER_MW * rays.power_mW.sum()
    assert np.abs(out.ray_force_pN - f_ref).sum() / scale < 2e-3
    assert np.linalg.norm(out.net_force_pN - f_ref.sum(axis=0)) / scale < 1e-4
    assert np.linalg.norm(out.momentum_in_pN - out.momentum_out_pN - out.net_force_pN) < 1e-4 * scale


def test_first_hits_agree_with_trimesh(sphere4):
    # The BVH query against trimesh's own ray–mesh intersection, on the same rays.
    t = tracer(sphere4, paper_beams(3.8, rays=2000))
    rays = t.rays
    face, dist = t.first_hits(rays.origins_um, rays.directions)
    mesh = trimesh.Trimesh(sphere4.vertices_um, sphere4.faces, process=False)
    caster = trimesh.ray.ray_triangle.RayMeshIntersector(mesh)  # trimesh's own caster, not embree
    tri, ray_idx, loc = caster.intersects_id(rays.origins_um, rays.directions, multiple_hits=False,
                                             return_locations=True)
    ref_face = np.full(len(rays), -1)
    ref_face[ray_idx] = tri
    ref_dist = np.zeros(len(rays))
    ref_dist[ray_idx] = np.linalg.norm(loc - rays.origins_um[ray_idx], axis=1)
    hit = ref_face >= 0
    assert hit.sum() > 0.5 * len(rays)
    assert np.array_equal(face >= 0, hit)
    # rays through an edge may legitimately report either neighbour: distances must still agree
    assert np.mean(face[hit] == ref_face[hit]) > 0.999
    assert np.allclose(dist[hit], ref_dist[hit], atol=1e-4)


def test_refit_follows_moved_vertices(sphere4):
    # Retracing a moved (scaled) mesh through the refitted BVH equals a fresh tracer on that shape.
    beams = paper_beams(2.54, rays=2000)
    t = tracer(sphere4, beams)
    t.trace()
    moved = sphere4.vertices_um * np.array([1.15, 0.95, 0.9])
    a = t.trace(moved)
    b = tracer(Surface(moved, sphere4.faces), beams).trace()
    assert np.allclose(a.vertex_force_pN, b.vertex_force_pN, atol=1e-4 * np.abs(b.vertex_force_pN).max())


def test_net_force_symmetry_of_the_dual_trap(sphere4):
    # Mirror symmetry: two beams at ±D/2 with the same polarization (or both circular) push equally
    # and oppositely in x, so F_x = F_y = 0 up to ray sampling; the paper's x/y-polarized pair leaves
    # a small F_x (the two beams' Fresnel coefficients differ), which flips sign when the
    # polarizations are swapped (the swap is the mirror image x → −x of the icosphere set-up).
    def net(pols):
        beams = beams_of_trap(TrapSpec(separation_um=5.07, rays_per_beam=20000, polarizations=pols))
        return tracer(sphere4, beams).trace().net_force_pN

    for pols in (["x", "x"], ["y", "y"], ["circular", "circular"]):
        f = net(pols)
        assert abs(f[0]) < 1e-3 * abs(f[2]) and abs(f[1]) < 1e-3 * abs(f[2])
    xy, yx = net(["x", "y"]), net(["y", "x"])
    print(f"x/y pair: F = {xy}, swapped: {yx} pN")
    assert 0.005 < abs(xy[0] / xy[2]) < 0.1
    assert xy[0] == pytest.approx(-yx[0], rel=1e-3) and xy[2] == pytest.approx(yx[2], rel=1e-3)


@pytest.mark.parametrize("normals", ["smooth", "flat"])
@pytest.mark.parametrize("shape", ["ellipsoid", "dented"])
def test_vertex_forces_match_numpy_reference(shape, normals, monkeypatch):
    # The vertex forces themselves, not only their sum: on a convex ellipsoid (hits found by the
    # convex walk) and on a dented sphere (the walk certified against its pocket), each event's
    # force spread on the hit face's vertices by barycentric weights, the kernel against the NumPy
    # algorithm on trimesh's ray casts (float64). Tolerance: float32 hit points (~1e-7 µm) move a
    # hit's weights by ~1e-6 on faces a few tenths of a µm wide, summed over the few rays that
    # reach one vertex.
    monkeypatch.setattr("warp_rbc.optics.POCKET_RAYS_PER_VERTEX", 0.0)  # the certified walk at this few rays
    unit = icosphere(1.0, 4)
    if shape == "ellipsoid":
        v = unit.vertices_um * np.array([4.4, 3.5, 3.6])
    else:
        v = 3.0 * unit.vertices_um
        theta = np.arccos(np.clip(v[:, 2] / 3.0, -1.0, 1.0))
        v *= (1.0 - 0.35 * np.exp(-(theta / 0.6) ** 2))[:, None]
    t = tracer(Surface(v, unit.faces), paper_beams(rays=600), normals=normals)
    out = t.trace()
    assert t.walk == ("convex" if shape == "ellipsoid" else "pockets")
    from reference_tracer import trimesh_intersector

    mesh = trimesh.Trimesh(v, unit.faces, process=False)
    vf_ref = np.zeros_like(v)
    rays = t.rays
    f_ref, _, _, events = reference_trace(trimesh_intersector(mesh, with_weights=True, normals=normals), rays.origins_um,
                                          rays.directions, rays.efields,
                                          rays.power_mW, N1, N2, offset_um=t.offset_um, vertex_force_pN=vf_ref)
    assert out.interface_events == events
    scale = N1 * PN_PER_MW * rays.power_mW.sum()
    assert np.abs(out.vertex_force_pN - vf_ref).max() < 1e-4 * np.abs(vf_ref).max()
    assert np.abs(out.vertex_force_pN - vf_ref).sum() < 1e-5 * scale
    assert np.linalg.norm(out.net_force_pN - f_ref.sum(axis=0)) < 1e-6 * scale


def test_convex_walk_gives_the_bvh_hits(sphere4):
    # The convex walk is a search, not an approximation: on a convex mesh it finds the faces the BVH
    # query finds, so the forces are those of the BVH path (the tracer told the mesh is not convex
    # and has no pockets) to float32 rounding of the barycentric weights.
    beams = paper_beams(rays=3000)
    for v in (sphere4.vertices_um, sphere4.vertices_um * np.array([1.2, 0.9, 0.95]) + np.array([0.3, -0.2, 0.1])):
        walk = tracer(Surface(v, sphere4.faces), beams)
        bvh = tracer(Surface(v, sphere4.faces), beams)
        bvh._is_convex = bvh._find_pockets = lambda _v: False
        a, b = walk.trace(), bvh.trace()
        assert (walk.walk, bvh.walk) == ("convex", "bvh")
        assert a.interface_events == b.interface_events
        scale = N1 * PN_PER_MW * walk.rays.power_mW.sum()
        assert np.linalg.norm(a.net_force_pN - b.net_force_pN) < 1e-6 * scale
        assert np.linalg.norm(a.net_torque_pN_um - b.net_torque_pN_um) < 1e-6 * scale * 3.86
        assert np.abs(a.vertex_force_pN - b.vertex_force_pN).max() < 1e-5 * np.abs(b.vertex_force_pN).max()


@pytest.mark.parametrize("normals", ["smooth", "flat"])
def test_walk_certified_against_pockets_gives_the_bvh_hits(sphere4, normals):
    # A cell convex but for pockets (a stretched cell dimpled at its held poles, and a deep dimple
    # at +z) keeps the walk where its convex hull certifies it: the same interface events and
    # forces as BVH queries alone (the tracer told the mesh has no pockets). The walk alone, or the
    # walk without the pockets' query from inside, misses events here; the guards for branches
    # outside the cell (a walk ending on a pocket face, a branch leaving near a pocket's rim) are
    # not reached by these rays.
    v = sphere4.vertices_um * np.array([1.15, 0.95, 0.95])
    r = np.linalg.norm(v, axis=1)
    dimples = (0.06 * np.exp(-((1.0 - np.abs(v[:, 0]) / r) / 0.05) ** 2)
               + 0.35 * np.exp(-((1.0 - v[:, 2] / r) / 0.2) ** 2))
    v = v * (1.0 - dimples)[:, None] + np.array([0.2, -0.1, 0.15])
    beams = paper_beams(5.07, rays=3000)  # 2.3 rays a vertex: enough for the walk to pay
    pockets = tracer(Surface(v, sphere4.faces), beams, normals=normals)
    bvh = tracer(Surface(v, sphere4.faces), beams, normals=normals)
    bvh._find_pockets = lambda _v: False
    a, b = pockets.trace(), bvh.trace()
    assert (pockets.walk, bvh.walk) == ("pockets", "bvh")
    assert 0.05 < pockets.pocket_faces / sphere4.n_faces < 0.5
    assert a.interface_events == b.interface_events
    scale = N1 * PN_PER_MW * pockets.rays.power_mW.sum()
    assert np.linalg.norm(a.net_force_pN - b.net_force_pN) < 1e-6 * scale
    assert np.linalg.norm(a.net_torque_pN_um - b.net_torque_pN_um) < 1e-6 * scale * 3.86
    assert np.abs(a.vertex_force_pN - b.vertex_force_pN).max() < 1e-5 * np.abs(b.vertex_force_pN).max()
    assert a.untraced_power_fraction == pytest.approx(b.untraced_power_fraction, abs=1e-7)
    few = tracer(Surface(v, sphere4.faces), paper_beams(5.07, rays=1000), normals=normals)
    few.trace()
    assert (few.walk, few.pocket_faces) == ("bvh", 0)  # 0.8 rays a vertex: the hull would cost more


def test_face_neighbours_share_the_reversed_edge(sphere4):
    # The adjacency the convex walk steps on: the face across edge (f_k, f_k+1) holds (f_k+1, f_k).
    from warp_rbc.optics import face_neighbours

    f = sphere4.faces
    nb = face_neighbours(f)
    assert nb.shape == f.shape and nb.min() >= 0
    for k in range(3):
        a, b = f[:, k], f[:, (k + 1) % 3]
        g = f[nb[:, k]]
        reversed_edge = np.zeros(len(f), dtype=bool)
        for j in range(3):
            reversed_edge |= (g[:, j] == b) & (g[:, (j + 1) % 3] == a)
        assert reversed_edge.all()
    open_mesh = face_neighbours(f[:-1])  # one face removed: its three neighbours lose an edge partner
    assert (open_mesh == -1).sum() == 3


def test_a_shape_with_no_hull_takes_the_bvh_path(sphere4):
    # A flat shell (no convex hull) and one that is not finite take the BVH path, as every shape
    # may: the pockets' walk is only ever a faster search.
    t = tracer(sphere4, paper_beams(rays=3000))
    flat = sphere4.vertices_um * np.array([1.0, 1.0, 0.0])
    assert not t._find_pockets(flat)
    bad = sphere4.vertices_um.copy()
    bad[7] = np.nan
    assert not t._find_pockets(bad)
