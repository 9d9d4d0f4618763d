"""Shared pieces of the membrane kernels: precision overloads and small geometric functions.

Every membrane kernel is generic in its floating-point type (``Any`` arguments) and is compiled
for float32 and float64 through :func:`overload`. Accumulators of global sums (volume, area,
reductions) are always float64.
"""

from __future__ import annotations

from typing import Any

import warp as wp

SCALARS = (wp.float32, wp.float64)
VEC3 = {wp.float32: wp.vec3f, wp.float64: wp.vec3d}
MAT22 = {wp.float32: wp.mat22f, wp.float64: wp.mat22d}


def overload(kernel, **kinds):
    """Register the float32 and float64 versions of a generic kernel.

    ``kinds`` maps each generic argument name to ``"s"`` (scalar), ``"v"`` (vec3), ``"s[]"`` (scalar array),
    ``"v[]"`` (vec3 array) or ``"m[]"`` (mat22 array)."""
    for s in SCALARS:
        table = {"s": s, "v": VEC3[s], "s[]": wp.array(dtype=s), "v[]": wp.array(dtype=VEC3[s]),
                 "m[]": wp.array(dtype=MAT22[s])}
        wp.overload(kernel, {name: table[kind] for name, kind in kinds.items()})
    return kernel


@wp.func
def triangle_area_gradient(p0: Any, p1: Any, p2: Any, n_unit: Any):
    """∂A/∂p0 of the triangle (p0, p1, p2) with unit normal ``n_unit``: ½ n × (p2 − p1)."""
    return wp.cross(n_unit, p2 - p1) * type(p0[0])(0.5)
