"""Wave optics (GLMT) beside the ray tracer: the speed of the wave stress of the paper's dual trap
(x = k₁a ≈ 28) and the accuracy study of docs/wave_optics.md.

    taskset -c 0 .venv/bin/python benchmarks/bench_wave.py            # timing (target ≤ 10 s, one core)
    taskset -c 0 .venv/bin/python benchmarks/bench_wave.py --study    # tables and figures under docs/

The timing is one ``WaveOptics.trace()`` of scenes/paper_fig3.toml and of
scenes/paper_dual_trap_normal.toml (both beams: beam-shape coefficients, the traction at every face
centroid, the far-field force), best of three after one warm-up, beside one ray trace of the same
scene (the Warp kernel's module loaded from the cache beforehand).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import warp_rbc  # noqa: E402
from warp_rbc.geometry import icosphere, surface_of_cell  # noqa: E402
from warp_rbc.optics import OpticalTracer  # noqa: E402
from warp_rbc.scene import BeamSpec, OpticsSpec  # noqa: E402
from warp_rbc.wave import WaveOptics  # noqa: E402
from warp_rbc.wave_compare import compare_ray_wave, comparison_table, write_comparison_figure  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def best_of(fn, repeat=3):
    fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def timing():
    for name in ("paper_fig3.toml", "paper_dual_trap_normal.toml"):
        scene = warp_rbc.load_scene(ROOT / "scenes" / name)
        s = surface_of_cell(scene.cell)
        args = (s.vertices_um, s.faces, scene.beams, scene.medium.refractive_index, scene.cell.refractive_index)

        def wave_once():
            WaveOptics(*args).trace()  # a fresh object: nothing cached

        tracer = OpticalTracer(*args, scene.optics)
        w = WaveOptics(*args)
        f = w.trace()
        x = w.expansions()[0].sphere
        t_wave = best_of(wave_once)
        t_ray = best_of(tracer.trace)
        print(f"{name}: radius {scene.cell.radius_um} um, x = {x.x:.2f}, n_max = {x.n_max}, {len(s.faces)} faces, "
              f"2 beams: wave {t_wave:.2f} s (net force {np.round(f.net_force_pN, 3)} pN), "
              f"ray {t_ray:.2f} s ({2 * scene.trap.rays_per_beam} rays)")


def single_beam_table():
    """Ray (level-5 mesh, 40 000 rays) against wave for one 89 mW beam on the a = 3.554 µm cell."""
    s = icosphere(3.554, 5)

    def beam(f):
        return BeamSpec(focus_um=f, power_mW=89.0, NA=1.25, fill_factor=1.0, aperture_mapping="sine",
                        polarization="x", rays=40_000)

    tracer = OpticalTracer(s.vertices_um, s.faces, [beam((0, 0, 0))], 1.335, 1.378, OpticsSpec())
    wav = WaveOptics(s.vertices_um, s.faces, [beam((0, 0, 0))], 1.335, 1.378)
    rows = []
    foci = [(0, 0, z) for z in (-5.0, -4.5, -4.0, -2.0, 2.0, 4.0, 4.5, 5.0)] + [(x, 0, 0) for x in (4.0, 4.5, 5.0)]
    for focus in foci:
        tracer.set_beams([beam(focus)])
        wav.set_beams([beam(focus)])
        fr, fw = tracer.trace().net_force_pN, wav.net_force_pN()
        axis = 2 if focus[2] != 0 else 0
        rows.append((focus, fr[axis], fw[axis], fr[axis] / fw[axis] - 1))
    print("\nOne beam, 89 mW, x-polarised: force along the focus offset (ray, wave, ray/wave - 1)")
    for focus, r, w, rel in rows:
        print(f"  focus {focus}: {r:8.3f} {w:8.3f} pN  {100 * rel:+6.1f} %")


def radius_sweep():
    """Analytic major axis of the dual trap, ray against wave, for x = 10…60 (D/2a held at the paper's 0.713)."""
    path = ROOT / "scenes" / "paper_dual_trap_normal.toml"
    base = warp_rbc.load_scene(path)
    k = 2 * np.pi * base.medium.refractive_index / (base.trap.wavelength_nm * 1e-3)
    ratio = base.trap.separation_um / (2 * base.cell.radius_um)
    rows = []
    for x in (10, 15, 20, 25, 28.02, 32, 36, 40, 45, 50, 55, 60):
        a = x / k
        scene = warp_rbc.load_scene(path, overrides={"cell.radius_um": a, "trap.separation_um": 2 * a * ratio})
        t0 = time.perf_counter()
        r = compare_ray_wave(scene)
        rows.append((x, a, r["ray"]["major_axis_um"], r["wave"]["major_axis_um"], r["ray"]["net_force_pN"],
                     r["wave"]["net_force_pN"], r["difference"]["integrated_normal_stress_relative"],
                     time.perf_counter() - t0))
        print(f"  x = {x:5.1f}  a = {a:.3f} um  major axis ray {rows[-1][2]:.4f} wave {rows[-1][3]:.4f} um "
              f"(stretch ray/wave {(rows[-1][2] - 2 * a) / (rows[-1][3] - 2 * a):.3f}), "
              f"stress {100 * rows[-1][6]:+.2f} %, {rows[-1][7]:.1f} s", flush=True)
    return rows


def sweep_figure(rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from warp_rbc.io import atomic_write

    x = np.array([r[0] for r in rows])
    a = np.array([r[1] for r in rows])
    ray = np.array([r[2] for r in rows])
    wav = np.array([r[3] for r in rows])
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    ax[0].plot(x, (ray - 2 * a) / (2 * a) * 100, "o-", label="ray stress")
    ax[0].plot(x, (wav - 2 * a) / (2 * a) * 100, "s-", label="wave (GLMT) stress")
    ax[0].set_xlabel("size parameter x = 2π n₁ a / λ")
    ax[0].set_ylabel("analytic stretch of the major axis (%)")
    ax[0].axvline(28.02, color="0.7", lw=0.8)
    ax[0].legend()
    ax[1].plot(x, (ray - 2 * a) / (wav - 2 * a), "o-", color="C2")
    ax[1].axhline(1.0, color="k", lw=0.6)
    ax[1].axvline(28.02, color="0.7", lw=0.8)
    ax[1].set_xlabel("size parameter x")
    ax[1].set_ylabel("stretch ray / stretch wave")
    fig.suptitle("Dual trap, 2 × 89 mW, NA 1.25, D / 2a = 0.713, linear membrane Eh = 15.99 µN/m", fontsize=10)
    fig.tight_layout()
    atomic_write(path, lambda p: fig.savefig(p, dpi=130, format="png"))
    plt.close(fig)


def study():
    for name, path, overrides in (("D = 0", "paper_dual_trap_normal.toml", {"trap.separation_um": 0.0}),
                                  ("D = 5.07 um", "paper_dual_trap_normal.toml", {"trap.separation_um": 5.07}),
                                  ("single beam", "single_beam.toml", {})):
        scene = warp_rbc.load_scene(ROOT / "scenes" / path, overrides=overrides)
        r = compare_ray_wave(scene)
        print(f"\n{path} {name}")
        print("\n".join(comparison_table(r)))
        if overrides.get("trap.separation_um") == 5.07:
            write_comparison_figure(r, DOCS / "wave_compare_dual_trap.png", title=f"{scene.title} — {name}")
    single_beam_table()
    print("\nRadius sweep")
    rows = radius_sweep()
    sweep_figure(rows, DOCS / "wave_sweep_radius.png")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--study", action="store_true", help="the accuracy study (tables, docs/*.png)")
    args = ap.parse_args()
    sys.stdout.reconfigure(line_buffering=True)
    if args.study:
        study()
    else:
        timing()
