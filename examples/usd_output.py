"""USD output of both examples, read back into a picture (example c).

* the bead of ``bead_single_beam.py`` recorded by Newton's own ``newton.viewer.ViewerUSD`` (its
  layout: ``/root/model/shapes/...`` with animated ``xformOp:translate``), the stage's
  ``metersPerUnit`` set to 10⁻⁶ afterwards (the model is in µm);
* the cell of ``cloth_dual_trap.py`` recorded by ``warp_rbc.newton.CellUsdRecorder`` (warp_rbc's
  ``cell.usdc`` layout: ``/World/Cell`` with animated points and the traction as
  ``primvars:traction_Pa`` / ``displayColor``, the beams under ``/World/Beams``).

Both files open in any USD viewer (``usdview``). The picture is drawn from the files alone (pxr):
the bead's path to the trap's equilibrium and the cell's outline in the x–z plane at three times.

Run (CPU, ≈ 30 s):  python examples/usd_output.py [--out DIR]
Writes ``bead_newton_viewer.usdc``, ``cloth_cell.usdc`` and ``usd_output.png``.
"""

from __future__ import annotations

import argparse
import importlib.util
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def _example(name):
    spec = importlib.util.spec_from_file_location(name, HERE / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def write(out: Path, level: int = 3) -> tuple[Path, Path]:
    from pxr import Usd, UsdGeom

    bead_path, cloth_path = out / "bead_newton_viewer.usdc", out / "cloth_cell.usdc"
    _example("bead_single_beam").run(level=level, usd_path=bead_path, release=False)
    stage = Usd.Stage.Open(str(bead_path))
    UsdGeom.SetStageMetersPerUnit(stage, 1e-6)
    stage.Save()
    _example("cloth_dual_trap").run(level=level, usd_path=cloth_path, quiet=True)
    return bead_path, cloth_path


def read_bead(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Time (s) and the bead's centre (µm) at every time code of Newton's USD file."""
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(path))
    prim = next(p for p in stage.Traverse() if p.GetTypeName() == "Sphere" and "/shapes/" in str(p.GetPath()))
    xf = UsdGeom.Xformable(prim)
    codes = xf.GetPrim().GetAttribute("xformOp:translate").GetTimeSamples()
    c = np.array([list(xf.ComputeLocalToWorldTransform(t).ExtractTranslation()) for t in codes])
    return np.asarray(codes) / stage.GetTimeCodesPerSecond(), c


def read_cloth(path: Path, slow_motion: float):
    """Frames {time (s): points (µm)} and faces of warp_rbc's USD layout (time code = t × 24 ×
    ``slow_motion``)."""
    from pxr import Usd, UsdGeom

    from warp_rbc.usd_export import read_points

    stage = Usd.Stage.Open(str(path))
    per_s = stage.GetTimeCodesPerSecond() * slow_motion
    faces = np.asarray(UsdGeom.Mesh(stage.GetPrimAtPath("/World/Cell")).GetFaceVertexIndicesAttr().Get()).reshape(-1, 3)
    return {code / per_s: x for code, x in read_points(path).items()}, faces


def outline_xz(x: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """The cut of the mesh by the plane y = 0: segments (S, 2, 2) in (x, z)."""
    segs = []
    for f in faces:
        p = x[f]
        y = p[:, 1]
        pts = []
        for i, j in ((0, 1), (1, 2), (2, 0)):
            if (y[i] > 0) != (y[j] > 0):
                s = y[i] / (y[i] - y[j])
                q = p[i] + s * (p[j] - p[i])
                pts.append((q[0], q[2]))
        if len(pts) == 2:
            segs.append(pts)
    return np.array(segs)


def plot(bead_path: Path, cloth_path: Path, png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    t, c = read_bead(bead_path)
    frames, faces = read_cloth(cloth_path, _example("cloth_dual_trap").USD_SLOW_MOTION)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    ax = axes[0]
    ax.plot(t * 1e3, c[:, 0], label="x")
    ax.plot(t * 1e3, c[:, 2], label="z")
    ax.set_xlabel("time (ms)")
    ax.set_ylabel("bead centre (µm)")
    ax.set_title(f"{bead_path.name} (Newton ViewerUSD)")
    ax.legend()
    ax = axes[1]
    times = sorted(frames)
    picks = [times[0], times[len(times) // 8], times[-1]]
    for t_s, color in zip(picks, ("0.6", "tab:blue", "tab:red")):
        segs = outline_xz(frames[t_s], faces)
        ax.add_collection(LineCollection(segs, colors=color, linewidths=1.5, label=f"t = {t_s * 1e3:.3f} ms"))
    ax.set_xlim(-4.5, 4.5), ax.set_ylim(-4.5, 4.5)
    ax.set_aspect("equal")
    ax.set_xlabel("x (µm)")
    ax.set_ylabel("z (µm)")
    ax.set_title(f"{cloth_path.name} (warp_rbc layout): y = 0 cut")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=ROOT / "runs" / "examples")
    a = p.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    bead, cloth = write(a.out)
    plot(bead, cloth, a.out / "usd_output.png")
    print(f"wrote {bead}, {cloth} and {a.out / 'usd_output.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
