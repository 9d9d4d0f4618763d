"""The dynamic mode's retrace rule (warp_rbc/coupling/retrace.py): a shape that no longer moves
is not retraced, whatever the cadence; with ``solver.retrace_tolerance`` set, a fast-moving shape
is retraced before the error of the traction it holds — what a fresh trace changes,
‖F_new − F_old‖/‖F_new‖, measured here independently at every trace — passes the tolerance."""

from pathlib import Path

import numpy as np

from warp_rbc.scene import load_scene
from warp_rbc.simulation import Simulation

ROOT = Path(__file__).resolve().parents[1]
SMALL = {"output.usd": False, "output.plots": False, "cell.mesh_level": 2, "trap.rays_per_beam": 1000}


def simulation(**overrides) -> Simulation:
    scene = load_scene(ROOT / "scenes" / "dual_trap_dynamic.toml", {**SMALL, **overrides}, check_run=True)
    return Simulation(scene)


def test_a_shape_that_stops_moving_is_not_retraced():
    sim = simulation(**{"solver.retrace_every": 20, "solver.force_tolerance": 1e-4, "solver.shape_tolerance": 1e-4})
    assert sim.run(quiet=True).summary["converged"]
    coupling, state = sim.coupling, sim.state
    x = state.vertices_um()
    traces = sim.retraces
    for _ in range(50):  # 50 checks, 1 000 steps, of a shape that stays where it settled
        state.step += 20
        coupling._retrace_policy(state, x, False)
    assert sim.retraces == traces
    # the same cadence retraces a shape that moved (a tenth of an edge at one vertex)
    moved = x.copy()
    moved[0] += 0.1 * sim.model.mean_edge_um
    state.step += 20
    coupling._retrace_policy(state, moved, False)
    assert sim.retraces == traces + 1


def test_a_fast_moving_shape_is_retraced_before_its_traction_error_passes_the_tolerance():
    tolerance = 0.05
    errors = {}
    for tol in (0.0, tolerance):  # the cadence alone (every 200 steps), then the rule
        sim = simulation(**{"solver.retrace_every": 200, "solver.retrace_tolerance": tol, "solver.max_steps": 300})
        optics, measured = sim.optics, []
        trace = optics.retrace

        def retrace(x, trace=trace, optics=optics, measured=measured):
            before = None if optics.last is None else optics.last.vertex_force_pN.copy()
            after = trace(x).vertex_force_pN
            if before is not None:
                measured.append(float(np.linalg.norm(after - before) / np.linalg.norm(after)))
            return optics.last

        optics.retrace = retrace
        sim.run(quiet=True)
        errors[tol] = measured
    assert max(errors[0.0]) > 5 * tolerance  # a shape that moves fast: the held traction goes stale
    rule = errors[tolerance]
    assert len(rule) >= 5
    # the first trace after the start measures the sensitivity; the next one extrapolates it
    # across the equilibrium search's acceleration; from then on every error stays below
    assert max(rule[2:]) <= tolerance, rule
