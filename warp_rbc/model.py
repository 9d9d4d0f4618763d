"""Model (immutable: rest mesh, topology, materials, constraint sets, lumped mass and drag) and
State (mutable: positions, velocities, forces, time) of the membrane, after Warp's simulator
lineage (docs/architecture.md): force terms add into ``state.f``, a solver only integrates.

Units: µm, pN, s; mass in pN·s²/µm, drag in pN·s/µm.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import warp as wp

from .geometry import (Surface, axis_pole_vertices, edge_topology, face_normals_areas, mean_edge_length_um,
                       signed_volume_um3, surface_of_cell, vertex_normals_areas, volume_centroid_um)
from .runtime import init_warp
from .scene import ConstraintsSpec, LoadSpec, MembraneSpec, Scene, VolumeSpec

#: name → (Warp scalar, vec3, mat22, NumPy dtype)
PRECISIONS = {
    "float32": (wp.float32, wp.vec3f, wp.mat22f, np.float32),
    "float64": (wp.float64, wp.vec3d, wp.mat22d, np.float64),
}

#: density of the enclosed fluid, 1000 kg/m³ in pN·s²/µm⁴ (1 pN·s²/µm = 1e-6 kg)
FLUID_DENSITY_PN_S2_PER_UM4 = 1.0e-9


def lame_moduli(Eh_uN_per_m: float, poisson_ratio: float) -> tuple[float, float]:
    """2D Lamé moduli (pN/µm) of a membrane of 2D Young's modulus Eh and Poisson ratio ν:
    μ = Eh/(2(1+ν)), λ = Eh·ν/(1−ν²) (plane stress, docs/physics.md §5)."""
    return Eh_uN_per_m / (2.0 * (1.0 + poisson_ratio)), Eh_uN_per_m * poisson_ratio / (1.0 - poisson_ratio ** 2)


@dataclass(frozen=True, eq=False)
class ModelArrays:
    """The Model's Warp arrays, the copies the kernels read (precision: the Model's ``scalar`` and
    ``vec3``). V vertices, F faces, E edges."""

    rest_vertices_um: wp.array
    """(V,) vec3 — rest positions (µm)."""
    faces: wp.array
    """(F,) vec3i — vertex indices of each triangle, counter-clockwise seen from outside."""
    edges: wp.array
    """(E,) vec2i — the two vertices of each edge."""
    edge_opposite: wp.array
    """(E,) vec2i — the vertex opposite each edge in its two triangles."""
    face_e1: wp.array
    """(F,) vec3 — rest in-plane unit vector along the first edge."""
    face_e2: wp.array
    """(F,) vec3 — rest in-plane unit vector n × e1."""
    face_dm_inv: wp.array
    """(F,) mat22 — inverse of the rest edge matrix Dm = [e·(x1−x0), e·(x2−x0)] (1/µm)."""
    face_area0_um2: wp.array
    """(F,) scalar — rest triangle areas (µm²)."""
    face_rest_normal: wp.array
    """(F,) vec3 — rest unit normals (outward)."""
    mass: wp.array
    """(V,) scalar — lumped mass (pN·s²/µm)."""
    inv_mass: wp.array
    """(V,) scalar — 1/mass (µm/(pN·s²))."""
    drag: wp.array
    """(V,) scalar — local drag γ_i (pN·s/µm)."""
    inv_drag: wp.array
    """(V,) scalar — 1/γ_i, 0 where γ_i = 0 (µm/(pN·s))."""
    damping_rate_per_s: wp.array
    """(V,) scalar — γ_i/m_i (1/s)."""
    pole_indices: wp.array
    """(6,) int32 — the pole vertices, order +x, −x, +y, −y, +z, −z."""
    pole_axes: wp.array
    """(6,) vec3 — the axis each pole slides on."""


@dataclass(frozen=True, eq=False)
class Model:
    """Everything about the membrane that does not change during a run, built once by
    :meth:`from_scene` (the only reader of the scene's specs) or :meth:`build`.

    NumPy fields (float64 on the host) sit beside ``arrays``, their Warp copies under the same
    names. ``mass`` is the enclosed fluid's mass lumped to the vertices by area; ``drag`` a local
    (free-draining) viscous drag, γ_i = 3(η_medium + η_cytosol)·A_i/(2R), which gives a rigid
    sphere of radius R the Stokes drag 6π(η_medium + η_cytosol)R (docs/physics.md §6).
    """

    device: Any
    """The Warp device the arrays live on."""
    precision: str
    """"float64" or "float32": the kernels' scalar type."""
    surface: Surface
    """The rest mesh (µm)."""
    membrane: MembraneSpec
    volume: VolumeSpec
    constraints: ConstraintsSpec
    loads: tuple[LoadSpec, ...]
    medium_viscosity_mPa_s: float
    cell_viscosity_mPa_s: float
    center_um: np.ndarray
    """(3,) volume centroid of the rest shape (µm): the poles' and loads' centre."""
    edges: np.ndarray
    """(E, 2) int — the two vertices of each edge."""
    edge_opposite: np.ndarray
    """(E, 2) int — the vertex opposite each edge in its two triangles."""
    face_area0_um2: np.ndarray
    """(F,) rest triangle areas (µm²)."""
    vertex_area0_um2: np.ndarray
    """(V,) rest vertex areas, a third of the adjacent triangles' (µm²)."""
    mass: np.ndarray
    """(V,) lumped mass (pN·s²/µm)."""
    drag: np.ndarray
    """(V,) local drag γ_i (pN·s/µm)."""
    volume0_um3: float
    """Rest enclosed volume (µm³)."""
    area0_um2: float
    """Rest surface area (µm²)."""
    mean_edge_um: float
    """Mean rest edge length (µm): the length scale of the residual and finite differences."""
    equivalent_radius_um: float
    """R = √(A0/4π) (µm)."""
    pole_indices: np.ndarray
    """(6,) the pole vertices, order +x, −x, +y, −y, +z, −z."""
    pole_axes: np.ndarray
    """(6, 3) the axis each pole slides on."""
    pole_max_angle_rad: float
    """The largest angle between a pole vertex and its axis, seen from the centre (rad)."""
    arrays: ModelArrays
    """The Warp copies."""

    # ---- sizes and types
    @property
    def n_vertices(self) -> int:
        return self.surface.n_vertices

    @property
    def n_faces(self) -> int:
        return self.surface.n_faces

    @property
    def n_edges(self) -> int:
        return len(self.edges)

    @property
    def scalar(self):
        return PRECISIONS[self.precision][0]

    @property
    def vec3(self):
        return PRECISIONS[self.precision][1]

    @property
    def np_dtype(self):
        return PRECISIONS[self.precision][3]

    @property
    def rest_vertices_um(self) -> np.ndarray:
        """(V, 3) rest positions (µm)."""
        return self.surface.vertices_um

    @property
    def faces(self) -> np.ndarray:
        """(F, 3) int32 vertex indices of each triangle."""
        return self.surface.faces

    @property
    def lame_uN_per_m(self) -> tuple[float, float]:
        return lame_moduli(self.membrane.Eh_uN_per_m, self.membrane.poisson_ratio)

    def vec(self, value) -> Any:
        """A vec3 of the model's precision."""
        return self.vec3(*[float(c) for c in value])

    def s(self, value: float) -> Any:
        """A scalar of the model's precision."""
        return self.scalar(float(value))

    def state(self, positions_um: np.ndarray | None = None) -> "State":
        """A new State at rest on ``positions_um`` (default: the rest shape)."""
        return State(self, positions_um)

    # ---- construction
    @classmethod
    def from_scene(cls, scene: Scene, device: str = "cpu", base_dir: Path | None = None,
                   precision: str = "float64") -> "Model":
        surface = surface_of_cell(scene.cell, base_dir=base_dir, source=scene.source)
        return cls.build(surface, scene.membrane, scene.volume, scene.constraints, scene.loads,
                         medium_viscosity_mPa_s=scene.medium.viscosity_mPa_s,
                         cell_viscosity_mPa_s=scene.cell.viscosity_mPa_s, device=device, precision=precision)

    @classmethod
    def build(cls, surface: Surface, membrane: MembraneSpec, volume: VolumeSpec | None = None,
              constraints: ConstraintsSpec | None = None, loads: tuple[LoadSpec, ...] = (), *,
              medium_viscosity_mPa_s: float = 1.0, cell_viscosity_mPa_s: float = 6.0, device: str = "cpu",
              precision: str = "float64", center_um=None) -> "Model":
        if precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}")
        dev = init_warp(str(device))
        volume = volume or VolumeSpec(mode="free")
        constraints = constraints or ConstraintsSpec(mode="free")
        scalar, vec3, mat22, npdt = PRECISIONS[precision]
        X = np.asarray(surface.vertices_um, dtype=np.float64)
        faces = np.asarray(surface.faces, dtype=np.int32)
        edges, opposite = edge_topology(faces)
        n_f, a_f = face_normals_areas(X, faces)
        _, a_v = vertex_normals_areas(X, faces)
        volume0 = signed_volume_um3(X, faces)
        area0 = float(a_f.sum())
        radius = float(np.sqrt(area0 / (4.0 * np.pi)))
        center = np.asarray(center_um if center_um is not None else volume_centroid_um(X, faces), dtype=np.float64)

        # rest in-plane frames: e1 along the first edge, e2 = n × e1; Dm = [e·(x1−x0), e·(x2−x0)]
        p0, p1, p2 = X[faces[:, 0]], X[faces[:, 1]], X[faces[:, 2]]
        d1, d2 = p1 - p0, p2 - p0
        e1 = d1 / np.linalg.norm(d1, axis=1)[:, None]
        e2 = np.cross(n_f, e1)
        dm = np.empty((len(faces), 2, 2))
        dm[:, 0, 0] = np.einsum("ij,ij->i", e1, d1)
        dm[:, 0, 1] = np.einsum("ij,ij->i", e1, d2)
        dm[:, 1, 0] = np.einsum("ij,ij->i", e2, d1)
        dm[:, 1, 1] = np.einsum("ij,ij->i", e2, d2)
        dm_inv = np.linalg.inv(dm)

        eta = (medium_viscosity_mPa_s + cell_viscosity_mPa_s) * 1.0e-3  # pN·s/µm²
        mass = FLUID_DENSITY_PN_S2_PER_UM4 * volume0 * a_v / area0
        drag = 1.5 * eta * a_v / radius
        if eta <= 0:
            drag = np.full_like(a_v, 0.0)

        poles, worst = axis_pole_vertices(X, center)
        axes = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float64)

        def arr(a, dtype):
            return wp.array(np.ascontiguousarray(a, dtype=npdt if dtype is not wp.int32 else np.int32),
                            dtype=dtype, device=dev)

        inv_drag = np.where(drag > 0, 1.0 / np.where(drag > 0, drag, 1.0), 0.0)
        arrays = ModelArrays(
            rest_vertices_um=arr(X, vec3),
            faces=wp.array(faces, dtype=wp.vec3i, device=dev),
            edges=wp.array(edges, dtype=wp.vec2i, device=dev),
            edge_opposite=wp.array(opposite, dtype=wp.vec2i, device=dev),
            face_e1=arr(e1, vec3),
            face_e2=arr(e2, vec3),
            face_dm_inv=arr(dm_inv, mat22),
            face_area0_um2=arr(a_f, scalar),
            face_rest_normal=arr(n_f, vec3),
            mass=arr(mass, scalar),
            inv_mass=arr(1.0 / mass, scalar),
            drag=arr(drag, scalar),
            inv_drag=arr(inv_drag, scalar),
            damping_rate_per_s=arr(drag / mass, scalar),
            pole_indices=wp.array(poles, dtype=wp.int32, device=dev),
            pole_axes=arr(axes, vec3),
        )
        return cls(device=dev, precision=precision, surface=Surface(X, faces), membrane=membrane, volume=volume,
                   constraints=constraints, loads=tuple(loads), medium_viscosity_mPa_s=medium_viscosity_mPa_s,
                   cell_viscosity_mPa_s=cell_viscosity_mPa_s, center_um=center, edges=edges,
                   edge_opposite=opposite, face_area0_um2=a_f, vertex_area0_um2=a_v, mass=mass, drag=drag,
                   volume0_um3=volume0, area0_um2=area0, mean_edge_um=mean_edge_length_um(X, faces),
                   equivalent_radius_um=radius, pole_indices=poles, pole_axes=axes, pole_max_angle_rad=worst,
                   arrays=arrays)


class State:
    """Positions ``x`` (µm), velocities ``v`` (µm/s), forces ``f`` (pN) as Warp arrays of the
    model's precision, plus ``time_s`` and ``step``; starts at rest on the rest shape."""

    def __init__(self, model: Model, positions_um: np.ndarray | None = None):
        self.model = model
        pos = model.rest_vertices_um if positions_um is None else np.asarray(positions_um, dtype=np.float64)
        #: (V,) vec3 positions (µm)
        self.x = wp.array(pos.astype(model.np_dtype), dtype=model.vec3, device=model.device)
        #: (V,) vec3 velocities (µm/s)
        self.v = wp.zeros(model.n_vertices, dtype=model.vec3, device=model.device)
        #: (V,) vec3 forces (pN), assembled anew each step
        self.f = wp.zeros(model.n_vertices, dtype=model.vec3, device=model.device)
        #: physical time (s; 0 for runs without physical time) and steps taken
        self.time_s = 0.0
        self.step = 0

    def vertices_um(self) -> np.ndarray:
        """Current positions (V, 3) float64 on the host (a copy)."""
        return self.x.numpy().astype(np.float64)

    def forces_pN(self) -> np.ndarray:
        return self.f.numpy().astype(np.float64)

    def set_positions(self, positions_um: np.ndarray) -> None:
        self.x.assign(np.asarray(positions_um, dtype=self.model.np_dtype))
