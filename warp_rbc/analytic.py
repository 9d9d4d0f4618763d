"""Linear membrane theory of a sphere under a normal traction (docs/physics.md §5): the paper's
"static deformation", with the bending term.

The outward normal load p(θ, φ) — here the vertex forces of the optics on the undeformed sphere —
is projected on real spherical harmonics, p_nm = Σ_v (f_v·r̂_v) Y_nm(r̂_v) / ρ² (the exact projection
of the vertex forces), and each degree responds with

    w_nm = p_nm / [Eh (n−1)(n+2) / (ρ² (n²+n−1+ν)) + κ (n−1)²(n+2)² / ρ⁴]      (radial)
    u    = (1+ν) ρ² / [Eh (n−1)(n+2)] · ∇_Ω(p^m_nm Y_nm)                        (tangential)

where p^m_nm is the share of the load the membrane carries (its stiffness × w_nm). Degree 1 is a
net force (balanced by the constraints) and is removed; degree 0 is removed when the volume is
conserved (the interior pressure cancels it). The series is truncated where the tail of w has
fallen below ``tail_tolerance`` of its norm (Parseval), and that degree is reported.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


from .measures import _cos_theta, _lm, _trig_part, fit_degree_for, legendre_factors


@dataclass(frozen=True)
class AnalyticResponse:
    vertices_um: np.ndarray  # displaced mesh (V, 3)
    radial_um: np.ndarray  # w at each vertex (V,)
    degree_max: int  # degree of the expansion
    degree_converged: int | None  # smallest degree whose tail of w is below the tolerance (None: not reached)
    w_coefficients_um: np.ndarray  # ((degree_max+1)²,) real-SH coefficients of w


def degree_of_columns(degree: int) -> np.ndarray:
    """Degree n of each column of :func:`measures.real_sph_harm` (columns ordered n, then m)."""
    return np.floor(np.sqrt(np.arange((degree + 1) ** 2)) + 1e-9).astype(int)


def stiffness_Pa_per_um(n: np.ndarray, radius_um: float, Eh_uN_per_m: float, poisson_ratio: float,
                        bending_modulus_pN_um: float) -> tuple[np.ndarray, np.ndarray]:
    """Membrane and bending stiffness p_nm / w_nm (Pa/µm) of degree n (docs/physics.md §5)."""
    n = np.asarray(n, dtype=float)
    rho, nu = radius_um, poisson_ratio
    with np.errstate(divide="ignore", invalid="ignore"):
        membrane = Eh_uN_per_m * (n - 1) * (n + 2) / (rho**2 * (n**2 + n - 1 + nu))
    bending = bending_modulus_pN_um * (n - 1) ** 2 * (n + 2) ** 2 / rho**4
    return membrane, bending


_BASIS_CACHE: dict = {}


def _sh_basis(unit: np.ndarray, degree: int):
    """Orthonormal real SH Y_k at unit vectors (V, K), the factors of their surface gradients —
    ∂θY_k and (1/sinθ) ∂φY_k (V, K) — and the unit vectors e_θ, e_φ (V, 3). Same columns as
    ``measures.real_sph_harm``. Cached per point set (the rest sphere of a sweep is the same at
    every point)."""
    key = (unit.shape, degree, hash(unit.tobytes()))
    if key in _BASIS_CACHE:
        return _BASIS_CACHE[key]
    theta = np.arccos(np.clip(unit[:, 2], -1.0, 1.0))
    phi = np.arctan2(unit[:, 1], unit[:, 0])
    _, m = _lm(degree)
    z = _cos_theta(theta)
    sin_t = np.sqrt(1.0 - z * z)
    leg, dleg_dtheta = legendre_factors(theta, degree, derivative=True)
    trig = _trig_part(phi, degree)
    # ∂φ of cos(mφ) and sin(|m|φ): −m sin(mφ) and |m| cos(|m|φ), from the column (n, −m) of the table
    partner = trig[:, np.arange(len(m)) - 2 * m]
    dtrig = np.where(m >= 0, -1.0, 1.0)[None, :] * np.abs(m)[None, :] * partner
    e_theta = np.stack([z * np.cos(phi), z * np.sin(phi), -sin_t], axis=1)
    e_phi = np.stack([-np.sin(phi), np.cos(phi), np.zeros_like(phi)], axis=1)
    basis = (leg * trig, dleg_dtheta * trig, leg / sin_t[:, None] * dtrig, e_theta, e_phi)
    if len(_BASIS_CACHE) >= 2:
        _BASIS_CACHE.pop(next(iter(_BASIS_CACHE)))
    _BASIS_CACHE[key] = basis
    return basis


def sph_harm_with_gradient(unit: np.ndarray, degree: int) -> tuple[np.ndarray, np.ndarray]:
    """Orthonormal real spherical harmonics Y_k at unit vectors (V, K), and their surface gradients
    ∇_Ω Y_k = ∂θY e_θ + (1/sinθ) ∂φY e_φ as (V, K, 3). Same columns as ``measures.real_sph_harm``."""
    y, d_theta, d_phi, e_theta, e_phi = _sh_basis(unit, degree)
    return y, d_theta[:, :, None] * e_theta[:, None, :] + d_phi[:, :, None] * e_phi[:, None, :]


def sphere_response(rest_vertices_um, vertex_force_pN, radius_um: float, Eh_uN_per_m: float, poisson_ratio: float,
                    bending_modulus_pN_um: float, volume_conserved: bool, degree: int = 40,
                    tail_tolerance: float = 1e-3, center_um=(0.0, 0.0, 0.0)) -> AnalyticResponse:
    """The displaced sphere under the normal part of ``vertex_force_pN`` (pN at the rest vertices).
    ``degree`` is capped so that the mesh has ≥ 2 vertices per coefficient."""
    rest = np.asarray(rest_vertices_um, dtype=np.float64)
    rel = rest - np.asarray(center_um, dtype=np.float64)
    unit = rel / np.linalg.norm(rel, axis=1)[:, None]
    degree = fit_degree_for(len(rest), degree)
    basis, d_theta, d_phi, e_theta, e_phi = _sh_basis(unit, degree)
    f_normal = np.einsum("ij,ij->i", np.asarray(vertex_force_pN, dtype=np.float64), unit)
    p = basis.T @ f_normal / radius_um**2  # Pa
    n = degree_of_columns(degree)
    membrane, bending = stiffness_Pa_per_um(n, radius_um, Eh_uN_per_m, poisson_ratio, bending_modulus_pN_um)
    total = membrane + bending
    keep = (n != 1) & ~((n == 0) & volume_conserved)
    w = np.where(keep, p / np.where(keep, total, 1.0), 0.0)
    # tangential: the membrane's share of the load, through the in-plane equilibrium
    tangential = keep & (n >= 2)
    alpha = (1 + poisson_ratio) * radius_um**2 / (Eh_uN_per_m * np.where(tangential, (n - 1) * (n + 2), 1.0))
    phi = np.where(tangential, alpha * membrane * w, 0.0)

    w_v = basis @ w
    u_v = (d_theta @ phi)[:, None] * e_theta + (d_phi @ phi)[:, None] * e_phi  # ∇_Ω Σ φ_k Y_k
    tail = np.sqrt(np.cumsum((w**2)[::-1])[::-1])  # tail[k] = ‖w_k, w_k+1, …‖
    norm = tail[0] if tail[0] > 0 else 1.0
    beyond = np.append(tail, 0.0)[(np.arange(degree + 1) + 1) ** 2]  # ‖w above degree N‖
    ok = np.nonzero(beyond[:-1] <= tail_tolerance * norm)[0]
    converged = int(ok[0]) if len(ok) else None
    displaced = rest + w_v[:, None] * unit + u_v
    return AnalyticResponse(displaced, w_v, degree, converged, w)
