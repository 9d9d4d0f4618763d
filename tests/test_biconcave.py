"""The natural biconcave cell: the Evans–Fung surface meshed from the icosphere, and which shape
measure applies to it.

References: Evans & Fung, Microvasc. Res. 4, 335 (1972) — z = ±(R0/2)√(1−ρ²)(c0 + c1ρ² + c2ρ⁴),
D0 = 7.82 µm, c0 = 0.2072, c1 = 2.0026, c2 = −1.1228: volume 94.1 µm³, area 134.1 µm² (computed
here independently by Pappus' theorem on a dense meridian in NumPy); a mesh inscribed in a smooth
surface misses its volume and area at second order in the edge length (each level halves the edge).
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from warp_rbc import measures
from warp_rbc.geometry import (EVANS_FUNG_COEFFICIENTS, EVANS_FUNG_DIAMETER_UM, biconcave, check_closed,
                               evans_fung_volume_area, icosphere, signed_volume_um3)

D0, C = EVANS_FUNG_DIAMETER_UM, EVANS_FUNG_COEFFICIENTS


def _pappus_reference(n=400001):
    """Volume and area of the exact surface from the meridian z(r) in NumPy (trapezoids in α)."""
    a = np.linspace(0.0, np.pi, n)
    r0 = D0 / 2
    s2 = np.sin(a) ** 2
    r = r0 * np.sin(a)
    z = 0.5 * r0 * np.cos(a) * (C[0] + C[1] * s2 + C[2] * s2 ** 2)
    rm, dr, dz = 0.5 * (r[1:] + r[:-1]), np.diff(r), np.diff(z)
    return float(np.sum(np.pi * rm ** 2 * -dz)), float(np.sum(2 * np.pi * rm * np.hypot(dr, dz)))


def test_exact_surface_matches_the_published_volume_and_area():
    v, a = evans_fung_volume_area(D0, C)
    v_ref, a_ref = _pappus_reference()
    assert v == pytest.approx(v_ref, rel=1e-8) and a == pytest.approx(a_ref, rel=1e-8)
    assert v == pytest.approx(94.1, abs=0.05) and a == pytest.approx(134.1, abs=0.05)


def test_mesh_converges_to_the_surface_at_second_order():
    v_ref, a_ref = _pappus_reference()
    err_v, err_a = [], []
    for level in (3, 4, 5):
        s = biconcave(D0, C, level)
        check_closed(s, "<test>", "cell.shape")
        mesh = trimesh.Trimesh(s.vertices_um, s.faces, process=False)
        err_v.append(abs(signed_volume_um3(s.vertices_um, s.faces) / v_ref - 1))
        err_a.append(abs(mesh.area / a_ref - 1))
    order_v = np.log2(np.array(err_v[:-1]) / np.array(err_v[1:]))
    order_a = np.log2(np.array(err_a[:-1]) / np.array(err_a[1:]))
    assert np.all(np.abs(order_v - 2) < 0.1) and np.all(np.abs(order_a - 2) < 0.1), (order_v, order_a)
    assert err_v[-1] < 5e-3 and err_a[-1] < 5e-3  # level 5 within 0.5 %


def test_level_5_diameter_thickness_and_triangles():
    s = biconcave(D0, C, 5)
    ext = np.ptp(s.vertices_um, axis=0)
    # thickness: the maximum of 2z(ρ) on a fine grid of ρ
    rho = np.linspace(0, 1, 200001)
    thick = np.max(2 * 0.5 * (D0 / 2) * np.sqrt(1 - rho ** 2) * (C[0] + C[1] * rho ** 2 + C[2] * rho ** 4))
    assert ext[0] == pytest.approx(D0, rel=5e-3) and ext[1] == pytest.approx(D0, rel=5e-3)
    assert ext[2] == pytest.approx(thick, rel=5e-3) and thick == pytest.approx(2.57, abs=0.01)
    angles = np.degrees(trimesh.triangles.angles(trimesh.Trimesh(s.vertices_um, s.faces, process=False).triangles))
    assert angles.min() > 30 and angles.max() < 100  # no slivers at the rim


def test_symmetry_axis_is_a_rotation():
    a = biconcave(D0, C, 3)
    b = biconcave(D0, C, 3, axis=(1.0, 0.0, 0.0))
    # the disc's thickness now lies along x, its diameter in the y–z plane
    assert np.ptp(b.vertices_um[:, 0]) == pytest.approx(np.ptp(a.vertices_um[:, 2]), rel=1e-12)
    radial = np.hypot(b.vertices_um[:, 1], b.vertices_um[:, 2])
    assert radial.max() == pytest.approx(np.hypot(a.vertices_um[:, 0], a.vertices_um[:, 1]).max(), rel=1e-12)
    assert signed_volume_um3(b.vertices_um, b.faces) == pytest.approx(signed_volume_um3(a.vertices_um, a.faces),
                                                                      rel=1e-12)


def test_the_smooth_fit_is_refused_for_the_disc_and_kept_for_spheres():
    disc = biconcave(D0, C, 4)
    sphere = icosphere(3.554, 4)
    assert not measures.smooth_fit_applies(disc.vertices_um, disc.faces)
    assert measures.smooth_fit_applies(sphere.vertices_um, sphere.faces)
    stretched = sphere.vertices_um * np.array([1.5, 0.9, 0.8])  # the paper's largest stretches and more
    assert measures.smooth_fit_applies(stretched, sphere.faces)
    ext = measures.extents_um(disc.vertices_um, smooth=False)
    ref = disc.vertices_um.max(axis=0) - disc.vertices_um.min(axis=0)  # the vertex measure, in NumPy
    assert ext["extent_measure"] == "vertices"
    assert (ext["major_axis_um"], ext["minor_axis_um"], ext["z_extent_um"]) == tuple(ref)


def test_a_run_of_the_natural_cell_reports_vertex_measures_and_no_rest_deformation():
    # the summary of a load-free biconcave cell: the vertex extents (the smooth fit does not
    # apply), the Evans–Fung diameter and thickness, and the pull diameters along x
    import warnings

    from warp_rbc.scene import scene_from_dict
    from warp_rbc.simulation import Simulation

    scene = scene_from_dict({"cell": {"shape": "biconcave", "mesh_level": 3}, "solver": {"max_steps": 200},
                             "output": {"usd": False, "plots": False}})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = Simulation(scene)
        s = sim.run(quiet=True).summary
    rest = sim.model.rest_vertices_um
    assert s["extent_measure"] == "vertices" and s["fit_rms_um"] is None
    assert s["initial_diameter_um"] == np.ptp(rest[:, 0])  # the rest shape's own x extent
    assert abs(s["deformation_percent"]) < 1e-9  # no load: the rest shape stays (round-off only)
    assert s["axial_diameter_um"] == pytest.approx(D0, rel=2e-3)
    assert s["transverse_diameter_um"] == pytest.approx(D0, rel=2e-3)
    assert s["z_extent_um"] == pytest.approx(2.57, rel=5e-3)
