"""Assembly of a run from its Model: the force terms, the constraints and the solver a scene asks
for — only those (a term the scene does not ask for is never built and never launched). Each
builder below is the list of its kind; adding a term, a constraint or a solver is its own file
and one line here (docs/architecture.md)."""

from __future__ import annotations

from .bending import BendingTerm
from .constraints import build_constraints
from .elastic import build_elastic_terms
from .integrate import Solver, StiffnessEstimate, estimate_stiffness, make_solver
from .loads import build_load_terms
from .model import Model
from .scene import PHYSICAL_INTEGRATORS
from .term import Term
from .viscous import ViscousSolver
from .volume import build_volume_constraints, build_volume_terms


def build_terms(model: Model, source: str = "<scene>") -> list[Term]:
    """The force terms of the membrane and its loads: elastic, bending if κ > 0, volume penalty,
    prescribed loads (the optical term is the coupling's)."""
    terms = build_elastic_terms(model)
    if model.membrane.bending_modulus_pN_um > 0:
        terms.append(BendingTerm(model, model.membrane.bending_modulus_pN_um))
    terms += build_volume_terms(model)
    terms += build_load_terms(model, source)
    return terms


def build_constraint_list(model: Model) -> list:
    """Volume constraint first (its pressure is computed from the full force, with its gradient
    restricted to the kinematics' directions), then the kinematics."""
    kinematic = build_constraints(model)
    return build_volume_constraints(model, kinematic) + kinematic


def build_solver(model: Model, terms: list, constraints: list, solver_spec, floating: bool = False,
                 source: str = "<scene>") -> tuple[Solver, StiffnessEstimate | None]:
    """The solver of ``[solver]`` over ``terms``: the implicit viscous step when physical time meets
    membrane viscosity or a floating cell, else the explicit integrator, with the stiffness
    estimate its stability limit came from (None for the viscous step, which measures its own)."""
    integrator = solver_spec.integrator
    if integrator in PHYSICAL_INTEGRATORS and (model.membrane.viscosity_pN_s_per_um > 0 or floating):
        return ViscousSolver(model, terms, constraints, integrator, solver_spec.dt_s, source,
                             mass_scale=solver_spec.mass_scale), None
    estimate = estimate_stiffness(model, terms)
    return make_solver(model, integrator, solver_spec.dt_s, estimate, source=source), estimate
