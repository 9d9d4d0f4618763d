"""Creep and recovery in physical time: ``scenes/relaxation.toml`` (level 4, 2 × 2 500 rays,
finite-strain Kelvin–Voigt membrane taken implicitly) run as shipped, with its outputs; the wall
time of set-up (viscous operator, factorization, stability limit) and of the run, simulated
seconds per wall second, steps, retraces, factorizations and conjugate-gradient iterations,
where the run's time went (profiled by function), and the fitted recovery time of
mode_amplitude against η_m/μ. ``--viscosities`` runs the scene once per η_m and prints the
τ-against-η table (τ of mode_amplitude, of the shape parameter, η_m/μ). ``--compare`` runs the
scene in one process with the levers of the solve taken one at a time: the former
preconditioner (SuperLU in float64, ``BAND_ENTRIES_LIMIT = 0``) and step (τ/25 to the end,
``recovery_steps = 0``); the block-Cholesky preconditioner held in float32; then as shipped
(with the recovery stride: τ/5 from one τ after the light goes off), side by side. ``--host``
runs it in one process with the band factor's blocks held whole (``band_cholesky.PANELS = 1``,
the former storage) and as shipped, twice each, alternating, after a warm-up with the outputs.

    python benchmarks/bench_relaxation.py [--scene scenes/relaxation.toml] [--set key=value ...]
                                          [--profile] [--viscosities 0.35,0.7,1.4] [--compare]
                                          [--host] [--warm] [--recycled-steps N] [--recovery-steps N]

Kernels are compiled (or loaded from the cache) by a short warm-up run first, not counted; the
outputs' libraries (matplotlib, USD) are first used in the timed run, as in a fresh
``warp-rbc run``, unless ``--warm`` writes outputs in the warm-up too.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import tempfile
import time
from pathlib import Path

import numpy as np

from warp_rbc import band_cholesky, viscous
from warp_rbc.scene import load_scene
from warp_rbc.simulation import Simulation

ROOT = Path(__file__).resolve().parents[1]
#: (file, function) whose cumulative time the profile reports: the candidates of the run's cost
PROFILED = {("viscous.py", "solve"): "implicit solve (CG + back-substitutions)",
            ("viscous.py", "_factor"): "factorisations", ("viscous.py", "jacobian"): "strain Jacobians J(x)",
            ("optics.py", "trace"): "ray traces", ("recorder.py", "row"): "history rows (smooth-fit measures)",
            ("base.py", "assemble"): "force terms", ("base.py", "check_health"): "health checks",
            ("viscous.py", "_power_limit"): "stability limit (set-up)",
            ("base.py", "finish"): "recovery analysis and figure"}


def run_once(scene, profile: bool = False, recycled_steps: int | None = None, recovery_steps: int | None = None,
             band_limit: int | None = None, factor_dtype=None, panels: int | None = None):
    """One run; the optional arguments override the solver's settings (viscous.py,
    band_cholesky.py) for it."""
    prof = cProfile.Profile() if profile else None
    saved = viscous.BAND_ENTRIES_LIMIT, viscous.PRECONDITIONER_DTYPE
    saved_panels = band_cholesky.PANELS
    if band_limit is not None:
        viscous.BAND_ENTRIES_LIMIT = band_limit
    if factor_dtype is not None:
        viscous.PRECONDITIONER_DTYPE = factor_dtype
    if panels is not None:
        band_cholesky.PANELS = int(panels)
    t0, c0 = time.perf_counter(), time.process_time()
    if prof:
        prof.enable()
    try:
        sim = Simulation(scene)
    finally:
        viscous.BAND_ENTRIES_LIMIT, viscous.PRECONDITIONER_DTYPE = saved
    if recycled_steps is not None:
        sim.solver.recycled_steps = int(recycled_steps)
    if recovery_steps is not None:
        sim.solver.recovery_steps = int(recovery_steps)
    setup = time.perf_counter() - t0
    try:
        with tempfile.TemporaryDirectory() as out:
            s = sim.run(out_dir=out, quiet=True).summary
    finally:
        band_cholesky.PANELS = saved_panels
    total = time.perf_counter() - t0
    s["cpu_time_s"] = time.process_time() - c0  # this process's CPU seconds (every thread's)
    if prof:
        prof.disable()
    return sim, s, setup, total, prof


def where_the_time_went(prof) -> list[tuple[str, float]]:
    stats = pstats.Stats(prof, stream=io.StringIO())
    out = {}
    for (file, _, name), (_, _, _, cum, _) in stats.stats.items():
        key = (Path(file).name, name)
        if key in PROFILED and "warp_rbc" in file:
            out[PROFILED[key]] = max(out.get(PROFILED[key], 0.0), cum)
    return sorted(out.items(), key=lambda kv: -kv[1])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default=str(ROOT / "scenes" / "relaxation.toml"))
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--profile", action="store_true", help="also print where the run's time went")
    ap.add_argument("--viscosities", help="comma-separated membrane.viscosity_pN_s_per_um values: the τ-η table")
    ap.add_argument("--recycled-steps", type=int, help="solutions recycled in the solve's deflation (0: rigid motions alone)")
    ap.add_argument("--recovery-steps", type=int, help="steps per τ once the light is off for good (0: the nominal step)")
    ap.add_argument("--compare", action="store_true", help="the former solve and step, then each lever, side by side")
    ap.add_argument("--host", action="store_true",
                    help="the band factor's blocks held whole (the former storage) against as shipped")
    ap.add_argument("--warm", action="store_true",
                    help="the warm-up writes its outputs too: matplotlib and USD imported before the run "
                         "is timed, as in a process that runs many scenes (a sweep, a fit)")
    args = ap.parse_args(argv)
    overrides = dict(item.split("=", 1) for item in args.set)
    small = {**overrides, "cell.mesh_level": 2, "trap.rays_per_beam": 100, "solver.max_steps": 30}
    Simulation(load_scene(args.scene, {**small, "output.usd": False, "output.plots": False})).run(quiet=True)
    if args.warm or args.host:  # --host: not in its first variant either
        t0 = time.perf_counter()
        with tempfile.TemporaryDirectory() as out:
            Simulation(load_scene(args.scene, small)).run(out_dir=out, quiet=True)
        print(f"warm-up with outputs (their libraries' first use included): {time.perf_counter() - t0:.2f} s")
    if args.viscosities:
        print("eta_m (pN s/um) | eta_m/mu (ms) | tau mode_amplitude (ms) | tau shape parameter (ms) | local decay (ms)")
        for eta in (float(v) for v in args.viscosities.split(",")):
            scene = load_scene(args.scene, {**overrides, "membrane.viscosity_pN_s_per_um": eta})
            _, s, _, _, _ = run_once(scene)
            fit = s.get("relaxation") or {}
            sp = fit.get("shape_parameter", {})
            ld = fit.get("local_decay_range_s", [float("nan")] * 2)
            print(f"{eta:.4g} | {s['retardation_time_s'] * 1e3:.4g} | {fit.get('tau_s', [float('nan')])[0] * 1e3:.4g} | "
                  f"{sp.get('tau_s', [float('nan')])[0] * 1e3:.4g} | {ld[0] * 1e3:.4g}-{ld[1] * 1e3:.4g}")
        return
    scene = load_scene(args.scene, overrides)
    if args.compare:
        variants = [("former: SuperLU float64, tau/25 throughout",
                     dict(band_limit=0, factor_dtype=np.float64, recovery_steps=0)),
                    ("block Cholesky float32, tau/25 throughout", dict(recovery_steps=0)),
                    ("as shipped (recovery tau/%d)" % viscous.STEPS_PER_RETARDATION_RECOVERY, {})]
    elif args.host:
        variants = [("as shipped", {}), ("band blocks whole", dict(panels=1))] * 2
    else:
        over = {k: v for k, v in (("recycled_steps", args.recycled_steps), ("recovery_steps", args.recovery_steps))
                if v is not None}
        variants = [(", ".join(f"{k} = {v}" for k, v in over.items()) or "as shipped", over)]
    for label, over in variants:
        sim, s, setup, total, prof = run_once(scene, args.profile, **over)
        report(label, args.scene, scene, sim, s, setup, total, prof)


def report(label, scene_path, scene, sim, s, setup, total, prof):
    fit = s.get("relaxation") or {}
    solver = sim.solver.describe()
    print(f"[{label}] scene {Path(scene_path).name}: level {scene.cell.mesh_level} ({s['mesh_vertices']} vertices), "
          f"{s['rays_per_beam']} rays per beam, integrator {s['integrator']}, dt {s['dt_s']:.4g} s, "
          f"{solver.get('recycled_steps')} recycled steps")
    print(f"set-up {setup:.2f} s, run {s['wall_time_s']:.2f} s, total {total:.2f} s (CPU {s['cpu_time_s']:.2f} s)")
    print(f"simulated {s['sim_time_s']:.3f} s in {s['steps']} steps, {s['retraces']} retraces: "
          f"{s['sim_time_s'] / total:.3f} simulated s per wall s (the run alone {s['sim_time_s'] / s['wall_time_s']:.3f}); optics {s['optics_wall_time_s']:.2f} s; "
          f"{solver.get('factorizations')} factorisations, {solver.get('cg_iterations')} CG iterations, "
          f"{s['history_rows']} history rows, recovery stride {solver.get('recovery_stride')}")
    if "tau_s" in fit:
        ld = fit.get("local_decay_range_s", [float("nan")] * 2)
        print(f"recovery tau ({fit['column']}) {fit['tau_s'][0] * 1e3:.2f} +- {fit['tau_err_s'][0] * 1e3:.2f} ms "
              f"(eta_m/mu = {s['retardation_time_s'] * 1e3:.2f} ms), window {fit['window_s'][0]:.3f}-"
              f"{fit['window_s'][1]:.3f} s, local decay time {ld[0] * 1e3:.1f}-{ld[1] * 1e3:.1f} ms; "
              f"final major axis {s['major_axis_um']:.5f} um, z extent {s['z_extent_um']:.5f} um")
    if prof:
        for what, seconds in where_the_time_went(prof):
            print(f"  {what}: {seconds:.2f} s")

if __name__ == "__main__":
    main()
