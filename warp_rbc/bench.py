"""Speed against accuracy for one scene: a converged reference, runs that vary one knob at a time
about a base setting, a small grid of the two main knobs (mesh level × rays per beam), and the
presets; each run's error against the reference next to its wall time and peak memory.

Knobs (scene keys, or the Model's floating-point ``precision``): ``cell.mesh_level`` (mesh size
h ∝ 2^-level), rays per beam (``trap.rays_per_beam`` or every ``beams[i].rays``),
``optics.max_events``, ``solver.force_tolerance``, ``solver.shape_tolerance``, ``solver.relaxation`` (iterative), ``solver.retrace_every``
(dynamic), ``solver.integrator`` (static, dynamic) and float32 against float64 — each only in the
modes where it changes something.

Errors are relative to the reference: |q − q_ref| / |q_ref| for the major axis, the z extent and
the peak vertex traction, |F − F_ref| / |F_ref| for the net optical force vector, and the major
axis error over the reference deformation |a − a_ref| / |a_ref − d0| beside them. The convergence
order in h and in rays comes from the successive differences of a one-knob sweep
(q_k − q_{k+1} ∝ h_k^p for q = q* + C h^p), so that it does not depend on the reference.

Everything is deterministic (the ray grids are stratified, any jitter seeded; FIRE and the
stiffness estimate are seeded): a rerun gives the same errors, only the times move.
"""

from __future__ import annotations

import math
import platform
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InstabilityError
from .io import atomic_write, atomic_write_csv, atomic_write_json
from .scene import PRESETS, QUIET_OUTPUT, Scene, load_scene, preset_values

#: accuracy targets (relative error of the major axis) that get a recommendation
TARGETS_REL = (0.01, 0.001)
QUANTITIES = ("major_axis", "z_extent", "peak_traction", "net_force")
#: a knob whose required value costs less than this factor over its cheapest value does not dominate
DOMINANCE_MIN_FACTOR = 1.2


@dataclass(frozen=True)
class Size:
    """The values a study tries. ``levels``/``rays``/… are the one-knob sweeps (the base value is
    added to each); the reference takes the ``reference_*`` values all at once — its shape
    tolerance; its force tolerance stays the scene's."""

    name: str
    levels: tuple[int, ...]
    reference_level: int
    base_level_max: int
    rays: tuple[int, ...]
    reference_rays: int
    base_rays_max: int
    max_events: tuple[int, ...]
    reference_max_events: int
    force_tolerances: tuple[float, ...]
    shape_tolerances: tuple[float, ...]
    reference_tolerance: float
    grid_levels: tuple[int, ...]
    grid_rays: tuple[int, ...]
    relaxations: tuple = ()
    retrace_every: tuple[int, ...] = ()
    integrators: tuple[str, ...] = ()
    precisions: tuple[str, ...] = ("float32",)
    presets: bool = True


SIZES = {
    "full": Size("full", levels=(1, 2, 3, 4), reference_level=5, base_level_max=4,
                 rays=(1250, 2500, 5000, 10000, 20000, 40000, 80000), reference_rays=80000, base_rays_max=20000,
                 max_events=(2, 4, 6, 8), reference_max_events=12, force_tolerances=(1e-3, 1e-4),
                 shape_tolerances=(1e-4, 1e-3), reference_tolerance=1e-6, grid_levels=(2, 3),
                 grid_rays=(2500, 10000), relaxations=(1.0,), retrace_every=(5, 10, 40, 80), integrators=("damped",)),
    "quick": Size("quick", levels=(1, 2, 3), reference_level=4, base_level_max=3,
                  rays=(1250, 5000, 10000), reference_rays=40000, base_rays_max=10000, max_events=(2,),
                  reference_max_events=8, force_tolerances=(1e-3,), shape_tolerances=(1e-3,), reference_tolerance=1e-6,
                  grid_levels=(2,), grid_rays=(1250, 5000), retrace_every=(40,), presets=False),
    "tiny": Size("tiny", levels=(1, 2, 3), reference_level=4, base_level_max=2, rays=(250, 500, 1000, 2000),
                 reference_rays=8000, base_rays_max=1000, max_events=(2, 6), reference_max_events=8,
                 force_tolerances=(1e-3,), shape_tolerances=(1e-3,), reference_tolerance=1e-6, grid_levels=(1,),
                 grid_rays=(250,), presets=False),
}


@dataclass(frozen=True)
class Setting:
    """One run of the study: scene overrides (on top of the scene and the user's ``--set``),
    the Model precision, which knob it varies and that knob's value (as text)."""

    label: str
    knob: str
    value: str
    overrides: dict = field(default_factory=dict)
    precision: str = "float64"


def _rays_keys(scene: Scene) -> list[str]:
    if scene.trap is not None:
        return ["trap.rays_per_beam"]
    return [f"beams.{i}.rays" for i in range(len(scene.beams))]


def _rays_of(scene: Scene) -> int:
    return scene.trap.rays_per_beam if scene.trap is not None else max(b.rays for b in scene.beams)


def plan_study(scene: Scene, size: Size) -> tuple[Setting, Setting, list[Setting]]:
    """The reference, the base and the other settings of a study of ``scene`` (a ``Setting``
    whose overrides match an earlier one's is run once)."""
    mode = scene.coupling_mode
    beams = bool(scene.beams)
    relaxing = mode != "analytic"
    rays_keys = _rays_keys(scene) if beams else []

    def rays(n):
        return {k: int(n) for k in rays_keys}


    level0 = min(scene.cell.mesh_level, size.base_level_max)
    base_over: dict[str, Any] = {}
    if scene.cell.shape == "sphere":
        base_over["cell.mesh_level"] = level0
    if beams:
        base_over.update(rays(min(_rays_of(scene), size.base_rays_max)))
    base = Setting("base", "base", "", base_over)
    ref_over = dict(base_over)
    if scene.cell.shape == "sphere":
        ref_over["cell.mesh_level"] = max(size.reference_level, level0)
    if beams:
        ref_over.update(rays(size.reference_rays))
        ref_over["optics.max_events"] = max(size.reference_max_events, scene.optics.max_events)
    if relaxing:
        ref_over["solver.shape_tolerance"] = min(size.reference_tolerance, scene.solver.shape_tolerance)
    reference = Setting("reference", "reference", "", ref_over)

    out: list[Setting] = []

    def vary(knob, values, make, fmt=str):
        for v in values:
            out.append(Setting(f"{knob}={fmt(v)}", knob, fmt(v), {**base_over, **make(v)}))

    if scene.cell.shape == "sphere":
        vary("cell.mesh_level", size.levels, lambda v: {"cell.mesh_level": v})
    if beams:
        vary("rays_per_beam", size.rays, rays)
        vary("optics.max_events", size.max_events, lambda v: {"optics.max_events": v})
    if relaxing:
        vary("solver.force_tolerance", size.force_tolerances, lambda v: {"solver.force_tolerance": v},
             fmt=lambda v: f"{v:g}")
        vary("solver.shape_tolerance", size.shape_tolerances, lambda v: {"solver.shape_tolerance": v},
             fmt=lambda v: f"{v:g}")
        if mode == "iterative":
            vary("solver.relaxation", size.relaxations, lambda v: {"solver.relaxation": v})
        if mode == "dynamic":
            vary("solver.retrace_every", size.retrace_every, lambda v: {"solver.retrace_every": v})
        if mode in ("static", "dynamic", "equilibrium"):
            vary("solver.integrator", size.integrators, lambda v: {"solver.integrator": v})
        for p in size.precisions:
            out.append(Setting(f"precision={p}", "precision", p, dict(base_over), precision=p))
    if beams and scene.cell.shape == "sphere":
        for lv in size.grid_levels:
            for n in size.grid_rays:
                out.append(Setting(f"grid level={lv} rays={n}", "grid", f"{lv}/{n}",
                                   {**base_over, "cell.mesh_level": lv, **rays(n)}))
    if size.presets:
        for name in PRESETS:
            out.append(Setting(f"preset={name}", "preset", name, preset_overrides(scene, name)))
    return reference, base, out


def preset_overrides(scene: Scene, name: str) -> dict[str, Any]:
    """A preset's values as explicit overrides for ``scene`` (the loader's resolver: its rays key
    mapped to the scene's beams; a key of a table the scene does not have is left out)."""
    n_beams = len(scene.beams) if scene.trap is None else 0
    return {"solver.preset": name, **preset_values(name, scene.trap is not None, n_beams,
                                                   mesh_level=scene.cell.shape == "sphere")}


# ----------------------------------------------------------------------------------- measuring


def _read_rss_kib(field_name: str) -> float | None:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(field_name + ":"):
                return float(line.split()[1])
    except OSError:
        return None
    return None


def _reset_peak_rss() -> bool:
    """Reset the kernel's peak-RSS mark of this process (Linux ``clear_refs`` 5)."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
        return True
    except OSError:
        return False


def _peak_rss_mib(resettable: bool) -> float | None:
    if resettable:
        kib = _read_rss_kib("VmHWM")
        if kib is not None:
            return kib / 1024.0
    try:
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux
    except (ImportError, OSError):
        return None


def run_setting(scene_path: str | Path, setting: Setting, user_overrides: dict | None = None,
                device: str = "cpu") -> dict[str, Any]:
    """One run (model build + solve, no output files): its summary's measures, wall time (s) and
    peak resident memory (MiB, the whole process, its mark reset before the run where Linux
    allows; ``rss_before_MiB`` is the resident memory when it started). An unstable run is
    returned with ``status`` = the instability and no measures."""
    from . import analytic
    from .simulation import Simulation

    path = Path(scene_path)
    scene = load_scene(path, {**(user_overrides or {}), **QUIET_OUTPUT, **setting.overrides})
    analytic._BASIS_CACHE.clear()  # every run pays its own set-up: times do not depend on the order
    resettable = _reset_peak_rss()
    before = _read_rss_kib("VmRSS")
    t0 = time.perf_counter()
    row: dict[str, Any] = {"status": "ok"}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            s = Simulation(scene, device=device, base_dir=path.parent, precision=setting.precision).run(quiet=True).summary
    except InstabilityError as exc:
        s = None
        row["status"] = f"unstable: {exc}"
    wall = time.perf_counter() - t0
    row.update(wall_time_s=wall, peak_rss_MiB=_peak_rss_mib(resettable),
               rss_before_MiB=before / 1024.0 if before is not None else None)
    row.update(mode=scene.coupling_mode, mesh_level=scene.cell.mesh_level,
               rays_per_beam=_rays_of(scene) if scene.beams else 0, max_events=scene.optics.max_events,
               force_tolerance=scene.solver.force_tolerance, shape_tolerance=scene.solver.shape_tolerance,
               relaxation=scene.solver.relaxation, retrace_every=scene.solver.retrace_every,
               integrator=scene.solver.integrator, precision=setting.precision)
    if s is not None:
        row.update(mesh_vertices=s["mesh_vertices"], steps=s["steps"], retraces=s["retraces"],
                   converged=s["converged"], optics_wall_time_s=s["optics_wall_time_s"],
                   major_axis_um=s["major_axis_um"], z_extent_um=s["z_extent_um"],
                   peak_traction_Pa=s["peak_vertex_traction_Pa"], initial_diameter_um=s["initial_diameter_um"],
                   net_force_pN=[float(c) for c in s["net_optical_force_pN"]])
    return row


def errors_against(row: dict, ref: dict) -> dict[str, float | None]:
    """Relative errors of a run's measures against the reference's (module docstring)."""
    if row.get("status") != "ok" or ref.get("status") != "ok":
        return {f"err_{q}": None for q in (*QUANTITIES, "deformation")}

    def rel(a, b):
        return abs(a - b) / abs(b) if b != 0 else (0.0 if a == b else math.inf)

    f, f_ref = np.asarray(row["net_force_pN"]), np.asarray(ref["net_force_pN"])
    ref_def = ref["major_axis_um"] - ref["initial_diameter_um"]
    nf = float(np.linalg.norm(f_ref))
    return {
        "err_major_axis": rel(row["major_axis_um"], ref["major_axis_um"]),
        "err_z_extent": rel(row["z_extent_um"], ref["z_extent_um"]),
        "err_peak_traction": rel(row["peak_traction_Pa"], ref["peak_traction_Pa"]),
        "err_net_force": float(np.linalg.norm(f - f_ref)) / nf if nf > 0 else float(np.linalg.norm(f)),
        "err_deformation": abs(row["major_axis_um"] - ref["major_axis_um"]) / abs(ref_def) if ref_def else None,
    }


# ----------------------------------------------------------------------------------- analysis


def convergence_order(x: np.ndarray, q: np.ndarray) -> dict[str, Any]:
    """Order p of q(x) = q* + C x^p from successive differences: the least-squares slope of
    log|q_k − q_{k+1}| against log x_k (x sorted from coarse to fine; pairs whose difference is
    exactly zero are left out). None with fewer than two usable pairs."""
    order = np.argsort(x)[::-1]
    x, q = np.asarray(x, float)[order], np.asarray(q, float)[order]
    d = np.abs(np.diff(q))
    xs = x[:-1]
    ok = (d > 0) & np.isfinite(d)
    out: dict[str, Any] = {"x": xs.tolist(), "differences": d.tolist(), "order": None}
    if ok.sum() >= 2:
        slope = np.polyfit(np.log(xs[ok]), np.log(d[ok]), 1)[0]
        out["order"] = float(slope)
    return out


def _sweep_rows(rows: list[dict], knob: str, base: dict, column: str) -> list[dict]:
    """The runs of a one-knob sweep plus the base run, one per value of ``column``."""
    seen: dict[Any, dict] = {}
    for r in [base] + [r for r in rows if r["knob"] == knob]:
        if r.get("status") == "ok":
            seen.setdefault(r[column], r)
    return [seen[k] for k in sorted(seen)]


def convergence(rows: list[dict], base: dict) -> dict[str, Any]:
    """Measured orders in the mesh size h ∝ 2^-level and in rays N (error ∝ N^-p) for each quantity."""
    out: dict[str, Any] = {}
    mesh = _sweep_rows(rows, "cell.mesh_level", base, "mesh_level")
    rays = _sweep_rows(rows, "rays_per_beam", base, "rays_per_beam")
    quantities = {"major_axis": "major_axis_um", "z_extent": "z_extent_um", "peak_traction": "peak_traction_Pa"}
    if len(mesh) >= 3:
        h = 2.0 ** -np.array([r["mesh_level"] for r in mesh], float)
        out["mesh"] = {"h_rel": h.tolist(), "levels": [r["mesh_level"] for r in mesh]}
        for q, col in quantities.items():
            out["mesh"][q] = convergence_order(h, np.array([r[col] for r in mesh]))
        out["mesh"]["net_force"] = _vector_order(h, mesh, lambda x: x)
    if len(rays) >= 3:
        n = np.array([r["rays_per_beam"] for r in rays], float)
        out["rays"] = {"rays_per_beam": n.tolist()}
        for q, col in quantities.items():
            o = convergence_order(1.0 / n, np.array([r[col] for r in rays]))
            out["rays"][q] = o
        out["rays"]["net_force"] = _vector_order(1.0 / n, rays, lambda x: x)
    return out


def _vector_order(x, rows, _):
    """As :func:`convergence_order` for the net force vector (norm of successive differences)."""
    order = np.argsort(x)[::-1]
    x = np.asarray(x, float)[order]
    f = np.array([rows[i]["net_force_pN"] for i in order], float)
    d = np.linalg.norm(np.diff(f, axis=0), axis=1)
    ok = d > 0
    res: dict[str, Any] = {"x": x[:-1].tolist(), "differences": d.tolist(), "order": None}
    if ok.sum() >= 2:
        res["order"] = float(np.polyfit(np.log(x[:-1][ok]), np.log(d[ok]), 1)[0])
    return res


def pareto_front(rows: list[dict], column: str = "err_major_axis") -> list[int]:
    """Indices of the runs that no other run beats in both wall time and ``column``."""
    pts = [(r["wall_time_s"], r[column], i) for i, r in enumerate(rows)
           if r.get(column) is not None and math.isfinite(r[column])]
    pts.sort()
    front, best = [], math.inf
    for t, e, i in pts:
        if e < best:
            front.append(i)
            best = e
    return front


KNOB_COLUMNS = {"cell.mesh_level": "mesh_level", "rays_per_beam": "rays_per_beam",
                "optics.max_events": "max_events", "solver.force_tolerance": "force_tolerance",
                "solver.shape_tolerance": "shape_tolerance",
                "solver.relaxation": "relaxation", "solver.retrace_every": "retrace_every",
                "solver.integrator": "integrator", "precision": "precision"}


def _describe_setting(row: dict, base: dict) -> str:
    parts = [f"{knob}={row[col]}" for knob, col in KNOB_COLUMNS.items()
             if col in row and col in base and row[col] != base[col]]
    return ", ".join(parts) if parts else "the base setting"


def recommend(rows: list[dict], base: dict, targets=TARGETS_REL, column: str = "err_major_axis",
              quantity: str = "major axis") -> list[dict]:
    """Per target: the cheapest run within it, and which knob dominates its cost — the knob whose
    value there costs the most over that knob's cheapest value, both measured in the one-knob
    sweeps about the base."""
    runs = [r for r in rows if r["knob"] != "reference" and r.get(column) is not None]
    out = []
    for target in targets:
        ok = [r for r in runs if r[column] <= target]
        entry: dict[str, Any] = {"target_rel": target, "quantity": quantity}
        if not ok:
            best = min(runs, key=lambda r: r[column]) if runs else None
            entry.update(reached=False, line=f"≤ {100 * target:g} % of the {quantity}: not reached in this study"
                         + (f" (best {100 * best[column]:.3g} %, {best['label']})" if best else ""))
            out.append(entry)
            continue
        best = min(ok, key=lambda r: r["wall_time_s"])
        factors = {}
        for knob, col in KNOB_COLUMNS.items():
            sweep = [r for r in [base] + [r for r in rows if r["knob"] == knob] if r.get("status") == "ok"]
            if len(sweep) < 2 or col not in best:
                continue
            times = {}
            for r in sweep:
                times.setdefault(r[col], r["wall_time_s"])
            if best[col] in times:
                factors[knob] = times[best[col]] / min(times.values())
        dominant = max(factors, key=factors.get) if factors else None
        if dominant is not None and factors[dominant] < DOMINANCE_MIN_FACTOR:
            dominant = None
        optics_share = best.get("optics_wall_time_s", 0.0) / best["wall_time_s"] if best["wall_time_s"] else 0.0
        cost = (f"cost dominated by {dominant} (×{factors[dominant]:.2f} over its cheapest value)" if dominant
                else "no knob above its cheapest value costs more than 20 %: fixed costs (set-up, launches) dominate")
        entry.update(reached=True, label=best["label"], setting=_describe_setting(best, base),
                     wall_time_s=best["wall_time_s"], error_rel=best[column], dominant_knob=dominant,
                     cost_factors=factors, optics_share=optics_share,
                     line=f"≤ {100 * target:g} % of the {quantity}: {_describe_setting(best, base)} "
                          f"({best['label']}) — {best['wall_time_s']:.2f} s, error {100 * best[column]:.3g} %; "
                          f"{cost}; optics {100 * optics_share:.0f} % of the time")
        out.append(entry)
    return out


# ----------------------------------------------------------------------------------- the study

CSV_COLUMNS = ["label", "knob", "value", "status", "mode", "mesh_level", "mesh_vertices", "rays_per_beam",
               "max_events", "force_tolerance", "shape_tolerance", "relaxation", "retrace_every", "integrator",
               "precision", "converged", "steps", "retraces", "wall_time_s", "optics_wall_time_s", "peak_rss_MiB",
               "rss_before_MiB", "major_axis_um", "z_extent_um", "peak_traction_Pa", "net_force_x_pN",
               "net_force_y_pN", "net_force_z_pN", "err_major_axis", "err_z_extent", "err_peak_traction",
               "err_net_force", "err_deformation", "pareto"]


def _csv_rows(rows: list[dict]):
    for r in rows:
        f = r.get("net_force_pN") or [None, None, None]
        values = {**r, "net_force_x_pN": f[0], "net_force_y_pN": f[1], "net_force_z_pN": f[2]}
        yield [("" if values.get(c) is None else values.get(c)) for c in CSV_COLUMNS]


def machine() -> dict[str, Any]:
    """What the times were measured on."""
    import os

    import warp as wp

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    affinity = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {"cpu": cpu, "cores": os.cpu_count(), "cores_usable": affinity, "platform": platform.platform(),
            "python": platform.python_version(), "warp": wp.config.version}


def run_bench(scene_path: str | Path, out_dir: str | Path, size: str | Size = "full",
              overrides: dict | None = None, device: str = "cpu", quiet: bool = False) -> dict[str, Any]:
    """The study of one scene (module docstring); writes ``bench.csv`` (after every run),
    ``bench.png`` and ``bench.json`` into ``out_dir`` and returns the report (bench.json's data)."""
    from .simulation import Simulation

    size = SIZES[size] if isinstance(size, str) else size
    path = Path(scene_path)
    out = Path(out_dir)
    overrides = dict(overrides or {})
    scene = load_scene(path, {**overrides, **QUIET_OUTPUT})
    reference, base, settings = plan_study(scene, size)
    # refuse a bad setting before anything runs; settings that resolve to the same scene run once
    keys = {id(s): (load_scene(path, {**overrides, **QUIET_OUTPUT, **s.overrides}), s.precision)
            for s in [reference, base, *settings]}
    t_start = time.perf_counter()
    # compile (or load) every kernel module once, outside the timings
    warm_over = {**overrides, **QUIET_OUTPUT, **base.overrides, "solver.max_steps": 40}
    if scene.cell.shape == "sphere":
        warm_over["cell.mesh_level"] = 1
    if scene.beams:
        warm_over.update({k: 200 for k in _rays_keys(scene)})
    warm = load_scene(path, warm_over)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for precision in ("float64", *size.precisions):
            Simulation(warm, device=device, base_dir=path.parent, precision=precision).run(quiet=True)

    rows: list[dict] = []
    done: dict[tuple, dict] = {}

    def measure(setting: Setting) -> dict:
        key = keys[id(setting)]
        cached = done.get(key)
        row = dict(cached) if cached is not None else run_setting(path, setting, overrides, device)
        done.setdefault(key, row)
        row = {**row, "label": setting.label, "knob": setting.knob, "value": setting.value,
               "reused": cached is not None}
        return row

    ref = measure(reference)
    ref.update(errors_against(ref, ref))
    rows.append(ref)
    if ref["status"] != "ok":
        raise InstabilityError(0, None, f"the reference run of the bench failed ({ref['status']})")
    if not quiet:
        print(f"reference ({_describe_overrides(reference.overrides)}): {ref['wall_time_s']:.2f} s, "
              f"major axis {ref['major_axis_um']:.6f} µm", flush=True)
    base_row = None
    for setting in [base, *settings]:
        row = measure(setting)
        row.update(errors_against(row, ref))
        rows.append(row)
        if setting is base:
            base_row = row
        if not quiet:
            e = row["err_major_axis"]
            print(f"{setting.label:<32} {row['wall_time_s']:8.2f} s  major-axis error "
                  f"{'—' if e is None else f'{100 * e:.3g} %'}{'  (same run as above)' if row['reused'] else ''}",
                  flush=True)
        atomic_write_csv(out / "bench.csv", CSV_COLUMNS, _csv_rows(rows))

    study = [r for r in rows if r["knob"] != "reference" and not r["reused"]]
    front = {id(study[i]) for i in pareto_front(study)}
    for r in rows:
        r["pareto"] = id(r) in front
    atomic_write_csv(out / "bench.csv", CSV_COLUMNS, _csv_rows(rows))
    conv = convergence(rows, base_row)
    recs = recommend(rows, base_row)
    per_quantity = {q: recommend(rows, base_row, column=f"err_{q}", quantity=q.replace("_", " "))
                    for q in QUANTITIES}
    ref_error = _reference_error(conv, ref)
    report = {
        "scene": str(path), "title": scene.title, "mode": ref["mode"], "size": size.name,
        "overrides": overrides, "machine": machine(), "device": device,
        "reference": {"setting": reference.overrides, "wall_time_s": ref["wall_time_s"],
                      "major_axis_um": ref["major_axis_um"], "z_extent_um": ref["z_extent_um"],
                      "peak_traction_Pa": ref["peak_traction_Pa"], "net_optical_force_pN": ref["net_force_pN"],
                      "estimated_mesh_error_rel": ref_error},
        "base": {"setting": base.overrides, "wall_time_s": base_row["wall_time_s"],
                 "err_major_axis": base_row["err_major_axis"]},
        "convergence": conv,
        "recommendations": recs,
        "recommendations_by_quantity": per_quantity,
        "pareto": [r["label"] for r in rows if r["pareto"]],
        "runs": len(study) + 1, "bench_wall_time_s": time.perf_counter() - t_start,
        "columns": CSV_COLUMNS,
    }
    plot_pareto(rows, out / "bench.png", title=f"{scene.title}\n{ref['mode']} mode, {size.name} study",
                targets=TARGETS_REL)
    atomic_write_json(out / "bench.json", report)
    if not quiet:
        for r in recs:
            print(r["line"])
        print(f"wrote {out}/bench.csv, bench.json and bench.png ({report['bench_wall_time_s']:.0f} s)")
    return report


def _reference_error(conv: dict, ref: dict) -> float | None:
    """Richardson estimate of the reference's own mesh error in the major axis, relative: the
    finest successive difference d of the mesh sweep gives the error of its finer level as
    d / (2^p − 1); the reference, L levels finer still, has 2^(−pL) of that."""
    mesh = conv.get("mesh", {})
    major = mesh.get("major_axis")
    if not major or major["order"] is None or not np.isfinite(major["order"]) or major["order"] <= 0:
        return None
    p = major["order"]
    finer = ref["mesh_level"] - max(mesh["levels"])
    return float(major["differences"][-1] / (2.0 ** p - 1.0) * 2.0 ** (-p * finer) / ref["major_axis_um"])


def _describe_overrides(over: dict) -> str:
    return ", ".join(f"{k}={v}" for k, v in over.items())


def plot_pareto(rows: list[dict], path: Path, title: str = "", targets=TARGETS_REL) -> None:
    """Log–log error of the major axis against wall time, one marker per knob, the Pareto front."""
    from .figures import plt

    floor = 1e-7
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    study = [r for r in rows if r["knob"] != "reference" and r.get("err_major_axis") is not None]
    markers = "osD^v<>px*h"
    for i, knob in enumerate(dict.fromkeys(r["knob"] for r in study)):
        pts = [r for r in study if r["knob"] == knob]
        ax.loglog([r["wall_time_s"] for r in pts], [max(r["err_major_axis"], floor) for r in pts],
                  markers[i % len(markers)], ms=5, alpha=0.8, label=knob, linestyle="none")
    front = sorted((r for r in study if r.get("pareto")), key=lambda r: r["wall_time_s"])
    if front:
        ax.step([r["wall_time_s"] for r in front], [max(r["err_major_axis"], floor) for r in front], "k-",
                where="post", lw=1, label="Pareto front")
    for t in targets:
        ax.axhline(t, color="0.6", lw=0.8, ls="--")
        ax.text(ax.get_xlim()[0] if study else 1, t, f" {100 * t:g} %", va="bottom", fontsize=7, color="0.4")
    ref = next((r for r in rows if r["knob"] == "reference"), None)
    if ref is not None:
        ax.axvline(ref["wall_time_s"], color="0.6", lw=0.8, ls=":")
    ax.set_xlabel("wall time of one run (s)")
    ax.set_ylabel("relative error of the major axis")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    atomic_write(path, lambda p: fig.savefig(p, format="png", dpi=100))
    plt.close(fig)
