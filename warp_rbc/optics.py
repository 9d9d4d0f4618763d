"""The ray tracer: the radiation stress of the beams on the cell's current surface.

Host side of ``kernels/optics.py``: keeps a ``wp.Mesh`` BVH over the current vertex positions
(refitted, not rebuilt, when only positions change), the rays of the beams on the device, and
turns one trace into vertex forces (pN), face and vertex tractions (Pa, outward positive), the
net force and torque, and the bookkeeping of the light (momentum in/out, untraced power). With
``optics.normals = "smooth"`` (the default) the rays meet the smooth surface through the vertices:
kernels recompute the unit vertex normals and the shell the hits are sought on for every traced
shape (docs/physics.md §4); ``first_hits`` stays on the flat faces.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import warp as wp
from scipy.spatial import ConvexHull, QhullError

from .beams import RaySet, rays_of_beams
from .geometry import edge_topology, face_normals_areas, mean_edge_length_um, vertex_normals_areas, volume_centroid_um
from .kernels import optics as kern
from .launches import launch
from .runtime import init_warp

PN_PER_MW = kern.PN_PER_MW
#: the normal an interface event sees: interpolated from vertex normals, or the flat face's
NORMALS = ("smooth", "flat")
#: cells along a cube-map edge of the table of faces seen from the centre (the convex walk's start):
#: rebuilt each trace by one BVH query a cell; 16 (1 536 queries) against 32 took a trace of
#: 2 × 2 500 rays at level 3 from 23 to 18 ms, the same or less at levels 4–5 and 2 × 20 000 to
#: 2 × 100 000 rays, the same hits (bit-identical forces)
RADIAL_CUBE = 16
#: the walk is certified against pockets (kernels/optics.py, WALK_POCKETS) while at most this
#: share of the faces lies off the convex hull; beyond it every hit is a BVH query. Measured at
#: 2 × 20 000 rays, level 4, one core: 15 % off (the paper's cell stretched at D = 5.07 µm)
#: 111 ms against the BVH's 183 ms; 58 % off (the biconcave rest shape) 208 ms against 191 ms
POCKET_FACES_LIMIT = 0.5
#: ... and while the trace has at least this many rays per vertex: the hull (Qhull, each trace)
#: costs 4–7 µs a vertex, the walk saves 2.5–4 µs a ray. Measured (pockets / BVH, one core, a
#: stretched cell dimpled at its poles; rays a vertex in brackets): level 4 with 2 × 1 250 rays
#: (1.0) 23 / 19 ms, 2 × 2 000 (1.6) 25 / 26 ms, 2 × 2 500 (2.0) 28 / 32 ms, 2 × 20 000 (15.6)
#: 93 / 185 ms; level 5 with 2 × 10 000 (2.0) 172 / 192 ms, 2 × 20 000 (3.9) 160 / 225 ms;
#: level 6 with 2 × 20 000 (1.0) 482 / 288 ms, 2 × 40 000 (2.0) 634 / 545 ms (its hull alone
#: 305 ms; by these rates the walk pays there from about 3 rays a vertex)
POCKET_RAYS_PER_VERTEX = 1.5


@dataclass(frozen=True)
class OpticalForces:
    """One trace of all rays on one shape."""

    vertex_force_pN: np.ndarray  # (V, 3)
    face_force_pN: np.ndarray  # (F, 3)
    face_traction_Pa: np.ndarray  # (F,) outward normal traction = F·n / area
    vertex_traction_Pa: np.ndarray  # (V,) vertex force · vertex normal / vertex area
    net_force_pN: np.ndarray  # (3,)
    net_torque_pN_um: np.ndarray  # (3,) about the volume centroid
    momentum_in_pN: np.ndarray  # (3,) Σ n1 P d / c of the rays sent
    momentum_out_pN: np.ndarray  # (3,) carried away by escaped and untraced branches
    untraced_power_fraction: float
    rays_traced: int
    interface_events: int
    wall_time_s: float
    ray_force_pN: np.ndarray  # (N, 3) force each ray exerted, all its branches together


class OpticalTracer:
    """Ray tracer of ``beams`` through a closed mesh with outside index ``n_medium`` and inside
    index ``n_cell``. ``trace(vertices_um)`` retraces on a moved shape with the same faces."""

    def __init__(self, vertices_um, faces, beams, n_medium: float, n_cell: float, optics, device: str = "cpu"):
        self.device = init_warp(device)
        self.faces = np.ascontiguousarray(faces, dtype=np.int32)
        self.beams = tuple(beams)
        self.n_medium, self.n_cell = float(n_medium), float(n_cell)
        self.max_events = int(optics.max_events)
        self.min_power_fraction = float(optics.min_power_fraction)
        if optics.normals not in NORMALS:
            raise ValueError(f"optics.normals must be one of {', '.join(NORMALS)}, not {optics.normals!r}")
        self.normals = optics.normals
        v = np.asarray(vertices_um, dtype=np.float64)
        self._points = wp.array(v.astype(np.float32), dtype=wp.vec3, device=self.device)
        self._indices = wp.array(self.faces.ravel(), dtype=wp.int32, device=self.device)
        start, corners = vertex_corners(self.faces, len(v))
        self._corner_start = wp.array(start, dtype=wp.int32, device=self.device)
        self._corners = wp.array(corners, dtype=wp.int32, device=self.device)
        self._vertex_normal = wp.zeros(len(v), dtype=wp.vec3, device=self.device)
        # smooth: the hits are sought on a shell enclosing the smooth surface (kernels/optics.py)
        self._shell = wp.zeros(len(v), dtype=wp.vec3, device=self.device) if self.normals == "smooth" else self._points
        self._update_shell()
        self._mesh = wp.Mesh(points=self._shell, indices=self._indices)
        self._flat_mesh = None if self.normals == "smooth" else self._mesh
        self._vertex_force = wp.zeros(len(v), dtype=wp.vec3, device=self.device)
        self._face_force = wp.zeros(len(self.faces), dtype=wp.vec3, device=self.device)
        try:
            self._edges, self._opposite = edge_topology(self.faces)  # the faces never change
        except ValueError:
            self._edges = self._opposite = None  # not closed: never convex
        self._neighbours = wp.array(face_neighbours(self.faces).ravel(), dtype=wp.int32, device=self.device)
        self._face_keys = triangle_keys(self.faces, len(v))
        self._hull_face = wp.zeros(len(self.faces), dtype=wp.int32, device=self.device)
        self._pocket_face = wp.zeros(1, dtype=wp.int32, device=self.device)
        self._pocket_indices = self._pocket_mesh = None
        #: how the last trace found its hits: "convex" (the walk), "pockets" (the walk, certified
        #: against the pockets of a mesh convex but for them) or "bvh" (BVH queries)
        self.walk = "bvh"
        #: faces of the last traced shell off its convex hull (the pockets' walls)
        self.pocket_faces = 0
        self._radial = wp.zeros(6 * RADIAL_CUBE**2, dtype=wp.int32, device=self.device)
        self.offset_um = 1e-4 * mean_edge_length_um(v, self.faces)
        self._rays: RaySet | None = None
        self._ray_reach_um = 0.0
        self._set_rays(v)

    def _update_shell(self) -> None:
        """Vertex normals and the shell's points on the current vertices (smooth normals only)."""
        if self.normals != "smooth":
            return
        args = [self._points, self._indices, self._corner_start, self._corners]
        launch(kern.vertex_normals, len(self._points), args, self.device, outputs=[self._vertex_normal])
        launch(kern.outer_points, len(self._points), [*args, self._vertex_normal], self.device,
               outputs=[self._shell])

    def set_beams(self, beams) -> None:
        """New beam parameters (a timeline step): the rays are regenerated on the next trace."""
        self.beams = tuple(beams)
        self._rays = None

    def _set_rays(self, v: np.ndarray) -> None:
        center = v.mean(axis=0)
        # start rays well outside: room for the shape to grow to twice its size before regenerating
        self._ray_reach_um = 2.0 * _reach(v, center)
        self._ray_center = center
        self.use_rays(rays_of_beams(self.beams, self.n_medium, center, self._ray_reach_um))
        self._from_beams = True

    def use_rays(self, rays: RaySet) -> None:
        """Trace exactly these rays from now on (single-ray studies; beams are not consulted
        again until :meth:`set_beams`). Origins must lie outside the cell."""
        self._rays = rays
        self._from_beams = False
        n = len(rays)
        dev = self.device
        self._ray_origin = wp.array(rays.origins_um.astype(np.float32), dtype=wp.vec3, device=dev)
        self._ray_dir = wp.array(rays.directions.astype(np.float32), dtype=wp.vec3, device=dev)
        self._ray_efield = wp.array(rays.efields.astype(np.float32), dtype=wp.vec3, device=dev)
        self._ray_power = wp.array(rays.power_mW.astype(np.float32), dtype=wp.float32, device=dev)
        self._ray_force = wp.zeros(n, dtype=wp.vec3, device=dev)
        self._ray_torque = wp.zeros(n, dtype=wp.vec3, device=dev)
        self._ray_out = wp.zeros(n, dtype=wp.vec3, device=dev)
        self._ray_dropped = wp.zeros(n, dtype=wp.float32, device=dev)
        self._ray_events = wp.zeros(n, dtype=wp.int32, device=dev)
        self._max_t_um = float(4.0 * (np.abs(rays.origins_um).max() + 1.0)) if n else 1.0
        self._power_in_mW = float(rays.power_mW.sum())
        self._momentum_in_pN = PN_PER_MW * self.n_medium * (rays.power_mW[:, None] * rays.directions).sum(axis=0)

    @property
    def rays(self) -> RaySet:
        return self._rays

    def _is_convex(self, v: np.ndarray, tol_rel: float = 1e-9) -> bool:
        """``geometry.is_convex`` on the edge topology kept from the constructor: across each edge
        (a, b) of face (a, b, c) the far vertex d of the neighbour (b, a, d) lies on the inner side
        of the face's plane."""
        if self._edges is None:
            return False
        a, b = v[self._edges[:, 0]], v[self._edges[:, 1]]
        c, d = v[self._opposite[:, 0]], v[self._opposite[:, 1]]
        n = np.cross(b - a, c - a)
        scale = np.linalg.norm(n, axis=1) * (np.abs(v).max() + 1e-300)
        return bool(np.all(np.einsum("ij,ij->i", n, d - a) <= tol_rel * scale))

    def _find_pockets(self, shell: np.ndarray) -> bool:
        """Mark the faces of the shell's convex hull (scipy's Qhull) and put the others, the walls of
        its pockets, in their own BVH (kernels/optics.py, WALK_POCKETS); False where the mesh is
        not closed, the hull is degenerate or the points are not finite, no face lies off it (a
        mesh convex to Qhull's precision but not to ``_is_convex``'s) or more than
        POCKET_FACES_LIMIT of the faces do."""
        if self._edges is None:
            return False
        try:
            simplices = ConvexHull(shell).simplices
        except (QhullError, ValueError):  # flat, or not finite: the BVH path, which any shape takes
            return False
        on_hull = np.isin(self._face_keys, triangle_keys(simplices, len(shell)))
        pockets = np.flatnonzero(~on_hull).astype(np.int32)
        self.pocket_faces = len(pockets)
        if not 0 < len(pockets) <= POCKET_FACES_LIMIT * len(self.faces):
            return False
        self._hull_face.assign(on_hull.astype(np.int32))
        self._pocket_face = wp.array(pockets, dtype=wp.int32, device=self.device)
        self._pocket_indices = wp.array(self.faces[pockets].ravel(), dtype=wp.int32, device=self.device)
        self._pocket_mesh = wp.Mesh(points=self._shell, indices=self._pocket_indices)
        return True

    def first_hits(self, origins_um, directions) -> tuple[np.ndarray, np.ndarray]:
        """Nearest face each ray hits on the current (flat) shape (−1: none) and the distance (µm)."""
        n = len(origins_um)
        dev = self.device
        face = wp.zeros(n, dtype=wp.int32, device=dev)
        dist = wp.zeros(n, dtype=wp.float32, device=dev)
        o = wp.array(np.asarray(origins_um, dtype=np.float32), dtype=wp.vec3, device=dev)
        d = wp.array(np.asarray(directions, dtype=np.float32), dtype=wp.vec3, device=dev)
        reach = float(4.0 * (np.abs(origins_um).max() + np.abs(self._points.numpy()).max() + 1.0))
        if self._flat_mesh is None:
            self._flat_mesh = wp.Mesh(points=self._points, indices=self._indices)
        else:
            self._flat_mesh.refit()
        launch(kern.first_hits, n, [self._flat_mesh.id, o, d, reach], dev, outputs=[face, dist])
        return face.numpy(), dist.numpy().astype(np.float64)

    def trace(self, vertices_um=None) -> OpticalForces:
        """Trace every ray on the shape ``vertices_um`` (default: the last one) and return the forces."""
        start = time.perf_counter()
        if vertices_um is not None:
            v = np.asarray(vertices_um, dtype=np.float64)
            self._points.assign(v.astype(np.float32))
            self._update_shell()
            self._mesh.refit()
        else:
            v = self._points.numpy().astype(np.float64)
        if self._rays is None or (self._from_beams and _reach(v, self._ray_center) > self._ray_reach_um):
            self._set_rays(v)
        self._vertex_force.zero_()
        self._face_force.zero_()
        volume_center = volume_centroid_um(v, self.faces)
        shell = v if self._shell is self._points else self._shell.numpy().astype(np.float64)
        convex = self._is_convex(shell)
        n = len(self._rays)
        self.pocket_faces = 0
        pockets = not convex and n >= POCKET_RAYS_PER_VERTEX * len(shell) and self._find_pockets(shell)
        self.walk = "convex" if convex else "pockets" if pockets else "bvh"
        walk = {"bvh": kern.WALK_BVH, "convex": kern.WALK_CONVEX, "pockets": kern.WALK_POCKETS}[self.walk]
        center = wp.vec3(*volume_center.astype(np.float32))
        r_um = np.linalg.norm(shell - volume_center, axis=1)
        r_mean_um, r_max_um = float(r_um.mean()), float(r_um.max() * (1.0 + 1e-5) + self.offset_um)
        smooth = self.normals == "smooth"
        if n and walk != kern.WALK_BVH:
            launch(kern.radial_faces, len(self._radial), [self._mesh.id, center, RADIAL_CUBE, self._max_t_um],
                   self.device, outputs=[self._radial])
        if n:
            launch(
                kern.trace_rays,
                n,
                [
                    self._mesh.id, self._indices, self._ray_origin, self._ray_dir, self._ray_efield,
                    self._ray_power, self.n_medium, self.n_cell, self.max_events, self.min_power_fraction,
                    self.offset_um, self._max_t_um, center, walk,
                    self._shell, self._neighbours, self._radial, RADIAL_CUBE, center, r_mean_um, r_max_um,
                    int(smooth), self._points, self._vertex_normal,
                    self._pocket_mesh.id if pockets else wp.uint64(0), self._pocket_face, self._hull_face,
                ],
                self.device,
                outputs=[
                    self._vertex_force, self._face_force, self._ray_force, self._ray_torque,
                    self._ray_out, self._ray_dropped, self._ray_events,
                ],
            )
        vf = self._vertex_force.numpy().astype(np.float64)
        ff = self._face_force.numpy().astype(np.float64)
        ray_force = self._ray_force.numpy().astype(np.float64)
        n_f, a_f = face_normals_areas(v, self.faces)
        n_v, a_v = vertex_normals_areas(v, self.faces)
        power_in = self._power_in_mW
        dropped = float(self._ray_dropped.numpy().sum(dtype=np.float64))
        wall = time.perf_counter() - start
        return OpticalForces(
            vertex_force_pN=vf,
            face_force_pN=ff,
            face_traction_Pa=np.einsum("ij,ij->i", ff, n_f) / a_f,
            vertex_traction_Pa=np.einsum("ij,ij->i", vf, n_v) / a_v,
            net_force_pN=ray_force.sum(axis=0),
            net_torque_pN_um=self._ray_torque.numpy().sum(axis=0, dtype=np.float64),
            momentum_in_pN=self._momentum_in_pN.copy(),
            momentum_out_pN=self._ray_out.numpy().sum(axis=0, dtype=np.float64),
            untraced_power_fraction=dropped / power_in if power_in > 0 else 0.0,
            rays_traced=n,
            interface_events=int(self._ray_events.numpy().sum(dtype=np.int64)),
            wall_time_s=wall,
            ray_force_pN=ray_force,
        )


def dark_forces(vertices_um: np.ndarray, faces: np.ndarray) -> OpticalForces:
    """The forces of no light on a shape: zeros, no ray traced."""
    nv, nf, z3 = len(vertices_um), len(faces), np.zeros(3)
    return OpticalForces(np.zeros((nv, 3)), np.zeros((nf, 3)), np.zeros(nf), np.zeros(nv), z3, z3, z3, z3, 0.0, 0, 0,
                         0.0, np.zeros((0, 3)))


def triangle_keys(triangles: np.ndarray, n_vertices: int) -> np.ndarray:
    """One int64 per triangle of vertex indices below ``n_vertices``, the same for any order of
    its three vertices (the key of its sorted triple)."""
    t = np.sort(np.asarray(triangles, dtype=np.int64), axis=1)
    n = np.int64(n_vertices)
    return (t[:, 0] * n + t[:, 1]) * n + t[:, 2]


def face_neighbours(faces: np.ndarray) -> np.ndarray:
    """(F, 3) int32: the face across edge (f_k, f_k+1) of each face f of a closed, consistently
    wound mesh (the face holding the reversed half-edge); −1 where the mesh has no such face."""
    faces = np.asarray(faces, dtype=np.int64)
    n = int(faces.max()) + 1 if len(faces) else 1
    src, dst = faces.ravel(), np.roll(faces, -1, axis=1).ravel()
    key = src * n + dst
    order = np.argsort(key)
    want = dst * n + src
    pos = np.clip(np.searchsorted(key[order], want), 0, len(key) - 1)
    found = key[order][pos] == want
    return np.where(found, order[pos] // 3, -1).reshape(-1, 3).astype(np.int32)


def vertex_corners(faces: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """The corners of each vertex as a compressed list: positions 3f + k in the flattened faces
    holding vertex i are ``corners[start[i]:start[i + 1]]`` (int32; the vertex-normal kernel's
    gather, no atomics)."""
    flat = np.asarray(faces, dtype=np.int64).ravel()
    order = np.argsort(flat, kind="stable")
    start = np.zeros(n_vertices + 1, dtype=np.int64)
    np.cumsum(np.bincount(flat, minlength=n_vertices), out=start[1:])
    return start.astype(np.int32), order.astype(np.int32)


def _reach(v: np.ndarray, center: np.ndarray) -> float:
    return float(np.linalg.norm(v - center, axis=1).max())
