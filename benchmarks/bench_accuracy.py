"""Speed against accuracy on the normal-cell scene (the paper's iterative regime, D = 5.07 µm):
the full study of ``warp_rbc.bench`` — a converged reference (level-5 mesh, 2 × 80 000 rays,
12 events, shape tolerance 1e-6), one knob at a time about the scene's own setting, a mesh × rays grid
and the three presets — into ``benchmarks/results_accuracy/`` (bench.csv, bench.json,
bench.png), the plot also to ``docs/accuracy_normal.png`` for the README.

    taskset -c 1 python benchmarks/bench_accuracy.py [--size full|quick] [--set table.key=value ...]

Kernels are compiled (or loaded from the cache) by a warm-up run first, not counted. Takes
about 15 minutes (full) on the machine the README describes.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from warp_rbc.bench import run_bench

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default=str(ROOT / "scenes" / "paper_dual_trap_normal.toml"))
    ap.add_argument("--size", default="full", choices=["full", "quick", "tiny"])
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results_accuracy"))
    ap.add_argument("--set", action="append", default=[], metavar="TABLE.KEY=VALUE")
    args = ap.parse_args(argv)
    overrides = {"trap.separation_um": 5.07}
    for item in args.set:
        key, _, value = item.partition("=")
        overrides[key.strip()] = value.strip()
    out = Path(args.out)
    report = run_bench(args.scene, out, size=args.size, overrides=overrides)
    if args.size == "full" and Path(args.scene).stem == "paper_dual_trap_normal":
        shutil.copyfile(out / "bench.png", ROOT / "docs" / "accuracy_normal.png")
    conv = report["convergence"]
    for knob in ("mesh", "rays"):
        if knob in conv:
            orders = {q: conv[knob][q]["order"] for q in ("major_axis", "z_extent", "peak_traction", "net_force")}
            print(f"order in {knob}: " + ", ".join(f"{q} {'—' if o is None else f'{o:.2f}'}" for q, o in orders.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
