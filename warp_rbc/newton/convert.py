"""A warp_rbc cell in a Newton model, and a Newton state back as warp_rbc measures and USD.

:func:`add_cell` puts a scene's cell (its rest mesh, a mass, the membrane's stiffnesses) into a
``newton.ModelBuilder`` as a cloth mesh; :func:`cell_vertices` and :func:`cell_measures` read a
Newton state as the cell's vertices and warp_rbc's summary measures (smooth-fit extents, volume,
area, deformation); :class:`CellUsdRecorder` writes the states as warp_rbc's ``cell.usdc``.

Units: µm, pN, s; mass in pN·s²/µm (10⁻⁶ kg), so Eh in µN/m is a stiffness in pN/µm, κ in pN·µm,
pressure in Pa = pN/µm².

Membrane mapping (docs/newton.md derives it). Newton's cloth triangle is a stable Neo-Hookean
membrane, Ψ = μ/2 (I_C − 2) + λ/2 (J − 1 − μ/λ)² per rest area with μ = ``tri_ke`` and
λ = ``tri_ka``; expanded to second order in the displacement gradient it is the linear membrane of
shear modulus μ and area modulus λ. warp_rbc's surface Young's modulus Eh and Poisson ratio ν give
μ = Eh/(2(1 + ν)) and K = Eh/(2(1 − ν)), so tri_ke = μ, tri_ka = K (ν = 0.5: Eh/3 and Eh).
Newton's hinge bending adds f = −ke |e| (θ − θ0) d_i per edge (θ the dihedral angle, rest θ0), an
energy ≈ ke |e| A (θ − θ0)² for the two faces of area A; on an equilateral mesh of edge a this is
(ke a³/4) ∫ (c1² + c2²) dA for curvatures c measured from the rest shape, which equals the
Helfrich energy κ/2 ∫ (c1 + c2)² dA up to the topological constant 4πκ when ke = 2κ/a³ (a the
mean edge). Limits: the hinge acts on changes of the dihedral angles (deviatoric changes of
curvature included), not on the mean curvature about per-vertex rest values as warp_rbc's
Jülicher term does, and scales with the mesh through a³; Newton's cloth has no volume constraint
(:class:`~warp_rbc.newton.medium.InteriorPressure` adds a pressure) and no membrane viscosity.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..geometry import mean_edge_length_um, surface_of_cell
from ..measures import area_um2, smooth_extents_um, volume_um3

WATER_DENSITY_PN_S2_PER_UM4 = 1.0e-9  # 1000 kg/m³ in pN·s²/µm per µm³


def membrane_stiffnesses(Eh_uN_per_m: float, poisson_ratio: float, bending_modulus_pN_um: float,
                         mean_edge_um: float) -> dict:
    """Newton cloth stiffnesses of a warp_rbc membrane (module docstring): ``tri_ke`` = μ =
    Eh/(2(1+ν)), ``tri_ka`` = K = Eh/(2(1−ν)) (pN/µm), ``edge_ke`` = 2κ/a³ (pN/µm²)."""
    eh, nu = float(Eh_uN_per_m), float(poisson_ratio)
    return {"tri_ke": eh / (2.0 * (1.0 + nu)), "tri_ka": eh / (2.0 * (1.0 - nu)),
            "edge_ke": 2.0 * float(bending_modulus_pN_um) / float(mean_edge_um) ** 3}


@dataclass(frozen=True)
class CellMap:
    """Where a cell lies in a Newton model: particles ``particle_start`` … + ``n_vertices`` (in
    mesh vertex order), triangles ``tri_start`` … + len(faces); ``faces`` (F, 3) in mesh vertex
    numbering, the rest shape, the total mass and the stiffnesses used."""

    particle_start: int
    tri_start: int
    faces: np.ndarray
    rest_vertices_um: np.ndarray
    mass_pN_s2_per_um: float
    stiffness: dict
    rest_volume_um3: float
    initial_diameter_um: float

    @property
    def n_vertices(self) -> int:
        return len(self.rest_vertices_um)

    @property
    def particles(self) -> np.ndarray:
        return np.arange(self.particle_start, self.particle_start + self.n_vertices, dtype=np.int32)

    @property
    def triangles(self) -> np.ndarray:
        """The faces in model particle numbering (for ``RadiationForce(triangles=…)``)."""
        return self.faces + self.particle_start


def add_cell(builder, scene, *, center_um=(0.0, 0.0, 0.0), mass_pN_s2_per_um: float | None = None,
             mass_scale: float = 1.0, membrane: bool = True, tri_kd: float = 0.0, edge_kd: float = 0.0,
             particle_radius_um: float | None = None, base_dir=None) -> CellMap:
    """Add the cell of ``scene`` (a :class:`warp_rbc.Scene`) to ``builder`` as a closed cloth mesh
    centred at ``center_um``. Mass: ``mass_pN_s2_per_um`` (default: the enclosed water's,
    10⁻⁹ pN·s²/µm⁴ × V) times ``mass_scale`` (a numerical mass, as warp_rbc's
    ``solver.mass_scale``), spread by area. ``membrane``: the stiffnesses of
    :func:`membrane_stiffnesses` (False: zero, a free surface). ``tri_kd``, ``edge_kd``: Newton's
    strain-rate damping. Particles get radius ``particle_radius_um`` (default a tenth of the mean
    edge, so that neighbours never touch)."""
    import warp as wp

    surface = surface_of_cell(scene.cell, base_dir=base_dir, source=scene.source)
    v, f = surface.vertices_um, surface.faces
    edge = mean_edge_length_um(v, f)
    vol = volume_um3(v, f)
    area = area_um2(v, f)
    mass = (WATER_DENSITY_PN_S2_PER_UM4 * vol if mass_pN_s2_per_um is None else float(mass_pN_s2_per_um)) * mass_scale
    m = scene.membrane
    k = membrane_stiffnesses(m.Eh_uN_per_m, m.poisson_ratio, m.bending_modulus_pN_um, edge) if membrane else \
        {"tri_ke": 0.0, "tri_ka": 0.0, "edge_ke": 0.0}
    start, tri_start = len(builder.particle_q), len(builder.tri_indices)
    builder.add_cloth_mesh(
        pos=wp.vec3(*(float(c) for c in center_um)), rot=wp.quat_identity(), scale=1.0, vel=wp.vec3(0.0, 0.0, 0.0),
        vertices=[wp.vec3(*p) for p in v.astype(np.float32)], indices=f.ravel().tolist(), density=mass / area,
        tri_ke=k["tri_ke"], tri_ka=k["tri_ka"], tri_kd=float(tri_kd), edge_ke=k["edge_ke"], edge_kd=float(edge_kd),
        tri_drag=0.0, tri_lift=0.0,
        particle_radius=0.1 * edge if particle_radius_um is None else float(particle_radius_um),
    )
    rest = v + np.asarray(center_um, dtype=np.float64)
    return CellMap(particle_start=start, tri_start=tri_start, faces=f.copy(), rest_vertices_um=rest,
                   mass_pN_s2_per_um=mass, stiffness=k, rest_volume_um3=vol,
                   initial_diameter_um=smooth_extents_um(rest)["major_axis_um"])


def add_rigid_cell(builder, scene, *, center_um=(0.0, 0.0, 0.0), density_pN_s2_per_um4: float = WATER_DENSITY_PN_S2_PER_UM4,
                   mass_scale: float = 1.0, base_dir=None) -> int:
    """Add the cell of ``scene`` as a free rigid body with its rest mesh as a ``GeoType.MESH``
    shape (a trapped cell treated as rigid), mass = density × volume × ``mass_scale``; returns the
    body index (for ``RadiationForce(model, beams, body=…)``)."""
    import newton
    import warp as wp

    surface = surface_of_cell(scene.cell, base_dir=base_dir, source=scene.source)
    body = builder.add_body(xform=wp.transform(wp.vec3(*(float(c) for c in center_um)), wp.quat_identity()),
                            label="cell")
    mesh = newton.Mesh(surface.vertices_um.astype(np.float32), surface.faces.ravel())
    builder.add_shape_mesh(body, mesh=mesh,
                           cfg=newton.ModelBuilder.ShapeConfig(density=float(density_pN_s2_per_um4) * mass_scale))
    return body


def cell_vertices(state, cell: CellMap) -> np.ndarray:
    """The cell's vertices (µm, float64, mesh order) in a Newton state."""
    q = state.particle_q.numpy()
    return q[cell.particle_start:cell.particle_start + cell.n_vertices].astype(np.float64)


def cell_measures(state_or_vertices, cell: CellMap) -> dict:
    """warp_rbc's shape measures of the cell in a Newton state (or its (V, 3) vertices): the
    smooth-fit extents of :func:`warp_rbc.measures.smooth_extents_um` (``major_axis_um`` along x,
    ``minor_axis_um``, ``z_extent_um``, raw vertex extents), ``volume_um3``, ``area_um2``, their
    changes, ``deformation_percent`` (major axis over the rest diameter, as summary.json), the
    volume centroid ``centroid_um`` and ``finite`` (no NaN)."""
    from ..geometry import volume_centroid_um

    x = state_or_vertices if isinstance(state_or_vertices, np.ndarray) else cell_vertices(state_or_vertices, cell)
    finite = bool(np.all(np.isfinite(x)))
    if not finite:
        return {"finite": False}
    out = smooth_extents_um(x)
    vol, area = volume_um3(x, cell.faces), area_um2(x, cell.faces)
    rest_area = area_um2(cell.rest_vertices_um, cell.faces)
    out.update({
        "volume_um3": vol, "volume_change_rel": vol / cell.rest_volume_um3 - 1.0,
        "area_um2": area, "area_change_rel": area / rest_area - 1.0,
        "initial_diameter_um": cell.initial_diameter_um,
        "deformation_percent": 100.0 * (out["major_axis_um"] / cell.initial_diameter_um - 1.0),
        "centroid_um": volume_centroid_um(x, cell.faces).tolist(), "finite": True,
    })
    return out


class CellUsdRecorder:
    """warp_rbc's USD animation (``cell.usdc`` layout of :mod:`warp_rbc.usd_export`) of a cell in
    Newton states: ``add(state, time_s, traction_Pa=None)`` per frame (time code = t × 24 ×
    ``slow_motion``), ``save()`` writes atomically. ``beams``: drawn as warp_rbc draws them."""

    def __init__(self, path, cell: CellMap, beams=(), scene=None, slow_motion: float = 1.0):
        from .. import __version__
        from ..usd_export import UsdRecorder

        self.cell = cell
        self.codes_per_s = 24.0 * float(slow_motion)
        self.recorder = UsdRecorder(Path(path), cell.faces, beams=beams, scene_dict=scene,
                                    version=__version__, time_codes_per_second=24.0, frames_per_second=24.0)

    def add(self, state_or_vertices, time_s: float, traction_Pa=None, beams=None) -> None:
        x = state_or_vertices if isinstance(state_or_vertices, np.ndarray) else cell_vertices(state_or_vertices,
                                                                                                self.cell)
        self.recorder.add_frame(float(time_s) * self.codes_per_s, x, traction_Pa=traction_Pa, beams=beams)

    def save(self) -> Path:
        return self.recorder.save()
