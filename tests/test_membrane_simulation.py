"""Simulation runs of load-only scenes: outputs with the README's keys, atomic files, progress.

References: README "Command line" (summary keys, history header), the shipped
validation scenes against docs/physics.md §5 (uniform dilation, cos² poles).
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import pytest

import warp_rbc as wr
from warp_rbc.progress import Progress
from warp_rbc.scene import scene_from_dict
from warp_rbc.simulation import Simulation

SCENES = Path(__file__).resolve().parents[1] / "scenes"
SUMMARY_KEYS = ["major_axis_um", "minor_axis_um", "z_extent_um", "initial_diameter_um", "deformation_percent",
                "volume_um3", "volume_change_rel", "area_change_rel", "net_optical_force_pN",
                "untraced_power_fraction", "mode", "converged", "steps", "retraces", "sim_time_s", "wall_time_s",
                "mesh_vertices", "mesh_faces", "rays_per_beam", "warp_rbc_version", "scene", "major_axis_vertices_um",
                "minor_axis_vertices_um", "z_extent_vertices_um", "pressure_Pa", "terms"]
HISTORY_HEADER = ["step", "time_s", "major_axis_um", "minor_axis_um", "z_extent_um", "volume_um3", "residual",
                  "retraces"]


def _raw(**solver):
    return {"cell": {"radius_um": 3.554, "mesh_level": 3},
            "membrane": {"model": "hookean", "bending_modulus_pN_um": 0.2},
            "volume": {"mode": "conserved"}, "constraints": {"mode": "poles"},
            "solver": {"integrator": "fire", "force_tolerance": 1e-7, "shape_tolerance": 1e-7, **solver},
            "loads": [{"kind": "cos2", "amplitude_Pa": 0.2}],
            "output": {"frame_every": 40, "checkpoint_every": 2, "plots": True}}


def test_run_writes_design_outputs(tmp_path):
    sim = Simulation(scene_from_dict(_raw()))
    result = sim.run(tmp_path, quiet=True)
    s = json.loads((tmp_path / "summary.json").read_text())
    for key in SUMMARY_KEYS:
        assert key in s, key
    assert s["converged"] and s["net_optical_force_pN"] == [0, 0, 0] and s["retraces"] == 0
    assert s["sim_time_s"] is None and s["rays_per_beam"] == 0
    assert abs(s["volume_change_rel"]) < 1e-6
    assert s["terms"] == ["hookean", "bending", "load-cos2", "volume-conserved", "poles"]
    assert s["scene"] == sim.scene.to_dict()
    assert s["z_extent_um"] > s["initial_diameter_um"] > s["major_axis_um"]
    rows = list(csv.reader(io.StringIO((tmp_path / "history.csv").read_text())))
    assert rows[0][:8] == HISTORY_HEADER
    assert len(rows) - 1 == len(result.history["step"]) >= 2
    assert (tmp_path / "scene.toml").exists() and (tmp_path / "history.png").stat().st_size > 1000
    reloaded = wr.load_scene(tmp_path / "scene.toml")
    assert reloaded.to_dict() == sim.scene.to_dict()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary files left


def test_physical_integrator_reports_sim_time(tmp_path):
    s = Simulation(scene_from_dict(_raw(integrator="overdamped", max_steps=300))).run(tmp_path, quiet=True).summary
    assert s["sim_time_s"] == pytest.approx(300 * s["dt_s"])
    assert not s["converged"] and s["steps"] == 300


def test_beams_build_the_optical_term_only_where_the_mode_uses_it():
    # "Model only what a scene requires": the optical term joins the force terms in the coupled
    # modes; the analytic mode integrates nothing (no solver) and keeps the optics out of the
    # force list; a load-only scene has no optics at all.
    raw = _raw()
    raw["trap"] = {"separation_um": 2.0, "rays_per_beam": 500}
    for mode in ("static", "iterative", "dynamic"):
        raw["solver"] = {"mode": mode}
        sim = Simulation(scene_from_dict(raw))
        assert [t.name for t in sim.all_terms][-1] == "optical" and sim.solver is not None
    raw["solver"] = {"mode": "analytic"}
    sim = Simulation(scene_from_dict(raw))
    assert "optical" not in [t.name for t in sim.all_terms] and sim.solver is None and sim.optics is not None
    assert Simulation(scene_from_dict(_raw())).optics is None


def test_only_requested_terms_are_built():
    raw = _raw()
    raw["membrane"] = {"model": "springs", "bending_modulus_pN_um": 0.0, "area_modulus_uN_per_m": 5.0}
    raw["volume"] = {"mode": "free"}
    with pytest.warns(UserWarning, match="resolution"):
        sim = Simulation(scene_from_dict(raw))
    assert [t.name for t in sim.all_terms] == ["springs-linear", "local-area", "load-cos2"]
    assert [c.name for c in sim.constraints] == ["poles"]


@pytest.mark.parametrize("name", ["validate_pressure", "validate_cos2"])
def test_shipped_validation_scenes(name, tmp_path):
    # reference: docs/physics.md §5 — dilation (1−ν)ρ²p/(2Eh); cos² pole ρ²σ0/Eh (bending adds ~2 %)
    scene = wr.load_scene(SCENES / f"{name}.toml")
    s = Simulation(scene).run(tmp_path, quiet=True).summary
    assert s["converged"]
    rho, eh, nu = scene.cell.radius_um, scene.membrane.Eh_uN_per_m, scene.membrane.poisson_ratio
    amp = scene.loads[0].amplitude_Pa
    if name == "validate_pressure":
        w = (s["major_axis_um"] - s["initial_diameter_um"]) / 2
        assert w == pytest.approx((1 - nu) * rho ** 2 * amp / (2 * eh), rel=0.01)
    else:
        w = (s["z_extent_um"] - s["initial_diameter_um"]) / 2
        assert w == pytest.approx(rho ** 2 * amp / eh, rel=0.05)


class _Stream(io.StringIO):
    def __init__(self, tty):
        super().__init__()
        self._tty = tty

    def isatty(self):
        return self._tty


def test_progress_plain_lines_off_a_terminal_and_one_line_on_it():
    plain = _Stream(False)
    p = Progress(100, stream=plain, interval_s=0.0)
    for k in range(3):
        p.update(k, 1e-3, 7.1)
    p.close("done")
    assert "\r" not in plain.getvalue() and plain.getvalue().count("\n") == 4
    tty = _Stream(True)
    p = Progress(100, stream=tty, interval_s=0.0)
    for k in range(3):
        p.update(k, 1e-3, 7.1)
    p.close()
    assert tty.getvalue().count("\r") == 3 and tty.getvalue().count("\n") == 1
    quiet = _Stream(False)
    p = Progress(100, quiet=True, stream=quiet, interval_s=0.0)
    p.update(1, 1.0)
    p.close("x")
    assert quiet.getvalue() == ""
