"""Per-step cost of the Newton plugin against warp_rbc's own retrace at the same ray count.

The cell of scenes/dual_trap_dynamic.toml (level 4 mesh, 2562 vertices, 2 beams × 20 000 rays,
the ``balanced`` preset) is traced on a stretched shape:

* ``warp_rbc retrace``: what the dynamic coupling does at a retrace — ``OpticalTracer.trace`` on
  the current vertices (BVH refitted) and the vertex forces copied into the membrane's force array;
* ``plugin apply``: ``RadiationForce.apply(state)`` retracing at every call (the vertices gathered
  from ``state.particle_q``, the same trace, the forces added into ``state.particle_f``);
* ``plugin apply, retrace_every = 10``: the same averaged over ten calls (one trace, ten adds);
* ``Newton step``: ``SolverSemiImplicit.step`` of the cloth with the pressure and drag terms,
  without the light, for scale.

Each row is the median of ``--repeat`` timings after one warm-up call (kernels compiled and
loaded before timing). Run:  taskset -c 0 python benchmarks/bench_newton.py [--level 4] [--rays 20000]
(needs ``pip install "warp-rbc[newton]"``).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def median_time(fn, repeat: int) -> float:
    fn()
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--level", type=int, default=4)
    p.add_argument("--rays", type=int, default=20000, help="rays per beam")
    p.add_argument("--repeat", type=int, default=7)
    a = p.parse_args(argv)

    import newton
    import warp as wp

    import warp_rbc as wr
    from warp_rbc.newton import InteriorPressure, MediumDrag, RadiationForce, add_cell
    from warp_rbc.optics import OpticalTracer

    scene = wr.load_scene(ROOT / "scenes" / "dual_trap_dynamic.toml",
                          {"cell.mesh_level": a.level, "trap.rays_per_beam": a.rays})
    b = newton.ModelBuilder(gravity=(0.0, 0.0, 0.0))
    cell = add_cell(b, scene, mass_scale=40.0)
    model = b.finalize(device="cpu")
    model.particle_grid = None
    x = cell.rest_vertices_um * np.array([1.05, 0.975, 0.975])  # a stretched shape
    state, out = model.state(), model.state()
    state.particle_q.assign(x.astype(np.float32))
    n1, n2 = scene.medium.refractive_index, scene.cell.refractive_index

    tracer = OpticalTracer(cell.rest_vertices_um, cell.faces, scene.beams, n1, n2, scene.optics)
    forces = wp.zeros(cell.n_vertices, dtype=wp.vec3d, device="cpu")

    def own_retrace():
        f = tracer.trace(x)
        forces.assign(f.vertex_force_pN)

    every = RadiationForce(model, scene.beams, n_medium=n1, n_cell=n2, optics=scene.optics, retrace_every=1)
    tenth = RadiationForce(model, scene.beams, n_medium=n1, n_cell=n2, optics=scene.optics, retrace_every=10)

    def plugin():
        every.apply(state)

    def plugin_ten():
        for _ in range(10):
            tenth.apply(state)

    solver = newton.solvers.SolverSemiImplicit(model, enable_tri_contact=False)
    pressure = InteriorPressure(model, bulk_modulus_Pa=2000.0)
    drag = MediumDrag(model)

    def newton_step():
        state.clear_forces()
        pressure.apply(state)
        drag.apply(state)
        solver.step(state, out, None, None, 1e-9)

    rows = [
        ("warp_rbc retrace (trace + copy)", median_time(own_retrace, a.repeat)),
        ("plugin apply (retrace every call)", median_time(plugin, a.repeat)),
        ("plugin apply, retrace_every = 10 (per call)", median_time(plugin_ten, a.repeat) / 10),
        ("Newton step, no light (pressure + drag + solver)", median_time(newton_step, a.repeat)),
    ]
    rays = len(tracer.rays)
    print(f"level {a.level} ({cell.n_vertices} vertices, {len(cell.faces)} faces), {rays} rays "
          f"({a.rays} per beam, x/y polarized), median of {a.repeat}")
    print("| per step | time (ms) | vs warp_rbc retrace |")
    print("|---|---|---|")
    base = rows[0][1]
    for name, t in rows:
        print(f"| {name} | {t * 1e3:.1f} | {t / base:.3f} |")


if __name__ == "__main__":
    main()
