"""``warp-rbc export``: every frame of a run's cell.usdc as PLY, OBJ or VTK XML (+ a ParaView
.pvd), read back with meshio and trimesh and compared with the USD points and traction."""

import xml.etree.ElementTree as ET

import meshio
import numpy as np
import pytest
import trimesh

from warp_rbc.cli import main

SCENE = """title = "export"
[cell]
mesh_level = 2
[trap]
rays_per_beam = 500
[solver]
max_steps = 200
[output]
plots = false
usd = true
frame_every = 40
"""


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("export")
    (d / "s.toml").write_text(SCENE)
    assert main(["run", str(d / "s.toml"), "--out", str(d / "run"), "--quiet"]) == 0
    return d / "run"


def usd_frames(path):
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(path))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Cell"))
    faces = np.array(mesh.GetFaceVertexIndicesAttr().Get()).reshape(-1, 3)
    tr = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("traction_Pa")
    codes = mesh.GetPointsAttr().GetTimeSamples()
    return (faces, [(t, np.array(mesh.GetPointsAttr().Get(t)), np.array(tr.Get(t))) for t in codes],
            stage.GetTimeCodesPerSecond())


def test_vtk_frames_and_pvd_equal_the_usd(run_dir):
    assert main(["export", str(run_dir), "--format", "vtk", "--quiet"]) == 0
    faces, frames, tcps = usd_frames(run_dir / "cell.usdc")
    assert len(frames) >= 3
    out = run_dir / "export"
    entries = ET.parse(out / "cell.pvd").getroot().find("Collection").findall("DataSet")
    assert [float(e.get("timestep")) for e in entries] == [t / tcps for t, _, _ in frames]
    for e, (_, points, traction) in zip(entries, frames):
        m = meshio.read(out / e.get("file"))
        assert np.array_equal(m.points, points.astype(np.float64))  # float32 in USD, exactly representable
        assert np.array_equal(m.cells_dict["triangle"], faces)
        assert np.array_equal(m.point_data["traction_Pa"], traction.astype(np.float64))
    assert any(np.any(t != 0) for _, _, t in frames)  # the traction is there to compare
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")]


def test_ply_read_by_trimesh_and_meshio_and_obj_geometry(run_dir, tmp_path):
    faces, frames, _ = usd_frames(run_dir / "cell.usdc")
    assert main(["export", str(run_dir), "--format", "ply", "--out", str(tmp_path / "ply"), "--quiet"]) == 0
    assert main(["export", str(run_dir), "--format", "obj", "--out", str(tmp_path / "obj"), "--quiet"]) == 0
    for k, (_, points, traction) in enumerate(frames):
        ply = tmp_path / "ply" / f"frame_{k:04d}.ply"
        tm = trimesh.load(ply, process=False)
        assert np.array_equal(np.asarray(tm.vertices), points.astype(np.float64))
        assert np.array_equal(np.asarray(tm.faces), faces)
        assert np.array_equal(meshio.read(ply).point_data["traction_Pa"], traction.astype(np.float64))
        obj = trimesh.load(tmp_path / "obj" / f"frame_{k:04d}.obj", process=False)
        assert np.allclose(np.asarray(obj.vertices), points, rtol=0, atol=1e-6)  # OBJ is text
        assert np.array_equal(np.asarray(obj.faces), faces)
    rows = (tmp_path / "ply" / "frames.csv").read_text().splitlines()
    assert rows[0] == "file,time_code,playback_time_s" and len(rows) == len(frames) + 1


@pytest.mark.parametrize("args, key", [
    (["export", "{d}/nothing", "--format", "vtk"], "no such run folder"),
    (["export", "{d}", "--format", "vtk"], "cell.usdc: no USD stage"),
])
def test_export_refuses_a_folder_without_a_stage(tmp_path, capsys, args, key):
    assert main([a.format(d=tmp_path) for a in args]) == 2
    err = capsys.readouterr().err
    assert key in err and len(err.strip().splitlines()) == 1 and not (tmp_path / "export").exists()


def test_gif_animation_has_a_frame_per_usd_frame(run_dir, tmp_path):
    from PIL import Image

    _, frames, _ = usd_frames(run_dir / "cell.usdc")
    assert main(["export", str(run_dir), "--format", "gif", "--out", str(tmp_path / "gif"), "--quiet"]) == 0
    with Image.open(tmp_path / "gif" / "cell.gif") as im:
        assert im.n_frames == min(len(frames), 48) and im.size[0] > 200
