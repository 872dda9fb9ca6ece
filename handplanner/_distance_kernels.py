"""Numba kernels behind :class:`handplanner.distance.HandObjectDistance`.

Distances between the hand's primitive collision geometries (spheres,
capsules, cylinders, boxes, posed by ``(R, c)`` in the object frame) and an
object, all in plain arrays so that they compile once (``cache=True``):

- :func:`fk_geometries`: forward kinematics of the collision geometries
  (arrays from :meth:`handplanner.hand.Hand.geometry_kinematics`);
  :func:`capsule_segments`: the segments of their enclosing capsules.
- Against a **convex hull** (:func:`links_hull_distance`): GJK on the support
  function of the hull, which hill-climbs a bounded-degree triangulation of
  it (:func:`hull_support`); penetration depth in closed form for spheres
  and capsules.
- Against a **triangle mesh** (:func:`links_mesh_distance`): a best-first
  walk of the AABB tree of :mod:`handplanner._mesh_kernels`, closed-form
  segment-triangle distances for spheres, capsules and cylinder sides, GJK
  on a triangle (:func:`gjk_triangle`) for boxes and cylinder caps.

Geometry kinds are the integers ``K_*`` below; distances are in metres.
Single-threaded on purpose: the callers batch, and the machine may be shared.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from handplanner import _mesh_kernels as _mk

# ------------------------------------------------- forward kinematics in numba
@njit(cache=True)
def fk_geometries(q, jparent, jtype, jaxis, jR, jp, jq, jmult, joff, gjoint, gR, gp, Rho, pho, Rs, cs):
    """Poses (Rs, cs) of the collision geometries in the frame where the hand's
    root frame is at (Rho, pho); arrays from :meth:`Hand.geometry_kinematics`."""
    nj = jparent.shape[0]
    oR = np.empty((nj, 3, 3))
    op = np.empty((nj, 3))
    oR[0] = Rho
    op[0] = pho
    A = np.empty((3, 3))
    M = np.empty((3, 3))
    for j in range(1, nj):
        P = oR[jparent[j]]
        pp = op[jparent[j]]
        for r in range(3):
            for k in range(3):
                A[r, k] = P[r, 0] * jR[j, 0, k] + P[r, 1] * jR[j, 1, k] + P[r, 2] * jR[j, 2, k]
            op[j, r] = pp[r] + P[r, 0] * jp[j, 0] + P[r, 1] * jp[j, 1] + P[r, 2] * jp[j, 2]
        th = jmult[j] * q[jq[j]] + joff[j]
        ux, uy, uz = jaxis[j, 0], jaxis[j, 1], jaxis[j, 2]
        if jtype[j] == 1:  # Rodrigues
            s, co = math.sin(th), math.cos(th)
            t = 1.0 - co
            M[0, 0], M[0, 1], M[0, 2] = co + t * ux * ux, t * ux * uy - s * uz, t * ux * uz + s * uy
            M[1, 0], M[1, 1], M[1, 2] = t * ux * uy + s * uz, co + t * uy * uy, t * uy * uz - s * ux
            M[2, 0], M[2, 1], M[2, 2] = t * ux * uz - s * uy, t * uy * uz + s * ux, co + t * uz * uz
            for r in range(3):
                for k in range(3):
                    oR[j, r, k] = A[r, 0] * M[0, k] + A[r, 1] * M[1, k] + A[r, 2] * M[2, k]
        else:  # prismatic
            for r in range(3):
                op[j, r] += th * (A[r, 0] * ux + A[r, 1] * uy + A[r, 2] * uz)
                for k in range(3):
                    oR[j, r, k] = A[r, k]
    for g in range(gjoint.shape[0]):
        P = oR[gjoint[g]]
        pp = op[gjoint[g]]
        for r in range(3):
            for k in range(3):
                Rs[g, r, k] = P[r, 0] * gR[g, 0, k] + P[r, 1] * gR[g, 1, k] + P[r, 2] * gR[g, 2, k]
            cs[g, r] = pp[r] + P[r, 0] * gp[g, 0] + P[r, 1] * gp[g, 1] + P[r, 2] * gp[g, 2]


@njit(cache=True)
def capsule_segments(Rs, cs, seg_local):
    """End points (n, 6) of the enclosing capsules' segments, posed by (Rs, cs)."""
    n = Rs.shape[0]
    seg = np.empty((n, 6))
    for g in range(n):
        for e in range(2):
            for r in range(3):
                seg[g, 3 * e + r] = (cs[g, r] + Rs[g, r, 0] * seg_local[g, e, 0] + Rs[g, r, 1] * seg_local[g, e, 1]
                                     + Rs[g, r, 2] * seg_local[g, e, 2])
    return seg


# ------------------------------------------------- hand geometry vs convex hull
@njit(cache=True, inline="always")
def hull_support(P, adj_start, adj, seeds, h, dx, dy, dz):
    """Index of a vertex of the hull maximising d . x: steepest ascent over the
    vertex graph (exact: see :func:`_bounded_hull`), from the best of vertex h
    and the seed vertices (the supports of a fixed set of directions, so that
    a turn of d costs a few steps, not a walk across the hull)."""
    best = P[h, 0] * dx + P[h, 1] * dy + P[h, 2] * dz
    for k in range(seeds.shape[0]):
        j = seeds[k]
        s = P[j, 0] * dx + P[j, 1] * dy + P[j, 2] * dz
        if s > best:
            best = s
            h = j
    while True:
        nb = h
        for k in range(adj_start[h], adj_start[h + 1]):
            j = adj[k]
            s = P[j, 0] * dx + P[j, 1] * dy + P[j, 2] * dz
            if s > best:
                best = s
                nb = j
        if nb == h:
            return h
        h = nb


@njit(cache=True, inline="always")
def _core_support(kind, R, c, prm, sg, dx, dy, dz):
    """Support point in direction d of the primitive (box, cylinder) or of its
    core (sphere: the centre; capsule: the segment sg)."""
    if kind == K_SPHERE:
        return c[0], c[1], c[2]
    if kind == K_CAPSULE:
        if (sg[3] - sg[0]) * dx + (sg[4] - sg[1]) * dy + (sg[5] - sg[2]) * dz >= 0.0:
            return sg[3], sg[4], sg[5]
        return sg[0], sg[1], sg[2]
    return _support(kind, R, c, prm, dx, dy, dz)


@njit(cache=True)
def _gjk_hull(kind, R, c, prm, sg, best, P, adj_start, adj, seeds, hints, g, Y, t9):
    """GJK distance from the primitive (or its core, see _core_support) to the
    hull, to GJK_TOL; 0 if they intersect; a value >= best (a lower bound) as
    soon as the distance is known to be >= best; -1 if GJK did not converge in
    GJK_MAX_ITER iterations.  hints[g]: the hull's support vertex, updated."""
    h = hints[g]
    vx, vy, vz = c[0] - P[h, 0], c[1] - P[h, 1], c[2] - P[h, 2]
    n = 0
    lb = 0.0
    for _it in range(GJK_MAX_ITER):
        vv = vx * vx + vy * vy + vz * vz
        if vv <= 1e-28:
            hints[g] = h
            return 0.0
        px, py, pz = _core_support(kind, R, c, prm, sg, -vx, -vy, -vz)
        h = hull_support(P, adj_start, adj, seeds, h, vx, vy, vz)
        wx, wy, wz = px - P[h, 0], py - P[h, 1], pz - P[h, 2]
        vw = vx * wx + vy * wy + vz * wz
        nv = math.sqrt(vv)
        lb = max(lb, vw / nv)  # the distance is >= v.w / |v| for every iterate
        if lb >= best:
            hints[g] = h
            return lb  # lower bound already >= best
        if nv - lb <= GJK_TOL:
            hints[g] = h
            return nv
        Y[n, 0], Y[n, 1], Y[n, 2] = wx, wy, wz
        n, vx, vy, vz = _simplex_closest(Y, n + 1, t9)
        if n == 4:
            hints[g] = h
            return 0.0
    hints[g] = h
    return -1.0


@njit(cache=True)
def _inner_depth(planes, centre, dirs, cstart, ceps, cminb, c):
    """min over the facet planes of b - n . c (for c inside the hull: its
    distance to the boundary).  The planes are grouped by the nearest
    direction d_k to their normal, |n - d_k| <= eps_k; with u = c - centre,
    b - n . c >= min_k(b - n . centre) - d_k . u - eps_k |u| bounds a whole group,
    so groups are scanned in the order of that bound until it passes the best."""
    ux, uy, uz = c[0] - centre[0], c[1] - centre[1], c[2] - centre[2]
    nu = math.sqrt(ux * ux + uy * uy + uz * uz)
    m = dirs.shape[0]
    lb = np.empty(m)
    for k in range(m):
        lb[k] = cminb[k] - (dirs[k, 0] * ux + dirs[k, 1] * uy + dirs[k, 2] * uz) - ceps[k] * nu
    best = np.inf
    for k in np.argsort(lb):
        if lb[k] >= best:
            break
        for f in range(cstart[k], cstart[k + 1]):
            best = min(best, planes[f, 3] - planes[f, 0] * c[0] - planes[f, 1] * c[1] - planes[f, 2] * c[2])
    return best


@njit(cache=True)
def links_hull_distance(kinds, Rs, cs, prms, seg, rhos, limit, P, adj_start, adj, seeds, planes, clusters,
                         bmin, bmax, hints, out):
    """Distance of each primitive to the convex hull into ``out``: exact when
    below ``limit``, else ``limit`` (the distance is >= limit); minus the
    penetration depth for an intersecting sphere.  Returns a status per
    geometry: 1 where the caller must ask coal (a GJK that did not converge, or
    a non-primitive geometry), 2 for an intersecting box, cylinder or capsule
    core (out = 0: coal's EPA gives the depth), else 0."""
    n = kinds.shape[0]
    status = np.zeros(n, np.int64)
    Y = np.empty((4, 3))
    t9 = np.empty(9)
    centre, dirs, cstart, ceps, cminb = clusters
    for g in range(n):
        kind = kinds[g]
        if kind == K_OTHER:
            status[g] = 1
            continue
        R = Rs[g]
        c = cs[g]
        prm = prms[g]
        sg = seg[g]
        rho = rhos[g]
        ax, ay, az, bx, by, bz = sg[0], sg[1], sg[2], sg[3], sg[4], sg[5]
        sx, sy, sz = bx - ax, by - ay, bz - az
        lb = _node_bound(bmin, bmax, min(ax, bx) - rho, min(ay, by) - rho, min(az, bz) - rho,
                         max(ax, bx) + rho, max(ay, by) + rho, max(az, bz) + rho,
                         ax, ay, az, sx, sy, sz, sx * sx + sy * sy + sz * sz, rho)
        if kind == K_BOX:
            lb = max(lb, _obb_aabb_gap(R, c, prm, bmin, bmax))
        if lb >= limit:
            out[g] = limit
            continue
        core = kind == K_SPHERE or kind == K_CAPSULE
        r = rho if core else 0.0
        d = _gjk_hull(kind, R, c, prm, sg, limit + r, P, adj_start, adj, seeds, hints, g, Y, t9)
        if d < 0.0:  # GJK did not converge: coal decides
            status[g] = 1
        elif d > 0.0:
            out[g] = min(d - r, limit)
        elif kind == K_SPHERE:  # centre inside: depth below the facet planes
            out[g] = -(r + max(_inner_depth(planes, centre, dirs, cstart, ceps, cminb, c), 0.0))
        else:
            out[g] = 0.0
            status[g] = 2
    return status


# ------------------------------------------------- hand geometry vs triangle mesh
# Exact distance from a primitive hand geometry (sphere, capsule, cylinder, box) to a
# triangle mesh, with an AABB tree of the mesh (handplanner._mesh_kernels.build_bvh).
# Each primitive G is enclosed in a capsule cap(S, rho) (segment S, radius rho; equal
# to G for a sphere or a capsule), so dist(S, T) - rho <= dist(G, T) for every
# triangle T.  That bound prunes tree nodes and triangles; it is exact for a sphere
# and a capsule, and for a cylinder (radius rho) whenever a closest pair of (S, T)
# has its point strictly inside S (the offset by rho perpendicular to the axis then
# lands on the lateral surface).  Otherwise (boxes, cylinder caps) GJK on the
# primitive and the triangle decides, to 1e-9 m; for boxes, separating-axis gaps
# (box axes, world axes, triangle normal) tighten the bounds.
K_SPHERE, K_CYLINDER, K_BOX, K_CAPSULE, K_OTHER = 0, 1, 2, 3, -1
GJK_TOL = 1e-9  # m: GJK stops when its upper and lower bounds are this close
GJK_MAX_ITER = 128


@njit(cache=True, inline="always")
def _clamp01(x):
    return 0.0 if x < 0.0 else (1.0 if x > 1.0 else x)


@njit(cache=True, inline="always")
def _seg_seg2(p1x, p1y, p1z, q1x, q1y, q1z, p2x, p2y, p2z, q2x, q2y, q2z):
    """Squared distance of segments p1q1 and p2q2 and the parameter on the first
    (Ericson, Real-Time Collision Detection 5.1.9)."""
    d1x, d1y, d1z = q1x - p1x, q1y - p1y, q1z - p1z
    d2x, d2y, d2z = q2x - p2x, q2y - p2y, q2z - p2z
    rx, ry, rz = p1x - p2x, p1y - p2y, p1z - p2z
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    f = d2x * rx + d2y * ry + d2z * rz
    if a <= 1e-30 and e <= 1e-30:
        s = 0.0
        t = 0.0
    elif a <= 1e-30:
        s = 0.0
        t = _clamp01(f / e)
    else:
        c = d1x * rx + d1y * ry + d1z * rz
        if e <= 1e-30:
            t = 0.0
            s = _clamp01(-c / a)
        else:
            b = d1x * d2x + d1y * d2y + d1z * d2z
            denom = a * e - b * b
            s = _clamp01((b * f - c * e) / denom) if denom > 1e-14 * a * e else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                t = 0.0
                s = _clamp01(-c / a)
            elif t > 1.0:
                t = 1.0
                s = _clamp01((b - c) / a)
    dx = p1x + d1x * s - (p2x + d2x * t)
    dy = p1y + d1y * s - (p2y + d2y * t)
    dz = p1z + d1z * s - (p2z + d2z * t)
    return dx * dx + dy * dy + dz * dz, s


@njit(cache=True, inline="always")
def _seg_tri(ax, ay, az, bx, by, bz, t):
    """Distance from segment ab to triangle t (9 floats) and the parameter in [0, 1]
    of a closest point on ab (0 when they intersect, at the crossing)."""
    Ax, Ay, Az = t[0], t[1], t[2]
    e1x, e1y, e1z = t[3] - Ax, t[4] - Ay, t[5] - Az
    e2x, e2y, e2z = t[6] - Ax, t[7] - Ay, t[8] - Az
    nx = e1y * e2z - e1z * e2y
    ny = e1z * e2x - e1x * e2z
    nz = e1x * e2y - e1y * e2x
    da = (ax - Ax) * nx + (ay - Ay) * ny + (az - Az) * nz
    db = (bx - Ax) * nx + (by - Ay) * ny + (bz - Az) * nz
    if da * db <= 0.0 and da != db:
        s = da / (da - db)
        px, py, pz = ax + s * (bx - ax), ay + s * (by - ay), az + s * (bz - az)
        inside = True
        for k in range(3):
            ux, uy, uz = t[3 * k], t[3 * k + 1], t[3 * k + 2]
            k2 = (k + 1) % 3
            vx, vy, vz = t[3 * k2] - ux, t[3 * k2 + 1] - uy, t[3 * k2 + 2] - uz
            wx, wy, wz = px - ux, py - uy, pz - uz
            cx = vy * wz - vz * wy
            cy = vz * wx - vx * wz
            cz = vx * wy - vy * wx
            if cx * nx + cy * ny + cz * nz < 0.0:
                inside = False
                break
        if inside:
            return 0.0, s
    qx, qy, qz, _r = _mk._closest_on_triangle(ax, ay, az, t)
    best = (qx - ax) ** 2 + (qy - ay) ** 2 + (qz - az) ** 2
    best_s = 0.0
    qx, qy, qz, _r = _mk._closest_on_triangle(bx, by, bz, t)
    d2 = (qx - bx) ** 2 + (qy - by) ** 2 + (qz - bz) ** 2
    if d2 < best:
        best = d2
        best_s = 1.0
    for k in range(3):
        k2 = (k + 1) % 3
        d2, s = _seg_seg2(ax, ay, az, bx, by, bz, t[3 * k], t[3 * k + 1], t[3 * k + 2],
                          t[3 * k2], t[3 * k2 + 1], t[3 * k2 + 2])
        if d2 < best:
            best = d2
            best_s = s
    return math.sqrt(best), best_s


@njit(cache=True, inline="always")
def _support(kind, R, c, prm, dx, dy, dz):
    """Support point of the primitive (pose R, c; parameters prm) in direction d."""
    lx = R[0, 0] * dx + R[1, 0] * dy + R[2, 0] * dz
    ly = R[0, 1] * dx + R[1, 1] * dy + R[2, 1] * dz
    lz = R[0, 2] * dx + R[1, 2] * dy + R[2, 2] * dz
    if kind == K_BOX:
        x = prm[0] if lx >= 0.0 else -prm[0]
        y = prm[1] if ly >= 0.0 else -prm[1]
        z = prm[2] if lz >= 0.0 else -prm[2]
    else:  # cylinder (radius prm[0], half length prm[1]); spheres and capsules need no GJK
        rr = math.sqrt(lx * lx + ly * ly)
        if rr > 0.0:
            x = prm[0] * lx / rr
            y = prm[0] * ly / rr
        else:
            x = 0.0
            y = 0.0
        z = prm[1] if lz >= 0.0 else -prm[1]
    return (c[0] + R[0, 0] * x + R[0, 1] * y + R[0, 2] * z,
            c[1] + R[1, 0] * x + R[1, 1] * y + R[1, 2] * z,
            c[2] + R[2, 0] * x + R[2, 1] * y + R[2, 2] * z)


@njit(cache=True)
def _simplex_closest(Y, n, t9):
    """Closest point to the origin of the simplex Y[:n]; Y reduced in place to the
    smallest sub-simplex holding it.  Returns (n, vx, vy, vz); n == 4 means the
    origin is inside the tetrahedron."""
    if n == 1:
        return 1, Y[0, 0], Y[0, 1], Y[0, 2]
    if n == 2:
        ex, ey, ez = Y[1, 0] - Y[0, 0], Y[1, 1] - Y[0, 1], Y[1, 2] - Y[0, 2]
        ee = ex * ex + ey * ey + ez * ez
        u = -(Y[0, 0] * ex + Y[0, 1] * ey + Y[0, 2] * ez) / ee if ee > 0.0 else 0.0
        if u <= 0.0:
            return 1, Y[0, 0], Y[0, 1], Y[0, 2]
        if u >= 1.0:
            Y[0, :] = Y[1, :]
            return 1, Y[0, 0], Y[0, 1], Y[0, 2]
        return 2, Y[0, 0] + u * ex, Y[0, 1] + u * ey, Y[0, 2] + u * ez
    if n == 3:
        for i in range(3):
            for k in range(3):
                t9[3 * i + k] = Y[i, k]
        qx, qy, qz, reg = _mk._closest_on_triangle(0.0, 0.0, 0.0, t9)
        return _reduce_tri(Y, 0, 1, 2, reg), qx, qy, qz
    # tetrahedron: the origin is inside unless it is beyond some face
    faces = ((0, 1, 2, 3), (0, 1, 3, 2), (0, 2, 3, 1), (1, 2, 3, 0))
    best = np.inf
    bi = -1
    breg = 0
    bx = by = bz = 0.0
    inside = True
    for f in range(4):
        i, j, k, l = faces[f]
        e1x, e1y, e1z = Y[j, 0] - Y[i, 0], Y[j, 1] - Y[i, 1], Y[j, 2] - Y[i, 2]
        e2x, e2y, e2z = Y[k, 0] - Y[i, 0], Y[k, 1] - Y[i, 1], Y[k, 2] - Y[i, 2]
        nx = e1y * e2z - e1z * e2y
        ny = e1z * e2x - e1x * e2z
        nz = e1x * e2y - e1y * e2x
        so = -(Y[i, 0] * nx + Y[i, 1] * ny + Y[i, 2] * nz)
        sl = (Y[l, 0] - Y[i, 0]) * nx + (Y[l, 1] - Y[i, 1]) * ny + (Y[l, 2] - Y[i, 2]) * nz
        if not (so * sl > 0.0):
            inside = False
        for q in range(3):
            t9[q] = Y[i, q]
            t9[3 + q] = Y[j, q]
            t9[6 + q] = Y[k, q]
        qx, qy, qz, reg = _mk._closest_on_triangle(0.0, 0.0, 0.0, t9)
        d2 = qx * qx + qy * qy + qz * qz
        if d2 < best:
            best = d2
            bi = f
            breg = reg
            bx, by, bz = qx, qy, qz
    if inside:
        return 4, 0.0, 0.0, 0.0
    i, j, k, _l = faces[bi]
    return _reduce_tri(Y, i, j, k, breg), bx, by, bz


@njit(cache=True, inline="always")
def _reduce_tri(Y, i, j, k, reg):
    """Keep in Y the vertices of triangle (Y[i], Y[j], Y[k]) of feature ``reg``."""
    if reg == _mk.FACE:
        keep = (i, j, k)
        m = 3
    elif reg == _mk.VA:
        keep = (i, i, i)
        m = 1
    elif reg == _mk.VB:
        keep = (j, j, j)
        m = 1
    elif reg == _mk.VC:
        keep = (k, k, k)
        m = 1
    elif reg == _mk.EAB:
        keep = (i, j, j)
        m = 2
    elif reg == _mk.EBC:
        keep = (j, k, k)
        m = 2
    else:
        keep = (k, i, i)
        m = 2
    a0, a1, a2 = Y[keep[0], 0], Y[keep[0], 1], Y[keep[0], 2]
    b0, b1, b2 = Y[keep[1], 0], Y[keep[1], 1], Y[keep[1], 2]
    c0, c1, c2 = Y[keep[2], 0], Y[keep[2], 1], Y[keep[2], 2]
    Y[0, 0], Y[0, 1], Y[0, 2] = a0, a1, a2
    Y[1, 0], Y[1, 1], Y[1, 2] = b0, b1, b2
    Y[2, 0], Y[2, 1], Y[2, 2] = c0, c1, c2
    return m


@njit(cache=True)
def gjk_triangle(kind, R, c, prm, t, best, Y, t9):
    """GJK distance from the primitive to triangle t (0 if they intersect); returns
    a value >= best (a lower bound) as soon as the distance is known to be >= best."""
    vx, vy, vz = c[0] - t[0], c[1] - t[1], c[2] - t[2]
    n = 0
    for _it in range(GJK_MAX_ITER):
        vv = vx * vx + vy * vy + vz * vz
        if vv <= 1e-28:
            return 0.0
        px, py, pz = _support(kind, R, c, prm, -vx, -vy, -vz)
        # triangle support in direction v
        s0 = t[0] * vx + t[1] * vy + t[2] * vz
        s1 = t[3] * vx + t[4] * vy + t[5] * vz
        s2 = t[6] * vx + t[7] * vy + t[8] * vz
        m = 0 if (s0 >= s1 and s0 >= s2) else (1 if s1 >= s2 else 2)
        wx, wy, wz = px - t[3 * m], py - t[3 * m + 1], pz - t[3 * m + 2]
        vw = vx * wx + vy * wy + vz * wz
        nv = math.sqrt(vv)
        if vw > 0.0 and vw >= best * nv:
            return vw / nv  # lower bound already >= best
        if vv - vw <= GJK_TOL * nv:
            return nv
        Y[n, 0], Y[n, 1], Y[n, 2] = wx, wy, wz
        n, vx, vy, vz = _simplex_closest(Y, n + 1, t9)
        if n == 4:
            return 0.0
    return math.sqrt(vx * vx + vy * vy + vz * vz)


@njit(cache=True, inline="always")
def _node_bound(bmin, bmax, lox, loy, loz, hix, hiy, hiz, ax, ay, az, sx, sy, sz, ss, rho):
    """Lower bound of the distance from the capsule (segment a + u s, radius rho,
    AABB lo..hi) to the box bmin..bmax: the larger of the AABB-AABB distance and
    the distance from the segment to the box's circumscribed sphere, minus rho."""
    d2 = 0.0
    if hix < bmin[0]:
        d2 += (bmin[0] - hix) ** 2
    elif lox > bmax[0]:
        d2 += (lox - bmax[0]) ** 2
    if hiy < bmin[1]:
        d2 += (bmin[1] - hiy) ** 2
    elif loy > bmax[1]:
        d2 += (loy - bmax[1]) ** 2
    if hiz < bmin[2]:
        d2 += (bmin[2] - hiz) ** 2
    elif loz > bmax[2]:
        d2 += (loz - bmax[2]) ** 2
    mx = 0.5 * (bmin[0] + bmax[0])
    my = 0.5 * (bmin[1] + bmax[1])
    mz = 0.5 * (bmin[2] + bmax[2])
    hr = 0.5 * math.sqrt((bmax[0] - bmin[0]) ** 2 + (bmax[1] - bmin[1]) ** 2 + (bmax[2] - bmin[2]) ** 2)
    u = _clamp01(((mx - ax) * sx + (my - ay) * sy + (mz - az) * sz) / ss) if ss > 0.0 else 0.0
    lb2 = math.sqrt((ax + u * sx - mx) ** 2 + (ay + u * sy - my) ** 2 + (az + u * sz - mz) ** 2) - hr - rho
    return max(math.sqrt(d2), lb2)


@njit(cache=True, inline="always")
def _obb_aabb_gap(R, c, hs, bmin, bmax):
    """Separating-axis lower bound of the distance between the box (pose R, c,
    half sides hs) and the axis-aligned box bmin..bmax: the largest gap between
    their projections on the world axes and on the box's axes."""
    gap = 0.0
    for k in range(3):
        e = abs(R[k, 0]) * hs[0] + abs(R[k, 1]) * hs[1] + abs(R[k, 2]) * hs[2]
        g = max(bmin[k] - (c[k] + e), (c[k] - e) - bmax[k])
        if g > gap:
            gap = g
    for j in range(3):
        ax, ay, az = R[0, j], R[1, j], R[2, j]
        m = 0.5 * ((bmin[0] + bmax[0]) * ax + (bmin[1] + bmax[1]) * ay + (bmin[2] + bmax[2]) * az)
        rad = 0.5 * (abs(ax) * (bmax[0] - bmin[0]) + abs(ay) * (bmax[1] - bmin[1]) + abs(az) * (bmax[2] - bmin[2]))
        cc = c[0] * ax + c[1] * ay + c[2] * az
        g = max((m - rad) - (cc + hs[j]), (cc - hs[j]) - (m + rad))
        if g > gap:
            gap = g
    return gap


@njit(cache=True, inline="always")
def _obb_tri_gap(R, c, hs, t):
    """Separating-axis lower bound of the distance between the box and triangle t,
    on the box's axes and the triangle's normal."""
    gap = 0.0
    for j in range(3):
        ax, ay, az = R[0, j], R[1, j], R[2, j]
        p0 = t[0] * ax + t[1] * ay + t[2] * az
        p1 = t[3] * ax + t[4] * ay + t[5] * az
        p2 = t[6] * ax + t[7] * ay + t[8] * az
        cc = c[0] * ax + c[1] * ay + c[2] * az
        g = max(min(p0, p1, p2) - (cc + hs[j]), (cc - hs[j]) - max(p0, p1, p2))
        if g > gap:
            gap = g
    e1x, e1y, e1z = t[3] - t[0], t[4] - t[1], t[5] - t[2]
    e2x, e2y, e2z = t[6] - t[0], t[7] - t[1], t[8] - t[2]
    nx = e1y * e2z - e1z * e2y
    ny = e1z * e2x - e1x * e2z
    nz = e1x * e2y - e1y * e2x
    nn = math.sqrt(nx * nx + ny * ny + nz * nz)
    if nn > 0.0:
        nx, ny, nz = nx / nn, ny / nn, nz / nn
        rad = (abs(nx * R[0, 0] + ny * R[1, 0] + nz * R[2, 0]) * hs[0]
               + abs(nx * R[0, 1] + ny * R[1, 1] + nz * R[2, 1]) * hs[1]
               + abs(nx * R[0, 2] + ny * R[1, 2] + nz * R[2, 2]) * hs[2])
        g = abs((c[0] - t[0]) * nx + (c[1] - t[1]) * ny + (c[2] - t[2]) * nz) - rad
        if g > gap:
            gap = g
    return gap


@njit(cache=True)
def links_mesh_distance(kinds, Rs, cs, prms, seg, rhos, todo, limit, tris,
                         node_min, node_max, node_left, node_right, node_start, node_count):
    """Distance of each primitive ``todo[g]`` to the mesh, exact when below
    ``limit[g]``; otherwise ``limit[g]`` (the distance is then >= limit[g]).

    kinds (n,), Rs (n, 3, 3) and cs (n, 3) poses in the mesh frame, prms (n, 3)
    (sphere: r; cylinder/capsule: r, half length; box: half sides), seg (n, 6)
    and rhos (n,) the enclosing capsules.
    """
    n = kinds.shape[0]
    out = np.full(n, np.nan)
    stack = np.empty(256, dtype=np.int64)
    stack_lb = np.empty(256)
    Y = np.empty((4, 3))
    t9 = np.empty(9)
    for g in range(n):
        if not todo[g]:
            continue
        kind = kinds[g]
        R = Rs[g]
        c = cs[g]
        prm = prms[g]
        ax, ay, az, bx, by, bz = seg[g, 0], seg[g, 1], seg[g, 2], seg[g, 3], seg[g, 4], seg[g, 5]
        rho = rhos[g]
        lox, loy, loz = min(ax, bx) - rho, min(ay, by) - rho, min(az, bz) - rho
        hix, hiy, hiz = max(ax, bx) + rho, max(ay, by) + rho, max(az, bz) + rho
        sx, sy, sz = bx - ax, by - ay, bz - az
        ss = sx * sx + sy * sy + sz * sz
        best = limit[g]
        stack[0] = 0
        stack_lb[0] = -np.inf
        sp = 1
        while sp > 0:
            sp -= 1
            node = stack[sp]
            if stack_lb[sp] >= best:
                continue
            cnt = node_count[node]
            if cnt > 0:
                st = node_start[node]
                for i in range(st, st + cnt):
                    tr = tris[i]
                    D, s = _seg_tri(ax, ay, az, bx, by, bz, tr)
                    d = D - rho
                    if d >= best:
                        continue
                    if kind == K_BOX and _obb_tri_gap(R, c, prm, tr) >= best:
                        continue
                    if kind == K_BOX or (kind == K_CYLINDER and not (0.0 < s < 1.0)):
                        d = gjk_triangle(kind, R, c, prm, tr, best, Y, t9)
                    if d < best:
                        best = d
                if best <= 0.0:
                    break  # touching or crossing the surface: no need for the minimum
            else:
                l = node_left[node]
                r = node_right[node]
                lb_l = _node_bound(node_min[l], node_max[l], lox, loy, loz, hix, hiy, hiz,
                                   ax, ay, az, sx, sy, sz, ss, rho)
                lb_r = _node_bound(node_min[r], node_max[r], lox, loy, loz, hix, hiy, hiz,
                                   ax, ay, az, sx, sy, sz, ss, rho)
                if kind == K_BOX:
                    lb_l = max(lb_l, _obb_aabb_gap(R, c, prm, node_min[l], node_max[l]))
                    lb_r = max(lb_r, _obb_aabb_gap(R, c, prm, node_min[r], node_max[r]))
                # push the farther child first: the nearer is searched first
                if lb_l < lb_r:
                    far, far_lb, near, near_lb = r, lb_r, l, lb_l
                else:
                    far, far_lb, near, near_lb = l, lb_l, r, lb_r
                if far_lb < best:
                    stack[sp] = far
                    stack_lb[sp] = far_lb
                    sp += 1
                if near_lb < best:
                    stack[sp] = near
                    stack_lb[sp] = near_lb
                    sp += 1
        out[g] = best
    return out
