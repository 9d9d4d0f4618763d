"""Time-resolved runs: Kelvin–Voigt membrane viscosity (docs/physics.md §6), numerical mass, beam
schedules and the recovery fit.

References: every mode of a Kelvin–Voigt membrane whose viscous part mirrors the elastic law
relaxes with the retardation time τ = η_m/μ (docs/physics.md §6; μ = Eh/(2(1+ν)), §5); Hochmuth,
Worthy & Evans 1979 measured t_c = 0.10–0.13 s for η_m ≈ 0.7 pN·s/µm, μ ≈ 6 µN/m; an overdamped
system does not depend on its (numerical) inertia while m/c ≪ τ; the equilibrium after a step
in separation is the one the paper's iterative loop finds (it does not depend on the path).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import scipy.sparse as sp
from reference_stiffness import dense_stiffness

from warp_rbc.geometry import icosphere
from warp_rbc.model import Model
from warp_rbc.scene import MembraneSpec, TimelinePoint, load_scene
from warp_rbc.build import build_terms
from warp_rbc.simulation import Simulation
from warp_rbc.usd_export import read_points
from warp_rbc.viscous import _color, sparse_stiffness

MU_UN_PER_M = 6.0  # Eh = 18 µN/m, ν = 0.5
QUICK = {"cell.mesh_level": 3, "trap.rays_per_beam": 2000, "output.frame_every": 4}


def relaxation_run(tau_s: float, drag: bool = False, out=None, **extra):
    """scenes/relaxation.toml with τ = η_m/μ, the light switched off after 6τ."""
    over = {**QUICK, "membrane.viscosity_pN_s_per_um": tau_s * MU_UN_PER_M, "solver.max_steps": 4000}
    if not drag:
        over.update({"medium.viscosity_mPa_s": 0.0, "cell.viscosity_mPa_s": 0.0})
    over.update(extra)
    scene = load_scene("scenes/relaxation.toml", over)
    scene = replace(scene, trap=replace(scene.trap, timeline=(TimelinePoint(t_s=6 * tau_s, power_mW=0.0),)))
    sim = Simulation(scene)
    return sim, sim.run(out_dir=out, quiet=True)


@pytest.fixture(scope="module")
def tau_runs():
    return {tau: relaxation_run(tau) for tau in (0.01, 0.1, 1.0)}


def test_sparse_stiffness_matches_a_dense_finite_difference():
    # reference: the full matrix −∂f/∂x column by column (level 2: 162 vertices), where the
    # coloured scheme perturbs up to a few dozen vertices at once
    m = Model.build(icosphere(3.554, 2), MembraneSpec(bending_modulus_pN_um=0.2))
    terms = build_terms(m)
    k = sparse_stiffness(m, terms).toarray()
    dense = dense_stiffness(m, terms)
    assert np.abs(k - dense).max() < 1e-6 * np.abs(dense).max()
    # and the colouring did group vertices (distance ≥ 5 within a colour)
    e = m.edges
    a = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(m.n_vertices,) * 2)
    ring = ((a + a.T + sp.identity(m.n_vertices)) > 0).astype(float)
    far = ((ring @ ring @ ring @ ring) > 0).tocoo()
    colors = _color(far.tocsr())
    assert colors.max() + 1 < m.n_vertices / 2
    off = far.row != far.col
    assert not np.any(colors[far.row[off]] == colors[far.col[off]])


@pytest.mark.parametrize("tau_s", [0.01, 0.1, 1.0])
def test_recovery_time_is_eta_over_mu(tau_runs, tau_s):
    _, result = tau_runs[tau_s]
    fit = result.summary["relaxation"]
    assert result.summary["retardation_time_s"] == pytest.approx(tau_s, rel=1e-12)
    # the cell was stretched and came back
    assert result.summary["converged"]
    assert result.history["major_axis_um"].max() > result.summary["initial_diameter_um"] + 0.1
    assert abs(result.summary["major_axis_um"] / result.summary["initial_diameter_um"] - 1) < 1e-3
    assert fit["tau_s"][0] == pytest.approx(tau_s, rel=0.05)


def test_times_scale_with_tau(tau_runs):
    # with no fluid drag, τ is the only time scale: the histories coincide in t/τ
    (_, a), (_, b) = tau_runs[0.01], tau_runs[1.0]
    ta, tb = a.history["time_s"] / 0.01, b.history["time_s"] / 1.0
    n = min(len(ta), len(tb))
    assert np.allclose(ta[:n], tb[:n], rtol=1e-6, atol=1e-9)
    assert np.allclose(a.history["major_axis_um"][:n], b.history["major_axis_um"][:n], rtol=1e-6)


def test_hochmuth_viscosity_gives_the_measured_recovery_time(tmp_path):
    # η_m = 0.7 pN·s/µm, μ = 6 µN/m, with the medium's and the cytosol's drag
    _, result = relaxation_run(0.7 / MU_UN_PER_M, drag=True, out=tmp_path)
    tau = result.summary["relaxation"]["tau_s"][0]
    assert 0.10 <= tau <= 0.13
    assert (tmp_path / "relaxation.png").stat().st_size > 0
    # USD time codes follow physical time: code = t × 24 × slow_motion, timeCodesPerSecond = 24
    from pxr import Usd, UsdValidation

    from warp_rbc.usd_export import validate_stage

    stage = Usd.Stage.Open(str(tmp_path / "cell.usdc"))
    errors = [e for e in validate_stage(stage) if e.GetType() == UsdValidation.ValidationErrorType.Error]
    assert not errors
    assert stage.GetTimeCodesPerSecond() == 24.0
    t_end = result.summary["sim_time_s"]
    assert stage.GetEndTimeCode() == pytest.approx(t_end * 24.0 * 10.0, rel=1e-9)
    codes = np.array(sorted(read_points(tmp_path / "cell.usdc")))
    assert len(codes) == len(result.history["time_s"])
    assert np.allclose(codes / 240.0, result.history["time_s"], rtol=1e-9, atol=1e-12)


def test_results_do_not_depend_on_a_small_numerical_mass():
    base = {"solver.integrator": "damped"}
    runs = {s: relaxation_run(0.1, **base, **{"solver.mass_scale": s})[1] for s in (1.0, 0.5, 1e6)}
    ref, half, heavy = runs[1.0].summary, runs[0.5].summary, runs[1e6].summary
    tau = [r["relaxation"]["tau_s"][0] for r in (ref, half, heavy)]
    assert abs(half["major_axis_um"] / ref["major_axis_um"] - 1) < 0.01
    peak = [runs[s].history["major_axis_um"].max() for s in (1.0, 0.5)]
    assert abs(peak[1] / peak[0] - 1) < 0.01
    assert abs(tau[1] / tau[0] - 1) < 0.01
    # a mass with inertial time m/c comparable to τ does change the recovery: the check can fail
    assert abs(tau[2] / tau[0] - 1) > 0.05


def test_run_prints_the_recovery_time(tmp_path, capsys):
    from warp_rbc.cli import main

    sets = [f"{k}={v}" for k, v in QUICK.items()] + ["output.usd=false"]
    args = ["run", "scenes/relaxation.toml", "--out", str(tmp_path)]
    for item in sets:
        args += ["--set", item]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "recovery after the light went off: τ =" in out and "η_m/μ = 116.7 ms" in out


@pytest.mark.slow
def test_step_in_separation_creeps_monotonically_to_the_iterative_equilibrium():
    over = {**QUICK, "trap.separation_um": 2.54, "solver.max_steps": 4000}
    scene = load_scene("scenes/relaxation.toml", over)
    scene = replace(scene, trap=replace(scene.trap, timeline=(TimelinePoint(t_s=0.8, separation_um=5.07),)))
    result = Simulation(scene).run(quiet=True)
    fine = Simulation(scene)
    fine.solver.recovery_steps = 0  # τ/25 throughout: no stride once the light holds still
    fine_h = fine.run(quiet=True).history
    h = result.history
    sel = h["time_s"] >= 0.8
    after = h["major_axis_um"][sel]
    fine_after = fine_h["major_axis_um"][fine_h["time_s"] >= 0.8]
    assert np.all(np.diff(fine_after) > -1e-4)  # monotone creep (to the 1e-5 µm jitter of retraces at rest)
    assert after[-1] - after[0] > 0.05
    # the stride one τ after the step (τ/5, docs/physics.md §9.3) follows the τ/25 creep to 10⁻³ of
    # its excursion: twice the Padé factors' departure for a mode of rate 1/τ (5 × 10⁻⁴, see
    # tests/test_finite_strain_viscosity.py); the large-strain modes relax at other rates
    t_fine = fine_h["time_s"]
    on_fine = np.interp(h["time_s"][sel], t_fine, fine_h["major_axis_um"])
    within = h["time_s"][sel] <= t_fine[-1]
    assert np.max(np.abs(after - on_fine)[within]) < 1e-3 * (after[-1] - after[0])
    it = load_scene("scenes/relaxation.toml", {**over, "trap.separation_um": 5.07, "solver.mode": "iterative",
                                                  "solver.integrator": "fire", "solver.relaxation": "aitken",
                                                  "solver.max_steps": 200000})
    it = replace(it, trap=replace(it.trap, timeline=()))
    final = Simulation(it).run(quiet=True).summary
    assert result.summary["major_axis_um"] == pytest.approx(final["major_axis_um"], rel=0.01)
    assert result.summary["z_extent_um"] == pytest.approx(final["z_extent_um"], rel=0.01)
