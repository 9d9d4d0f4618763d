"""``analytic``: the linear membrane theory of the sphere (docs/physics.md §5) under the optical
forces of the rest mesh and the prescribed loads there. Integrates nothing: no solver is built."""

from __future__ import annotations

import time

from ..analytic import AnalyticResponse, sphere_response
from ..loads import PointLoadTerm, TractionLoadTerm
from .base import Coupling, RelaxInfo

#: degree of the spherical-harmonic expansion (capped by the mesh)
ANALYTIC_DEGREE = 40


class AnalyticCoupling(Coupling):
    name = "analytic"
    traces_in_step = False
    integrates = False

    def __init__(self, sim):
        super().__init__(sim)
        self.response: AnalyticResponse | None = None

    def run(self) -> RelaxInfo:
        t0 = time.perf_counter()
        sim = self.sim
        m, cell, mem = sim.model, sim.scene.cell, sim.scene.membrane
        rest = m.rest_vertices_um
        probe = m.state()
        probe.f.zero_()
        for t in sim.terms:
            if isinstance(t, (TractionLoadTerm, PointLoadTerm)):
                t.apply(probe)
        forces = sim.optics.retrace(rest).vertex_force_pN + probe.forces_pN()
        self.response = sphere_response(rest, forces, cell.radius_um, mem.Eh_uN_per_m, mem.poisson_ratio,
                                        mem.bending_modulus_pN_um, sim.scene.volume.mode == "conserved",
                                        degree=ANALYTIC_DEGREE)
        sim.record(rest, float("nan"), 0.0, force=True)
        sim.state.set_positions(self.response.vertices_um)
        sim.state.step = 1
        return RelaxInfo(self.response.degree_converged is not None, 0, float("nan"), 0.0, time.perf_counter() - t0)

    def summary(self) -> dict:
        r = self.response
        return {"analytic_degree": r.degree_max if r else None,
                "analytic_degree_converged": r.degree_converged if r else None}
