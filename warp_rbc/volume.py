"""Enclosed volume (kernels in ``warp_rbc.kernels.volume``): ``conserved``, ``penalty``, ``free``.

``conserved`` (incompressible interior, docs/physics.md §5): a constraint. Before integration the
force gets the Lagrange multiplier p g (g = ∂V/∂x, p = −(g·M⁻¹f)/(g·M⁻¹g), the interior pressure
in Pa) so that the accelerations keep the volume; after integration one Newton step along M⁻¹g
puts the volume back on V0 (accumulated in float64) and the velocity component along g is
removed. With the poles held, g at the six pole vertices is restricted to their axes (their
reactions would otherwise put a pressure back). ``penalty``: a force term W = K(V − V0)²/(2V0),
K = bulk_modulus_Pa, pressure −K(V − V0)/V0. ``free``: nothing is built.
"""

from __future__ import annotations

import weakref

import numpy as np
import warp as wp

from .constraints import Constraint
from .kernels import volume as K
from .launches import launch, launch_cmd
from .model import Model, State
from .term import Term


class _VolumeScratch:
    def __init__(self, model: Model):
        self.grad = wp.zeros(model.n_vertices, dtype=model.vec3, device=model.device)
        self.sums = wp.zeros(4, dtype=wp.float64, device=model.device)
        self.pressure = wp.zeros(1, dtype=wp.float64, device=model.device)


def volume_um3(model: Model, x) -> float:
    """Enclosed volume (µm³) of positions ``x`` (a Warp array), summed in float64."""
    s = _VolumeScratch(model)
    launch(K.volume_gradient, model.n_faces, [x, model.arrays.faces, s.sums, s.grad], model.device)
    return float(s.sums.numpy()[K.VOLUME])


class VolumeConstraint(Constraint):
    """Holds the enclosed volume at V0 (the rest volume) to float64 round-off each step.
    ``kinematic``: the run's other constraints; the gradient is restricted to the directions they
    allow (the poles slide on their axes), so that the multiplier and the volume step keep to them."""

    name = "volume-conserved"

    def __init__(self, model: Model, kinematic: list[Constraint] = ()):
        super().__init__(model)
        self._scratch: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
        self.kinematic = list(kinematic)

    def _s(self, state) -> _VolumeScratch:
        s = self._scratch.get(state)
        if s is None:
            s = self._scratch[state] = _VolumeScratch(self.model)
            self.refresh(state)
        return s

    def refresh(self, state: State) -> None:
        s = self._s(state) if state in self._scratch else None
        if s is None:
            return
        m = self.model
        s.sums.zero_()
        s.grad.zero_()
        launch(K.volume_gradient, m.n_faces, [state.x, m.arrays.faces, s.sums, s.grad], m.device)
        for call in self._restrict(s):
            call()

    def _restrict(self, s: _VolumeScratch) -> list:
        return [cmd for c in self.kinematic for cmd in c.restrict_cmds(s.grad)]

    def _record(self, state, which):
        m, s = self.model, self._s(state)
        n = m.n_vertices
        if which == "force":
            # the gradient is the one evaluated after the previous step (or by refresh)
            return [s.sums.zero_,
                    launch_cmd(K.constraint_dots, n, [s.grad, m.arrays.inv_mass, state.f, state.v, s.sums], m.device),
                    launch_cmd(K.project_force, n, [s.grad, s.sums, state.f, s.pressure], m.device)]
        return [s.sums.zero_, s.grad.zero_,
                launch_cmd(K.volume_gradient, m.n_faces, [state.x, m.arrays.faces, s.sums, s.grad], m.device),
                *self._restrict(s),
                launch_cmd(K.constraint_dots, n, [s.grad, m.arrays.inv_mass, state.f, state.v, s.sums], m.device),
                launch_cmd(K.correct_volume, n, [s.grad, m.arrays.inv_mass, s.sums, wp.float64(m.volume0_um3), state.x,
                                                 state.v], m.device)]

    def pressure_Pa(self, state: State) -> float:
        return float(self._s(state).pressure.numpy()[0])

    def gradient_um2(self, state: State) -> np.ndarray:
        """g = ∂V/∂x (V, 3) in µm² at the current positions (evaluated after the last step),
        restricted to the directions the other constraints allow."""
        return self._s(state).grad.numpy().astype(np.float64)

    def set_pressure(self, state: State, pressure_Pa: float) -> None:
        self._s(state).pressure.assign(np.array([pressure_Pa], dtype=np.float64))

    def describe(self):
        return {"name": self.name, "volume0_um3": self.model.volume0_um3}


class VolumePenaltyTerm(Term):
    """W = K (V − V0)²/(2 V0) with K the bulk modulus (Pa)."""

    name = "volume-penalty"

    def __init__(self, model: Model, bulk_modulus_Pa: float):
        super().__init__(model)
        self.bulk_modulus_Pa = float(bulk_modulus_Pa)
        self._scratch: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()

    def _s(self, state):
        s = self._scratch.get(state)
        if s is None:
            s = self._scratch[state] = _VolumeScratch(self.model)
        return s

    def _record(self, state):
        m, s = self.model, self._s(state)
        return [s.sums.zero_, s.grad.zero_,
                launch_cmd(K.volume_gradient, m.n_faces, [state.x, m.arrays.faces, s.sums, s.grad], m.device),
                launch_cmd(K.volume_penalty_force, m.n_vertices, [s.grad, s.sums, wp.float64(m.volume0_um3),
                                                                  wp.float64(self.bulk_modulus_Pa), state.f,
                                                                  s.pressure], m.device)]

    def pressure_Pa(self, state: State) -> float:
        v = volume_um3(self.model, state.x)
        return -self.bulk_modulus_Pa * (v - self.model.volume0_um3) / self.model.volume0_um3

    def energy(self, state):
        v0 = self.model.volume0_um3
        return 0.5 * self.bulk_modulus_Pa * (volume_um3(self.model, state.x) - v0) ** 2 / v0

    def describe(self):
        return {"name": self.name, "bulk_modulus_Pa": self.bulk_modulus_Pa}


def build_volume_terms(model: Model) -> list[Term]:
    """The force term of ``[volume]``: the penalty, or none."""
    if model.volume.mode == "penalty":
        return [VolumePenaltyTerm(model, model.volume.bulk_modulus_Pa)]
    return []


def build_volume_constraints(model: Model, kinematic: list[Constraint] = ()) -> list[Constraint]:
    """The constraint of ``[volume]``: the conserved volume, or none; ``kinematic``: the run's
    other constraints."""
    if model.volume.mode == "conserved":
        return [VolumeConstraint(model, kinematic)]
    return []
