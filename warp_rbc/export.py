"""``warp-rbc export RUN --format ply|obj|vtk|gif``: a run's frames as per-frame meshes for ParaView,
MeshLab, Blender or any mesh tool, read from the run's ``cell.usdc`` (the time-sampled points,
the topology and ``primvars:traction_Pa``) and written with meshio
(https://github.com/nschloe/meshio) into ``RUN/export/`` (or ``--out``):

- ``ply``: ``frame_NNNN.ply`` (vertex property ``traction_Pa``);
- ``obj``: ``frame_NNNN.obj`` (geometry only: OBJ has no per-vertex data);
- ``vtk``: ``frame_NNNN.vtu`` (VTK XML unstructured grid, point data ``traction_Pa``) and
  ``cell.pvd``, the ParaView collection that plays them at their time (``timestep`` = the USD
  time code / ``timeCodesPerSecond``: seconds of playback, which is simulated time ×
  ``output.slow_motion`` in a time-resolved run);
- ``gif``: ``cell.gif``, a short animation for any image viewer (warp_rbc.render: at most 48
  frames, coloured over the stage's ``traction_range_Pa``).

``frames.csv`` maps each file to its USD time code (and that playback time). Lengths in µm, as
in the stage. Every file is written atomically; the folder is held while it is written."""

from __future__ import annotations

from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from .errors import SceneError
from .io import OutputFolder, atomic_write, atomic_write_csv, atomic_write_text

FORMATS = {"ply": ".ply", "obj": ".obj", "vtk": ".vtu", "gif": ".gif"}
MESHIO_FORMAT = {"ply": "ply", "obj": "obj", "vtk": "vtu"}


def read_stage(path) -> dict:
    """The cell of a stage file: ``faces`` (F, 3), ``frames`` [(time code, points (V, 3) float32,
    traction (V,) float32 or None)], ``time_codes_per_second``."""
    from pxr import Sdf, Usd, UsdGeom

    from .usd_export import CELL_PATH

    try:
        layer = Sdf.Layer.OpenAsAnonymous(str(path))
    except Exception:  # pxr's Tf.ErrorException: not a stage of any USD format
        layer = None
    if layer is None:
        raise SceneError(str(path), "", "not a readable USD stage", "a run's cell.usdc")
    stage = Usd.Stage.Open(layer)
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath(CELL_PATH))
    if not mesh:
        raise SceneError(str(path), CELL_PATH, "the stage has no cell mesh", "a stage written by warp-rbc run")
    counts = np.array(mesh.GetFaceVertexCountsAttr().Get(), dtype=np.int64)
    if counts.size == 0 or np.any(counts != 3):
        raise SceneError(str(path), CELL_PATH, "the cell is not a triangle mesh", "a stage written by warp-rbc run")
    faces = np.array(mesh.GetFaceVertexIndicesAttr().Get(), dtype=np.int32).reshape(-1, 3)
    points = mesh.GetPointsAttr()
    traction = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("traction_Pa")
    frames = []
    for t in points.GetTimeSamples():
        tr = traction.Get(t) if traction else None
        frames.append((float(t), np.array(points.Get(t), dtype=np.float32),
                       None if tr is None else np.array(tr, dtype=np.float32)))
    if not frames:
        raise SceneError(str(path), CELL_PATH, "the stage has no frames", "a stage with time-sampled points")
    rng = layer.customLayerData.get("traction_range_Pa")
    return {"faces": faces, "frames": frames, "time_codes_per_second": float(stage.GetTimeCodesPerSecond()),
            "traction_range_Pa": tuple(float(v) for v in rng) if rng is not None else None}


def _pvd(entries) -> str:
    lines = ['<?xml version="1.0"?>', '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
             "  <Collection>"]
    for seconds, name in entries:
        lines.append(f'    <DataSet timestep="{seconds!r}" group="" part="0" file={quoteattr(name)}/>')
    lines += ["  </Collection>", "</VTKFile>", ""]
    return "\n".join(lines)


def export_run(run_dir, fmt: str, out_dir=None) -> Path:
    """Export every frame of ``run_dir/cell.usdc`` as ``fmt`` into ``out_dir`` (default
    ``run_dir/export``); returns the folder."""
    import meshio

    if fmt not in FORMATS:
        raise SceneError("--format", str(fmt), "unknown format", ", ".join(FORMATS))
    run_dir = Path(run_dir)
    stage_path = run_dir / "cell.usdc" if run_dir.is_dir() else run_dir
    if not stage_path.is_file():
        raise SceneError(str(run_dir), "cell.usdc", "no USD stage here", "a run folder written with output.usd = true")
    data = read_stage(stage_path)
    out = Path(out_dir) if out_dir is not None else stage_path.parent / "export"
    if fmt == "gif":
        from .render import render_animation

        with OutputFolder(out, "export", fresh=False):
            render_animation(out / "cell.gif", data["frames"], data["faces"], data.get("traction_range_Pa"),
                             data["time_codes_per_second"])
        return out
    width = max(4, len(str(len(data["frames"]) - 1)))
    rows, entries = [], []
    with OutputFolder(out, "export", fresh=False):
        for k, (code, points, traction) in enumerate(data["frames"]):
            name = f"frame_{k:0{width}d}{FORMATS[fmt]}"
            point_data = {} if traction is None or fmt == "obj" else {"traction_Pa": traction.astype(np.float64)}
            mesh = meshio.Mesh(points.astype(np.float64), [("triangle", data["faces"])], point_data=point_data)

            def write(tmp: Path, mesh=mesh) -> None:
                meshio.write(str(tmp), mesh, file_format=MESHIO_FORMAT[fmt],
                             **({"binary": True} if fmt == "ply" else {}))

            atomic_write(out / name, write)
            seconds = code / data["time_codes_per_second"]
            rows.append([name, code, seconds])
            entries.append((seconds, name))
        if fmt == "vtk":
            atomic_write_text(out / "cell.pvd", _pvd(entries))
        atomic_write_csv(out / "frames.csv", ["file", "time_code", "playback_time_s"], rows)
    return out
