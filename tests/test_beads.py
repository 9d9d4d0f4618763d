"""Bead stretching (``[[loads]] kind = "beads"``, warp_rbc/beads.py) and the force continuation
(warp_rbc/continuation.py): the load against an independent NumPy construction of its patches and
their areas, its energy twin, the diameters against the closed form of an ellipsoid, the scene
checks, and the ramp — warm starts reaching the same equilibrium as a cold start, sub-stepping of a
jump too large for the step budget, a cause when a point cannot be reached, the volume conserved."""

from pathlib import Path

import numpy as np
import pytest

from warp_rbc.beads import contact_patches, read_stretch_data
from warp_rbc.measures import pull_diameters_um
from warp_rbc.continuation import run_continuation
from warp_rbc.errors import SceneError
from warp_rbc.scene import load_scene

ROOT = Path(__file__).resolve().parents[1]
MILLS = ROOT / "scenes" / "mills_stretch.toml"
QUICK = {"cell.mesh_level": 3}


def _vertex_areas(x, faces):
    """Lumped vertex areas: a third of each adjacent triangle's area (independent of the model's)."""
    a = 0.5 * np.linalg.norm(np.cross(x[faces[:, 1]] - x[faces[:, 0]], x[faces[:, 2]] - x[faces[:, 0]]), axis=1)
    out = np.zeros(len(x))
    for k in range(3):
        np.add.at(out, faces[:, k], a / 3.0)
    return out


@pytest.fixture(scope="module")
def beads_sim():
    from warp_rbc import Simulation

    scene = load_scene(MILLS, {**QUICK, "loads.0.force_pN": 100.0}, check_run=True)
    sim = Simulation(scene)
    term = next(t for t in sim.terms if t.name == "load-beads")
    return sim, term


def test_each_bead_pulls_with_its_force_spread_by_rest_area(beads_sim):
    sim, term = beads_sim
    x0, faces = sim.model.rest_vertices_um, sim.model.faces
    f = term.vertex_force_pN()
    # the patches: vertices within d_c/2 = 1 µm of the rest vertices farthest along ∓x
    lo, hi = int(np.argmin(x0[:, 0])), int(np.argmax(x0[:, 0]))
    ref_minus = np.flatnonzero(np.linalg.norm(x0 - x0[lo], axis=1) <= 1.0)
    ref_plus = np.flatnonzero(np.linalg.norm(x0 - x0[hi], axis=1) <= 1.0)
    assert set(np.flatnonzero(np.abs(f).sum(1) > 0)) == set(ref_minus) | set(ref_plus)
    assert len(ref_minus) >= 5 and len(ref_plus) >= 5
    # each patch carries exactly ∓100 pN along x, nothing across it; the net force vanishes
    assert np.allclose(f[ref_minus].sum(0), [-100.0, 0, 0], atol=1e-9)
    assert np.allclose(f[ref_plus].sum(0), [100.0, 0, 0], atol=1e-9)
    assert np.abs(f.sum(0)).max() < 1e-9
    # shares in proportion to the rest vertex areas
    area = _vertex_areas(x0, faces)
    assert np.allclose(f[ref_plus, 0], 100.0 * area[ref_plus] / area[ref_plus].sum(), rtol=1e-9)


def test_force_is_minus_the_gradient_of_its_energy(beads_sim):
    sim, term = beads_sim
    state = sim.model.state()
    rng = np.random.default_rng(3)
    x = sim.model.rest_vertices_um + 0.05 * rng.standard_normal((sim.model.n_vertices, 3))
    state.set_positions(x)
    state.f.zero_()
    term.apply(state)
    f = state.forces_pN()
    du = rng.standard_normal(x.shape)
    h = 1e-4
    state.set_positions(x + h * du)
    e_plus = term.energy(state)
    state.set_positions(x - h * du)
    e_minus = term.energy(state)
    directional = -(e_plus - e_minus) / (2 * h)
    assert directional == pytest.approx(float(np.sum(f * du)), rel=1e-8)


def test_diameters_of_an_ellipsoid():
    # closed form: semi-axes (a, b, c) along the pull axis and across it -> 2a and 2 max(b, c)
    u, v = np.meshgrid(np.linspace(0, np.pi, 181), np.linspace(0, 2 * np.pi, 360, endpoint=False))
    a, b, c = 5.0, 2.0, 1.2
    pts = np.stack([a * np.cos(u), b * np.sin(u) * np.cos(v), c * np.sin(u) * np.sin(v)], -1).reshape(-1, 3)
    d = pull_diameters_um(pts, (1.0, 0.0, 0.0))
    assert d["axial_diameter_um"] == pytest.approx(2 * a, rel=1e-12)
    assert d["transverse_diameter_um"] == pytest.approx(2 * b, rel=1e-6)
    # the same body turned: the pull axis along (1, 1, 0)/√2, the wide direction along z
    rot = np.array([[1 / np.sqrt(2), 0, -1 / np.sqrt(2)], [1 / np.sqrt(2), 0, 1 / np.sqrt(2)], [0, 1, 0]])
    turned = pts @ rot.T
    d = pull_diameters_um(turned, rot @ [1.0, 0.0, 0.0])
    assert d["axial_diameter_um"] == pytest.approx(2 * a, rel=1e-12)
    assert d["transverse_diameter_um"] == pytest.approx(2 * b, rel=1e-4)
    assert abs(np.dot(d["transverse_direction"], rot @ [0.0, 1.0, 0.0])) == pytest.approx(1.0, abs=1e-3)


def test_contact_patches_of_a_sphere_are_caps():
    from warp_rbc.geometry import icosphere

    r = 3.0
    x = icosphere(r, 4).vertices_um
    minus, plus = contact_patches(x, (0.0, 0.0, 1.0), 2.0)
    # on a sphere, a chord |x − p| ≤ 1 µm from the end vertex p is the cap x·p̂ ≥ r − 1²/(2r)
    for patch, j in ((minus, np.argmin(x[:, 2])), (plus, np.argmax(x[:, 2]))):
        cos_cap = x @ (x[j] / np.linalg.norm(x[j]))
        assert set(patch) == set(np.flatnonzero(cos_cap >= r - 1.0 / (2 * r) - 1e-12))
        assert len(patch) > 20


@pytest.mark.parametrize("text, key", [
    ('force_pN = [1.0, 0.0, 0.0]', "loads[0].force_pN"),
    ('force_pN = -5.0', "loads[0].force_pN"),
])
def test_bad_bead_forces_are_refused(tmp_path, text, key):
    p = tmp_path / "s.toml"
    p.write_text(f'[cell]\nshape = "biconcave"\nmesh_level = 2\n[[loads]]\nkind = "beads"\n{text}\n')
    with pytest.raises(SceneError) as exc:
        load_scene(p, check_run=True)
    assert exc.value.key == key


def test_a_point_load_needs_a_vector(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('[[loads]]\nkind = "point"\nposition_um = [3.554, 0, 0]\nforce_pN = 2.0\n')
    with pytest.raises(SceneError) as exc:
        load_scene(p, check_run=True)
    assert exc.value.key == "loads[0].force_pN"


def test_the_default_axes():
    scene = load_scene(MILLS)
    assert scene.loads[0].axis == (1.0, 0.0, 0.0)
    from warp_rbc.scene import LoadSpec

    assert LoadSpec(kind="beads").axis == (1.0, 0.0, 0.0) and LoadSpec(kind="cos2").axis == (0.0, 0.0, 1.0)


def test_the_published_table_reads_as_the_paper_states():
    d = read_stretch_data()
    assert len(d["force_pN"]) == 13 and d["force_pN"][-1] == pytest.approx(193, abs=0.5)
    assert d["axial_mean_um"][0] == pytest.approx(7.8, abs=0.15)
    assert d["axial_mean_um"][-1] == pytest.approx(16.3, abs=0.1)
    assert d["transverse_mean_um"][-1] == pytest.approx(4.4, abs=0.1)
    assert np.all(d["axial_low_um"] < d["axial_mean_um"]) and np.all(d["axial_mean_um"] < d["axial_high_um"])
    assert np.all(d["transverse_low_um"] < d["transverse_mean_um"])
    assert np.all(d["transverse_mean_um"] < d["transverse_high_um"])


def test_warm_started_ramp_reaches_the_cold_equilibrium(tmp_path):
    tight = {**QUICK, "solver.force_tolerance": 1e-7, "solver.shape_tolerance": 1e-8}
    rows = run_continuation(MILLS, "loads.0.force_pN", [60.0, 120.0], tmp_path, overrides=tight)
    cold = run_continuation(MILLS, "loads.0.force_pN", [120.0], None, overrides=tight)
    assert all(r["converged"] for r in rows + cold)
    assert rows[-1]["axial_diameter_um"] == pytest.approx(cold[0]["axial_diameter_um"], abs=2e-4)
    assert rows[-1]["transverse_diameter_um"] == pytest.approx(cold[0]["transverse_diameter_um"], abs=2e-4)
    text = (tmp_path / "sweep.csv").read_text().splitlines()
    assert text[0].startswith("loads.0.force_pN,axial_diameter_um,transverse_diameter_um")
    assert len(text) == 3
    shapes = np.load(tmp_path / "sweep_shapes.npz")
    assert shapes["vertices_um"].shape == (2, 642, 3)


def test_a_jump_that_blows_up_is_sub_stepped(monkeypatch):
    # a stand-in for the run of a point that blows up (InstabilityError) on a jump of more than
    # 50 pN from its starting shape: 0 -> 193 must be reached through halves, each from the last
    # settled point, and every point of the table must be one that was reached from close enough
    import warp_rbc.continuation as C
    from warp_rbc.errors import InstabilityError

    reached = {None: 0.0}
    calls = []

    def fake(make, param, value, x_prev, device="cpu"):
        start = reached[None] if x_prev is None else float(x_prev[0, 0])
        calls.append((start, value))
        if abs(value - start) > 50.0:
            raise InstabilityError(10, None, "inverted triangles")
        row = {"value": value, "axial_diameter_um": value, "transverse_diameter_um": 0.0,
               **{k: None for k in C.ROW_KEYS}}
        row["converged"] = True
        return row, np.full((4, 3), value), np.zeros((1, 3), int)

    monkeypatch.setattr(C, "solve_point", fake)
    # (the fake reads the start as the last settled point: no secant extrapolation here)
    rows = C.run_continuation(MILLS, "loads.0.force_pN", [0.0, 193.0], None, max_halvings=4, predictor="previous")
    assert [r["value"] for r in rows] == [0.0, 193.0] and all(r["converged"] for r in rows), (rows, calls)
    assert rows[1]["substeps"] >= 2 and not rows[1]["stopped"]
    assert abs(calls[-1][1] - calls[-1][0]) <= 50.0  # the last run reached 193 pN from a settled point
    starts = [s for s, _ in calls]
    assert starts == sorted(starts)  # every retry starts from the last settled point, never back
    # with too few halvings allowed the ramp stops at the point with the cause in its row
    calls.clear()
    rows = C.run_continuation(MILLS, "loads.0.force_pN", [0.0, 193.0, 10.0], None, max_halvings=1,
                              predictor="previous")
    assert len(rows) == 2 and not rows[1]["converged"] and "inverted triangles" in rows[1]["stopped"]


def test_the_secant_start_is_exact_for_a_linear_response():
    # x(F) = x0 + F d: the secant through two settled points predicts any third exactly; with no
    # earlier point of the same mesh it is the last point itself
    from warp_rbc.continuation import secant_start

    rng = np.random.default_rng(3)
    x0, d = rng.standard_normal((50, 3)), rng.standard_normal((50, 3))
    for f_old, f_prev, f_new in ((20.0, 40.0, 70.0), (100.0, 80.0, 75.0), (0.0, 16.0, 16.5)):
        got = secant_start(x0 + f_old * d, f_old, x0 + f_prev * d, f_prev, f_new)
        np.testing.assert_allclose(got, x0 + f_new * d, rtol=0, atol=1e-12)
    x = x0 + 5.0 * d
    assert secant_start(None, None, x, 5.0, 9.0) is x
    assert secant_start(np.zeros((12, 3)), 1.0, x, 5.0, 9.0) is x  # another mesh
    with pytest.raises(ValueError, match="predictor"):
        run_continuation(MILLS, "loads.0.force_pN", [1.0], None, predictor="tangent")


def test_a_warm_start_takes_its_step_from_the_shape_it_starts_on():
    # the stability limit of a stretched shape is below the rest shape's (the WLC springs stiffen
    # towards their contour length): FIRE's largest step must be half the limit where the run
    # starts, not half the rest shape's; an explicit solver.dt_s is kept as it is
    from warp_rbc import Simulation
    from warp_rbc.continuation import warm_start
    from warp_rbc.integrate import FireSolver, estimate_stiffness

    scene = load_scene(MILLS, {**QUICK, "loads.0.force_pN": 100.0}, check_run=True)
    sim = Simulation(scene)
    rest_limit = sim.solver.limit_s
    x = sim.model.rest_vertices_um * np.array([1.5, 0.8, 0.8])  # a stretched shape, 50 % along x
    warm_start(sim, x)
    np.testing.assert_allclose(sim.state.vertices_um(), x, rtol=0, atol=1e-12)
    limit = FireSolver.limit_of(estimate_stiffness(sim.model, sim.all_terms, positions_um=x))
    assert sim.solver.limit_s == pytest.approx(limit, rel=1e-9) and limit < 0.9 * rest_limit
    assert sim.solver.params.numpy()[0] == pytest.approx(0.5 * limit, rel=1e-9)  # FIRE's dt_max
    assert sim.stepper.solver is sim.solver
    explicit = Simulation(load_scene(MILLS, {**QUICK, "solver.dt_s": 1e-8}, check_run=True))
    warm_start(explicit, x)
    assert explicit.solver.dt0_s == 1e-8 and explicit.solver.params.numpy()[0] == 1e-8


def test_the_secant_and_the_previous_start_reach_the_same_equilibrium():
    tight = {**QUICK, "solver.force_tolerance": 1e-7, "solver.shape_tolerance": 1e-8}
    secant = run_continuation(MILLS, "loads.0.force_pN", [40.0, 80.0, 120.0], None, overrides=tight)
    previous = run_continuation(MILLS, "loads.0.force_pN", [40.0, 80.0, 120.0], None, overrides=tight,
                                predictor="previous")
    assert all(r["converged"] for r in secant + previous)
    for a, b in zip(secant, previous):
        assert a["axial_diameter_um"] == pytest.approx(b["axial_diameter_um"], abs=2e-4)
        assert a["transverse_diameter_um"] == pytest.approx(b["transverse_diameter_um"], abs=2e-4)
        assert abs(a["volume_change_rel"]) < 1e-6


def test_an_unreachable_point_stops_the_ramp_with_its_cause():
    rows = run_continuation(MILLS, "loads.0.force_pN", [0.0, 193.0, 100.0], None,
                            overrides={**QUICK, "solver.max_steps": 30}, max_halvings=2)
    assert len(rows) == 2 and not rows[-1]["converged"]
    assert "not converged" in rows[-1]["stopped"] and "halved 2 times" in rows[-1]["stopped"]


def test_sweep_over_the_bead_force_is_a_continuation(tmp_path, capsys):
    # `warp-rbc sweep SCENE --param loads.0.force_pN`: one ramp, each force from the previous
    # equilibrium, into sweep.csv; the pull stretches the cell along x and narrows it across,
    # monotonically, with the volume held
    import csv

    from warp_rbc.cli import main

    out = tmp_path / "ramp"
    code = main(["sweep", "scenes/mills_stretch.toml", "--param", "loads.0.force_pN", "--values", "0,40,80",
                 "--out", str(out), "--set", "cell.mesh_level=2"])
    assert code == 0, capsys.readouterr().err
    rows = list(csv.DictReader((out / "sweep.csv").open()))
    assert [float(r["loads.0.force_pN"]) for r in rows] == [0.0, 40.0, 80.0]
    axial = [float(r["axial_diameter_um"]) for r in rows]
    transverse = [float(r["transverse_diameter_um"]) for r in rows]
    assert axial[0] < axial[1] < axial[2] and transverse[0] > transverse[1] > transverse[2]
    assert all(r["converged"] == "True" for r in rows)
    assert max(abs(float(r["volume_change_rel"])) for r in rows) < 1e-6
    assert "continuation" in capsys.readouterr().out
