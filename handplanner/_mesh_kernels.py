"""Numba kernels behind :class:`handplanner.objects.GraspObject` surface queries.

A bounding-volume hierarchy of axis-aligned boxes over the triangles, built
once per mesh, answers two batched queries exactly:

- :func:`closest_points`: closest surface point, the closest *feature*
  (face interior, edge or vertex) and hence the angle-weighted pseudo-normal
  of Baerentzen & Aanaes (2005), whose sign test gives inside/outside
  correctly for any watertight, consistently wound mesh.
- :func:`ray_cast`: first hit of each ray (Moeller-Trumbore).

Everything is plain arrays so that kernels compile once (``cache=True``
keeps the machine code in ``__pycache__`` between runs) and so that the
class owning the arrays stays a thin Python object.  Single-threaded on
purpose: callers batch, and the machine may be shared.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# region codes returned by _closest_on_triangle; indices into the
# (n_faces, 7, 3) feature-normal table built by feature_normals()
FACE, VA, VB, VC, EAB, EBC, ECA = 0, 1, 2, 3, 4, 5, 6

LEAF_SIZE = 4


@njit(cache=True)
def build_bvh(tri_min: np.ndarray, tri_max: np.ndarray, centroid: np.ndarray, leaf_size: int):
    """Median-split AABB tree over triangles.

    Returns (node_min (m,3), node_max (m,3), node_left (m,), node_right (m,),
    node_start (m,), node_count (m,), order (n,)): a leaf has count > 0 and
    holds triangles order[start:start+count]; an inner node has count 0.
    """
    n = tri_min.shape[0]
    cap = max(1, 2 * n)
    node_min = np.empty((cap, 3))
    node_max = np.empty((cap, 3))
    node_left = -np.ones(cap, dtype=np.int64)
    node_right = -np.ones(cap, dtype=np.int64)
    node_start = np.zeros(cap, dtype=np.int64)
    node_count = np.zeros(cap, dtype=np.int64)
    order = np.arange(n)
    stack_node = np.empty(128, dtype=np.int64)
    stack_s = np.empty(128, dtype=np.int64)
    stack_e = np.empty(128, dtype=np.int64)
    n_nodes = 1
    sp = 0
    stack_node[0] = 0
    stack_s[0] = 0
    stack_e[0] = n
    sp = 1
    while sp > 0:
        sp -= 1
        node = stack_node[sp]
        s = stack_s[sp]
        e = stack_e[sp]
        cmin = np.full(3, np.inf)
        cmax = np.full(3, -np.inf)
        for k in range(3):
            lo = np.inf
            hi = -np.inf
            for i in range(s, e):
                t = order[i]
                if tri_min[t, k] < lo:
                    lo = tri_min[t, k]
                if tri_max[t, k] > hi:
                    hi = tri_max[t, k]
                c = centroid[t, k]
                if c < cmin[k]:
                    cmin[k] = c
                if c > cmax[k]:
                    cmax[k] = c
            node_min[node, k] = lo
            node_max[node, k] = hi
        axis = 0
        ext = cmax[0] - cmin[0]
        for k in range(1, 3):
            if cmax[k] - cmin[k] > ext:
                ext = cmax[k] - cmin[k]
                axis = k
        if e - s <= leaf_size or ext <= 0.0:
            node_start[node] = s
            node_count[node] = e - s
            continue
        keys = np.empty(e - s)
        for i in range(s, e):
            keys[i - s] = centroid[order[i], axis]
        perm = np.argsort(keys, kind="mergesort")
        sub = order[s:e].copy()
        for i in range(e - s):
            order[s + i] = sub[perm[i]]
        mid = (s + e) // 2
        left = n_nodes
        right = n_nodes + 1
        n_nodes += 2
        node_left[node] = left
        node_right[node] = right
        stack_node[sp] = left
        stack_s[sp] = s
        stack_e[sp] = mid
        sp += 1
        stack_node[sp] = right
        stack_s[sp] = mid
        stack_e[sp] = e
        sp += 1
    return (node_min[:n_nodes].copy(), node_max[:n_nodes].copy(), node_left[:n_nodes].copy(),
            node_right[:n_nodes].copy(), node_start[:n_nodes].copy(), node_count[:n_nodes].copy(), order)


@njit(cache=True, inline="always")
def _box_dist2(p0, p1, p2, bmin, bmax):
    d = 0.0
    q = (p0, p1, p2)
    for k in range(3):
        v = q[k]
        if v < bmin[k]:
            d += (bmin[k] - v) ** 2
        elif v > bmax[k]:
            d += (v - bmax[k]) ** 2
    return d


@njit(cache=True, inline="always")
def _closest_on_triangle(px, py, pz, t):
    """Closest point on triangle t = (ax, ay, az, bx, ..., cz) to p and its region.

    Ericson, Real-Time Collision Detection 5.1.5, written out in scalars so
    that the inner loop allocates nothing. Returns (qx, qy, qz, region).
    """
    ax, ay, az = t[0], t[1], t[2]
    abx, aby, abz = t[3] - ax, t[4] - ay, t[5] - az
    acx, acy, acz = t[6] - ax, t[7] - ay, t[8] - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return ax, ay, az, VA
    bpx, bpy, bpz = px - t[3], py - t[4], pz - t[5]
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return t[3], t[4], t[5], VB
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        return ax + v * abx, ay + v * aby, az + v * abz, EAB
    cpx, cpy, cpz = px - t[6], py - t[7], pz - t[8]
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return t[6], t[7], t[8], VC
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        return ax + w * acx, ay + w * acy, az + w * acz, ECA
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return (t[3] + w * (t[6] - t[3]), t[4] + w * (t[7] - t[4]), t[5] + w * (t[8] - t[5]), EBC)
    denom = va + vb + vc
    if denom <= 0.0:
        # zero-area triangle that slipped through: its closest point lies on
        # an edge, which the neighbouring faces own as well
        return ax, ay, az, VA
    denom = 1.0 / denom
    v = vb * denom
    w = vc * denom
    return ax + abx * v + acx * w, ay + aby * v + acy * w, az + abz * v + acz * w, FACE


@njit(cache=True)
def closest_points(points, tris, fnormals7, node_min, node_max, node_left, node_right,
                   node_start, node_count, order):
    """Exact closest surface point of each query point.

    ``tris`` (n_faces, 9) holds the triangle corners in BVH order
    (``tris[i]`` is face ``order[i]``) so that leaves read contiguous memory.
    Returns (closest (n,3), normal (n,3), signed_distance (n,), face (n,),
    region (n,)); normal is the unit pseudo-normal of the closest feature,
    the sign of the distance is that of dot(p - closest, normal).
    """
    n = points.shape[0]
    out_p = np.empty((n, 3))
    out_n = np.empty((n, 3))
    out_d = np.empty(n)
    out_f = np.empty(n, dtype=np.int64)
    out_r = np.empty(n, dtype=np.int64)
    stack = np.empty(256, dtype=np.int64)
    for qi in range(n):
        px, py, pz = points[qi, 0], points[qi, 1], points[qi, 2]
        best = np.inf
        best_i = 0
        best_r = 0
        bx = by = bz = 0.0
        stack[0] = 0
        sp = 1
        while sp > 0:
            sp -= 1
            node = stack[sp]
            if _box_dist2(px, py, pz, node_min[node], node_max[node]) >= best:
                continue
            cnt = node_count[node]
            if cnt > 0:
                st = node_start[node]
                for i in range(st, st + cnt):
                    qx, qy, qz, reg = _closest_on_triangle(px, py, pz, tris[i])
                    d2 = (qx - px) ** 2 + (qy - py) ** 2 + (qz - pz) ** 2
                    if d2 < best:
                        best = d2
                        best_i = i
                        best_r = reg
                        bx, by, bz = qx, qy, qz
            else:
                l = node_left[node]
                r = node_right[node]
                dl = _box_dist2(px, py, pz, node_min[l], node_max[l])
                dr = _box_dist2(px, py, pz, node_min[r], node_max[r])
                # push the farther child first so that the nearer is searched
                # first and tightens the bound early
                if dl < dr:
                    if dr < best:
                        stack[sp] = r
                        sp += 1
                    if dl < best:
                        stack[sp] = l
                        sp += 1
                else:
                    if dl < best:
                        stack[sp] = l
                        sp += 1
                    if dr < best:
                        stack[sp] = r
                        sp += 1
        f = order[best_i]
        nx, ny, nz = fnormals7[f, best_r, 0], fnormals7[f, best_r, 1], fnormals7[f, best_r, 2]
        s = (px - bx) * nx + (py - by) * ny + (pz - bz) * nz
        dist = np.sqrt(best)
        out_p[qi, 0], out_p[qi, 1], out_p[qi, 2] = bx, by, bz
        out_n[qi, 0], out_n[qi, 1], out_n[qi, 2] = nx, ny, nz
        out_d[qi] = -dist if s < 0.0 else dist
        out_f[qi] = f
        out_r[qi] = best_r
    return out_p, out_n, out_d, out_f, out_r


@njit(cache=True)
def ray_cast(origins, directions, tris, node_min, node_max, node_left, node_right,
             node_start, node_count, order):
    """First hit of each ray (unit directions) with any triangle, both sides.

    ``tris`` as in :func:`closest_points`. Returns (face (n,) or -1, t (n,)
    distance along the ray, inf if no hit).
    """
    n = origins.shape[0]
    out_f = -np.ones(n, dtype=np.int64)
    out_t = np.full(n, np.inf)
    stack = np.empty(256, dtype=np.int64)
    inv = np.empty(3)
    for qi in range(n):
        o = origins[qi]
        d = directions[qi]
        ox, oy, oz = o[0], o[1], o[2]
        dx, dy, dz = d[0], d[1], d[2]
        for k in range(3):
            inv[k] = 1.0 / d[k] if d[k] != 0.0 else np.inf
        best = np.inf
        best_f = -1
        stack[0] = 0
        sp = 1
        while sp > 0:
            sp -= 1
            node = stack[sp]
            # slab test; nan from 0*inf means the ray lies in a slab plane,
            # treated as inside the slab
            t0 = 0.0
            t1 = best
            for k in range(3):
                ta = (node_min[node, k] - o[k]) * inv[k]
                tb = (node_max[node, k] - o[k]) * inv[k]
                if ta > tb:
                    ta, tb = tb, ta
                if ta > t0:
                    t0 = ta
                if tb < t1:
                    t1 = tb
            if t0 > t1:
                continue
            cnt = node_count[node]
            if cnt > 0:
                st = node_start[node]
                for i in range(st, st + cnt):
                    tr = tris[i]
                    e1x, e1y, e1z = tr[3] - tr[0], tr[4] - tr[1], tr[5] - tr[2]
                    e2x, e2y, e2z = tr[6] - tr[0], tr[7] - tr[1], tr[8] - tr[2]
                    px = dy * e2z - dz * e2y
                    py = dz * e2x - dx * e2z
                    pz = dx * e2y - dy * e2x
                    det = e1x * px + e1y * py + e1z * pz
                    if det == 0.0:
                        continue
                    idet = 1.0 / det
                    tx, ty, tz = ox - tr[0], oy - tr[1], oz - tr[2]
                    u = (tx * px + ty * py + tz * pz) * idet
                    if u < 0.0 or u > 1.0:
                        continue
                    qx = ty * e1z - tz * e1y
                    qy = tz * e1x - tx * e1z
                    qz = tx * e1y - ty * e1x
                    v = (dx * qx + dy * qy + dz * qz) * idet
                    if v < 0.0 or u + v > 1.0:
                        continue
                    t = (e2x * qx + e2y * qy + e2z * qz) * idet
                    if t >= 0.0 and t < best:
                        best = t
                        best_f = order[i]
            else:
                stack[sp] = node_left[node]
                sp += 1
                stack[sp] = node_right[node]
                sp += 1
        out_f[qi] = best_f
        out_t[qi] = best
    return out_f, out_t


def feature_normals(vertices: np.ndarray, faces: np.ndarray, face_normals: np.ndarray,
                    face_angles: np.ndarray, faces_unique_edges: np.ndarray,
                    n_edges: int) -> np.ndarray:
    """(n_faces, 7, 3) unit pseudo-normals indexed by [face, region code].

    Vertex normals are angle-weighted, edge normals the sum of the adjacent
    face normals (Baerentzen & Aanaes): with these the sign of
    dot(p - closest, normal) is exact for watertight, consistently wound
    meshes, whichever feature is closest.
    """
    vn = np.zeros((len(vertices), 3))
    w = face_angles[:, :, None] * face_normals[:, None, :]
    np.add.at(vn, faces.ravel(), w.reshape(-1, 3))
    en = np.zeros((n_edges, 3))
    np.add.at(en, faces_unique_edges.ravel(), np.repeat(face_normals, 3, axis=0))

    def unit(x: np.ndarray) -> np.ndarray:
        norm = np.linalg.norm(x, axis=-1, keepdims=True)
        return np.divide(x, norm, out=np.zeros_like(x), where=norm > 0)

    vn = unit(vn)
    en = unit(en)
    out = np.empty((len(faces), 7, 3))
    out[:, FACE] = face_normals
    out[:, VA] = vn[faces[:, 0]]
    out[:, VB] = vn[faces[:, 1]]
    out[:, VC] = vn[faces[:, 2]]
    # trimesh orders a face's edges (0,1), (1,2), (2,0)
    out[:, EAB] = en[faces_unique_edges[:, 0]]
    out[:, EBC] = en[faces_unique_edges[:, 1]]
    out[:, ECA] = en[faces_unique_edges[:, 2]]
    return np.ascontiguousarray(out)
