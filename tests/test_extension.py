"""The extension path of docs/architecture.md: a force term added as one file
(warp_rbc/body_force.py) and one registry line runs in a scene, and its force is minus the
gradient of its energy twin.

References: a constant force field f_i has the energy W = −Σ f_i·x_i, so −∂W/∂x_i = f_i exactly
(checked by central differences of the energy, as for the membrane terms); the applied forces
sum to the scene's F (Newton); the linear membrane's equilibrium displacement is linear in the
load (doubling F doubles it); the Control's load scale s acts as the load s·F.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from warp_rbc.body_force import BodyForceTerm
from warp_rbc.registry import LOAD_KINDS, resolve
from warp_rbc.scene import scene_from_dict
from warp_rbc.simulation import Simulation

F_PN = (0.0, 0.0, -2.0)


def _scene(force=F_PN, model="linear"):
    return scene_from_dict({
        "cell": {"mesh_level": 2},
        # no bending, volume free: the linear membrane alone is exactly linear in the load
        "membrane": {"model": model, "bending_modulus_pN_um": 0.0},
        "volume": {"mode": "free"},
        "constraints": {"mode": "poles"},
        "solver": {"max_steps": 20000, "force_tolerance": 1e-9, "shape_tolerance": 1e-9},
        "loads": [{"kind": "body", "force_pN": list(force)}],
        "output": {"usd": False, "plots": False},
    })


def _run(scene, before_run=None):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = Simulation(scene)
        if before_run is not None:
            before_run(sim)
        summary = sim.run(quiet=True).summary
    return sim, summary


def test_the_registry_line_is_the_only_wiring():
    assert resolve(LOAD_KINDS["body"]) is BodyForceTerm


def test_force_is_minus_the_gradient_of_its_energy():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = Simulation(_scene())
    term = next(t for t in sim.terms if isinstance(t, BodyForceTerm))
    state = sim.model.state()
    rng = np.random.default_rng(3)
    x = sim.model.rest_vertices_um + 0.05 * rng.standard_normal(sim.model.rest_vertices_um.shape)
    state.set_positions(x)
    state.f.zero_()
    term.apply(state)
    force = state.forces_pN()
    h = 1e-4
    for i, d in [(0, 2), (7, 0), (40, 1)]:
        e = np.zeros_like(x)
        e[i, d] = h
        state.set_positions(x + e)
        wp_ = term.energy(state)
        state.set_positions(x - e)
        wm = term.energy(state)
        assert -(wp_ - wm) / (2 * h) == pytest.approx(force[i, d], rel=1e-8, abs=1e-12)
    assert np.allclose(force.sum(axis=0), F_PN, rtol=0, atol=1e-12)
    # weighted by the lumped mass: the heaviest vertex carries the largest share
    share = np.linalg.norm(force, axis=1) / np.linalg.norm(F_PN)
    assert np.allclose(share, sim.model.mass / sim.model.mass.sum(), rtol=1e-12)


def test_it_runs_in_a_scene_and_the_response_is_linear_in_the_load():
    sim1, s1 = _run(_scene(force=F_PN))
    sim2, s2 = _run(_scene(force=tuple(2 * f for f in F_PN)))
    assert s1["converged"] and s2["converged"]
    assert "load-body" in s1["terms"]
    u1 = sim1.vertices - sim1.model.rest_vertices_um
    u2 = sim2.vertices - sim2.model.rest_vertices_um
    assert np.abs(u1).max() > 1e-4  # the load moves the membrane
    # the linear membrane: displacement ∝ load (to the solver's tolerance)
    assert np.abs(u2 - 2 * u1).max() < 1e-3 * np.abs(u2).max()
    # pushed along −z: the cell's centre goes down
    assert (sim1.vertices.mean(axis=0) - sim1.model.rest_vertices_um.mean(axis=0))[2] < 0


def test_the_control_scales_the_load():
    half, _ = _run(_scene(force=tuple(0.5 * f for f in F_PN)))
    scaled, _ = _run(_scene(), before_run=lambda sim: (sim.control.set_load_scale(0, 0.5),
                                                       sim.stepper.update_terms()))
    assert np.abs(scaled.vertices - half.vertices).max() < 1e-12


def test_a_term_added_later_enters_the_stability_limit():
    # the same elastic term twice doubles the stiffness K: ω_max² of M⁻¹K doubles, and FIRE's
    # limit 2/ω_max falls by √2 (to the power iteration's convergence)
    from warp_rbc.elastic import MembraneTerm

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = Simulation(_scene(model="hookean"))
    before = sim.solver.stability_limit()
    sim.add_term(MembraneTerm(sim.model, "hookean"))
    after = sim.solver.stability_limit()
    assert after == pytest.approx(before / np.sqrt(2.0), rel=2e-3)
    assert [t.name for t in sim.all_terms].count("hookean") == 2
