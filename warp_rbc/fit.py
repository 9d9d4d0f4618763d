"""Fitting scene parameters (Eh, ρ, …) to a measured curve of major axis against beam separation,
as the paper fits Eh and ρ to its Fig. 7 data (docs/physics.md §2).

Data: a CSV with columns ``separation_um, major_axis_um[, std_um]`` (µm; lines starting with ``#``
are comments). Model: one simulation per distinct separation (``trap.separation_um``), the scene's
mode or the one asked for. Fit: weighted least squares (``scipy.optimize.least_squares``, trust
region reflective, bounds) on residuals (model − data)/σ; with a ``std_um`` column the errors are
taken as absolute, without one σ = 1 and the covariance is scaled by the reduced χ². Standard
errors and correlations come from the Jacobian at the optimum, cov = (JᵀJ)⁻¹.

Speed: the runs of one forward pass (all separations, and in a Jacobian pass every parameter's
shifted point as well) are independent and a runner (executors.py) maps them over processes or a
Dask cluster. In the modes that relax a mesh (static, iterative, dynamic) each run starts from the
equilibria already found at its separation — extrapolated linearly in the parameters once a
Jacobian pass has spanned them — and an iterative or dynamic run traces its first load on that
start. The fit stops when the next Gauss–Newton step is below ``step_tolerance`` (5 %) of every
standard error: past that the finite-difference Jacobian's own error (a few % of σ) and the
model's noise (its shape tolerance) are all that is being fitted."""

from __future__ import annotations

import csv
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from .errors import SceneError
from .scene import QUIET_OUTPUT, load_scene

DEFAULT_PARAMS = ("membrane.Eh_uN_per_m", "cell.radius_um")
SEPARATION_KEY = "trap.separation_um"
REQUIRED_COLUMNS = ("separation_um", "major_axis_um")
OPTIONAL_COLUMNS = ("std_um",)
MODES = ("analytic", "static", "iterative", "dynamic")
# finite-difference step relative to the start values (the parameters are fitted as x / x_start):
# well above the jitter of the model in ρ (ray hits move across mesh edges as the mesh rescales:
# ~1e-4 µm), small against the curvature
DEFAULT_DIFF_STEP = 1e-2
# relative tolerance on the parameters: far below any standard error a curve of a few points gives
DEFAULT_XTOL = 1e-5
# the fit ends when the next Gauss–Newton step is below this fraction of every standard error: the
# forward-difference Jacobian (DEFAULT_DIFF_STEP) alone moves that step by ~2 % of σ near the optimum
DEFAULT_STEP_TOLERANCE = 0.05
# limits of a data file, with their reasons: each distinct separation is one forward run in every
# pass of the fit (≈ 2–10 s each at the balanced preset), so more than MAX_SEPARATIONS would run
# for hours; repeated measurements at a separation cost nothing but are capped at MAX_DATA_ROWS
# (a curve of a few cells' repeats); lengths are µm, and a cell is a few µm across, so a length
# beyond MAX_LENGTH_UM is a unit mistake (nm or m), not a measurement
MAX_DATA_ROWS = 1000
MAX_SEPARATIONS = 64
MAX_LENGTH_UM = 100.0
# what fit.json records of each forward run
RUN_RECORD_KEYS = ("major_axis_um", "converged", "warm_start", "retried_cold", "steps", "retraces", "wall_time_s")


# ---------------------------------------------------------------------------- data
@dataclass(frozen=True)
class FitData:
    """A measured curve: separations D (µm), major axes (µm), their standard deviations (µm) or None."""

    separation_um: np.ndarray
    major_axis_um: np.ndarray
    std_um: np.ndarray | None
    source: str = "<data>"
    comments: tuple[str, ...] = ()

    @property
    def n_points(self) -> int:
        return int(self.separation_um.size)


def load_data(path: str | Path) -> FitData:
    """Read and validate a data file; SceneError naming the file, row (and line) and column."""
    path = Path(path)
    src = str(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise SceneError(src, "", f"cannot read the data file ({exc.strerror or exc})") from None
    except UnicodeDecodeError:
        raise SceneError(src, "", "not a UTF-8 text file", "a CSV file") from None
    comments, lines = [], []
    for lineno, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if stripped.startswith("#"):
            comments.append(stripped.lstrip("#").strip())
        elif stripped:
            lines.append((lineno, line))
    if not lines:
        raise SceneError(src, "", "no header line and no data", f"a header with columns {', '.join(REQUIRED_COLUMNS)}"
                                                               f"[, {OPTIONAL_COLUMNS[0]}]")
    header_line, header_text = lines[0]
    header = [h.strip() for h in next(csv.reader([header_text]))]
    allowed = f"{', '.join(REQUIRED_COLUMNS + OPTIONAL_COLUMNS)} (std_um optional)"
    for name in header:
        if header.count(name) > 1:
            raise SceneError(src, f"line {header_line}, column {name}", "duplicate column", allowed)
        if name not in REQUIRED_COLUMNS + OPTIONAL_COLUMNS:
            raise SceneError(src, f"line {header_line}, column {name!r}", "unknown column", allowed)
    for name in REQUIRED_COLUMNS:
        if name not in header:
            raise SceneError(src, f"line {header_line}, column {name}", "missing column", allowed)
    columns: dict[str, list[float]] = {name: [] for name in header}
    if len(lines) - 1 > MAX_DATA_ROWS:
        raise SceneError(src, f"row {MAX_DATA_ROWS + 1} (line {lines[MAX_DATA_ROWS + 1][0]})",
                         f"{len(lines) - 1} data rows, more than the limit of {MAX_DATA_ROWS}",
                         f"at most {MAX_DATA_ROWS} rows (repeats at one separation: average them)")
    for row, (lineno, line) in enumerate(lines[1:], start=1):
        cells = [c.strip() for c in next(csv.reader([line]))]
        where = f"row {row} (line {lineno})"
        if len(cells) != len(header):
            raise SceneError(src, where, f"{len(cells)} cells, the header has {len(header)}", ", ".join(header))
        for name, cell in zip(header, cells):
            key = f"{where}, column {name}"
            try:
                value = float(cell)
            except ValueError:
                raise SceneError(src, key, f"not a number: {cell!r}", "a finite number in µm") from None
            if not math.isfinite(value):
                raise SceneError(src, key, f"not finite: {cell!r}", "a finite number in µm")
            if name == "separation_um" and value < 0:
                raise SceneError(src, key, f"negative length {value:g} µm", "separation_um >= 0")
            if name in ("major_axis_um", "std_um") and value <= 0:
                what = "negative length" if value < 0 else "zero"
                raise SceneError(src, key, f"{what} {value:g} µm", f"{name} > 0")
            if value > MAX_LENGTH_UM:
                raise SceneError(src, key, f"{value:g} µm is out of range (a cell is a few µm; a unit mistake?)",
                                 f"0..{MAX_LENGTH_UM:g} µm")
            columns[name].append(value)
    if not columns["separation_um"]:
        raise SceneError(src, f"line {header_line}", "a header but no data rows", "one row per separation")
    distinct = np.unique(columns["separation_um"])
    if len(distinct) > MAX_SEPARATIONS:
        raise SceneError(src, "column separation_um", f"{len(distinct)} distinct separations, more than the limit of "
                         f"{MAX_SEPARATIONS} (each is a forward run in every pass of the fit)",
                         f"at most {MAX_SEPARATIONS} separations")
    std = np.asarray(columns["std_um"], dtype=float) if "std_um" in columns else None
    return FitData(np.asarray(columns["separation_um"], dtype=float), np.asarray(columns["major_axis_um"], dtype=float),
                   std, src, tuple(comments))


def write_data(path: str | Path, separation_um, major_axis_um, std_um=None, comments: Sequence[str] = ()) -> Path:
    """Write a data file in the format ``load_data`` reads (atomically; ``comments`` as ``#`` lines)."""
    from .io import atomic_write_text

    lines = [f"# {c}" if c else "#" for c in comments]
    lines.append("separation_um,major_axis_um" + (",std_um" if std_um is not None else ""))
    for i, (d, a) in enumerate(zip(separation_um, major_axis_um)):
        lines.append(f"{float(d):.4f},{float(a):.6f}" + (f",{float(std_um[i]):.4f}" if std_um is not None else ""))
    return atomic_write_text(path, "\n".join(lines) + "\n")


# ---------------------------------------------------------------------------- forward model
@dataclass(frozen=True)
class ForwardTask:
    """One forward run: the scene, its overrides (parameters, separation, mode), the device, and
    optionally the vertex positions (µm) to start the relaxation from (a warm start)."""

    scene_path: str
    overrides: dict[str, Any]
    device: str = "cpu"
    initial_positions_um: np.ndarray | None = None


def run_forward(task: ForwardTask) -> dict[str, Any]:
    """Run one point of a forward pass (importable, picklable: executors call it in other processes);
    returns the summary's scalars that a fit needs and the final vertex positions (µm). A warm start
    that does not settle (or blows up) is run again from the rest shape: a long step of the fit can
    land a start in another basin of the fixed-point loop (a far-stretched cell pulled further)."""
    from .errors import InstabilityError
    from .simulation import Simulation

    path = Path(task.scene_path)
    scene = load_scene(path, task.overrides)
    sim = Simulation(scene, device=task.device, base_dir=path.parent)
    warm = False
    if task.initial_positions_um is not None and sim.mode in ("static", "iterative", "dynamic"):
        x0 = np.asarray(task.initial_positions_um, dtype=float)
        if x0.shape == (sim.model.n_vertices, 3):
            sim.state.set_positions(x0)
            warm = True
    t0 = time.perf_counter()
    try:
        s = sim.run(out_dir=None, quiet=True).summary
    except InstabilityError:
        if not warm:
            raise
        s = None
    if warm and (s is None or not s["converged"]):
        spent = time.perf_counter() - t0
        cold = run_forward(ForwardTask(task.scene_path, task.overrides, task.device))
        return {**cold, "retried_cold": True, "wall_time_s": cold["wall_time_s"] + spent}
    return {"major_axis_um": s["major_axis_um"], "initial_diameter_um": s["initial_diameter_um"],
            "converged": s["converged"], "steps": s["steps"], "retraces": s["retraces"],
            "wall_time_s": s["wall_time_s"], "mode": s["mode"], "warm_start": warm, "retried_cold": False,
            "vertices_um": sim.state.vertices_um() if sim.mode != "analytic" else None}


@dataclass
class _WarmEntry:
    values: np.ndarray
    radius_um: float
    vertices_um: np.ndarray


@dataclass
class ForwardModel:
    """Major axis (µm) at the given separations as a function of the fitted parameters: one
    runner call (one forward pass) per batch of parameter points, warm starts kept per separation."""

    scene_path: str
    params: tuple[str, ...]
    separations_um: np.ndarray
    base_overrides: dict[str, Any]
    runner: Callable
    device: str = "cpu"
    warm_start: bool = True
    n_passes: int = 0
    runs: list = field(default_factory=list)  # one record per forward run, in order
    on_pass: Callable | None = None  # called with the model after each pass
    _warm: dict = field(default_factory=dict)
    _memo: dict = field(default_factory=dict)

    @property
    def n_runs(self) -> int:
        return len(self.runs)

    @property
    def n_warm(self) -> int:
        return sum(r["warm_start"] for r in self.runs)

    @property
    def unconverged(self) -> int:
        return sum(not r["converged"] for r in self.runs)

    @property
    def run_wall_time_s(self) -> float:
        return float(sum(r["wall_time_s"] for r in self.runs))

    def overrides(self, values: Sequence[float], separation_um: float, mode: str | None = None) -> dict[str, Any]:
        o = dict(self.base_overrides)
        o.update(QUIET_OUTPUT)
        o.update({k: float(v) for k, v in zip(self.params, values)})
        o[SEPARATION_KEY] = float(separation_um)
        if mode is not None:
            o["solver.mode"] = mode
        return o

    def _radius(self, values) -> float:
        if "cell.radius_um" in self.params:
            return float(values[self.params.index("cell.radius_um")])
        return float(self.base_overrides.get("cell.radius_um", 0.0) or 0.0)

    def start_positions_um(self, d: float, values: np.ndarray) -> np.ndarray | None:
        """The shape to start the run at (d, values) from: the equilibria already found at d,
        extrapolated linearly in the parameters when they span all of them (a finite-difference
        pass does), else the nearest one scaled by the ratio of the radii; None without any."""
        entries = self._warm.get(d)
        if not self.warm_start or not entries:
            return None
        scale = np.maximum(np.abs(values), 1e-300)
        ranked = sorted(entries, key=lambda e: float(np.sum(((e.values - values) / scale) ** 2)))
        near, others = ranked[0], ranked[1:2 * len(values) + 1]
        if len(others) >= len(values):
            du = np.array([(e.values - near.values) / scale for e in others])
            sv = np.linalg.svd(du, compute_uv=False)
            if sv[-1] > 1e-3 * sv[0]:
                dx = np.array([(e.vertices_um - near.vertices_um).ravel() for e in others])
                gradient, *_ = np.linalg.lstsq(du, dx, rcond=None)
                return near.vertices_um + (((values - near.values) / scale) @ gradient).reshape(-1, 3)
        r_new = self._radius(values)
        ratio = r_new / near.radius_um if near.radius_um > 0 and r_new > 0 else 1.0
        return near.vertices_um * ratio  # the cell centre is at the origin: scaling keeps it there

    def evaluate(self, points: Sequence[Sequence[float]], mode: str | None = None) -> np.ndarray:
        """Major axes (µm), points × separations; the points not evaluated before run in one
        runner call, each from the equilibria known before it (``mode`` given: cold, not kept)."""
        points = [np.asarray(v, dtype=float) for v in points]
        keys = [(tuple(v.tolist()), mode) for v in points]
        todo = list(dict.fromkeys(k for k in keys if k not in self._memo))
        if todo:
            jobs = [(np.asarray(k[0]), float(d)) for k in todo for d in self.separations_um]
            tasks = [ForwardTask(self.scene_path, self.overrides(v, d, mode), self.device,
                                 None if mode is not None else self.start_positions_um(d, v)) for v, d in jobs]
            results = self.runner(run_forward, tasks)
            self.n_passes += 1
            rows = np.empty((len(todo), len(self.separations_um)))
            for j, ((v, d), r) in enumerate(zip(jobs, results)):
                rows.flat[j] = r["major_axis_um"]
                self.runs.append({"pass": self.n_passes, "separation_um": d, "mode": r["mode"],
                                  "params": dict(zip(self.params, v.tolist())),
                                  **{k: r[k] for k in RUN_RECORD_KEYS}})
                if mode is None and self.warm_start and r["vertices_um"] is not None:
                    entries = self._warm.setdefault(d, [])
                    entries.append(_WarmEntry(v, self._radius(v), r["vertices_um"]))
                    del entries[:-8]  # the most recent few are the near ones
            for k, row in zip(todo, rows):
                self._memo[k] = row
            if self.on_pass is not None:
                self.on_pass(self)
        return np.array([self._memo[k] for k in keys])

    def __call__(self, values: Sequence[float], mode: str | None = None) -> np.ndarray:
        return self.evaluate([values], mode)[0]


# ---------------------------------------------------------------------------- the fit
def scene_value(scene, dotted: str, source: str):
    """The resolved value of a dotted scene key (``table.key``, ``beams.0.key``)."""
    node: Any = scene.to_dict()
    for part in dotted.split("."):
        if isinstance(node, list) and part.isdigit() and int(part) < len(node):
            node = node[int(part)]
        elif isinstance(node, dict) and part in node:
            node = node[part]
        else:
            raise SceneError(source, dotted, "no such scene key (or it has no value to start from)",
                             "a numeric scene key, e.g. membrane.Eh_uN_per_m, cell.radius_um")
    return node


def _check_params(params: Sequence[str], scene, source: str) -> np.ndarray:
    if not params:
        raise SceneError(source, "--params", "no parameters to fit", "comma-separated scene keys")
    if len(set(params)) != len(params):
        raise SceneError(source, "--params", "a parameter is named twice", "distinct scene keys")
    start = []
    for key in params:
        if key == SEPARATION_KEY:
            raise SceneError(source, key, "the separation is the data's independent variable", "another scene key")
        value = scene_value(scene, key, source)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SceneError(source, key, f"not a number ({value!r}) and cannot be fitted", "a numeric scene key")
        if value == 0:
            raise SceneError(source, key, "starts at 0: the fit works relative to the start value", "a non-zero start")
        start.append(float(value))
    return np.asarray(start)


def _bounds(params, start, bounds: dict | None, source: str):
    lo, hi = [], []
    for key, x0 in zip(params, start):
        if bounds and key in bounds:
            a, b = (float(v) for v in bounds[key])
        elif x0 > 0:  # a positive physical quantity: a decade either way
            a, b = x0 / 10.0, x0 * 10.0
        else:
            a, b = -np.inf, np.inf
        if not a < b or not (a <= x0 <= b):
            raise SceneError(source, key, f"bounds [{a:g}, {b:g}] do not contain the start {x0:g}",
                             "lower < upper around the start value")
        lo.append(a)
        hi.append(b)
    return np.asarray(lo), np.asarray(hi)


def fit(scene_path: str | Path, data: FitData, params: Sequence[str] = DEFAULT_PARAMS,
        overrides: dict[str, Any] | None = None, mode: str | None = None, runner: Callable | None = None,
        device: str = "cpu", bounds: dict[str, tuple[float, float]] | None = None,
        diff_step: float = DEFAULT_DIFF_STEP, xtol: float = DEFAULT_XTOL,
        step_tolerance: float = DEFAULT_STEP_TOLERANCE, max_nfev: int | None = None,
        warm_start: bool = True, x_scale="jac",
        compare_analytic: bool = True, out_dir: str | Path | None = None, title: str | None = None,
        quiet: bool = True, warm_starts: dict | None = None) -> dict[str, Any]:
    """Fit ``params`` (dotted scene keys; start = the scene's values after ``overrides``) to ``data``.

    Returns the report written as ``fit.json`` (and ``fit.png``) into ``out_dir`` when given:
    best values, standard errors, correlation, χ², reduced χ², forward runs, wall time, the model
    curve at the optimum and the analytic-mode (static theory) curve at the same parameters. While
    it runs, ``fit.json`` holds the partial state after every forward pass (``"partial": true``:
    the best point so far and every run); unless ``quiet`` a line per pass goes to stderr.
    ``warm_starts``: a dict that keeps the equilibria found (per separation) for the next fit of
    the same scene — the next cell of a batch starts from them."""
    from . import __version__
    from scipy.optimize import least_squares

    t0 = time.perf_counter()
    scene_path = Path(scene_path)
    source = str(scene_path)
    params = tuple(p.strip() for p in params)
    base = dict(overrides or {})
    if mode is not None:
        if mode not in MODES:
            raise SceneError(source, "--mode", f"unknown mode {mode!r}", ", ".join(MODES))
        base["solver.mode"] = mode
    scene = load_scene(scene_path, base)
    start = _check_params(params, scene, source)
    if data.n_points < len(params):
        raise SceneError(data.source, "", f"{data.n_points} data points for {len(params)} parameters",
                         "at least as many points as fitted parameters")
    lo, hi = _bounds(params, start, bounds, source)
    for d in np.unique(data.separation_um):  # refuse a bad separation or value before anything runs
        load_scene(scene_path, {**base, SEPARATION_KEY: float(d), **dict(zip(params, map(float, lo)))})
        load_scene(scene_path, {**base, SEPARATION_KEY: float(d), **dict(zip(params, map(float, hi)))})
    if not diff_step > 0:
        raise SceneError(source, "--diff-step", f"{diff_step!r}", "a positive relative step, e.g. 1e-3")
    if not step_tolerance >= 0:
        raise SceneError(source, "--step-tolerance", f"{step_tolerance!r}", "a fraction of a standard error >= 0")
    run = runner or (lambda fn, items: [fn(t) for t in items])
    separations, index = np.unique(data.separation_um, return_inverse=True)
    model = ForwardModel(str(scene_path), params, separations, base, run, device, warm_start)
    if warm_starts is not None:
        model._warm = warm_starts
    sigma = data.std_um if data.std_um is not None else np.ones(data.n_points)
    y = data.major_axis_um

    def after_pass(m: ForwardModel) -> None:
        """The partial result an interrupted fit leaves: the best point so far, every run."""
        chi2, values = min((float(np.sum(((row[index] - y) / sigma) ** 2)), k[0])
                           for k, row in m._memo.items() if k[1] is None)
        elapsed = time.perf_counter() - t0
        if out_dir is not None:
            from .io import atomic_write_json

            atomic_write_json(Path(out_dir) / "fit.json", {
                "partial": True, "scene": source, "data": data.source, "params": list(params),
                "start": dict(zip(params, start.tolist())), "best_so_far": dict(zip(params, values)),
                "chi2_so_far": chi2, "forward_passes": m.n_passes, "forward_runs": m.n_runs,
                "wall_time_s": elapsed, "runs": m.runs})
        if not quiet:
            best = ", ".join(f"{k} {v:.6g}" for k, v in zip(params, values))
            print(f"fit: pass {m.n_passes}, {m.n_runs} runs, {elapsed:.0f} s; best so far chi2 {chi2:.4g} at {best}",
                  file=sys.stderr, flush=True)

    model.on_pass = after_pass

    lb, ub = lo / start, hi / start
    last = {}

    def residuals(u):
        return (model(u * start)[index] - y) / sigma

    def jacobian(u):
        """Forward differences, all parameters' runs in one pass, each started from the run at u."""
        f0 = residuals(u)
        h = diff_step * np.maximum(np.abs(u), 1.0)
        h = np.where(u + h > ub, -h, h)
        shifted = model.evaluate([(u + np.eye(len(u))[i] * h[i]) * start for i in range(len(u))])
        jac = ((shifted[:, index] - y) / sigma - f0).T / h
        last.update(u=u.copy(), jac=jac)
        return jac

    def stop_when_settled(intermediate_result):
        """Stop once the Gauss–Newton step from here moves every parameter by less than
        ``step_tolerance`` of its standard error: the model's own noise is all that is left."""
        u, f = intermediate_result.x, intermediate_result.fun
        if "u" not in last or not np.array_equal(last["u"], u):
            return
        jac = last["jac"]
        step = np.clip(u - np.linalg.pinv(jac) @ f, lb, ub) - u
        cov = np.linalg.pinv(jac.T @ jac)
        if data.std_um is None and data.n_points > len(params):
            cov = cov * float(f @ f) / (data.n_points - len(params))
        if np.all(np.abs(step) <= step_tolerance * np.sqrt(np.clip(np.diag(cov), 0.0, None))):
            raise StopIteration

    res = least_squares(residuals, np.ones(len(params)), jac=jacobian, bounds=(lb, ub), method="trf",
                        x_scale=x_scale, xtol=xtol, ftol=xtol**2, gtol=1e-10, max_nfev=max_nfev,
                        callback=stop_when_settled)
    settled = res.status == -2
    best = res.x * start
    n, p = data.n_points, len(params)
    chi2 = float(np.sum(res.fun**2))
    dof = n - p
    red = chi2 / dof if dof > 0 else None
    jac = np.asarray(res.jac, dtype=float)
    cov_u = np.linalg.pinv(jac.T @ jac)
    if data.std_um is None:
        cov_u = cov_u * (red if red is not None else np.nan)
    cov = cov_u * np.outer(start, start)
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se, se)
    fitted_curve = model(best)  # the model at the optimum (memoised: least_squares evaluated it)
    analytic_curve = None
    if compare_analytic:
        mode_now = scene.solver.mode
        analytic_curve = fitted_curve if mode_now == "analytic" else model(best, mode="analytic")
    at_bound = [bool(np.isclose(b, l, rtol=1e-6) or np.isclose(b, h, rtol=1e-6)) for b, l, h in zip(best, lo, hi)]
    report = {
        "partial": False, "scene": source, "data": data.source, "mode": scene.solver.mode, "params": list(params),
        "start": dict(zip(params, start.tolist())),
        "bounds": {k: [float(a), float(b)] for k, a, b in zip(params, lo, hi)},
        "best": dict(zip(params, best.tolist())),
        "standard_error": dict(zip(params, se.tolist())),
        "relative_standard_error": dict(zip(params, (se / np.abs(best)).tolist())),
        "covariance": cov.tolist(), "correlation": corr.tolist(), "at_bound": dict(zip(params, at_bound)),
        "chi2": chi2, "dof": dof, "reduced_chi2": red,
        "errors": "absolute (std_um column)" if data.std_um is not None else "scaled by the reduced chi2 (no std_um)",
        "success": bool(res.success or settled), "status": int(res.status),
        "message": (f"the Gauss–Newton step is below {step_tolerance:g} standard errors" if settled
                    else str(res.message)),
        "nfev": int(res.nfev), "njev": int(res.njev) if res.njev is not None else None,
        "forward_passes": model.n_passes, "forward_runs": model.n_runs, "warm_started_runs": model.n_warm,
        "unconverged_runs": model.unconverged, "run_wall_time_s": model.run_wall_time_s, "runs": model.runs,
        "diff_step": diff_step, "executor": getattr(runner, "spec", "local:1" if runner is None else "custom"),
        "device": device, "overrides": {k: v for k, v in base.items()},
        "points": {"separation_um": data.separation_um.tolist(), "major_axis_um": y.tolist(),
                   "std_um": data.std_um.tolist() if data.std_um is not None else None,
                   "model_um": fitted_curve[index].tolist(),
                   "residual_um": (fitted_curve[index] - y).tolist()},
        "curve": {"separation_um": separations.tolist(), "model_um": fitted_curve.tolist(),
                  "analytic_um": analytic_curve.tolist() if analytic_curve is not None else None},
        "data_comments": list(data.comments),
        "warp_rbc_version": __version__,
    }
    report["wall_time_s"] = time.perf_counter() - t0
    if out_dir is not None:
        write_fit(out_dir, report, title if title is not None else scene.title)
    return report


def write_fit(out_dir: str | Path, report: dict, title: str = "") -> None:
    """``fit.json`` and the Fig. 7-style ``fit.png`` (atomically)."""
    from .fit_figure import fit_figure
    from .io import atomic_write_json

    out = Path(out_dir)
    atomic_write_json(out / "fit.json", report)
    fit_figure(report, out / "fit.png", title=title)


#: the columns of ``fits.csv`` besides each parameter's value and standard error
CELL_COLUMNS = ("data", "points", "reduced_chi2", "success", "forward_runs", "warm_started_runs",
                "unconverged_runs", "wall_time_s")


def fit_cells(scene_path: str | Path, datas: Sequence[FitData], params: Sequence[str] = DEFAULT_PARAMS,
              out_dir: str | Path = "runs/fit", quiet: bool = True, **options) -> list[dict[str, Any]]:
    """Fit each data file in turn (a batch of cells), each into ``out_dir/<file stem>/`` (fit.json,
    fit.png), the equilibria of one cell warm-starting the next; ``out_dir/fits.csv`` has a row per
    cell (best values, standard errors, reduced χ², runs) and is rewritten after every cell."""
    from .io import atomic_write_csv

    stems = [Path(d.source).stem for d in datas]
    for d, stem in zip(datas, stems):
        if stems.count(stem) > 1:
            raise SceneError(d.source, "--data", f"two data files are named {stem!r}",
                             "distinct file names (each cell's results go to a folder of that name)")
    params = tuple(p.strip() for p in params)
    header = ["cell", *[c for p in params for c in (p, f"{p}_standard_error")], *CELL_COLUMNS]
    out, warm, reports, rows = Path(out_dir), {}, [], []
    for data, stem in zip(datas, stems):
        report = fit(scene_path, data, params, out_dir=out / stem, quiet=quiet, warm_starts=warm, **options)
        reports.append(report)
        red = report["reduced_chi2"]
        rows.append([stem, *[v for p in params for v in (report["best"][p], report["standard_error"][p])],
                     data.source, data.n_points, red if red is not None else "", report["success"],
                     *[report[k] for k in CELL_COLUMNS[4:]]])
        atomic_write_csv(out / "fits.csv", header, rows)
    return reports


def synthesize(scene_path: str | Path, values: dict[str, float], separations_um: Sequence[float],
               noise_std_um: float = 0.0, seed: int = 0, overrides: dict[str, Any] | None = None,
               runner: Callable | None = None, device: str = "cpu") -> FitData:
    """Synthetic data from the model itself: the major axis (µm) at ``separations_um`` for the scene
    with ``values`` set, plus Gaussian noise of ``noise_std_um`` (numpy default_rng(seed)); the
    std_um column is ``noise_std_um`` when it is > 0."""
    keys = tuple(values)
    d = np.asarray(separations_um, dtype=float)
    model = ForwardModel(str(scene_path), keys, d, dict(overrides or {}),
                         runner or (lambda fn, items: [fn(t) for t in items]), device, warm_start=False)
    y = model([values[k] for k in keys])
    if noise_std_um > 0:
        y = y + np.random.default_rng(seed).normal(0.0, noise_std_um, y.size)
    std = np.full(d.size, noise_std_um) if noise_std_um > 0 else None
    return FitData(d, y, std, "<synthetic>")
