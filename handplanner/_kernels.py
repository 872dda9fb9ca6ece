"""Compiled (numba) kernels of the wrench-space mathematics.

Everything here works on plain arrays; the documented, validated entry points
are in :mod:`handplanner.wrench` and :mod:`handplanner.quality`.

Conventions of the kernels:

- ``P`` (k, 3): contact positions relative to the torque reference, c_i - r.
- ``AX`` (k, 3): cone axes a_i = -n_i (unit, pointing into the object).
- ``MU`` (k,): friction coefficients.
- ``Minv`` (6, 6): the linear map y = Minv w from wrench space into the
  "task" space in which the task wrench space's ellipsoid is a unit ball.
  Support queries in task space are h'(n) = h(Minv^T n), support points
  y* = Minv w*(Minv^T n).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

MODEL_MINKOWSKI = 0  # eq. 3: sum of the cone wrench spaces, |f_i| <= 1 each
MODEL_L1 = 1  # conv(union of CWS_i): sum |f_i| <= 1 (GraspIt!/Dex-Net epsilon)
MODEL_CAPS = 2  # conv(union of unit-force caps): origin inside <=> force closure

STATUS_CONVERGED = 0
STATUS_MAX_ITER = 1
STATUS_NOT_FORCE_CLOSURE = 2
STATUS_DEGENERATE = 3
STATUS_NUMERICAL = 4

_KEY_BASE = 32768  # point indices fit in 15 bits: four of them make a ridge key


# ---------------------------------------------------------------------------
# Support functions
# ---------------------------------------------------------------------------


@njit(cache=True, inline="always")
def _contact_force(vx, vy, vz, ax, ay, az, mu, caps):
    """Best unit force of one contact for the force-space direction v.

    Returns (value, fx, fy, fz). For the cone (caps False) value = |P_K(v)|,
    the norm of v's projection onto the friction cone K, and f = P_K(v)/|P_K(v)|
    (zero in the polar case). For the unit cap (caps True) value is
    max f.v over unit f in K, which is negative beyond the polar boundary.
    """
    vn = vx * ax + vy * ay + vz * az
    tx = vx - vn * ax
    ty = vy - vn * ay
    tz = vz - vn * az
    s = math.sqrt(tx * tx + ty * ty + tz * tz)
    # vn >= 0 matters for mu = 0: then s <= mu * vn also holds for v = -|v| a
    if vn >= 0.0 and s <= mu * vn:  # v inside the cone: P(v) = v
        nv = math.sqrt(vx * vx + vy * vy + vz * vz)
        if nv > 0.0:
            return nv, vx / nv, vy / nv, vz / nv
        if caps:
            return 0.0, ax, ay, az
        return 0.0, 0.0, 0.0, 0.0
    if (not caps) and mu * s <= -vn:  # polar cone: P(v) = 0
        return 0.0, 0.0, 0.0, 0.0
    if s > 0.0:
        ux = tx / s
        uy = ty / s
        uz = tz / s
    else:  # v along -a: every boundary ray is as good; take one
        if abs(ax) < 0.9:
            ux, uy, uz = 0.0, -az, ay
        else:
            ux, uy, uz = az, 0.0, -ax
        nu = math.sqrt(ux * ux + uy * uy + uz * uz)
        ux /= nu
        uy /= nu
        uz /= nu
    q = 1.0 / math.sqrt(1.0 + mu * mu)
    # boundary ray (a + mu t)/sqrt(1+mu^2); |P(v)| = (vn + mu s)/sqrt(1+mu^2)
    return q * (vn + mu * s), q * (ax + mu * ux), q * (ay + mu * uy), q * (az + mu * uz)


@njit(cache=True)
def gws_support(u, P, AX, MU, model, w):
    """Support value h(u) of a grasp wrench space, support point into ``w`` (6,).

    u is a wrench-space direction (need not be unit); the contact i sees the
    force-space direction v_i = u_f + u_t x p_i, since
    <(f, p x f), u> = f . (u_f + u_t x p).
    """
    caps = model == MODEL_CAPS
    u0, u1, u2, u3, u4, u5 = u[0], u[1], u[2], u[3], u[4], u[5]
    for j in range(6):
        w[j] = 0.0
    total = 0.0
    best = -np.inf
    for i in range(P.shape[0]):
        px, py, pz = P[i, 0], P[i, 1], P[i, 2]
        vx = u0 + (u4 * pz - u5 * py)
        vy = u1 + (u5 * px - u3 * pz)
        vz = u2 + (u3 * py - u4 * px)
        val, fx, fy, fz = _contact_force(vx, vy, vz, AX[i, 0], AX[i, 1], AX[i, 2], MU[i], caps)
        if model == MODEL_MINKOWSKI:
            total += val
            w[0] += fx
            w[1] += fy
            w[2] += fz
            w[3] += py * fz - pz * fy
            w[4] += pz * fx - px * fz
            w[5] += px * fy - py * fx
        elif val > best:
            best = val
            w[0] = fx
            w[1] = fy
            w[2] = fz
            w[3] = py * fz - pz * fy
            w[4] = pz * fx - px * fz
            w[5] = px * fy - py * fx
    if model == MODEL_MINKOWSKI:
        return total
    if model == MODEL_L1 and best <= 0.0:
        # every contact is in its polar cone: the apex (zero force) supports
        for j in range(6):
            w[j] = 0.0
        return 0.0
    return best


@njit(cache=True)
def gws_support_batch(U, P, AX, MU, model):
    """h(U[j]) and support points for many directions (m, 6)."""
    m = U.shape[0]
    values = np.empty(m)
    points = np.empty((m, 6))
    for j in range(m):
        values[j] = gws_support(U[j], P, AX, MU, model, points[j])
    return values, points


@njit(cache=True)
def _mapped_support(n, P, AX, MU, model, Minv, u_buf, w_buf, y):
    """Support in task space: h'(n) = h(Minv^T n), y = Minv w*."""
    for a in range(6):
        acc = 0.0
        for b in range(6):
            acc += Minv[b, a] * n[b]
        u_buf[a] = acc
    h = gws_support(u_buf, P, AX, MU, model, w_buf)
    for a in range(6):
        acc = 0.0
        for b in range(6):
            acc += Minv[a, b] * w_buf[b]
        y[a] = acc
    return h


@njit(cache=True, inline="always")
def _dot6(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3] + a[4] * b[4] + a[5] * b[5]


@njit(cache=True)
def _tws_support_exact(n, center, samples):
    """Support of the task wrench space (task space) in unit direction n."""
    if samples.shape[0] == 0:
        return _dot6(center, n) + 1.0
    best = -np.inf
    for j in range(samples.shape[0]):
        v = _dot6(samples[j], n)
        if v > best:
            best = v
    return best


# ---------------------------------------------------------------------------
# Distance from the origin to conv(S): Wolfe's minimum-norm-point algorithm
# ---------------------------------------------------------------------------


@njit(cache=True)
def _solve_affine_min(C, r):
    """Affine minimiser of |sum a_j C_j| with sum a_j = 1 over the r corral points.

    Returns (ok, a). Solves the KKT system [G 1; 1^T 0] [a; l] = [0; 1].
    """
    nsys = r + 1
    M = np.zeros((nsys, nsys + 1))
    for i in range(r):
        for j in range(r):
            M[i, j] = _dot6(C[i], C[j])
        M[i, r] = 1.0
        M[r, i] = 1.0
    M[r, nsys] = 1.0
    scale = 0.0
    for i in range(r):
        scale = max(scale, M[i, i])
    if scale <= 0.0:
        scale = 1.0
    for col in range(nsys):
        piv = col
        for i in range(col + 1, nsys):
            if abs(M[i, col]) > abs(M[piv, col]):
                piv = i
        if abs(M[piv, col]) <= 1e-13 * scale:
            return False, np.zeros(r)
        if piv != col:
            for j in range(nsys + 1):
                tmp = M[col, j]
                M[col, j] = M[piv, j]
                M[piv, j] = tmp
        for i in range(nsys):
            if i != col:
                fac = M[i, col] / M[col, col]
                if fac != 0.0:
                    for j in range(col, nsys + 1):
                        M[i, j] -= fac * M[col, j]
    a = np.empty(r)
    for i in range(r):
        a[i] = M[i, nsys] / M[i, i]
    return True, a


@njit(cache=True)
def min_norm_point(P, AX, MU, Minv, tol, max_iter):
    """Distance from the origin to the hull of the unit-force caps, in task space.

    The grasp wrench space always contains the origin (all fingers at zero
    force), so "distance to the GWS" is measured on S = conv(union of the
    contacts' unit-force wrenches): 0 lies in the interior of S exactly when
    the grasp is force closure (the positive span of S is then all of R^6).

    Returns (dist_lower, dist_upper, x (6,), interior, iterations): the
    minimum-norm point x of S lies within [dist_lower, dist_upper] of the
    origin; ``interior`` is True when the origin was found strictly inside a
    full-dimensional simplex of S (certified force closure).
    """
    C = np.zeros((7, 6))
    lam = np.zeros(7)
    u_buf = np.zeros(6)
    w_buf = np.zeros(6)
    s = np.zeros(6)
    x = np.zeros(6)
    n = np.zeros(6)
    # start from the support point in the direction of the mean push
    for i in range(P.shape[0]):
        for a in range(3):
            n[a] += AX[i, a]
    nn = math.sqrt(_dot6(n, n))
    if nn == 0.0:
        n[0] = 1.0
    _mapped_support(n, P, AX, MU, MODEL_CAPS, Minv, u_buf, w_buf, s)
    for a in range(6):
        C[0, a] = s[a]
        x[a] = s[a]
    lam[0] = 1.0
    r = 1
    dist_lower = 0.0
    it = 0
    interior = False
    while it < max_iter:
        it += 1
        xx = _dot6(x, x)
        xn = math.sqrt(xx)
        if xn <= tol:
            break
        for a in range(6):
            n[a] = -x[a] / xn
        _mapped_support(n, P, AX, MU, MODEL_CAPS, Minv, u_buf, w_buf, s)
        xs = _dot6(x, s) / xn  # S lies in {y : y.x/|x| >= xs}
        if xs > dist_lower:
            dist_lower = xs
        if xn - xs <= tol + 1e-9 * xn:
            break
        if r == 7:
            break  # numerically stuck on a full simplex
        duplicate = False
        for j in range(r):
            d2 = 0.0
            for a in range(6):
                d2 += (C[j, a] - s[a]) ** 2
            if d2 <= 1e-24:
                duplicate = True
        if duplicate:
            break
        for a in range(6):
            C[r, a] = s[a]
        lam[r] = 0.0
        r += 1
        # minor cycles: move to the affine minimiser, dropping points on the way
        stuck = False
        for _minor in range(16):
            ok, alpha = _solve_affine_min(C, r)
            if not ok:
                # corral affinely dependent (no more progress in floating point)
                stuck = True
                break
            positive = True
            for j in range(r):
                if alpha[j] <= 1e-14:
                    positive = False
            if positive:
                for j in range(r):
                    lam[j] = alpha[j]
                break
            theta = 1.0
            for j in range(r):
                if alpha[j] < lam[j] - 1e-300:
                    t = lam[j] / (lam[j] - alpha[j])
                    if t < theta:
                        theta = t
            for j in range(r):
                lam[j] = lam[j] + theta * (alpha[j] - lam[j])
            # remove points of zero weight (keep order compact)
            q = 0
            for j in range(r):
                if lam[j] > 1e-14:
                    for a in range(6):
                        C[q, a] = C[j, a]
                    lam[q] = lam[j]
                    q += 1
            r = q
            total = 0.0
            for j in range(r):
                total += lam[j]
            for j in range(r):
                lam[j] /= total
        if stuck:
            break
        for a in range(6):
            acc = 0.0
            for j in range(r):
                acc += lam[j] * C[j, a]
            x[a] = acc
        if r == 7:
            interior = True
            for j in range(7):
                if lam[j] <= 1e-12:
                    interior = False
            if interior:
                for a in range(6):
                    x[a] = 0.0
                break
    dist_upper = math.sqrt(_dot6(x, x))
    if dist_lower > dist_upper:
        dist_lower = dist_upper
    return dist_lower, dist_upper, x, interior, it


# ---------------------------------------------------------------------------
# The weakest-region iteration: an incremental 6D hull of exact support points
# ---------------------------------------------------------------------------


@njit(cache=True)
def _grow2(a, cap):
    out = np.empty((cap, a.shape[1]), dtype=a.dtype)
    out[: a.shape[0]] = a
    return out


@njit(cache=True)
def _grow1(a, cap):
    out = np.empty(cap, dtype=a.dtype)
    out[: a.shape[0]] = a
    return out


@njit(cache=True)
def _facet_plane(X, verts, hint, z, n_out, Q):
    """Unit outward normal and offset of the hyperplane through 6 points.

    Gram-Schmidt on the 5 edge vectors (rows of the work array Q (5, 6)),
    then the hint (a nearby facet's normal) with that span removed: cheaper
    and steadier than an SVD for the thousands of facets an evaluation
    creates. Returns (ok, offset); the normal points away from the interior
    point z.
    """
    i0 = verts[0]
    for k in range(5):
        ik = verts[k + 1]
        ne0 = 0.0
        for a in range(6):
            Q[k, a] = X[ik, a] - X[i0, a]
            ne0 += Q[k, a] * Q[k, a]
        for _pass in range(2):
            for j in range(k):
                c = 0.0
                for a in range(6):
                    c += Q[k, a] * Q[j, a]
                for a in range(6):
                    Q[k, a] -= c * Q[j, a]
        ne = 0.0
        for a in range(6):
            ne += Q[k, a] * Q[k, a]
        if ne <= 1e-24 * ne0 or ne == 0.0:
            return False, 0.0
        ne = math.sqrt(ne)
        for a in range(6):
            Q[k, a] /= ne
    best = 0.0
    for trial in range(7):
        g0 = g1 = g2 = g3 = g4 = g5 = 0.0
        if trial == 0:
            g0, g1, g2, g3, g4, g5 = hint[0], hint[1], hint[2], hint[3], hint[4], hint[5]
        elif trial == 1:
            g0 = 1.0
        elif trial == 2:
            g1 = 1.0
        elif trial == 3:
            g2 = 1.0
        elif trial == 4:
            g3 = 1.0
        elif trial == 5:
            g4 = 1.0
        else:
            g5 = 1.0
        for _pass in range(2):
            for j in range(5):
                c = g0 * Q[j, 0] + g1 * Q[j, 1] + g2 * Q[j, 2] + g3 * Q[j, 3] + g4 * Q[j, 4] + g5 * Q[j, 5]
                g0 -= c * Q[j, 0]
                g1 -= c * Q[j, 1]
                g2 -= c * Q[j, 2]
                g3 -= c * Q[j, 3]
                g4 -= c * Q[j, 4]
                g5 -= c * Q[j, 5]
        ng = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2 + g3 * g3 + g4 * g4 + g5 * g5)
        if ng > best:
            best = ng
            n_out[0] = g0 / ng
            n_out[1] = g1 / ng
            n_out[2] = g2 / ng
            n_out[3] = g3 / ng
            n_out[4] = g4 / ng
            n_out[5] = g5 / ng
        if best > 0.3:
            break
    if best <= 1e-12:
        return False, 0.0
    side = 0.0
    for a in range(6):
        side += n_out[a] * (z[a] - X[i0, a])
    if side > 0.0:
        for a in range(6):
            n_out[a] = -n_out[a]
    d = 0.0
    for k in range(6):
        for a in range(6):
            d += n_out[a] * X[verts[k], a]
    return True, d / 6.0


@njit(cache=True)
def _heap_push(hk, hi, hg, size, key, idx, gen):
    if size >= hk.shape[0]:
        cap = 2 * hk.shape[0]
        hk = _grow1(hk, cap)
        hi = _grow1(hi, cap)
        hg = _grow1(hg, cap)
    pos = size
    hk[pos] = key
    hi[pos] = idx
    hg[pos] = gen
    while pos > 0:
        parent = (pos - 1) // 2
        if hk[parent] <= hk[pos]:
            break
        hk[parent], hk[pos] = hk[pos], hk[parent]
        hi[parent], hi[pos] = hi[pos], hi[parent]
        hg[parent], hg[pos] = hg[pos], hg[parent]
        pos = parent
    return hk, hi, hg, size + 1


@njit(cache=True)
def _heap_pop(hk, hi, hg, size):
    key, idx, gen = hk[0], hi[0], hg[0]
    size -= 1
    hk[0], hi[0], hg[0] = hk[size], hi[size], hg[size]
    pos = 0
    while True:
        left = 2 * pos + 1
        if left >= size:
            break
        child = left
        if left + 1 < size and hk[left + 1] < hk[left]:
            child = left + 1
        if hk[child] >= hk[pos]:
            break
        hk[child], hk[pos] = hk[pos], hk[child]
        hi[child], hi[pos] = hi[pos], hi[child]
        hg[child], hg[pos] = hg[pos], hg[child]
        pos = child
    return key, idx, gen, size


@njit(cache=True)
def _ratio(d, hT):
    """Largest k with k * TWS inside the half-space n.x <= d, given h_TWS(n)."""
    if hT > 1e-300:
        return d / hT
    return np.inf if d >= 0.0 else -np.inf


@njit(cache=True)
def weakest_region(P, AX, MU, model, Minv, center, samples, init_dirs, tol_rel, tol_abs, max_iter):
    """The paper's iterative "weakest region" algorithm (section IV).

    Finds k* = min over unit n of h_G'(n) / h_T'(n) in task space: the largest
    k with k * TWS inside the GWS (eq. 6). An inner polytope of exact support
    points is grown only where the scaled TWS touches it: the facet with the
    least ratio offset / h_T(normal) bounds k* from below; the support value
    in that facet's normal bounds it from above; the support point is added
    and the facet disappears. Stops when upper - lower <= max(tol_rel*upper,
    tol_abs).

    With ``samples`` (m, 6) the TWS is their convex hull (h_T = max over the
    samples); the ellipsoid (center + unit ball) then encloses them and its
    ratio is a cheap lower bound used to evaluate the exact ratio lazily.

    Returns (lower, upper, direction (6,), iterations, status, n_points, n_facets).
    """
    n_init = init_dirs.shape[0]
    pcap = n_init + max_iter + 8
    X = np.empty((pcap, 6))
    u_buf = np.zeros(6)
    w_buf = np.zeros(6)
    y = np.zeros(6)
    best_dir = np.zeros(6)
    upper = np.inf
    lower = -np.inf
    npts = 0
    for t in range(n_init):
        n = init_dirs[t].copy()
        nn = math.sqrt(_dot6(n, n))
        for a in range(6):
            n[a] /= nn
        h = _mapped_support(n, P, AX, MU, model, Minv, u_buf, w_buf, y)
        hT = _tws_support_exact(n, center, samples)
        if hT > 1e-300:
            r = h / hT
            if r < upper:
                upper = r
                best_dir[:] = n
        X[npts] = y
        npts += 1
    scale = 0.0
    for t in range(npts):
        scale = max(scale, math.sqrt(_dot6(X[t], X[t])))
    if scale == 0.0:
        return 0.0, 0.0, best_dir, 0, STATUS_DEGENERATE, npts, 0, 0, 0
    eps = 1e-11 * scale

    # --- initial simplex: greedy, affinely independent ------------------
    simplex = np.empty(7, dtype=np.int64)
    basis = np.zeros((6, 6))
    simplex[0] = 0
    dmax = -1.0
    for t in range(1, npts):
        e = X[t] - X[0]
        d2 = _dot6(e, e)
        if d2 > dmax:
            dmax = d2
            simplex[1] = t
    rank = 0
    for step in range(1, 7):
        if step > 1:
            dmax = -1.0
            for t in range(npts):
                e = X[t] - X[0]
                for _pass in range(2):
                    for j in range(rank):
                        c = _dot6(e, basis[j])
                        for a in range(6):
                            e[a] -= c * basis[j, a]
                d2 = _dot6(e, e)
                if d2 > dmax:
                    dmax = d2
                    simplex[step] = t
        e = X[simplex[step]] - X[0]
        for _pass in range(2):
            for j in range(rank):
                c = _dot6(e, basis[j])
                for a in range(6):
                    e[a] -= c * basis[j, a]
        ne = math.sqrt(_dot6(e, e))
        if ne <= 1e-9 * scale:
            break
        for a in range(6):
            basis[rank, a] = e[a] / ne
        rank += 1
    if rank < 6:
        # flat GWS: it lies in a hyperplane through the origin (it contains
        # the origin), so along its normal nothing can be resisted: k* = 0.
        g = np.zeros(6)
        bestg = 0.0
        for trial in range(6):
            cand = np.zeros(6)
            cand[trial] = 1.0
            for _pass in range(2):
                for j in range(rank):
                    c = _dot6(cand, basis[j])
                    for a in range(6):
                        cand[a] -= c * basis[j, a]
            nc = math.sqrt(_dot6(cand, cand))
            if nc > bestg:
                bestg = nc
                g[:] = cand / nc
        for sgn in (1.0, -1.0):
            n = sgn * g
            h = _mapped_support(n, P, AX, MU, model, Minv, u_buf, w_buf, y)
            hT = _tws_support_exact(n, center, samples)
            r = _ratio(h, hT)
            if r < upper:
                upper = r
                best_dir[:] = n
        return 0.0, max(upper, 0.0), best_dir, 0, STATUS_DEGENERATE, npts, 0, 0, 0

    # --- facet storage ----------------------------------------------------
    fcap = 256
    FV = np.empty((fcap, 6), dtype=np.int64)
    FN = np.empty((fcap, 6))
    FD = np.empty(fcap)
    FNB = np.empty((fcap, 6), dtype=np.int64)
    FALIVE = np.zeros(fcap, dtype=np.bool_)
    FGEN = np.zeros(fcap, dtype=np.int64)
    FHT = np.empty(fcap)  # exact h_T of the normal, or nan when not yet evaluated
    FVIS = np.zeros(fcap, dtype=np.int64)
    FTEST = np.zeros(fcap, dtype=np.int64)
    nslots = 0
    free = np.empty(fcap, dtype=np.int64)
    nfree = 0
    hk = np.empty(1024)
    hi = np.empty(1024, dtype=np.int64)
    hg = np.empty(1024, dtype=np.int64)
    hsize = 0
    lazy = samples.shape[0] > 0

    z = np.zeros(6)
    for j in range(7):
        z += X[simplex[j]]
    z /= 7.0
    verts = np.empty(6, dtype=np.int64)
    nrm = np.zeros(6)
    hint = np.zeros(6)
    Qwork = np.empty((5, 6))
    for j in range(7):
        q = 0
        for m in range(7):
            if m != j:
                verts[q] = simplex[m]
                q += 1
        for a in range(6):
            hint[a] = X[simplex[j]][a] - z[a]
            hint[a] = -hint[a]
        ok, d = _facet_plane(X, verts, hint, z, nrm, Qwork)
        if not ok:
            return 0.0, upper, best_dir, 0, STATUS_NUMERICAL, npts, 0, 0, 0
        f = nslots
        nslots += 1
        FV[f] = verts
        FN[f] = nrm
        FD[f] = d
        FALIVE[f] = True
        q = 0
        for m in range(7):
            if m != j:
                FNB[f, q] = m  # the facet opposite simplex vertex m is facet m
                q += 1
        hE = _dot6(center, nrm) + 1.0
        if lazy:
            FHT[f] = np.nan
        else:
            FHT[f] = hE
        hk, hi, hg, hsize = _heap_push(hk, hi, hg, hsize, _ratio(d, hE), f, FGEN[f])

    # --- insertion of a point beyond a known visible facet ----------------
    stamp = 0
    stack = np.empty(64, dtype=np.int64)
    visl = np.empty(64, dtype=np.int64)
    hor_f = np.empty(64, dtype=np.int64)
    hor_j = np.empty(64, dtype=np.int64)
    hor_g = np.empty(64, dtype=np.int64)
    newN = np.empty((64, 6))
    newD = np.empty(64)
    newV = np.empty((64, 6), dtype=np.int64)
    keys_buf = np.empty(512, dtype=np.int64)
    kt = np.empty(512, dtype=np.int64)
    km = np.empty(512, dtype=np.int64)
    four = np.empty(4, dtype=np.int64)
    slots_buf = np.empty(256, dtype=np.int64)
    status = STATUS_CONVERGED
    iterations = 0
    created = 7
    nvis_total = 0

    in_simplex = np.zeros(npts, dtype=np.bool_)
    for j in range(7):
        in_simplex[simplex[j]] = True

    pending = 0  # index of the next initial point to insert
    while True:
        # choose the point to insert and its first visible facet
        f0 = -1
        pidx = -1
        if pending < npts:
            # initial points: find a visible facet by a scan (few facets yet)
            while pending < npts and f0 < 0:
                if not in_simplex[pending]:
                    bestv = eps
                    for f in range(nslots):
                        if FALIVE[f]:
                            v = _dot6(FN[f], X[pending]) - FD[f]
                            if v > bestv:
                                bestv = v
                                f0 = f
                    if f0 >= 0:
                        pidx = pending
                pending += 1
            if f0 < 0:
                continue  # every remaining initial point was inside
        else:
            # weakest region: the facet of least ratio, exact values lazily
            found = False
            while hsize > 0:
                key, f, gen, hsize = _heap_pop(hk, hi, hg, hsize)
                if (not FALIVE[f]) or gen != FGEN[f]:
                    continue
                if np.isnan(FHT[f]):
                    FHT[f] = _tws_support_exact(FN[f], center, samples)
                    hk, hi, hg, hsize = _heap_push(hk, hi, hg, hsize, _ratio(FD[f], FHT[f]), f, gen)
                    continue
                found = True
                lower = key
                # keep it in the heap: it stays the minimum if we stop here
                hk, hi, hg, hsize = _heap_push(hk, hi, hg, hsize, key, f, gen)
                break
            if not found:
                status = STATUS_NUMERICAL
                break
            if upper - lower <= max(tol_rel * abs(upper), tol_abs):
                status = STATUS_CONVERGED
                break
            if iterations >= max_iter:
                status = STATUS_MAX_ITER
                break
            n = FN[f]
            h = _mapped_support(n, P, AX, MU, model, Minv, u_buf, w_buf, y)
            r = _ratio(h, FHT[f])
            if r < upper:
                upper = r
                best_dir[:] = n
            iterations += 1
            if upper <= tol_abs:
                # a direction in which the grasp cannot push: not force closure
                status = STATUS_NOT_FORCE_CLOSURE
                break
            if upper - lower <= max(tol_rel * abs(upper), tol_abs):
                status = STATUS_CONVERGED
                break
            if _dot6(n, y) - FD[f] <= eps:
                status = STATUS_CONVERGED
                break
            X[npts] = y
            pidx = npts
            npts += 1
            f0 = f

        # ---- beneath-beyond update ----
        stamp += 1
        p = X[pidx]
        nvis = 0
        nhor = 0
        sp = 0
        stack[sp] = f0
        sp += 1
        FVIS[f0] = stamp
        while sp > 0:
            sp -= 1
            f = stack[sp]
            if nvis >= visl.shape[0]:
                visl = _grow1(visl, 2 * visl.shape[0])
            visl[nvis] = f
            nvis += 1
            for j in range(6):
                g = FNB[f, j]
                if FVIS[g] == stamp:
                    continue
                if FTEST[g] != stamp:
                    if _dot6(FN[g], p) - FD[g] > eps:
                        FVIS[g] = stamp
                        if sp >= stack.shape[0]:
                            stack = _grow1(stack, 2 * stack.shape[0])
                        stack[sp] = g
                        sp += 1
                        continue
                    FTEST[g] = stamp
                if nhor >= hor_f.shape[0]:
                    cap = 2 * hor_f.shape[0]
                    hor_f = _grow1(hor_f, cap)
                    hor_j = _grow1(hor_j, cap)
                    hor_g = _grow1(hor_g, cap)
                    newN = _grow2(newN, cap)
                    newD = _grow1(newD, cap)
                    newV = _grow2(newV, cap)
                hor_f[nhor] = f
                hor_j[nhor] = j
                hor_g[nhor] = g
                nhor += 1
        # new facets, computed before anything is changed
        failed = False
        for t in range(nhor):
            f = hor_f[t]
            for a in range(6):
                verts[a] = FV[f, a]
            verts[hor_j[t]] = pidx
            ok, d = _facet_plane(X, verts, FN[f], z, nrm, Qwork)
            if not ok:
                failed = True
                break
            newV[t] = verts
            newN[t] = nrm
            newD[t] = d
        # neighbours among the new facets: they pair up across ridges that
        # contain p, identified by the 4 horizon vertices they share
        nkeys = 5 * nhor
        if nkeys > keys_buf.shape[0]:
            keys_buf = np.empty(2 * nkeys, dtype=np.int64)
            kt = np.empty(2 * nkeys, dtype=np.int64)
            km = np.empty(2 * nkeys, dtype=np.int64)
        keys = keys_buf[:nkeys]
        if not failed:
            c = 0
            for t in range(nhor):
                jt = hor_j[t]
                for m in range(6):
                    if m == jt:
                        continue
                    q = 0
                    for a in range(6):
                        if a != m and a != jt:
                            four[q] = newV[t, a]
                            q += 1
                    four.sort()
                    keys[c] = ((four[0] * _KEY_BASE + four[1]) * _KEY_BASE + four[2]) * _KEY_BASE + four[3]
                    kt[c] = t
                    km[c] = m
                    c += 1
            order = np.argsort(keys)
            i = 0
            while i < nkeys:
                if i + 1 >= nkeys or keys[order[i]] != keys[order[i + 1]]:
                    failed = True
                    break
                if i + 2 < nkeys and keys[order[i + 2]] == keys[order[i]]:
                    failed = True
                    break
                i += 2
        if failed:
            status = STATUS_NUMERICAL
            if pidx == npts - 1 and pending >= npts:
                npts -= 1
            if pending < npts:
                continue  # skip this initial point
            break
        # commit: allocate slots (reuse facets freed before this step)
        if nhor > slots_buf.shape[0]:
            slots_buf = np.empty(2 * nhor, dtype=np.int64)
        slots = slots_buf
        for t in range(nhor):
            if nfree > 0:
                nfree -= 1
                slots[t] = free[nfree]
            else:
                if nslots >= FV.shape[0]:
                    cap = 2 * FV.shape[0]
                    FV = _grow2(FV, cap)
                    FN = _grow2(FN, cap)
                    FD = _grow1(FD, cap)
                    FNB = _grow2(FNB, cap)
                    FALIVE = _grow1(FALIVE, cap)
                    FGEN = _grow1(FGEN, cap)
                    FHT = _grow1(FHT, cap)
                    FVIS = _grow1(FVIS, cap)
                    FTEST = _grow1(FTEST, cap)
                    FALIVE[nslots:] = False
                    FGEN[nslots:] = 0
                    FVIS[nslots:] = 0
                    FTEST[nslots:] = 0
                    free = _grow1(free, cap)
                slots[t] = nslots
                nslots += 1
        for t in range(nhor):
            s = slots[t]
            FV[s] = newV[t]
            FN[s] = newN[t]
            FD[s] = newD[t]
            FGEN[s] += 1
            FALIVE[s] = True
            FVIS[s] = 0
            FTEST[s] = 0
            g = hor_g[t]
            FNB[s, hor_j[t]] = g
            for a in range(6):
                if FNB[g, a] == hor_f[t]:
                    FNB[g, a] = s
                    break
        i = 0
        while i < nkeys:
            e1 = order[i]
            e2 = order[i + 1]
            FNB[slots[kt[e1]], km[e1]] = slots[kt[e2]]
            FNB[slots[kt[e2]], km[e2]] = slots[kt[e1]]
            i += 2
        created += nhor
        nvis_total += nvis
        for t in range(nvis):
            f = visl[t]
            FALIVE[f] = False
            if nfree >= free.shape[0]:
                free = _grow1(free, 2 * free.shape[0])
            free[nfree] = f
            nfree += 1
        for t in range(nhor):
            s = slots[t]
            hE = _dot6(center, FN[s]) + 1.0
            if lazy:
                FHT[s] = np.nan
            else:
                FHT[s] = hE
            hk, hi, hg, hsize = _heap_push(hk, hi, hg, hsize, _ratio(FD[s], hE), s, FGEN[s])

    nf = 0
    for f in range(nslots):
        if FALIVE[f]:
            nf += 1
    return lower, upper, best_dir, iterations, status, npts, nf, created, hsize
