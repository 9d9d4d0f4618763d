"""The engine on a GPU beside the CPU: every kernel module run on ``--device`` and compared with
the same run on the CPU, the optics and membrane figures, and the main job; a JSON of the times,
the differences and the card's name.

    python benchmarks/gpu_check.py --device cuda:0 [--out gpu_check.json] [--quick]

Each case is a small scene (level 2) chosen so that together they launch every kernel module
(optics; the linear, hookean, Skalak and spring membranes; bending; the volume, pole, free and
trap constraints; FIRE, damped and overdamped integrators with the viscous step; point and body
loads); its major axis, z extent and step count on the device are compared with the CPU's, and
one trace of a cell dimpled at its poles (the walk certified against pockets) by its forces. The
tracer is float32 and sums with atomics on both, so equal results are not expected to the last
digit: the check reports the relative difference. ``--quick`` runs the cases only (for a test of
the script itself on ``--device cpu``). Installs nothing; run by benchmarks/gpu_check.sh.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SMALL = {"output.usd": False, "output.plots": False, "cell.mesh_level": 2, "solver.max_steps": 400}
CASES = {
    "dual trap, hookean + bending, poles, FIRE": ("dual_trap_dynamic", {"trap.rays_per_beam": 1000}),
    "linear membrane, iterative": ("paper_dual_trap_normal", {"trap.rays_per_beam": 1000}),
    "skalak membrane": ("dual_trap_dynamic", {"trap.rays_per_beam": 1000, "membrane.model": "skalak"}),
    "spring network, free": ("mills_stretch", {}),
    "floating cell, overdamped": ("floating_trap", {"trap.rays_per_beam": 1000}),
    "relaxation, viscous step": ("relaxation", {"trap.rays_per_beam": 1000, "solver.duration_s": 0.05}),
}


def run_case(scene_name: str, overrides: dict, device: str) -> dict:
    from warp_rbc.scene import load_scene
    from warp_rbc.simulation import Simulation

    scene = load_scene(ROOT / "scenes" / f"{scene_name}.toml", {**SMALL, **overrides}, check_run=True)
    t0 = time.perf_counter()
    s = Simulation(scene, device=device, base_dir=ROOT / "scenes").run(quiet=True).summary
    return {"wall_s": time.perf_counter() - t0, "steps": s["steps"], "major_axis_um": s["major_axis_um"],
            "z_extent_um": s["z_extent_um"]}


def optics_figure(device: str) -> dict:
    """The optics benchmark's trace (level 5, 2 × 100 000 rays) on ``device``: time and events/s."""
    from warp_rbc.geometry import icosphere
    from warp_rbc.optics import OpticalTracer
    from warp_rbc.scene import OpticsSpec, TrapSpec, beams_of_trap

    surface = icosphere(3.86, 5)
    beams = beams_of_trap(TrapSpec(separation_um=5.07, power_mW=89.0, rays_per_beam=100_000))
    tracer = OpticalTracer(surface.vertices_um, surface.faces, beams, 1.335, 1.378,
                           OpticsSpec(max_events=6, min_power_fraction=1e-4), device=device)
    tracer.trace()
    t0 = time.perf_counter()
    res = tracer.trace(surface.vertices_um)
    wall = time.perf_counter() - t0
    return {"wall_s": wall, "events": int(res.interface_events), "events_per_s": res.interface_events / wall,
            "net_force_pN": np.asarray(res.net_force_pN, dtype=float).tolist()}


def pocket_trace(device: str) -> dict:
    """One trace of a stretched cell dimpled at its poles (level 4, 2 × 5 000 rays), whose hits the
    walk certified against its pockets finds: the search it used and the net force."""
    from warp_rbc.geometry import icosphere
    from warp_rbc.optics import OpticalTracer
    from warp_rbc.scene import OpticsSpec, TrapSpec, beams_of_trap

    surface = icosphere(3.86, 4)
    v = surface.vertices_um * np.array([1.15, 0.95, 0.95])
    r = np.linalg.norm(v, axis=1)
    v *= (1.0 - 0.06 * np.exp(-((1.0 - np.abs(v[:, 0]) / r) / 0.05) ** 2))[:, None]
    beams = beams_of_trap(TrapSpec(separation_um=5.07, power_mW=89.0, rays_per_beam=5000))
    tracer = OpticalTracer(v, surface.faces, beams, 1.335, 1.378, OpticsSpec(), device=device)
    res = tracer.trace()
    return {"walk": tracer.walk, "events": int(res.interface_events),
            "net_force_pN": np.asarray(res.net_force_pN, dtype=float).tolist()}


def main_job(device: str) -> dict:
    from warp_rbc.scene import load_scene
    from warp_rbc.simulation import Simulation

    scene = load_scene(ROOT / "scenes" / "dual_trap_dynamic.toml", {"output.usd": False, "output.plots": False})
    t0 = time.perf_counter()
    s = Simulation(scene, device=device).run(quiet=True).summary
    return {"wall_s": time.perf_counter() - t0, "steps": s["steps"], "retraces": s["retraces"],
            "major_axis_um": s["major_axis_um"], "z_extent_um": s["z_extent_um"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--out", default="gpu_check.json")
    ap.add_argument("--quick", action="store_true", help="the cases only, not the benchmarks")
    args = ap.parse_args(argv)
    import warp as wp

    from warp_rbc.runtime import init_warp

    init_warp(args.device)
    report = {"device": args.device, "device_name": str(wp.get_device(args.device).name),
              "warp": wp.config.version, "host": platform.processor() or platform.machine(), "cases": {}}
    for name, (scene_name, overrides) in CASES.items():
        if args.device == "cpu":  # the script tried out here: one run, its own reference
            on = cpu = run_case(scene_name, overrides, "cpu")
        else:
            run_case(scene_name, overrides, args.device)  # compile / load the kernels first
            on, cpu = run_case(scene_name, overrides, args.device), run_case(scene_name, overrides, "cpu")
        diff = max(abs(on[k] / cpu[k] - 1) for k in ("major_axis_um", "z_extent_um"))
        report["cases"][name] = {"device": on, "cpu": cpu, "max_rel_diff": diff}
        print(f"{name:<44} device {on['wall_s']:7.2f} s  cpu {cpu['wall_s']:7.2f} s  rel. diff {diff:.2e}",
              flush=True)
    on = pocket_trace(args.device)
    cpu = on if args.device == "cpu" else pocket_trace("cpu")
    f_on, f_cpu = np.array(on["net_force_pN"]), np.array(cpu["net_force_pN"])
    diff = float(np.linalg.norm(f_on - f_cpu) / np.linalg.norm(f_cpu))
    report["pocket_trace"] = {"device": on, "cpu": cpu, "max_rel_diff": diff}
    print(f"{'trace, walk certified against pockets':<44} {on['walk']} / {cpu['walk']}, events "
          f"{on['events']} / {cpu['events']}, net force rel. diff {diff:.2e}", flush=True)
    if not args.quick:
        report["optics"] = {"device": optics_figure(args.device), "cpu": optics_figure("cpu")}
        main_job(args.device)
        report["main_job"] = {"device": main_job(args.device), "cpu": main_job("cpu")}
        for k in ("optics", "main_job"):
            print(f"{k:<44} device {report[k]['device']['wall_s']:7.2f} s  cpu {report[k]['cpu']['wall_s']:7.2f} s")
    Path(args.out).write_text(json.dumps(report, indent=1) + "\n", encoding="utf-8")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
