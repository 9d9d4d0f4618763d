"""Bending term (kernels in ``warp_rbc.kernels.bending``): Jülicher's edge-based discrete mean
curvature with per-vertex rest values,

    E = Σ_i 2κ (H_i − H0_i)² A_i,   H_i = (1/4A_i) Σ_{e∋i} ℓ_e θ_e,   A_i = Σ_{f∋i} A_f/3,

the discrete form of (κ/2)∫(2H − 2H0)² dA of docs/physics.md §5 (rest shape stress-free). On a sphere
of radius ρ its degree-n stiffness converges to κ(n−1)²(n+2)²/ρ⁴ (tests/test_membrane_theory.py).
κ in pN·µm. Built only when κ > 0.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .kernels import bending as K
from .launches import launch_cmd
from .model import Model, State
from .term import Term


class BendingTerm(Term):
    name = "bending"

    def __init__(self, model: Model, kappa_pN_um: float):
        super().__init__(model)
        self.kappa_pN_um = float(kappa_pN_um)
        self.kappa = model.s(kappa_pN_um)
        n, dt, dev = model.n_vertices, model.scalar, model.device
        self._m = wp.zeros(n, dtype=dt, device=dev)
        self._a = wp.zeros(n, dtype=dt, device=dev)
        self._e = wp.zeros(n, dtype=dt, device=dev)
        self._theta = wp.zeros(model.n_edges, dtype=dt, device=dev)
        for call in self._curvature_calls(model.arrays.rest_vertices_um, self._m, self._a, self._theta):
            call()
        m_int, area = self._m.numpy().astype(np.float64), self._a.numpy().astype(np.float64)
        self.rest_mean_curvature_per_um = m_int / area
        self._h0 = wp.array(self.rest_mean_curvature_per_um.astype(model.np_dtype), dtype=dt, device=dev)

    def _curvature_calls(self, x, m_int, area, theta):
        """The curvature pass on the positions ``x`` (a Warp array): M_i into ``m_int``, A_i into
        ``area``, θ_e into ``theta`` (cleared first), as recorded calls."""
        m = self.model
        return [m_int.zero_, area.zero_,
                launch_cmd(K.bending_edge_curvature, m.n_edges,
                           [x, m.arrays.edges, m.arrays.edge_opposite, m_int, area, theta], m.device)]

    def _record(self, state):
        m = self.model
        # per-state scratch so that two states never share intermediate arrays
        n, dt, dev = m.n_vertices, m.scalar, m.device
        mi, ai, cm, ca = (wp.zeros(n, dtype=dt, device=dev) for _ in range(4))
        theta = wp.zeros(m.n_edges, dtype=dt, device=dev)
        return [*self._curvature_calls(state.x, mi, ai, theta),
                launch_cmd(K.bending_coefficients, n, [mi, ai, self._h0, self.kappa, cm, ca], dev),
                launch_cmd(K.bending_edge_force, m.n_edges, [state.x, m.arrays.edges, m.arrays.edge_opposite, theta, cm, state.f], dev),
                launch_cmd(K.bending_face_force, m.n_faces, [state.x, m.arrays.faces, ca, state.f], dev)]

    def mean_curvature_per_um(self, state: State) -> np.ndarray:
        """H_i on the current shape (1/µm)."""
        self.run_pass(state, "curvature", lambda: self._curvature_calls(state.x, self._m, self._a, self._theta))
        return self._m.numpy().astype(np.float64) / self._a.numpy().astype(np.float64)

    def energy(self, state):
        self.run_pass(state, "energy", lambda: self._curvature_calls(state.x, self._m, self._a, self._theta) + [launch_cmd(
            K.bending_energy, self.model.n_vertices, [self._m, self._a, self._h0, self.kappa, self._e], self.model.device)])
        return float(np.sum(self._e.numpy(), dtype=np.float64))

    def describe(self):
        return {"name": self.name, "bending_modulus_pN_um": self.kappa_pN_um,
                "discretization": "Juelicher edge-based mean curvature, per-vertex rest values"}
