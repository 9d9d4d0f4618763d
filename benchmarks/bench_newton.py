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

Each row is the median of ``--repeat`` timings, the functions called in turns, after one warm-up
call each (kernels compiled and loaded before timing); the last row is the plugin's time outside
the tracer's own ``trace`` (its wall time subtracted). Run:  taskset -c 0 python benchmarks/bench_newton.py [--level 4] [--rays 20000]
(needs ``pip install "warp-rbc[newton]"``).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def median_times(fns, repeat: int) -> list[float]:
    """Median wall time of each function, called in turns (A, B, C, A, B, C, …) so that a busy
    machine slows them alike; one warm-up call each first."""
    for fn in fns:
        fn()
    times = [[] for _ in fns]
    for _ in range(repeat):
        for fn, ts in zip(fns, times):
            t = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t)
    return [statistics.median(ts) for ts in times]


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

    overhead = []

    def plugin_overhead():  # the plugin's own work around the trace: gather, copies, scatter
        t = time.perf_counter()
        every.apply(state)
        overhead.append(time.perf_counter() - t - every.last.wall_time_s)

    t_own, t_plugin, t_ten, t_step = median_times([own_retrace, plugin, plugin_ten, newton_step], a.repeat)
    median_times([plugin_overhead], a.repeat)
    rows = [
        ("warp_rbc retrace (trace + copy)", t_own),
        ("plugin apply (retrace every call)", t_plugin),
        ("plugin apply, retrace_every = 10 (per call)", t_ten / 10),
        ("Newton step, no light (pressure + drag + solver)", t_step),
        ("plugin's own work around the trace (gather, copies, add)", statistics.median(overhead)),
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
