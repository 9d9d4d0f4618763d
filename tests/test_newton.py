"""warp_rbc.newton: the radiation force on Newton models and the cell handed both ways.

References: warp_rbc's own tracer (``OpticalTracer``) on the same vertices for the per-vertex
forces; NumPy sums Σf and Σ(x − x_com) × f, and the tracer's ray torque about the volume centroid
moved to the centre of mass, for a rigid body's wrench; warp_rbc's floating-trap mode for the
bead's equilibrium and stiffness; Laplace's law with the membrane's isotropic stretch
(w = (1 − ν)ρ²p/(2Eh), README "Membrane") for the mapping of Eh, ν onto Newton's triangles; the
enclosed volume's finite differences for the pressure force; Stokes' 6πηR for the drag.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_warp_rbc_imports_without_newton_and_the_plugin_says_how_to_install_it():
    # a fresh interpreter in which `import newton` fails, whether or not Newton is installed
    code = r"""
import sys
sys.modules["newton"] = None
import warp_rbc
scene = warp_rbc.load_scene("scenes/dual_trap_dynamic.toml")
assert scene.beams and "newton" not in [m for m in sys.modules if sys.modules[m] is not None]
try:
    import warp_rbc.newton
except ImportError as exc:
    print("MESSAGE:", exc)
else:
    raise SystemExit("warp_rbc.newton imported without newton")
"""
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "pip install 'warp-rbc[newton]'" in out.stdout


try:  # the test above runs without Newton; every other test needs it (the fixture below skips them)
    import newton
    import warp as wp

    from warp_rbc.geometry import icosphere, signed_volume_um3, volume_centroid_um
    from warp_rbc.newton import (
        CellUsdRecorder, InteriorPressure, MediumDrag, RadiationForce, add_cell, cell_measures, cell_vertices,
        membrane_stiffnesses,
    )
    from warp_rbc.optics import OpticalTracer
    from warp_rbc.scene import BeamSpec, OpticsSpec, load_scene
except ImportError:
    newton = None


@pytest.fixture(autouse=True)
def _needs_newton(request):
    if request.node.originalname != "test_warp_rbc_imports_without_newton_and_the_plugin_says_how_to_install_it":
        pytest.importorskip("newton", reason="Newton is not installed: pip install 'warp-rbc[newton]'")


N1, N2 = 1.335, 1.378


def _example(name):
    spec = importlib.util.spec_from_file_location(name, ROOT / "examples" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _cell_model(level=3, rays=2000, extra_particles=5):
    """A model whose cell particles do not start at 0 (other particles come first)."""
    scene = load_scene(ROOT / "scenes" / "dual_trap_dynamic.toml", {"cell.mesh_level": level,
                                                                     "trap.rays_per_beam": rays})
    b = newton.ModelBuilder(gravity=(0.0, 0.0, 0.0))
    for i in range(extra_particles):
        b.add_particle(wp.vec3(20.0 + i, 0.0, 0.0), wp.vec3(0.0, 0.0, 0.0), 1.0)
    cell = add_cell(b, scene)
    return scene, cell, b.finalize(device="cpu")


def _deformed(cell, seed=1):
    rng = np.random.default_rng(seed)
    x = cell.rest_vertices_um.copy()
    x[:, 0] *= 1.04  # stretched along x, with a little noise: no symmetry left
    return x + 0.01 * rng.standard_normal(x.shape)


def test_particle_forces_equal_warp_rbc_tracer_on_the_same_vertices():
    scene, cell, model = _cell_model()
    light = RadiationForce(model, scene.beams, triangles=cell.triangles, n_medium=N1, n_cell=N2, optics=scene.optics)
    state = model.state()
    x = _deformed(cell)
    q = state.particle_q.numpy()
    q[cell.particles] = x
    state.particle_q.assign(q)
    before = np.zeros((model.particle_count, 3), dtype=np.float32)
    before[cell.particles] = 0.25  # forces already there are kept: the plugin adds
    state.particle_f.assign(before)
    light.apply(state)
    got = state.particle_f.numpy().astype(np.float64) - before

    # warp_rbc's tracer made on the same (float32) vertices the model starts from, traced on x
    x0 = model.particle_q.numpy()[cell.particles].astype(np.float64)
    ref = OpticalTracer(x0, cell.faces, scene.beams, N1, N2, scene.optics).trace(x).vertex_force_pN
    scale = np.abs(ref).max()
    print(f"max |f| = {scale:.4f} pN, largest difference {np.abs(got[cell.particles] - ref).max() / scale:.2e}")
    assert scale > 1e-3
    assert np.abs(got[cell.particles] - ref).max() <= 1e-6 * scale
    assert np.all(got[:cell.particle_start] == 0)  # the other particles get nothing


def _mesh_body_model(level=2, body_xyz=(0.7, -0.4, 0.9), shape_xyz=(0.3, 0.1, -0.2)):
    ico = icosphere(3.0, level)
    b = newton.ModelBuilder(gravity=(0.0, 0.0, 0.0))
    rot = wp.quat_from_axis_angle(wp.normalize(wp.vec3(1.0, 2.0, 0.5)), 0.7)
    body = b.add_body(xform=wp.transform(wp.vec3(*body_xyz), rot))
    mesh = newton.Mesh(ico.vertices_um.astype(np.float32), ico.faces.ravel())
    b.add_shape_mesh(body, xform=wp.transform(wp.vec3(*shape_xyz), wp.quat_identity()), mesh=mesh,
                     cfg=newton.ModelBuilder.ShapeConfig(density=1e-9))
    return b.finalize(device="cpu"), body


def test_rigid_body_wrench_is_the_sum_of_the_vertex_forces_and_their_moments():
    model, body = _mesh_body_model()
    beams = [BeamSpec(focus_um=(0.2, 0.0, 0.0), power_mW=30.0, rays=3000, polarization="x")]
    light = RadiationForce(model, beams, body=body, n_medium=N1, n_cell=N2)
    assert not light.sphere
    state = model.state()
    light.apply(state)
    wrench = state.body_f.numpy()[body].astype(np.float64)
    x = light.last_points_um
    f = light.last.vertex_force_pN
    q = state.body_q.numpy()[body]
    com = _com_world(model, q, body)
    torque_ref = np.cross(x - com, f).sum(axis=0)
    fscale = np.linalg.norm(f.sum(axis=0))
    assert fscale > 0.1
    np.testing.assert_allclose(wrench[:3], f.sum(axis=0), rtol=0, atol=1e-5 * fscale)
    np.testing.assert_allclose(wrench[3:], torque_ref, rtol=0, atol=1e-5 * fscale * 3.0)
    # the hits' own moment (the tracer sums r × F of every event about the volume centroid),
    # moved to the centre of mass: the barycentric split keeps it
    c = volume_centroid_um(x, light.faces)
    torque_rays = light.last.net_torque_pN_um + np.cross(c - com, light.last.net_force_pN)
    np.testing.assert_allclose(wrench[3:], torque_rays, rtol=0, atol=2e-4 * fscale * 3.0)
    # the world points are the shape's vertices moved by the body's transform
    assert np.abs(x - _world_vertices(q, icosphere(3.0, 2).vertices_um + [0.3, 0.1, -0.2])).max() < 1e-5


def _quat_matrix(qx, qy, qz, qw):
    return np.array([[1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
                     [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
                     [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)]])


def _world_vertices(q, local):
    return local @ _quat_matrix(*q[3:]).T + q[:3]


def _com_world(model, q, body):
    return _world_vertices(q, model.body_com.numpy()[body][None, :].astype(np.float64))[0]


def test_a_sphere_shape_is_traced_unrotated_with_its_force_at_the_centre():
    b = newton.ModelBuilder(gravity=(0.0, 0.0, 0.0))
    rot = wp.quat_from_axis_angle(wp.vec3(0.0, 1.0, 0.0), 0.9)
    body = b.add_body(xform=wp.transform(wp.vec3(0.3, 0.0, 0.2), rot))
    b.add_shape_sphere(body, radius=2.0, cfg=newton.ModelBuilder.ShapeConfig(density=1e-9))
    model = b.finalize(device="cpu")
    beams = [BeamSpec(focus_um=(0.0, 0.0, 0.0), power_mW=10.0, rays=2000, polarization="circular")]
    light = RadiationForce(model, beams, body=body, n_medium=N1, n_cell=N2, sphere_level=3)
    state = model.state()
    light.apply(state)
    assert light.sphere
    ico = icosphere(2.0, 3)
    ref = OpticalTracer(ico.vertices_um + [0.3, 0.0, 0.2], ico.faces, beams, N1, N2, OpticsSpec()).trace()
    w = state.body_f.numpy()[body].astype(np.float64)
    np.testing.assert_allclose(w[:3], ref.vertex_force_pN.sum(axis=0), rtol=0, atol=1e-5 * np.linalg.norm(w[:3]))
    assert np.linalg.norm(w[3:]) < 1e-6 * np.linalg.norm(w[:3]) * 2.0  # centre of mass = sphere centre


def test_a_trapped_cell_treated_as_rigid_feels_the_net_force_of_its_mesh():
    from warp_rbc.newton import add_rigid_cell

    scene = load_scene(ROOT / "scenes" / "dual_trap_dynamic.toml", {"cell.mesh_level": 2, "trap.rays_per_beam": 1000})
    b = newton.ModelBuilder(gravity=(0.0, 0.0, 0.0))
    body = add_rigid_cell(b, scene, center_um=(0.0, 0.0, 0.3))
    model = b.finalize(device="cpu")
    ico = icosphere(scene.cell.radius_um, 2)
    assert model.body_mass.numpy()[body] == pytest.approx(1e-9 * signed_volume_um3(ico.vertices_um, ico.faces), rel=1e-4)
    light = RadiationForce.from_scene(model, scene, body=body)
    state = model.state()
    light.apply(state)
    assert np.abs(light.last_points_um - (ico.vertices_um + [0, 0, 0.3])).max() < 1e-5
    ref = OpticalTracer(light.last_points_um, ico.faces, scene.beams, N1, N2, scene.optics).trace()
    f = state.body_f.numpy()[body].astype(np.float64)
    np.testing.assert_allclose(f[:3], ref.vertex_force_pN.sum(axis=0), rtol=0, atol=1e-5 * np.abs(f[:3]).max())
    assert f[2] < 0  # downstream of both foci the trap pulls the cell back (−z)


@pytest.mark.parametrize("solver_name", ["SolverSemiImplicit", "SolverXPBD", "SolverVBD"])
def test_newton_solvers_take_the_plugin_forces_as_external_forces(solver_name):
    # one step from rest of a free surface (no stiffness) and a free bead: m Δv / dt = F
    scene = load_scene(ROOT / "scenes" / "dual_trap_dynamic.toml", {"cell.mesh_level": 1, "trap.rays_per_beam": 500})
    b = newton.ModelBuilder(gravity=(0.0, 0.0, 0.0))
    cell = add_cell(b, scene, membrane=False, mass_scale=1e6)
    body = b.add_body(xform=wp.transform(wp.vec3(0.0, 0.0, 0.3), wp.quat_identity()))
    b.add_shape_sphere(body, radius=2.0, cfg=newton.ModelBuilder.ShapeConfig(
        density=1e-3, has_shape_collision=False, has_particle_collision=False))
    if solver_name == "SolverVBD":
        b.color()
    model = b.finalize(device="cpu")
    if solver_name != "SolverXPBD":  # XPBD needs its particle grid
        model.particle_grid = None
    solver = getattr(newton.solvers, solver_name)(model)
    on_cell = RadiationForce.from_scene(model, scene, triangles=cell.triangles)
    on_bead = RadiationForce.from_scene(model, scene, body=body, sphere_level=2)
    s0, s1 = model.state(), model.state()
    s0.clear_forces()
    on_cell.apply(s0)
    on_bead.apply(s0)
    dt = 1e-3
    solver.step(s0, s1, None, None, dt)
    m = model.particle_mass.numpy()[cell.particles].astype(np.float64)
    got = s1.particle_qd.numpy()[cell.particles].astype(np.float64) * m[:, None] / dt
    f = on_cell.last.vertex_force_pN
    np.testing.assert_allclose(got, f, rtol=0, atol=1e-3 * np.abs(f).max())
    fb = on_bead.wrench[0]
    got_b = s1.body_qd.numpy()[body][:3].astype(np.float64) * float(model.body_mass.numpy()[body]) / dt
    np.testing.assert_allclose(got_b, fb, rtol=0, atol=1e-2 * np.linalg.norm(fb))


def test_retrace_policies_and_the_held_load_between_retraces():
    scene, cell, model = _cell_model(level=2, rays=500, extra_particles=0)
    state = model.state()
    every = RadiationForce(model, scene.beams, n_medium=N1, n_cell=N2, optics=scene.optics, retrace_every=4)
    for _ in range(9):
        state.clear_forces()
        every.apply(state)
    assert every.calls == 9 and every.retraces == 3  # calls 1, 5, 9: one trace per retrace_every steps
    held = state.particle_f.numpy().astype(np.float64)
    np.testing.assert_allclose(held, every.last.vertex_force_pN, rtol=0, atol=1e-6 * np.abs(held).max())

    moved = RadiationForce(model, scene.beams, n_medium=N1, n_cell=N2, optics=scene.optics,
                           retrace_displacement_fraction=0.1)
    mesh_id = moved.tracer._mesh.id
    moved.apply(state)
    q0 = state.particle_q.numpy().copy()
    edge = moved.mean_edge_um
    # one vertex moves that fraction of the mean edge from where it was first traced; a retrace
    # is due once it moved 0.1 edge from the last trace (at 0.15, then at 0.3)
    for shift, traces in ((0.05, 1), (0.08, 1), (0.15, 2), (0.2, 2), (0.24, 2), (0.3, 3)):
        q = q0.copy()
        q[0, 0] += shift * edge
        state.particle_q.assign(q)
        moved.apply(state)
        assert moved.retraces == traces, shift
    assert moved.tracer._mesh.id == mesh_id  # the BVH is refitted, never rebuilt


def test_membrane_mapping_and_inflation_under_pressure_follow_laplace_law():
    # a uniform pressure p on the sphere: isotropic tension T = pρ/2 = 2Kε, K = Eh/(2(1 − ν)),
    # so w = ρε = (1 − ν)ρ²p/(2Eh) (small strain); Newton's triangles with tri_ke = μ, tri_ka = K
    scene = load_scene(ROOT / "scenes" / "dual_trap_dynamic.toml", {"cell.mesh_level": 2,
                                                                     "membrane.bending_modulus_pN_um": 0.0})
    m = scene.membrane
    k = membrane_stiffnesses(m.Eh_uN_per_m, m.poisson_ratio, 0.2, 0.5)
    assert k["tri_ke"] == pytest.approx(m.Eh_uN_per_m / 3) and k["tri_ka"] == pytest.approx(m.Eh_uN_per_m)
    assert k["edge_ke"] == pytest.approx(2 * 0.2 / 0.125)
    b = newton.ModelBuilder(gravity=(0.0, 0.0, 0.0))
    cell = add_cell(b, scene, mass_scale=40.0)
    model = b.finalize(device="cpu")
    mat = model.tri_materials.numpy()
    assert np.allclose(mat[:, 0], m.Eh_uN_per_m / 3, rtol=1e-6) and np.allclose(mat[:, 1], m.Eh_uN_per_m, rtol=1e-6)
    assert model.particle_mass.numpy().sum() == pytest.approx(40.0 * 1e-9 * cell.rest_volume_um3, rel=1e-5)

    p_Pa = 0.1
    model.particle_grid = None
    solver = newton.solvers.SolverSemiImplicit(model, enable_tri_contact=False)
    pressure = InteriorPressure(model, pressure_Pa=p_Pa)
    drag = MediumDrag(model, viscosity_mPa_s=1.0)  # explicit: dt below 2m/γ
    s0, s1 = model.state(), model.state()
    m_v = cell.mass_pN_s2_per_um / cell.n_vertices
    dt = 0.5 * 2.0 * np.sqrt(m_v / (8.0 * m.Eh_uN_per_m))
    for _ in range(1500):
        s0.clear_forces()
        pressure.apply(s0)
        drag.apply(s0)
        solver.step(s0, s1, None, None, dt)
        s0, s1 = s1, s0
    x = cell_vertices(s0, cell)
    r = np.linalg.norm(x, axis=1)
    # the mesh's own rest "radius" in the balance is 3V/A (facets), the continuum's ρ
    from warp_rbc.measures import area_um2

    rho_mesh = 3 * cell.rest_volume_um3 / area_um2(cell.rest_vertices_um, cell.faces)
    w_ref = (1 - m.poisson_ratio) * rho_mesh * scene.cell.radius_um * p_Pa / (2 * m.Eh_uN_per_m)
    w = r.mean() - np.linalg.norm(cell.rest_vertices_um, axis=1).mean()
    print(f"inflation {w:.5f} µm, Laplace {w_ref:.5f} µm, spread {np.ptp(r):.1e} µm")
    assert w == pytest.approx(w_ref, rel=0.02)


def test_newton_triangles_store_the_linear_membrane_energy_of_eh_and_nu():
    # a volume-conserving stretch u = E x, E = diag(ε, −ε/2, −ε/2): Newton's triangle forces store
    # W = −½ Σ f·u (central difference, linear part); the linear membrane of Eh, ν stores
    # ∫ μ ε_s:ε_s + λ/2 (tr ε_s)² dA with ε_s = P E P the surface strain (P the face's tangent
    # projector), μ = Eh/(2(1+ν)), λ = Eh ν/(1−ν²) — a NumPy sum over the faces
    from warp_rbc.geometry import face_normals_areas

    scene = load_scene(ROOT / "scenes" / "dual_trap_dynamic.toml", {"cell.mesh_level": 2,
                                                                     "membrane.bending_modulus_pN_um": 0.0,
                                                                     "membrane.poisson_ratio": 0.3})
    b = newton.ModelBuilder(gravity=(0.0, 0.0, 0.0))
    cell = add_cell(b, scene)
    model = b.finalize(device="cpu")
    model.particle_grid = None
    solver = newton.solvers.SolverSemiImplicit(model, enable_tri_contact=False)
    s0, s1 = model.state(), model.state()

    def internal_force(x):
        s0.particle_q.assign(x.astype(np.float32))
        s0.particle_qd.zero_()
        s0.clear_forces()
        solver.step(s0, s1, None, None, 1e-12)  # particle_f of the input state: every force of the step
        return s0.particle_f.numpy().astype(np.float64)

    eps = 1e-3
    strain = np.diag([eps, -eps / 2, -eps / 2])
    x0 = cell.rest_vertices_um
    u = x0 @ strain.T
    f = 0.5 * (internal_force(x0 + u) - internal_force(x0 - u))
    w = -0.5 * np.sum(f * u)
    eh, nu = scene.membrane.Eh_uN_per_m, scene.membrane.poisson_ratio
    mu, lam = eh / (2 * (1 + nu)), eh * nu / (1 - nu**2)
    n, a = face_normals_areas(x0, cell.faces)
    proj = np.eye(3)[None] - n[:, :, None] * n[:, None, :]
    es = proj @ strain @ proj
    w_ref = float(np.sum(a * (mu * np.einsum("fij,fij->f", es, es) + 0.5 * lam * np.trace(es, axis1=1, axis2=2) ** 2)))
    print(f"stored energy {w:.6e} pN·µm, linear membrane {w_ref:.6e}")
    assert w == pytest.approx(w_ref, rel=1e-4)


def test_pressure_force_is_the_gradient_of_the_volume_and_drag_sums_to_stokes():
    scene, cell, model = _cell_model(level=2, extra_particles=0)
    state = model.state()
    x = _deformed(cell, seed=3)
    state.particle_q.assign(x.astype(np.float32))
    pressure = InteriorPressure(model, pressure_Pa=2.0)
    pressure.apply(state)
    f = state.particle_f.numpy().astype(np.float64)
    h = 1e-4
    for i, j in ((0, 0), (17, 1), (101, 2)):
        xp, xm = x.copy(), x.copy()
        xp[i, j] += h
        xm[i, j] -= h
        grad = (signed_volume_um3(xp, cell.faces) - signed_volume_um3(xm, cell.faces)) / (2 * h)
        assert f[i, j] == pytest.approx(2.0 * grad, rel=1e-4, abs=1e-6)
    assert np.abs(f.sum(axis=0)).max() < 1e-5 * np.abs(f).max()  # a pressure exerts no net force
    # the penalty: p = K (V0 − V)/V0 with V measured on the state
    stiff = InteriorPressure(model, bulk_modulus_Pa=1000.0, rest_volume_um3=cell.rest_volume_um3)
    stiff.apply(state)
    v = signed_volume_um3(x, cell.faces)
    assert stiff.volume_um3 == pytest.approx(v, rel=1e-6)
    assert stiff.pressure_Pa_now == pytest.approx(1000.0 * (cell.rest_volume_um3 - v) / cell.rest_volume_um3, rel=1e-5)
    drag = MediumDrag(model, viscosity_mPa_s=1.0)
    from warp_rbc.measures import area_um2

    r_eq = (3 * cell.rest_volume_um3 / (4 * np.pi)) ** (1 / 3)
    # Σγ_i = 3ηA/(2R) over the mesh's area, → 6πηR as A → 4πR² (level 2: A = 1.004 × 4πR² of the equal-volume R)
    area = area_um2(cell.rest_vertices_um, cell.faces)
    assert drag.gamma_pN_s_per_um == pytest.approx(3e-3 * area / (2 * r_eq), rel=1e-6)
    assert drag.gamma_pN_s_per_um == pytest.approx(6 * np.pi * 1e-3 * r_eq, rel=0.01)
    state.particle_f.zero_()
    state.particle_qd.assign(np.tile([[1.0, 0.0, 0.0]], (model.particle_count, 1)).astype(np.float32))
    drag.apply(state)
    assert state.particle_f.numpy()[:, 0].sum() == pytest.approx(-drag.gamma_pN_s_per_um, rel=1e-5)


def test_newton_state_back_to_measures_and_usd(tmp_path):
    from warp_rbc.measures import smooth_extents_um
    from warp_rbc.usd_export import read_points, validate_stage

    scene, cell, model = _cell_model(level=2, extra_particles=3)
    state = model.state()
    x = _deformed(cell)
    q = state.particle_q.numpy()
    q[cell.particles] = x
    state.particle_q.assign(q)
    meas = cell_measures(state, cell)
    x32 = x.astype(np.float32).astype(np.float64)
    assert meas["finite"] and meas["major_axis_um"] == pytest.approx(smooth_extents_um(x32)["major_axis_um"], rel=1e-9)
    assert meas["volume_um3"] == pytest.approx(signed_volume_um3(x32, cell.faces), rel=1e-9)
    assert meas["deformation_percent"] > 3.0  # stretched 4 % along x
    rec = CellUsdRecorder(tmp_path / "cell.usdc", cell, beams=scene.beams, scene=scene)
    rec.add(model.state(), 0.0)
    rec.add(state, 0.5, traction_Pa=np.linspace(0, 1, cell.n_vertices))
    path = rec.save()
    frames = read_points(path)
    assert sorted(frames) == [0.0, 12.0]  # 24 time codes per simulated second
    np.testing.assert_allclose(frames[12.0], x, atol=1e-5)
    assert validate_stage(path) == []


def test_cloth_example_runs_to_a_steady_stretched_shape():
    ex = _example("cloth_dual_trap")
    r = ex.run(level=2, rays_per_beam=2000, quiet=True)
    fin = r["final"]
    print({k: fin[k] for k in ("major_axis_um", "minor_axis_um", "z_extent_um", "volume_change_rel")},
          r["steps"], f"{r['wall_time_s']:.1f} s")
    assert r["steady"] and fin["finite"]
    assert all(np.all(np.isfinite(v)) for v in r["history"].values())
    d0 = fin["initial_diameter_um"]
    assert fin["major_axis_um"] > 1.02 * d0 and fin["minor_axis_um"] < d0  # pulled out along the beams' axis
    assert abs(fin["volume_change_rel"]) < 2e-3  # the bulk modulus holds the volume
    assert r["retraces"] == r["steps"] // 10


@pytest.fixture(scope="module")
def bead_and_reference():
    pytest.importorskip("newton", reason="Newton is not installed: pip install 'warp-rbc[newton]'")
    ex = _example("bead_single_beam")
    return ex, ex.run(level=3, rays=3000, release=False), ex.compare_with_warp_rbc(level=3, rays=3000)


def test_bead_settles_at_the_floating_trap_equilibrium(bead_and_reference):
    _, r, ref = bead_and_reference
    assert r["settled"] and ref["converged"]
    z, z_ref = r["equilibrium_um"][2], ref["center_um"][2]
    print(f"Newton bead z = {z:.5f} µm, warp_rbc floating trap z = {z_ref:.5f} µm ({(z / z_ref - 1) * 100:+.2f} %)")
    assert z_ref > 0.05  # downstream of the focus
    assert z == pytest.approx(z_ref, rel=0.01)
    assert np.hypot(*r["equilibrium_um"][:2]) < 0.01 * z_ref


def test_bead_trap_stiffness_from_small_displacements(bead_and_reference):
    _, r, ref = bead_and_reference
    k, k_ref = np.array(r["stiffness_probe_pN_per_um"]), np.array(ref["stiffness_at_equilibrium_pN_per_um"])
    print("Newton", np.round(k, 4), "warp_rbc", np.round(k_ref, 4))
    assert np.all(k > 0)
    np.testing.assert_allclose(k, k_ref, rtol=0.02)


@pytest.mark.slow
def test_bead_at_level_4_matches_the_floating_trap_and_its_release_fits_the_probe():
    ex = _example("bead_single_beam")
    r, ref = ex.run(level=4, rays=6000), ex.compare_with_warp_rbc(level=4, rays=6000)
    assert r["settled"] and ref["converged"]
    assert r["equilibrium_um"][2] == pytest.approx(ref["center_um"][2], rel=0.01)
    np.testing.assert_allclose(r["stiffness_probe_pN_per_um"], ref["stiffness_at_equilibrium_pN_per_um"], rtol=0.02)
    # released either side: the mean of the two secant stiffnesses against the central difference
    # (the facets make each side differ; docs/newton.md)
    k = r["stiffness_probe_pN_per_um"]
    print({key: v for key, v in r["release"].items() if not isinstance(v, dict)}, k)
    assert r["release"]["x_mean_pN_per_um"] == pytest.approx(k[0], rel=0.05)
    assert r["release"]["z_mean_pN_per_um"] == pytest.approx(k[2], rel=0.05)
