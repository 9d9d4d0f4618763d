"""One optical force evaluation: the Warp tracer against the same multi-event algorithm on
trimesh's ray API (embree backend), same rays, same run.

    pip install -e ".[bench]"
    taskset -c 0 python benchmarks/bench_optics.py [--level 5] [--rays 100000] [--repeat 5]

Level-5 icosphere (20 480 faces), the paper's two beams (D = 5.07 µm, 89 mW each), up to 6 events
per ray path. Prints the wall time of one evaluation and interface events per second for both,
their ratio, and the time embree takes for the first hits alone of the same rays (the floor of any
multi-event trace built on it). Warp's first launch compiles the module; that is excluded (a
warm-up trace). The icosphere is convex: the tracer finds its hits by the convex walk
(kernels/optics.py), the BVH query only where a walk does not end. Both surfaces are timed in
turn, each against the reference of the same surface: ``smooth`` (the default: events on the
smooth surface through the vertices) and ``flat`` (the faces).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import trimesh

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from reference_tracer import trace as numpy_trace, trimesh_intersector  # noqa: E402

from warp_rbc.geometry import icosphere  # noqa: E402
from warp_rbc.optics import OpticalTracer  # noqa: E402
from warp_rbc.scene import OpticsSpec, TrapSpec, beams_of_trap  # noqa: E402


def best_of(fn, repeat):
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--level", type=int, default=5)
    ap.add_argument("--rays", type=int, default=100_000, help="rays per beam")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--max-events", type=int, default=6)
    args = ap.parse_args(argv)

    rho, n1, n2 = 3.86, 1.335, 1.378
    surface = icosphere(rho, args.level)
    beams = beams_of_trap(TrapSpec(separation_um=5.07, power_mW=89.0, rays_per_beam=args.rays))
    mesh = trimesh.Trimesh(surface.vertices_um, surface.faces, process=False)
    backend = "embree" if trimesh.ray.has_embree else "trimesh (no embree: install the [bench] extra)"
    lines = []
    for normals in ("smooth", "flat"):
        optics = OpticsSpec(max_events=args.max_events, min_power_fraction=1e-4, normals=normals)
        tracer = OpticalTracer(surface.vertices_um, surface.faces, beams, n1, n2, optics)
        tracer.trace()  # compile / load the kernel module
        t_warp, res = best_of(lambda: tracer.trace(surface.vertices_um), args.repeat)
        rays = tracer.rays
        intersect = trimesh_intersector(mesh, normals=normals)
        ref = lambda: numpy_trace(intersect, rays.origins_um, rays.directions, rays.efields, rays.power_mW,  # noqa: E731
                                  n1, n2, args.max_events, 1e-4, offset_um=tracer.offset_um)
        t_ref, (f_ref, _, _, events_ref) = best_of(ref, max(1, args.repeat // 2))
        t_first, _ = best_of(lambda: mesh.ray.intersects_first(rays.origins_um, rays.directions), args.repeat)
        agree = np.linalg.norm(res.net_force_pN - f_ref.sum(axis=0)) / np.linalg.norm(f_ref.sum(axis=0))
        rate_warp = res.interface_events / t_warp
        rate_ref = events_ref / t_ref
        lines += [
            f"{normals} surface; mesh: level {args.level} icosphere, {surface.n_faces} faces (hits: {tracer.walk}); "
            f"rays: {res.rays_traced} (2 beams x {args.rays}); max_events {args.max_events}",
            f"{'engine':<40}{'time (s)':>10}{'events':>10}{'events/s':>12}",
            f"{'warp_rbc (Warp kernel, ' + str(tracer.device) + ')':<40}{t_warp:>10.3f}{res.interface_events:>10d}"
            f"{rate_warp:>12.3e}",
            f"{'NumPy + trimesh ray, ' + backend:<40}{t_ref:>10.3f}{events_ref:>10d}{rate_ref:>12.3e}",
            f"{backend + ' first hits only (faces)':<40}{t_first:>10.3f}{len(rays):>10d}{len(rays) / t_first:>12.3e}",
            f"events/s, warp_rbc / NumPy + {backend}: {rate_warp / rate_ref:.2f}; warp_rbc's whole trace / {backend}'s "
            f"first hits: {t_warp / t_first:.1f}x the time; net force agreement {agree:.1e} (relative)",
            "",
        ]
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
