"""Wave optics of the scene's beams on a spherical cell: generalised Lorenz–Mie theory (GLMT).

Each beam is the same focused Gaussian as the ray model (``warp_rbc.beams``; docs/wave_optics.md
§ "The beam"): an angular spectrum of plane waves of directions k̂ inside the cone θ ≤ θ_max =
asin(NA/n₁) about the beam axis, all in phase at the focus (Debye–Richards–Wolf), with the
power per solid angle the ray model gives its rays,

    dP/dΩ = P w(s) (s ds)/(sin θ dθ) / ∫₀¹ w(s) s ds,  w = exp(−2 s²/f²) (or 1: "uniform"),

s = (n₁/NA) sin θ (sine mapping) or tan θ / tan θ_max (tangent mapping), and the field of each
plane wave ê = (ê_r·p) θ̂ + (ê_φ·p) φ̂ for the aperture polarisation p. Its far-field amplitude
E = (2π/(kr)) A gives |A|² = dP/dΩ · 2k²/(c ε₀ n₁ (2π)²).

The beam is expanded in vector spherical waves about the sphere's centre (``warp_rbc.mie``:
b_nm = 4π iⁿ ∫ A e^{−ik·r_f} X*_nm·ê dΩ, a_nm = 4π i^{n+1} ∫ A e^{−ik·r_f} X*_nm·(k̂ × ê) dΩ, by
Gauss–Legendre in θ and an FFT in φ); the sphere's Mie coefficients give the scattered field.
The stress on the surface is the jump of the Minkowski (= Maxwell, time-averaged) stress across
it, normal on the sphere (tangential E, H and normal D, B continuous):

    σ = (ε₀/4)(n₂² − n₁²) [ |E_t|² + (n₁/n₂)² |E_r|² ]   (E outside, r = a⁺; outward positive),

and the net force is the momentum the field carries in minus out through a far sphere,

    F = −(ε₀ n₁²/(2k²)) ∮ (|F_in|² + |F_out|²) r̂ dΩ,  E → F_in e^{−ikr}/(kr) + F_out e^{ikr}/(kr),

which equals ∮ σ r̂ dA for the truncated fields to round-off (both quadratures are exact for
band-limited fields). Beams are mutually incoherent (their stresses add, as the ray model's
forces do); "unpolarized" is x and y at half power each, incoherent; "circular" is the coherent
p = (x̂ + i ŷ)/√2. A lossless sphere feels no torque about its centre (the stress is normal).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from . import mie
from .beams import beam_frame
from .errors import SceneError
from .geometry import face_normals_areas, vertex_normals_areas, volume_centroid_um
from .optics import PN_PER_MW, OpticalForces

C_M_PER_S = 299_792_458.0
EPS0_F_PER_M = 8.8541878128e-12
SPHERE_TOLERANCE = 1e-3  # largest |r_i − a|/a of the vertices accepted as a sphere


# ------------------------------------------------------------------------------------ the beam


def polarization_components(polarization: str) -> list[tuple[float, np.ndarray]]:
    """(power fraction, aperture polarisation p (2,) complex) of the mutually incoherent parts."""
    x, y = np.array([1.0, 0.0], complex), np.array([0.0, 1.0], complex)
    if polarization == "x":
        return [(1.0, x)]
    if polarization == "y":
        return [(1.0, y)]
    if polarization == "circular":
        return [(1.0, (x + 1j * y) / np.sqrt(2.0))]
    if polarization == "unpolarized":
        return [(0.5, x), (0.5, y)]
    raise ValueError(f"unknown polarization {polarization!r}")


def power_per_solid_angle(theta: np.ndarray, NA: float, n_medium: float, fill_factor, mapping: str) -> np.ndarray:
    """dP/dΩ (per watt of beam power, 1/sr) at convergence angle θ (rad) inside the cone, for the
    ray model's aperture: intensity w(s) on the normalised aperture radius s (docstring above)."""
    theta = np.asarray(theta, dtype=np.float64)
    theta_max = np.arcsin(NA / n_medium)
    if mapping == "sine":
        s = n_medium * np.sin(theta) / NA
        jac = (n_medium / NA) ** 2 * np.cos(theta)  # s ds = jac · sin θ dθ
    elif mapping == "tangent":
        s = np.tan(theta) / np.tan(theta_max)
        jac = 1.0 / (np.cos(theta) ** 3 * np.tan(theta_max) ** 2)
    else:
        raise ValueError(f"unknown aperture mapping {mapping!r}")
    if fill_factor == "uniform":
        w, norm = np.ones_like(s), 0.5
    else:
        f2 = float(fill_factor) ** 2
        w, norm = np.exp(-2.0 * s**2 / f2), f2 / 4.0 * (1.0 - np.exp(-2.0 / f2))
    return np.where(theta <= theta_max * (1 + 1e-12), w * jac / (2.0 * np.pi * norm), 0.0)


def default_quadrature(n_max: int, k_per_um: float, focus_offset_um) -> tuple[int, int]:
    """Nodes (θ, φ) of the angular-spectrum integral. The order-m coefficient picks the e^{imφ}
    harmonic of the integrand, whose azimuthal band is that of the focus phase e^{−ik·r_f},
    about kρ_f (ρ_f: the focus's distance from the beam axis through the centre): the FFT of N_φ
    points aliases nothing once N_φ > n_max + kρ_f + margin. In θ the integrand has about
    (n_max + k|r_f|)/2 oscillations over the cone. Rule: N_φ = n_max + ⌈kρ_f⌉ + 26,
    N_θ = ⌈(n_max + k|r_f|)/2⌉ + 16 (doubling both changes the coefficients by < 1e-10, halving
    either by > 1e-6; tests/test_wave.py)."""
    r = np.asarray(focus_offset_um, dtype=np.float64)
    rho = float(np.hypot(r[0], r[1]))
    n_phi = n_max + int(np.ceil(k_per_um * rho)) + 26
    n_theta = int(np.ceil((n_max + k_per_um * np.linalg.norm(r)) / 2)) + 16
    return n_theta, n_phi


def mode_functions(theta: np.ndarray, n_max: int) -> tuple[np.ndarray, np.ndarray]:
    """u_nm(θ), t_nm(θ) (len(θ), n_max(n_max+2)) in the flat mode order of ``mie.flat``."""
    passes = mie.angular_functions(theta, n_max)
    n, m = mie.mode_index(n_max)
    u = np.empty((len(theta), len(n)))
    t = np.empty_like(u)
    for m_abs in range(n_max + 1):
        _, um, tm = passes[m_abs]
        sign = (-1.0) ** m_abs
        for mm in ((m_abs,) if m_abs == 0 else (m_abs, -m_abs)):
            sel = m == mm
            if mm >= 0:
                u[:, sel], t[:, sel] = um[n[sel]].T, tm[n[sel]].T
            else:
                u[:, sel], t[:, sel] = -sign * um[n[sel]].T, sign * tm[n[sel]].T
    return u, t


def beam_shape_coefficients(beam, n_medium: float, center_um, n_max: int, p_aperture: np.ndarray,
                            power_mW: float,
                            quadrature: tuple[int, int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(a_nm, b_nm) in V/m, beam frame (its axis +z, see ``beams.beam_frame``), about
    ``center_um``, of one coherent part of ``beam`` with aperture polarisation ``p_aperture`` and
    ``power_mW``."""
    k_um = 2 * np.pi * n_medium / (beam.wavelength_nm * 1e-3)
    frame = beam_frame(beam.direction)
    r_f = frame.T @ (np.asarray(beam.focus_um, dtype=np.float64) - np.asarray(center_um, dtype=np.float64))
    n_theta, n_phi = quadrature or default_quadrature(n_max, k_um, r_f)
    theta_max = np.arcsin(beam.NA / n_medium)
    xg, wg = np.polynomial.legendre.leggauss(n_theta)
    theta = 0.5 * theta_max * (xg + 1.0)
    w_theta = 0.5 * theta_max * wg * np.sin(theta)  # dΩ = sin θ dθ dφ
    phi = 2 * np.pi * np.arange(n_phi) / n_phi
    dP = power_per_solid_angle(theta, beam.NA, n_medium, beam.fill_factor, beam.aperture_mapping)
    k_m = k_um * 1e6
    amp = np.sqrt(dP * power_mW * 1e-3 * 2 * k_m**2 / (C_M_PER_S * EPS0_F_PER_M * n_medium * (2 * np.pi) ** 2))
    st, ct = np.sin(theta)[:, None], np.cos(theta)[:, None]
    cp, sp = np.cos(phi)[None, :], np.sin(phi)[None, :]
    phase = np.exp(-1j * k_um * (st * cp * r_f[0] + st * sp * r_f[1] + ct * r_f[2]))
    g_t = cp * p_aperture[0] + sp * p_aperture[1]
    g_p = -sp * p_aperture[0] + cp * p_aperture[1]
    G_t = np.fft.fft(phase * g_t, axis=1) * (2 * np.pi / n_phi)  # Σ_φ Δφ f e^{−imφ}
    G_p = np.fft.fft(phase * g_p, axis=1) * (2 * np.pi / n_phi)
    n, m = mie.mode_index(n_max)
    u, t = mode_functions(theta, n_max)
    G_t, G_p = G_t[:, m % n_phi], G_p[:, m % n_phi]
    wa = (w_theta * amp)[:, None]
    pref = 4 * np.pi / np.sqrt(n * (n + 1))
    b = pref * 1j**n * np.sum(wa * (-u * G_t + 1j * t * G_p), axis=0)
    a = pref * 1j ** (n + 1) * np.sum(wa * (u * G_p + 1j * t * G_t), axis=0)
    return a, b


def plane_wave_coefficients(direction, efield_V_per_m, n_max: int) -> tuple[np.ndarray, np.ndarray]:
    """(a_nm, b_nm) of the plane wave ê e^{ik·r} (ê ⟂ k̂, complex, V/m)."""
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    theta, phi = np.arccos(np.clip(d[2], -1, 1)), np.arctan2(d[1], d[0])
    u, t = mode_functions(np.array([theta]), n_max)
    _, th, ph = mie.spherical_basis(np.array([theta]), np.array([phi]))
    e = np.asarray(efield_V_per_m, dtype=complex)
    n, m = mie.mode_index(n_max)
    ph_m = np.exp(-1j * m * phi) / np.sqrt(n * (n + 1))
    e_t, e_p = th[0] @ e, ph[0] @ e
    h = np.cross(d, e)
    h_t, h_p = th[0] @ h, ph[0] @ h
    b = 4 * np.pi * 1j**n * ph_m * (-u[0] * e_t + 1j * t[0] * e_p)
    a = 4 * np.pi * 1j ** (n + 1) * ph_m * (-u[0] * h_t + 1j * t[0] * h_p)
    return a, b


# ---------------------------------------------------------------------------------- the sphere


class SphereWave:
    """A lossless sphere (radius µm, indices) at one vacuum wavelength (nm), to multipole order
    ``n_max`` (default: Wiscombe's rule for x = k₁a, ``mie.wiscombe_order``)."""

    def __init__(self, radius_um: float, n_medium: float, n_cell: float, wavelength_nm: float,
                 n_max: int | None = None):
        self.radius_um, self.n_medium, self.n_cell = float(radius_um), float(n_medium), float(n_cell)
        self.wavelength_nm = float(wavelength_nm)
        self.k_per_um = 2 * np.pi * self.n_medium / (self.wavelength_nm * 1e-3)
        self.x = self.k_per_um * self.radius_um
        self.m = self.n_cell / self.n_medium
        self.n_max = int(n_max or mie.wiscombe_order(self.x))
        self.an, self.bn = mie.mie_coefficients(self.n_max, self.x, self.m)
        a0 = np.concatenate([[0.0], self.an])
        b0 = np.concatenate([[0.0], self.bn])
        rr, rt, rm = mie.regular_radials(self.n_max, self.x)
        hr, ht, hm = mie.outgoing_radials(self.n_max, self.x)
        self._surface_radials = (rr - a0 * hr, rt - a0 * ht, rm - b0 * hm)
        self._a0, self._b0 = a0, b0

    # fields -----------------------------------------------------------------------------
    def surface_field(self, a, b, theta, phi, incident_only: bool = False, grid=None):
        """(E_r, E_θ, E_φ) (V/m) just outside r = a: incident + scattered (or incident only).
        ``grid``: the points are :meth:`sphere_grid`'s (summed by FFT in φ)."""
        radials = mie.regular_radials(self.n_max, self.x) if incident_only else self._surface_radials
        return _components(theta, phi, self.n_max, a, b, radials, grid)

    def internal_field(self, a, b, theta, phi):
        """(E_r, E_θ, E_φ) (V/m) just inside r = a, from the internal coefficients."""
        c, d = mie.internal_coefficients(self.n_max, self.x, self.m)
        n, _ = mie.mode_index(self.n_max)
        radials = mie.regular_radials(self.n_max, self.m * self.x)
        return mie.field_components(theta, phi, self.n_max, a * d[n - 1], b * c[n - 1], *radials)

    def traction_Pa(self, a, b, theta, phi, grid=None) -> np.ndarray:
        """Outward normal stress σ (Pa) on the surface at (θ, φ) (module docstring)."""
        er, et, ep = self.surface_field(a, b, theta, phi, grid=grid)
        ratio = (self.n_medium / self.n_cell) ** 2
        return 0.25 * EPS0_F_PER_M * (self.n_cell**2 - self.n_medium**2) * (
            abs(et) ** 2 + abs(ep) ** 2 + ratio * abs(er) ** 2)

    # quadratures ------------------------------------------------------------------------
    def sphere_grid(self, extra: int = 4):
        """Gauss–Legendre (cos θ) × uniform φ nodes, weights (sr) and their angular functions,
        exact for band-limited products of two fields of order n_max times r̂ (N_θ = n_max + extra,
        N_φ = 2N_θ; the product's Cartesian degree is at most 2 n_max + 5 ≤ 2N_θ − 1)."""
        cached = getattr(self, "_grid", None)
        if cached is not None and cached[0] == extra:
            return cached[1]
        n_theta = self.n_max + extra
        xg, wg = np.polynomial.legendre.leggauss(n_theta)
        n_phi = 2 * n_theta
        th = np.repeat(np.arccos(xg), n_phi)
        ph = np.tile(2 * np.pi * np.arange(n_phi) / n_phi, n_theta)
        w = np.repeat(wg, n_phi) * (2 * np.pi / n_phi)
        grid = (th, ph, w, _Grid(np.arccos(xg), n_phi, mie.angular_functions(np.arccos(xg), self.n_max)))
        self._grid = (extra, grid)
        return grid

    def far_fields(self, a, b, theta, phi, grid=None):
        """Incoming and outgoing far-field amplitudes F_in, F_out (V/m, (…, 3) Cartesian)."""
        n = np.arange(self.n_max + 1)
        zero = np.zeros(self.n_max + 1)
        nn, _ = mie.mode_index(self.n_max)
        r_hat, th_hat, ph_hat = mie.spherical_basis(theta, phi)

        def cart(c):
            return c[1][..., None] * th_hat + c[2][..., None] * ph_hat

        f_in = cart(_components(theta, phi, self.n_max, a / 2, b / 2, (zero, 1j**n, 1j * 1j**n), grid))
        a_out = a * (0.5 - self.an[nn - 1])
        b_out = b * (0.5 - self.bn[nn - 1])
        f_out = cart(_components(theta, phi, self.n_max, a_out, b_out, (zero, (-1j) ** n, -1j * (-1j) ** n), grid))
        return f_in, f_out, r_hat

    def far_field_force_pN(self, a, b) -> np.ndarray:
        """Net force (pN, frame of the coefficients) from the momentum flux through a far sphere."""
        th, ph, w, grid = self.sphere_grid()
        f_in, f_out, r_hat = self.far_fields(a, b, th, ph, grid)
        k_m = self.k_per_um * 1e6
        dens = (np.sum(abs(f_in) ** 2, axis=-1) + np.sum(abs(f_out) ** 2, axis=-1)) * w
        return -EPS0_F_PER_M * self.n_medium**2 / (2 * k_m**2) * (dens @ r_hat) * 1e12

    def powers_mW(self, a, b) -> tuple[float, float]:
        """Power carried in and out through a far sphere (mW): equal for a lossless sphere."""
        th, ph, w, grid = self.sphere_grid()
        f_in, f_out, _ = self.far_fields(a, b, th, ph, grid)
        scale = 0.5 * C_M_PER_S * EPS0_F_PER_M * self.n_medium / (self.k_per_um * 1e6) ** 2 * 1e3
        return (float(scale * w @ np.sum(abs(f_in) ** 2, axis=-1)), float(scale * w @ np.sum(abs(f_out) ** 2, axis=-1)))

    def surface_force_pN(self, a, b) -> np.ndarray:
        """Net force (pN) as the surface integral ∮ σ r̂ a² dΩ of the traction."""
        th, ph, w, grid = self.sphere_grid()
        sigma = self.traction_Pa(a, b, th, ph, grid=grid)
        r_hat, _, _ = mie.spherical_basis(th, ph)
        return (sigma * w) @ r_hat * self.radius_um**2  # Pa·µm² = pN


@dataclass(frozen=True)
class _Grid:
    """A Gauss–Legendre × uniform-φ grid: its θ nodes, φ count and angular functions."""

    theta: np.ndarray
    n_phi: int
    passes: list


def _components(theta, phi, n_max, a, b, radials, grid: _Grid | None):
    if grid is None:
        return mie.field_components(theta, phi, n_max, a, b, *radials)
    return mie.field_components(grid.theta, None, n_max, a, b, *radials, passes=grid.passes, n_phi=grid.n_phi)


# --------------------------------------------------------------------------------- the scene


@dataclass(frozen=True)
class BeamPart:
    """One coherent part of one beam, expanded about the sphere's centre (beam frame)."""

    beam_index: int
    frame: np.ndarray  # (3, 3) columns: beam x, y, z in world
    sphere: SphereWave
    a: np.ndarray
    b: np.ndarray
    power_mW: float


def fit_sphere(vertices_um: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Least-squares sphere through the vertices: centre (µm), radius (µm, mean distance) and
    the largest relative deviation max |r_i − a| / a."""
    v = np.asarray(vertices_um, dtype=np.float64)
    A = np.hstack([2 * v, np.ones((len(v), 1))])
    sol, *_ = np.linalg.lstsq(A, np.sum(v * v, axis=1), rcond=None)
    center = sol[:3]
    r = np.linalg.norm(v - center, axis=1)
    a = float(r.mean())
    return center, a, float(np.max(abs(r - a)) / a)


class WaveOptics:
    """GLMT stress of ``beams`` on a spherical cell: the wave-optics twin of ``OpticalTracer``.

    ``vertices_um`` must lie on a sphere to ``sphere_tolerance`` (relative; else
    ``SceneError`` with key ``optics.model``); the sphere's radius is the vertices' mean distance
    from the fitted centre (or from ``center_um``). ``n_max`` overrides Wiscombe's order. ``optics``
    and ``device`` are accepted for the tracer's signature and not used."""

    def __init__(self, vertices_um, faces, beams, n_medium: float, n_cell: float, optics=None, device=None, *,
                 center_um=None, n_max: int | None = None, sphere_tolerance: float = SPHERE_TOLERANCE,
                 source: str = "<scene>"):
        self.faces = np.ascontiguousarray(faces, dtype=np.int64)
        self.n_medium, self.n_cell = float(n_medium), float(n_cell)
        self.n_max_override = n_max
        self.sphere_tolerance = float(sphere_tolerance)
        self.source = source
        self._fixed_center = None if center_um is None else np.asarray(center_um, dtype=np.float64)
        self.beams = tuple(beams)
        for beam in self.beams:
            if beam.NA >= self.n_medium:
                raise SceneError(source, "optics.model", f"wave optics needs NA < n_medium (NA = {beam.NA:g})",
                                 f"NA < {self.n_medium:g}")
        self._vertices = np.asarray(vertices_um, dtype=np.float64)
        self._parts: list[BeamPart] | None = None
        self._geometry_key = None

    def set_beams(self, beams) -> None:
        self.beams = tuple(beams)
        self._parts = None

    # geometry -------------------------------------------------------------------------
    def _sphere_of(self, v: np.ndarray) -> tuple[np.ndarray, float]:
        if self._fixed_center is not None:
            center = self._fixed_center
            r = np.linalg.norm(v - center, axis=1)
            radius = float(r.mean())
            dev = float(np.max(abs(r - radius)) / radius)
        else:
            center, radius, dev = fit_sphere(v)
        if dev > self.sphere_tolerance:
            raise SceneError(self.source, "optics.model",
                             f'"wave" needs a spherical cell: the vertices deviate {dev:.3g} from a sphere',
                             f'a sphere to {self.sphere_tolerance:g} (relative), or "ray"')
        return center, radius

    def expansions(self, vertices_um=None) -> list[BeamPart]:
        """The coherent beam parts expanded about the sphere of ``vertices_um`` (cached)."""
        v = self._vertices if vertices_um is None else np.asarray(vertices_um, dtype=np.float64)
        center, radius = self._sphere_of(v)
        key = (tuple(np.round(center, 12)), round(radius, 12))
        if self._parts is not None and key == self._geometry_key:
            return self._parts
        spheres: dict[float, SphereWave] = {}
        parts = []
        for i, beam in enumerate(self.beams):
            if beam.power_mW <= 0:
                continue
            sph = spheres.get(beam.wavelength_nm)
            if sph is None:
                sph = spheres[beam.wavelength_nm] = SphereWave(radius, self.n_medium, self.n_cell, beam.wavelength_nm,
                                                               self.n_max_override)
            for share, p in polarization_components(beam.polarization):
                a, b = beam_shape_coefficients(beam, self.n_medium, center, sph.n_max, p, share * beam.power_mW)
                parts.append(BeamPart(i, beam_frame(beam.direction), sph, a, b, share * beam.power_mW))
        self._parts, self._geometry_key = parts, key
        self.center_um, self.radius_um = center, radius
        return parts

    def traction_at_Pa(self, points_um: np.ndarray, vertices_um=None) -> np.ndarray:
        """σ (Pa) of all beams at the directions of ``points_um`` from the sphere's centre."""
        parts = self.expansions(vertices_um)
        rel = np.asarray(points_um, dtype=np.float64) - self.center_um
        sigma = np.zeros(len(rel))
        for part in parts:
            local = rel @ part.frame  # world → beam frame
            th = np.arccos(np.clip(local[:, 2] / np.linalg.norm(local, axis=1), -1, 1))
            ph = np.arctan2(local[:, 1], local[:, 0])
            sigma += part.sphere.traction_Pa(part.a, part.b, th, ph)
        return sigma

    def net_force_pN(self, vertices_um=None) -> np.ndarray:
        """Net force (pN, world) from the far field, all beams."""
        return sum((p.frame @ p.sphere.far_field_force_pN(p.a, p.b) for p in self.expansions(vertices_um)),
                   np.zeros(3))

    def momentum_in_pN(self, vertices_um=None) -> np.ndarray:
        """Σ n₁ P ⟨k̂⟩ / c of the beams (pN): the ray model's ``momentum_in_pN`` in the continuum limit."""
        total = np.zeros(3)
        for beam in self.beams:
            if beam.power_mW <= 0:
                continue
            xg, wg = np.polynomial.legendre.leggauss(200)
            tmax = np.arcsin(beam.NA / self.n_medium)
            th = 0.5 * tmax * (xg + 1)
            dP = power_per_solid_angle(th, beam.NA, self.n_medium, beam.fill_factor, beam.aperture_mapping)
            axial = 2 * np.pi * np.sum(0.5 * tmax * wg * np.sin(th) * np.cos(th) * dP)
            total += PN_PER_MW * self.n_medium * beam.power_mW * axial * beam_frame(beam.direction)[:, 2]
        return total

    def trace(self, vertices_um=None) -> "OpticalForces":
        """The exact stress on the sphere, lumped onto the mesh like a ray trace: face traction
        σ at the face centroid's direction, face force σ A_f n_f, a third of it on each vertex."""
        start = time.perf_counter()
        v = self._vertices if vertices_um is None else np.asarray(vertices_um, dtype=np.float64)
        if vertices_um is not None:
            self._vertices = v
        n_f, a_f = face_normals_areas(v, self.faces)
        centroids = v[self.faces].mean(axis=1)
        sigma = self.traction_at_Pa(centroids, v)
        face_force = (sigma * a_f)[:, None] * n_f
        vertex_force = np.zeros_like(v)
        for c in range(3):
            np.add.at(vertex_force, self.faces[:, c], face_force / 3.0)
        n_v, a_v = vertex_normals_areas(v, self.faces)
        net = self.net_force_pN(v)
        torque = np.cross(self.center_um - volume_centroid_um(v, self.faces), net)
        m_in = self.momentum_in_pN()
        return OpticalForces(
            vertex_force_pN=vertex_force,
            face_force_pN=face_force,
            face_traction_Pa=sigma,
            vertex_traction_Pa=np.einsum("ij,ij->i", vertex_force, n_v) / a_v,
            net_force_pN=net,
            net_torque_pN_um=torque,
            momentum_in_pN=m_in,
            momentum_out_pN=m_in - net,
            untraced_power_fraction=0.0,
            rays_traced=0,
            interface_events=0,
            wall_time_s=time.perf_counter() - start,
            ray_force_pN=np.zeros((0, 3)),
        )
