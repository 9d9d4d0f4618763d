"""Model only what a scene requires (docs/architecture.md, "Contracts"): a term the scene does not ask for is never built
and never launched. Proved by counting every Warp launch of a run, by kernel file (= term)."""

import warnings

import numpy as np
import pytest

from warp_rbc.launches import counting_launches, launches_by_term
from warp_rbc.scene import scene_from_dict
from warp_rbc.simulation import Simulation

QUIET = {"output": {"usd": False, "plots": False}}
TRAP = {"separation_um": 5.07, "rays_per_beam": 500}


def run_counted(tables: dict):
    scene = scene_from_dict({**QUIET, **tables})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with counting_launches() as counts:
            summary = Simulation(scene).run(quiet=True).summary
    return summary, counts, launches_by_term(counts)


def base(**tables):
    out = {"cell": {"mesh_level": 2}, "membrane": {"model": "hookean"},
           "solver": {"mode": "static", "max_steps": 200}, "trap": dict(TRAP)}
    for k, v in tables.items():
        if v is None:
            out.pop(k)
        else:
            out[k] = {**out.get(k, {}), **v}
    return out


def test_bending_is_launched_only_when_kappa_is_positive():
    s0, _, t0 = run_counted(base(membrane={"bending_modulus_pN_um": 0.0}))
    s1, _, t1 = run_counted(base(membrane={"bending_modulus_pN_um": 0.2}))
    assert "bending" not in t0 and "bending" not in s0["terms"]
    assert t1["bending"] >= 4 * s1["steps"] and "bending" in s1["terms"]  # four kernels a step
    assert t0["elastic"] > 0 and t1["elastic"] > 0


def test_a_scene_without_beams_launches_no_optics():
    s, _, by_term = run_counted(base(trap=None, loads={}) | {"loads": [{"kind": "cos2", "amplitude_Pa": 0.05}]})
    assert "optics" not in by_term and "optical" not in s["terms"] and s["retraces"] == 0
    assert by_term["loads"] > 0 and s["steps"] > 0


def test_static_mode_traces_once():
    s, counts, _ = run_counted(base())
    assert s["steps"] >= 100
    assert counts["optics.trace_rays"] == 1 == s["retraces"]
    # the dead load is added every step by one launch
    assert counts["loads.add_forces"] >= s["steps"]


def test_dynamic_mode_traces_once_per_retrace():
    s, counts, _ = run_counted(base(solver={"mode": "dynamic", "retrace_every": 20, "max_steps": 200}))
    assert s["retraces"] >= 5 and counts["optics.trace_rays"] == s["retraces"]


@pytest.mark.parametrize("mode, launched", [("free", False), ("conserved", True)])
def test_volume_kernels_only_when_the_volume_is_held(mode, launched):
    s, _, by_term = run_counted(base(volume={"mode": mode}))
    assert ("volume" in by_term) is launched
    assert any(t.startswith("volume") for t in s["terms"]) is launched


def test_analytic_mode_traces_once_and_integrates_nothing():
    _, counts, by_term = run_counted(base(solver={"mode": "analytic"}))
    assert counts["optics.trace_rays"] == 1
    # no solver, no time steps (membrane theory in NumPy): the membrane kernels run only to
    # set up (rest curvature) and report the final shape's elastic energy and pressure
    assert "integrate" not in by_term and max(counts.values()) <= 2, counts


# ---- one step replayed as one graph (warp_rbc.launches.capture)


def _stepper(tables: dict):
    scene = scene_from_dict({**QUIET, **tables})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = Simulation(scene)
    if sim.optics is not None:
        sim.optics.retrace(sim.state.vertices_um())  # a load to move the membrane
    return sim, sim.stepper


def _steps(sim, stepper, use_graphs: bool, n: int):
    """n steps from the rest shape (the solver reset), counted; the final positions and velocities."""
    state = sim.model.state()
    stepper.solver.reset()
    stepper.use_graphs = use_graphs
    for c in stepper.constraints:
        c.refresh(state)
    with counting_launches() as counts:
        for _ in range(n):
            stepper.step(state)
    return state.x.numpy().copy(), state.v.numpy().copy(), counts


SCENES = {
    "poles, conserved volume, bending, light": base(membrane={"bending_modulus_pN_um": 0.2}, volume={"mode": "conserved"},
                                                    solver={"mode": "dynamic"}),
    "free, penalty volume, springs, a load": base(trap=None, membrane={"model": "springs", "bending_modulus_pN_um": 0.1},
                                                  volume={"mode": "penalty", "bulk_modulus_Pa": 100.0},
                                                  constraints={"mode": "free"}, solver={"integrator": "damped"})
    | {"loads": [{"kind": "cos2", "amplitude_Pa": 0.05}]},
}


@pytest.mark.parametrize("name", list(SCENES))
def test_a_step_replayed_as_one_graph_is_the_step_called_part_by_part(name):
    """The graph holds the same launches in the same order: the same state bit for bit after 60
    steps (FIRE restarts and the volume projection included), and the same launch counts."""
    from warp_rbc.launches import CPU_GRAPHS

    sim, stepper = _stepper(SCENES[name])
    x1, v1, c1 = _steps(sim, stepper, False, 60)
    x2, v2, c2 = _steps(sim, stepper, True, 60)
    assert (stepper._graph(sim.model.state()) is not None) is CPU_GRAPHS
    assert np.array_equal(x1, x2) and np.array_equal(v1, v2)
    assert np.abs(x1 - sim.model.rest_vertices_um).max() > 1e-6  # the steps did move the membrane
    assert c1 == c2 and sum(c1.values()) >= 8 * 60


def test_a_term_recorded_anew_is_captured_anew():
    """After a term forgets its program (an input baked into it changed), the next step captures
    the new program: the graph never replays stale launches."""
    sim, stepper = _stepper(SCENES["poles, conserved volume, bending, light"])
    state = sim.model.state()
    stepper.step(state)
    first = stepper._graph(state)
    sim.optics.invalidate()
    stepper.step(state)
    assert stepper._graph(state) is not first or first is None
    assert stepper._graph(state) is stepper._graph(state)  # and kept while nothing changes


def test_the_implicit_viscous_step_is_not_captured():
    """The viscous solver solves on the host each step: the loop calls it part by part, as before."""
    from warp_rbc.viscous import ViscousSolver

    sim, stepper = _stepper(base(trap=None, membrane={"viscosity_pN_s_per_um": 0.7},
                                 solver={"integrator": "overdamped", "max_steps": 20})
                            | {"loads": [{"kind": "cos2", "amplitude_Pa": 0.05}]})
    assert isinstance(stepper.solver, ViscousSolver)
    state = sim.model.state()
    for c in stepper.constraints:
        c.refresh(state)
    stepper.step(state)
    assert stepper._graph(state) is None and state.step == 1
    assert np.abs(state.vertices_um() - sim.model.rest_vertices_um).max() > 0  # it stepped
