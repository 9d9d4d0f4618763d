"""Fitting Eh and ρ to a major-axis curve (warp_rbc.fit), the executors, and bad data files.

The forward model is the analytic mode (linear membrane theory of the sphere, docs/physics.md §5) on a
coarse mesh with few rays: synthetic data are made by the same model, so the reference of each
round trip is the generating parameter set itself (docs/physics.md §2: normal RBC Eh = 15.99 µN/m,
ρ = 3.554 µm; NEM-treated Eh = 24.39 µN/m, ρ = 3.697 µm)."""

from pathlib import Path

import numpy as np
import pytest

from warp_rbc.cli import main
from warp_rbc.errors import SceneError
from warp_rbc.executors import make_runner
from warp_rbc.fit import (
    DEFAULT_STEP_TOLERANCE,
    ForwardModel,
    ForwardTask,
    _WarmEntry,
    fit,
    load_data,
    run_forward,
    synthesize,
    write_data,
)
from warp_rbc.sweep import PAPER_SEPARATIONS_UM, plan, run_sweep

SCENE = Path(__file__).resolve().parents[1] / "scenes" / "fit_example.toml"
FAST = {"solver.mode": "analytic", "cell.mesh_level": 2, "trap.rays_per_beam": 2000}
PARAMS = ("membrane.Eh_uN_per_m", "cell.radius_um")
NORMAL = {"membrane.Eh_uN_per_m": 15.99, "cell.radius_um": 3.554}
NEM = {"membrane.Eh_uN_per_m": 24.39, "cell.radius_um": 3.697}
SIGMA_UM = 0.05


def _start(values, factor):
    return {**FAST, **{k: v * factor for k, v in values.items()}}


@pytest.fixture(scope="module")
def normal_data():
    return synthesize(SCENE, NORMAL, PAPER_SEPARATIONS_UM, SIGMA_UM, seed=7, overrides=FAST)


@pytest.fixture(scope="module")
def normal_fit(normal_data):
    # start 40 % above both paper values
    return fit(SCENE, normal_data, PARAMS, overrides=_start(NORMAL, 1.4))


def test_round_trip_noisy_within_two_standard_errors(normal_fit):
    # reference: the generating set (paper Fig. 7a normal RBC), recovered within 2 reported σ
    r = normal_fit
    assert r["success"]
    for key, truth in NORMAL.items():
        assert abs(r["best"][key] - truth) < 2 * r["standard_error"][key], (key, r["best"], r["standard_error"])
    assert r["dof"] == 4 and r["reduced_chi2"] is not None and r["forward_runs"] > 0
    assert -1.0 <= r["correlation"][0][1] <= 1.0


def test_round_trip_noise_free_within_half_percent():
    # reference: the generating set; without noise only the optimiser's tolerance is left
    data = synthesize(SCENE, NORMAL, PAPER_SEPARATIONS_UM, 0.0, overrides=FAST)
    r = fit(SCENE, data, PARAMS, overrides=_start(NORMAL, 1.4))
    for key, truth in NORMAL.items():
        assert abs(r["best"][key] / truth - 1.0) < 5e-3, (key, r["best"])


def test_nem_set_distinguished_from_normal(normal_fit):
    # reference: docs/physics.md §2 — NEM stiffens the membrane (24.39 vs 15.99 µN/m); the two fitted Eh
    # must differ by more than 3 combined standard errors
    data = synthesize(SCENE, NEM, PAPER_SEPARATIONS_UM, SIGMA_UM, seed=8, overrides=FAST)
    nem = fit(SCENE, data, PARAMS, overrides=_start(NORMAL, 1.0))
    key = "membrane.Eh_uN_per_m"
    diff = nem["best"][key] - normal_fit["best"][key]
    combined = np.hypot(nem["standard_error"][key], normal_fit["standard_error"][key])
    assert diff / combined > 3.0, (nem["best"], normal_fit["best"], combined)


def test_settled_stop_costs_no_accuracy(normal_data, normal_fit):
    # reference: the same fit run on to scipy's own tolerances (step_tolerance 0); stopping once the
    # Gauss–Newton step is below DEFAULT_STEP_TOLERANCE of the standard errors leaves that step untaken,
    # and the forward-difference Jacobian errs by at most as much again: within twice the tolerance
    full = fit(SCENE, normal_data, PARAMS, overrides=_start(NORMAL, 1.4), step_tolerance=0.0)
    assert "standard errors" in normal_fit["message"] and normal_fit["success"]
    for key in PARAMS:
        off = abs(normal_fit["best"][key] - full["best"][key]) / full["standard_error"][key]
        assert off < 2 * DEFAULT_STEP_TOLERANCE, (key, off)
    assert normal_fit["forward_runs"] < full["forward_runs"]


def test_warm_start_extrapolates_linearly_in_the_parameters():
    # reference: equilibria that depend linearly on the parameters are extrapolated exactly; a lone
    # equilibrium is scaled by the ratio of the radii (the rest mesh scales with ρ)
    rng = np.random.default_rng(3)
    x0, gx = rng.normal(size=(12, 3)), rng.normal(size=(2, 12, 3))
    model = ForwardModel(str(SCENE), PARAMS, np.array([5.07]), {}, runner=None)

    def shape(v):
        return x0 + np.tensordot(np.asarray(v) - [16.0, 3.5], gx, axes=1)

    model._warm[5.07] = [_WarmEntry(np.array([16.0, 3.5]), 3.5, shape([16.0, 3.5]))]
    assert np.allclose(model.start_positions_um(5.07, np.array([17.0, 3.6])), shape([16.0, 3.5]) * 3.6 / 3.5)
    for v in ([16.16, 3.5], [16.0, 3.535]):
        model._warm[5.07].append(_WarmEntry(np.array(v), v[1], shape(v)))
    target = np.array([17.3, 3.41])
    assert np.allclose(model.start_positions_um(5.07, target), shape(target), atol=1e-10)
    assert model.start_positions_um(6.34, target) is None


@pytest.mark.parametrize("mode", ["iterative", "dynamic"])
def test_run_started_at_its_own_equilibrium_stays_there(mode):
    # reference: the cold run's fixed point — traced on it, the equilibrium is the start itself, so a
    # warm start there must stop after one or two traces at the same major axis (shape tolerance 1e-5;
    # the cold run settles to 1e-6, so that its last shape is the fixed point to well inside that)
    o = {**FAST, "solver.mode": mode, "output.usd": False, "output.plots": False}
    cold = run_forward(ForwardTask(str(SCENE), {**o, "solver.shape_tolerance": 1e-6}))
    warm = run_forward(ForwardTask(str(SCENE), o, initial_positions_um=cold["vertices_um"]))
    assert cold["converged"] and warm["converged"] and warm["warm_start"]
    assert warm["retraces"] <= 2 < cold["retraces"], (warm["retraces"], cold["retraces"])
    assert warm["steps"] < cold["steps"] / 3
    assert abs(warm["major_axis_um"] / cold["major_axis_um"] - 1.0) < 3e-5


def test_a_warm_start_that_fails_is_run_again_from_the_rest_shape():
    # a start the run cannot settle from (here the vertices shuffled: every triangle tangled) must not
    # end the fit nor enter it: the point is run again from rest and gives the cold run's result exactly
    # (a mirrored start, every triangle inside out, is not one: the St Venant–Kirchhoff energy is
    # blind to reflections and the cell turned itself back on the Gauss ray grid)
    o = {**FAST, "solver.mode": "iterative", "output.usd": False, "output.plots": False}
    cold = run_forward(ForwardTask(str(SCENE), o))
    tangled = cold["vertices_um"][np.random.default_rng(0).permutation(len(cold["vertices_um"]))]
    bad = run_forward(ForwardTask(str(SCENE), o, initial_positions_um=tangled))
    assert bad["retried_cold"] and not bad["warm_start"] and bad["converged"] and not cold["retried_cold"]
    assert bad["major_axis_um"] == cold["major_axis_um"]


def test_iterative_mode_round_trip_with_warm_starts():
    # reference: the generating Eh (iterative mode on a level-2 mesh, the fast preset's shape tolerance:
    # 2000 rays on 320 facets are too coarse a load for 1e-5); noise-free data with σ = 0.05 µm must
    # come back within 0.5 % from a start 20 % off, every run after the first pass warm-started
    o = {**FAST, "solver.mode": "iterative", "solver.shape_tolerance": 1e-4}
    clean = synthesize(SCENE, {"membrane.Eh_uN_per_m": 15.99}, (2.54, 5.07, 6.34), 0.0, overrides=o)
    data = type(clean)(clean.separation_um, clean.major_axis_um, np.full(3, SIGMA_UM))
    r = fit(SCENE, data, ("membrane.Eh_uN_per_m",), overrides={**o, "membrane.Eh_uN_per_m": 15.99 * 1.2},
            compare_analytic=False)
    assert r["success"] and r["unconverged_runs"] == 0
    assert abs(r["best"]["membrane.Eh_uN_per_m"] / 15.99 - 1.0) < 5e-3, r["best"]
    assert r["warm_started_runs"] == r["forward_runs"] - 3  # all but the first pass


def test_cli_fits_a_batch_of_cells_into_a_table(tmp_path):
    # two cells (normal and NEM Eh, iterative mode on a level-2 mesh): one folder each, fits.csv with
    # a row per cell equal to its fit.json, the second cell's runs all started from the first's
    import csv
    import json

    o = {**FAST, "solver.mode": "iterative", "solver.shape_tolerance": 1e-4}
    files = []
    for name, eh, seed in (("cell_a", 15.99, 1), ("cell_b", 24.39, 2)):
        d = synthesize(SCENE, {"membrane.Eh_uN_per_m": eh}, (2.54, 5.07, 6.34), SIGMA_UM, seed=seed, overrides=o)
        files.append(str(write_data(tmp_path / f"{name}.csv", d.separation_um, d.major_axis_um, d.std_um)))
    sets = [x for k, v in o.items() for x in ("--set", f"{k}={v}")]
    out = tmp_path / "out"
    rc = main(["fit", str(SCENE), "--data", *files, "--params", "membrane.Eh_uN_per_m", "--executor", "local:1",
               "--out", str(out), "--quiet", *sets])
    assert rc == 0
    with open(out / "fits.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["cell"] for r in rows] == ["cell_a", "cell_b"]
    reports = [json.loads((out / r["cell"] / "fit.json").read_text()) for r in rows]
    for r, rep in zip(rows, reports):
        assert (out / r["cell"] / "fit.png").is_file() and not rep["partial"]
        assert float(r["membrane.Eh_uN_per_m"]) == rep["best"]["membrane.Eh_uN_per_m"]
        assert float(r["membrane.Eh_uN_per_m_standard_error"]) == rep["standard_error"]["membrane.Eh_uN_per_m"]
    relaxed = [[r for r in rep["runs"] if r["mode"] == "iterative"] for rep in reports]  # not the analytic curve
    assert all(r["warm_start"] for r in relaxed[1]) and not all(r["warm_start"] for r in relaxed[0])
    eh = [rep["best"]["membrane.Eh_uN_per_m"] for rep in reports]
    assert eh[1] - eh[0] > 3 * np.hypot(*[rep["standard_error"]["membrane.Eh_uN_per_m"] for rep in reports])
    (tmp_path / "again").mkdir()
    twin = tmp_path / "again" / "cell_a.csv"
    twin.write_text((tmp_path / "cell_a.csv").read_text())
    assert main(["fit", str(SCENE), "--data", files[0], str(twin), "--out", str(tmp_path / "o2"), "--quiet"]) == 2


def test_interrupted_fit_leaves_a_readable_partial_report(tmp_path, normal_data):
    # an interrupt during the third forward pass: fit.json holds the two passes done, and their best point
    passes = []

    def runner(fn, items):
        if len(passes) == 2:
            raise KeyboardInterrupt
        passes.append(len(items))
        return [fn(t) for t in items]

    with pytest.raises(KeyboardInterrupt):
        fit(SCENE, normal_data, PARAMS, overrides=_start(NORMAL, 1.4), runner=runner, out_dir=tmp_path)
    import json

    partial = json.loads((tmp_path / "fit.json").read_text())
    assert partial["partial"] and partial["forward_passes"] == 2 and partial["forward_runs"] == sum(passes)
    assert len(partial["runs"]) == sum(passes) and set(partial["best_so_far"]) == set(PARAMS)
    sigma = normal_data.std_um
    chi2 = {}
    for r in partial["runs"]:
        chi2.setdefault(tuple(r["params"].values()), {})[r["separation_um"]] = r["major_axis_um"]
    best = min(sum(((v[d] - a) / s) ** 2 for d, a, s in zip(normal_data.separation_um, normal_data.major_axis_um,
                                                           sigma)) for v in chi2.values())
    assert partial["chi2_so_far"] == pytest.approx(best, rel=1e-12)


@pytest.mark.slow
def test_standard_errors_are_calibrated_over_noise_draws():
    # reference: for Gaussian noise of the stated σ, (fitted − true)/standard error is a unit normal;
    # over 30 draws its sample standard deviation is 1 ± 0.13, its mean 0 ± 0.18
    clean = synthesize(SCENE, NORMAL, PAPER_SEPARATIONS_UM, 0.0, overrides=FAST)
    pulls = []
    for seed in range(30):
        noise = np.random.default_rng(1000 + seed).normal(0.0, SIGMA_UM, clean.n_points)
        data = type(clean)(clean.separation_um, clean.major_axis_um + noise, np.full(clean.n_points, SIGMA_UM))
        r = fit(SCENE, data, PARAMS, overrides={**FAST, **NORMAL})
        pulls.append([(r["best"][k] - v) / r["standard_error"][k] for k, v in NORMAL.items()])
    pulls = np.array(pulls)
    assert np.all(np.abs(pulls.mean(axis=0)) < 0.55), pulls.mean(axis=0)
    assert np.all(np.abs(pulls.std(axis=0, ddof=1) - 1.0) < 0.4), pulls.std(axis=0, ddof=1)


def _tiny_sweep(tmp_path, spec, name):
    tasks = plan(SCENE, "trap.separation_um", [0.0, 5.07], [None], tmp_path / name, FAST)
    with make_runner(spec) as runner:
        return run_sweep(tasks, "trap.separation_um", tmp_path / name, runner=runner)


def test_local_pool_two_workers_matches_sequential(tmp_path):
    # reference: the in-process sequential runner (local:1); deterministic ray sampling → identical
    seq = _tiny_sweep(tmp_path, "local:1", "seq")
    pool = _tiny_sweep(tmp_path, "local:2", "pool")
    assert [s["major_axis_um"] for s in pool] == [s["major_axis_um"] for s in seq]
    assert (tmp_path / "pool" / "sweep.csv").is_file()


def test_dask_executor_matches_local(tmp_path):
    # reference: the local executor; the same tasks on a Dask LocalCluster give identical results
    distributed = pytest.importorskip("distributed", reason="dask[distributed] (warp-rbc[cluster]) not installed")
    with distributed.LocalCluster(processes=False, n_workers=1, threads_per_worker=1,
                                  dashboard_address=None) as cluster:
        spec = f"dask:{cluster.scheduler_address}"
        remote = _tiny_sweep(tmp_path, spec, "dask")
        local = _tiny_sweep(tmp_path, "local:1", "local")
        assert [s["major_axis_um"] for s in remote] == [s["major_axis_um"] for s in local]
        data = synthesize(SCENE, NORMAL, (0.0, 5.07, 6.34), 0.0, overrides=FAST)
        kw = dict(params=("membrane.Eh_uN_per_m",), overrides=_start(NORMAL, 1.2), max_nfev=3)
        with make_runner(spec) as runner:
            a = fit(SCENE, data, runner=runner, **kw)
        b = fit(SCENE, data, **kw)
        assert a["best"] == b["best"] and a["forward_runs"] == b["forward_runs"]


def test_bad_executor_spec():
    for spec in ("local:0", "local:x", "dask:", "slurm"):
        with pytest.raises(SceneError, match="--executor"):
            make_runner(spec)


def test_cli_fit_writes_report_and_plot(tmp_path):
    data = synthesize(SCENE, NORMAL, (0.0, 6.34), SIGMA_UM, seed=1, overrides=FAST)
    csv = write_data(tmp_path / "d.csv", data.separation_um, data.major_axis_um, data.std_um, ["synthetic"])
    sets = [x for k, v in FAST.items() for x in ("--set", f"{k}={v}")]
    rc = main(["fit", str(SCENE), "--data", str(csv), "--params", "membrane.Eh_uN_per_m", "--max-nfev", "2",
               "--executor", "local:1", "--out", str(tmp_path / "out"), "--quiet", *sets])
    assert rc == 0
    assert (tmp_path / "out" / "fit.json").is_file() and (tmp_path / "out" / "fit.png").is_file()


BAD = {
    "missing_column": ("separation_um,std_um\n0,0.05\n", "column major_axis_um"),
    "non_numeric": ("separation_um,major_axis_um\n0,7.1\n1.27,abc\n", "row 2 (line 3), column major_axis_um"),
    "negative": ("# c\nseparation_um,major_axis_um\n-1.27,7.1\n", "row 1 (line 3), column separation_um"),
    "negative_axis": ("separation_um,major_axis_um\n0,-7.1\n", "row 1 (line 2), column major_axis_um"),
    "ragged": ("separation_um,major_axis_um\n0,7.1,3\n", "row 1 (line 2)"),
    "too_few_points": ("separation_um,major_axis_um\n0,7.1\n", "1 data points for 2 parameters"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_data_file_exit_2(tmp_path, capsys, case):
    text, expected = BAD[case]
    path = tmp_path / f"{case}.csv"
    path.write_text(text)
    rc = main(["fit", str(SCENE), "--data", str(path), "--executor", "local:1", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and str(path) in err and expected in err, err
    assert not (tmp_path / "o").exists()
    if case != "too_few_points":
        with pytest.raises(SceneError):
            load_data(path)
