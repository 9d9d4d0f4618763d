"""Ray-optics radiation stress on a closed triangle mesh (docs/physics.md §4).

One thread per ray. Each ray is followed depth-first through interface events: at each hit the
Fresnel coefficients for the ray's polarization split it into a reflected and a transmitted
branch, the momentum change of the Minkowski flux n·P/c,

    F = (P/c)·(n_a d − R n_a d_r − T n_b d_t),

is the force on the face (Ashkin 1992; Bareil et al. 2006), deposited on the face's three
vertices with the hit's barycentric weights. Media are told apart by the side of the face that is
hit (outward winding), so nothing here assumes a sphere or a convex surface; each branch also
carries which side it is on, and a hit that contradicts it (a ray through a vertex or along an
edge slipping between two triangles, or grazing a vertex from the wrong side) is queried again
from origins shifted a few offsets across the ray, and if still contradictory passed through
without an event (``consistent_hit``, ``GHOST_BUDGET``); so is a child's hit within
``SAME_POINT`` offsets of the event it came from (the next face of the same vertex or edge: a
smooth surface is not met twice at one point).

Units: µm, mW, pN. ``PN_PER_MW`` = 1 mW / c in pN.
"""

import warp as wp

PN_PER_MW = 3.3356409519815204  # 1e-3 W / 299 792 458 m/s, in pN

STACK = 33  # pending branches per ray; a depth-first walk of depth ≤ 16 needs at most 17
RETRIES = 4  # re-queries from shifted origins when a hit contradicts the branch's side
GHOST_BUDGET = 16  # contradictory hits passed through per ray before the rest is dropped
DEGENERATE_BARY = 1.0e-5  # barycentric distance from a vertex below which a hit is on the vertex
RING_SAMPLES = 8  # queries around a hit on a vertex for the faces that share it
SAME_POINT = 10.0  # a child's hit closer than this many offsets to its parent's is the same point
stack_scalar = wp.types.vector(length=STACK, dtype=wp.float32)
stack_vec = wp.types.matrix(shape=(STACK, 3), dtype=wp.float32)


@wp.func
def any_perpendicular(d: wp.vec3):
    """A unit vector ⟂ d (d unit)."""
    a = wp.vec3(1.0, 0.0, 0.0)
    if wp.abs(d[0]) > 0.9:
        a = wp.vec3(0.0, 1.0, 0.0)
    return wp.normalize(wp.cross(d, a))


@wp.func
def unit_or(v: wp.vec3, fallback: wp.vec3):
    n = wp.length(v)
    if n > 1.0e-20:
        return v / n
    return fallback


@wp.func
def consistent_hit(found: bool, normal: wp.vec3, d: wp.vec3, inside: bool):
    """A query result agrees with the side the branch is on: from outside only a miss or a face
    seen from its front; from inside only a face seen from its back (a closed mesh)."""
    if not found:
        return not inside
    front = wp.dot(normal, d) <= 0.0
    return front != inside


@wp.kernel
def trace_rays(
    mesh: wp.uint64,
    indices: wp.array(dtype=wp.int32),
    ray_origin_um: wp.array(dtype=wp.vec3),
    ray_dir: wp.array(dtype=wp.vec3),
    ray_efield: wp.array(dtype=wp.vec3),
    ray_power_mW: wp.array(dtype=wp.float32),
    n_outside: float,
    n_inside: float,
    max_events: int,
    min_power_fraction: float,
    offset_um: float,
    max_t_um: float,
    torque_center_um: wp.vec3,
    convex: int,
    vertex_force_pN: wp.array(dtype=wp.vec3),
    face_force_pN: wp.array(dtype=wp.vec3),
    ray_force_pN: wp.array(dtype=wp.vec3),
    ray_torque_pN_um: wp.array(dtype=wp.vec3),
    ray_momentum_out_pN: wp.array(dtype=wp.vec3),
    ray_dropped_mW: wp.array(dtype=wp.float32),
    ray_events: wp.array(dtype=wp.int32),
):
    """Trace ray ``tid``; outputs: vertex/face forces (atomic), and per ray the force and torque it
    exerted, the momentum flux it carried away (escaped branches) or left untraced (dropped
    branches: below ``min_power_fraction`` of the ray's power, or past ``max_events``), the
    dropped power and the number of events. ``convex`` ≠ 0 (the host checked every dihedral) lets
    branches that leave the surface escape without a query."""
    tid = wp.tid()
    p0 = ray_power_mW[tid]
    st_o = stack_vec()
    st_d = stack_vec()
    st_e = stack_vec()
    st_p = stack_scalar()
    st_n = stack_scalar()
    st_k = stack_scalar()
    st_in = stack_scalar()
    st_o[0] = ray_origin_um[tid]
    st_d[0] = wp.normalize(ray_dir[tid])
    st_e[0] = wp.normalize(ray_efield[tid])
    st_p[0] = p0
    st_n[0] = n_outside
    st_k[0] = 0.0
    st_in[0] = 0.0
    sp = int(1)
    ghosts = int(0)
    force = wp.vec3(0.0)
    torque = wp.vec3(0.0)
    out = wp.vec3(0.0)
    dropped = float(0.0)
    events = int(0)
    threshold = min_power_fraction * p0
    while sp > 0:
        sp -= 1
        o = st_o[sp]
        d = st_d[sp]
        e = st_e[sp]
        p = st_p[sp]
        n_here = st_n[sp]
        depth = int(st_k[sp])
        inside = st_in[sp] > 0.5
        q = wp.mesh_query_ray(mesh, o, d, max_t_um)
        ok = consistent_hit(q.result, q.normal, d, inside)
        if not ok:
            # a vertex or an edge: ask again from origins shifted across the ray
            a = any_perpendicular(d)
            b = wp.cross(d, a)
            for attempt in range(RETRIES):
                if not ok:
                    ang = float(attempt) * 1.5707963 + 0.7853982
                    o_try = o + (4.0 * offset_um) * (wp.cos(ang) * a + wp.sin(ang) * b)
                    q_try = wp.mesh_query_ray(mesh, o_try, d, max_t_um)
                    if consistent_hit(q_try.result, q_try.normal, d, inside):
                        ok = True
                        q = q_try
                        o = o_try
        if ok and q.result and depth > 0 and q.t < SAME_POINT * offset_um:
            ok = False  # the branch re-hits the point it left (a vertex or an edge): no second event there
        if not ok:
            if q.result and ghosts < GHOST_BUDGET and sp < STACK:
                # grazing the mesh at a vertex or edge from the side it is not on: no interface crossed
                ghosts += 1
                st_o[sp] = o + (q.t + offset_um) * d
                sp += 1
                continue
            out += PN_PER_MW * p * n_here * d
            dropped += p
            continue
        if not q.result:
            out += PN_PER_MW * p * n_here * d
            continue
        if depth >= max_events:
            out += PN_PER_MW * p * n_here * d
            dropped += p
            continue
        events += 1
        normal = wp.normalize(q.normal)
        hit = o + q.t * d
        face = q.face
        i0 = indices[3 * face + 0]
        i1 = indices[3 * face + 1]
        i2 = indices[3 * face + 2]
        # media from the side that was hit: against the outward normal = entering the cell
        na = n_outside
        nb = n_inside
        entering = wp.dot(normal, d) <= 0.0
        surface_normal = normal
        w = 1.0 - q.u - q.v
        if wp.max(wp.max(q.u, q.v), w) > 1.0 - DEGENERATE_BARY:
            ra = any_perpendicular(d)
            rb = wp.cross(d, ra)
            acc = wp.vec3(0.0)
            for k in range(RING_SAMPLES):
                ang = float(k) * (6.2831853 / float(RING_SAMPLES))
                o_ring = o + (4.0 * offset_um) * (wp.cos(ang) * ra + wp.sin(ang) * rb)
                q_ring = wp.mesh_query_ray(mesh, o_ring, d, max_t_um)
                if q_ring.result:
                    n_ring = wp.normalize(q_ring.normal)
                    if (wp.dot(n_ring, d) <= 0.0) == entering:
                        acc += n_ring
            blend = unit_or(acc, normal)
            if (wp.dot(blend, d) <= 0.0) == entering:
                surface_normal = blend
        m = surface_normal
        if not entering:
            na = n_inside
            nb = n_outside
            m = -surface_normal
        cos_i = wp.clamp(-wp.dot(m, d), 0.0, 1.0)
        eta = na / nb
        sin2_t = eta * eta * (1.0 - cos_i * cos_i)
        s_axis = wp.cross(d, m)
        s_axis = unit_or(s_axis, unit_or(wp.cross(d, e), any_perpendicular(d)))
        es = wp.dot(e, s_axis)
        ep = wp.dot(e, wp.cross(s_axis, d))
        d_r = wp.normalize(d + 2.0 * cos_i * m)
        refl = float(1.0)
        cos_t = float(0.0)
        d_t = d
        e_r = unit_or(es * s_axis + ep * wp.cross(s_axis, d_r), s_axis)
        e_t = e
        if sin2_t < 1.0:
            cos_t = wp.sqrt(1.0 - sin2_t)
            rs = (na * cos_i - nb * cos_t) / (na * cos_i + nb * cos_t)
            rp = (nb * cos_i - na * cos_t) / (nb * cos_i + na * cos_t)
            ts = 2.0 * na * cos_i / (na * cos_i + nb * cos_t)
            tp = 2.0 * na * cos_i / (nb * cos_i + na * cos_t)
            fs = es * es
            refl = fs * rs * rs + (1.0 - fs) * rp * rp
            d_t = wp.normalize(eta * d + (eta * cos_i - cos_t) * m)
            e_r = unit_or(rs * es * s_axis + rp * ep * wp.cross(s_axis, d_r), s_axis)
            e_t = unit_or(ts * es * s_axis + tp * ep * wp.cross(s_axis, d_t), s_axis)
        trans = 1.0 - refl
        f = PN_PER_MW * p * (na * d - refl * na * d_r - trans * nb * d_t)
        force += f
        torque += wp.cross(hit - torque_center_um, f)
        wp.atomic_add(vertex_force_pN, i0, q.u * f)
        wp.atomic_add(vertex_force_pN, i1, q.v * f)
        wp.atomic_add(vertex_force_pN, i2, (1.0 - q.u - q.v) * f)
        wp.atomic_add(face_force_pN, face, f)
        # children: transmitted pushed first so the (usually weaker) reflection is followed first
        for child in range(2):
            cp = trans * p
            cd = d_t
            ce = e_t
            cn = nb
            co = hit - offset_um * m
            outside = not entering
            if child == 1:
                cp = refl * p
                cd = d_r
                ce = e_r
                cn = na
                co = hit + offset_um * m
                outside = entering
            if cp > 0.0:
                if convex != 0 and outside:
                    out += PN_PER_MW * cp * cn * cd  # leaving a convex surface: it cannot come back
                elif cp < threshold or sp >= STACK:
                    out += PN_PER_MW * cp * cn * cd
                    dropped += cp
                else:
                    st_o[sp] = co
                    st_d[sp] = cd
                    st_e[sp] = ce
                    st_p[sp] = cp
                    st_n[sp] = cn
                    st_k[sp] = float(depth + 1)
                    st_in[sp] = 1.0
                    if outside:
                        st_in[sp] = 0.0
                    sp += 1
    ray_force_pN[tid] = force
    ray_torque_pN_um[tid] = torque
    ray_momentum_out_pN[tid] = out
    ray_dropped_mW[tid] = dropped
    ray_events[tid] = events


@wp.kernel
def first_hits(
    mesh: wp.uint64,
    ray_origin_um: wp.array(dtype=wp.vec3),
    ray_dir: wp.array(dtype=wp.vec3),
    max_t_um: float,
    hit_face: wp.array(dtype=wp.int32),
    hit_t_um: wp.array(dtype=wp.float32),
):
    """Nearest face hit by each ray (−1 where none) and its distance (µm, unit directions)."""
    tid = wp.tid()
    q = wp.mesh_query_ray(mesh, ray_origin_um[tid], wp.normalize(ray_dir[tid]), max_t_um)
    hit_face[tid] = -1
    hit_t_um[tid] = 0.0
    if q.result:
        hit_face[tid] = q.face
        hit_t_um[tid] = q.t
