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
from llvmlite import ir as llvmir
from numba import njit, types
from numba.extending import intrinsic

MODEL_MINKOWSKI = 0  # eq. 3: sum of the cone wrench spaces, |f_i| <= 1 each
MODEL_L1 = 1  # conv(union of CWS_i): sum |f_i| <= 1 (GraspIt!/Dex-Net epsilon)
MODEL_CAPS = 2  # conv(union of unit-force caps): origin inside <=> force closure

STATUS_CONVERGED = 0
STATUS_MAX_ITER = 1
STATUS_NOT_FORCE_CLOSURE = 2
STATUS_DEGENERATE = 3
STATUS_NUMERICAL = 4
# Stabilised queries (see weakest_region): the facet normal is tilted by
# TILT (the ``tilt`` that quality.py passes) toward the best direction so far,
# when within 0.3 rad of it.
TILT = 0.4
TILT_COS = math.cos(0.3)
# fixed tilts of a query direction after a refused insertion (deterministic)
PERTURB = np.random.default_rng(7).normal(size=(16, 6))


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
    # vn >= 0 matters for mu = 0 only: v along -a gives s = 0 <= mu vn = -0.0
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


#: With more TWS samples (plus packed ellipsoid rows) than this, facets get
#: the metric's bound first and their exact ratio lazily (weakest_region).
LAZY_MIN = 32


@njit(cache=True)
def _tws_support_exact(n, center, samples, ellipsoids):
    """Support of the task wrench space (task space) in unit direction n.

    Without samples and ellipsoids the TWS is the unit ball about
    ``center``: h = center.n + 1. Otherwise it is the convex hull of the
    samples (m, 6) and of the ellipsoids packed in ``ellipsoids`` (7 E, 6):
    block e is a centre row c_e and the six rows of B_e, the ellipsoid
    {c_e + B_e^T z : |z| <= 1} (B_e may be singular: a flat or a point
    ellipsoid), whose support is c_e.n + |B_e n|; h is the largest of them.
    """
    if samples.shape[0] == 0 and ellipsoids.shape[0] == 0:
        return _dot6(center, n) + 1.0
    best = -np.inf
    for j in range(samples.shape[0]):
        v = _dot6(samples[j], n)
        if v > best:
            best = v
    for e in range(ellipsoids.shape[0] // 7):
        b = 7 * e
        sq = 0.0
        for a in range(1, 7):
            t = _dot6(ellipsoids[b + a], n)
            sq += t * t
        v = _dot6(ellipsoids[b], n) + math.sqrt(sq)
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
def _plane_spread(X, verts, n, ulp):
    """Bound on |n.x - d| over the 6 vertices of a plane computed from them."""
    smin = np.inf
    smax = -np.inf
    for k in range(6):
        s = _dot6(n, X[verts[k]])
        smin = min(smin, s)
        smax = max(smax, s)
    return smax - smin + ulp


@njit(cache=True)
def _ratio(d, hT):
    """Largest k with k * TWS inside the half-space n.x <= d, given h_TWS(n)."""
    if hT > 1e-300:
        return d / hT
    return np.inf if d >= 0.0 else -np.inf


@njit(cache=True)
def _initial_points(P, AX, MU, model, Minv, center, samples, ellipsoids, init_dirs, X, best_dir):
    """Support points of the initial directions into X; returns (npts, upper)."""
    u_buf = np.zeros(6)
    w_buf = np.zeros(6)
    y = np.zeros(6)
    n = np.zeros(6)
    upper = np.inf
    for t in range(init_dirs.shape[0]):
        nn = math.sqrt(_dot6(init_dirs[t], init_dirs[t]))
        for a in range(6):
            n[a] = init_dirs[t, a] / nn
        h = _mapped_support(n, P, AX, MU, model, Minv, u_buf, w_buf, y)
        hT = _tws_support_exact(n, center, samples, ellipsoids)
        if hT > 1e-300:
            r = h / hT
            if r < upper:
                upper = r
                best_dir[:] = n
        X[t] = y
    return init_dirs.shape[0], upper


@njit(cache=True, inline="always")
def _hpush_ng(hk, hi, size, key, idx):
    """Push onto the binary min-heap without growth (the caller guarantees size < hk.shape[0])."""
    pos = size
    while pos > 0:
        parent = (pos - 1) >> 1
        if hk[parent] <= key:
            break
        hk[pos] = hk[parent]
        hi[pos] = hi[parent]
        pos = parent
    hk[pos] = key
    hi[pos] = idx
    return size + 1


@njit(cache=True)
def _hpush(hk, hi, size, key, idx):
    """Push onto the binary min-heap (hk keys, hi facets); grows the arrays."""
    if size >= hk.shape[0]:
        hk = _grow1(hk, 2 * hk.shape[0])
        hi = _grow1(hi, 2 * hi.shape[0])
    return hk, hi, _hpush_ng(hk, hi, size, key, idx)


@njit(cache=True, inline="always")
def _hpop(hk, hi, size):
    """Drop the minimum of the heap; returns the new size.

    The vacated last slot gets +inf, so that the right child of the last
    inner node needs no bounds check (inf < x is false, as the check was),
    and the smaller child is a select, not a mispredicted branch.
    """
    size -= 1
    key = hk[size]
    idx = hi[size]
    hk[size] = np.inf
    pos = 0
    while True:
        child = 2 * pos + 1
        if child >= size:
            break
        a = hk[child]
        b = hk[child + 1]
        right = _opaque(np.int64(b < a))
        child += right
        kc = hk[child]
        if kc >= key:
            break
        hk[pos] = kc
        hi[pos] = hi[child]
        pos = child
    if size > 0:
        hk[pos] = key
        hi[pos] = idx
    return size


@njit(cache=True)
def _alive_min(FALIVE, FKEY, FEXACT, FN, FD, nslots, center, samples, ellipsoids):
    """Least exact ratio over the live facets (those kept out of the heap too)."""
    best = np.inf
    for f in range(nslots):
        if FALIVE[f] and FKEY[f] < best:
            if not FEXACT[f]:
                FKEY[f] = _ratio(FD[f], _tws_support_exact(FN[f], center, samples, ellipsoids))
                FEXACT[f] = True
                if FKEY[f] >= best:
                    continue
            best = FKEY[f]
    return best


@njit(cache=True)
def _visible(FNB, FN, FD, FSTAMP, FDIST, stamp, X, pidx, f0, dist0, eps, stack, visl, hor_f, hor_j, hor_g):
    """Facets visible from X[pidx] (n.p - d > eps), a connected set grown from f0.

    Returns (nvis, nhor): the visible facets in visl and the horizon ridges
    (visible f, position j of its vertex off the ridge, invisible g across);
    nhor = -1 when the horizon arrays are too short (grow and call again).
    Tested facets keep n.p - d in FDIST for the planes of the new facets.
    """
    p0, p1, p2, p3, p4, p5 = X[pidx, 0], X[pidx, 1], X[pidx, 2], X[pidx, 3], X[pidx, 4], X[pidx, 5]
    cap = hor_f.shape[0]
    nvis = 0
    nhor = 0
    sp = 1
    stack[0] = f0
    FSTAMP[f0] = stamp
    FDIST[f0] = dist0
    while sp > 0:
        sp -= 1
        f = stack[sp]
        visl[nvis] = f
        nvis += 1
        if nhor + 6 > cap:
            return nvis, -1
        # Branch-free: whether g was seen, is visible, is pushed or makes a
        # horizon ridge are coin flips that a branch predictor gets wrong.
        # The plane is evaluated even for a seen g (whose stored value is
        # kept); the stack and horizon slots are written always and kept by
        # advancing their counts (sp < nslots <= stack size: f was popped).
        for j in range(6):
            g = FNB[f, j]
            seen = FSTAMP[g] == stamp
            dn = (FN[g, 0] * p0 + FN[g, 1] * p1 + FN[g, 2] * p2 + FN[g, 3] * p3
                  + FN[g, 4] * p4 + FN[g, 5] * p5) - FD[g]
            dg = FDIST[g] if seen else dn
            FSTAMP[g] = stamp
            FDIST[g] = dg
            vis = dg > eps
            stack[sp] = g
            sp += 1 if (vis and not seen) else 0
            hor_f[nhor] = f
            hor_j[nhor] = j
            hor_g[nhor] = g
            nhor += 0 if vis else 1
    return nvis, nhor


@njit(cache=True, inline="always")
def _new_planes(FV, FN, FD, FERR, FDIST, X, z, pidx, hor_f, hor_j, hor_g, nhor, slots, tolv, ulp, Qwork):
    """Planes of the facets conv(R + {p}) over the horizon ridges R = F_f cap F_g.

    Such a facet contains R, so its normal is orthogonal to aff(R) like n_f
    and n_g: it lies in span(n_f, n_g), and vanishing on p - r (r in R) gives
    n ~ b n_f + a n_g with a = n_f.p - d_f > 0, b = -(n_g.p - d_g) >= 0
    (outward for free): 12 flops instead of a Gram-Schmidt. Its residuals on
    the vertices are not evaluated (six dot products per facet, 8 % of the
    kernel) but estimated (FERR): on a ridge vertex x, n.x - n.p =
    (b e_f(x) + a e_g(x)) / |n| with e the parents' residuals, plus this
    step's rounding, amplified by (a + b) / |n|. A plane whose estimate
    exceeds tolv (1e-13 of the scale: nearly opposite n_f, n_g, or round-off
    inherited over generations) is recomputed from the points, with the
    measured spread as its estimate. The offset is n.p raised by the
    estimate, so that the vertices lie on or below the plane, as with the
    vertices' largest n.x that a direct check gives. (The plane exactly
    through p instead made 15 rather than 3 of 1,080 benchmark-like
    evaluations stop with numerical_limit.)
    The new facets' sorted vertex lists, normals and offsets go straight to
    their slots (free or fresh slots: no live facet is touched, so a failed
    insertion leaves the hull as it was). Returns False when a plane cannot
    be computed, or when p is beyond the horizon facet g too by more than
    1e-3 of its distance beyond f (g invisible only because n_g.p - d_g <=
    the threshold): the facet would fold back over the ridge (b < 0), a
    sliver whose plane can pass on the far side of the origin and drag the
    lower bound down; the caller retries with threshold 0.
    """
    for t in range(nhor):
        f = hor_f[t]
        g = hor_g[t]
        jt = hor_j[t]
        sl = slots[t]
        for q in range(5):
            FV[sl, q] = FV[f, q + (q >= jt)]  # skip position jt, branch-free
        FV[sl, 5] = pidx
        wa = FDIST[f]
        wb = -FDIST[g]
        if wb < -1e-3 * wa:
            return False  # p clearly beyond g too: a sliver folding back over the ridge
        # the normal in scalars (no work arrays to allocate per call)
        n0 = wb * FN[f, 0] + wa * FN[g, 0]
        n1 = wb * FN[f, 1] + wa * FN[g, 1]
        n2 = wb * FN[f, 2] + wa * FN[g, 2]
        n3 = wb * FN[f, 3] + wa * FN[g, 3]
        n4 = wb * FN[f, 4] + wa * FN[g, 4]
        n5 = wb * FN[f, 5] + wa * FN[g, 5]
        nn = 0.0
        nn += n0 * n0
        nn += n1 * n1
        nn += n2 * n2
        nn += n3 * n3
        nn += n4 * n4
        nn += n5 * n5
        good = nn > 0.0
        d = 0.0
        err = 0.0
        if good:
            nn = 1.0 / math.sqrt(nn)
            # residual bound on the ridge vertices x: n.x - n.p =
            # (wb e_f(x) + wa e_g(x)) / |n| with e the parents' residuals,
            # plus the rounding of this step, amplified by (wa + |wb|) / |n|
            err = nn * (abs(wb) * FERR[f] + wa * FERR[g] + (wa + abs(wb)) * ulp)
            good = err <= tolv
            if good:
                FN[sl, 0] = n0 * nn
                FN[sl, 1] = n1 * nn
                FN[sl, 2] = n2 * nn
                FN[sl, 3] = n3 * nn
                FN[sl, 4] = n4 * nn
                FN[sl, 5] = n5 * nn
                # n.p raised by the estimate: the vertices on or below the plane
                d = (n0 * X[pidx, 0] + n1 * X[pidx, 1] + n2 * X[pidx, 2]
                     + n3 * X[pidx, 3] + n4 * X[pidx, 4] + n5 * X[pidx, 5]) * nn + err
        if not good:
            verts = np.empty(6, dtype=np.int64)
            nrm = np.empty(6)
            hint = np.empty(6)
            for a in range(6):
                hint[a] = FN[g, a]
                verts[a] = FV[sl, a]
            ok, d = _facet_plane(X, verts, hint, z, nrm, Qwork)
            if not ok:
                return False
            for a in range(6):
                FN[sl, a] = nrm[a]
            err = _plane_spread(X, verts, nrm, ulp)
        FD[sl] = d
        FERR[sl] = err
    return True


@intrinsic
def _opaque(typingctx, x):
    """The int64 x, hidden from the optimiser (an empty inline asm).

    LLVM turns comparisons combined with & or selects back into branches; on
    a value it cannot see through it has to keep the arithmetic.
    """
    sig = types.int64(types.int64)

    def codegen(context, builder, signature, args):
        fnty = llvmir.FunctionType(llvmir.IntType(64), [llvmir.IntType(64)])
        return builder.asm(fnty, "", "=r,0", [args[0]], side_effect=False)

    return sig, codegen


@njit(cache=True, inline="always")
def _pair_key(HT, shift, mask, stamp, st, key, t, m, pair_t):
    """One ridge key of _pair_new: returns (paired, third facet) as 0/1."""
    s = ((key * 0x5851F42D4C957F2D) >> shift) & mask
    while True:
        info = HT[s, 1]
        taken = _opaque(np.int64((info >> 32) == stamp))
        other = _opaque(np.int64(HT[s, 0] != key))
        if (taken & other) == 0:
            break
        s = (s + 1) & mask  # a collision
    m2 = info & 7
    third = taken & _opaque(np.int64(m2 == 7))
    mm = -(taken & (1 - third))  # all ones when the slot held the partner
    t2 = (info & 0xFFFFFFFF) >> 3
    pair_t[t, m] = (t2 & mm) | ~mm
    pair_t[(t2 & mm) | (t & ~mm), (m2 & mm) | (m & ~mm)] = (t & mm) | ~mm
    HT[s, 0] = key
    HT[s, 1] = ((st | 7) & mm) | ((st | (t << 3) | m) & ~mm)
    return taken, third


@njit(cache=True, inline="always")
def _pair_new(FV, slots, nhor, stamp, HT, pair_t):
    """Neighbours among the new facets.

    Two new facets meet across a ridge through p, named by the 4 vertices of
    their horizon ridges they share (facet vertex lists are sorted, so the
    four come sorted: a 64-bit key of 16-bit indices). Open addressing in
    the first >= 16 nhor slots (a power of 2) of the table HT (rows: key,
    stamp << 32 | t << 3 | m; m = 7 once paired), emptied by the stamp; the
    slot is the top bits of key * C (the low ones would ignore the leading
    indices and collide about once per key). pair_t[t, m] is the new facet
    across the ridge of t that omits its horizon vertex m. Returns False
    unless every such ridge has exactly two facets.

    Whether a key finds its slot empty (the first of its two facets) or
    taken (the second) is a coin flip, mispredicted as a branch: both cases
    run the same arithmetic instead (masks of the 0/1 flag "taken", which
    _opaque keeps LLVM from turning back into branches) and the five keys of
    a facet are unrolled. Only a collision (another key in the slot, rare at
    a load <= 5/32) or a third facet branches.
    """
    tsize = 64
    shift = 58  # 64 - log2(tsize): the slot is the top bits of key * C
    while tsize < 16 * nhor:
        tsize *= 2
        shift -= 1
    mask = tsize - 1
    st = stamp << 32
    npair = 0
    bad = 0
    for t in range(nhor):
        # the horizon ridge's vertices (FV[f] without position jt)
        s = slots[t]
        v0 = np.int64(FV[s, 0])
        v1 = np.int64(FV[s, 1])
        v2 = np.int64(FV[s, 2])
        v3 = np.int64(FV[s, 3])
        v4 = np.int64(FV[s, 4])
        k01 = (v0 << 16) | v1
        k34 = (v3 << 16) | v4
        k012 = (k01 << 16) | v2
        p, b = _pair_key(HT, shift, mask, stamp, st, (((v1 << 16) | v2) << 32) | k34, t, 0, pair_t)
        npair += p
        bad |= b
        p, b = _pair_key(HT, shift, mask, stamp, st, (((v0 << 16) | v2) << 32) | k34, t, 1, pair_t)
        npair += p
        bad |= b
        p, b = _pair_key(HT, shift, mask, stamp, st, (k01 << 32) | k34, t, 2, pair_t)
        npair += p
        bad |= b
        p, b = _pair_key(HT, shift, mask, stamp, st, (k012 << 16) | v4, t, 3, pair_t)
        npair += p
        bad |= b
        p, b = _pair_key(HT, shift, mask, stamp, st, (k012 << 16) | v3, t, 4, pair_t)
        npair += p
        bad |= b
        if bad != 0:
            return False  # a third facet on one ridge
    return 2 * npair == 5 * nhor


@njit(cache=True, inline="always")
def _commit(FN, FD, FNB, FALIVE, FKEY, FEXACT, FSTAMP, free, nfree, hk, hi, hsize,
            stamp, hor_f, hor_g, nhor, visl, nvis, pair_t, slots,
            center, samples, ellipsoids, lazy, general, thr):
    """Replace the visible facets by the new ones (capacities checked by the caller).

    New facets whose ratio already meets the stopping threshold thr never
    enter the heap (see weakest_region). The slots (taken from the free list
    by _take_slots) already hold the new facets' FV, FN, FD. Returns (nfree, hsize).
    """
    for t in range(nhor):
        s = slots[t]
        f = hor_f[t]
        g = hor_g[t]
        hE = 1.0
        for a in range(6):
            hE += center[a] * FN[s, a]
        d = FD[s]
        FALIVE[s] = True
        FSTAMP[s] = stamp
        FNB[s, 5] = g
        pos = 6  # the first position of f in FNB[g], branch-free (a random one)
        for a in range(5, -1, -1):
            pos = a if FNB[g, a] == f else pos
        if pos < 6:
            FNB[g, pos] = s
        key = _ratio(d, hE)
        FEXACT[s] = not lazy
        if (lazy and d < 0.0) or (not lazy and general):
            # h_E >= h_T bounds the ratio from below only for d >= 0; a
            # small TWS (not lazy) is evaluated exactly at once
            key = _ratio(d, _tws_support_exact(FN[s], center, samples, ellipsoids))
            FEXACT[s] = True
        FKEY[s] = key
        if not (thr > 0.0 and key >= thr):
            hsize = _hpush_ng(hk, hi, hsize, key, s)
    for t in range(nhor):
        s = slots[t]
        for m in range(5):
            FNB[s, m] = slots[pair_t[t, m]]
    for t in range(nvis):
        f = visl[t]
        FALIVE[f] = False
        free[nfree] = f
        nfree += 1
    return nfree, hsize


@njit(cache=True, inline="always")
def _take_slots(free, nfree, nslots, nhor, slots):
    """Slots of the new facets: the free list from its top, then fresh ones."""
    nf = min(nfree, nhor)
    for t in range(nf):
        slots[t] = free[nfree - 1 - t]
    for t in range(nf, nhor):
        slots[t] = nslots + (t - nf)
    return nfree - nf, nslots + (nhor - nf)


@njit(cache=True, inline="always")
def _save_state(ist, fst, npts, nslots, nfree, hsize, stamp, pending, iterations, retry, status, created,
                f0, pidx, initial, attempt, mode, nvis, nhor, upper, lower, thr, dist0):
    """The loop state of _main_loop in ist (17 integers) and fst (4 floats)."""
    ist[0] = npts
    ist[1] = nslots
    ist[2] = nfree
    ist[3] = hsize
    ist[4] = stamp
    ist[5] = pending
    ist[6] = iterations
    ist[7] = retry
    ist[8] = status
    ist[9] = created
    ist[10] = f0
    ist[11] = pidx
    ist[12] = 1 if initial else 0
    ist[13] = attempt
    ist[14] = mode
    ist[15] = nvis
    ist[16] = nhor
    fst[0] = upper
    fst[1] = lower
    fst[2] = thr
    fst[3] = dist0


@njit(cache=True)
def _main_loop(P, AX, MU, model, Minv, center, samples, ellipsoids, tol_rel, tol_abs, max_iter,
               X, z, Qwork, u_buf, w_buf, y, nq, best_dir,
               FV, FN, FD, FERR, FNB, FALIVE, FKEY, FEXACT, FSTAMP, FDIST, free, stack, visl,
               hk, hi, hor_f, hor_j, hor_g, pair_t, slots, HT,
               eps, tolv, ulp, lazy, general, tilt, ist, fst):
    """The main loop of weakest_region, on arrays it never rebinds.

    Returns 0 when done, 1 when the horizon arrays are too short (grow them,
    call again: resumes at _visible), 2 when HT, the facet arrays or the heap
    are too short for nhor new facets (grow them, call again: resumes after
    _visible). The loop state is kept in ist / fst across calls.
    """
    npts = ist[0]
    nslots = ist[1]
    nfree = ist[2]
    hsize = ist[3]
    stamp = ist[4]
    pending = ist[5]
    iterations = ist[6]
    retry = ist[7]
    status = ist[8]
    created = ist[9]
    f0 = ist[10]
    pidx = ist[11]
    initial = ist[12] != 0
    attempt = ist[13]
    mode = ist[14]
    nvis = ist[15]
    nhor = ist[16]
    upper = fst[0]
    lower = fst[1]
    thr = fst[2]
    dist0 = fst[3]
    code = 0
    untilted = False  # the tilted query of this facet was not beyond it
    while True:
        if mode == 0:
            f0 = -1
            pidx = -1
            initial = pending < npts
            if initial:
                # initial points: find a visible facet by a scan (few facets yet)
                while pending < npts and f0 < 0:
                    bestv = eps
                    for f in range(nslots):
                        if FALIVE[f]:
                            v = (FN[f, 0] * X[pending, 0] + FN[f, 1] * X[pending, 1] + FN[f, 2] * X[pending, 2]
                                 + FN[f, 3] * X[pending, 3] + FN[f, 4] * X[pending, 4] + FN[f, 5] * X[pending, 5]) - FD[f]
                            if v > bestv:
                                bestv = v
                                f0 = f
                    if f0 >= 0:
                        pidx = pending
                        dist0 = bestv
                    else:
                        # inside: drop it, keeping indices dense and increasing
                        for t in range(pending + 1, npts):
                            X[t - 1] = X[t]
                        npts -= 1
                        continue
                    pending += 1
                if f0 < 0:
                    continue
            else:
                # Weakest region: the facet of least ratio, exact h_T lazily.
                # Facets whose ratio already met the stopping threshold were
                # never pushed (the threshold only falls, as upper does): when
                # they are all that is left, or when we stop, the live facets
                # are scanned so that lower is still the minimum over all.
                found = False
                key = np.inf
                f = -1
                while hsize > 0:
                    key = hk[0]
                    f = hi[0]
                    if (not FALIVE[f]) or FKEY[f] != key:
                        hsize = _hpop(hk, hi, hsize)  # stale: the facet is gone
                        continue
                    if not FEXACT[f]:
                        FKEY[f] = _ratio(FD[f], _tws_support_exact(FN[f], center, samples, ellipsoids))
                        FEXACT[f] = True
                        hsize = _hpop(hk, hi, hsize)
                        hsize = _hpush_ng(hk, hi, hsize, FKEY[f], f)
                        continue
                    found = True
                    break
                if not found or key >= thr:
                    lower = _alive_min(FALIVE, FKEY, FEXACT, FN, FD, nslots, center, samples, ellipsoids)
                    if not found and not (lower >= thr):
                        status = STATUS_NUMERICAL  # an empty heap below thr: cannot happen
                        break
                else:
                    lower = key
                if upper - lower <= max(tol_rel * abs(upper), tol_abs):
                    # k* <= upper <= tol_abs is no certified force closure: the
                    # sign of a lower bound within round-off of 0 must not decide
                    status = STATUS_NOT_FORCE_CLOSURE if upper <= tol_abs else STATUS_CONVERGED
                    break
                if iterations >= max_iter:
                    status = STATUS_MAX_ITER
                    break
                # stabilised query: toward the best direction (a level-bundle
                # step) when f is near it; a tilted support point that is not
                # beyond f is dropped and f's own normal queried
                tilted = (tilt != 0.0 and retry == 0 and not untilted and iterations > 0
                          and _dot6(FN[f], best_dir) > TILT_COS)
                tw = tilt if tilted else 0.0
                for a in range(6):
                    nq[a] = FN[f, a] + tw * (best_dir[a] - FN[f, a])
                if retry > 0:
                    # the last insertion near f failed (round-off made the visible
                    # set pinched): query a slightly tilted direction instead
                    dlt = 10.0 ** (-8 + 2 * retry)
                    for a in range(6):
                        nq[a] += dlt * PERTURB[(retry * 7 + iterations) % 16, a]
                if tilted or retry > 0:
                    nn = math.sqrt(_dot6(nq, nq))
                    for a in range(6):
                        nq[a] /= nn
                h = _mapped_support(nq, P, AX, MU, model, Minv, u_buf, w_buf, y)
                r = _ratio(h, _tws_support_exact(nq, center, samples, ellipsoids))
                if r < upper:
                    upper = r
                    best_dir[:] = nq
                    thr = upper - max(tol_rel * abs(upper), tol_abs)
                iterations += 1
                if upper <= tol_abs:
                    # a direction in which the grasp cannot push: not force closure
                    status = STATUS_NOT_FORCE_CLOSURE
                    break
                if upper - lower <= max(tol_rel * abs(upper), tol_abs):
                    # lower was the heap's: include the facets kept out of it
                    lower = _alive_min(FALIVE, FKEY, FEXACT, FN, FD, nslots, center, samples, ellipsoids)
                    status = STATUS_CONVERGED
                    break
                dist0 = (FN[f, 0] * y[0] + FN[f, 1] * y[1] + FN[f, 2] * y[2] + FN[f, 3] * y[3]
                         + FN[f, 4] * y[4] + FN[f, 5] * y[5]) - FD[f]
                if dist0 <= eps and tilted:
                    untilted = True
                    continue
                if dist0 <= eps and retry > 0:
                    # the tilted support point is not beyond f: tilt more, or give up
                    if retry < 3:
                        retry += 1
                        continue
                    status = STATUS_NUMERICAL
                    break
                if dist0 <= eps:
                    # f is (to round-off) a facet of the GWS: nothing to add
                    tight = upper - lower <= max(tol_rel * abs(upper), tol_abs)
                    status = STATUS_CONVERGED if tight else STATUS_NUMERICAL
                    break
                X[npts] = y
                pidx = npts
                npts += 1
                pending = npts  # (not an initial point to scan for)
                f0 = f

            attempt = 0

        # ---- beneath-beyond update ----
        # First with the visibility threshold eps; when that leaves p clearly
        # beyond a horizon facet (a folded sliver, see _new_planes) or makes
        # the visible set pinched, once more with threshold 0.
        ok = False
        nfree2 = nfree
        nslots2 = nslots
        while attempt < 2:
            veps = eps if attempt == 0 else 0.0
            if mode != 2:
                stamp += 1
                nvis, nhor = _visible(FNB, FN, FD, FSTAMP, FDIST, stamp, X, pidx, f0, dist0, veps,
                                      stack, visl, hor_f, hor_j, hor_g)
                if nhor < 0:
                    code = 1
                    break
            mode = 0
            if 16 * nhor > HT.shape[0] or nslots + nhor > FV.shape[0] or hsize + nhor > hk.shape[0]:
                code = 2
                break
            # everything is computed before any live facet is changed
            nfree2, nslots2 = _take_slots(free, nfree, nslots, nhor, slots)
            ok = _new_planes(FV, FN, FD, FERR, FDIST, X, z, pidx, hor_f, hor_j, hor_g, nhor, slots, tolv, ulp, Qwork)
            if ok:
                ok = _pair_new(FV, slots, nhor, stamp, HT, pair_t)
            if ok:
                break
            attempt += 1
        if code != 0:
            mode = code
            break
        if not ok:
            status = STATUS_NUMERICAL
            if not initial:
                npts -= 1  # an iteration point: drop it (the bracket stays valid)
                if retry < 3:
                    retry += 1
                    status = STATUS_CONVERGED
                    continue
                break
            # an initial point: drop it and go on with the next
            for t in range(pidx + 1, npts):
                X[t - 1] = X[t]
            npts -= 1
            pending -= 1
            status = STATUS_CONVERGED
            continue
        nslots = nslots2
        nfree, hsize = _commit(FN, FD, FNB, FALIVE, FKEY, FEXACT, FSTAMP, free, nfree2,
                               hk, hi, hsize, stamp, hor_f, hor_g, nhor, visl, nvis,
                               pair_t, slots, center, samples, ellipsoids, lazy, general, thr)
        created += nhor
        retry = 0
        untilted = False

    _save_state(ist, fst, npts, nslots, nfree, hsize, stamp, pending, iterations, retry, status, created,
                f0, pidx, initial, attempt, mode, nvis, nhor, upper, lower, thr, dist0)
    return code


@njit(cache=True)
def weakest_region(P, AX, MU, model, Minv, center, samples, ellipsoids, init_dirs, tol_rel, tol_abs, max_iter, tilt):
    """The paper's iterative "weakest region" algorithm (section IV).

    Finds k* = min over unit n of h_G'(n) / h_T'(n) in task space: the largest
    k with k * TWS inside the GWS (eq. 6). An inner polytope of exact support
    points is grown only where the scaled TWS touches it: the facet with the
    least ratio offset / h_T(normal) bounds k* from below; the support value
    in that facet's normal bounds it from above; the support point is added
    and the facet disappears. Stops when upper - lower <= max(tol_rel*upper,
    tol_abs), i.e. lower >= thr(upper) = upper - max(tol_rel*upper, tol_abs).

    The polytope is an incremental (beneath-beyond) hull with simplicial
    facets and neighbour lists. Per new facet the work is O(1) flops: its
    plane follows from the two facets at its horizon ridge (_new_planes), its
    neighbours from a hash of ridge keys (_pair_new). The hot loops live in
    helpers whose arrays are never rebound, so that numba emits no
    reference counting inside them, and the per-insertion helpers are
    inlined into _main_loop (a call costs two atomic reference-count
    updates per array argument).

    Stabilised queries: the facet's normal n_f is the minimiser of the inner
    polytope's ratio, and querying it alone (Kelley's cutting-plane step)
    zigzags around the weakest region. As in a level-bundle method, when n_f
    is within 0.3 rad of the best direction found so far (the upper bound's)
    the query is n_f + tilt (best - n_f), normalised; if that support point
    is not beyond f, f's own normal is queried instead, so every iteration
    still removes f. Only the query changes, not the certificate: any support
    point is a GWS point and any direction's ratio bounds k* from above.
    tilt = 0 gives the plain iteration; the default TILT = 0.4 cuts the
    created facets (the cost) by 20-35 % on the benchmark grasps.

    The certificate is that of the plain algorithm: lower is always the
    least exact ratio over ALL live facets of conv(support points), a subset
    of the GWS. A facet whose ratio is already >= thr never enters the heap:
    thr only falls (upper only falls), so such a facet can never be the one
    to refine, and the live facets are scanned (_alive_min) whenever the
    heap alone would decide the stop.

    Round-off can make the set of facets visible from a new point pinched
    (two facets sharing only a lower-dimensional face, so that a ridge of
    the new facets would have three): the insertion is then refused before
    anything changes, and up to three support points in directions tilted
    by 1e-6, 1e-4 and 1e-2 from the facet's normal are tried instead (any
    GWS point beyond the facet removes it; the tilted support values still
    bound k* from above). Only when those fail too, or are not beyond the
    facet, does the iteration stop, with STATUS_NUMERICAL and its (valid)
    bracket. Each insertion is tried with the visibility threshold eps,
    then with 0 (see _new_planes).

    With ``samples`` (m, 6) the TWS is their convex hull (h_T = max over the
    samples); the ellipsoid (center + unit ball) then encloses them and its
    ratio d / h_E <= d / h_T (for d >= 0) is a cheap lower bound used to
    evaluate the exact ratio lazily.

    Returns (lower, upper, direction (6,), iterations, status, n_points,
    n_facets, created, heap_size). STATUS_NOT_FORCE_CLOSURE when upper <=
    tol_abs (no certified force closure, whatever the sign of lower).
    """
    n_init = init_dirs.shape[0]
    # point indices are packed in 16 bits (four make a sub-ridge key)
    max_iter = min(max_iter, 65536 - 8 - n_init)
    pcap = n_init + max_iter + 8
    X0 = np.empty((pcap, 6))
    best_dir = np.zeros(6)
    npts, upper = _initial_points(P, AX, MU, model, Minv, center, samples, ellipsoids, init_dirs, X0, best_dir)
    lower = -np.inf
    u_buf = np.zeros(6)
    w_buf = np.zeros(6)
    y = np.zeros(6)
    nq = np.zeros(6)
    scale = 0.0
    for t in range(npts):
        scale = max(scale, math.sqrt(_dot6(X0[t], X0[t])))
    if scale == 0.0:
        return 0.0, 0.0, best_dir, 0, STATUS_DEGENERATE, npts, 0, 0, 0
    eps = 1e-11 * scale
    tolv = 1e-13 * scale  # accepted residual bound of a derived plane (else recomputed)
    ulp = 1e-15 * scale  # rounding of one plane evaluation

    # --- initial simplex: greedy, affinely independent ------------------
    simplex = np.empty(7, dtype=np.int64)
    basis = np.zeros((6, 6))
    e = np.zeros(6)
    simplex[0] = 0
    dmax = -1.0
    for t in range(1, npts):
        d2 = 0.0
        for a in range(6):
            d2 += (X0[t, a] - X0[0, a]) ** 2
        if d2 > dmax:
            dmax = d2
            simplex[1] = t
    rank = 0
    for step in range(1, 7):
        if step > 1:
            dmax = -1.0
            for t in range(npts):
                for a in range(6):
                    e[a] = X0[t, a] - X0[0, a]
                for _pass in range(2):
                    for j in range(rank):
                        c = _dot6(e, basis[j])
                        for a in range(6):
                            e[a] -= c * basis[j, a]
                d2 = _dot6(e, e)
                if d2 > dmax:
                    dmax = d2
                    simplex[step] = t
        for a in range(6):
            e[a] = X0[simplex[step], a] - X0[0, a]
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
            hT = _tws_support_exact(n, center, samples, ellipsoids)
            r = _ratio(h, hT)
            if r < upper:
                upper = r
                best_dir[:] = n
        return 0.0, max(upper, 0.0), best_dir, 0, STATUS_DEGENERATE, npts, 0, 0, 0

    # Renumber the points: simplex first, then the other initial points in
    # their order. Every point is then inserted with an index larger than all
    # hull vertices, so facet vertex lists stay sorted by appending it.
    X = np.empty((pcap, 6))
    used = np.zeros(npts, dtype=np.bool_)
    for j in range(7):
        X[j] = X0[simplex[j]]
        used[simplex[j]] = True
    q = 7
    for t in range(npts):
        if not used[t]:
            X[q] = X0[t]
            q += 1

    # --- facet storage ----------------------------------------------------
    fcap = 8192
    FV = np.empty((fcap, 6), dtype=np.int32)  # sorted vertex indices
    FN = np.empty((fcap, 6))  # unit outward normal
    FD = np.empty(fcap)  # offset: n.x <= d on the polytope
    FERR = np.empty(fcap)  # bound on |n.x - d| over the facet's vertices
    FNB = np.empty((fcap, 6), dtype=np.int32)  # FNB[f, j]: neighbour opposite FV[f, j]
    FALIVE = np.zeros(fcap, dtype=np.bool_)
    FKEY = np.empty(fcap)  # ratio d / h(n): h_T exact, or the ellipsoid's h_E >= h_T
    FEXACT = np.zeros(fcap, dtype=np.bool_)  # FKEY uses the exact h_T
    FSTAMP = np.zeros(fcap, dtype=np.int64)  # last insertion that tested the facet
    FDIST = np.empty(fcap)  # n.p - d for the point of that insertion
    nslots = 0
    free = np.empty(fcap, dtype=np.int64)
    nfree = 0
    hk = np.empty(8192)
    hi = np.empty(8192, dtype=np.int64)
    hsize = 0
    # a bound first, the exact h_TWS only when the facet is popped: worth it
    # for many samples (the OWS hull); a few points and ellipsoids cost less
    # than the bookkeeping
    general = samples.shape[0] + ellipsoids.shape[0] > 0  # not the unit ball about center
    lazy = samples.shape[0] + ellipsoids.shape[0] > LAZY_MIN

    z = np.zeros(6)
    for j in range(7):
        for a in range(6):
            z[a] += X[j, a] / 7.0
    verts = np.empty(6, dtype=np.int64)
    nrm = np.zeros(6)
    hint = np.zeros(6)
    Qwork = np.empty((5, 6))
    for j in range(7):
        q = 0
        for m in range(7):
            if m != j:
                verts[q] = m
                q += 1
        for a in range(6):
            hint[a] = z[a] - X[j, a]
        ok, d = _facet_plane(X, verts, hint, z, nrm, Qwork)
        if not ok:
            return 0.0, upper, best_dir, 0, STATUS_NUMERICAL, npts, 0, 0, 0
        f = nslots
        nslots += 1
        for a in range(6):
            FV[f, a] = verts[a]
            FNB[f, a] = verts[a]  # the facet opposite simplex vertex m is facet m
            FN[f, a] = nrm[a]
        FD[f] = d
        FERR[f] = _plane_spread(X, verts, nrm, ulp)
        FALIVE[f] = True
        hE = _dot6(center, nrm) + 1.0
        FKEY[f] = _ratio(d, hE)
        FEXACT[f] = not lazy
        if (lazy and d < 0.0) or (not lazy and general):
            FKEY[f] = _ratio(d, _tws_support_exact(nrm, center, samples, ellipsoids))
            FEXACT[f] = True
        hk, hi, hsize = _hpush(hk, hi, hsize, FKEY[f], f)

    # --- work arrays of one insertion -------------------------------------
    stamp = 0
    stack = np.empty(fcap, dtype=np.int64)
    visl = np.empty(fcap, dtype=np.int64)
    hcap0 = 512
    hor_f = np.empty(hcap0, dtype=np.int64)
    hor_j = np.empty(hcap0, dtype=np.int64)
    hor_g = np.empty(hcap0, dtype=np.int64)
    pair_t = np.empty((hcap0, 5), dtype=np.int64)
    slots = np.empty(hcap0, dtype=np.int64)
    tcap = 8 * hcap0
    HT = np.zeros((tcap, 2), dtype=np.int64)  # see _pair_new
    thr = upper - max(tol_rel * abs(upper), tol_abs)  # lower >= thr: converged

    # the loop starts with the initial points (pending = 7: the first after
    # the simplex), 7 facets created, nothing pending from an insertion
    ist = np.zeros(17, dtype=np.int64)
    fst = np.zeros(4)
    _save_state(ist, fst, npts, nslots, nfree, hsize, stamp, 7, 0, 0, STATUS_CONVERGED, 7,
                -1, -1, False, 0, 0, 0, 0, upper, lower, thr, 0.0)
    while True:
        code = _main_loop(P, AX, MU, model, Minv, center, samples, ellipsoids, tol_rel, tol_abs, max_iter,
                          X, z, Qwork, u_buf, w_buf, y, nq, best_dir,
                          FV, FN, FD, FERR, FNB, FALIVE, FKEY, FEXACT, FSTAMP, FDIST, free, stack, visl,
                          hk, hi, hor_f, hor_j, hor_g, pair_t, slots, HT,
                          eps, tolv, ulp, lazy, general, tilt, ist, fst)
        if code == 0:
            break
        if code == 1:
            cap = 2 * hor_f.shape[0]
            hor_f = np.empty(cap, dtype=np.int64)
            hor_j = np.empty(cap, dtype=np.int64)
            hor_g = np.empty(cap, dtype=np.int64)
            pair_t = np.empty((cap, 5), dtype=np.int64)
            slots = np.empty(cap, dtype=np.int64)
            continue
        nslots = ist[1]
        hsize = ist[3]
        nhor = ist[16]
        if 16 * nhor > HT.shape[0]:
            tcap = HT.shape[0]
            while tcap < 16 * nhor:
                tcap *= 2
            HT = np.zeros((tcap, 2), dtype=np.int64)
        # capacities, so that the new facets' slots exist
        if nslots + nhor > FV.shape[0]:
            cap = 2 * FV.shape[0]
            while cap < nslots + nhor:
                cap *= 2
            FV = _grow2(FV, cap)
            FN = _grow2(FN, cap)
            FD = _grow1(FD, cap)
            FERR = _grow1(FERR, cap)
            FNB = _grow2(FNB, cap)
            FALIVE = _grow1(FALIVE, cap)
            FKEY = _grow1(FKEY, cap)
            FEXACT = _grow1(FEXACT, cap)
            FSTAMP = _grow1(FSTAMP, cap)
            FDIST = _grow1(FDIST, cap)
            FALIVE[nslots:] = False
            FSTAMP[nslots:] = 0
            free = _grow1(free, cap)
            stack = np.empty(cap, dtype=np.int64)
            visl = _grow1(visl, cap)  # holds this insertion's visible facets
        if hsize + nhor > hk.shape[0]:
            cap = 2 * hk.shape[0]
            while cap < hsize + nhor:
                cap *= 2
            hk = _grow1(hk, cap)
            hi = _grow1(hi, cap)
    npts = ist[0]
    nslots = ist[1]
    hsize = ist[3]
    iterations = ist[6]
    status = ist[8]
    created = ist[9]
    upper = fst[0]
    lower = fst[1]

    nf = 0
    for f in range(nslots):
        if FALIVE[f]:
            nf += 1
    return lower, upper, best_dir, iterations, status, npts, nf, created, hsize


# ---------------------------------------------------------------------------
# Object wrench space sampling
# ---------------------------------------------------------------------------


@njit(cache=True)
def ows_wrenches(points, normals, reference, mu, edges):
    """Disturbance wrenches of unit forces at surface points (section IV-A.1).

    For each point p with outward normal n: the force along the inward axis
    a = -n and ``edges`` rays on the cone of half-angle atan(mu) around it
    (only the axis when mu = 0); torques (p - r) x f. Returns (m, 6) rows in
    the order point-major, the axis first.
    """
    npts = points.shape[0]
    per = 1 if mu == 0.0 else 1 + edges
    out = np.empty((npts * per, 6))
    alpha = math.atan(mu)
    ca = math.cos(alpha)
    sa = math.sin(alpha)
    cth = np.empty(edges)
    sth = np.empty(edges)
    for j in range(edges):
        th = 2.0 * math.pi * j / edges
        cth[j] = math.cos(th)
        sth[j] = math.sin(th)
    for i in range(npts):
        ax, ay, az = -normals[i, 0], -normals[i, 1], -normals[i, 2]
        na = math.sqrt(ax * ax + ay * ay + az * az)
        ax /= na
        ay /= na
        az /= na
        # e1 = a x helper, e2 = a x e1: an orthonormal frame around a
        if abs(ax) < 0.9:
            e1x, e1y, e1z = 0.0, az, -ay
        else:
            e1x, e1y, e1z = -az, 0.0, ax
        n1 = math.sqrt(e1x * e1x + e1y * e1y + e1z * e1z)
        e1x /= n1
        e1y /= n1
        e1z /= n1
        e2x = ay * e1z - az * e1y
        e2y = az * e1x - ax * e1z
        e2z = ax * e1y - ay * e1x
        px = points[i, 0] - reference[0]
        py = points[i, 1] - reference[1]
        pz = points[i, 2] - reference[2]
        for j in range(per):
            if j == 0:
                fx, fy, fz = ax, ay, az
            else:
                c = cth[j - 1]
                s = sth[j - 1]
                fx = ca * ax + sa * (c * e1x + s * e2x)
                fy = ca * ay + sa * (c * e1y + s * e2y)
                fz = ca * az + sa * (c * e1z + s * e2z)
            row = i * per + j
            out[row, 0] = fx
            out[row, 1] = fy
            out[row, 2] = fz
            out[row, 3] = py * fz - pz * fy
            out[row, 4] = pz * fx - px * fz
            out[row, 5] = px * fy - py * fx
    return out


@njit(cache=True)
def torque_statistics(samples):
    """Mean (3,) and covariance (3, 3) of the samples' torques, one pass each."""
    m = samples.shape[0]
    mean = np.zeros(3)
    for i in range(m):
        for a in range(3):
            mean[a] += samples[i, 3 + a]
    for a in range(3):
        mean[a] /= m
    cov = np.zeros((3, 3))
    for i in range(m):
        d0 = samples[i, 3] - mean[0]
        d1 = samples[i, 4] - mean[1]
        d2 = samples[i, 5] - mean[2]
        cov[0, 0] += d0 * d0
        cov[0, 1] += d0 * d1
        cov[0, 2] += d0 * d2
        cov[1, 1] += d1 * d1
        cov[1, 2] += d1 * d2
        cov[2, 2] += d2 * d2
    cov[1, 0] = cov[0, 1]
    cov[2, 0] = cov[0, 2]
    cov[2, 1] = cov[1, 2]
    for a in range(3):
        for b in range(3):
            cov[a, b] /= m
    return mean, cov


@njit(cache=True)
def max_quadratic_form(samples, mean, M):
    """max_i (t_i - mean)^T M (t_i - mean) over the samples' torques."""
    best = 0.0
    for i in range(samples.shape[0]):
        d0 = samples[i, 3] - mean[0]
        d1 = samples[i, 4] - mean[1]
        d2 = samples[i, 5] - mean[2]
        q = (
            M[0, 0] * d0 * d0
            + M[1, 1] * d1 * d1
            + M[2, 2] * d2 * d2
            + 2.0 * (M[0, 1] * d0 * d1 + M[0, 2] * d0 * d2 + M[1, 2] * d1 * d2)
        )
        if q > best:
            best = q
    return best
