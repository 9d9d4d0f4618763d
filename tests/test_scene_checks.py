"""The loader's checks of what a run needs (``check_run``): each combination the simulation
cannot run is refused with the key, message and allowed text the simulation used, before Warp
is imported; the new value ranges; presets and plain data from one place each.

References: the rest-shape distances of a point load are recomputed here with NumPy on trimesh's
icosphere; the ranges are physical bounds stated in docs/scenes.md."""

import ast
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from warp_rbc import bench
from warp_rbc.errors import SceneError
from warp_rbc.scene import (PRESETS, TimelinePoint, TrapSpec, check_scene, load_scene, plain_data, preset_values,
                            scene_from_dict)

ROOT = Path(__file__).resolve().parents[1]
SMALL = {"cell": {"mesh_level": 1}, "trap": {"rays_per_beam": 10}}
PHYSICAL = {"mode": "dynamic", "integrator": "overdamped"}


def refused(raw, **kw):
    with pytest.raises(SceneError) as err:
        scene_from_dict(raw, check_run=True, **kw)
    return err.value


def mesh_file(tmp_path):
    path = tmp_path / "cell.ply"
    trimesh.creation.icosphere(subdivisions=1, radius=3.0).export(path)
    return path


# ---- the checks moved from the simulation, with their messages


def test_floating_cell_needs_beams_physical_time_and_a_medium_drag():
    e = refused({"cell": {"mesh_level": 1}, "constraints": {"mode": "trap"}})
    assert (e.key, e.problem) == ("constraints.mode", "a cell floating in the trap needs beams")
    e = refused({**SMALL, "constraints": {"mode": "trap"}})
    assert e.key == "constraints.mode" and "physical time" in e.problem and "'fire'" in e.problem
    assert e.allowed == 'solver.mode = "dynamic" with integrator = "damped" | "overdamped"'
    e = refused({**SMALL, "constraints": {"mode": "trap"}, "solver": PHYSICAL, "medium": {"viscosity_mPa_s": 0.0}})
    assert (e.key, e.problem, e.allowed) == ("medium.viscosity_mPa_s", "a floating cell needs the medium's Stokes drag",
                                             "a viscosity > 0")
    ok = scene_from_dict({**SMALL, "constraints": {"mode": "trap"}, "solver": PHYSICAL}, check_run=True)
    assert ok.floating and ok.coupling_mode == "dynamic"


def test_beam_schedule_needs_physical_time():
    timeline = {"timeline": [{"t_s": 0.1, "power_mW": 0.0}], "rays_per_beam": 10}
    for solver in ({"mode": "iterative"}, {"mode": "dynamic", "integrator": "fire"}, {"mode": "static",
                                                                                     "integrator": "damped"}):
        e = refused({"cell": {"mesh_level": 1}, "trap": timeline, "solver": solver})
        assert e.key == "trap.timeline" and e.problem.startswith("a beam schedule runs in physical time")
    scene_from_dict({"cell": {"mesh_level": 1}, "trap": timeline, "solver": PHYSICAL}, check_run=True)
    # without check_run the scene still loads (the simulation refuses it)
    assert scene_from_dict({"trap": timeline, "solver": {"mode": "iterative"}}).trap.timeline


def test_analytic_mode_needs_a_sphere(tmp_path):
    path = mesh_file(tmp_path)
    raw = {"cell": {"shape": "mesh", "mesh_file": str(path)}, "trap": {"rays_per_beam": 10},
           "solver": {"mode": "analytic"}}
    e = refused(raw)
    assert (e.key, e.problem, e.allowed) == ("solver.mode", "analytic mode is the membrane theory of a sphere",
                                             'cell.shape = "sphere", or another mode')
    # without beams nothing is coupled: the membrane relaxes under its loads ("equilibrium")
    no_beams = scene_from_dict({"cell": raw["cell"], "solver": {"mode": "analytic"}}, check_run=True)
    assert no_beams.coupling_mode == "equilibrium"


def test_explicit_physical_integrators_need_a_drag():
    still = {"medium": {"viscosity_mPa_s": 0.0}, "cell": {"mesh_level": 1, "viscosity_mPa_s": 0.0}}
    for integrator in ("damped", "overdamped"):
        e = refused({**still, "solver": {"integrator": integrator}})
        assert (e.key, e.allowed) == ("medium.viscosity_mPa_s", "a viscosity > 0")
        assert e.problem == f"the {integrator} integrator needs a viscous drag (medium + cytosol viscosity is 0)"
        # the cytosol alone gives a drag; the membrane viscosity's implicit solver needs none
        scene_from_dict({**still, "cell": {"mesh_level": 1, "viscosity_mPa_s": 1.0},
                         "solver": {"integrator": integrator}}, check_run=True)
        scene_from_dict({**still, "membrane": {"viscosity_pN_s_per_um": 0.1}, "solver": {"integrator": integrator}},
                        check_run=True)
    scene_from_dict({**still, "solver": {"integrator": "fire"}}, check_run=True)
    scene_from_dict({**still, "trap": {"rays_per_beam": 10}, "solver": {"integrator": "damped", "mode": "analytic"}},
                    check_run=True)  # membrane theory steps nothing


@pytest.mark.parametrize("level", [1, 3])
def test_point_load_must_reach_a_vertex_of_the_rest_shape(level):
    rho = 3.554
    v = np.asarray(trimesh.creation.icosphere(subdivisions=level, radius=rho).vertices)
    p = np.array([0.3, -0.2, rho + 0.4])
    nearest = np.linalg.norm(v - p, axis=1).min()
    load = {"kind": "point", "position_um": p.tolist(), "force_pN": [0.0, 0.0, 1.0]}
    e = refused({"cell": {"mesh_level": level}, "loads": [{"kind": "cos2"}, {**load, "radius_um": 0.999 * nearest}]})
    assert e.key == "loads[1].radius_um"
    assert f"(nearest at {nearest:.4g} µm)" in e.problem and e.allowed == f"a radius >= {nearest:.4g}"
    scene_from_dict({"cell": {"mesh_level": level}, "loads": [{**load, "radius_um": 1.001 * nearest}]}, check_run=True)


def test_point_load_on_a_mesh_file_uses_its_vertices(tmp_path):
    path = mesh_file(tmp_path)
    v = np.asarray(trimesh.load(path, force="mesh").vertices)
    p = v[0] * 1.2
    d = np.linalg.norm(v - p, axis=1).min()
    raw = {"cell": {"shape": "mesh", "mesh_file": path.name},
           "loads": [{"kind": "point", "position_um": p.tolist(), "radius_um": 0.9 * d}]}
    e = refused(raw, base_dir=tmp_path)
    assert e.key == "loads[0].radius_um" and f"{d:.4g}" in e.problem


def test_wave_optics_is_the_stress_of_a_sphere_in_the_analytic_or_static_coupling(tmp_path):
    for mode in ("analytic", "static"):
        s = scene_from_dict({**SMALL, "optics": {"model": "wave"}, "solver": {"mode": mode}}, check_run=True)
        assert s.optics.model == "wave"
    for mode in ("iterative", "dynamic"):
        e = refused({**SMALL, "optics": {"model": "wave"}, "solver": {"mode": mode}})
        assert e.key == "optics.model" and repr(mode) in e.problem
    e = refused({"cell": {"shape": "mesh", "mesh_file": str(mesh_file(tmp_path))}, "trap": {"rays_per_beam": 10},
                 "optics": {"model": "wave"}, "solver": {"mode": "static"}})
    assert e.key == "optics.model" and "sphere" in e.problem
    assert scene_from_dict({}).optics.model == "ray"
    assert refused({"optics": {"model": "mie"}}).key == "optics.model"


def test_timeline_order_is_one_check_for_the_loader_and_the_schedule():
    from warp_rbc.timeline import BeamTimeline

    points = [{"t_s": 1.0, "power_mW": 0.0}, {"t_s": 1.0, "power_mW": 5.0}]
    with pytest.raises(SceneError) as err:
        scene_from_dict({"trap": {"timeline": points}})
    assert err.value.key == "trap.timeline[1].t_s" and err.value.allowed == "times in increasing order"
    trap = TrapSpec(timeline=(TimelinePoint(t_s=2.0), TimelinePoint(t_s=1.0)))
    with pytest.raises(SceneError) as err:
        BeamTimeline.of_trap(trap)
    assert err.value.key == "trap.timeline[1].t_s"


def test_check_scene_refuses_a_scene_changed_after_loading():
    from dataclasses import replace

    scene = scene_from_dict({**SMALL, "solver": PHYSICAL}, check_run=True)
    bad = replace(scene, solver=replace(scene.solver, mode="iterative"),
                  trap=replace(scene.trap, timeline=(TimelinePoint(t_s=1.0, power_mW=0.0),)))
    with pytest.raises(SceneError, match="trap.timeline"):
        check_scene(bad)


def test_every_shipped_scene_passes_the_run_checks():
    paths = sorted((ROOT / "scenes").glob("*.toml"))
    assert len(paths) >= 10
    modes = {p.stem: load_scene(p, check_run=True).coupling_mode for p in paths}
    assert modes["validate_cos2"] == "equilibrium" and modes["paper_dual_trap_normal"] == "iterative"


def test_checks_run_before_warp_is_imported():
    code = ("import sys\nfrom warp_rbc.errors import SceneError\nfrom warp_rbc.scene import scene_from_dict\n"
            "bad = [{'cell': {'mesh_level': 1}, 'loads': [{'kind': 'point', 'position_um': [0, 0, 9]}]},\n"
            "       {'trap': {'rays_per_beam': 10}, 'constraints': {'mode': 'trap'}},\n"
            "       {'trap': {}, 'optics': {'model': 'wave'}}]\n"
            "for raw in bad:\n"
            "    try:\n        scene_from_dict(raw, check_run=True)\n    except SceneError as e:\n        print(e.key)\n"
            "print('warp' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["loads[0].radius_um", "constraints.mode", "optics.model", "False"]


# ---- value ranges


@pytest.mark.parametrize("dotted, value", [
    ("cell.radius_um", 1e300), ("cell.radius_um", 1e-300), ("cell.radius_um", 0.05), ("cell.radius_um", 150.0),
    ("cell.mesh_level", 0), ("cell.mesh_level", 7),
    ("trap.rays_per_beam", 1_000_000_000), ("trap.power_mW", 1e5), ("trap.seed", -1),
    ("membrane.Eh_uN_per_m", 1e300), ("trap.wavelength_nm", 1e-3), ("trap.NA", 3.5),
])
def test_values_outside_their_physical_range_are_refused(dotted, value):
    with pytest.raises(SceneError) as err:
        scene_from_dict({"trap": {}}, overrides={dotted: value})
    assert err.value.key == dotted and "out of range" in err.value.problem
    assert err.value.source == f"<scene> (--set {dotted})"  # reported as coming from --set


@pytest.mark.parametrize("dotted, value", [
    ("cell.radius_um", 0.1), ("cell.radius_um", 100.0), ("cell.mesh_level", 1), ("cell.mesh_level", 6),
    ("trap.rays_per_beam", 10_000_000), ("trap.power_mW", 2000.0), ("membrane.Eh_uN_per_m", 1e4),
    ("trap.seed", 0),
])
def test_values_at_the_ends_of_their_range_are_accepted(dotted, value):
    s = scene_from_dict({"trap": {}}, overrides={dotted: value})
    table, key = dotted.split(".")
    assert getattr(getattr(s, table), key) == value


def test_an_override_into_a_beam_entry_is_reported_from_set():
    with pytest.raises(SceneError) as err:
        scene_from_dict({"beams": [{}, {}]}, source="s.toml", overrides={"beams.1.rays": 0})
    assert (err.value.source, err.value.key) == ("s.toml (--set beams.1.rays)", "beams[1].rays")
    with pytest.raises(SceneError) as err:  # a bad value of the file itself names the file alone
        scene_from_dict({"beams": [{"rays": 0}]}, source="s.toml", overrides={"beams.0.power_mW": 1.0})
    assert err.value.source == "s.toml"


# ---- one preset resolver, one plain-data helper, no geometry ↔ scene cycle


def test_presets_resolve_the_same_for_the_loader_and_the_bench():
    for name in PRESETS:
        with_trap = scene_from_dict({"trap": {}, "solver": {"preset": name}})
        values = preset_values(name, has_trap=True, n_beams=0)
        assert with_trap.trap.rays_per_beam == values["trap.rays_per_beam"] == PRESETS[name]["trap"]["rays_per_beam"]
        assert with_trap.cell.mesh_level == values["cell.mesh_level"]
        beams = scene_from_dict({"beams": [{}, {}, {"rays": 7}], "solver": {"preset": name}})
        assert [b.rays for b in beams.beams] == [PRESETS[name]["trap"]["rays_per_beam"]] * 2 + [7]
        assert bench.preset_overrides(beams, name) == {"solver.preset": name,
                                                       **preset_values(name, has_trap=False, n_beams=3)}
        assert not any(k.startswith("trap.") for k in preset_values(name, has_trap=False, n_beams=3))
        assert "cell.mesh_level" not in preset_values(name, True, 0, mesh_level=False)


def test_plain_data_for_toml_json_and_usd():
    data = {"a": (1, 2), "b": None, "c": np.arange(3), "d": np.float64(0.5), "e": (), 4: [None, np.int32(7)]}
    assert plain_data(data) == {"a": [1, 2], "c": [0, 1, 2], "d": 0.5, "e": [], "4": [7]}
    assert type(plain_data(data)["d"]) is float and type(plain_data(data)["4"][0]) is int
    assert "e" not in plain_data(data, drop_empty=True)
    import warp_rbc.usd_export as usd

    assert not hasattr(usd, "_plain")


def test_geometry_imports_no_scene_code():
    tree = ast.parse((ROOT / "warp_rbc" / "geometry.py").read_text())
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert "scene" not in imported and not any(m and m.endswith("scene") for m in imported)


def test_forces_command_follows_optics_model(tmp_path):
    # a sphere of x = 2π n₁ρ/λ ≈ 29: the ray and the Lorenz–Mie axial force of the dual trap agree to
    # a few per cent (ray optics is the large-sphere limit of the wave stress)
    import json

    from warp_rbc.cli import main

    scene = ROOT / "scenes" / "paper_fig3.toml"
    common = ["--set", "solver.mode=static", "--set", "cell.mesh_level=2", "--set", "output.plots=false", "--quiet"]
    fz = {}
    for model in ("ray", "wave"):
        out = tmp_path / model
        assert main(["forces", str(scene), "--set", f"optics.model={model}", "--out", str(out), *common]) == 0
        s = json.loads((out / "summary.json").read_text())
        assert s["scene"]["optics"]["model"] == model
        fz[model] = s["net_optical_force_pN"][2]
    assert (s["rays_traced"], s["interface_events"]) == (0, 0)  # no rays in the wave stress
    assert fz["wave"] == pytest.approx(fz["ray"], rel=0.05)
