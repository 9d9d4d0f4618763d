"""Kinematic constraints (kernels in ``warp_rbc.kernels.constraints``).

A constraint has ``project_force(state)`` (after the forces are assembled, before integration)
and ``project_state(state)`` (after integration). ``poles``: the paper's six poles — the vertices
where ±x, ±y, ±z from the cell centre pierce the surface — move only along their axis
(PHYSICS.md §2); ``free``: net translation and rotation are removed from velocities and forces
each step; ``trap`` (floating cell in the optical trap) is a later issue and means no constraint.
"""

from __future__ import annotations

import weakref

import warp as wp

from .kernels import constraints as K
from .model import Model, State, launch_cmd


class Constraint:
    name = "constraint"

    def __init__(self, model: Model):
        self.model = model
        self._programs: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()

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
            return [launch_cmd(K.pole_project_vectors, 6, [m.pole_index_array, m.pole_axis_array, state.f, state.v],
                               m.device)]
        return [launch_cmd(K.pole_project_positions, 6, [m.pole_index_array, m.pole_axis_array, m.vec(m.center_um),
                                                         state.x, state.v], m.device)]

    def restrict_cmds(self, field):
        m = self.model
        return [launch_cmd(K.pole_project_field, 6, [m.pole_index_array, m.pole_axis_array, field], m.device)]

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
                launch_cmd(K.rigid_moments, n, [state.x, m.mass, state.v, state.f, self._moments], m.device),
                launch_cmd(K.rigid_solve, 1, [self._moments, self._coef], m.device),
                launch_cmd(K.rigid_apply, n, [self._coef, state.x, m.mass, state.v, state.f], m.device)]


def build_constraints(model: Model) -> list[Constraint]:
    """The kinematic constraints a ``[constraints]`` table asks for (``trap``: none yet)."""
    mode = model.constraints.mode
    if mode == "poles":
        return [PoleConstraint(model)]
    if mode == "free":
        return [RigidMotionConstraint(model)]
    return []
