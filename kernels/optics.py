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

The mesh stands for a smooth membrane: with ``smooth`` ≠ 0 the interface is the smooth surface
through the vertices (docs/physics.md §4): unit vertex normals (``vertex_normals``: Max's weights,
J. Graphics Tools 4(2) 1999, exact for vertices on a sphere), over each face a quadratic height
field from them, and its normal the Phong interpolation of the vertex normals (``smooth_crossing``).
The hits are sought on a shell that encloses that surface (``outer_points``; the BVH and the convex
walk run on the shell's points): at a shell hit the line's crossing of the smooth surface under
that face, in the direction of the side the branch is on, is the event — its point, normal and
children's origin — and a shell face with no crossing ahead is passed (``PASS_BUDGET``). Where the
interpolated normal would have the ray approach from the far side (cos θ_i ≤ 0) the event takes
the face's normal. With ``smooth`` = 0 the flat faces are the interface (a hit on a vertex takes
the mean normal of the faces around it). Either way F is the momentum the light loses in the
event, so momentum and power are conserved exactly.

On a mesh the host has certified convex a line crosses the surface at most twice, so a face whose
triangle the ray crosses ahead of its origin, seen from the side the branch is on, is the hit, with
no BVH search: ``convex_walk`` starts from the face in the direction of a sphere-estimated hit
(``radial_faces``, a cube-map table rebuilt each trace) and steps across the edge the line passes
outside of, with the ray–triangle test of Woop, Benthin & Wald, JCGT 2(1) 2013 (the one
``wp.mesh_query_ray`` uses, without its double-precision retry on an edge); a walk that does not end
within ``WALK_STEPS`` faces falls back to the BVH query.

A mesh that is convex but for pockets (a stretched cell dimpled at its held poles) keeps the walk
where the hull certifies it (``WALK_POCKETS``): the host marks the faces of the shell's convex
hull H; the others bound the pockets H minus the cell, and a second BVH holds only them. The
whole of H lies behind the plane of a hull face, so (i) a branch from outside whose walk ends on
a hull face met it first — every point before lies outside H; (ii) from inside the shell the first
crossing is the first pocket face ahead, if one comes before the walk's crossing, else the walk's
— a first crossing on a hull face leaves H, and a line leaves a convex set once; (iii) a branch
that leaves a hull face and crosses no pocket face ahead leaves the cell for good. Anything else
(a walk ending on a pocket face from outside, a branch that has passed a shell face) asks the BVH.

Units: µm, mW, pN. ``PN_PER_MW`` = 1 mW / c in pN.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})  # forward only: nothing here is differentiated

PN_PER_MW = 3.3356409519815204  # 1e-3 W / 299 792 458 m/s, in pN

STACK = 33  # pending branches per ray; a depth-first walk of depth ≤ 16 needs at most 17
RETRIES = 4  # re-queries from shifted origins when a hit contradicts the branch's side
GHOST_BUDGET = 16  # contradictory hits passed through per ray before the rest is dropped
DEGENERATE_BARY = 1.0e-5  # barycentric distance from a vertex below which a hit is on the vertex
RING_SAMPLES = 8  # queries around a hit on a vertex for the faces that share it
SAME_POINT = 10.0  # a child's hit closer than this many offsets to its parent's is the same point
WALK_STEPS = 48  # faces a convex walk may visit before the BVH query takes over
WALK_BVH = 0  # how trace_rays finds hits: every one by a BVH query,
WALK_CONVEX = 1  # by the convex walk (a convex mesh),
WALK_POCKETS = 2  # by the walk, certified against the pockets of a mesh convex but for them
PASS_BUDGET = 64  # shell faces a ray may pass without meeting the smooth surface before the rest is dropped
REACH_FACES = 3.0  # the smooth surface is sought along the line at most this many face widths (barycentric) away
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


@wp.func
def shear_axes(d: wp.vec3):
    """Woop's ray frame: kz the dominant axis of d, (kx, ky) the other two in right-handed order."""
    kz = int(0)
    if wp.abs(d[1]) > wp.abs(d[kz]):
        kz = 1
    if wp.abs(d[2]) > wp.abs(d[kz]):
        kz = 2
    kx = (kz + 1) % 3
    ky = (kx + 1) % 3
    if d[kz] < 0.0:
        tmp = kx
        kx = ky
        ky = tmp
    return kx, ky, kz


@wp.func
def cube_cell(u: wp.vec3, n: int):
    """The cell of direction ``u`` on a cube map of 6 × n × n cells: the dominant axis and sign
    pick the cube face, the other two components over the dominant one the cell (no trigonometry)."""
    k = int(0)
    if wp.abs(u[1]) > wp.abs(u[k]):
        k = 1
    if wp.abs(u[2]) > wp.abs(u[k]):
        k = 2
    side = 2 * k
    if u[k] < 0.0:
        side += 1
    big = wp.abs(u[k])
    s = u[(k + 1) % 3] / big
    t = u[(k + 2) % 3] / big
    i = wp.clamp(int((s + 1.0) * (0.5 * float(n))), 0, n - 1)
    j = wp.clamp(int((t + 1.0) * (0.5 * float(n))), 0, n - 1)
    return (side * n + i) * n + j


@wp.func
def radial_seed(grid: wp.array(dtype=wp.int32), n_cube: int, center_um: wp.vec3, x: wp.vec3):
    """The face seen from ``center_um`` in the direction of ``x`` (the ``radial_faces`` table)."""
    return grid[cube_cell(unit_or(x - center_um, wp.vec3(0.0, 0.0, 1.0)), n_cube)]


@wp.func
def convex_walk(
    points: wp.array(dtype=wp.vec3),
    indices: wp.array(dtype=wp.int32),
    neighbours: wp.array(dtype=wp.int32),
    o: wp.vec3,
    d: wp.vec3,
    seed: int,
    inside: bool,
    max_t: float,
):
    """Walk from face ``seed`` to the face the ray (o, d) crosses on a convex closed mesh: a face
    seen from its front from outside, from its back from inside. Returns (status, face, t, u, v,
    unit normal): status 1 found, 0 the walk ended on the other sheet or ran out of steps (ask
    the BVH). ``neighbours[3f + k]`` is the face across edge (f_k, f_k+1)."""
    kx, ky, kz = shear_axes(d)
    sx = d[kx] / d[kz]
    sy = d[ky] / d[kz]
    sz = 1.0 / d[kz]
    f = seed
    status = int(0)
    t = float(0.0)
    u = float(0.0)
    v = float(0.0)
    normal = wp.vec3(0.0)
    step = int(0)
    while step < WALK_STEPS:
        step += 1
        a = points[indices[3 * f + 0]]
        b = points[indices[3 * f + 1]]
        c = points[indices[3 * f + 2]]
        pa = a - o
        pb = b - o
        pc = c - o
        ax = pa[kx] - sx * pa[kz]
        ay = pa[ky] - sy * pa[kz]
        bx = pb[kx] - sx * pb[kz]
        by = pb[ky] - sy * pb[kz]
        cx = pc[kx] - sx * pc[kz]
        cy = pc[ky] - sy * pc[kz]
        wu = cx * by - cy * bx
        wv = ax * cy - ay * cx
        ww = bx * ay - by * ax
        det = wu + wv + ww
        if det < 0.0:
            wu = -wu
            wv = -wv
            ww = -ww
        if wu >= 0.0 and wv >= 0.0 and ww >= 0.0 and det != 0.0:
            # the line crosses this triangle: the hit if on the branch's side and ahead
            n = wp.cross(b - a, c - a)
            front = wp.dot(n, d) <= 0.0
            tt = (wu * (sz * pa[kz]) + wv * (sz * pb[kz]) + ww * (sz * pc[kz])) / (wu + wv + ww)
            if front != inside and tt >= 0.0 and tt < max_t:
                status = 1
                t = tt
                u = wu / (wu + wv + ww)
                v = wv / (wu + wv + ww)
                normal = wp.normalize(n)
            step = WALK_STEPS
        else:
            # across the edge the line passes outside of (opposite the most negative weight)
            k = int(0)
            if wu <= wv and wu <= ww:
                k = 1
            elif wv <= ww:
                k = 2
            f = neighbours[3 * f + k]
            if f < 0:
                step = WALK_STEPS  # an open edge (the host certifies closed meshes only)
    return status, f, t, u, v, normal


@wp.kernel
def radial_faces(
    mesh: wp.uint64,
    center_um: wp.vec3,
    n_cube: int,
    max_t_um: float,
    grid: wp.array(dtype=wp.int32),
):
    """The face hit from ``center_um`` towards the centre of each cube-map cell (``cube_cell``;
    0 where none)."""
    tid = wp.tid()
    side = tid / (n_cube * n_cube)
    i = (tid / n_cube) % n_cube
    j = tid % n_cube
    k = side / 2
    u = wp.vec3(0.0)
    u[k] = 1.0
    if side % 2 == 1:
        u[k] = -1.0
    u[(k + 1) % 3] = (float(i) + 0.5) * (2.0 / float(n_cube)) - 1.0
    u[(k + 2) % 3] = (float(j) + 0.5) * (2.0 / float(n_cube)) - 1.0
    q = wp.mesh_query_ray(mesh, center_um, wp.normalize(u), max_t_um)
    grid[tid] = 0
    if q.result:
        grid[tid] = q.face


@wp.func
def convex_query(
    points: wp.array(dtype=wp.vec3),
    indices: wp.array(dtype=wp.int32),
    neighbours: wp.array(dtype=wp.int32),
    grid: wp.array(dtype=wp.int32),
    n_cube: int,
    center_um: wp.vec3,
    r_mean_um: float,
    r_max_um: float,
    o: wp.vec3,
    d: wp.vec3,
    inside: bool,
    max_t: float,
):
    """The hit of ray (o, d) on a convex mesh around ``center_um`` (every vertex within
    ``r_max_um``): (status, face, t, u, v, unit normal), status 1 a hit, 0 a sure miss (the ray
    passes the bounding sphere), −1 undecided (ask the BVH). The walk starts from the face in the
    direction of the ray's crossing of the sphere of radius ``r_mean_um`` (entry from outside,
    exit from inside; the closest approach where it passes that sphere)."""
    oc = o - center_um
    b = wp.dot(oc, d)
    cc = wp.dot(oc, oc)
    status = int(-1)
    face = int(0)
    t = float(0.0)
    u = float(0.0)
    v = float(0.0)
    normal = wp.vec3(0.0)
    disc_max = b * b - (cc - r_max_um * r_max_um)
    if not inside and (disc_max < 0.0 or b > 0.0 and cc > r_max_um * r_max_um):
        status = 0  # outside the bounding sphere and never entering it
    else:
        disc = b * b - (cc - r_mean_um * r_mean_um)
        t_guess = -b
        if disc > 0.0:
            t_guess = -b + wp.sqrt(disc)
            if not inside and -b - wp.sqrt(disc) >= 0.0:
                t_guess = -b - wp.sqrt(disc)
        seed = radial_seed(grid, n_cube, center_um, o + wp.max(t_guess, 0.0) * d)
        found, face, t, u, v, normal = convex_walk(points, indices, neighbours, o, d, seed, inside, max_t)
        if found == 1:
            status = 1
    return status, face, t, u, v, normal


@wp.func
def escapes_hull(
    pocket_mesh: wp.uint64,
    hull_face: wp.array(dtype=wp.int32),
    face: int,
    o: wp.vec3,
    d: wp.vec3,
    max_t: float,
):
    """A branch leaving the surface at ``face`` from ``o`` along ``d`` never comes back: the face
    is one of the convex hull's and the line crosses no pocket face ahead, so every crossing
    ahead is a hull face's, and the first of those (from inside the shell) takes it out of the
    hull for good."""
    gone = False
    if hull_face[face] != 0:
        gone = not wp.mesh_query_ray(pocket_mesh, o, d, max_t).result
    return gone


@wp.func
def corner_neighbours(indices: wp.array(dtype=wp.int32), code: int):
    """The other two vertices of the face corner ``code`` = 3f + k (position k of face f in
    ``indices``): the face's next and previous vertex, in its winding."""
    f = code / 3
    k = code - 3 * f
    return indices[3 * f + (k + 1) % 3], indices[3 * f + (k + 2) % 3]


@wp.kernel
def vertex_normals(
    points: wp.array(dtype=wp.vec3),
    indices: wp.array(dtype=wp.int32),
    corner_start: wp.array(dtype=wp.int32),
    corners: wp.array(dtype=wp.int32),
    normal: wp.array(dtype=wp.vec3),
):
    """Unit outward normal of each vertex: Σ (e₁ × e₂)/(|e₁|²|e₂|²) over its faces, e₁, e₂ the
    edges to the face's next and previous vertex (Max 1999: exact when the vertex and its
    neighbours lie on a sphere). ``corners[corner_start[i]:corner_start[i + 1]]`` are the
    positions 3f + k in ``indices`` that hold vertex i."""
    i = wp.tid()
    x = points[i]
    acc = wp.vec3(0.0)
    for c in range(corner_start[i], corner_start[i + 1]):
        j_next, j_prev = corner_neighbours(indices, corners[c])
        e1 = points[j_next] - x
        e2 = points[j_prev] - x
        acc += wp.cross(e1, e2) / (wp.dot(e1, e1) * wp.dot(e2, e2))
    normal[i] = unit_or(acc, wp.vec3(0.0, 0.0, 1.0))


@wp.func
def smooth_crossing(
    points: wp.array(dtype=wp.vec3),
    indices: wp.array(dtype=wp.int32),
    vertex_normal: wp.array(dtype=wp.vec3),
    face: int,
    y: wp.vec3,
    d: wp.vec3,
    entering: bool,
    s_min: float,
):
    """Where the line y + s d enters (``entering``) or leaves the smooth surface over ``face``:
    (found, s, the surface's unit outward normal there, the flat face's unit outward normal).
    The surface over the face (vertices x_i, unit normals N_i) is the height
    h = Σ_{i<j} w_i w_j (x_j − x_i)·(N_j − N_i)/2 above the face's plane at barycentric weights
    w (each edge's term the sagitta of the circular arc its end normals define: exact to second
    order on a sphere); the line's height minus h is a quadratic in s, falling through zero where
    the line enters, rising where it leaves. The normal there is Σ w_i N_i normalized at that
    point's weights (Phong 1975; linear beyond the face). Found: a root with s > ``s_min`` within
    ``REACH_FACES`` face widths of y."""
    j0 = indices[3 * face + 0]
    j1 = indices[3 * face + 1]
    j2 = indices[3 * face + 2]
    x0 = points[j0]
    x1 = points[j1]
    x2 = points[j2]
    n0 = vertex_normal[j0]
    n1 = vertex_normal[j1]
    n2 = vertex_normal[j2]
    area2 = wp.cross(x1 - x0, x2 - x0)
    a2 = wp.length(area2)
    nf = area2 / a2
    # weights of y's projection on the plane, their rates along d (∇w_i = n_f × (edge opposite i) / 2A)
    e0 = wp.cross(nf, x2 - x1)
    e1 = wp.cross(nf, x0 - x2)
    w0 = wp.dot(y - x1, e0) / a2
    w1 = wp.dot(y - x2, e1) / a2
    w2 = 1.0 - w0 - w1
    g0 = wp.dot(d, e0) / a2
    g1 = wp.dot(d, e1) / a2
    g2 = -g0 - g1
    c01 = 0.5 * wp.dot(x1 - x0, n1 - n0)
    c12 = 0.5 * wp.dot(x2 - x1, n2 - n1)
    c20 = 0.5 * wp.dot(x0 - x2, n0 - n2)
    # the surface's height along the line h0 + h1 s + h2 s², the line's y_h + s (d·n_f)
    h0 = w0 * w1 * c01 + w1 * w2 * c12 + w2 * w0 * c20 - wp.dot(y - x0, nf)
    h1 = (g0 * w1 + w0 * g1) * c01 + (g1 * w2 + w1 * g2) * c12 + (g2 * w0 + w2 * g0) * c20
    h2 = g0 * g1 * c01 + g1 * g2 * c12 + g2 * g0 * c20
    b = h1 - wp.dot(d, nf)
    disc = b * b - 4.0 * h2 * h0
    s = float(0.0)
    found = False
    if disc >= 0.0:
        # roots of h2 s² + b s + h0 = 0: entering (−b + √disc)/2h2, leaving (−b − √disc)/2h2,
        # each in its cancellation-free form
        r = wp.sqrt(disc)
        found = True
        if entering:
            if b > 0.0:
                s = -2.0 * h0 / (b + r)
            elif h2 != 0.0:
                s = (r - b) / (2.0 * h2)
            else:
                found = False
        else:
            if b < 0.0:
                s = 2.0 * h0 / (r - b)
            elif h2 != 0.0:
                s = -(b + r) / (2.0 * h2)
            else:
                found = False
    if s <= s_min or wp.abs(s) * wp.max(wp.max(wp.abs(g0), wp.abs(g1)), wp.abs(g2)) > REACH_FACES:
        found = False
    normal = unit_or((w0 + s * g0) * n0 + (w1 + s * g1) * n1 + (w2 + s * g2) * n2, nf)
    return found, s, normal, nf


@wp.kernel
def outer_points(
    points: wp.array(dtype=wp.vec3),
    indices: wp.array(dtype=wp.int32),
    corner_start: wp.array(dtype=wp.int32),
    corners: wp.array(dtype=wp.int32),
    normal: wp.array(dtype=wp.vec3),
    outer: wp.array(dtype=wp.vec3),
):
    """Vertices of a shell enclosing the smooth surface (``smooth_crossing``): each vertex moved
    out along its normal by half the largest edge term (x_j − x_i)·(N_j − N_i)/2 around it (the
    surface rises at most a third of it above a face: Σ_{i<j} w_i w_j ≤ 1/3). Every line that
    meets the smooth surface crosses the shell; the hits are found on the shell."""
    i = wp.tid()
    x = points[i]
    ni = normal[i]
    rise = float(0.0)
    for c in range(corner_start[i], corner_start[i + 1]):
        j_next, j_prev = corner_neighbours(indices, corners[c])
        rise = wp.max(rise, 0.5 * wp.dot(points[j_next] - x, normal[j_next] - ni))
        rise = wp.max(rise, 0.5 * wp.dot(points[j_prev] - x, normal[j_prev] - ni))
    outer[i] = x + (0.5 * rise) * ni


@wp.func
def fresnel_event(d: wp.vec3, e: wp.vec3, m: wp.vec3, na: float, nb: float):
    """One interface event (docs/physics.md §4) for direction ``d``, field ``e`` and unit normal
    ``m`` turned toward the incident side, index ``na`` before and ``nb`` beyond: (reflectance R,
    d_r, d_t, E_r, E_t, cos θ_i before clamping)."""
    cos_raw = -wp.dot(m, d)
    cos_i = wp.clamp(cos_raw, 0.0, 1.0)
    eta = na / nb
    sin2_t = eta * eta * (1.0 - cos_i * cos_i)
    s_axis = wp.cross(d, m)
    s_axis = unit_or(s_axis, unit_or(wp.cross(d, e), any_perpendicular(d)))
    es = wp.dot(e, s_axis)
    ep = wp.dot(e, wp.cross(s_axis, d))
    d_r = wp.normalize(d + 2.0 * cos_i * m)
    refl = float(1.0)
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
    return refl, d_r, d_t, e_r, e_t, cos_raw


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
    walk: int,
    points_um: wp.array(dtype=wp.vec3),
    neighbours: wp.array(dtype=wp.int32),
    grid: wp.array(dtype=wp.int32),
    n_cube: int,
    center_um: wp.vec3,
    r_mean_um: float,
    r_max_um: float,
    smooth: int,
    surface_um: wp.array(dtype=wp.vec3),
    vertex_normal: wp.array(dtype=wp.vec3),
    pocket_mesh: wp.uint64,
    pocket_face: wp.array(dtype=wp.int32),
    hull_face: wp.array(dtype=wp.int32),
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
    dropped power and the number of events. ``walk`` = WALK_CONVEX (the host checked every
    dihedral) lets branches that leave the surface escape without a query and finds hits by
    ``convex_query`` (``points_um`` the mesh's points, ``neighbours`` its face adjacency, ``grid``
    the ``radial_faces`` table of 6 × n_cube² cells about ``center_um``, ``r_mean_um`` and
    ``r_max_um`` the mean and largest vertex distance from it); ``walk`` = WALK_POCKETS (a mesh
    that is convex but for pockets: ``hull_face`` ≠ 0 on the faces of its convex hull,
    ``pocket_mesh`` the BVH of the others, ``pocket_face`` their face numbers) takes the walk's
    hit where the hull and the pockets' BVH certify it, the BVH query where not (the same hits
    as WALK_BVH, the module docstring). ``smooth`` ≠ 0: the mesh and
    ``points_um`` are the shell of ``outer_points`` about the surface's vertices ``surface_um``
    (unit normals ``vertex_normal``), and events happen on the smooth surface
    (``smooth_crossing``; the module docstring)."""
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
        status = int(-1)
        hit = False
        hit_face = int(0)
        hit_t = float(0.0)
        hit_u = float(0.0)
        hit_v = float(0.0)
        hit_normal = wp.vec3(0.0)
        if walk != WALK_BVH:
            status, hit_face, hit_t, hit_u, hit_v, hit_normal = convex_query(
                points_um, indices, neighbours, grid, n_cube, center_um, r_mean_um, r_max_um, o, d, inside,
                max_t_um)
            if walk == WALK_POCKETS and status == 1:
                if inside and ghosts == 0:
                    # from inside the shell: the first crossing is a pocket face's, if one comes first
                    qp = wp.mesh_query_ray(pocket_mesh, o, d, hit_t)
                    if qp.result:
                        hit_face = pocket_face[qp.face]
                        hit_t = qp.t
                        hit_u = qp.u
                        hit_v = qp.v
                        hit_normal = qp.normal
                elif inside or hull_face[hit_face] == 0:
                    status = -1  # entering at a pocket face (or from a passed shell face): ask the BVH
            hit = status == 1
        if status < 0:
            q = wp.mesh_query_ray(mesh, o, d, max_t_um)
            hit = q.result
            hit_face = q.face
            hit_t = q.t
            hit_u = q.u
            hit_v = q.v
            hit_normal = q.normal
        ok = consistent_hit(hit, hit_normal, d, inside)
        lift = float(0.0)
        smooth_n = wp.vec3(0.0)
        face_n = wp.vec3(0.0)
        if smooth != 0:
            # the shell is only where to look: the interface is the smooth surface under the face hit,
            # crossed in the branch's direction ahead of where it starts (or not at all: pass on)
            ok = True
            if hit:
                found, lift, smooth_n, face_n = smooth_crossing(surface_um, indices, vertex_normal, hit_face,
                                                                o + hit_t * d, d, not inside,
                                                                SAME_POINT * offset_um - hit_t)
                if not found:
                    if ghosts < PASS_BUDGET:
                        ghosts += 1
                        st_o[sp] = o + (hit_t + offset_um) * d
                        sp += 1
                        continue
                    out += PN_PER_MW * p * n_here * d
                    dropped += p
                    continue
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
                        hit = q_try.result
                        hit_face = q_try.face
                        hit_t = q_try.t
                        hit_u = q_try.u
                        hit_v = q_try.v
                        hit_normal = q_try.normal
                        o = o_try
        if smooth == 0 and ok and hit and depth > 0 and hit_t < SAME_POINT * offset_um:
            ok = False  # the branch re-hits the point it left (a vertex or an edge): no second event there
        if not ok:
            if hit and ghosts < GHOST_BUDGET and sp < STACK:
                # grazing the mesh at a vertex or edge from the side it is not on: no interface crossed
                ghosts += 1
                st_o[sp] = o + (hit_t + offset_um) * d
                sp += 1
                continue
            out += PN_PER_MW * p * n_here * d
            dropped += p
            continue
        if not hit:
            out += PN_PER_MW * p * n_here * d
            continue
        if depth >= max_events:
            out += PN_PER_MW * p * n_here * d
            dropped += p
            continue
        events += 1
        normal = wp.normalize(hit_normal)
        hit_um = o + hit_t * d
        if smooth != 0:
            normal = face_n
        face = hit_face
        i0 = indices[3 * face + 0]
        i1 = indices[3 * face + 1]
        i2 = indices[3 * face + 2]
        # media from the side that was hit: against the outward normal = entering the cell
        na = n_outside
        nb = n_inside
        entering = wp.dot(normal, d) <= 0.0
        surface_normal = normal
        w = 1.0 - hit_u - hit_v
        if smooth != 0:
            entering = not inside  # the side the branch is on
            surface_normal = smooth_n
        elif wp.max(wp.max(hit_u, hit_v), w) > 1.0 - DEGENERATE_BARY:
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
        m_face = normal
        if not entering:
            na = n_inside
            nb = n_outside
            m = -surface_normal
            m_face = -normal
        refl, d_r, d_t, e_r, e_t, cos_raw = fresnel_event(d, e, m, na, nb)
        if smooth != 0 and cos_raw <= 0.0:
            # the interpolated normal turned away from a crossing of the surface: the face's normal
            m = m_face
            refl, d_r, d_t, e_r, e_t, cos_raw = fresnel_event(d, e, m, na, nb)
        # the event's point: on the smooth surface (smooth), the face hit (flat)
        event_um = hit_um + lift * d
        trans = 1.0 - refl
        f = PN_PER_MW * p * (na * d - refl * na * d_r - trans * nb * d_t)
        force += f
        torque += wp.cross(event_um - torque_center_um, f)
        wp.atomic_add(vertex_force_pN, i0, hit_u * f)
        wp.atomic_add(vertex_force_pN, i1, hit_v * f)
        wp.atomic_add(vertex_force_pN, i2, (1.0 - hit_u - hit_v) * f)
        wp.atomic_add(face_force_pN, face, f)
        # children: transmitted pushed first so the (usually weaker) reflection is followed first
        for child in range(2):
            cp = trans * p
            cd = d_t
            ce = e_t
            cn = nb
            co = event_um - offset_um * m
            outside = not entering
            if child == 1:
                cp = refl * p
                cd = d_r
                ce = e_r
                cn = na
                co = event_um + offset_um * m
                outside = entering
            if cp > 0.0:
                if walk == WALK_CONVEX and outside:
                    out += PN_PER_MW * cp * cn * cd  # leaving a convex surface: it cannot come back
                elif cp < threshold or sp >= STACK:
                    out += PN_PER_MW * cp * cn * cd
                    dropped += cp
                elif walk == WALK_POCKETS and outside and escapes_hull(pocket_mesh, hull_face, face, co, cd, max_t_um):
                    out += PN_PER_MW * cp * cn * cd  # what the BVH query would find: no hit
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
