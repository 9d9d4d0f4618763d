"""Scene files: layering, overrides, and every kind of bad input refused before any work starts
(README "Command line": ``file:table.key: problem; allowed: ...``, exit status 2, nothing written)."""

import numpy as np
import pytest
import trimesh

from warp_rbc.cli import main
from warp_rbc.errors import SceneError
from warp_rbc.scene import load_scene, scene_from_dict

GOOD = """
title = "t"
[cell]
radius_um = 3.0
mesh_level = 2
[trap]
separation_um = 2.0
rays_per_beam = 200
[output]
plots = false
"""


def write(tmp_path, text, name="scene.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def write_mesh(tmp_path, mesh, name):
    path = tmp_path / name
    mesh.export(path)
    return path


def sphere_mesh():
    return trimesh.creation.icosphere(subdivisions=2, radius=3.0)


BAD = [
    ("[cell]\nradius = 3.0\n", "cell.radius", "unknown key"),
    ("[celll]\nradius_um = 3.0\n", "celll", "unknown table"),
    ('[cell]\nradius_um = "big"\n', "cell.radius_um", "expected a number"),
    ("[cell]\nradius_um = -1.0\n", "cell.radius_um", "out of range"),
    ("[cell]\nmesh_level = 2.5\n", "cell.mesh_level", "expected an integer"),
    ('[cell]\nshape = "cube"\n', "cell.shape", "unknown value"),
    ("[trap]\npower_mW = -5.0\n", "trap.power_mW", "out of range"),
    ("[trap]\nNA = 1.4\n", "trap.NA", "medium refractive index"),
    ("[trap]\nfill_factor = 0.0\n", "trap.fill_factor", "out of range"),
    ('[trap]\nfill_factor = "full"\n', "trap.fill_factor", "unknown value"),
    ("[trap]\nrays_per_beam = 0\n", "trap.rays_per_beam", "out of range"),
    ('[trap]\naperture_mapping = "cosine"\n', "trap.aperture_mapping", "unknown value"),
    ('[trap]\npolarizations = ["x", "z"]\n', "trap.polarizations", "out of range"),
    ("beams = []\n", "beams", "empty beam list"),
    ('[[beams]]\npolarization = "z"\n', "beams[0].polarization", "unknown value"),
    ("[[beams]]\ndirection = [0, 0, 0]\n", "beams[0].direction", "out of range"),
    ("[[beams]]\nfocus_um = [0, 0]\n", "beams[0].focus_um", "expected three numbers"),
    ("[trap]\n[[beams]]\n", "beams", "both [trap] and [[beams]]"),
    ("[membrane]\npoisson_ratio = 1.0\n", "membrane.poisson_ratio", "out of range"),
    ('[solver]\nmode = "magic"\n', "solver.mode", "unknown value"),
    ('[solver]\ndt_s = "soon"\n', "solver.dt_s", "unknown value"),
    ('[volume]\nmode = "penalty"\n', "volume.bulk_modulus_Pa", "bulk modulus"),
    ("[optics]\nmax_events = 0\n", "optics.max_events", "out of range"),
    ('[cell]\nshape = "mesh"\n', "cell.mesh_file", "needs a mesh file"),
    ('[cell]\nshape = "mesh"\nmesh_file = "missing.obj"\n', "cell.mesh_file", "cannot read"),
    ("[trap\n", "", "not valid TOML"),
]


@pytest.mark.parametrize("text, key, problem", BAD, ids=[b[1] or "toml" for b in BAD])
def test_bad_scene_is_refused_with_file_and_key(tmp_path, capsys, text, key, problem):
    path = write(tmp_path, text)
    out = tmp_path / "out"
    assert main(["forces", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert f"{path}:{key}" in err if key else str(path) in err
    assert problem in err
    assert not out.exists()


@pytest.mark.parametrize("make, problem", [
    (lambda m: trimesh.Trimesh(m.vertices, m.faces[:-1], process=False), "open"),
    (lambda m: trimesh.Trimesh(m.vertices, m.faces[:, ::-1], process=False), "inward"),
    (lambda m: trimesh.util.concatenate([m, trimesh.Trimesh(m.vertices, m.faces[:2], process=False)]), ""),
], ids=["open", "inward", "extra-faces"])
def test_bad_mesh_files_are_refused(tmp_path, capsys, make, problem):
    mesh_path = write_mesh(tmp_path, make(sphere_mesh()), "cell.ply")
    scene = write(tmp_path, f'[cell]\nshape = "mesh"\nmesh_file = "{mesh_path.name}"\n[trap]\n')
    assert main(["forces", str(scene), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert f"{scene}:cell.mesh_file" in err and problem in err
    assert not (tmp_path / "out").exists()


def test_non_manifold_mesh_is_refused(tmp_path):
    # two spheres sharing one edge's worth of faces: an edge used by four faces
    m = sphere_mesh()
    doubled = trimesh.Trimesh(np.vstack([m.vertices]), np.vstack([m.faces, m.faces[:1][:, [0, 1, 2]]]), process=False)
    from warp_rbc.geometry import Surface, check_closed

    with pytest.raises(SceneError, match="non-manifold|inconsistently"):
        check_closed(Surface(doubled.vertices, doubled.faces), "f.ply", "cell.mesh_file")


def test_good_mesh_file_loads_in_um(tmp_path):
    mesh_path = write_mesh(tmp_path, sphere_mesh(), "cell.obj")
    scene = load_scene(write(tmp_path, f'[cell]\nshape = "mesh"\nmesh_file = "{mesh_path.name}"\n'))
    from warp_rbc.geometry import surface_of_cell

    s = surface_of_cell(scene.cell, tmp_path)
    assert np.allclose(np.linalg.norm(s.vertices_um, axis=1), 3.0, atol=1e-5)


@pytest.mark.parametrize("sets, key, problem", [
    (["trap.bogus=1"], "trap.bogus", "unknown key"),
    (["trap.power_mW=-3"], "trap.power_mW", "out of range"),
    (["trap.separation_um=far"], "trap.separation_um", "expected a number"),
    (["noequals"], "noequals", "expected table.key=value"),
])
def test_bad_set_overrides_exit_2(tmp_path, capsys, sets, key, problem):
    path = write(tmp_path, GOOD)
    args = ["forces", str(path), "--out", str(tmp_path / "out")]
    for s in sets:
        args += ["--set", s]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert key in err and problem in err
    assert not (tmp_path / "out").exists()


def test_layering_defaults_file_overrides(tmp_path):
    path = write(tmp_path, GOOD)
    scene = load_scene(path, {"trap.separation_um": "3.8", "cell.mesh_level": 3, "trap.polarizations": '["y", "x"]'})
    assert scene.trap.separation_um == 3.8 and scene.cell.mesh_level == 3
    assert scene.cell.radius_um == 3.0  # from the file
    assert scene.medium.refractive_index == 1.335  # default
    assert [b.focus_um for b in scene.beams] == [(-1.9, 0.0, 0.0), (1.9, 0.0, 0.0)]
    assert [b.polarization for b in scene.beams] == ["y", "x"]
    # explicit keys override a preset; the preset fills the rest
    fast = scene_from_dict({"solver": {"preset": "fast", "retrace_every": 7}})
    assert fast.solver.retrace_every == 7 and fast.solver.force_tolerance == 1e-4


def test_resolved_scene_round_trips(tmp_path):
    import tomli_w

    scene = load_scene(write(tmp_path, GOOD + '[[loads]]\nkind = "cos2"\namplitude_Pa = 0.1\n'))
    again = scene_from_dict(scene.to_dict(), source=scene.source)
    assert again == scene
    beams = scene_from_dict({"beams": [{"focus_um": [1, 2, 3], "polarization": "circular"}]})
    text = tomli_w.dumps(beams.to_dict())
    import tomllib

    assert scene_from_dict(tomllib.loads(text)) == scene_from_dict(beams.to_dict())
