"""The focused-Gaussian ray model (docs/physics.md §3) against its defining formulas."""

import numpy as np
import pytest

from warp_rbc.beams import aperture_grid, beam_frame, beam_rays, rays_of_beams
from warp_rbc.scene import BeamSpec

N1 = 1.335


def rays(**kw):
    return beam_rays(BeamSpec(**kw), N1, start_distance_um=20.0)


def test_power_sums_to_beam_power_and_polarization_halves():
    for pol in ("x", "y", "circular", "unpolarized"):
        r = rays(power_mW=89.0, polarization=pol, rays=5000)
        assert r.power_mW.sum() == pytest.approx(89.0, rel=1e-12)
        assert len(r) == (2 if pol in ("circular", "unpolarized") else 1) * len(aperture_grid(5000)[0])


def test_rays_pass_through_focus_and_start_outside():
    focus = np.array([1.0, -2.0, 0.5])
    r = beam_rays(BeamSpec(focus_um=tuple(focus), rays=3000), N1, start_distance_um=15.0)
    rel = focus - r.origins_um
    along = np.einsum("ij,ij->i", rel, r.directions)
    assert np.allclose(along, 15.0)
    assert np.allclose(rel - along[:, None] * r.directions, 0.0, atol=1e-12)  # the line meets the focus


@pytest.mark.parametrize("mapping", ["sine", "tangent"])
def test_aperture_mapping(mapping):
    # sine: sin θ = (r/R)·NA/n1 (Abbe); tangent: tan θ = (r/R)·tan θmax (Ashkin 1992)
    r = rays(NA=1.25, aperture_mapping=mapping, fill_factor="uniform", rays=4000)
    s = aperture_grid(4000)[0]
    theta = np.arccos(r.directions[:, 2])
    theta_max = np.arcsin(1.25 / N1)
    if mapping == "sine":
        assert np.allclose(np.sin(theta), s * 1.25 / N1)
    else:
        assert np.allclose(np.tan(theta), s * np.tan(theta_max))
    assert theta.max() < theta_max and theta.max() > 0.97 * theta_max


@pytest.mark.parametrize("fill", [0.5, 1.0, 2.0])
def test_gaussian_fill_weights(fill):
    # I ∝ exp(−2 r²/w0²), w0 = f·R: power-weighted mean of u = (r/R)² is ∫u e^{−au}du / ∫e^{−au}du,
    # a = 2/f². The midpoint rings' error falls as (rings)^−2; Gauss–Legendre on 20 rings is exact to
    # round-off (the integrands are entire: its error falls faster than any power)
    a = 2.0 / fill**2
    exact = (1.0 / a) - np.exp(-a) / (1.0 - np.exp(-a))
    errors = {}
    for rule in ("midpoint", "gauss"):
        for n in (5000, 20000):  # 20 and 40 rings
            r = rays(fill_factor=fill, rays=n, aperture_rule=rule)
            s = aperture_grid(n, rule=rule)[0]
            errors[rule, n] = abs(np.sum(r.power_mW * s**2) / r.power_mW.sum() - exact) / exact
    assert errors["midpoint", 20000] < 5e-3
    assert errors["midpoint", 20000] < errors["midpoint", 5000] / 3.5
    assert errors["gauss", 5000] < 1e-12 and errors["gauss", 20000] < 1e-12


@pytest.mark.parametrize("mapping", ["sine", "tangent"])
def test_gauss_rule_converges_faster_than_any_power(mapping):
    # The axial momentum flux of the beam, Σ P_i cos θ_i / Σ P_i, against the aperture integral
    # ∫₀¹ e^{−2u} cos θ(u) du / ∫₀¹ e^{−2u} du by scipy's adaptive quadrature (u = (r/R)², f = 1):
    # the midpoint rule's error falls as n_r^−2 (1/n_rays), Gauss–Legendre's geometrically
    from scipy.integrate import quad

    from warp_rbc.beams import convergence_angle

    def flux(u):
        return np.exp(-2 * u) * np.cos(convergence_angle(np.sqrt(u), 1.25, N1, mapping))

    exact = quad(flux, 0, 1, epsabs=1e-15, epsrel=1e-13)[0] / quad(lambda u: np.exp(-2 * u), 0, 1)[0]
    err = {}
    for rule in ("midpoint", "gauss"):
        for n in (500, 2000, 8000):
            r = rays(rays=n, NA=1.25, aperture_mapping=mapping, aperture_rule=rule)
            err[rule, n] = abs(np.sum(r.power_mW * r.directions[:, 2]) / r.power_mW.sum() / exact - 1)
    order = np.log(err["midpoint", 500] / err["midpoint", 8000]) / np.log(8000 / 500)
    assert 0.85 < order < 1.15  # second order in the ring spacing: n_rays^−1
    # geometric: 6 → 13 → 25 rings take the error down by orders of magnitude each, to round-off
    assert err["gauss", 500] < 0.01 * err["midpoint", 500]
    assert err["gauss", 2000] < 1e-8 and err["gauss", 8000] < 1e-13


@pytest.mark.parametrize("pol", ["x", "y"])
def test_efield_is_unit_transverse_and_follows_input(pol):
    r = rays(polarization=pol, rays=4000)
    e, d = r.efields, r.directions
    assert np.allclose(np.linalg.norm(e, axis=1), 1.0)
    assert np.abs(np.einsum("ij,ij->i", e, d)).max() < 1e-12
    k = 0 if pol == "x" else 1
    assert np.sum(r.power_mW * e[:, k] ** 2) / r.power_mW.sum() > 0.8
    assert abs(np.sum(r.power_mW * e[:, 0] * e[:, 1])) < 1e-12 * r.power_mW.sum() + 1e-9


def test_circular_is_two_orthogonal_polarizations():
    r = rays(polarization="circular", rays=2000)
    half = len(r) // 2
    assert np.allclose(r.directions[:half], r.directions[half:])
    assert np.abs(np.einsum("ij,ij->i", r.efields[:half], r.efields[half:])).max() < 1e-12


def test_grid_is_mirror_symmetric_and_jitter_seeded():
    for rule in ("gauss", "midpoint"):
        s, phi, w = aperture_grid(5000, rule=rule)
        pts = set(zip(np.round(s, 12), np.round(np.mod(phi, 2 * np.pi), 9)))
        mirrored = set(zip(np.round(s, 12), np.round(np.mod(-phi, 2 * np.pi), 9)))
        assert pts == mirrored
        assert abs(w.mean() - 1) < 1e-12 and np.all(w > 0)
        a = aperture_grid(5000, jitter=True, seed=3, rule=rule)
        b = aperture_grid(5000, jitter=True, seed=3, rule=rule)
        c = aperture_grid(5000, jitter=True, seed=4, rule=rule)
        assert np.array_equal(a[1], b[1]) and not np.array_equal(a[1], c[1])
        assert np.all((a[0] > 0) & (a[0] <= 1))
    with pytest.raises(ValueError, match="aperture rule"):
        aperture_grid(100, rule="simpson")


def test_beam_direction_frame():
    for d in ([1, 0, 0], [0, 0, -1], [1, 2, 3], [0, 0, 1]):
        f = beam_frame(d)
        assert np.allclose(f.T @ f, np.eye(3)) and np.isclose(np.linalg.det(f), 1.0)
        assert np.allclose(f[:, 2], np.asarray(d) / np.linalg.norm(d))
    r = rays(direction=(1.0, 0.0, 0.0), rays=2000)
    assert np.all(r.directions[:, 0] > 0)
    assert np.sum(r.power_mW[:, None] * r.directions, axis=0)[0] > 0.5 * r.power_mW.sum()


def test_switched_off_beams_send_no_rays():
    r = rays_of_beams([BeamSpec(power_mW=0.0), BeamSpec(power_mW=1.0, rays=100)], N1, (0, 0, 0), 4.0)
    assert set(r.beam_index) == {1}
    assert np.all(np.linalg.norm(r.origins_um, axis=1) > 4.0)
