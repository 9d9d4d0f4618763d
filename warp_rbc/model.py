"""Model (immutable: rest mesh, topology, materials, constraint sets, lumped mass and drag) and
State (mutable: positions, velocities, forces, time) of the membrane, after Warp's simulator
lineage (DESIGN.md): force terms add into ``state.f``, a solver only integrates.

Units: µm, pN, s; mass in pN·s²/µm, drag in pN·s/µm.
"""

from __future__ import annotations

import weakref
from collections import Counter
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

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
    μ = Eh/(2(1+ν)), λ = Eh·ν/(1−ν²) (plane stress, PHYSICS.md §5)."""
    return Eh_uN_per_m / (2.0 * (1.0 + poisson_ratio)), Eh_uN_per_m * poisson_ratio / (1.0 - poisson_ratio ** 2)


@dataclass(frozen=True, eq=False)
class Model:
    """Everything about the membrane that does not change during a run.

    NumPy copies (float64) of the rest geometry sit beside the Warp arrays the kernels read.
    ``mass`` is the enclosed fluid's mass lumped to the vertices by area; ``drag`` a local
    (free-draining) viscous drag, γ_i = 3(η_medium + η_cytosol)·A_i/(2R), which gives a rigid
    sphere of radius R the Stokes drag 6π(η_medium + η_cytosol)R.
    """

    device: Any
    precision: str
    surface: Surface
    membrane: MembraneSpec
    volume: VolumeSpec
    constraints: ConstraintsSpec
    loads: tuple[LoadSpec, ...]
    medium_viscosity_mPa_s: float
    cell_viscosity_mPa_s: float
    center_um: np.ndarray
    edges_np: np.ndarray
    opposite_np: np.ndarray
    face_area0_np: np.ndarray
    vertex_area0_np: np.ndarray
    mass_np: np.ndarray
    drag_np: np.ndarray
    volume0_um3: float
    area0_um2: float
    mean_edge_um: float
    equivalent_radius_um: float
    pole_indices: np.ndarray
    pole_axes: np.ndarray
    pole_max_angle_rad: float
    warp: dict = field(repr=False)

    # ---- sizes and types
    @property
    def n_vertices(self) -> int:
        return self.surface.n_vertices

    @property
    def n_faces(self) -> int:
        return self.surface.n_faces

    @property
    def n_edges(self) -> int:
        return len(self.edges_np)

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
        return self.surface.vertices_um

    @property
    def faces_np(self) -> np.ndarray:
        return self.surface.faces

    @property
    def lame_uN_per_m(self) -> tuple[float, float]:
        return lame_moduli(self.membrane.Eh_uN_per_m, self.membrane.poisson_ratio)

    def __getattr__(self, name):  # Warp arrays: model.X, model.faces, model.inv_mass, ...
        arrays = self.__dict__.get("warp")
        if arrays is not None and name in arrays:
            return arrays[name]
        raise AttributeError(name)

    def vec(self, value) -> Any:
        """A vec3 of the model's precision."""
        return self.vec3(*[float(c) for c in value])

    def s(self, value: float) -> Any:
        """A scalar of the model's precision."""
        return self.scalar(float(value))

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
        arrays = {
            "X": arr(X, vec3),
            "faces": wp.array(faces, dtype=wp.vec3i, device=dev),
            "edges": wp.array(edges, dtype=wp.vec2i, device=dev),
            "opposite": wp.array(opposite, dtype=wp.vec2i, device=dev),
            "face_e1": arr(e1, vec3),
            "face_e2": arr(e2, vec3),
            "face_dm_inv": arr(dm_inv, mat22),
            "face_area0": arr(a_f, scalar),
            "face_rest_normal": arr(n_f, vec3),
            "mass": arr(mass, scalar),
            "inv_mass": arr(1.0 / mass, scalar),
            "drag": arr(drag, scalar),
            "inv_drag": arr(inv_drag, scalar),
            "damping_rate": arr(drag / mass, scalar),
            "pole_index_array": wp.array(poles, dtype=wp.int32, device=dev),
            "pole_axis_array": arr(axes, vec3),
        }
        return cls(device=dev, precision=precision, surface=Surface(X, faces), membrane=membrane, volume=volume,
                   constraints=constraints, loads=tuple(loads), medium_viscosity_mPa_s=medium_viscosity_mPa_s,
                   cell_viscosity_mPa_s=cell_viscosity_mPa_s, center_um=center, edges_np=edges,
                   opposite_np=opposite, face_area0_np=a_f, vertex_area0_np=a_v, mass_np=mass, drag_np=drag,
                   volume0_um3=volume0, area0_um2=area0, mean_edge_um=mean_edge_length_um(X, faces),
                   equivalent_radius_um=radius, pole_indices=poles, pole_axes=axes, pole_max_angle_rad=worst,
                   warp=arrays)


class State:
    """Positions ``x`` (µm), velocities ``v`` (µm/s), forces ``f`` (pN) as Warp arrays of the
    model's precision, plus ``time_s`` and ``step``; starts at rest on the rest shape."""

    def __init__(self, model: Model, positions_um: np.ndarray | None = None):
        self.model = model
        pos = model.rest_vertices_um if positions_um is None else np.asarray(positions_um, dtype=np.float64)
        self.x = wp.array(pos.astype(model.np_dtype), dtype=model.vec3, device=model.device)
        self.v = wp.zeros(model.n_vertices, dtype=model.vec3, device=model.device)
        self.f = wp.zeros(model.n_vertices, dtype=model.vec3, device=model.device)
        self.time_s = 0.0
        self.step = 0

    def vertices_um(self) -> np.ndarray:
        """Current positions (V, 3) float64 on the host (a copy)."""
        return self.x.numpy().astype(np.float64)

    def forces_pN(self) -> np.ndarray:
        return self.f.numpy().astype(np.float64)

    def set_positions(self, positions_um: np.ndarray) -> None:
        self.x.assign(np.asarray(positions_um, dtype=self.model.np_dtype))

    def clone(self) -> "State":
        other = State(self.model, self.vertices_um())
        other.v.assign(self.v)
        other.f.assign(self.f)
        other.time_s, other.step = self.time_s, self.step
        return other


def forces_of(state: "State", terms, positions_um: np.ndarray) -> np.ndarray:
    """(V, 3) forces (pN) of ``terms`` at ``positions_um``, evaluated on ``state`` (a scratch state:
    its positions and forces are overwritten)."""
    state.set_positions(positions_um)
    state.f.zero_()
    for t in terms:
        t.apply(state)
    return state.forces_pN()


def stiffness_times(state: "State", terms, positions_um: np.ndarray, du: np.ndarray) -> np.ndarray:
    """K·du (pN, (V, 3)), K = −∂f/∂x of ``terms`` at ``positions_um``, by central differences
    −(f(x + h du) − f(x − h du))/(2h) with h = 1e-6 of the mean edge (1e-3 in float32)."""
    m = state.model
    h = m.mean_edge_um * (1e-6 if m.precision == "float64" else 1e-3)
    plus, minus = forces_of(state, terms, positions_um + h * du), forces_of(state, terms, positions_um - h * du)
    return -(plus - minus) / (2.0 * h)


class Term:
    """A force term: ``apply(state)`` adds its forces (pN) into ``state.f``; ``energy(state)``
    returns its energy (pN·µm) or None for a non-conservative term. Subclasses implement
    ``_record(state)``: the list of callables (recorded Warp launches, scratch resets) that
    ``apply`` runs; it is built once per state and reused every step."""

    name = "term"

    def __init__(self, model: Model):
        self.model = model
        self._programs: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()

    def apply(self, state: State) -> None:
        program = self._programs.get(state)
        if program is None:
            program = self._programs[state] = self._record(state)
        for call in program:
            call()

    def _record(self, state: State) -> list[Callable[[], Any]]:  # pragma: no cover - abstract
        raise NotImplementedError

    def energy(self, state: State) -> float | None:
        return None

    def describe(self) -> dict:
        return {"name": self.name}


#: the active launch counters of :func:`counting_launches` (innermost last)
_LAUNCH_COUNTERS: list[Counter] = []


def kernel_name(kernel) -> str:
    """``<kernel file>.<kernel>``, e.g. ``bending.bending_edge_force``: the file names the term."""
    return f"{kernel.module.name.rsplit('.', 1)[-1]}.{kernel.key}"


def launch_cmd(kernel, dim: int, inputs: list, device) -> Callable[[], Any]:
    """A recorded Warp launch (replayed without re-resolving the arguments), as a callable.
    Recorded inside :func:`counting_launches` blocks, each replay is counted in each of them under
    :func:`kernel_name`."""
    cmd = wp.launch(kernel, dim=dim, inputs=inputs, device=device, record_cmd=True)
    if not _LAUNCH_COUNTERS:
        return cmd.launch
    counters, name, replay = tuple(_LAUNCH_COUNTERS), kernel_name(kernel), cmd.launch

    def counted():
        for counts in counters:  # nested blocks all count
            counts[name] += 1
        replay()

    return counted


@contextmanager
def counting_launches():
    """Count every Warp kernel launch in the block — direct ``wp.launch`` calls and replays of the
    launches recorded there by :func:`launch_cmd` — by :func:`kernel_name`; yields the Counter.
    (A program recorded inside the block keeps counting into it when replayed later.)"""
    counts: Counter = Counter()
    direct = wp.launch

    def launch(kernel, *args, **kwargs):
        if not kwargs.get("record_cmd", False):
            counts[kernel_name(kernel)] += 1
        return direct(kernel, *args, **kwargs)

    _LAUNCH_COUNTERS.append(counts)
    wp.launch = launch
    try:
        yield counts
    finally:
        wp.launch = direct
        _LAUNCH_COUNTERS.remove(counts)


def launches_by_term(counts: Counter) -> dict[str, int]:
    """Launches summed by kernel file (one file per term: ``bending``, ``elastic``, ``optics``…)."""
    out: Counter = Counter()
    for name, n in counts.items():
        out[name.split(".", 1)[0]] += n
    return dict(sorted(out.items()))
