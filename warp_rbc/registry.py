"""Which class serves each name a scene may use — one line each, as ``"module:Class"`` strings so
that the scene loader can list the names without importing Warp. Adding a load kind, a
kinematic constraint or a coupling is its own file and one line here (docs/architecture.md).

- ``LOAD_KINDS``: ``[[loads]] kind`` → a Term class with ``from_spec(model, spec, index, source)``
  (None when the load is zero);
- ``CONSTRAINTS``: ``constraints.mode`` → a Constraint class, or None for no kinematic constraint;
- ``COUPLINGS``: ``solver.mode`` → a Coupling class (``equilibrium``: a scene without beams,
  chosen by ``Scene.coupling_mode``, not a scene value).
"""

from __future__ import annotations

from importlib import import_module

LOAD_KINDS: dict[str, str] = {
    "uniform": "warp_rbc.loads:TractionLoadTerm",
    "cos2": "warp_rbc.loads:TractionLoadTerm",
    "legendre": "warp_rbc.loads:TractionLoadTerm",
    "point": "warp_rbc.loads:PointLoadTerm",
    "body": "warp_rbc.body_force:BodyForceTerm",
    "beads": "warp_rbc.beads:BeadsTerm",
}

CONSTRAINTS: dict[str, str | None] = {
    "poles": "warp_rbc.constraints:PoleConstraint",
    "free": "warp_rbc.constraints:RigidMotionConstraint",
    "trap": None,
}

COUPLINGS: dict[str, str] = {
    "analytic": "warp_rbc.coupling.analytic:AnalyticCoupling",
    "static": "warp_rbc.coupling.static:StaticCoupling",
    "iterative": "warp_rbc.coupling.iterative:IterativeCoupling",
    "dynamic": "warp_rbc.coupling.dynamic:DynamicCoupling",
    "equilibrium": "warp_rbc.coupling.static:EquilibriumCoupling",
}

#: the values ``solver.mode`` may take in a scene
SCENE_MODES = tuple(k for k in COUPLINGS if k != "equilibrium")


def resolve(path: str | None):
    """The class a registry entry names (None stays None)."""
    if path is None:
        return None
    module, name = path.split(":")
    return getattr(import_module(module), name)
