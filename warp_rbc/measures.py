"""Measures of a cell shape: smooth-fit extents, volume, area, residual, modal amplitudes.

Single vertices carry mesh artifacts (docs/physics.md §8), so extents are read from a smooth fit: real
spherical harmonics of r(θ, φ) about the centroid, to degree 12, by least squares; the extents
along x, y, z of the fitted surface are found on a 0.5° θ–φ grid with a parabolic refinement of
each extremum (docs/physics.md §11, summary keys).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy import linalg, special
from scipy.linalg import blas

from .geometry import face_normals_areas, signed_volume_um3, volume_centroid_um

FIT_DEGREE = 12


def fit_degree_for(n_points: int, degree: int = FIT_DEGREE) -> int:
    """The fit degree, lowered on coarse meshes so that there are ≥ 2 points per coefficient."""
    return int(max(0, min(degree, np.floor(np.sqrt(n_points / 2.0)) - 1)))


def _lm(degree: int) -> tuple[np.ndarray, np.ndarray]:
    ls, ms = [], []
    for l in range(degree + 1):
        for m in range(-l, l + 1):
            ls.append(l)
            ms.append(m)
    return np.array(ls), np.array(ms)


def _legendre_rows(z: np.ndarray, degree: int, derivative: bool):
    """((L+1)(L+2)/2, N) rows of the associated Legendre functions P̄_l^m(z), z = cos θ, for
    0 ≤ m ≤ l ≤ L in the order of :func:`_packed`, normalized to ∫ P̄² dz = 1 with the
    Condon–Shortley phase (those of scipy.special.assoc_legendre_p_all(norm=True)), and with
    ``derivative`` of dP̄_l^m/dθ (else None). The standard forward recurrences (Holmes &
    Featherstone, J. Geodesy 76, 279 (2002)), for each order m up the degrees: P̄_0^0 = 1/√2,
    P̄_m^m = −√((2m+1)/2m) sinθ P̄_(m−1)^(m−1), P̄_(m+1)^m = √(2m+3) z P̄_m^m,
    P̄_l^m = a (z P̄_(l−1)^m − b P̄_(l−2)^m), a = √((4l²−1)/(l²−m²)), b = √(((l−1)²−m²)/(4(l−1)²−1));
    the θ derivatives by differentiating them (no division by sin θ)."""
    s = np.sqrt(1.0 - z * z)
    p = np.empty(((degree + 1) * (degree + 2) // 2, len(z)))
    d = np.empty_like(p) if derivative else None
    pmm = np.full(len(z), np.sqrt(0.5))
    dmm = np.zeros(len(z))
    for m in range(degree + 1):
        if m > 0:
            q = -np.sqrt((2.0 * m + 1.0) / (2.0 * m)) * pmm  # P̄_m^m / sin θ
            pmm = q * s
            if derivative:
                dmm = m * z * q
        row = _packed(m, m, degree)
        p[row] = pmm
        if derivative:
            d[row] = dmm
        if m == degree:
            break
        c = np.sqrt(2.0 * m + 3.0)
        np.multiply(c * z, pmm, out=p[row + 1])
        if derivative:
            d[row + 1] = c * (z * dmm - s * pmm)
        for l in range(m + 2, degree + 1):
            a = np.sqrt((4.0 * l * l - 1.0) / (l * l - m * m))
            b = np.sqrt(((l - 1.0) ** 2 - m * m) / (4.0 * (l - 1.0) ** 2 - 1.0))
            k = row + l - m
            if derivative:
                d[k] = a * (z * d[k - 1] - s * p[k - 1] - b * d[k - 2])
            np.multiply(z, p[k - 1], out=p[k])
            p[k] -= b * p[k - 2]
            p[k] *= a
    return p, d


def _cos_theta(theta: np.ndarray) -> np.ndarray:
    """z = cos θ a hair inside ±1, the points where the values have always been taken (scipy 1.17
    returned unnormalized values at exactly ±1)."""
    return np.clip(np.cos(theta), -1.0 + 1e-15, 1.0 - 1e-15)


def _order_factor(m):
    """The factor of order m's real SH over its Legendre function: √2 (−1)^m / √(2π), 1/√(2π) for m = 0."""
    m = np.abs(m)
    return np.where(m == 0, 1.0, np.sqrt(2.0) * (-1.0) ** m) / np.sqrt(2.0 * np.pi)


def _packed(l: int, m: int, degree: int) -> int:
    """Row of (l, m), 0 ≤ m ≤ l ≤ degree, in :func:`_legendre_rows` (by order m, then degree l)."""
    return m * (degree + 1) - m * (m - 1) // 2 + (l - m)


@lru_cache(maxsize=8)
def _columns(degree: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each real-SH column k = (l, m) of :func:`_lm`: its row (l, |m|) in
    :func:`_legendre_rows`, its factor √2 (−1)^m / √(2π) (1/√(2π) for m = 0), and its row in
    :func:`_trig_rows`."""
    l, m = _lm(degree)
    rows = np.array([_packed(int(a), int(abs(b)), degree) for a, b in zip(l, m)])
    return rows, _order_factor(m), np.where(m >= 0, m, degree + 1 - m)


def _factor_rows(theta: np.ndarray, degree: int, derivative: bool = False):
    """(K, N) rows of :func:`legendre_factors` (and of their θ derivatives, or None)."""
    rows, scale, _ = _columns(degree)
    p, d = _legendre_rows(_cos_theta(theta), degree, derivative)
    y = p[rows]
    y *= scale[:, None]
    if not derivative:
        return y, None
    dy = d[rows]
    dy *= scale[:, None]
    return y, dy


def legendre_factors(theta: np.ndarray, degree: int, derivative: bool = False):
    """(N, K): the θ factor of each real SH, Y_l^|m|(θ, 0)·(√2 (−1)^m for m ≠ 0) (normalized
    associated Legendre functions, Condon–Shortley phase: :func:`_legendre_rows`); with
    ``derivative`` also its θ derivative, as a pair. The one normalisation of the package's real SH."""
    y, dy = _factor_rows(theta, degree, derivative)
    return (y.T, dy.T) if derivative else y.T


def _cos_sin(phi: np.ndarray, degree: int) -> np.ndarray:
    """(2(L+1), N): cos(kφ) for k = 0..L, then sin(kφ), by the Chebyshev recurrences
    cos kφ = 2cosφ cos(k−1)φ − cos(k−2)φ (the same for sin)."""
    both = np.empty((2 * (degree + 1), len(phi)))
    c, s = both[:degree + 1], both[degree + 1:]
    c[0], s[0] = 1.0, 0.0
    if degree >= 1:
        c[1], s[1] = np.cos(phi), np.sin(phi)
    two_cos = 2.0 * c[min(degree, 1)]
    for k in range(2, degree + 1):
        np.multiply(two_cos, c[k - 1], out=c[k])
        c[k] -= c[k - 2]
        np.multiply(two_cos, s[k - 1], out=s[k])
        s[k] -= s[k - 2]
    return both


def _trig_rows(phi: np.ndarray, degree: int) -> np.ndarray:
    """(K, N) rows cos(mφ) for m ≥ 0, sin(|m|φ) for m < 0, in the columns' order of :func:`_lm`."""
    return _cos_sin(phi, degree)[_columns(degree)[2]]


def _trig_part(phi: np.ndarray, degree: int) -> np.ndarray:
    """(N, K): cos(mφ) for m ≥ 0, sin(|m|φ) for m < 0."""
    return _trig_rows(phi, degree).T


@lru_cache(maxsize=8)
def _block_columns(degree: int) -> np.ndarray:
    """The :func:`_lm` column of each row of :func:`_sh_blocks`: by order, m = 0..L then
    m = −1..−L, each for l = |m|..L."""
    col = [l * l + l + m for m in range(degree + 1) for l in range(m, degree + 1)]
    col += [l * l + l - m for m in range(1, degree + 1) for l in range(m, degree + 1)]
    return np.array(col, dtype=np.int64)


def _sh_blocks(theta: np.ndarray, phi: np.ndarray, degree: int) -> np.ndarray:
    """(K, N) real spherical harmonics, rows in the order of :func:`_block_columns` (each order's
    rows one product of its Legendre rows and its cos/sin row: no gathers)."""
    p, _ = _legendre_rows(_cos_theta(theta), degree, False)
    t = _cos_sin(phi, degree)
    out = np.empty(((degree + 1) ** 2, len(theta)))
    row = 0
    for sign in (1, -1):
        for m in range(0 if sign > 0 else 1, degree + 1):
            k, n = _packed(m, m, degree), degree + 1 - m
            f = float(_order_factor(m))
            np.multiply(p[k:k + n], (f * t[m if sign > 0 else degree + 1 + m])[None, :], out=out[row:row + n])
            row += n
    return out


def _sh_rows(theta: np.ndarray, phi: np.ndarray, degree: int) -> np.ndarray:
    """(K, N) rows of :func:`real_sph_harm`, in the order of :func:`_lm`."""
    out = np.empty(((degree + 1) ** 2, len(theta)))
    out[_block_columns(degree)] = _sh_blocks(theta, phi, degree)
    return out


def real_sph_harm(theta: np.ndarray, phi: np.ndarray, degree: int) -> np.ndarray:
    """(N, (degree+1)²) orthonormal real spherical harmonics at polar angle θ, azimuth φ."""
    return _sh_rows(theta, phi, degree).T


def fit_radius_sh(vertices_um: np.ndarray, degree: int = FIT_DEGREE, center_um=None):
    """Least-squares real-SH fit of r(θ, φ) about ``center_um`` (default: vertex centroid).
    Returns (center, coefficients, degree used, rms residual in µm)."""
    v = np.asarray(vertices_um, dtype=np.float64)
    c = v.mean(axis=0) if center_um is None else np.asarray(center_um, dtype=np.float64)
    rel = v - c
    r = np.linalg.norm(rel, axis=1)
    theta = np.arccos(np.clip(rel[:, 2] / r, -1.0, 1.0))
    phi = np.arctan2(rel[:, 1], rel[:, 0])
    deg = fit_degree_for(len(v), degree)
    rows = _sh_blocks(theta, phi, deg)  # (K, N), by order
    # normal equations (well conditioned for points spread over the sphere; the Gram matrix by a
    # symmetric rank-k update, Cholesky), lstsq as fallback
    gram = blas.dsyrk(1.0, rows.T, trans=1, lower=1)
    try:
        fit = linalg.cho_solve(linalg.cho_factor(gram, lower=True, check_finite=False), rows @ r,
                               check_finite=False)
        if not np.all(np.isfinite(fit)):
            raise np.linalg.LinAlgError("non-finite fit")
    except np.linalg.LinAlgError:
        fit, *_ = np.linalg.lstsq(rows.T, r, rcond=None)
    rms = float(np.sqrt(np.mean((fit @ rows - r) ** 2)))
    coef = np.empty_like(fit)
    coef[_block_columns(deg)] = fit
    return c, coef, deg, rms


@lru_cache(maxsize=8)
def _grid(degree: int, n_theta: int, n_phi: int):
    theta = np.linspace(0.0, np.pi, n_theta)
    phi = np.linspace(-np.pi, np.pi, n_phi, endpoint=False)
    lp = legendre_factors(theta, degree)         # (nθ, K)
    tp = _trig_part(phi, degree)                 # (nφ, K)
    _, m = _lm(degree)
    onehot = (m[:, None] == np.arange(-degree, degree + 1)[None, :]).astype(float)  # (K, 2L+1)
    trig_m = (tp @ onehot / np.maximum(onehot.sum(axis=0), 1)[None, :]).T        # (2L+1, nφ)
    return theta, phi, lp, onehot, trig_m


#: the extremes are looked for on every COARSE-th line of the (θ, φ) grid first, then on the full
#: grid within WINDOW lines of the coarse one (the whole grid where the peak leaves that window)
COARSE, WINDOW = 4, 8


def _grid_extents(center, coef, degree, n_theta=361, n_phi=720) -> list[float]:
    """The extents along x, y, z of the fitted surface r(θ, φ): the largest minus the smallest
    value of each coordinate on a 361 × 720 (θ, φ) grid, each refined by a parabola through its
    grid neighbours in θ and φ. The grid is evaluated only around the extremes of its every
    COARSE-th line (the same grid points: the same extremes unless two peaks differ by less than
    the coarse lines resolve)."""
    theta, phi, lp, onehot, trig_m = _grid(degree, n_theta, n_phi)
    a = (lp * coef[None, :]) @ onehot  # (nθ, 2L+1): r = a @ trig_m

    def coordinate(axis, ii, jj):
        r = a[ii] @ trig_m[:, jj]
        if axis == 2:
            return center[2] + r * np.cos(theta[ii])[:, None] * np.ones(len(jj))[None, :]
        trig = np.cos(phi[jj]) if axis == 0 else np.sin(phi[jj])
        return center[axis] + r * np.sin(theta[ii])[:, None] * trig[None, :]

    def peak(axis, sign, i0, j0, half):
        """The refined largest sign·coordinate within ``half`` lines of grid point (i0, j0);
        None when it lies on the window's edge (off the grid's poles)."""
        ii = np.arange(max(i0 - half, 0), min(i0 + half, n_theta - 1) + 1)
        jj = (j0 + np.arange(-half, half + 1)) % n_phi
        w = sign * coordinate(axis, ii, jj)
        k, m = np.unravel_index(np.argmax(w), w.shape)
        pole = ii[k] in (0, n_theta - 1)
        if pole:  # the whole row of the pole (its values differ by round-off alone)
            row = sign * coordinate(axis, ii[k:k + 1], np.arange(n_phi))[0]
            m = int(np.argmax(row))
            w, k, m = row[None, (m + np.arange(-1, 2)) % n_phi], 0, 1
        elif not (0 < k < len(ii) - 1 and 0 < m < len(jj) - 1):
            return None
        best, corr = w[k, m], 0.0
        for lo, hi in ([] if pole else [(w[k - 1, m], w[k + 1, m])]) + [(w[k, m - 1], w[k, m + 1])]:
            den = lo - 2 * best + hi
            if den < 0:
                corr += -0.125 * (hi - lo) ** 2 / den
        return sign * (best + corr)

    coarse_i, coarse_j = np.arange(0, n_theta, COARSE), np.arange(0, n_phi, COARSE)
    out = []
    for axis in range(3):
        g = coordinate(axis, coarse_i, coarse_j)
        ends = []
        for sign in (1.0, -1.0):
            i, j = np.unravel_index(np.argmax(sign * g), g.shape)
            end = peak(axis, sign, coarse_i[i], coarse_j[j], WINDOW)
            if end is None:  # the peak leaves the window: the whole grid, then around its peak
                full = sign * coordinate(axis, np.arange(n_theta), np.arange(n_phi))
                i, j = np.unravel_index(np.argmax(full), full.shape)
                end = peak(axis, sign, i, j, 1)
            ends.append(end)
        out.append(ends[0] - ends[1])
    return out


def smooth_extents_um(vertices_um: np.ndarray, degree: int = FIT_DEGREE) -> dict:
    """Extents (µm) along x, y, z of the degree-12 real-SH fit of r(θ, φ) about the vertex
    centroid — ``major_axis_um`` (x), ``minor_axis_um`` (y), ``z_extent_um`` — beside the raw
    vertex extents ``*_vertices_um``, the fit degree and its rms residual ``fit_rms_um``. The
    last few shapes' results are kept (a run measures its rest shape and its first row on the
    same positions, and every run of a sweep the same rest shape)."""
    v = np.ascontiguousarray(vertices_um, dtype=np.float64)
    return dict(_smooth_extents_of(v.tobytes(), v.shape, degree))


@lru_cache(maxsize=8)
def _smooth_extents_of(data: bytes, shape: tuple, degree: int) -> dict:
    v = np.frombuffer(data, dtype=np.float64).reshape(shape)
    c, coef, deg, rms = fit_radius_sh(v, degree)
    ext = _grid_extents(c, coef, deg)
    raw = v.max(axis=0) - v.min(axis=0)
    return {
        "major_axis_um": float(ext[0]), "minor_axis_um": float(ext[1]), "z_extent_um": float(ext[2]),
        "major_axis_vertices_um": float(raw[0]), "minor_axis_vertices_um": float(raw[1]),
        "z_extent_vertices_um": float(raw[2]), "fit_degree": deg, "fit_rms_um": rms,
    }


#: the smooth fit describes a surface only if it is star-shaped about its volume centroid with
#: every face's normal within this angle of the radial direction, and its radius varies by at most
#: this ratio (a near-sphere): r(θ, φ) is then single-valued and resolved by degree 12
SMOOTH_MAX_NORMAL_ANGLE_DEG = 60.0
SMOOTH_MAX_RADIUS_RATIO = 2.0


def smooth_fit_applies(vertices_um: np.ndarray, faces: np.ndarray) -> bool:
    """True when the spherical-harmonic extents are valid for this shape (the rule above); False
    for the biconcave cell (radius ratio ≈ 10) or any surface a ray from the centroid crosses twice."""
    v = np.asarray(vertices_um, dtype=np.float64)
    c = volume_centroid_um(v, faces)
    n, _ = face_normals_areas(v, faces)
    d = v[faces].mean(axis=1) - c
    cos = np.einsum("ij,ij->i", n, d) / np.maximum(np.linalg.norm(d, axis=1), 1e-300)
    r = np.linalg.norm(v - c, axis=1)
    return bool(cos.min() > np.cos(np.radians(SMOOTH_MAX_NORMAL_ANGLE_DEG))
                and r.max() <= SMOOTH_MAX_RADIUS_RATIO * r.min())


def extents_um(vertices_um: np.ndarray, smooth: bool) -> dict:
    """The extents of :func:`smooth_extents_um` when ``smooth`` (decide once per run, on the rest
    shape, with :func:`smooth_fit_applies`), else the vertex extents under the same keys;
    ``extent_measure`` says which ("smooth-fit" or "vertices")."""
    if smooth:
        return {**smooth_extents_um(vertices_um), "extent_measure": "smooth-fit"}
    raw = vertex_extents_um(vertices_um)
    out = {"major_axis_um": float(raw[0]), "minor_axis_um": float(raw[1]), "z_extent_um": float(raw[2])}
    out.update({f"{k[:-3]}_vertices_um": v for k, v in out.items()})
    return {**out, "fit_degree": None, "fit_rms_um": None, "extent_measure": "vertices"}


def pull_diameters_um(vertices_um: np.ndarray, axis=(1.0, 0.0, 0.0), n_directions: int = 360) -> dict:
    """The diameters of a cell pulled along ``axis`` (µm): ``axial_diameter_um``, the vertices'
    extent along it; ``transverse_diameter_um``, the largest extent across it (the widest caliper
    of the shape projected on the plane normal to the axis, over ``n_directions`` directions —
    the width measured in the image of a cell lying flat, Mills et al. 2004)."""
    x = np.asarray(vertices_um, dtype=np.float64)
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    helper = np.array([0.0, 0.0, 1.0]) if abs(a[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    e1 = np.cross(a, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)
    ang = np.linspace(0.0, np.pi, n_directions, endpoint=False)
    s = x @ a
    width = _widths(x, e1, e2, ang)
    k = int(np.argmax(width))
    return {"axial_diameter_um": float(s.max() - s.min()), "transverse_diameter_um": float(width[k]),
            "transverse_direction": (np.cos(ang[k]) * e1 + np.sin(ang[k]) * e2).tolist()}


#: directions on the full circle whose extreme points bound every direction's support from below
#: (:func:`_widths`)
SUPPORT_SAMPLES = 32


def _widths(x: np.ndarray, e1: np.ndarray, e2: np.ndarray, ang: np.ndarray) -> np.ndarray:
    """max − min of x·(cos α e1 + sin α e2) over the points ``x`` for each angle α of ``ang``,
    from the points that can be extreme: with P the points projected on (e1, e2) about their
    mean, a point with |P| below h_min, the least over all directions u of the support
    h(u) = max u·P, is extreme in none (u·P ≤ |P| < h(u)); h(u) ≥ max u·E over the extreme
    points E of SUPPORT_SAMPLES directions, so the minimum of that bound over ``ang`` and its
    opposites (less a round-off margin) keeps every extreme point — the result of all points."""
    basis = np.stack([e1, e2])
    p = (x - x.mean(axis=0)) @ basis.T
    beta = np.linspace(0.0, 2.0 * np.pi, SUPPORT_SAMPLES, endpoint=False)
    extreme = p[np.argmax(p @ np.stack([np.cos(beta), np.sin(beta)]), axis=0)]        # (S, 2)
    full = np.concatenate([ang, ang + np.pi])
    h_min = float(np.min(np.max(np.stack([np.cos(full), np.sin(full)], axis=1) @ extreme.T, axis=1)))
    keep = np.einsum("ij,ij->i", p, p) >= (h_min * (1.0 - 1e-9)) ** 2 if h_min > 0 else slice(None)
    proj = x[keep] @ (np.cos(ang)[:, None] * e1[None, :] + np.sin(ang)[:, None] * e2[None, :]).T
    return proj.max(axis=0) - proj.min(axis=0)


def vertex_extents_um(vertices_um: np.ndarray) -> np.ndarray:
    v = np.asarray(vertices_um, dtype=np.float64)
    return v.max(axis=0) - v.min(axis=0)


def volume_um3(vertices_um: np.ndarray, faces: np.ndarray) -> float:
    """Enclosed volume (µm³), float64."""
    return signed_volume_um3(vertices_um, faces)


def area_um2(vertices_um: np.ndarray, faces: np.ndarray) -> float:
    """Surface area (µm²), float64."""
    return float(face_normals_areas(vertices_um, faces)[1].sum())


def force_residual(forces_pN: np.ndarray, Eh_uN_per_m: float, mean_edge_um: float) -> float:
    """Largest vertex force (pN) relative to Eh × mean edge length (the solver's convergence
    measure, ``solver.force_tolerance``)."""
    f = np.asarray(forces_pN, dtype=np.float64)
    return float(np.sqrt(np.max(np.einsum("ij,ij->i", f, f))) / (Eh_uN_per_m * mean_edge_um))


def legendre_amplitudes(rest_um: np.ndarray, current_um: np.ndarray, axis=(0.0, 0.0, 1.0), degree: int = 8,
                        center_um=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Least-squares amplitudes a_n (µm), n = 0..degree, of the radial displacement
    w = (x − X)·X̂ at the material points, w(θ) ≈ Σ a_n P_n(cos θ), θ the rest angle about ``axis``
    (the modal comparison of docs/physics.md §8)."""
    X = np.asarray(rest_um, dtype=np.float64) - np.asarray(center_um)
    x = np.asarray(current_um, dtype=np.float64) - np.asarray(center_um)
    n_hat = X / np.linalg.norm(X, axis=1)[:, None]
    w = np.einsum("ij,ij->i", x - X, n_hat)
    a = np.asarray(axis, dtype=np.float64)
    cos_t = n_hat @ (a / np.linalg.norm(a))
    basis = np.stack([special.eval_legendre(n, cos_t) for n in range(degree + 1)], axis=1)
    coef, *_ = np.linalg.lstsq(basis, w, rcond=None)
    return coef
