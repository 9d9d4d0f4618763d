"""An independent NumPy implementation of the multi-event ray tracer (docs/physics.md §4).

Vectorized over rays, one generation of branches at a time, with a pluggable intersection:
the exact sphere (analytic roots, exact normals) for the tests, or trimesh's ray API (embree
backend when ``embreex`` is installed) for the speed comparison in ``benchmarks/``.
"""

from __future__ import annotations

import numpy as np

PN_PER_MW = 1e-3 / 299_792_458.0 * 1e12


def sphere_intersector(center, radius):
    """Nearest hit t > 0 of rays with the sphere, the outward normal there (nan where none)."""
    c = np.asarray(center, dtype=np.float64)

    def intersect(o, d):
        oc = o - c
        b = np.einsum("ij,ij->i", oc, d)
        disc = b * b - (np.einsum("ij,ij->i", oc, oc) - radius * radius)
        ok = disc > 0
        sq = np.sqrt(np.where(ok, disc, 0.0))
        t1, t2 = -b - sq, -b + sq
        t = np.where(t1 > 1e-12, t1, np.where(t2 > 1e-12, t2, np.inf))
        t = np.where(ok, t, np.inf)
        hit = np.isfinite(t)
        x = o + np.where(hit, t, 0.0)[:, None] * d
        normal = (x - c) / radius
        return hit, x, normal

    return intersect


def trimesh_intersector(mesh, caster=None, with_weights=False):
    """Nearest hit of rays with a trimesh mesh through ``caster`` (default ``mesh.ray``: embree
    when ``embreex`` is installed, trimesh's own triangle caster otherwise): the hit, the point and
    the normal; ``with_weights`` adds the hit face's three vertex indices and the point's
    barycentric weights on them (for the vertex forces of :func:`trace`)."""
    face_normals = np.asarray(mesh.face_normals)
    faces = np.asarray(mesh.faces)
    triangles = np.asarray(mesh.triangles)
    caster = mesh.ray if caster is None else caster

    def intersect(o, d):
        hit = np.zeros(len(o), dtype=bool)
        x = np.zeros_like(o)
        normal = np.zeros_like(o)
        tri, ray, loc = caster.intersects_id(o, d, multiple_hits=False, return_locations=True)
        hit[ray] = True
        x[ray] = loc
        normal[ray] = face_normals[tri]
        if not with_weights:
            return hit, x, normal
        corners = np.zeros((len(o), 3), dtype=np.int64)
        weights = np.zeros((len(o), 3))
        corners[ray] = faces[tri]
        a, b, c = triangles[tri, 0], triangles[tri, 1], triangles[tri, 2]
        n = np.cross(b - a, c - a)
        nn = np.einsum("ij,ij->i", n, n)
        wa = np.einsum("ij,ij->i", np.cross(c - b, loc - b), n) / nn
        wb = np.einsum("ij,ij->i", np.cross(a - c, loc - c), n) / nn
        weights[ray] = np.stack([wa, wb, 1.0 - wa - wb], axis=1)
        return hit, x, normal, corners, weights

    return intersect


def trace(intersect, origins, directions, efields, power_mW, n_out, n_in, max_events=6,
          min_power_fraction=1e-4, offset_um=1e-5, vertex_force_pN=None):
    """Forces (pN) per ray, momentum carried away per ray, dropped power, events — same rules as
    ``kernels/optics.py``: Fresnel s/p split with the E-field, Minkowski flux n·P/c. With an
    intersector that gives the hit face's vertices and weights (:func:`trimesh_intersector` with
    ``with_weights``),
    each event's force is also added to ``vertex_force_pN`` (V, 3) by the hit's barycentric weights."""
    n_rays = len(power_mW)
    o = np.asarray(origins, float)
    d = np.asarray(directions, float)
    e = np.asarray(efields, float)
    p = np.asarray(power_mW, float)
    n = np.full(n_rays, float(n_out))
    depth = np.zeros(n_rays, dtype=int)
    rid = np.arange(n_rays)
    threshold = min_power_fraction * np.asarray(power_mW, float)
    force = np.zeros((n_rays, 3))
    out = np.zeros((n_rays, 3))
    dropped = np.zeros(n_rays)
    events = 0
    while len(p):
        hit, x, normal, *where = intersect(o, d)
        leave = ~hit | (depth >= max_events)
        np.add.at(out, rid[leave], PN_PER_MW * (p * n)[leave, None] * d[leave])
        np.add.at(dropped, rid[hit & (depth >= max_events)], p[hit & (depth >= max_events)])
        k = ~leave
        o, d, e, p, n, depth, rid, x, normal = (a[k] for a in (o, d, e, p, n, depth, rid, x, normal))
        corners, weights = (w[k] for w in where) if where else (None, None)
        events += len(p)
        entering = np.einsum("ij,ij->i", normal, d) <= 0
        m = np.where(entering[:, None], normal, -normal)
        na = np.where(entering, n_out, n_in)
        nb = np.where(entering, n_in, n_out)
        cos_i = np.clip(-np.einsum("ij,ij->i", m, d), 0, 1)
        eta = na / nb
        sin2_t = eta**2 * (1 - cos_i**2)
        tir = sin2_t >= 1
        cos_t = np.sqrt(np.clip(1 - sin2_t, 0, 1))
        s = np.cross(d, m)
        sl = np.linalg.norm(s, axis=1)
        alt = np.cross(d, e)
        s = np.where((sl > 1e-12)[:, None], s / np.maximum(sl, 1e-300)[:, None],
                     alt / np.linalg.norm(alt, axis=1)[:, None])
        es = np.einsum("ij,ij->i", e, s)
        ep = np.einsum("ij,ij->i", e, np.cross(s, d))
        rs = (na * cos_i - nb * cos_t) / (na * cos_i + nb * cos_t)
        rp = (nb * cos_i - na * cos_t) / (nb * cos_i + na * cos_t)
        ts = 2 * na * cos_i / (na * cos_i + nb * cos_t)
        tp = 2 * na * cos_i / (nb * cos_i + na * cos_t)
        refl = np.where(tir, 1.0, es**2 * rs**2 + (1 - es**2) * rp**2)
        trans = 1 - refl
        d_r = d + 2 * cos_i[:, None] * m
        d_r /= np.linalg.norm(d_r, axis=1)[:, None]
        d_t = eta[:, None] * d + (eta * cos_i - cos_t)[:, None] * m
        d_t /= np.maximum(np.linalg.norm(d_t, axis=1), 1e-300)[:, None]
        f = PN_PER_MW * p[:, None] * (na[:, None] * d - (refl * na)[:, None] * d_r - (trans * nb)[:, None] * d_t)
        np.add.at(force, rid, f)
        if vertex_force_pN is not None:
            np.add.at(vertex_force_pN, corners.ravel(), (weights[:, :, None] * f[:, None, :]).reshape(-1, 3))

        def unit(v):
            return v / np.maximum(np.linalg.norm(v, axis=1), 1e-300)[:, None]

        rs_, rp_ = np.where(tir, 1.0, rs), np.where(tir, 1.0, rp)
        e_r = unit(rs_[:, None] * es[:, None] * s + rp_[:, None] * ep[:, None] * np.cross(s, d_r))
        e_t = unit(ts[:, None] * es[:, None] * s + tp[:, None] * ep[:, None] * np.cross(s, d_t))
        children = []
        for cp, cd, ce, cn, co in ((trans * p, d_t, e_t, nb, x - offset_um * m),
                                   (refl * p, d_r, e_r, na, x + offset_um * m)):
            keep = cp > 0
            low = keep & (cp < threshold[rid])
            np.add.at(out, rid[low], PN_PER_MW * (cp * cn)[low, None] * cd[low])
            np.add.at(dropped, rid[low], cp[low])
            keep &= ~low
            children.append((co[keep], cd[keep], ce[keep], cp[keep], cn[keep], depth[keep] + 1, rid[keep]))
        o, d, e, p, n, depth, rid = (np.concatenate([c[i] for c in children]) for i in range(7))
    return force, out, dropped, events
