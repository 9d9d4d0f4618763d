"""Bending: Jülicher's edge-based discrete mean curvature with per-vertex rest values.

Discretization (Jülicher 1996; Bian, Litvinov & Koumoutsakos 2020 "Bending models of lipid
bilayer membranes"): on each vertex i the integrated mean curvature is
M_i = ¼ Σ_{edges e ∋ i} ℓ_e θ_e (θ_e the signed dihedral angle between the outward normals of the
two faces of e, positive where the surface is convex), the vertex area is A_i = Σ_{faces ∋ i} A_f/3,
H_i = M_i/A_i, and the energy is

    E = Σ_i 2κ (H_i − H0_i)² A_i  = Σ_i 2κ (M_i − H0_i A_i)² / A_i,

the discrete form of (κ/2)∫(2H − 2H0)² dA (docs/physics.md §5) with H0_i = H_i of the rest shape.
Passes: dihedral angles, M and the vertex areas (edges), per-vertex coefficients, then the forces
of the curvature part (edges) and of the area part (faces).
Edge data: ``edges[e] = (a, b)``, ``opposite[e] = (c, d)`` with faces (a, b, c) and (b, a, d)
wound outward. Units: µm, κ in pN·µm, forces pN, energy pN·µm.
"""

from __future__ import annotations

from typing import Any

import warp as wp

from .common import overload, triangle_area_gradient

wp.set_module_options({"enable_backward": False})  # forward only: nothing here is differentiated


@wp.func
def _dihedral(e: Any, l: Any, n1: Any, n2: Any):
    """Signed dihedral angle of edge e = b − a (length l) between faces (a, b, c) and (b, a, d)
    of normals n1 = e × (c − a), n2 = (a − b) × (d − b): atan2(s, c) of s = (n1 × n2)·ê,
    c = n1·n2, taken as atan(s/c) where c > |s| (|θ| < 45°, the smooth surface: within an ulp of
    atan2 at half its cost on the CPU)."""
    s = wp.dot(wp.cross(n1, n2), e) / l
    co = wp.dot(n1, n2)
    if co > wp.abs(s):
        return wp.atan(s / co)
    return wp.atan2(s, co)


@wp.kernel
def bending_edge_curvature(
    x: wp.array(dtype=Any),
    edges: wp.array(dtype=wp.vec2i),
    opposite: wp.array(dtype=wp.vec2i),
    mean_curvature_int: wp.array(dtype=Any),
    vertex_area: wp.array(dtype=Any),
    theta: wp.array(dtype=Any),
):
    """θ_e of each edge, M_i += ¼ ℓθ and A_i += (A_f1 + A_f2)/6 on both of its ends (each face
    of a vertex reaches it through two of its edges: A_i = Σ A_f/3); M and A zeroed by the
    caller."""
    ei = wp.tid()
    ia = edges[ei][0]
    ib = edges[ei][1]
    a = x[ia]
    b = x[ib]
    e = b - a
    l = wp.length(e)
    if l < type(l)(1.0e-12):
        theta[ei] = type(l)(0.0)
        return
    n1 = wp.cross(e, x[opposite[ei][0]] - a)
    n2 = wp.cross(a - b, x[opposite[ei][1]] - b)
    th = _dihedral(e, l, n1, n2)
    theta[ei] = th
    m = type(l)(0.25) * l * th
    a6 = (wp.length(n1) + wp.length(n2)) / type(l)(12.0)
    wp.atomic_add(mean_curvature_int, ia, m)
    wp.atomic_add(mean_curvature_int, ib, m)
    wp.atomic_add(vertex_area, ia, a6)
    wp.atomic_add(vertex_area, ib, a6)


@wp.kernel
def bending_coefficients(
    mean_curvature_int: wp.array(dtype=Any),
    vertex_area: wp.array(dtype=Any),
    rest_curvature: wp.array(dtype=Any),
    kappa: Any,
    coef_m: wp.array(dtype=Any),
    coef_a: wp.array(dtype=Any),
):
    """∂E_i/∂M_i = 4κh and ∂E_i/∂A_i = −2κh(2H0 + h), with h = M_i/A_i − H0_i."""
    i = wp.tid()
    a = vertex_area[i]
    if a < type(kappa)(1.0e-18):
        coef_m[i] = type(kappa)(0.0)
        coef_a[i] = type(kappa)(0.0)
        return
    h0 = rest_curvature[i]
    h = mean_curvature_int[i] / a - h0
    coef_m[i] = type(kappa)(4.0) * kappa * h
    coef_a[i] = type(kappa)(-2.0) * kappa * h * (type(kappa)(2.0) * h0 + h)


@wp.kernel
def bending_edge_force(
    x: wp.array(dtype=Any),
    edges: wp.array(dtype=wp.vec2i),
    opposite: wp.array(dtype=wp.vec2i),
    theta: wp.array(dtype=Any),
    coef_m: wp.array(dtype=Any),
    f: wp.array(dtype=Any),
):
    """f −= Σ_i ∂E/∂M_i ∂M_i/∂x, edge by edge: ∂(ℓθ) = θ ∂ℓ + ℓ ∂θ with the dihedral-angle
    gradients of Bridson et al. 2003 / Wardetzky et al. 2007."""
    ei = wp.tid()
    ia = edges[ei][0]
    ib = edges[ei][1]
    ic = opposite[ei][0]
    i_d = opposite[ei][1]
    a = x[ia]
    b = x[ib]
    c = x[ic]
    d = x[i_d]
    e = b - a
    l = wp.length(e)
    n1 = wp.cross(e, c - a)
    n2 = wp.cross(a - b, d - b)
    q1 = wp.dot(n1, n1)
    q2 = wp.dot(n2, n2)
    tiny = type(l)(1.0e-24)
    if l < type(l)(1.0e-12) or q1 < tiny or q2 < tiny:
        return
    th = theta[ei]
    eu = e / l
    wm = type(l)(0.25) * (coef_m[ia] + coef_m[ib])
    m1 = n1 * (wm * l / q1)
    m2 = n2 * (wm * l / q2)
    ga = m1 * (-wp.dot(c - b, eu)) + m2 * (-wp.dot(d - b, eu)) - eu * (wm * th)
    gb = m1 * wp.dot(c - a, eu) + m2 * wp.dot(d - a, eu) + eu * (wm * th)
    gc = -l * m1
    gd = -l * m2
    wp.atomic_add(f, ia, -ga)
    wp.atomic_add(f, ib, -gb)
    wp.atomic_add(f, ic, -gc)
    wp.atomic_add(f, i_d, -gd)


@wp.kernel
def bending_face_force(x: wp.array(dtype=Any), faces: wp.array(dtype=wp.vec3i), coef_a: wp.array(dtype=Any),
                       f: wp.array(dtype=Any)):
    """f −= Σ_i ∂E/∂A_i ∂A_i/∂x, face by face (A_i = Σ A_f/3)."""
    t = wp.tid()
    i = faces[t][0]
    j = faces[t][1]
    k = faces[t][2]
    p0 = x[i]
    p1 = x[j]
    p2 = x[k]
    n = wp.cross(p1 - p0, p2 - p0)
    twice = wp.length(n)
    if twice < type(twice)(1.0e-18):
        return
    w = (coef_a[i] + coef_a[j] + coef_a[k]) / (type(twice)(3.0) * twice)
    wp.atomic_add(f, i, -triangle_area_gradient(p0, p1, p2, n) * w)
    wp.atomic_add(f, j, -triangle_area_gradient(p1, p2, p0, n) * w)
    wp.atomic_add(f, k, -triangle_area_gradient(p2, p0, p1, n) * w)


@wp.kernel
def bending_energy(
    mean_curvature_int: wp.array(dtype=Any),
    vertex_area: wp.array(dtype=Any),
    rest_curvature: wp.array(dtype=Any),
    kappa: Any,
    energy: wp.array(dtype=Any),
):
    """E_i = 2κ (M_i − H0_i A_i)²/A_i (pN·µm)."""
    i = wp.tid()
    a = vertex_area[i]
    if a < type(kappa)(1.0e-18):
        energy[i] = type(kappa)(0.0)
        return
    dm = mean_curvature_int[i] - rest_curvature[i] * a
    energy[i] = type(kappa)(2.0) * kappa * dm * dm / a


overload(bending_edge_curvature, x="v[]", mean_curvature_int="s[]", vertex_area="s[]", theta="s[]")
overload(bending_coefficients, mean_curvature_int="s[]", vertex_area="s[]", rest_curvature="s[]", kappa="s",
         coef_m="s[]", coef_a="s[]")
overload(bending_edge_force, x="v[]", theta="s[]", coef_m="s[]", f="v[]")
overload(bending_face_force, x="v[]", coef_a="s[]", f="v[]")
overload(bending_energy, mean_curvature_int="s[]", vertex_area="s[]", rest_curvature="s[]", kappa="s", energy="s[]")
