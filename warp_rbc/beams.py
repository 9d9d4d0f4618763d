"""Focused Gaussian beams as bundles of rays (geometric optics, docs/physics.md §3).

A beam's back aperture (radius R) is sampled on a polar grid of rings × azimuths: the rings at
the Gauss–Legendre nodes of u = (r/R)² with their weights (``gauss``: exact for polynomials in u
of degree 2n_r − 1) or at the centres of equal-area cells (``midpoint``: error ∝ n_r⁻²), the
azimuths equally spaced (exact for trigonometric polynomials below M); optionally jittered with a
seed. Aperture radius r maps to the convergence
angle θ by the Abbe sine condition (sin θ = (r/R)·NA/n1) or Ashkin's tangent mapping
(tan θ = (r/R)·tan θmax); input intensity exp(−2r²/w0²) with w0 = fill_factor·R (uniform when
"uniform"). Each ray passes through the focus, carries a unit E-field ⟂ its direction and a power
(mW); the rays of a beam sum to its power at the focus. Circular and unpolarized beams are traced
as two orthogonal linear polarizations at half power each.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .scene import APERTURE_RULES, BeamSpec


@dataclass(frozen=True)
class RaySet:
    """Rays to trace: origins (µm) outside the cell, unit directions, unit E-fields, powers (mW)."""

    origins_um: np.ndarray
    directions: np.ndarray
    efields: np.ndarray
    power_mW: np.ndarray
    beam_index: np.ndarray

    def __len__(self) -> int:
        return len(self.power_mW)

    @staticmethod
    def concatenate(sets: list["RaySet"]) -> "RaySet":
        if not sets:
            empty3 = np.zeros((0, 3))
            return RaySet(empty3, empty3, empty3, np.zeros(0), np.zeros(0, dtype=np.int32))
        return RaySet(*(np.concatenate([getattr(s, f) for s in sets]) for f in
                        ("origins_um", "directions", "efields", "power_mW", "beam_index")))


def aperture_grid(n_rays: int, jitter: bool = False, seed: int = 0,
                  rule: str = "gauss") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Normalised aperture radius s = r/R ∈ (0, 1], azimuth φ and area weight w (mean 1: the share
    of the aperture a ray stands for, × the number of rays) of ``n_rays`` (about) rays: n_r rings,
    M azimuths per ring (a multiple of 4 so that the grid is mirror-symmetric in x and y), M ≈ 4π n_r
    (cells about square at the rim). The aperture integral ∫∫ g dA/(πR²) = ∫₀¹ du ∫ g dφ/2π is
    taken in u = s² by Gauss–Legendre on n_r nodes (``gauss``: the error of a smooth g falls
    faster than any power of n_r) or by the midpoint rule on n_r equal cells (``midpoint``: ring
    boundaries at u = j/n_r, equal weights, error ∝ n_r⁻², Davis & Rabinowitz, *Methods of
    Numerical Integration*, ch. 2); in φ by M equally spaced points. ``jitter``: seeded random
    offsets — each ray inside its equal-area cell (``midpoint``), each ring turned by a random
    azimuth (``gauss``, whose nodes stay put)."""
    if rule not in APERTURE_RULES:
        raise ValueError(f"unknown aperture rule {rule!r}")
    n_r = max(1, int(round(np.sqrt(n_rays / (4 * np.pi)))))
    m = max(1, int(round(n_rays / n_r)))
    if m >= 4:
        m = 4 * max(1, int(round(m / 4)))
    rng = np.random.default_rng(seed) if jitter else None
    if rule == "gauss":
        x, wx = np.polynomial.legendre.leggauss(n_r)
        u, w = 0.5 * (x + 1.0), 0.5 * n_r * wx
        b = rng.random((n_r, 1)) if jitter else 0.5
        phi = 2 * np.pi * (np.arange(m)[None, :] + b) / m
        return (np.repeat(np.sqrt(u), m), np.broadcast_to(phi, (n_r, m)).ravel(), np.repeat(w, m))
    j, i = np.meshgrid(np.arange(n_r), np.arange(m), indexing="ij")
    a, b = (rng.random(j.shape), rng.random(i.shape)) if jitter else (0.5, 0.5)
    s = np.sqrt((j + a) / n_r)
    phi = 2 * np.pi * (i + b) / m
    return s.ravel(), phi.ravel(), np.ones(s.size)


def convergence_angle(s: np.ndarray, NA: float, n_medium: float, mapping: str) -> np.ndarray:
    """θ (rad) of the ray leaving aperture radius s = r/R (docs/physics.md §3)."""
    theta_max = np.arcsin(NA / n_medium)
    if mapping == "sine":
        return np.arcsin(s * NA / n_medium)
    if mapping == "tangent":
        return np.arctan(s * np.tan(theta_max))
    raise ValueError(f"unknown aperture mapping {mapping!r}")


def beam_frame(direction) -> np.ndarray:
    """Rotation (3×3, columns = beam x, y, z in world) taking +z onto ``direction`` by the smallest
    rotation; the beam's "x"/"y" polarizations are its frame's x and y."""
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    z = np.array([0.0, 0.0, 1.0])
    c = float(z @ d)
    if c > 1 - 1e-12:
        return np.eye(3)
    if c < -1 + 1e-12:
        return np.diag([1.0, -1.0, -1.0])  # π about x
    k = np.cross(z, d)
    s = np.linalg.norm(k)
    k /= s
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * kx + (1 - c) * kx @ kx


def beam_rays(beam: BeamSpec, n_medium: float, start_distance_um: float, beam_index: int = 0) -> RaySet:
    """The rays of one beam, starting ``start_distance_um`` before the focus along each ray."""
    s, phi, weight = aperture_grid(beam.rays, beam.jitter, beam.seed, beam.aperture_rule)
    theta = convergence_angle(s, beam.NA, n_medium, beam.aperture_mapping)
    if beam.fill_factor != "uniform":
        weight = weight * np.exp(-2.0 * s**2 / float(beam.fill_factor) ** 2)
    st, ct, sp, cp = np.sin(theta), np.cos(theta), np.sin(phi), np.cos(phi)
    d_local = np.stack([st * cp, st * sp, ct], axis=1)
    e_r = np.stack([cp, sp, np.zeros_like(cp)], axis=1)
    e_phi = np.stack([-sp, cp, np.zeros_like(cp)], axis=1)
    e_theta = np.stack([ct * cp, ct * sp, -st], axis=1)

    def field(p_in):
        return (e_r @ p_in)[:, None] * e_theta + (e_phi @ p_in)[:, None] * e_phi

    x, y = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    if beam.polarization == "x":
        fields, share = [field(x)], [1.0]
    elif beam.polarization == "y":
        fields, share = [field(y)], [1.0]
    else:  # circular / unpolarized: two orthogonal linear polarizations at half power
        fields, share = [field(x), field(y)], [0.5, 0.5]
    frame = beam_frame(beam.direction)
    d = d_local @ frame.T
    power = beam.power_mW * weight / weight.sum()
    focus = np.asarray(beam.focus_um, dtype=np.float64)
    origins = focus - start_distance_um * d
    sets = [
        RaySet(origins, d, e @ frame.T, power * w, np.full(len(s), beam_index, dtype=np.int32))
        for e, w in zip(fields, share)
    ]
    return RaySet.concatenate(sets)


def rays_of_beams(beams, n_medium: float, center_um, bound_radius_um: float) -> RaySet:
    """All rays of all beams with power > 0, each starting outside the sphere of radius
    ``bound_radius_um`` about ``center_um`` that encloses the cell."""
    sets = []
    for i, beam in enumerate(beams):
        if beam.power_mW <= 0:
            continue
        reach = np.linalg.norm(np.asarray(beam.focus_um) - np.asarray(center_um)) + bound_radius_um
        sets.append(beam_rays(beam, n_medium, 1.5 * reach + 1.0, beam_index=i))
    return RaySet.concatenate(sets)


def gaussian_beam_at(distance_um: float, mode_field_diameter_um: float, wavelength_nm: float, n_medium: float):
    """The Gaussian beam leaving a single-mode fibre (waist w0 = MFD/2 at the fibre end) at
    ``distance_um`` from it: (1/e² intensity radius w(z), wavefront radius of curvature R(z),
    Rayleigh range z_R), all µm; z_R = π w0² n/λ, w = w0 √(1 + (z/z_R)²), R = z (1 + (z_R/z)²)
    (Siegman, *Lasers*, ch. 17; the far-field half-angle of divergence is λ/(π n w0))."""
    w0 = 0.5 * mode_field_diameter_um
    z_r = np.pi * w0**2 * n_medium / (wavelength_nm * 1e-3)
    z = float(distance_um)
    return w0 * np.sqrt(1.0 + (z / z_r) ** 2), z * (1.0 + (z_r / z) ** 2), z_r


def fibre_beam(fibre_end_um, direction, distance_um: float, mode_field_diameter_um: float, wavelength_nm: float,
               power_mW: float, n_medium: float, rays: int = 20000, polarization: str = "x",
               truncation: float = 2.0, cover_radius_um: float | None = None) -> BeamSpec:
    """A fibre's diverging output as the ray bundle of a focus (the dual-beam stretcher of Guck et
    al., Biophys. J. 81, 767 (2001)). Near the plane at ``distance_um`` from the fibre end (the
    cell), the Gaussian beam is a spherical wave of radius R(z) centred on the axis with a Gaussian
    profile of radius w(z) (:func:`gaussian_beam_at`); rays from a point R(z) before that plane
    with the tangent aperture mapping give, on any plane, the intensity exp(−2ρ²/(ℓ·tan θ_max·f)²)
    at distance ℓ from the point (the aperture's area element, ρ ∝ r/R). So the focus goes R(z) − z behind
    the fibre end, tan θ_max = t·w(z)/R(z) (the bundle ends at t beam radii on that plane) and
    fill_factor = 1/t. Exact on that plane; beside it the bundle's width grows as w/R = dw/dz, the
    Gaussian beam's own slope, so they differ at second order only (tests/test_stretcher.py).
    ``power_mW`` is the power leaving the fibre; the bundle carries the part inside its edge,
    P(1 − exp(−2t²)). t = ``truncation`` (default 2), or ``cover_radius_um``/w(z) when given: a
    bundle that just covers the cell puts all of the rays the grid has on it (the rays outside
    would miss it)."""
    w, radius, _ = gaussian_beam_at(distance_um, mode_field_diameter_um, wavelength_nm, n_medium)
    t = float(truncation) if cover_radius_um is None else float(cover_radius_um) / w
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    focus = np.asarray(fibre_end_um, dtype=np.float64) - (radius - distance_um) * d
    theta_max = np.arctan(t * w / radius)
    return BeamSpec(focus_um=tuple(float(v) for v in focus), direction=tuple(float(v) for v in d),
                    power_mW=float(power_mW * (1.0 - np.exp(-2.0 * t * t))),
                    NA=float(n_medium * np.sin(theta_max)), wavelength_nm=float(wavelength_nm),
                    fill_factor=float(1.0 / t), aperture_mapping="tangent", polarization=polarization, rays=int(rays))
