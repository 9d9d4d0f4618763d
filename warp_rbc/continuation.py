"""Continuation: a ramp of one scene key (a load's force, the trap's separation or power, …) in
which every point starts from the equilibrium of the point before it (a warm start), as an
experiment raises its force step by step; the start is the secant through the last two
equilibria (the displacement extrapolated linearly in the swept value) and the explicit step is
estimated on that start, not on the rest shape (:func:`warm_start`). A point that does not
settle — an InstabilityError after the stepper's own back-offs (warp_rbc.coupling.base.Stepper),
or no convergence within the step budget — is approached again in halves from the last settled
point (automatic sub-stepping): the step from it is halved on each failure, up to
``max_halvings`` times, and kept while the intermediate points settle; then the ramp stops there
with the cause. The measures of every point go to ``sweep.csv``: the swept value, the run's
scalar summary keys, the axial and transverse diameters along the pull axis (warp_rbc.beads), the
volume change, the sub-steps taken; the final shapes go to ``sweep_shapes.npz``.

``warp-rbc sweep`` calls :func:`run_continuation`; a script may call it with a scene file or a
:class:`warp_rbc.scene.Scene`.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .measures import pull_diameters_um
from .errors import InstabilityError
from .scene import QUIET_OUTPUT, Scene, load_scene, scene_from_dict

#: the summary keys copied into each row of sweep.csv (when the run reports them)
ROW_KEYS = ("converged", "steps", "retraces", "volume_change_rel", "area_change_rel", "major_axis_um",
            "minor_axis_um", "wall_time_s")
COLUMNS = ("axial_diameter_um", "transverse_diameter_um", *ROW_KEYS, "substeps", "stopped")


#: where a point of the ramp starts (run_continuation's ``predictor``)
PREDICTORS = ("secant", "previous")


def secant_start(x_old, v_old, x_prev, v_prev, value) -> np.ndarray | None:
    """The start (µm) for ``param`` = value: the secant through the last two settled shapes,
    x_prev + (x_prev − x_old)(value − v_prev)/(v_prev − v_old) — the displacement extrapolated
    linearly in the swept value, the first-order predictor of a continuation (Allgower & Georg,
    *Introduction to Numerical Continuation Methods*, 2003, ch. 2); ``x_prev`` when there is no
    earlier point of the same mesh."""
    if x_old is None or x_prev is None or np.shape(x_old) != np.shape(x_prev) or v_prev == v_old:
        return x_prev
    return x_prev + (x_prev - x_old) * ((value - v_prev) / (v_prev - v_old))


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _scene_maker(scene_or_path, overrides: dict[str, Any] | None):
    """A function value → Scene for ``param`` = value, on top of the base scene and ``overrides``."""
    if isinstance(scene_or_path, Scene):
        base, raw = scene_or_path, scene_or_path.to_dict()
        src = base.source
        base_dir = Path(src).parent if src and not src.startswith("<") else None

        def make(param: str, value) -> Scene:
            return scene_from_dict(raw, source=src, overrides={**(overrides or {}), param: value},
                                   base_dir=base_dir, check_run=True)
    else:
        path = Path(scene_or_path)

        def make(param: str, value) -> Scene:
            return load_scene(path, {**(overrides or {}), param: value}, check_run=True)
    return make


def warm_start(sim, x_um: np.ndarray) -> None:
    """Start ``sim`` (not yet run) from the positions ``x_um`` (µm), with its explicit step estimated
    on that shape rather than on the rest shape: a stretched membrane is stiffer (WLC springs near
    their contour length), and FIRE's largest step — half the stability limit of the shape it was
    estimated on — taken from the rest shape sits at 0.6–0.7 of the stretched shape's limit, where
    the stiffest modes ring and FIRE restarts every ~40 steps, so that the slow modes creep
    (docs/natural_cell.md, "Speed"). An explicit ``solver.dt_s`` and the implicit viscous step
    are kept as they are."""
    from .integrate import estimate_stiffness, make_solver

    sim.state.set_positions(x_um)
    spec = sim.scene.solver
    if sim.stiffness is None or spec.dt_s != "auto":
        return
    sim.stiffness = estimate_stiffness(sim.model, sim.all_terms, positions_um=x_um)
    sim.solver = make_solver(sim.model, spec.integrator, spec.dt_s, sim.stiffness, source=sim.scene.source)


def solve_point(make, param: str, value, x_prev, device: str = "cpu"):
    """One point: the scene at ``param`` = value (``make``), started from ``x_prev`` (µm; None: the
    rest shape), run to its end: (row, final vertices, faces). Raises InstabilityError."""
    from .simulation import Simulation

    scene = make(param, value)
    sim = Simulation(scene, device=device)
    if x_prev is not None and np.shape(x_prev) == sim.model.rest_vertices_um.shape:
        warm_start(sim, x_prev)  # (a key that changes the mesh starts cold)
    t0 = time.perf_counter()
    summary = sim.run(quiet=True).summary
    x = sim.vertices
    row = {"value": value, **pull_diameters_um(x, scene.pull_axis)}
    row.pop("transverse_direction")
    row.update({k: summary.get(k) for k in ROW_KEYS})
    row["wall_time_s"] = time.perf_counter() - t0
    return row, x, sim.faces


def run_continuation(scene_path_or_scene, param: str, values, out_dir=None, *, overrides: dict | None = None,
                     device: str = "cpu", max_halvings: int = 4, on_point: Callable | None = None,
                     predictor: str = "secant") -> list[dict]:
    """Run ``param`` through ``values`` in order, each point warm-started from the last settled
    shape; returns one row (dict) per value and writes ``out_dir/sweep.csv`` and
    ``out_dir/sweep_shapes.npz`` when ``out_dir`` is given. Each point runs without USD and
    figures. A point that does not settle is reached in steps from the last settled value, the
    step halved on each failure (at most ``max_halvings`` times; the settled intermediate values
    count as ``substeps``); if it still does not, its row says why (``stopped``) and the ramp
    ends there. Only real-valued (float) points are sub-stepped: an integer or a string (a mesh
    level, a membrane law) is run as it is, and a point whose mesh differs from the last one
    starts from its own rest shape.

    ``predictor``: where a point starts — ``"secant"`` (default) the displacement extrapolated
    linearly in ``param`` from the last two settled points of the same mesh (:func:`secant_start`;
    the last point alone until there are two), ``"previous"`` the last settled shape.

    ``on_point(row)`` is called after each point (a progress line)."""
    if predictor not in PREDICTORS:
        raise ValueError(f"predictor must be one of {PREDICTORS}, not {predictor!r}")
    make = _scene_maker(scene_path_or_scene, {**QUIET_OUTPUT, **(overrides or {})})
    values = list(values)
    rows: list[dict] = []
    shapes: list[np.ndarray] = []
    faces = None
    x_prev, v_prev = None, None
    x_old, v_old = None, None  # the settled point before the last (the secant's other end)

    for value in values:
        numeric = _is_number(value) and _is_number(v_prev) and not isinstance(value, int)
        step = value - v_prev if numeric else None
        target, substeps, halvings, row = value, 0, 0, None
        while True:
            try:
                start = x_prev
                if predictor == "secant" and numeric:
                    start = secant_start(x_old, v_old, x_prev, v_prev, target)
                row, x, faces = solve_point(make, param, target, start, device)
                ok = bool(row["converged"])
                cause = None if ok else "not converged"
            except InstabilityError as exc:
                ok, cause, row = False, str(exc), None
            if ok:
                x_old, v_old = (x_prev, v_prev) if np.shape(x_prev) == np.shape(x) else (None, None)
                x_prev, v_prev = x, target
                if target == value:
                    break
                substeps += 1  # a settled intermediate point: go on with the same step
                target = value if abs(value - target) <= abs(step) else target + step
                continue
            if not numeric or halvings >= max_halvings:
                row = row or {"value": target, "axial_diameter_um": None, "transverse_diameter_um": None,
                              **{k: None for k in ROW_KEYS}}
                row["converged"] = False
                row["stopped"] = (f"{cause} at {param} = {target:g} (the step from {v_prev:g} halved {halvings} times)"
                                  if numeric else str(cause))
                row["value"] = value
                break
            step *= 0.5
            halvings += 1
            target = v_prev + step
        row["substeps"] = substeps
        row.setdefault("stopped", "")
        rows.append(row)
        if x_prev is not None:
            shapes.append(np.full_like(x_prev, np.nan) if row["stopped"] else x_prev.copy())
        if on_point is not None:
            on_point(row)
        if row["stopped"]:
            break

    if out_dir is not None:
        write_continuation(out_dir, param, rows, shapes, faces)
    return rows


def write_continuation(out_dir, param: str, rows: list[dict], shapes=None, faces=None) -> Path:
    """``sweep.csv`` (one row per point: the swept value under its key's name, then
    :data:`COLUMNS`) and, with shapes, ``sweep_shapes.npz`` (values, vertices per point, faces)."""
    from .io import atomic_write_csv

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    header = [param, *COLUMNS]
    atomic_write_csv(out / "sweep.csv", header, [[r.get("value"), *[r.get(k) for k in COLUMNS]] for r in rows])
    if shapes and faces is not None and len(shapes) == len(rows):
        np.savez_compressed(out / "sweep_shapes.npz", values=np.array([str(r["value"]) for r in rows]),
                            vertices_um=np.stack(shapes), faces=np.asarray(faces))
    return out / "sweep.csv"
