"""Benchmark: a 2-parameter fit (Eh, ρ) of the 6-point normal-cell curve in ``iterative`` mode at
the balanced preset (scenes/paper_dual_trap_normal.toml as it is), the paper's Fig. 7a regime.

The data are synthesized by the same iterative model at the paper's values (Eh = 15.99 µN/m,
ρ = 3.554 µm; docs/physics.md §2) without noise, with std_um = 0.05 µm; the fit starts 10 % off
(``--start-factor``). Prints the forward-run count, the warm-started runs and the wall time.

    .venv/bin/python benchmarks/bench_fit.py [--executor local] [--start-factor 1.1] [--quick]

``--quick``: mesh level 3 and 8000 rays per beam (a smoke run of the same pipeline)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "scenes" / "paper_dual_trap_normal.toml"
TRUTH = {"membrane.Eh_uN_per_m": 15.99, "cell.radius_um": 3.554}


def main() -> None:
    import warp_rbc  # noqa: F401  (first: it sets the BLAS threads before numpy loads)
    import numpy as np
    from warp_rbc.executors import make_runner
    from warp_rbc.fit import fit, synthesize
    from warp_rbc.sweep import PAPER_SEPARATIONS_UM

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--executor", default="local", help="local[:N] or dask:ADDRESS (default: all cores)")
    ap.add_argument("--start-factor", type=float, default=1.1, help="start = truth × this (default 1.1)")
    ap.add_argument("--quick", action="store_true", help="mesh level 3, 8000 rays per beam")
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args()
    base = {"solver.mode": "iterative"}
    if args.quick:
        base.update({"cell.mesh_level": 3, "trap.rays_per_beam": 8000})
    with make_runner(args.executor) as runner:
        t0 = time.perf_counter()
        data = synthesize(SCENE, TRUTH, PAPER_SEPARATIONS_UM, 0.0, overrides=base, runner=runner, device=args.device)
        data = type(data)(data.separation_um, data.major_axis_um, data.separation_um * 0 + 0.05, data.source)
        t_data = time.perf_counter() - t0
        start = {**base, **{k: v * args.start_factor for k, v in TRUTH.items()}}
        report = fit(SCENE, data, tuple(TRUTH), overrides=start, runner=runner, device=args.device,
                     compare_analytic=False, quiet=False)
    runs = report["runs"]
    print(f"data: 6 iterative runs in {t_data:.1f} s")
    for warm in (False, True):
        sel = [r for r in runs if r["warm_start"] == warm]
        if sel:
            print(f"{'warm' if warm else 'cold'} runs: {len(sel)}, mean {np.mean([r['wall_time_s'] for r in sel]):.2f} s, "
                  f"{np.mean([r['steps'] for r in sel]):.0f} steps, {np.mean([r['retraces'] for r in sel]):.1f} traces")
    for r in runs:
        if not r["converged"]:
            print(f"unconverged: pass {r['pass']}, D = {r['separation_um']} µm, {r['params']}, {r['steps']} steps, "
                  f"{r['retraces']} traces")
    for key, truth in TRUTH.items():
        print(f"{key}: {report['best'][key]:.5f} ± {report['standard_error'][key]:.2g} (truth {truth})")
    print(f"forward runs {report['forward_runs']} ({report['warm_started_runs']} warm-started, "
          f"{report['unconverged_runs']} unconverged), passes {report['forward_passes']}, "
          f"wall time {report['wall_time_s']:.1f} s, executor {report['executor']}; {report['message']}")


if __name__ == "__main__":
    main()
