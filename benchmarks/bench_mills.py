"""The Mills et al. (2004) bead-stretching ramp: ``scenes/mills_stretch.toml`` at level 4 through 11
forces (0 to 193 pN) as one continuation (warp_rbc.continuation: each force starts from the secant
through the last two equilibria, FIRE's step estimated on that start), on one thread of the CPU;
wall and CPU time of the whole ramp, wall time of each point, FIRE steps, and the RMS difference
from the published mean diameters at the published forces among them.

    python benchmarks/bench_mills.py [--level 4] [--set key=value ...] [--out runs/bench_mills]
    python benchmarks/bench_mills.py --compare [--level 3]   # the membrane laws, docs/mills_stretch.png

``--compare`` runs the 13 published forces for each law of :data:`LAWS` (each with its fitted
shear modulus) and draws the published diameters with their error bars and the model curves.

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


#: the laws compared (docs/natural_cell.md): scene overrides of scenes/mills_stretch.toml for a
#: shear modulus μ (µN/m); ν = 0.98 gives K = 99 μ for the triangle laws; the spring network has
#: μ = 3Eh/8 and its area springs K_a = 20 μ (local) and 60 μ (global)
NO_AREA_SPRINGS = {"membrane.area_modulus_uN_per_m": 0.0, "membrane.global_area_modulus_uN_per_m": 0.0}
LAWS = {
    "skalak": lambda mu: {"membrane.model": "skalak", "membrane.poisson_ratio": 0.98,
                          "membrane.Eh_uN_per_m": 2 * mu * 1.98, **NO_AREA_SPRINGS},
    "skalak, volume free": lambda mu: {"membrane.model": "skalak", "membrane.poisson_ratio": 0.98,
                                       "membrane.Eh_uN_per_m": 2 * mu * 1.98, "volume.mode": "free",
                                       **NO_AREA_SPRINGS},
    "hookean (St Venant–Kirchhoff)": lambda mu: {"membrane.model": "hookean", "membrane.poisson_ratio": 0.5,
                                                  "membrane.Eh_uN_per_m": 3 * mu, **NO_AREA_SPRINGS},
    "springs (WLC + area)": lambda mu: {"membrane.model": "springs", "membrane.spring_law": "wlc",
                                        "membrane.Eh_uN_per_m": 8 * mu / 3,
                                        "membrane.area_modulus_uN_per_m": 20 * mu,
                                        "membrane.global_area_modulus_uN_per_m": 60 * mu},
}
#: the fitted shear moduli (µN/m, level 3; docs/natural_cell.md)
FITTED_MU = {"skalak": 4.58, "skalak, volume free": 4.83, "hookean (St Venant–Kirchhoff)": 3.50,
             "springs (WLC + area)": 5.08}


def figure(curves: dict, path) -> None:
    """Axial and transverse diameters against force: the published means with their error bars
    (data/mills2004_stretch.csv) and one model curve per law, ``curves[label] = (F, axial, transverse)``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = read_stretch_data()
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    for key, colour, name in (("axial", "k", "axial"), ("transverse", "0.45", "transverse")):
        mean = d[f"{key}_mean_um"]
        err = [mean - d[f"{key}_low_um"], d[f"{key}_high_um"] - mean]
        ax.errorbar(d["force_pN"], mean, yerr=err, fmt="o", color=colour, capsize=3, ms=4,
                    label=f"Mills et al. 2004, {name}")
    styles = ["-", "--", "-.", ":"]
    for (label, (f, a, t)), ls in zip(curves.items(), styles):
        line, = ax.plot(f, a, ls, lw=1.6, label=label)
        ax.plot(f, t, ls, lw=1.6, color=line.get_color())
    ax.set_xlabel("force on each bead (pN)")
    ax.set_ylabel("diameter (µm)")
    ax.set_title("Bead stretching of the natural cell (level 3 mesh)")
    ax.legend(fontsize=7, loc="center right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def compare(level: int, out_png) -> dict:
    """Each law of :data:`LAWS` at its fitted μ through the 13 published forces: the RMS
    differences from the published means, and the figure."""
    d = read_stretch_data()
    curves, table = {}, {}
    for label, make in LAWS.items():
        mu = FITTED_MU[label]
        t0 = time.perf_counter()
        rows = run_continuation(SCENE, "loads.0.force_pN", list(d["force_pN"]), None,
                                overrides={**make(mu), "cell.mesh_level": level})
        a = np.array([r["axial_diameter_um"] for r in rows], dtype=float)
        t = np.array([r["transverse_diameter_um"] for r in rows], dtype=float)
        n = len(rows)
        table[label] = dict(mu=mu, rms_axial=float(np.sqrt(np.mean((a - d["axial_mean_um"][:n]) ** 2))),
                            rms_transverse=float(np.sqrt(np.mean((t - d["transverse_mean_um"][:n]) ** 2))),
                            wall_s=time.perf_counter() - t0, stopped=[r["stopped"] for r in rows if r["stopped"]])
        curves[f"{label}, μ = {mu:g} µN/m"] = (d["force_pN"][:n], a, t)
        print(label, table[label], flush=True)
    figure(curves, out_png)
    return table


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--level", type=int, default=None, help="mesh level (default 4; 3 with --compare)")
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--out", default=None)
    ap.add_argument("--compare", action="store_true", help="the membrane laws at the published forces")
    args = ap.parse_args(argv)
    if args.compare:
        compare(args.level or 3, ROOT / "docs" / "mills_stretch.png")
        return
    args.level = args.level or 4
    overrides = {**dict(item.split("=", 1) for item in args.set), "cell.mesh_level": args.level or 4}
    run_continuation(SCENE, "loads.0.force_pN", [0.0, 50.0], None,
                     overrides={**overrides, "cell.mesh_level": 2, "solver.max_steps": 40})
    t0, c0 = time.perf_counter(), time.process_time()
    rows = run_continuation(SCENE, "loads.0.force_pN", list(FORCES_PN), args.out, overrides=overrides)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    data = read_stretch_data()
    print(f"level {args.level}: {len(rows)} forces in {wall:.1f} s wall, {cpu:.1f} s CPU "
          f"(on a machine shared with other jobs the CPU time is what the ramp costs one core)")
    print("force_pN  axial_um  transverse_um  steps  substeps  wall_s  volume_change")
    err_a, err_t = [], []
    for r in rows:
        print(f"{r['value']:8.2f}  {r['axial_diameter_um']:8.3f}  {r['transverse_diameter_um']:13.3f}  "
              f"{r['steps']:5d}  {r['substeps']:8d}  {r['wall_time_s']:6.2f}  {r['volume_change_rel']:.1e}")
        k = int(np.argmin(np.abs(data["force_pN"] - r["value"])))
        err_a.append(r["axial_diameter_um"] - data["axial_mean_um"][k])
        err_t.append(r["transverse_diameter_um"] - data["transverse_mean_um"][k])
    print(f"RMS vs published means: axial {np.sqrt(np.mean(np.square(err_a))):.3f} µm, "
          f"transverse {np.sqrt(np.mean(np.square(err_t))):.3f} µm")


if __name__ == "__main__":
    main()
