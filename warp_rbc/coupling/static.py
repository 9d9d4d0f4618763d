"""``static``: the membrane relaxed under the optical forces of the rest shape held fixed as
vertex force vectors — a dead load, as in the paper's linear solve (docs/physics.md §10). The
``equilibrium`` coupling of a scene without beams relaxes under its prescribed loads alone."""

from __future__ import annotations

from .base import Coupling, RelaxInfo


class EquilibriumCoupling(Coupling):
    """Prescribed loads only; in physical time a load schedule (``[[loads.timeline]]``) is followed
    step-exactly, as the dynamic coupling follows the beams'."""

    name = "equilibrium"

    def run(self) -> RelaxInfo:
        if self.schedule is None:
            return self.relax()
        self.follow_schedule(self.sim.state)
        return self.relax(retrace=self._scheduled, chunk=self.schedule_chunk)

    def _scheduled(self, state, x, settled: bool) -> bool:
        """Go on after a change (the load just moved) and while points lie ahead."""
        changed = self.follow_schedule(state)
        return self.scheduled_check(state, x, changed) or changed


class StaticCoupling(Coupling):
    name = "static"

    def run(self) -> RelaxInfo:
        self.retrace(self.sim.model.rest_vertices_um)
        return self.relax()
