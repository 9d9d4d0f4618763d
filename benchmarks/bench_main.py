"""The main job — ``warp-rbc run scenes/dual_trap_dynamic.toml`` — timed in-process, beside the
settings it had before (2 × 20 000 rays, a retrace every 20 steps), with each run's error against
the ``accurate`` reference of the same scene (level 5, 2 × 80 000 rays, 8 events, shape tolerance
1e-6, a retrace every 10 steps; ``--reference`` runs it, else the value it gave, below).

    python benchmarks/bench_main.py [--reference] [--repeat 3]

Kernels are compiled (or loaded from the cache) by a warm-up run first, not counted. Per run:
wall and CPU time of ``Simulation`` (its set-up, the stability estimate included) and ``run``
(outputs off), steps, retraces, the time in the tracer, and the relative error of the major axis
and z extent. On a machine shared with other jobs the CPU time is what the run costs one core.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

from warp_rbc.scene import load_scene
from warp_rbc.simulation import Simulation

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "scenes" / "dual_trap_dynamic.toml"
QUIET = {"output.usd": False, "output.plots": False}
#: ``--reference`` on this machine (smooth surface, the default normals): major axis, z extent (µm)
REFERENCE_UM = (7.49429, 7.61068)
VARIANTS = {"before (20 000 rays, every 20)": {"trap.rays_per_beam": 20000, "solver.retrace_every": 20},
            "the scene as shipped": {}}


def run(overrides: dict) -> dict:
    scene = load_scene(SCENE, {**QUIET, **overrides}, check_run=True)
    t0, c0 = time.perf_counter(), time.process_time()
    s = Simulation(scene).run(quiet=True).summary
    return {**s, "bench_wall_s": time.perf_counter() - t0, "bench_cpu_s": time.process_time() - c0}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reference", action="store_true", help="run the accurate reference first (minutes)")
    ap.add_argument("--repeat", type=int, default=1, help="runs of each variant (the fastest is reported)")
    args = ap.parse_args(argv)
    print(f"machine: {platform.processor() or platform.machine()}, Python {platform.python_version()}")
    run({"solver.max_steps": 40})  # warm-up: compile or load the kernels
    ref = REFERENCE_UM
    if args.reference:
        s = run({"solver.preset": "accurate", "cell.mesh_level": 5, "trap.rays_per_beam": 80000,
                 "optics.max_events": 8, "solver.shape_tolerance": 1e-6, "solver.retrace_every": 10})
        ref = (s["major_axis_um"], s["z_extent_um"])
        print(f"reference: major axis {ref[0]:.5f} µm, z extent {ref[1]:.5f} µm, {s['bench_wall_s']:.1f} s")
    print(f"{'run':<34}{'wall s':>8}{'cpu s':>7}{'steps':>7}{'traces':>8}{'optics s':>10}{'major %':>9}{'z %':>8}")
    walls = {}
    for name, overrides in VARIANTS.items():
        best = min((run(overrides) for _ in range(args.repeat)), key=lambda s: s["bench_wall_s"])
        walls[name] = best["bench_wall_s"]
        err = [100 * (best[k] / r - 1) for k, r in zip(("major_axis_um", "z_extent_um"), ref)]
        print(f"{name:<34}{best['bench_wall_s']:>8.2f}{best['bench_cpu_s']:>7.2f}{best['steps']:>7d}{best['retraces']:>8d}"
              f"{best['optics_wall_time_s']:>10.2f}{err[0]:>+9.4f}{err[1]:>+8.4f}")
    a, b = walls.values()
    print(f"speed-up of the scene as shipped over before: {a / b:.2f}×")
    return 0


if __name__ == "__main__":
    sys.exit(main())
