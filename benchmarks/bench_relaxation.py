"""Creep and recovery in physical time: ``scenes/relaxation.toml`` (level 4, 2 × 20 000 rays,
membrane viscosity taken implicitly) run as shipped, with its outputs; the wall time of set-up
(sparse viscous operator, factorization, stability limit) and of the run, simulated seconds per
wall second, steps and retraces, and the fitted recovery time against η_m/μ.

    python benchmarks/bench_relaxation.py [--scene scenes/relaxation.toml] [--set key=value ...]

Kernels are compiled (or loaded from the cache) by a short warm-up run first, not counted.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from warp_rbc.scene import load_scene
from warp_rbc.simulation import Simulation

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default=str(ROOT / "scenes" / "relaxation.toml"))
    ap.add_argument("--set", action="append", default=[])
    args = ap.parse_args(argv)
    overrides = dict(item.split("=", 1) for item in args.set)
    warm = load_scene(args.scene, {**overrides, "cell.mesh_level": 2, "trap.rays_per_beam": 100,
                                   "output.usd": False, "output.plots": False, "solver.max_steps": 30})
    Simulation(warm).run(quiet=True)
    scene = load_scene(args.scene, overrides)
    t0 = time.perf_counter()
    sim = Simulation(scene)
    setup = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as out:
        s = sim.run(out_dir=out, quiet=True).summary
    total = time.perf_counter() - t0
    fit = s.get("relaxation") or {}
    print(f"scene {Path(args.scene).name}: level {scene.cell.mesh_level} ({s['mesh_vertices']} vertices), "
          f"{s['rays_per_beam']} rays per beam, integrator {s['integrator']}, dt {s['dt_s']:.4g} s")
    print(f"set-up {setup:.2f} s, run {s['wall_time_s']:.2f} s, total {total:.2f} s (target <= 60 s)")
    print(f"simulated {s['sim_time_s']:.3f} s in {s['steps']} steps, {s['retraces']} retraces: "
          f"{s['sim_time_s'] / total:.3f} simulated s per wall s; optics {s['optics_wall_time_s']:.2f} s")
    if "tau_s" in fit:
        print(f"recovery tau {fit['tau_s'][0] * 1e3:.2f} +- {fit['tau_err_s'][0] * 1e3:.2f} ms "
              f"(eta_m/mu = {s['retardation_time_s'] * 1e3:.2f} ms); fitted from t = {fit['t0_s']:.3f} s, "
              f"recovery simulated to t = {s['sim_time_s']:.3f} s "
              f"({(s['sim_time_s'] - 1.0) / s['retardation_time_s']:.1f} tau after the light went off)")


if __name__ == "__main__":
    main()
