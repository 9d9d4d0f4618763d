"""The radiation force of focused beams on a Newton model: warp_rbc's ray tracer on a closed
triangle mesh of the model, its forces added into the state before ``solver.step``.

Two targets:

* a **particle mesh** (cloth, the surface of a soft body): the closed surface the model's
  triangles form (``model.tri_indices``, or the ``triangles`` given); the tracer's vertex forces
  (pN) go into ``state.particle_f`` of the surface's particles;
* a **rigid body**: the body's mesh shapes (``GeoType.MESH``) or sphere shapes (traced on an
  icosphere of ``sphere_level``); the net force and the torque about the body's centre of mass
  (world frame, pN and pN·µm) go into ``state.body_f``. A body that is one sphere shape is traced
  on an icosphere that keeps the world's orientation while the body turns (a sphere looks the
  same in every orientation, so the facets do not turn with it), and its forces act at the
  sphere's centre (forces normal to a sphere have no moment about it).

Each ``apply(state)`` retraces on the current positions (the tracer's BVH refitted, never rebuilt)
when a retrace is due — every ``retrace_every`` calls, or, when ``retrace_displacement_fraction``
> 0, once some vertex moved that fraction of the mean edge since the last trace (the policy of
warp_rbc's ``dynamic`` coupling, ``solver.retrace_every`` / ``solver.retrace_displacement_fraction``)
— and otherwise adds the forces of the last trace again (a dead load). A rigid body's held load is
its wrench of the last trace. The light of one ``RadiationForce`` meets only its own mesh: two
objects do not shadow or refocus each other's light (make one mesh of them for that).

Units (docs/newton.md): lengths µm, forces pN, time s, so masses are in pN·s²/µm (10⁻⁶ kg).
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ..errors import MeshError, SceneError
from ..geometry import Surface, check_closed, icosphere, mean_edge_length_um
from ..kernels import newton_coupling as kern
from ..optics import OpticalForces, OpticalTracer, dark_forces
from ..scene import OpticsSpec

SOURCE = "warp_rbc.newton.RadiationForce"


class RadiationForce:
    """Optical tweezers for a Newton model.

    ``model``: a finalized ``newton.Model`` in µm, pN, s. ``beams``: warp_rbc beams
    (:class:`warp_rbc.scene.BeamSpec`, e.g. ``scene.beams``). ``body``: a body index for the rigid
    target (its mesh and sphere shapes, or the ``shapes`` given); None (default) for the particle
    mesh: the closed surface of ``triangles`` ((F, 3) particle indices, outward winding; default
    all of ``model.tri_indices``). ``n_medium``, ``n_cell``: refractive indices outside and
    inside. ``optics``: an :class:`~warp_rbc.scene.OpticsSpec` (events per path, power cut-off;
    default as a scene's). ``retrace_every`` / ``retrace_displacement_fraction``: the retrace
    policy (module docstring). ``sphere_level``: the icosphere level of sphere shapes. Open,
    non-manifold or inward-wound meshes raise :class:`~warp_rbc.errors.MeshError`.
    """

    def __init__(self, model, beams, *, body: int | None = None, shapes=None, triangles=None,
                 n_medium: float = 1.335, n_cell: float = 1.378, optics: OpticsSpec | None = None,
                 retrace_every: int = 1, retrace_displacement_fraction: float = 0.0, sphere_level: int = 4):
        if int(retrace_every) < 1:
            raise SceneError(SOURCE, "retrace_every", f"must be an integer >= 1, got {retrace_every}", "an integer >= 1")
        if not retrace_displacement_fraction >= 0:
            raise SceneError(SOURCE, "retrace_displacement_fraction", f"must be >= 0, got {retrace_displacement_fraction}",
                             "a number >= 0")
        self.model = model
        self.device = model.device
        self.body = None if body is None else int(body)
        self.retrace_every = int(retrace_every)
        self.retrace_displacement_fraction = float(retrace_displacement_fraction)
        optics = optics if optics is not None else OpticsSpec()
        if self.body is None:
            surface, self.particle_index = _particle_surface(model, triangles)
            self._index = wp.array(self.particle_index, dtype=wp.int32, device=self.device)
            self._local = None
            self.sphere = False
        else:
            if not 0 <= self.body < model.body_count:
                raise SceneError(SOURCE, "body", f"no body {self.body} in a model of {model.body_count}",
                                 f"0..{model.body_count - 1}")
            local, sphere_center = _body_surface(model, self.body, shapes, sphere_level)
            self.sphere = sphere_center is not None
            self._center_local = wp.vec3(*(sphere_center if self.sphere else np.zeros(3)).astype(np.float32))
            offsets = local.vertices_um - sphere_center if self.sphere else local.vertices_um
            self._local = wp.array(offsets.astype(np.float32), dtype=wp.vec3, device=self.device)
            self.particle_index = None
            q0 = model.body_q.numpy()[self.body]
            x0 = (_transform_points(q0, sphere_center[None, :]) + offsets if self.sphere
                  else _transform_points(q0, local.vertices_um))
            surface = Surface(x0, local.faces)
        self.faces = surface.faces
        self.n_vertices = len(surface.vertices_um)
        self.mean_edge_um = mean_edge_length_um(surface.vertices_um, surface.faces)
        self.tracer = OpticalTracer(surface.vertices_um, surface.faces, beams, n_medium, n_cell, optics,
                                    device=str(self.device))
        self._points = wp.zeros(self.n_vertices, dtype=wp.vec3, device=self.device)
        self._forces = wp.zeros(self.n_vertices, dtype=wp.vec3, device=self.device)
        self._wrench = wp.zeros(1, dtype=wp.spatial_vector, device=self.device)
        self.last: OpticalForces | None = None
        self.last_points_um: np.ndarray | None = None
        self.calls = 0
        self.retraces = 0
        self.trace_time_s = 0.0
        self._since = 0

    @classmethod
    def from_scene(cls, model, scene, **kwargs) -> "RadiationForce":
        """The beams, refractive indices, optics and retrace policy (``solver.retrace_every``,
        ``solver.retrace_displacement_fraction``) of a warp_rbc scene; ``kwargs`` as the constructor
        (``body``, ``triangles``, …; they override the scene's)."""
        sv = scene.solver
        options = {"n_medium": scene.medium.refractive_index, "n_cell": scene.cell.refractive_index,
                   "optics": scene.optics, "retrace_every": sv.retrace_every,
                   "retrace_displacement_fraction": sv.retrace_displacement_fraction,
                   "sphere_level": scene.cell.mesh_level}
        options.update(kwargs)
        return cls(model, scene.beams, **options)

    # ------------------------------------------------------------------ the light
    @property
    def beams(self):
        return self.tracer.beams

    def set_beams(self, beams) -> None:
        """New beams (moved, switched, re-powered): traced at the next ``apply``."""
        self.tracer.set_beams(beams)
        self._since = None

    @property
    def dark(self) -> bool:
        return all(b.power_mW == 0 for b in self.tracer.beams)

    # ------------------------------------------------------------------ per step
    def points_um(self, state) -> np.ndarray:
        """The mesh's current vertex positions (µm, world frame), (V, 3) float64."""
        self._gather(state)
        return self._points.numpy().astype(np.float64)

    def _gather(self, state) -> None:
        if self.body is None:
            wp.launch(kern.gather_points, self.n_vertices, inputs=[state.particle_q, self._index],
                      outputs=[self._points], device=self.device)
        elif self.sphere:
            wp.launch(kern.sphere_points, self.n_vertices,
                      inputs=[state.body_q, self.body, self._center_local, self._local],
                      outputs=[self._points], device=self.device)
        else:
            wp.launch(kern.body_points, self.n_vertices, inputs=[state.body_q, self.body, self._local],
                      outputs=[self._points], device=self.device)

    def trace(self, state) -> OpticalForces:
        """Retrace now on the state's positions (BVH refitted) and keep the forces for ``apply``."""
        x = self.points_um(state)
        return self._trace(state, x)

    def _trace(self, state, x: np.ndarray) -> OpticalForces:
        if self.dark:
            self.last = dark_forces(x, self.faces)
        else:
            self.last = self.tracer.trace(x)
            self.retraces += 1
            self.trace_time_s += self.last.wall_time_s
        self.last_points_um = x
        self._since = 0
        self._forces.assign(self.last.vertex_force_pN.astype(np.float32))
        if self.body is not None:
            self._wrench.zero_()
            wp.launch(kern.body_wrench, self.n_vertices,
                      inputs=[self._points, self._forces, state.body_q, self.model.body_com, self.body,
                              int(self.sphere), self._center_local],
                      outputs=[self._wrench], device=self.device)
        return self.last

    def apply(self, state) -> None:
        """Add the radiation force into ``state.particle_f`` (particle mesh) or ``state.body_f``
        (rigid body), retracing first when due. Call it after ``state.clear_forces()`` and before
        ``solver.step(state, ...)``."""
        self.calls += 1
        x = None
        if self.last is None or self._since is None:
            due = True
        elif self.retrace_displacement_fraction > 0:
            x = self.points_um(state)
            moved = float(np.max(np.linalg.norm(x - self.last_points_um, axis=1)))
            due = moved > self.retrace_displacement_fraction * self.mean_edge_um
        else:
            due = self._since >= self.retrace_every
        if due:
            self._trace(state, x if x is not None else self.points_um(state))
        self._since += 1
        if self.body is None:
            wp.launch(kern.scatter_add, self.n_vertices, inputs=[self._forces, self._index],
                      outputs=[state.particle_f], device=self.device)
        else:
            wp.launch(kern.add_wrench, 1, inputs=[self._wrench, self.body], outputs=[state.body_f],
                      device=self.device)

    @property
    def wrench(self) -> tuple[np.ndarray, np.ndarray]:
        """(net force pN, torque about the centre of mass pN·µm) of the last trace, world frame
        (rigid target)."""
        w = self._wrench.numpy()[0].astype(np.float64)
        return w[:3], w[3:]

    def describe(self) -> dict:
        return {"target": "particles" if self.body is None else f"body {self.body}", "vertices": self.n_vertices,
                "faces": len(self.faces), "rays": len(self.tracer.rays) if self.tracer.rays is not None else 0,
                "retrace_every": self.retrace_every,
                "retrace_displacement_fraction": self.retrace_displacement_fraction,
                "calls": self.calls, "retraces": self.retraces, "trace_time_s": self.trace_time_s}


# ---------------------------------------------------------------------- meshes of a model


def _particle_surface(model, triangles) -> tuple[Surface, np.ndarray]:
    """The closed surface of the model's triangles (or those given): its particles (ascending
    particle index) and the faces renumbered onto them."""
    if triangles is None:
        if model.tri_count == 0:
            raise MeshError(SOURCE, "model.tri_indices", "the model has no triangles", "a closed triangle mesh")
        tris = model.tri_indices.numpy().reshape(-1, 3)
    else:
        tris = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    particles, faces = np.unique(tris, return_inverse=True)
    faces = faces.reshape(-1, 3).astype(np.int32)
    x = model.particle_q.numpy().astype(np.float64)[particles]
    surface = Surface(x, faces)
    check_closed(surface, SOURCE, "triangles", "the model's triangle mesh")
    return surface, particles.astype(np.int32)


def _body_surface(model, body: int, shapes, sphere_level: int) -> tuple[Surface, np.ndarray | None]:
    """The body's mesh and sphere shapes as one closed surface in the body frame (µm), and the
    sphere's centre (body frame) when the body is one sphere shape (None otherwise)."""
    import newton

    shape_body = model.shape_body.numpy()
    if shapes is None:
        shapes = [int(s) for s in np.nonzero(shape_body == body)[0]]
    types = model.shape_type.numpy()
    scales = model.shape_scale.numpy()
    xforms = model.shape_transform.numpy()
    verts, faces, kinds, n = [], [], [], 0
    for s in shapes:
        if shape_body[s] != body:
            raise SceneError(SOURCE, "shapes", f"shape {s} belongs to body {int(shape_body[s])}, not {body}")
        if types[s] == int(newton.GeoType.MESH):
            src = model.shape_source[s]
            v = np.asarray(src.vertices, dtype=np.float64) * scales[s]
            f = np.asarray(src.indices, dtype=np.int32).reshape(-1, 3)
        elif types[s] == int(newton.GeoType.SPHERE):
            ico = icosphere(float(scales[s][0]), int(sphere_level))
            v, f = ico.vertices_um, ico.faces
        else:
            continue
        v = _transform_points(xforms[s], v)
        kinds.append((int(types[s]), np.asarray(xforms[s][:3], dtype=np.float64)))
        verts.append(v)
        faces.append(f + n)
        n += len(v)
    if not verts:
        raise MeshError(SOURCE, "body", f"body {body} has no mesh or sphere shape to trace",
                        "a body with GeoType.MESH or GeoType.SPHERE shapes")
    surface = Surface(np.concatenate(verts), np.concatenate(faces).astype(np.int32))
    check_closed(surface, SOURCE, f"body {body}", f"the mesh of body {body}")
    one_sphere = len(kinds) == 1 and kinds[0][0] == int(newton.GeoType.SPHERE)
    return surface, (kinds[0][1] if one_sphere else None)


def _transform_points(xform, v: np.ndarray) -> np.ndarray:
    """Points v under a Warp transform given as 7 numbers (p, q = (x, y, z, w))."""
    p = np.asarray(xform[:3], dtype=np.float64)
    return v @ _quat_matrix(xform[3:7]).T + p


def _quat_matrix(q) -> np.ndarray:
    x, y, z, w = (float(c) for c in q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])

