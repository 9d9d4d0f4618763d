"""The dual-beam fibre stretcher (Guck et al., Biophys. J. 81, 767 (2001)): a fibre's diverging
Gaussian output mapped onto the beam model's focus (warp_rbc.beams.fibre_beam) checked against
the Gaussian beam itself — the intensity profile and the wavefront on the plane of the cell and
on planes beside it — and scenes/optical_stretcher.toml built from the fibre parameters its
comments state; the traction on the swollen cell against Guck's σ0 cos^n θ."""

from pathlib import Path

import numpy as np
import pytest

from warp_rbc.beams import beam_rays, fibre_beam, gaussian_beam_at
from warp_rbc.scene import load_scene

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "scenes" / "optical_stretcher.toml"
N_MEDIUM = 1.335
# the scene's fibres (its comments): 785 nm, MFD 5.0 µm, 75 µm from the cell centre on either side,
# 200 mW each, the bundle covering 4.0 µm
WAVELENGTH_NM, MFD_UM, DISTANCE_UM = 785.0, 5.0, 75.0


def test_gaussian_beam_closed_forms():
    w0 = MFD_UM / 2
    z_r = np.pi * w0**2 * N_MEDIUM / (WAVELENGTH_NM * 1e-3)
    w, r, zr = gaussian_beam_at(z_r, MFD_UM, WAVELENGTH_NM, N_MEDIUM)
    assert zr == pytest.approx(z_r) and w == pytest.approx(np.sqrt(2) * w0) and r == pytest.approx(2 * z_r)
    # far field: w → z θ0 with θ0 = λ/(π n w0)
    w_far, _, _ = gaussian_beam_at(1e5, MFD_UM, WAVELENGTH_NM, N_MEDIUM)
    assert w_far / 1e5 == pytest.approx(WAVELENGTH_NM * 1e-3 / (np.pi * N_MEDIUM * w0), rel=1e-6)


def _on_plane(rays, z_plane):
    """Where the rays (beam along +z) cross the plane z = z_plane: radii (µm), slopes, powers."""
    t = (z_plane - rays.origins_um[:, 2]) / rays.directions[:, 2]
    p = rays.origins_um + t[:, None] * rays.directions
    rho = np.hypot(p[:, 0], p[:, 1])
    slope = np.hypot(rays.directions[:, 0], rays.directions[:, 1]) / rays.directions[:, 2]
    return rho, slope, rays.power_mW


@pytest.mark.parametrize("dz", [0.0, -5.0, 5.0])
def test_fibre_bundle_is_the_gaussian_beam_at_the_cell(dz):
    beam = fibre_beam((0.0, 0.0, -DISTANCE_UM), (0.0, 0.0, 1.0), DISTANCE_UM, MFD_UM, WAVELENGTH_NM, 100.0,
                      N_MEDIUM, rays=40000)
    rays = beam_rays(beam, N_MEDIUM, start_distance_um=200.0)
    z = DISTANCE_UM + dz
    w, radius, _ = gaussian_beam_at(z, MFD_UM, WAVELENGTH_NM, N_MEDIUM)
    rho, slope, power = _on_plane(rays, dz)
    # the profile: the mean square radius of exp(−2ρ²/w²) truncated at the bundle's edge c (the
    # edge sits at 2 w on the cell's plane and moves with the bundle's cone beside it),
    # ⟨ρ²⟩ = (w²/2)[1 − (1 + U)e^(−U)]/(1 − e^(−U)), U = 2c²/w²
    w_cell, r_cell, _ = gaussian_beam_at(DISTANCE_UM, MFD_UM, WAVELENGTH_NM, N_MEDIUM)
    c = 2.0 * w_cell * (r_cell + dz) / r_cell
    u = 2 * c**2 / w**2
    exact = 0.5 * w**2 * (1 - (1 + u) * np.exp(-u)) / (1 - np.exp(-u))
    measured = np.sum(power * rho**2) / power.sum()
    # the bundle's width grows as w/R = dw/dz of the beam: equal at first order in dz, the
    # second-order term ½ w'' dz² (w'' = w0/(z_R²(1 + z²/z_R²)^{3/2})) is the difference beside the plane
    w0 = MFD_UM / 2
    _, _, z_r = gaussian_beam_at(z, MFD_UM, WAVELENGTH_NM, N_MEDIUM)
    second = 0.5 * w0 / (z_r**2 * (1 + (z / z_r) ** 2) ** 1.5) * dz**2 / w
    assert np.sqrt(measured / exact) == pytest.approx(1.0, abs=1e-3 + 1.5 * second), (measured, exact)
    if dz == 0:
        # the wavefront: each ray is normal to the sphere of radius R(z), slope ρ/R
        assert np.allclose(slope, rho / radius, rtol=1e-9, atol=1e-12)
    assert power.sum() == pytest.approx(100.0 * (1 - np.exp(-8.0)))


def test_the_scene_is_built_from_its_fibres():
    scene = load_scene(SCENE, check_run=True)
    assert len(scene.beams) == 2
    for b, (z, d) in zip(scene.beams, ((-DISTANCE_UM, 1.0), (DISTANCE_UM, -1.0))):
        ref = fibre_beam((0.0, 0.0, z), (0.0, 0.0, d), DISTANCE_UM, MFD_UM, WAVELENGTH_NM, 200.0, N_MEDIUM,
                         rays=b.rays, polarization=b.polarization, cover_radius_um=4.0)
        assert b.focus_um == pytest.approx(ref.focus_um, abs=5e-3)
        assert b.NA == pytest.approx(ref.NA, rel=1e-4) and b.fill_factor == pytest.approx(ref.fill_factor, rel=1e-5)
        assert b.power_mW == pytest.approx(ref.power_mW, rel=1e-5)
        assert b.aperture_mapping == "tangent" and b.direction == ref.direction


def test_traction_on_the_swollen_cell_against_guck_cos_n():
    from scipy.optimize import curve_fit

    from warp_rbc.geometry import icosphere
    from warp_rbc.optics import OpticalTracer

    scene = load_scene(SCENE, check_run=True)
    surf = icosphere(scene.cell.radius_um, scene.cell.mesh_level)
    tracer = OpticalTracer(surf.vertices_um, surf.faces, scene.beams, scene.medium.refractive_index,
                           scene.cell.refractive_index, scene.optics)
    res = tracer.trace(surf.vertices_um)
    x, f = surf.vertices_um, surf.faces
    n_hat = x / np.linalg.norm(x, axis=1)[:, None]
    a_f = 0.5 * np.linalg.norm(np.cross(x[f[:, 1]] - x[f[:, 0]], x[f[:, 2]] - x[f[:, 0]]), axis=1)
    area = np.zeros(len(x))
    for k in range(3):
        np.add.at(area, f[:, k], a_f / 3)
    normal = np.einsum("ij,ij->i", res.vertex_force_pN, n_hat)
    theta = np.degrees(np.arccos(np.abs(n_hat[:, 2])))  # from the nearer pole: both beams alike
    edges = np.arange(0.0, 90.1, 7.5)
    mids = np.cos(np.radians(0.5 * (edges[:-1] + edges[1:])))
    band = np.array([normal[(theta >= lo) & (theta < hi)].sum() / area[(theta >= lo) & (theta < hi)].sum()
                     for lo, hi in zip(edges[:-1], edges[1:])])  # Pa (pN/µm²), area-weighted per band
    # the two beams balance: no net force (momentum flux of each: n·P/c = 0.51 nN)
    flux = scene.medium.refractive_index * scene.beams[0].power_mW * 1e-3 / 2.998e8 * 1e12
    assert np.linalg.norm(res.vertex_force_pN.sum(0)) < 1e-5 * flux
    # outward everywhere, strongest on the axis, an order smaller at the equator
    assert (band > 0).all() and band[0] > 10 * band[-1]
    (s0, n), _ = curve_fit(lambda c, s0, n: s0 * c**n, mids, band, p0=(band[0], 2.0))
    print(f"sigma0 = {s0:.3f} Pa, n = {n:.3f}")  # level 4, 2 × 20 000 rays: 1.095 Pa, 0.862 (flat faces 1.342, 1.131)
    # the integrated normal stress against the exact sphere (NumPy reference, the same rays; every
    # event's force radial there): measured 92.09 against 92.17 pN (flat faces: 98.48, +6.9 %)
    from reference_tracer import sphere_intersector, trace

    rays, log = tracer.rays, []
    trace(sphere_intersector((0, 0, 0), scene.cell.radius_um), rays.origins_um, rays.directions, rays.efields,
          rays.power_mW, scene.medium.refractive_index, scene.cell.refractive_index,
          max_events=scene.optics.max_events, events_log=log)
    exact = sum(np.einsum("ij,ij->i", fe, xe / np.linalg.norm(xe, axis=1)[:, None]).sum() for xe, fe in log)
    assert normal.sum() == pytest.approx(exact, rel=5e-3)


#: the dynamic run at level 3 with 2 × 5000 rays before the settling rule of the scene (a retrace
#: every 20 steps, shape tolerance 10⁻⁵): stalled after 10 560 steps, its extents over the last
#: 10 080 steps (169 checks) — z (along the beams) 7.9125 µm (7.906–7.917), x 6.6076, y 6.6392 µm
STALLED_MEAN_UM = {"z_extent_um": 7.9125, "major_axis_um": 6.6076, "minor_axis_um": 6.6392}


@pytest.mark.slow
def test_the_dynamic_stretch_settles_where_the_stalled_run_hovered():
    # the ray-sampled load moves the shape by ~0.02 µm from one trace to the next (rays refracted
    # by another facet): with a retrace every 20 steps the run hovered there without settling;
    # retraced only after 0.02 of an edge of motion and settled within 10⁻³ of the cell's size, it
    # converges — to the shape the stalled run hovered around, within that trace-to-trace noise
    from warp_rbc import Simulation

    # the stalled run was recorded on the flat faces and the midpoint aperture rings, so this check
    # runs there (the defaults, smooth surface and Gauss rings, settle in 1 200 steps at z 7.801 µm)
    scene = load_scene(SCENE, {"cell.mesh_level": 3, "beams.0.rays": 5000, "beams.1.rays": 5000, "output.usd": False,
                               "output.plots": False, "optics.normals": "flat", "beams.0.aperture_rule": "midpoint",
                               "beams.1.aperture_rule": "midpoint"}, check_run=True)
    s = Simulation(scene).run(quiet=True).summary
    assert s["converged"] and s["stopped"] == "converged", s["stopped"]
    assert abs(s["volume_change_rel"]) < 1e-6
    for key, mean in STALLED_MEAN_UM.items():
        assert s[key] == pytest.approx(mean, abs=0.02), key
    radius = scene.cell.radius_um
    # stretched along the beams, narrowed across them (strain of the diameter 2ρ)
    assert s["z_extent_um"] / (2 * radius) - 1 > 0.10 and s["major_axis_um"] / (2 * radius) - 1 < -0.06
