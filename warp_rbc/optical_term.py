"""The light as a membrane force term: the vertex forces of the last trace, held as a dead load
between retraces (``retrace`` recomputes them on the current shape, BVH refitted). The beams it
traces are the Control's (a schedule changes them in time). ``optics.model = "wave"`` puts the
Lorenz–Mie stress of the sphere (warp_rbc.wave) in place of the ray tracer, for the couplings
that trace the rest shape only (analytic, static: the scene loader refuses the others)."""

from __future__ import annotations

import numpy as np
import warp as wp

from .kernels import loads as kernels_loads
from .launches import launch_cmd
from .optics import OpticalForces, OpticalTracer, dark_forces
from .term import Term


class OpticalTerm(Term):
    name = "optical"
    has_stiffness = False  # a dead load between retraces

    def __init__(self, model, scene, device: str = "cpu"):
        super().__init__(model)
        args = (model.rest_vertices_um, model.faces, scene.beams, scene.medium.refractive_index,
                scene.cell.refractive_index, scene.optics)
        if scene.optics.model == "wave":
            from .wave import WaveOptics

            self.tracer = WaveOptics(*args, device=device, source=scene.source)
        else:
            self.tracer = OpticalTracer(*args, device=device)
        self.forces = wp.zeros(model.n_vertices, dtype=model.vec3, device=model.device)
        self.last: OpticalForces | None = None
        self.retraces = 0
        self.trace_time_s = 0.0
        self._beams_revision = 0  # the Control's beams at t = 0 are the scene's

    @property
    def dark(self) -> bool:
        """True when every beam has power 0 (the light is off): nothing to trace."""
        return all(b.power_mW == 0 for b in self.tracer.beams)

    def retrace(self, vertices_um) -> OpticalForces:
        if self.dark:
            self.forces.zero_()
            self.last = dark_forces(np.asarray(vertices_um, dtype=np.float64), self.model.faces)
            return self.last
        self.last = self.tracer.trace(vertices_um)
        self.forces.assign(self.last.vertex_force_pN.astype(self.model.np_dtype))
        self.retraces += 1
        self.trace_time_s += self.last.wall_time_s
        return self.last

    def update(self, control) -> None:
        """Trace the Control's beams from the next retrace on, when they were set anew."""
        if control.beams_revision != self._beams_revision:
            self._beams_revision = control.beams_revision
            self.tracer.set_beams(control.beams)

    def net_force_rel(self, n_medium: float) -> float:
        """|net optical force of the last trace| / (n_medium ΣP/c): 0 when dark or untraced."""
        from .optics import PN_PER_MW

        if self.last is None or self.dark:
            return 0.0
        scale = n_medium * PN_PER_MW * sum(b.power_mW for b in self.tracer.beams)
        return float(np.linalg.norm(self.last.net_force_pN) / scale)

    def _record(self, state):
        m = self.model
        return [launch_cmd(kernels_loads.add_forces, m.n_vertices, [self.forces, state.f], m.device)]

    def describe(self) -> dict:
        if not isinstance(self.tracer, OpticalTracer):
            return {"name": self.name, "model": "wave", "beams": len(self.tracer.beams), "retraces": self.retraces}
        rays = len(self.tracer.rays) if self.tracer.rays is not None else 0
        return {"name": self.name, "model": "ray", "beams": len(self.tracer.beams), "rays": rays,
                "max_events": self.tracer.max_events, "retraces": self.retraces}
