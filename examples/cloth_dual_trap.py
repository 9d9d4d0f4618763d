"""The swollen red blood cell as a Newton cloth, stretched by the dual trap (example b).

The cell of ``scenes/dual_trap_dynamic.toml`` (ρ = 3.554 µm, Eh = 15.99 µN/m, ν = 0.5,
κ = 0.2 pN·µm; two 89 mW beams 5.07 µm apart) is built as a Newton cloth mesh
(``warp_rbc.newton.add_cell``: triangle and hinge stiffnesses from the membrane's), filled with an
interior pressure that keeps its volume (``InteriorPressure``, bulk modulus 2 kPa), damped by the
medium's drag (``MediumDrag``, η = 1 mPa·s) and stepped by Newton's ``SolverSemiImplicit`` while
``RadiationForce`` retraces the rays on the moving mesh every ``retrace_every`` steps. The
centroid is held (its drift removed after each step, as warp_rbc's ``constraints.mode = "free"``
removes rigid motion): the cell moves as a whole on the trap's time γ/k ≈ 10 ms, its shape on
≈ 0.1 ms. The run stops at a steady shape: the largest vertex force below ``force_tolerance`` ×
Eh × mean edge and the major axis still to 10⁻⁵ µm over the last retrace interval.

Run (CPU, ≈ 1 min at the defaults):  python examples/cloth_dual_trap.py [--out DIR] [--usd]
Writes ``cloth_dual_trap.png`` (major axis against time, the stretched shape coloured by the
traction), ``cloth_dual_trap.json`` (the measures) and with --usd ``cloth_dual_trap.usdc``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "scenes" / "dual_trap_dynamic.toml"
USD_SLOW_MOTION = 1000.0  # the shape settles in ~5 ms: a viewer plays 1 ms of it in 1 s


def run(level: int = 3, rays_per_beam: int = 5000, retrace_every: int = 10, max_steps: int = 4000,
        mass_scale: float = 40.0, bulk_modulus_Pa: float = 2000.0, force_tolerance: float = 2e-3,
        usd_path: Path | None = None, device: str = "cpu", quiet: bool = False) -> dict:
    """Stretch the cell to its steady shape; returns the history and the final measures."""
    import newton

    import warp_rbc as wr
    from warp_rbc.newton import CellUsdRecorder, InteriorPressure, MediumDrag, RadiationForce, add_cell, cell_measures

    scene = wr.load_scene(SCENE, {"cell.mesh_level": level, "trap.rays_per_beam": rays_per_beam})
    builder = newton.ModelBuilder(gravity=(0.0, 0.0, 0.0))
    cell = add_cell(builder, scene, mass_scale=mass_scale)
    model = builder.finalize(device=device)
    model.particle_grid = None  # the membrane's own forces only: no particle-particle contact
    solver = newton.solvers.SolverSemiImplicit(model, enable_tri_contact=False)
    light = RadiationForce(model, scene.beams, n_medium=scene.medium.refractive_index,
                           n_cell=scene.cell.refractive_index, optics=scene.optics, retrace_every=retrace_every)
    pressure = InteriorPressure(model, bulk_modulus_Pa=bulk_modulus_Pa)
    drag = MediumDrag(model, viscosity_mPa_s=scene.medium.viscosity_mPa_s)

    # explicit step: half the smaller of the drag's limit 2m/γ and the stiffest mode's 2/ω, with
    # the stiffness per vertex bounded by 8 K_area (the triangles) + 3 K_bulk A_v/ρ (the pressure)
    m_v = cell.mass_pN_s2_per_um / cell.n_vertices
    gamma_v = drag.gamma_pN_s_per_um / cell.n_vertices
    area_v = 4 * np.pi * scene.cell.radius_um**2 / cell.n_vertices
    k_max = 8.0 * cell.stiffness["tri_ka"] + 3.0 * bulk_modulus_Pa * area_v / scene.cell.radius_um
    dt = 0.5 * min(2.0 * m_v / gamma_v, 2.0 * np.sqrt(m_v / k_max))

    s0, s1 = model.state(), model.state()
    center0 = cell.rest_vertices_um.mean(axis=0)
    eh_edge = scene.membrane.Eh_uN_per_m * float(np.mean(np.linalg.norm(
        cell.rest_vertices_um[cell.faces[:, 0]] - cell.rest_vertices_um[cell.faces[:, 1]], axis=1)))
    rec = CellUsdRecorder(usd_path, cell, beams=scene.beams, scene=scene, slow_motion=USD_SLOW_MOTION) if usd_path else None
    hist = {"t_s": [], "major_axis_um": [], "z_extent_um": [], "residual": [], "volume_change_rel": []}
    if rec is not None:
        rec.add(s0, 0.0)
    start = time.perf_counter()
    steady, last_axis, step = False, None, 0
    for step in range(1, max_steps + 1):
        s0.clear_forces()
        light.apply(s0)
        pressure.apply(s0)
        drag.apply(s0)
        solver.step(s0, s1, None, None, dt)
        # s0.particle_f now holds every force of the step: the residual of the shape
        f = s0.particle_f.numpy()
        s0, s1 = s1, s0
        x = s0.particle_q.numpy()
        shift = x.mean(axis=0) - center0  # hold the centroid (no rigid drift)
        s0.particle_q.assign(x - shift)
        v = s0.particle_qd.numpy()
        s0.particle_qd.assign(v - v.mean(axis=0))
        if step % retrace_every == 0:
            xm = s0.particle_q.numpy().astype(np.float64)
            if not np.all(np.isfinite(xm)):
                raise wr.InstabilityError(step, step * dt, "non-finite vertex positions")
            meas = cell_measures(xm, cell)
            res = float(np.max(np.linalg.norm(f - f.mean(axis=0), axis=1)) / eh_edge)
            for k in ("major_axis_um", "z_extent_um", "volume_change_rel"):
                hist[k].append(meas[k])
            hist["t_s"].append(step * dt)
            hist["residual"].append(res)
            if rec is not None:
                rec.add(xm, step * dt, traction_Pa=light.last.vertex_traction_Pa)
            if not quiet and step % (10 * retrace_every) == 0:
                print(f"step {step}: t = {step * dt * 1e3:.3f} ms, major axis {meas['major_axis_um']:.4f} µm, "
                      f"residual {res:.2e}")
            if last_axis is not None and res < force_tolerance and abs(meas["major_axis_um"] - last_axis) < 1e-5:
                steady = True
                break
            last_axis = meas["major_axis_um"]
    wall = time.perf_counter() - start
    final = cell_measures(s0, cell)
    if rec is not None:
        rec.save()
    return {"steady": steady, "steps": step, "dt_s": dt, "wall_time_s": wall, "retraces": light.retraces,
            "trace_time_s": light.trace_time_s, "rays": len(light.tracer.rays), "vertices": cell.n_vertices,
            "final": final, "history": hist, "stiffness": cell.stiffness, "mass_pN_s2_per_um": cell.mass_pN_s2_per_um,
            "traction_Pa": light.last.vertex_traction_Pa, "vertices_um": cell_vertices_of(s0, cell), "faces": cell.faces}


def cell_vertices_of(state, cell):
    from warp_rbc.newton import cell_vertices

    return cell_vertices(state, cell)


def plot(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import cm, colors

    h = result["history"]
    fig = plt.figure(figsize=(10, 4.2))
    ax = fig.add_subplot(1, 2, 1)
    t_ms = np.asarray(h["t_s"]) * 1e3
    ax.plot(t_ms, h["major_axis_um"], label="major axis (x)")
    ax.plot(t_ms, h["z_extent_um"], label="z extent")
    ax.set_xlabel("time (ms)")
    ax.set_ylabel("extent (µm)")
    ax.set_title("Newton cloth + warp_rbc optics: dual trap")
    ax.legend()
    ax3 = fig.add_subplot(1, 2, 2, projection="3d")
    x, f, tr = result["vertices_um"], result["faces"], result["traction_Pa"]
    face_tr = tr[f].mean(axis=1)
    norm = colors.Normalize(vmin=face_tr.min(), vmax=face_tr.max())
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    poly = Poly3DCollection(x[f], facecolors=cm.viridis(norm(face_tr)), edgecolor="none")
    ax3.add_collection3d(poly)
    lim = np.abs(x).max()
    ax3.set_xlim(-lim, lim), ax3.set_ylim(-lim, lim), ax3.set_zlim(-lim, lim)
    ax3.view_init(elev=20, azim=-60)
    ax3.set_box_aspect((1, 1, 1))
    ax3.set_title(f"steady shape: {result['final']['deformation_percent']:+.2f} % (colour: traction, Pa)")
    fig.colorbar(cm.ScalarMappable(norm=norm, cmap="viridis"), ax=ax3, shrink=0.6, label="traction (Pa)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=ROOT / "runs" / "examples")
    p.add_argument("--level", type=int, default=3)
    p.add_argument("--rays", type=int, default=5000, help="rays per beam")
    p.add_argument("--usd", action="store_true", help="also write cloth_dual_trap.usdc (warp_rbc's layout)")
    a = p.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    r = run(level=a.level, rays_per_beam=a.rays, usd_path=a.out / "cloth_dual_trap.usdc" if a.usd else None)
    plot(r, a.out / "cloth_dual_trap.png")
    keep = {k: v for k, v in r.items() if k not in ("traction_Pa", "vertices_um", "faces")}
    (a.out / "cloth_dual_trap.json").write_text(json.dumps(keep, indent=1, default=float))
    fin = r["final"]
    print(f"{'steady' if r['steady'] else 'NOT steady'} after {r['steps']} steps ({r['wall_time_s']:.1f} s, "
          f"{r['retraces']} traces): major axis {fin['major_axis_um']:.4f} µm ({fin['deformation_percent']:+.2f} %), "
          f"z extent {fin['z_extent_um']:.4f} µm, volume change {fin['volume_change_rel']:+.1e}")
    return 0 if r["steady"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
