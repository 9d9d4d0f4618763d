"""Kinematic constraints (kernels in ``warp_rbc.kernels.constraints``).

A constraint has ``project_force(state)`` (after the forces are assembled, before integration)
and ``project_state(state)`` (after integration). ``poles``: the paper's six poles — the vertices
where ±x, ±y, ±z from the cell centre pierce the surface — move only along their axis
(docs/physics.md §2); ``free``: net translation and rotation are removed from velocities and forces
each step; ``trap`` (a cell floating in the optical trap) has no kinematic constraint.
"""

from __future__ import annotations

import weakref

import warp as wp

from .kernels import constraints as K
from .launches import launch_cmd
from .model import Model, State


class Constraint:
    name = "constraint"

    def __init__(self, model: Model):
        self.model = model
        self._programs: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()

    def program(self, state: State, which: str) -> list:
        """The recorded calls of ``project_force`` (``which = "force"``) or ``project_state`` ("state")."""
        return self._program(state, which)

    def _program(self, state: State, which: str):
        progs = self._programs.setdefault(state, {})
        prog = progs.get(which)
        if prog is None:
            prog = progs[which] = self._record(state, which)
        return prog

    def refresh(self, state: State) -> None:
        """Called when ``state`` was changed from outside the step loop."""

    def _record(self, state: State, which: str):
        return []

    def project_force(self, state: State) -> None:
        for call in self._program(state, "force"):
            call()

    def project_state(self, state: State) -> None:
        for call in self._program(state, "state"):
            call()

    def restrict_cmds(self, field) -> list:
        """Commands that restrict a per-vertex vector field (another constraint's gradient) to the
        directions this constraint lets the vertices move in; none for most constraints."""
        return []

    def describe(self) -> dict:
        return {"name": self.name}


class PoleConstraint(Constraint):
    """Six pole vertices (``model.pole_indices``, order +x, −x, +y, −y, +z, −z) slide on their axes."""

    name = "poles"

    def _record(self, state, which):
        m = self.model
        if which == "force":
            return [launch_cmd(K.pole_project_vectors, 6, [m.arrays.pole_indices, m.arrays.pole_axes, state.f, state.v],
                               m.device)]
        return [launch_cmd(K.pole_project_positions, 6, [m.arrays.pole_indices, m.arrays.pole_axes, m.vec(m.center_um),
                                                         state.x, state.v], m.device)]

    def restrict_cmds(self, field):
        m = self.model
        return [launch_cmd(K.pole_project_field, 6, [m.arrays.pole_indices, m.arrays.pole_axes, field], m.device)]

    def describe(self):
        return {"name": self.name, "vertices": [int(i) for i in self.model.pole_indices],
                "max_angle_from_axis_rad": self.model.pole_max_angle_rad}


class RigidMotionConstraint(Constraint):
    """Removes the rigid-body part (mass-weighted translation and rotation about the centroid) of
    the velocities and of the accelerations M⁻¹f."""

    name = "free"

    def __init__(self, model: Model):
        super().__init__(model)
        self._moments = wp.zeros(22, dtype=wp.float64, device=model.device)
        self._coef = wp.zeros(15, dtype=wp.float64, device=model.device)

    def _record(self, state, which):
        if which != "force":
            return []
        m = self.model
        n = m.n_vertices
        return [self._moments.zero_,
                launch_cmd(K.rigid_moments, n, [state.x, m.arrays.mass, state.v, state.f, self._moments], m.device),
                launch_cmd(K.rigid_solve, 1, [self._moments, self._coef], m.device),
                launch_cmd(K.rigid_apply, n, [self._coef, state.x, m.arrays.mass, state.v, state.f], m.device)]


def build_constraints(model: Model) -> list[Constraint]:
    """The kinematic constraints a ``[constraints]`` table asks for (warp_rbc.registry.CONSTRAINTS)."""
    from .registry import CONSTRAINTS, resolve

    cls = resolve(CONSTRAINTS[model.constraints.mode])
    return [cls(model)] if cls is not None else []
