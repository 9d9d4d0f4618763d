"""``iterative``: the paper's loop — trace on a shape, relax to equilibrium under that (dead)
load, take the next shape to trace on as x + ω (x_eq − x), until the extents of the equilibrium
and of the traced shape agree (docs/physics.md §10)."""

from __future__ import annotations

import numpy as np

from .base import Coupling, RelaxInfo

#: retraces before the loop gives up, and the share of max_steps one relaxation gets
MAX_ITERATIONS = 50
ITERATION_SHARE = 40
EXTENT_KEYS = ("major_axis_um", "minor_axis_um", "z_extent_um")


class IterativeCoupling(Coupling):
    name = "iterative"

    def __init__(self, sim):
        super().__init__(sim)
        self.iterations = 0
        #: smooth-fit extents of each equilibrium
        self.iteration_extents: list[dict] = []

    def run(self) -> RelaxInfo:
        """Each relaxation gets at most ``solver.max_steps / ITERATION_SHARE`` steps; ω =
        ``solver.relaxation``, or Aitken's (Irons–Tuck) dynamic ω; converged when the major axis
        and z extent of the equilibrium and of the traced shape agree within ``shape_tolerance``."""
        sim = self.sim
        sv = sim.scene.solver
        x_trace = sim.state.vertices_um()  # the rest shape, or a warm start's (a nearby equilibrium)
        aitken = sv.relaxation == "aitken"
        omega = 1.0 if aitken else float(sv.relaxation)
        r_prev = None
        info = RelaxInfo(False, 0, float("inf"), float("inf"), 0.0)
        change = float("inf")
        for k in range(MAX_ITERATIONS):
            self.retrace(x_trace)
            # an equilibrium that is slow to come (a large dead load) gets a share of the budget
            # before the retrace moves the load on; the loop ends only on a settled equilibrium
            info = self.relax(max_steps=max(sv.max_steps // ITERATION_SHARE, 1))
            self.iterations = k + 1
            x_eq = sim.state.vertices_um()
            a, b = sim.extents(x_eq), sim.extents(x_trace)
            self.iteration_extents.append({key: a[key] for key in EXTENT_KEYS})
            change = max(abs(a[key] / b[key] - 1.0) for key in ("major_axis_um", "z_extent_um"))
            if (change < sv.shape_tolerance and info.converged) or sim.state.step >= sv.max_steps:
                done = info.converged and change < sv.shape_tolerance
                why = "converged" if done else (f"solver.max_steps = {sv.max_steps} reached after {k + 1} "
                                                f"iterations (traced and equilibrium extents differ by {change:.2g})")
                out = RelaxInfo(done, info.steps, info.residual, change, info.wall_time_s)
                out.reason = why
                return out
            r = x_eq - x_trace
            if aitken and r_prev is not None:
                dr = r - r_prev
                omega = float(np.clip(-omega * np.vdot(r_prev, dr) / max(np.vdot(dr, dr), 1e-300), 0.05, 2.0))
            x_trace = x_trace + omega * r
            r_prev = r
        out = RelaxInfo(False, info.steps, info.residual, change, info.wall_time_s)
        out.reason = (f"{MAX_ITERATIONS} iterations without settling (traced and equilibrium extents differ by "
                      f"{change:.2g}, shape tolerance {sv.shape_tolerance:g})")
        return out

    def summary(self) -> dict:
        return {"iterations": self.iterations}
