"""Prescribed loads (``[[loads]]``, kernels in ``warp_rbc.kernels.loads``).

``uniform`` (pressure a), ``cos2`` (a·cos²θ about ``axis``, the optical-stretcher load of Guck et
al. 2001) and ``legendre`` (a·P_n(cos θ)): outward normal tractions in Pa on the faces, θ measured
from the cell centre. They follow the current shape (normals, areas and angles of the moving
mesh) — except with the geometrically linear membrane, whose equilibrium is written on the
reference configuration: there they act on the rest geometry (a dead load), which keeps the
linear model exactly linear. ``point``: a force (pN) shared equally by the vertices within
``radius_um`` of ``position_um`` on the rest shape (a dead load). Each load's amplitude (or
force) is scaled by the Control's ``load_scale`` of its index (1 unless a schedule changes it).
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .kernels import loads as K
from .launches import launch, launch_cmd
from .model import Model
from .scene import LoadSpec, check_point_load, point_load_vertices
from .term import Term

KINDS = {"uniform": K.UNIFORM, "cos2": K.COS2, "legendre": K.LEGENDRE}


class _ScaledLoad(Term):
    """A load whose amplitude the Control scales: its programs are recorded anew on a change."""

    def __init__(self, model: Model, spec: LoadSpec, index: int):
        super().__init__(model)
        self.spec = spec
        self.index = index
        self.scale = 1.0

    def update(self, control) -> None:
        scale = control.load_scale[self.index] if self.index < len(control.load_scale) else 1.0
        if scale != self.scale:
            self.scale = scale
            self.invalidate()


class VertexForceLoad(_ScaledLoad):
    """A load given as fixed vertex forces, ``vertex_force_pN()`` (V, 3) pN (scaled by the Control):
    added every step, with the energy W = −Σ f_i·x_i of a constant force field as its twin."""

    def vertex_force_pN(self) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def _record(self, state):
        m = self.model
        forces = wp.array(self.vertex_force_pN().astype(m.np_dtype), dtype=m.vec3, device=m.device)
        return [launch_cmd(K.add_forces, m.n_vertices, [forces, state.f], m.device)]

    def energy(self, state) -> float:
        """W = −Σ f_i·x_i (pN·µm)."""
        return -float(np.sum(self.vertex_force_pN() * state.vertices_um()))


class TractionLoadTerm(_ScaledLoad):
    @classmethod
    def from_spec(cls, model: Model, spec: LoadSpec, index: int = 0, source: str = "<scene>"):
        """The term of a traction entry; None for amplitude 0 (no term is built)."""
        return cls(model, spec, index=index) if spec.amplitude_Pa != 0.0 else None

    def __init__(self, model: Model, spec: LoadSpec, follower: bool | None = None, index: int = 0):
        super().__init__(model, spec, index)
        self.follower = (model.membrane.model != "linear") if follower is None else bool(follower)
        self.name = f"load-{spec.kind}"
        axis = np.asarray(spec.axis, dtype=np.float64)
        self.axis = axis / np.linalg.norm(axis)

    def _inputs(self, geom, out) -> list:
        m = self.model
        return [geom, m.arrays.faces, KINDS[self.spec.kind], int(self.spec.degree),
                m.s(self.spec.amplitude_Pa * self.scale), m.vec(self.axis), m.vec(m.center_um), out]

    def _record(self, state):
        m = self.model
        if self.follower:
            return [launch_cmd(K.traction_load, m.n_faces, self._inputs(state.x, state.f), m.device)]
        # a dead load: computed once on the rest shape, then added
        cached = wp.zeros(m.n_vertices, dtype=m.vec3, device=m.device)
        launch(K.traction_load, m.n_faces, self._inputs(m.arrays.rest_vertices_um, cached), m.device)
        return [launch_cmd(K.add_forces, m.n_vertices, [cached, state.f], m.device)]

    def describe(self):
        d = {"name": self.name, "amplitude_Pa": self.spec.amplitude_Pa, "follower": self.follower}
        if self.spec.kind != "uniform":
            d["axis"] = list(self.axis)
        if self.spec.kind == "legendre":
            d["degree"] = self.spec.degree
        return d


class PointLoadTerm(_ScaledLoad):
    name = "load-point"

    @classmethod
    def from_spec(cls, model: Model, spec: LoadSpec, index: int = 0, source: str = "<scene>"):
        return cls(model, spec, source, index)

    def __init__(self, model: Model, spec: LoadSpec, source: str = "<scene>", index: int = 0):
        super().__init__(model, spec, index)
        check_point_load(spec, model.rest_vertices_um, source, index)  # the loader's check, for a model built in code
        idx = np.asarray(point_load_vertices(spec, model.rest_vertices_um)[0])
        self.vertices = idx.astype(np.int32)
        self._idx = wp.array(self.vertices, dtype=wp.int32, device=model.device)

    def _record(self, state):
        m = self.model
        each = m.vec(np.asarray(self.spec.force_pN) * self.scale / len(self.vertices))
        return [launch_cmd(K.point_load, len(self.vertices), [self._idx, each, state.f], m.device)]

    def describe(self):
        return {"name": self.name, "force_pN": list(self.spec.force_pN), "vertices": len(self.vertices)}


def build_load_terms(model: Model, source: str = "<scene>") -> list[Term]:
    """The terms of the ``[[loads]]`` entries, by kind (warp_rbc.registry.LOAD_KINDS)."""
    from .registry import LOAD_KINDS, resolve

    terms = (resolve(LOAD_KINDS[spec.kind]).from_spec(model, spec, i, source) for i, spec in enumerate(model.loads))
    return [t for t in terms if t is not None]
