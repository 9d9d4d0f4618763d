"""`warp-rbc bench` at a tiny size (analytic mode: each run a fraction of a second), its analysis
on synthetic data with known answers, and the presets that come out of it."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from warp_rbc import bench
from warp_rbc.cli import main
from warp_rbc.scene import PRESETS, scene_from_dict

ROOT = Path(__file__).resolve().parents[1]
NORMAL = ROOT / "scenes" / "paper_dual_trap_normal.toml"


def strict_json(text):
    def refuse(name):
        raise ValueError(name)

    return json.loads(text, parse_constant=refuse)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    assert main(["bench", str(NORMAL), "--size", "tiny", "--set", "solver.mode=analytic", "--out", str(out),
                 "--quiet"]) == 0
    return out


def test_tiny_bench_writes_csv_plot_and_report(tiny):
    with open(tiny / "bench.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == bench.CSV_COLUMNS
    assert rows[0]["label"] == "reference" and float(rows[0]["err_major_axis"]) == 0.0
    knobs = {r["knob"] for r in rows}
    assert {"reference", "base", "cell.mesh_level", "rays_per_beam", "optics.max_events", "grid"} <= knobs
    assert all(r["status"] == "ok" and float(r["wall_time_s"]) > 0 for r in rows)
    assert any(r["pareto"] == "True" for r in rows)
    assert (tiny / "bench.png").stat().st_size > 10_000
    report = strict_json((tiny / "bench.json").read_text())
    assert report["mode"] == "analytic" and report["size"] == "tiny"
    assert [r["target_rel"] for r in report["recommendations"]] == list(bench.TARGETS_REL)
    assert all(r["line"] for r in report["recommendations"])
    for knob in ("mesh", "rays"):
        for q in bench.QUANTITIES:
            assert "order" in report["convergence"][knob][q]
    assert report["convergence"]["mesh"]["levels"] == [1, 2, 3]
    peak = [r["peak_rss_MiB"] for r in rows if r["peak_rss_MiB"]]
    assert peak and all(p > 10 for p in map(float, peak))


def test_tiny_bench_converges_toward_its_reference(tiny):
    # the finer mesh is closer to the reference in every extent; on the Gauss aperture rings the ray
    # error of the net force is below the level-2 mesh error from 250 rays a beam on (every ray row
    # within 2× the base row, level 2 × 1000 rays; the midpoint rings were 16× the base at 250)
    with open(tiny / "bench.csv") as fh:
        rows = {r["label"]: r for r in csv.DictReader(fh)}
    for q in ("err_major_axis", "err_z_extent", "err_deformation"):
        assert float(rows["cell.mesh_level=3"][q]) < float(rows["cell.mesh_level=1"][q])
    base = float(rows["base"]["err_net_force"])
    for n in (250, 500, 2000):
        assert float(rows[f"rays_per_beam={n}"]["err_net_force"]) < 2 * base
    # the z extent converges in h faster than first order (the mesh error of a smooth surface)
    report = strict_json((tiny / "bench.json").read_text())
    assert report["convergence"]["mesh"]["z_extent"]["order"] > 1.0


def test_bench_is_reproducible():
    setting = bench.Setting("x", "x", "", {"solver.mode": "analytic", "cell.mesh_level": 2,
                                           "trap.rays_per_beam": 300, "trap.jitter": True})
    a, b = (bench.run_setting(NORMAL, setting) for _ in range(2))
    for key in ("major_axis_um", "z_extent_um", "peak_traction_Pa", "net_force_pN", "steps"):
        assert a[key] == b[key]


def test_convergence_order_of_a_known_series():
    h = 2.0 ** -np.arange(1, 6)
    q = 3.0 + 0.7 * h ** 2
    assert bench.convergence_order(h, q)["order"] == pytest.approx(2.0, abs=1e-9)
    n = np.array([1000, 2000, 4000, 8000], float)
    assert bench.convergence_order(1 / n, 1.0 - 5.0 / n)["order"] == pytest.approx(1.0, abs=1e-9)
    assert bench.convergence_order(h[:2], q[:2])["order"] is None


def test_pareto_front_and_recommendation():
    rows = [
        {"label": "base", "knob": "base", "wall_time_s": 2.0, "err_major_axis": 0.02, "mesh_level": 3, "status": "ok",
         "optics_wall_time_s": 0.5},
        {"label": "l2", "knob": "cell.mesh_level", "wall_time_s": 1.0, "err_major_axis": 0.05, "mesh_level": 2,
         "status": "ok", "optics_wall_time_s": 0.5},
        {"label": "l4", "knob": "cell.mesh_level", "wall_time_s": 8.0, "err_major_axis": 0.005, "mesh_level": 4,
         "status": "ok", "optics_wall_time_s": 0.5},
        {"label": "slow", "knob": "cell.mesh_level", "wall_time_s": 9.0, "err_major_axis": 0.03, "mesh_level": 5,
         "status": "ok", "optics_wall_time_s": 0.5},
    ]
    assert [rows[i]["label"] for i in bench.pareto_front(rows)] == ["l2", "base", "l4"]
    rec = bench.recommend(rows, rows[0], targets=(0.01, 0.001))
    assert rec[0]["label"] == "l4" and rec[0]["dominant_knob"] == "cell.mesh_level"
    assert rec[0]["cost_factors"]["cell.mesh_level"] == pytest.approx(8.0)
    assert not rec[1]["reached"] and "not reached" in rec[1]["line"]


def test_bench_refuses_a_bad_override(tmp_path, capsys):
    assert main(["bench", str(NORMAL), "--size", "tiny", "--set", "cell.mesh_level=9", "--out", str(tmp_path / "b")]) == 2
    assert "cell.mesh_level" in capsys.readouterr().err
    assert not (tmp_path / "b").exists()


# ---- presets


def test_presets_fill_unset_keys_and_explicit_keys_win():
    fast = scene_from_dict({"trap": {}, "solver": {"preset": "fast"}})
    p = PRESETS["fast"]
    assert fast.cell.mesh_level == p["cell"]["mesh_level"]
    assert fast.trap.rays_per_beam == p["trap"]["rays_per_beam"]
    assert fast.optics.max_events == p["optics"]["max_events"]
    assert fast.solver.force_tolerance == p["solver"]["force_tolerance"]
    own = scene_from_dict({"cell": {"mesh_level": 5}, "trap": {"rays_per_beam": 123}, "solver": {"preset": "fast"}},
                          overrides={"optics.max_events": 9})
    assert (own.cell.mesh_level, own.trap.rays_per_beam, own.optics.max_events) == (5, 123, 9)
    assert own.solver.shape_tolerance == p["solver"]["shape_tolerance"]
    # a preset never adds a trap; [[beams]] take its rays
    assert scene_from_dict({"solver": {"preset": "accurate"}}).beams == ()
    beams = scene_from_dict({"beams": [{}, {"rays": 7}], "solver": {"preset": "accurate"}}).beams
    assert [b.rays for b in beams] == [PRESETS["accurate"]["trap"]["rays_per_beam"], 7]
    # "balanced" is the defaults
    assert scene_from_dict({"trap": {}}) == scene_from_dict({"trap": {}, "solver": {"preset": "balanced"}})
    assert scene_from_dict({"trap": {}}).cell.mesh_level == PRESETS["balanced"]["cell"]["mesh_level"]


def test_preset_overrides_are_what_the_loader_gives():
    from warp_rbc.scene import load_scene

    scene = load_scene(NORMAL)
    for name in PRESETS:
        explicit = load_scene(NORMAL, bench.preset_overrides(scene, name))
        plain = scene_from_dict({"trap": {}, "solver": {"preset": name}})
        assert explicit.cell.mesh_level == plain.cell.mesh_level
        assert explicit.trap.rays_per_beam == plain.trap.rays_per_beam
        assert explicit.optics.max_events == plain.optics.max_events
        assert explicit.solver.shape_tolerance == plain.solver.shape_tolerance
