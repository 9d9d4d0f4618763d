"""Lorenz–Mie theory of a homogeneous, lossless sphere and the vector spherical waves it needs.

Conventions (time dependence e^{−iωt}; Jackson, *Classical Electrodynamics*, §9.7 and §10.4):

* ``Y_nm`` are the orthonormal spherical harmonics with the Condon–Shortley phase;
  ``X_nm = L Y_nm / √(n(n+1))`` the vector spherical harmonics (L = −i r × ∇), so that

      X_nm = e^{imφ}/√(n(n+1)) · (−u_nm θ̂ − i t_nm φ̂),   u_nm = m P̄_n^m / sin θ,  t_nm = dP̄_n^m/dθ,

  with P̄_n^m(cos θ) e^{imφ} = Y_nm.
* M_nm = z_n(kr) X_nm and N_nm = (1/k) ∇ × M_nm, i.e.

      N_nm = i √(n(n+1)) z_n(kr)/(kr) · Y_nm r̂ + [kr z_n(kr)]'/(kr) · r̂ × X_nm ,

  regular (z_n = j_n) or outgoing (z_n = h_n^(1)); E = Σ a_nm N_nm + b_nm M_nm and then
  H = −i (n/Z₀) Σ (a_nm M_nm + b_nm N_nm).
* A plane wave ê e^{ik·r}: b_nm = 4π iⁿ X*_nm(k̂)·ê and a_nm = 4π i^{n+1} X*_nm(k̂)·(k̂ × ê).
* The sphere scatters −a_n a_nm N^(1) − b_n b_nm M^(1) with Bohren & Huffman's a_n, b_n
  (*Absorption and Scattering of Light by Small Particles*, 1983, eq. 4.53).

Everything here is vectorised over points and degrees; the only Python loop is over the
azimuthal order m (at most 2 n_max + 1 passes).
"""

from __future__ import annotations

import numpy as np
from scipy.special import spherical_jn, spherical_yn


def wiscombe_order(x: float) -> int:
    """Multipole order that converges the Mie series of size parameter ``x`` (Wiscombe, Appl. Opt.
    19, 1505 (1980)): n_max = x + 4.05 x^{1/3} + 2."""
    x = float(x)
    return int(np.ceil(x + 4.05 * x ** (1.0 / 3.0) + 2.0))


def riccati_bessel(n: np.ndarray, z: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """ψ_n(z) = z j_n(z), ψ_n'(z), ξ_n(z) = z h_n^(1)(z), ξ_n'(z) for real z > 0."""
    j, dj = spherical_jn(n, z), spherical_jn(n, z, derivative=True)
    y, dy = spherical_yn(n, z), spherical_yn(n, z, derivative=True)
    psi, dpsi = z * j, j + z * dj
    xi, dxi = z * (j + 1j * y), (j + 1j * y) + z * (dj + 1j * dy)
    return psi, dpsi, xi, dxi


def mie_coefficients(n_max: int, x: float, m: float) -> tuple[np.ndarray, np.ndarray]:
    """Bohren & Huffman's a_n, b_n (n = 1..n_max) of a sphere of size parameter x = k_medium a and
    relative index m = n_cell / n_medium (μ = μ₀ both sides; BH eq. 4.53)."""
    n = np.arange(1, n_max + 1)
    psi, dpsi, xi, dxi = riccati_bessel(n, x)
    psi_m, dpsi_m, _, _ = riccati_bessel(n, m * x)
    a = (m * psi_m * dpsi - psi * dpsi_m) / (m * psi_m * dxi - xi * dpsi_m)
    b = (psi_m * dpsi - m * psi * dpsi_m) / (psi_m * dxi - m * xi * dpsi_m)
    return a, b


def internal_coefficients(n_max: int, x: float, m: float) -> tuple[np.ndarray, np.ndarray]:
    """Ratios c_n (M waves) and d_n (N waves) of the field inside the sphere (regular waves of
    k₁ = m k) to the incident one, from the continuity of the tangential E at r = a."""
    n = np.arange(1, n_max + 1)
    a, b = mie_coefficients(n_max, x, m)
    psi, dpsi, xi, dxi = riccati_bessel(n, x)
    psi_m, dpsi_m, _, _ = riccati_bessel(n, m * x)
    c = (psi - b * xi) / psi_m * m  # z j_n: ψ_n(x)/x outside, c ψ_n(mx)/(mx) inside
    d = m * (dpsi - a * dxi) / dpsi_m
    return c, d


def mie_efficiencies(x: float, m: float, n_max: int | None = None) -> dict[str, float]:
    """Plane-wave efficiencies Q_ext, Q_sca, g and Q_pr = Q_ext − g Q_sca (BH eqs. 4.61, 4.62, 4.74)."""
    n_max = n_max or wiscombe_order(x)
    a, b = mie_coefficients(n_max, x, m)
    n = np.arange(1, n_max + 1)
    q_ext = 2 / x**2 * np.sum((2 * n + 1) * (a + b).real)
    q_sca = 2 / x**2 * np.sum((2 * n + 1) * (abs(a) ** 2 + abs(b) ** 2))
    an, bn, an1, bn1 = a[:-1], b[:-1], a[1:], b[1:]
    nn = n[:-1]
    g_q = 4 / x**2 * (np.sum(nn * (nn + 2) / (nn + 1) * (an * an1.conj() + bn * bn1.conj()).real)
                      + np.sum((2 * n + 1) / (n * (n + 1)) * (a * b.conj()).real))
    return {"Q_ext": float(q_ext), "Q_sca": float(q_sca), "g": float(g_q / q_sca) if q_sca > 0 else 0.0,
            "Q_pr": float(q_ext - g_q)}


# ----------------------------------------------------------------------------- angular functions


def angular_functions(theta: np.ndarray, n_max: int):
    """Per order m = 0..n_max: (P̄_n^m, u_nm, t_nm) at the angles ``theta`` for n = 0..n_max
    (zero for n < m), as arrays (n_max + 1, len(theta)), degree first. Stable at the poles (u and
    t are built from P̄_n^m / sin θ, which the same recurrence in n gives)."""
    theta = np.asarray(theta, dtype=np.float64)
    ct, st = np.cos(theta), np.sin(theta)
    npts = theta.shape[0]
    n = np.arange(n_max + 1)
    pmm = np.full(npts, np.sqrt(1.0 / (4.0 * np.pi)))  # P̄_m^m, running over m
    passes = []
    for m in range(n_max + 1):
        q = np.zeros((n_max + 1, npts))  # P̄_n^m / sin θ for m ≥ 1, P̄_n^0 for m = 0
        if m > 0:
            q_mm = -np.sqrt((2 * m + 1) / (2 * m)) * pmm
            pmm = q_mm * st
            q[m] = q_mm
        else:
            q[0] = pmm
        if m + 1 <= n_max:
            q[m + 1] = np.sqrt(2 * m + 3) * ct * q[m]
        for k in range(m + 2, n_max + 1):
            a = np.sqrt((4 * k * k - 1) / (k * k - m * m))
            b = np.sqrt(((k - 1) ** 2 - m * m) / (4 * (k - 1) ** 2 - 1))
            q[k] = a * (ct * q[k - 1] - b * q[k - 2])
        if m == 0:
            passes.append([q, np.zeros_like(q), None])
            continue
        p = q * st
        u = m * q
        # sin θ dP_n^m/dθ = n cos θ P_n^m − (n+m) P_{n−1}^m, normalised; divided by sin θ via q
        coef = np.zeros(n_max + 1)
        k = n[m + 1:]
        coef[m + 1:] = np.sqrt((2 * k + 1) / (2 * k - 1) * (k * k - m * m))
        t = n[:, None] * ct[None, :] * q
        t[1:] -= coef[1:, None] * q[:-1]
        t[:m] = 0.0
        if m == 1:
            passes[0][2] = np.sqrt(n * (n + 1))[:, None] * p  # dP̄_n^0/dθ = √(n(n+1)) P̄_n^1
        passes.append([p, u, t])
    if passes[0][2] is None:
        passes[0][2] = np.zeros_like(passes[0][0])
    return [tuple(x) for x in passes]


def spherical_basis(theta: np.ndarray, phi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit vectors r̂, θ̂, φ̂ (N, 3) at the angles."""
    ct, st, cp, sp = np.cos(theta), np.sin(theta), np.cos(phi), np.sin(phi)
    r = np.stack([st * cp, st * sp, ct], axis=-1)
    t = np.stack([ct * cp, ct * sp, -st], axis=-1)
    p = np.stack([-sp, cp, np.zeros_like(sp)], axis=-1)
    return r, t, p


def mode_index(n_max: int) -> tuple[np.ndarray, np.ndarray]:
    """Degree n and order m of the flat coefficient index j = n(n+1) + m − 1 (n = 1..n_max)."""
    n = np.concatenate([np.full(2 * k + 1, k) for k in range(1, n_max + 1)])
    m = np.concatenate([np.arange(-k, k + 1) for k in range(1, n_max + 1)])
    return n, m


def flat(n, m):
    return n * (n + 1) + m - 1


def field_components(theta, phi, n_max: int, coef_n: np.ndarray, coef_m: np.ndarray,
                     radial_r: np.ndarray, radial_t: np.ndarray, radial_m: np.ndarray, passes=None,
                     n_phi: int | None = None):
    """E_r, E_θ, E_φ (complex, per point) of Σ a_nm N_nm + b_nm M_nm on a sphere, given the
    flat coefficients a = ``coef_n``, b = ``coef_m`` (index :func:`flat`, last axis) and per-degree
    radial factors of n = 0..n_max: N's radial part (``radial_r``: z_n/(kr)), N's tangential part
    (``radial_t``: [kr z_n]'/(kr)), M's (``radial_m``: z_n). ``coef_*`` may carry leading axes
    (several fields at once); the components then carry them too, points last. ``passes``:
    :func:`angular_functions` of ``theta`` when already at hand.

    With ``n_phi`` the points are the grid θ_i × φ_l = 2πl/n_phi (``phi`` unused; flat index
    i·n_phi + l, n_phi > 2 n_max): the sum over m is then an inverse FFT per θ node."""
    theta = np.asarray(theta, dtype=np.float64)
    nn = np.arange(n_max + 1)
    norm = np.zeros(n_max + 1)
    norm[1:] = 1.0 / np.sqrt(nn[1:] * (nn[1:] + 1))
    lead = coef_n.shape[:-1]
    if n_phi is None:
        phi = np.asarray(phi, dtype=np.float64)
        out = [np.zeros(lead + (theta.shape[0],), complex) for _ in range(3)]
    else:
        out = [np.zeros(lead + (theta.shape[0], n_phi), complex) for _ in range(3)]
    passes = passes if passes is not None else angular_functions(theta, n_max)

    def mat(c, f):  # complex (…, K) @ real (K, P) without casting f
        return c.real @ f + 1j * (c.imag @ f)

    for m_abs in range(n_max + 1):
        p, u, t = passes[m_abs]
        k = np.arange(max(1, m_abs), n_max + 1)
        pk, uk, tk = p[k], u[k], t[k]
        for m in ((m_abs,) if m_abs == 0 else (m_abs, -m_abs)):
            # P̄_n^{−m} = (−1)^m P̄_n^m, hence t too, while u = m P̄/sin θ flips sign once more
            s_p = (-1.0) ** m_abs if m < 0 else 1.0
            s_u = -s_p if m < 0 else 1.0
            j = flat(k, m)
            a = coef_n[..., j]
            b = coef_m[..., j]
            fr = 1j * np.sqrt(k * (k + 1)) * radial_r[k] * a * s_p
            ft = norm[k] * radial_t[k] * a
            fm = norm[k] * radial_m[k] * b
            terms = (mat(fr, pk), mat(-fm * s_u, uk) + mat(1j * ft * s_p, tk),
                     mat(-1j * fm * s_p, tk) + mat(-ft * s_u, uk))
            if n_phi is None:
                phase = np.exp(1j * m * phi)
                for o, term in zip(out, terms):
                    o += term * phase
            else:
                for o, term in zip(out, terms):
                    o[..., m % n_phi] = term
    if n_phi is not None:
        out = [np.fft.ifft(o, axis=-1).reshape(lead + (-1,)) * n_phi for o in out]
    return tuple(out)


def regular_radials(n_max: int, x: float):
    """Radial factors (j_n/x, ψ_n'/x, j_n) of regular waves at kr = x, n = 0..n_max."""
    n = np.arange(n_max + 1)
    j, dj = spherical_jn(n, x), spherical_jn(n, x, derivative=True)
    return j / x, (j + x * dj) / x, j.astype(complex)


def outgoing_radials(n_max: int, x: float):
    """Radial factors (h_n/x, ξ_n'/x, h_n) of outgoing waves h_n^(1) at kr = x, n = 0..n_max."""
    n = np.arange(n_max + 1)
    h = spherical_jn(n, x) + 1j * spherical_yn(n, x)
    dh = spherical_jn(n, x, derivative=True) + 1j * spherical_yn(n, x, derivative=True)
    return h / x, (h + x * dh) / x, h
