"""The Mills et al. (2004) bead-stretching ramp: ``scenes/mills_stretch.toml`` at level 4 through 11
forces (0 to 193 pN) as one continuation (warp_rbc.continuation, each force warm-started from the
last equilibrium), on one thread of the CPU; wall time of the whole ramp and of each point, FIRE
steps, and the RMS difference from the published mean diameters at the published forces among
them.

    python benchmarks/bench_mills.py [--level 4] [--set key=value ...] [--out runs/bench_mills]

Kernels are compiled (or loaded from the cache) by a short warm-up run first, not counted.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from warp_rbc.beads import read_stretch_data
from warp_rbc.continuation import run_continuation

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "scenes" / "mills_stretch.toml"
#: 11 of the 13 published forces (pN): 0, then 16 … 193 without 19 and 38
FORCES_PN = (0.0, 15.96, 30.61, 46.61, 67.62, 87.60, 108.83, 130.02, 150.98, 172.84, 192.97)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--level", type=int, default=4)
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    overrides = {**dict(item.split("=", 1) for item in args.set), "cell.mesh_level": args.level}
    run_continuation(SCENE, "loads.0.force_pN", [0.0, 50.0], None,
                     overrides={**overrides, "cell.mesh_level": 2, "solver.max_steps": 40})
    t0 = time.perf_counter()
    rows = run_continuation(SCENE, "loads.0.force_pN", list(FORCES_PN), args.out, overrides=overrides)
    wall = time.perf_counter() - t0
    data = read_stretch_data()
    print(f"level {args.level}: {len(rows)} forces in {wall:.1f} s wall")
    print("force_pN  axial_um  transverse_um  steps  substeps  wall_s  volume_change")
    err_a, err_t = [], []
    for r in rows:
        print(f"{r['value']:8.2f}  {r['axial_diameter_um']:8.3f}  {r['transverse_diameter_um']:13.3f}  {r['steps']:5d}  "
              f"{r['substeps']:8d}  {r['wall_time_s']:6.2f}  {r['volume_change_rel']:.1e}")
        k = int(np.argmin(np.abs(data["force_pN"] - r["value"])))
        err_a.append(r["axial_diameter_um"] - data["axial_mean_um"][k])
        err_t.append(r["transverse_diameter_um"] - data["transverse_mean_um"][k])
    print(f"RMS vs published means: axial {np.sqrt(np.mean(np.square(err_a))):.3f} µm, "
          f"transverse {np.sqrt(np.mean(np.square(err_t))):.3f} µm")


if __name__ == "__main__":
    main()
