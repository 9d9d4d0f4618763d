"""``dynamic``: time-stepping with the traction recomputed on the moving mesh (docs/physics.md
§10). Retraced every ``retrace_every`` steps, sooner when the held load's estimated error would
pass ``solver.retrace_tolerance`` (warp_rbc.coupling.retrace), or when a vertex moved
``retrace_displacement_fraction`` of an edge where that is set; never while the shape stands
still, and before settling whenever it moved since the last trace. A schedule
(``[[trap.timeline]]``, ``[[loads.timeline]]``) writes the beams
and load scales into the Control step-exactly (its knots fall on step boundaries), and the run
does not settle before its last point; a floating cell (warp_rbc.coupling.trap) settles only when
the net optical force is below ``solver.net_force_tolerance`` × n_medium ΣP/c. After the light
goes off for good, the recovery is fitted (warp_rbc.analysis) into ``summary["relaxation"]``."""

from __future__ import annotations

import numpy as np

from .base import CHECK_EVERY, Coupling, RelaxInfo
from .retrace import RetraceRule
from .trap import FloatingTrap


class DynamicCoupling(Coupling):
    name = "dynamic"

    def __init__(self, sim):
        super().__init__(sim)
        self.trap = FloatingTrap(sim.model, sim.optics, sim.control) if sim.scene.constraints.mode == "trap" else None
        self._last_x: np.ndarray | None = None
        self._last_step = 0  # the stepper's nominal steps at the last trace
        sv = sim.scene.solver
        size_um = float(np.ptp(sim.model.rest_vertices_um, axis=0).max())
        self.rule = RetraceRule(sv.retrace_tolerance, sv.retrace_every, sv.shape_tolerance * size_um)

    @property
    def check_every(self) -> int:
        return min(CHECK_EVERY, self.sim.scene.solver.retrace_every)

    def run(self) -> RelaxInfo:
        sim = self.sim
        followed = self.schedule is not None and self.follow_schedule(sim.state)
        if self.trap is not None and not followed:
            self.trap.measure(sim.model.rest_vertices_um)
        if self.schedule is None:  # the loads come on at the start and hold (a schedule holds at its knots)
            sim.stepper.hold(sim.state.time_s, stride=self.trap is None)
        # the load of the shape it starts from (the rest shape, or a warm start's)
        self.retrace(sim.state.vertices_um())
        self._last_x, self._last_step = sim.state.vertices_um(), sim.stepper.nominal_steps
        return self.relax(retrace=self._retrace_policy, chunk=self._chunk)

    def _chunk(self, state) -> int:
        """Steps to the next check: as the retrace rule needs them, and a schedule's next knot."""
        n = self.rule.steps_to_next_check(self.check_every)
        return min(n, self.schedule_chunk(state)) if self.schedule is not None else n

    def retrace(self, x: np.ndarray, measure: bool = False) -> None:
        """Retrace on ``x`` (``measure``: the rule measures the error of the load it replaces;
        else the load changed, and the rule starts over); a floating cell's trap spring restarts
        from there."""
        before = self.sim.optics.last.vertex_force_pN if self.sim.optics.last is not None else None
        super().retrace(x)
        if measure:
            self.rule.traced(before, self.sim.optics.last.vertex_force_pN)
        else:
            self.rule.reset()
        if self.trap is not None:
            self.trap.recenter(x)

    def on_schedule_change(self, state, reshaped: bool) -> None:
        """A floating cell's trap stiffness is measured anew when the separation or power changed
        (a trap that only moves keeps its stiffness)."""
        if self.trap is not None and reshaped:
            self.trap.measure(state.vertices_um())

    # ---- the retrace policy, asked at every check
    def _retrace_policy(self, state, x: np.ndarray, settled: bool) -> bool:
        sim, sv = self.sim, self.sim.scene.solver
        changed = self.schedule is not None and self.follow_schedule(state)
        d = x - self._last_x
        if self.trap is not None:  # the trap spring carries the rigid shift between retraces: shape change only
            d = d - d.mean(axis=0)
        moved = float(np.max(np.linalg.norm(d, axis=1)))
        self.rule.observe(moved, sim.stepper.nominal_steps - self._last_step)  # the cadence in nominal steps
        if changed:
            due = True
        elif settled:
            due = moved > self.rule.still_um or (
                self.trap is not None and sim.optics.net_force_rel(sim.scene.medium.refractive_index)
                > sv.net_force_tolerance)
        elif sv.retrace_displacement_fraction > 0:
            due = moved > sv.retrace_displacement_fraction * sim.model.mean_edge_um
        else:
            due = self.rule.due()
        if due:
            self.retrace(x, measure=not changed)
            self._last_x, self._last_step = x, sim.stepper.nominal_steps
        ahead = self.schedule is not None and self.scheduled_check(state, x, changed)
        return due or ahead

    # ---- outputs
    def summary(self) -> dict:
        if self.trap is None:
            return {}
        return {"trap": self.trap.summary(self.sim.state.vertices_um(), self.sim.scene.medium.refractive_index)}
