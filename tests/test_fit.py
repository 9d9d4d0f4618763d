"""Fitting Eh and ρ to a major-axis curve (warp_rbc.fit), the executors, and bad data files.

The forward model is the analytic mode (linear membrane theory of the sphere, PHYSICS.md §5) on a
coarse mesh with few rays: synthetic data are made by the same model, so the reference of each
round trip is the generating parameter set itself (PHYSICS.md §2: normal RBC Eh = 15.99 µN/m,
ρ = 3.554 µm; NEM-treated Eh = 24.39 µN/m, ρ = 3.697 µm)."""

from pathlib import Path

import numpy as np
import pytest

from warp_rbc.cli import main
from warp_rbc.errors import SceneError
from warp_rbc.executors import make_runner
from warp_rbc.fit import fit, load_data, synthesize, write_data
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
    # reference: PHYSICS.md §2 — NEM stiffens the membrane (24.39 vs 15.99 µN/m); the two fitted Eh
    # must differ by more than 3 combined standard errors
    data = synthesize(SCENE, NEM, PAPER_SEPARATIONS_UM, SIGMA_UM, seed=8, overrides=FAST)
    nem = fit(SCENE, data, PARAMS, overrides=_start(NORMAL, 1.0))
    key = "membrane.Eh_uN_per_m"
    diff = nem["best"][key] - normal_fit["best"][key]
    combined = np.hypot(nem["standard_error"][key], normal_fit["standard_error"][key])
    assert diff / combined > 3.0, (nem["best"], normal_fit["best"], combined)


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
