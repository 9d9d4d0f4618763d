"""The USD animation export (README, "Command line"; docs/architecture.md): stage layout and metadata, the registered
validators, exact read-back, atomic checkpoints that survive a killed writer, and bad paths."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
import tomllib
from dataclasses import dataclass

import numpy as np
import pytest
from pxr import Sdf, Usd, UsdGeom, UsdValidation

from warp_rbc.geometry import icosphere
from warp_rbc.usd_export import UsdRecorder, read_points, traction_colors, validate_stage

SURFACE = icosphere(3.0, 2)
V = SURFACE.n_vertices


@dataclass
class Beam:
    focus_um: tuple
    direction: tuple
    power_mW: float


BEAMS = (Beam((-2.5, 0.0, 0.0), (0.0, 0.0, 1.0), 89.0), Beam((2.5, 0.0, 0.0), (0.0, 0.0, 1.0), 89.0))
SCENE = {
    "title": "usd test",
    "cell": {"shape": "sphere", "radius_um": 3.0, "mesh_level": 2},
    "trap": {"polarizations": ["x", "y"], "power_mW": 89.0, "jitter": False},
    "beams": [{"focus_um": [-2.5, 0.0, 0.0], "power_mW": 89.0}, {"focus_um": [2.5, 0.0, 0.0], "power_mW": 89.0}],
    "solver": {"dt_s": "auto", "max_steps": 200000, "retrace_every": 20},
}


def deformed(k: int) -> np.ndarray:
    """A synthetic deformation: stretch along x growing with frame k, plus a small ripple."""
    p = SURFACE.vertices_um.copy()
    p[:, 0] *= 1.0 + 0.02 * k
    p[:, 1:] *= 1.0 - 0.01 * k
    return p + 0.01 * np.sin(3.0 * p + k)[:, ::-1]


def traction(k: int) -> np.ndarray:
    return (k + 1) * SURFACE.vertices_um[:, 0] ** 2 - 2.0


def record(path, n=5, **kw) -> UsdRecorder:
    rec = UsdRecorder(path, SURFACE.faces, beams=BEAMS, scene_dict=SCENE, version="9.9.9",
                      time_codes_per_second=10.0, frames_per_second=5.0, **kw)
    for k in range(n):
        rec.add_frame(float(2 * k), deformed(k), traction_Pa=traction(k))
    return rec


def open_stage(path) -> Usd.Stage:
    return Usd.Stage.Open(Sdf.Layer.OpenAsAnonymous(str(path)))


def test_stage_layout_topology_metadata_and_layer_data(tmp_path):
    path = record(tmp_path / "cell.usdc").save()
    stage = open_stage(path)
    assert stage.GetDefaultPrim().GetPath() == Sdf.Path("/World")
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Cell"))
    assert mesh and mesh.GetPrim().IsA(UsdGeom.Mesh)
    assert list(mesh.GetFaceVertexCountsAttr().Get()) == [3] * SURFACE.n_faces
    assert np.array_equal(np.array(mesh.GetFaceVertexIndicesAttr().Get()), SURFACE.faces.reshape(-1))
    assert mesh.GetFaceVertexIndicesAttr().GetNumTimeSamples() == 0  # topology written once
    assert mesh.GetPointsAttr().GetNumTimeSamples() == 5
    assert mesh.GetNormalsAttr().GetNumTimeSamples() == 5
    assert mesh.GetExtentAttr().GetNumTimeSamples() == 5
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert UsdGeom.GetStageMetersPerUnit(stage) == pytest.approx(1e-6, rel=1e-12)
    assert stage.GetTimeCodesPerSecond() == 10.0 and stage.GetFramesPerSecond() == 5.0
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (0.0, 8.0)
    beams = [p for p in stage.GetPrimAtPath("/World/Beams").GetChildren()]
    assert len(beams) == 2
    for prim, beam in zip(beams, BEAMS):
        assert prim.GetChild("Focus").IsA(UsdGeom.Sphere) and prim.GetChild("Axis").IsA(UsdGeom.BasisCurves)
        focus = UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(Usd.TimeCode(4.0)).ExtractTranslation()
        assert np.allclose(focus, beam.focus_um)
    data = stage.GetRootLayer().customLayerData
    assert data["version"] == "9.9.9" and data["generator"] == "warp_rbc"
    assert tomllib.loads(data["scene_toml"]) == SCENE
    scene = data["scene"]
    assert scene["title"] == "usd test" and scene["cell"]["mesh_level"] == 2
    assert list(scene["trap"]["polarizations"]) == ["x", "y"] and scene["trap"]["jitter"] is False
    assert list(scene["beams"]["1"]["focus_um"]) == [2.5, 0.0, 0.0]  # a list of tables: index keys
    assert data["traction_colormap"] == "viridis" and data["traction_normalization"] == "per_frame"


def test_every_registered_validator_reports_no_error(tmp_path):
    path = record(tmp_path / "cell.usdc").save()
    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    names = sorted(v.GetMetadata().name for v in validators)
    print(f"{len(names)} validators: {', '.join(names)}")
    assert len(names) >= 10
    issues = validate_stage(path)
    for e in issues:
        print("validator", e.GetValidator().GetMetadata().name if e.GetValidator() else "?", e.GetType(), e.GetMessage())
    errors = [e for e in issues if e.GetType() == UsdValidation.ValidationErrorType.Error]
    assert not errors, [e.GetMessage() for e in errors]
    # the validators do run: a bare stage without defaultPrim, upAxis or metersPerUnit fails them
    bare = Usd.Stage.CreateInMemory()
    UsdGeom.Xform.Define(bare, "/World")
    bare_errors = [e for e in validate_stage(bare) if e.GetType() == UsdValidation.ValidationErrorType.Error]
    assert bare_errors


def test_read_back_points_exact_normals_unit_traction_and_colors(tmp_path):
    path = record(tmp_path / "cell.usdc").save()
    frames = read_points(path)
    assert sorted(frames) == [0.0, 2.0, 4.0, 6.0, 8.0]
    for k, t in enumerate(sorted(frames)):
        assert frames[t].dtype == np.float32
        assert np.array_equal(frames[t], deformed(k).astype(np.float32))
    stage = open_stage(path)  # keep the stage alive while its prims are used
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Cell"))
    pv = UsdGeom.PrimvarsAPI(mesh)
    tr, color = pv.GetPrimvar("traction_Pa"), mesh.GetDisplayColorPrimvar()
    assert tr.GetInterpolation() == UsdGeom.Tokens.vertex and color.GetInterpolation() == UsdGeom.Tokens.vertex
    assert mesh.GetNormalsInterpolation() == UsdGeom.Tokens.vertex
    for k in range(5):
        t = Usd.TimeCode(2.0 * k)
        n = np.array(mesh.GetNormalsAttr().Get(t))
        assert n.shape == (V, 3) and np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-6)
        p = frames[2.0 * k]
        assert np.all(np.einsum("ij,ij->i", n, p - p.mean(0)) > 0)  # outward
        assert len(tr.Get(t)) == V and len(color.Get(t)) == V
        assert np.array_equal(np.array(tr.Get(t)), traction(k).astype(np.float32))
        ext = np.array(mesh.GetExtentAttr().Get(t))
        assert np.array_equal(ext, np.stack([p.min(0), p.max(0)]))
        lo, hi = mesh.GetPrim().GetAttribute("warp_rbc:displayColorRange_Pa").Get(t)
        assert (lo, hi) == pytest.approx((traction(k).min(), traction(k).max()), rel=1e-6)


def test_traction_colors_are_the_colormap_resampled_and_linearised_every_call():
    """The colours of a frame: COLORMAP resampled to COLORMAP_ENTRIES colours (matplotlib, built
    here afresh), sRGB → linear (IEC 61966-2-1) — the same values, bit for bit, on every call
    (the resampled map is built once per process)."""
    from matplotlib import colormaps
    from matplotlib.colors import LinearSegmentedColormap

    from warp_rbc.usd_export import COLORMAP, COLORMAP_ENTRIES

    t = np.linspace(-7.0, 7.0, 301)
    table = LinearSegmentedColormap.from_list("ref", colormaps[COLORMAP].colors, N=COLORMAP_ENTRIES)
    c = table(np.clip((t + 5.0) / 10.0, 0.0, 1.0))[:, :3]
    ref = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4).astype(np.float32)
    for _ in range(2):
        assert np.array_equal(traction_colors(t, -5.0, 5.0), ref)


def test_fixed_traction_range_and_per_frame_beam_update(tmp_path):
    rec = record(tmp_path / "cell.usdc", n=3, traction_range_Pa=(-5.0, 5.0))
    moved = (Beam((-2.0, 0.0, 1.0), (0.0, 1.0, 1.0), 50.0), BEAMS[1])
    rec.add_frame(6.0, deformed(3), traction_Pa=np.full(V, 10.0), beams=moved)
    rec.add_frame(8.0, deformed(4))  # no traction: recorded as zero; beams keep their last state
    stage = open_stage(rec.save())
    assert stage.GetRootLayer().customLayerData["traction_normalization"] == "fixed"
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Cell"))
    color = mesh.GetDisplayColorPrimvar()
    assert np.allclose(np.array(color.Get(6.0)), traction_colors(np.full(V, 5.0), -5.0, 5.0))  # clipped at hi
    assert np.allclose(np.array(color.Get(8.0)), traction_colors(np.zeros(V), -5.0, 5.0))
    assert not np.any(UsdGeom.PrimvarsAPI(mesh).GetPrimvar("traction_Pa").Get(8.0))
    beam0 = UsdGeom.Xformable(stage.GetPrimAtPath("/World/Beams/Beam_0"))
    where = {t: beam0.ComputeLocalToWorldTransform(Usd.TimeCode(t)).ExtractTranslation() for t in (0, 4, 6, 8)}
    assert np.allclose(where[0], BEAMS[0].focus_um) and np.allclose(where[4], BEAMS[0].focus_um)
    assert np.allclose(where[6], moved[0].focus_um) and np.allclose(where[8], moved[0].focus_um)
    power = beam0.GetPrim().GetAttribute("warp_rbc:power_mW")
    assert power.Get(4.0) == 89.0 and power.Get(6.0) == 50.0
    axis = np.array(UsdGeom.BasisCurves(stage.GetPrimAtPath("/World/Beams/Beam_0/Axis")).GetPointsAttr().Get(6.0))
    assert np.allclose(np.cross(axis[1] - axis[0], [0.0, 1.0, 1.0]), 0.0, atol=1e-5)
    errors = [e for e in validate_stage(stage) if e.GetType() == UsdValidation.ValidationErrorType.Error]
    assert not errors
    with pytest.raises(ValueError, match="beams"):
        rec.add_frame(9.0, deformed(5), beams=moved[:1])


CHILD = textwrap.dedent("""
    import sys, time
    sys.path.insert(0, {tests!r})
    from test_usd_export import BEAMS, SCENE, SURFACE, deformed, traction
    from warp_rbc.usd_export import UsdRecorder
    rec = UsdRecorder({path!r}, SURFACE.faces, beams=BEAMS, scene_dict=SCENE, version="9.9.9")
    start = time.monotonic()
    k = 0
    while time.monotonic() - start < 20.0:
        rec.add_frame(float(k), deformed(k), traction_Pa=traction(k))
        k += 1
        if k % 2 == 0:
            rec.save()
            print("saved", k, flush=True)
    sys.exit(3)
""")


def test_save_is_atomic_and_checkpoints_survive_sigkill(tmp_path):
    # a checkpoint after frame 3, then more frames: each save is a complete stage, no leftovers
    path = tmp_path / "cell.usdc"
    rec = record(path, n=4)
    rec.save()
    assert len(read_points(path)) == 4 and open_stage(path).GetEndTimeCode() == 6.0
    assert sorted(os.listdir(tmp_path)) == ["cell.usdc"]
    assert path.stat().st_mode & 0o777 != 0o600  # not the private mode of a temporary file
    rec.add_frame(8.0, deformed(4))
    rec.save()
    assert len(read_points(path)) == 5 and open_stage(path).GetEndTimeCode() == 8.0

    # a writer killed with SIGKILL while it keeps recording and checkpointing every 2 frames
    out = tmp_path / "killed"
    out.mkdir()
    target = out / "cell.usdc"
    code = CHILD.format(tests=os.path.dirname(__file__), path=str(target))
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, cwd=out)
    try:
        saved = 0
        for line in child.stdout:
            saved = int(line.split()[1])
            if saved >= 4:
                time.sleep(0.01)  # let it get back into add_frame/save
                os.kill(child.pid, signal.SIGKILL)
                break
        child.wait(timeout=30)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert child.returncode == -signal.SIGKILL, "the writer ended before it was killed"
    assert saved >= 4
    frames = read_points(target)
    n = len(frames)
    assert n >= saved and n % 2 == 0  # a whole checkpoint, never a partial one
    assert sorted(frames) == [float(k) for k in range(n)]
    for k in range(n):
        assert np.array_equal(frames[float(k)], deformed(k).astype(np.float32))
    stage = open_stage(target)
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (0.0, float(n - 1))
    assert stage.GetRootLayer().customLayerData["version"] == "9.9.9"
    # a save cut short leaves only hidden temporaries beside the target (ours, or USD's own inside it)
    leftovers = [f for f in os.listdir(out) if f != "cell.usdc"]
    assert all(f.startswith(".wrbc-tmp.") and ".cell.usdc." in f for f in leftovers), leftovers
    from warp_rbc.io import remove_temporaries

    remove_temporaries(out)  # what the next writer of the folder does: the killed writer's are gone
    assert os.listdir(out) == ["cell.usdc"]
    again = UsdRecorder(target, SURFACE.faces)  # a new run writes over it
    again.add_frame(0.0, deformed(0))
    again.save()
    assert len(read_points(target)) == 1


def test_missing_parent_folder_is_created(tmp_path):
    path = tmp_path / "a" / "b" / "cell.usdc"
    assert record(path, n=2).save() == path
    assert len(read_points(path)) == 2


def test_unwritable_target_raises_oserror_and_leaves_nothing(tmp_path):
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("x")
    with pytest.raises(OSError):
        record(blocker / "cell.usdc", n=1).save()
    with pytest.raises(IsADirectoryError):
        UsdRecorder(tmp_path, SURFACE.faces)
    with pytest.raises(ValueError, match="must end in"):
        UsdRecorder(tmp_path / "cell.txt", SURFACE.faces)
    if os.geteuid() != 0:  # root writes into read-only folders
        locked = tmp_path / "locked"
        locked.mkdir()
        locked.chmod(0o500)
        try:
            with pytest.raises(OSError):
                record(locked / "cell.usdc", n=1).save()
            assert os.listdir(locked) == []
        finally:
            locked.chmod(0o700)


def test_frames_must_increase_and_match_the_mesh(tmp_path):
    rec = record(tmp_path / "cell.usdc", n=2)
    with pytest.raises(ValueError, match="increase"):
        rec.add_frame(2.0, deformed(2))
    with pytest.raises(ValueError, match="shape"):
        rec.add_frame(3.0, deformed(2)[:-1])
    with pytest.raises(ValueError, match="traction"):
        rec.add_frame(3.0, deformed(2), traction_Pa=np.zeros(V + 1))
    rec.add_frame(3.0, deformed(2))
    assert sorted(read_points(rec.save())) == [0.0, 2.0, 3.0]


# ----------------------------------------------------------------------------- a run's stage
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
#: the relaxation scene made small: level 2, 1 000 rays, the separation ramped 5.07 → 3.0 µm
#: over 0.1–0.2 s, the light off at 0.3 s, 0.45 s simulated (USD code = t × 24 × slow_motion 10)
RELAXATION_SETS = ["cell.mesh_level=2", "trap.rays_per_beam=1000", "solver.duration_s=0.45", "output.plots=false",
                   "output.frame_every=5"]
TIMELINE = """[[trap.timeline]]
t_s = 0.1
[[trap.timeline]]
t_s = 0.2
separation_um = 3.0
interpolation = "linear"
[[trap.timeline]]
t_s = 0.3
power_mW = 0.0
"""


@pytest.fixture(scope="module")
def relaxation_stage(tmp_path_factory):
    from warp_rbc.cli import main

    d = tmp_path_factory.mktemp("relaxation")
    text = open(os.path.join(ROOT, "scenes", "relaxation.toml"), encoding="utf-8").read()
    start = text.index("[[trap.timeline]]")
    end = text.index("[solver]")
    (d / "scene.toml").write_text(text[:start] + TIMELINE + text[end:])
    args = ["run", str(d / "scene.toml"), "--out", str(d / "run"), "--quiet"]
    for item in RELAXATION_SETS:
        args += ["--set", item]
    assert main(args) == 0
    return open_stage(d / "run" / "cell.usdc")


def beam_attrs(stage, i):
    prim = stage.GetPrimAtPath(f"/World/Beams/Beam_{i}")
    return (prim.GetAttribute("warp_rbc:power_mW"), UsdGeom.Imageable(prim).GetVisibilityAttr(),
            UsdGeom.Xformable(prim).GetOrderedXformOps()[0].GetAttr())


def test_run_beams_follow_the_schedule_power_visibility_and_position(relaxation_stage):
    stage = relaxation_stage
    codes = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Cell")).GetPointsAttr().GetTimeSamples()
    per_s = 24.0 * 10.0
    off, ramp0 = 0.3 * per_s, 0.1 * per_s
    after = [t for t in codes if t >= off - 1e-9]
    assert len(after) >= 2 and any(t < ramp0 for t in codes)
    for i, sign in ((0, -1.0), (1, 1.0)):
        power, vis, translate = beam_attrs(stage, i)
        probes = sorted(set(after) | set(power.GetTimeSamples()) | {off, off + 0.5, codes[-1]})
        for t in (t for t in probes if t >= off - 1e-9):
            assert power.Get(t) == 0.0 and vis.Get(t) == UsdGeom.Tokens.invisible, t  # light off at 0.3 s
        for t in (t for t in codes if t < off - 1e-6):
            assert power.Get(t) == pytest.approx(89.0) and vis.Get(t) == UsdGeom.Tokens.inherited, t
        # the focus: D = 5.07 µm to 0.1 s, a linear ramp to 3.0 µm at 0.2 s, held
        for t_s, d in ((0.05, 5.07), (0.1, 5.07), (0.15, 4.035), (0.2, 3.0), (0.4, 3.0)):
            x = translate.Get(t_s * per_s)[0]
            assert x == pytest.approx(sign * d / 2, abs=1e-6), (t_s, x)
        # a step stays a step between frames: just before the light-off knot the power is still on
        assert power.Get(off - 2e-3) == pytest.approx(89.0)


def test_run_colours_map_one_traction_to_one_colour_in_every_frame(relaxation_stage):
    stage = relaxation_stage
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Cell"))
    pv = UsdGeom.PrimvarsAPI(mesh)
    codes = mesh.GetPointsAttr().GetTimeSamples()
    data = stage.GetRootLayer().customLayerData
    lo, hi = data["traction_range_Pa"]
    assert data["traction_normalization"] == "fixed" and hi > lo
    rng_attr = mesh.GetPrim().GetAttribute("warp_rbc:displayColorRange_Pa")
    t_all, c_all = [], []
    for t in codes:
        assert tuple(rng_attr.Get(t)) == pytest.approx((lo, hi), rel=1e-6)
        t_all.append(np.array(pv.GetPrimvar("traction_Pa").Get(t)))
        c_all.append(np.array(mesh.GetDisplayColorPrimvar().Get(t)))
    traction_all = np.concatenate(t_all)
    assert lo <= traction_all.min() and traction_all.max() <= hi + 1e-6 * (hi - lo)
    assert np.any(traction_all > 0.5 * hi) and np.all(t_all[-1] == 0)  # loaded, then dark after light-off
    # an independent statement of "one colour, one traction": vertices of different frames with the
    # same traction (to 1e-4 of the range) carry the same colour
    frame = np.concatenate([np.full(len(x), k) for k, x in enumerate(t_all)])
    colours = np.concatenate(c_all)
    order = np.argsort(traction_all)
    ts, fs, cs = traction_all[order], frame[order], colours[order]
    close = (np.diff(ts) < 1e-4 * (hi - lo)) & (fs[1:] != fs[:-1])
    assert close.sum() > 100
    assert np.max(np.abs(cs[1:][close] - cs[:-1][close])) < 2e-3
    assert not validate_errors(stage)


def validate_errors(stage):
    return [e for e in validate_stage(stage) if e.GetType() == UsdValidation.ValidationErrorType.Error]
