"""Sweeps: one run per value of a scene key (and per solver mode), collected into ``sweep.csv``
and a Fig. 7-style plot of the major axis against the swept value."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .io import atomic_write_csv
from .scene import load_scene

PAPER_SEPARATIONS_UM = (0.0, 1.27, 2.54, 3.80, 5.07, 6.34)


@dataclass(frozen=True)
class SweepTask:
    """One independent run: the scene file, the overrides that define it, where it writes."""

    scene_path: str
    overrides: dict[str, Any]
    out_dir: str
    device: str = "cpu"


def run_task(task: SweepTask) -> dict[str, Any]:
    """Run one point of a sweep (importable, picklable: executors call it in other processes)."""
    from .simulation import Simulation

    path = Path(task.scene_path)
    scene = load_scene(path, task.overrides)
    return Simulation(scene, device=task.device, base_dir=path.parent).run(out_dir=Path(task.out_dir), quiet=True).summary


#: the longest run-folder name a sweep makes (file systems allow 255 bytes)
MAX_NAME_CHARS = 100


def folder_name(text: str) -> str:
    """A safe folder name from a value: letters, digits and ``.=+-_`` kept, anything else (``/``,
    ``..``, spaces, control characters) replaced by ``_``; no leading dot; at most
    :data:`MAX_NAME_CHARS` characters. A name can never leave its parent folder."""
    name = re.sub(r"[^A-Za-z0-9.=+_-]", "_", str(text))
    name = re.sub(r"\.{2,}", "_", name).lstrip(".") or "_"
    return name[:MAX_NAME_CHARS]


def plan(scene_path, param: str, values, modes, out_dir, base_overrides=None, device="cpu") -> list[SweepTask]:
    """The tasks of a sweep; every scene is validated here, before any run starts. Each run goes
    to ``out_dir/<mode>/<param>=<value>`` with the name made safe (:func:`folder_name`)."""
    tasks, used = [], set()
    for mode in modes:
        for value in values:
            overrides = dict(base_overrides or {})
            overrides[param] = value
            if mode is not None:
                overrides["solver.mode"] = mode
            load_scene(scene_path, overrides)  # refuse a bad value before anything runs
            base = name = folder_name(f"{param}={value}")
            k = 1
            while (mode, name) in used:  # two values that read alike once made safe
                k += 1
                name = f"{base[:MAX_NAME_CHARS - 8]}-{k}"
            used.add((mode, name))
            sub = Path(out_dir) / folder_name(mode or "run") / name
            tasks.append(SweepTask(str(scene_path), overrides, str(sub), device))
    return tasks


SCALAR_KEYS = ("major_axis_um", "minor_axis_um", "z_extent_um", "initial_diameter_um", "deformation_percent",
               "volume_um3", "volume_change_rel", "area_change_rel", "untraced_power_fraction", "converged",
               "steps", "retraces", "sim_time_s", "wall_time_s", "mesh_vertices", "rays_per_beam",
               "retardation_time_s")
#: after SCALAR_KEYS: the recovery fit of a run whose light (or load) went off — its τ (s) and the
#: history column it fitted — so a sweep over the membrane viscosity gives the τ-against-η table
RECOVERY_KEYS = ("relaxation_tau_s", "relaxation_column")


def run_sweep(tasks: list[SweepTask], param: str, out_dir, runner: Callable = None, title: str = "") -> list[dict]:
    """Run the tasks (``runner`` maps run_task over them; default: one after another) and write
    ``sweep.csv`` (one row per run, the summary's scalar keys) and ``sweep.png``."""
    runner = runner or (lambda fn, items: [fn(t) for t in items])
    summaries = runner(run_task, tasks)
    rows, header = [], ["mode", param, *SCALAR_KEYS, *RECOVERY_KEYS]
    for task, summary in zip(tasks, summaries):
        fit = summary.get("relaxation") or {}
        tau = fit.get("tau_s")
        rows.append([summary.get("mode"), task.overrides[param], *[summary.get(k) for k in SCALAR_KEYS],
                     tau[0] if isinstance(tau, list | tuple) and tau else None, fit.get("column")])
    out = Path(out_dir)
    atomic_write_csv(out / "sweep.csv", header, rows)
    from .figures import sweep_figure

    curves: dict[str, tuple[list, list]] = {}
    for row in rows:
        xs, ys = curves.setdefault(row[0], ([], []))
        xs.append(float(row[1]))
        ys.append(np.nan if row[2] is None else float(row[2]))
    sweep_figure(curves, param, out / "sweep.png", title=title)
    return summaries
