"""Closed triangle surfaces: the icosphere of a sphere scene, the natural biconcave cell, or any
mesh file, checked.

Every mesh the engine uses is closed (each edge shared by exactly two faces), manifold,
consistently wound with outward normals (positive enclosed volume). Lengths in µm.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from .errors import MeshError


@dataclass(frozen=True)
class Surface:
    """A closed triangle mesh: ``vertices_um`` (V, 3) float64, ``faces`` (F, 3) int32, outward winding."""

    vertices_um: np.ndarray
    faces: np.ndarray

    @property
    def n_vertices(self) -> int:
        return len(self.vertices_um)

    @property
    def n_faces(self) -> int:
        return len(self.faces)


def icosphere(radius_um: float, level: int) -> Surface:
    """trimesh's icosphere: 10·4^level + 2 vertices exactly on the sphere of ``radius_um``."""
    mesh = trimesh.creation.icosphere(subdivisions=level, radius=radius_um)
    return Surface(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int32))


#: Evans & Fung (1972): the mean shape of the normal human red cell (diameter µm, c0, c1, c2)
EVANS_FUNG_DIAMETER_UM = 7.82
EVANS_FUNG_COEFFICIENTS = (0.2072, 2.0026, -1.1228)


def evans_fung_profile(alpha: np.ndarray, diameter_um: float, coefficients) -> tuple[np.ndarray, np.ndarray]:
    """The meridian of the Evans–Fung surface, z(r) = ±(R0/2)√(1 − ρ²)(c0 + c1ρ² + c2ρ⁴), R0 = D/2,
    ρ = r/R0 (Evans & Fung, Microvasc. Res. 4, 335 (1972)), parametrized smoothly by α ∈ [0, π]
    with ρ = sin α: (r, z) = R0 (sin α, ½ cos α·(c0 + c1 sin²α + c2 sin⁴α)) in µm."""
    c0, c1, c2 = coefficients
    s2 = np.sin(alpha) ** 2
    r0 = 0.5 * diameter_um
    return r0 * np.sin(alpha), 0.5 * r0 * np.cos(alpha) * (c0 + c1 * s2 + c2 * s2 * s2)


def biconcave(diameter_um: float, coefficients, level: int, axis=(0.0, 0.0, 1.0)) -> Surface:
    """The Evans–Fung cell meshed from trimesh's icosphere: each vertex keeps its azimuth about the
    symmetry axis, and its polar angle θ goes to the point of the meridian at the same fraction
    θ/π of the meridian's arc length, so the rings of the icosphere are spread evenly along the
    profile (no slivers at the rim). Symmetry axis ``axis``; centred at the origin."""
    ico = trimesh.creation.icosphere(subdivisions=level, radius=1.0)
    u = np.asarray(ico.vertices, dtype=np.float64)
    theta = np.arccos(np.clip(u[:, 2], -1.0, 1.0))
    phi = np.arctan2(u[:, 1], u[:, 0])
    a = np.linspace(0.0, np.pi, 20001)
    r, z = evans_fung_profile(a, diameter_um, coefficients)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(r), np.diff(z)))])
    alpha = np.interp(theta / np.pi * s[-1], s, a)
    r, z = evans_fung_profile(alpha, diameter_um, coefficients)
    local = np.column_stack([r * np.cos(phi), r * np.sin(phi), z])
    return Surface(local @ _frame_to(axis).T, np.asarray(ico.faces, dtype=np.int32))


def _frame_to(axis) -> np.ndarray:
    """A rotation taking +z to the unit vector along ``axis`` (3×3)."""
    w = np.asarray(axis, dtype=np.float64)
    w = w / np.linalg.norm(w)
    helper = np.array([1.0, 0.0, 0.0]) if abs(w[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(helper, w)
    e1 /= np.linalg.norm(e1)
    return np.column_stack([e1, np.cross(w, e1), w])


def evans_fung_volume_area(diameter_um: float, coefficients) -> tuple[float, float]:
    """Volume (µm³) and area (µm²) of the exact Evans–Fung surface, by quadrature of its meridian
    (Pappus: V = ∫ π r² |dz|, A = ∫ 2π r ds)."""
    from scipy.integrate import quad

    def dr_dz(a):
        h = 1e-7
        r1, z1 = evans_fung_profile(np.array([a - h, a + h]), diameter_um, coefficients)
        return (r1[1] - r1[0]) / (2 * h), (z1[1] - z1[0]) / (2 * h)

    def vol(a):
        r, _ = evans_fung_profile(np.array([a]), diameter_um, coefficients)
        return np.pi * r[0] ** 2 * -dr_dz(a)[1]

    def area(a):
        r, _ = evans_fung_profile(np.array([a]), diameter_um, coefficients)
        dr, dz = dr_dz(a)
        return 2.0 * np.pi * r[0] * np.hypot(dr, dz)

    return (float(quad(vol, 0.0, np.pi, limit=200)[0]), float(quad(area, 0.0, np.pi, limit=200)[0]))


def load_mesh_file(path: str | Path, source: str | None = None, key: str = "cell.mesh_file") -> Surface:
    """Read an .obj/.stl/.ply surface in µm and check it (closed, manifold, outward)."""
    path = Path(path)
    where = source or str(path)
    if path.suffix.lower() not in (".obj", ".stl", ".ply"):
        raise MeshError(where, key, f"unsupported mesh format {path.suffix!r} ({path})", ".obj, .stl, .ply")
    if not path.exists():
        raise MeshError(where, key, f"cannot read mesh file {path}: file not found")
    if not path.is_file():
        raise MeshError(where, key, f"cannot read mesh file {path}: not a file", "a path to .obj, .stl or .ply")
    if path.suffix.lower() == ".stl":
        _check_stl(path, where, key)
    try:
        mesh = trimesh.load(str(path), force="mesh", process=True)
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise MeshError(where, key, f"cannot read mesh file {path}: {exc}") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise MeshError(where, key, f"{path} holds no triangles")
    surface = Surface(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int32))
    check_closed(surface, where, key, str(path))
    return surface


def _check_stl(path: Path, source: str, key: str) -> None:
    """An STL file is binary (80-byte header, uint32 count n, then exactly 50 bytes per triangle)
    or ASCII text beginning with ``solid``; anything else is refused before trimesh guesses."""
    size = path.stat().st_size
    with path.open("rb") as f:
        head = f.read(84)
    if len(head) == 84 and size == 84 + 50 * int.from_bytes(head[80:84], "little"):
        return
    try:
        text = path.read_bytes().decode("ascii")
    except UnicodeDecodeError:
        raise MeshError(source, key, f"cannot read mesh file {path}: not an STL file (binary data of {size} bytes "
                        "that is not 84 + 50 per triangle)", "a binary or ASCII STL file") from None
    if not text.lstrip().lower().startswith("solid"):
        raise MeshError(source, key, f"cannot read mesh file {path}: not an STL file (text that does not begin "
                        "with 'solid')", "a binary or ASCII STL file")


def check_closed(surface: Surface, source: str, key: str, name: str = "mesh") -> None:
    """Refuse open, non-manifold, inconsistently wound or inward-facing meshes with a clear message."""
    faces = surface.faces
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    undirected = np.sort(edges, axis=1)
    _, counts = np.unique(undirected, axis=0, return_counts=True)
    if np.any(counts == 1):
        raise MeshError(source, key, f"{name} is open: {int(np.sum(counts == 1))} boundary edges",
                        "a closed surface")
    if np.any(counts > 2):
        raise MeshError(source, key, f"{name} is non-manifold: {int(np.sum(counts > 2))} edges shared by more than two faces",
                        "a manifold surface")
    _, dcounts = np.unique(edges, axis=0, return_counts=True)
    if np.any(dcounts > 1):
        raise MeshError(source, key, f"{name} is inconsistently wound", "faces wound consistently")
    if signed_volume_um3(surface.vertices_um, faces) <= 0:
        raise MeshError(source, key, f"{name} faces inward (negative enclosed volume)", "outward-facing triangles")


def signed_volume_um3(vertices_um: np.ndarray, faces: np.ndarray) -> float:
    """Enclosed volume (µm³) by the divergence theorem, in float64: Σ v0·(v1×v2)/6."""
    v = np.asarray(vertices_um, dtype=np.float64)[faces]
    return float(np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6.0)


def volume_centroid_um(vertices_um: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Centroid (µm) of the enclosed solid: Σ V_t (p0+p1+p2)/4 / V over the tetrahedra on the origin
    (the vertex mean for a degenerate, zero-volume mesh)."""
    v = np.asarray(vertices_um, dtype=np.float64)
    p0, p1, p2 = v[faces[:, 0]], v[faces[:, 1]], v[faces[:, 2]]
    vt = np.einsum("ij,ij->i", p0, np.cross(p1, p2)) / 6.0
    total = vt.sum()
    if abs(total) < 1e-300:
        return v.mean(axis=0)
    return (vt[:, None] * (p0 + p1 + p2)).sum(axis=0) / (4.0 * total)


def face_normals_areas(vertices_um: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit outward face normals (F, 3) and face areas (F,) in µm²."""
    v = np.asarray(vertices_um, dtype=np.float64)[faces]
    n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    twice_area = np.linalg.norm(n, axis=1)
    return n / np.maximum(twice_area, 1e-300)[:, None], 0.5 * twice_area


def vertex_normals_areas(vertices_um: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Area-weighted unit vertex normals (V, 3) and barycentric vertex areas (V,) in µm² (a third
    of each adjacent face)."""
    n_f, a_f = face_normals_areas(vertices_um, faces)
    nv_count = len(vertices_um)
    corner = np.asarray(faces).ravel()
    weighted = np.repeat(n_f * a_f[:, None], 3, axis=0)
    nv = np.stack([np.bincount(corner, weights=weighted[:, c], minlength=nv_count) for c in range(3)], axis=1)
    av = np.bincount(corner, weights=np.repeat(a_f / 3.0, 3), minlength=nv_count)
    return nv / np.maximum(np.linalg.norm(nv, axis=1), 1e-300)[:, None], av


def mean_edge_length_um(vertices_um: np.ndarray, faces: np.ndarray) -> float:
    v = np.asarray(vertices_um, dtype=np.float64)
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    return float(np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1).mean())


def axis_pole_vertices(vertices_um: np.ndarray, center_um=(0.0, 0.0, 0.0)) -> tuple[np.ndarray, float]:
    """The six vertices nearest the points where ±x, ±y, ±z from ``center_um`` pierce the surface
    (docs/physics.md §2), in the order +x, −x, +y, −y, +z, −z, and the largest angle (rad) between a
    chosen vertex and its axis (0 on an icosphere of level ≥ 1)."""
    rel = np.asarray(vertices_um, dtype=np.float64) - np.asarray(center_um)
    unit = rel / np.linalg.norm(rel, axis=1)[:, None]
    idx, worst = [], 0.0
    for axis in np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float):
        c = unit @ axis
        i = int(np.argmax(c))
        idx.append(i)
        worst = max(worst, float(np.arccos(np.clip(c[i], -1, 1))))
    return np.array(idx, dtype=np.int32), worst


def is_convex(vertices_um: np.ndarray, faces: np.ndarray, tol_rel: float = 1e-9) -> bool:
    """True when every edge of the closed mesh is convex: across each edge (a, b) of face (a, b, c),
    the far vertex d of the neighbour (b, a, d) lies on the inner side of the face's plane (a closed,
    locally convex surface is convex)."""
    v = np.asarray(vertices_um, dtype=np.float64)
    try:
        edges, opposite = edge_topology(faces)
    except ValueError:
        return False
    a, b = v[edges[:, 0]], v[edges[:, 1]]
    c, d = v[opposite[:, 0]], v[opposite[:, 1]]
    n = np.cross(b - a, c - a)
    scale = np.linalg.norm(n, axis=1) * (np.abs(v).max() + 1e-300)
    return bool(np.all(np.einsum("ij,ij->i", n, d - a) <= tol_rel * scale))


def resolve_mesh_path(mesh_file: str | Path, base_dir: str | Path | None = None) -> Path:
    """A mesh file path relative to the scene file's folder ``base_dir`` (absolute paths as given)."""
    p = Path(mesh_file)
    return p if p.is_absolute() or base_dir is None else Path(base_dir) / p


def surface_of_cell(cell, base_dir: Path | None = None, source: str = "<scene>") -> Surface:
    """The rest surface a ``[cell]`` table describes (any object with ``shape``, ``radius_um``,
    ``diameter_um``, ``shape_coefficients``, ``axis``, ``mesh_level`` and ``mesh_file``: geometry
    knows no scene code)."""
    if cell.shape == "sphere":
        return icosphere(cell.radius_um, cell.mesh_level)
    if cell.shape == "biconcave":
        return biconcave(cell.diameter_um, cell.shape_coefficients, cell.mesh_level, cell.axis)
    return load_mesh_file(resolve_mesh_path(cell.mesh_file, base_dir), source=source, key="cell.mesh_file")


def edge_topology(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Edges of a closed, consistently wound mesh and their opposite vertices.

    Returns ``edges`` (E, 2) int32 ``(a, b)`` with a < b and ``opposite`` (E, 2) int32 ``(c, d)``
    such that (a, b, c) and (b, a, d) are faces of the mesh (with their winding)."""
    faces = np.asarray(faces, dtype=np.int64)
    src = faces.ravel()
    dst = np.roll(faces, -1, axis=1).ravel()
    opp = np.roll(faces, -2, axis=1).ravel()
    forward = src < dst
    a_f, b_f, c_f = src[forward], dst[forward], opp[forward]
    a_b, b_b, d_b = dst[~forward], src[~forward], opp[~forward]   # half-edge b→a seen from (a, b)
    n = int(faces.max()) + 1
    key_f = a_f * n + b_f
    key_b = a_b * n + b_b
    order_f = np.argsort(key_f)
    order_b = np.argsort(key_b)
    if len(order_f) != len(order_b) or not np.array_equal(key_f[order_f], key_b[order_b]):
        raise ValueError("mesh is not closed and consistently wound")
    edges = np.stack([a_f[order_f], b_f[order_f]], axis=1)
    opposite = np.stack([c_f[order_f], d_b[order_b]], axis=1)
    return edges.astype(np.int32), opposite.astype(np.int32)
