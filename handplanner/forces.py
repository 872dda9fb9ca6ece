r"""Grasp force optimisation: the smallest finger forces that hold an object.

Conventions (SI units: N, m, N m). A wrench is (force, torque), a 6-vector,
torques about ``center`` (the object's centre of mass). Contact i at p_i has
the object's OUTWARD unit normal n_i and friction coefficient mu_i; the hand
pushes inward with a force f_i (the force ON the object, object frame)
inside the friction cone of half-angle atan(mu_i) around -n_i:

    f_n = -n_i . f_i >= 0,     |f_i + f_n n_i| <= mu_i f_n.

The contact wrenches sum to G f = sum_i (f_i, (p_i - center) x f_i).

Problem (a second-order cone program). For disturbance wrenches w_1..w_m
(e.g. :func:`disturbance_wrenches`: the weight along +-x, +-y, +-z times a
safety margin) find forces f^j_i, one set per disturbance, and t:

    minimise   t
    subject to G f^j = -w_j                         (6 equalities per j)
               (mu_i f^j_n, f^j_t1, f^j_t2) in Q^3  (friction cone, contact frame (-n_i, e1_i, e2_i))
               f^j_n >= f_min                       (every contact loaded)
               (t, f^j_i) in Q^4                    (|f^j_i| <= t)
               |sum_i J_i^T f^j_i| <= tau_max       (optional, componentwise)

Q^d = {(s0, s) in R x R^(d-1): |s| <= s0}. t* [N] is the largest finger
force the grasp needs against the worst disturbance. A finger force limit
f_max is not a constraint: the problem is solved without it and the result
is infeasible when t* > f_max, so that the reason can say how much is needed.

The squeeze forces returned are the mean over j of f^j. They lie in every
cone with f_n >= f_min (the constraints are convex) and |f| <= t*, and they
balance, G mean(f^j) = -mean(w_j), which is zero when the disturbance set is
symmetric (w and -w both in it), as :func:`disturbance_wrenches` is.

Joint torques: with the positional Jacobians J_i (3 x nv, object frame) of
the contact points, the hand realises f_i with tau = sum_i J_i^T f_i [N m].

Solution. The equalities are eliminated exactly: with u_i = R_i^T f_i the
contact-frame forces (R_i = [-n_i, e1_i, e2_i]) and M the 6 x 3k map u -> G f
(torque rows divided by L = max |p_i - center|), every solution is
u^j = u_p^j + N z^j, u_p^j = -M^+ w_j and N an orthonormal basis of null(M)
(SVD). The SOCP in (z^1..z^m, t) has only the cones (3k - rank M variables
per disturbance instead of 3k, no equality rows), and G f^j = -w_j holds to
rounding error whatever the solver's tolerance. A disturbance outside
the range of M (e.g. a torque about the axis of two antipodal contacts) is
reported without solving. The data are scaled to O(1) (forces in units of
the largest |u_p| or f_min; torque rows divided by tau_max).

Torque limits are left out first: when the optimum without them meets them
it is an optimum with them (same t*; see :func:`_main_solve`), which is the
common case, one solve (among tied optima, e.g. of a disturbance that does
not set t*, the interior point method may return other forces than with the
torque rows in the problem; every constraint holds either way). Otherwise
the least factor r by which every finite tau_max must grow is solved for
(minimise r subject to |tau^j| <= r tau_max, no force bound): r > 1 proves
the limits unattainable (the joints at that factor are named, the forces
reported are those without the limits), and for r <= 1 the problem is
solved with the limits.

Diagnosis when infeasible in the cones: the problem is re-solved for a zero
disturbance (can every contact carry f_min in equilibrium?) and for each w_j
alone (which disturbances cannot be balanced).

The conic solver is Clarabel (interior point, called through its Python API,
a solver object per problem size reused through data updates; chosen with
``benchmarks/bench_forces.py``); ECOS and SCS are alternative backends when
their packages are installed (``pip install ecos scs``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.linalg.lapack import dgesdd as _dgesdd

from .contacts import NORMAL_TOLERANCE
from .force_solvers import CLARABEL_FAST, RUNNERS, SOLVERS, forget
from .errors import InputError, as_number

#: (SOLVERS, the conic backends of :func:`optimise_forces`: :mod:`handplanner.force_solvers`; clarabel is a
#: dependency, ecos and scs optional.)

#: Relative slack of the f_max check (t* is accurate to the solver's tolerance).
_LIMIT_RTOL = 1e-6
#: Singular values of M below this share of the largest count as zero (null space of the contact wrenches).
_RANK_RTOL = 1e-10
#: A disturbance whose least-squares residual exceeds this share of its norm is outside the contacts' span.
_SPAN_RTOL = 1e-8
#: M with rank 6 and its smallest singular value above this share of the largest spans every wrench
#: (its least-squares residual, rounding of order 1e-16 / this share, is far below _SPAN_RTOL).
_ONTO_RTOL = 1e-6


@dataclass
class ForceResult:
    """Result of :func:`optimise_forces` with the solver's diagnostics.

    When the friction cones, f_min or the disturbances make the problem
    infeasible, the force arrays are NaN. When only f_max or tau_max is
    exceeded, they hold the solution found without that limit (for
    diagnosis), and ``feasible`` is False.

    Attributes:
        feasible: forces exist within all limits.
        forces: (k, 3) squeeze forces [N], object frame: the mean of the
            directional solutions (balanced for a symmetric disturbance set,
            inside every cone, normal force >= f_min).
        directional: (m, k, 3) forces f^j balancing each disturbance: G f^j = -w_j.
        disturbances: (m, 6) the disturbance wrenches used [N, N m].
        max_force: max over j, i of |f^j_i| [N] (the optimised objective t).
        torques: (nv,) joint torques realising ``forces``, sum_i J_i^T f_i
            [N m]; None without jacobians.
        max_torques: (nv,) max over j of |sum_i J_i^T f^j_i| [N m]; None
            without jacobians.
        reason: "" when feasible, else which limit fails, with the numbers.
        status: the solver's status string of the problem with every limit
            but f_max: of the solve without torque limits when its optimum
            meets them, "PrimalInfeasible" when the least factor r > 1 shows
            the torque limits unattainable (that problem then not solved).
        elapsed: wall time in the solver [s], summed over every solve of
            the call (diagnosis re-solves included).
        iterations: solver iterations, summed likewise.
    """

    feasible: bool
    forces: np.ndarray
    directional: np.ndarray
    disturbances: np.ndarray
    max_force: float
    torques: np.ndarray | None
    max_torques: np.ndarray | None
    reason: str
    status: str
    elapsed: float
    iterations: int


def disturbance_wrenches(mass: float, margin: float = 2.0, g: float = 9.81) -> np.ndarray:
    """(6, 6) disturbance wrenches [N, N m]: a force of margin * mass * g along
    +x, -x, +y, -y, +z, -z at the centre of mass (zero torque).

    The object's weight in each axis orientation times the safety margin
    (DexGraspBench tests these 6 directions). mass [kg], g [m/s^2].
    """
    mass = as_number(mass, "disturbance_wrenches: mass", positive=True)
    margin = as_number(margin, "disturbance_wrenches: margin", positive=True)
    g = as_number(g, "disturbance_wrenches: g", positive=True)
    w = np.zeros((6, 6))
    w[:, :3] = np.kron(np.eye(3), [[1.0], [-1.0]]) * (margin * mass * g)
    return w


# ---------------------------------------------------------------------------- input


def _array(value, name: str, shape: tuple, allow_inf: bool = False) -> np.ndarray:
    """value as a float array of ``shape`` (None: any size), finite (or +-inf when allow_inf)."""
    if type(value) is np.ndarray and value.dtype == np.float64:
        a = value
    else:
        try:
            a = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise InputError(f"optimise_forces: {name} cannot be read as an array of numbers") from None
    if a.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, a.shape)):
        want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"
        raise InputError(f"optimise_forces: {name} must have shape {want}, got {a.shape}")
    # one reduction for the common case (a sum is finite when every entry is, barring overflow)
    if allow_inf or not math.isfinite(np.add.reduce(a, axis=None)):
        bad = np.isnan(a) if allow_inf else ~np.isfinite(a)
        if bad.any():
            idx = tuple(int(v) for v in np.argwhere(bad)[0])
            raise InputError(f"optimise_forces: {name}{list(idx) if idx else ''} = {a[idx]} is not finite")
    return a


def _frames(normals: np.ndarray) -> np.ndarray:
    """(k, 3, 3) contact frames R_i = [-n_i, e1_i, e2_i], orthonormal columns.

    e1, e2 from the branch-free basis of Duff et al. (JCGT 2017) for n.
    """
    nx, ny, nz = normals[:, 0], normals[:, 1], normals[:, 2]
    sgn = np.where(nz >= 0, 1.0, -1.0)
    a = -1.0 / (sgn + nz)
    b = nx * ny * a
    R = np.empty((normals.shape[0], 3, 3))
    R[:, :, 0] = -normals
    R[:, 0, 1] = 1.0 + sgn * nx * nx * a
    R[:, 1, 1] = sgn * b
    R[:, 2, 1] = -sgn * nx
    R[:, 0, 2] = b
    R[:, 1, 2] = sgn + ny * ny * a
    R[:, 2, 2] = -ny
    return R


def _wrench_basis() -> np.ndarray:
    """(4, 18): row 0 and rows 1 + a the flattened 6 x 3 matrices E_0 = [I; 0] and E_a = [0; [e_a]x],
    so that (1, v) @ this is [I; [v]x] (f -> (f, v x f)), flattened."""
    E = np.zeros((4, 6, 3))
    E[0, :3] = np.eye(3)
    for a, (b, c) in enumerate(((1, 2), (2, 0), (0, 1))):  # [e_a]x: +1 at (c, b), -1 at (b, c)
        E[1 + a, 3 + c, b] = 1.0
        E[1 + a, 3 + b, c] = -1.0
    E.setflags(write=False)
    return E.reshape(4, 18)


_WRENCH_BASIS = _wrench_basis()


@dataclass
class _Problem:
    """Validated input and the reduced (null-space) parametrisation of the forces."""

    k: int
    mu: np.ndarray  # (k,)
    R: np.ndarray  # (k, 3, 3): columns -n_i, e1_i, e2_i (force = R_i u_i, u = (f_n, f_t1, f_t2))
    f_min: float
    jacobians: np.ndarray | None  # (k, 3, nv)
    tau_max: np.ndarray | None  # (nv,)
    active: np.ndarray | None  # torque-limited joints (finite tau_max, Jacobian column not 0); by _torque_rows
    T: np.ndarray | None  # (na, 3k): tau_active = T u; set by _torque_rows
    joint_names: tuple[str, ...] | None
    solver: str
    length: float  # torque scale L [m]
    M: np.ndarray  # (6, 3k): (force, torque / L) of the contact-frame forces u
    N: np.ndarray  # (3k, d): basis of null(M)
    pinv: np.ndarray  # (3k, 6): pseudo-inverse of M
    onto: bool = False  # M has rank 6, condition number < 1 / _ONTO_RTOL: no disturbance is outside its span


def _validate(points, normals, mu, center, disturbances, f_min, f_max, jacobians, tau_max, joint_names,
              solver) -> tuple[_Problem, np.ndarray, float | None]:
    if not isinstance(solver, str) or solver not in SOLVERS:
        raise InputError(f"optimise_forces: unknown solver={solver!r}; choose one of {SOLVERS}")
    points = _array(points, "points", (None, 3))
    k = points.shape[0]
    if k < 1:
        raise InputError("optimise_forces: points is empty; a grasp needs at least one contact")
    normals = _array(normals, "normals", (k, 3))
    lengths = np.sqrt(np.einsum("ij,ij->i", normals, normals))
    if float(np.abs(lengths - 1.0).max()) > NORMAL_TOLERANCE:
        i = int(np.argmax(np.abs(lengths - 1.0)))
        raise InputError(f"optimise_forces: normals[{i}] has length {lengths[i]:.6g}; contact normals must be "
                         f"unit vectors (outward, tolerance {NORMAL_TOLERANCE:g})")
    normals = normals / lengths[:, None]
    if np.ndim(mu) == 0:
        mu = np.full(k, as_number(mu, "optimise_forces: mu", positive=True))
    else:
        mu = _array(mu, "mu", (k,))
        if float(mu.min()) <= 0:
            i = int(np.argmin(mu))
            raise InputError(f"optimise_forces: mu[{i}] = {mu[i]:g} must be > 0 (friction coefficient)")
    center = _array(center, "center", (3,))
    disturbances = _array(disturbances, "disturbances", (None, 6))
    if disturbances.shape[0] < 1:
        raise InputError("optimise_forces: disturbances is empty; give at least one wrench, shape (m, 6)")
    f_min = as_number(f_min, "optimise_forces: f_min")
    if f_max is not None:
        f_max = as_number(f_max, "optimise_forces: f_max", positive=True)
    if jacobians is not None:
        jacobians = _array(jacobians, "jacobians", (k, 3, None))
        nv = jacobians.shape[2]
        if joint_names is not None:
            joint_names = (joint_names,) if isinstance(joint_names, str) else tuple(str(s) for s in joint_names)
            if len(joint_names) != nv:
                raise InputError(f"optimise_forces: {len(joint_names)} joint_names given for nv = {nv} joints")
        if tau_max is not None:
            tau_max = _array(tau_max, "tau_max", (nv,), allow_inf=True)
            if (tau_max < 0).any():
                q = int(np.argmin(tau_max))
                raise InputError(f"optimise_forces: tau_max[{q}] = {tau_max[q]:g} must be >= 0 (N m)")
    elif tau_max is not None:
        raise InputError("optimise_forces: tau_max needs jacobians (k, 3, nv) to map contact forces to joints")
    elif joint_names is not None:
        raise InputError("optimise_forces: joint_names needs jacobians (k, 3, nv)")

    R = _frames(normals)
    # reduced form: M u = -w  <=>  u = u_p + N z, u the contact-frame forces (f_i = R_i u_i)
    rel = points - center
    length = math.sqrt(float(np.einsum("ij,ij->i", rel, rel).max())) or 1.0
    r1 = np.empty((k, 4))  # (1, r_i / L)
    r1[:, 0] = 1.0
    np.divide(rel, length, out=r1[:, 1:])
    # block i of M: [I; [r_i / L]x] R_i
    M = np.matmul((r1 @ _WRENCH_BASIS).reshape(k, 6, 3), R).transpose(1, 0, 2).reshape(6, 3 * k)
    U, S, Vt = _svd(M)
    rank = int(np.count_nonzero(S > _RANK_RTOL * S[0]))
    N = Vt[rank:].T
    pinv = Vt[:rank].T @ (U[:, :rank].T / S[:rank, None])
    # M onto R^6 and well conditioned: every disturbance is in its span (the residual is rounding)
    onto = rank == 6 and S[5] > _ONTO_RTOL * S[0]
    prob = _Problem(k, mu, R, f_min, jacobians, tau_max, None, None, joint_names, solver, length, M, N, pinv, onto)
    return prob, disturbances, f_max


def _svd(M: np.ndarray) -> tuple:
    """np.linalg.svd(M) (the same LAPACK routine, gesdd), without numpy's wrapper overhead."""
    U, S, Vt, info = _dgesdd(M)
    if info != 0:
        return np.linalg.svd(M)  # (raises LinAlgError as before)
    return U, S, Vt


def _torque_rows(prob: _Problem) -> bool:
    """Set prob.active and prob.T (the torque-limited joints and their map from u); False when there are none.

    Only needed when torque limits may bind (see :func:`_main_solve`), so not computed up front.
    """
    if prob.active is None and prob.tau_max is not None:
        J = prob.jacobians
        active = np.flatnonzero(np.isfinite(prob.tau_max) & (J != 0).any(axis=(0, 1)))
        if active.size:
            prob.active = active
            prob.T = np.einsum("icq,icr->qir", J[:, :, active], prob.R).reshape(active.size, 3 * prob.k)
    return prob.active is not None


def _particular(prob: _Problem, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(m, 3k) least-norm contact-frame forces with M u = -w; (m,) bool: w_j outside the span of M."""
    ws = w.copy()
    ws[:, 3:] /= prob.length
    up = -ws @ prob.pinv.T
    if prob.onto:  # the residual is rounding, |res| ~ 1e-16 cond |w| << _SPAN_RTOL |w|
        return up, np.zeros(up.shape[0], bool)
    res = ws + up @ prob.M.T
    scale = np.sqrt(np.einsum("ij,ij->i", ws, ws))
    outside = np.sqrt(np.einsum("ij,ij->i", res, res)) > _SPAN_RTOL * scale
    return up, outside


# ---------------------------------------------------------------------------- assembly


def _layout(k: int, d: int, m: int, na: int, ratio: bool) -> tuple:
    """Static part of the conic data for one problem size (cached).

    Rows, in cone order: nonnegative (per j: k rows f_n >= f_min, na rows
    tau <= tau_max, na rows -tau <= tau_max; in ratio mode a last row
    r >= 0), friction cones Q^3 (per j, i), norm cones Q^4 (per j, i; not in
    ratio mode). Per j the rows of one block, in the order rn, 3k, 4k, are
    s = Sel u^j + const (Sel: (rb, 3k) selector of contact-frame forces).
    The z columns hold the block rows ``zr``: all but the norm cones' first
    rows (t, no z term), which would be explicit zeros in the KKT system.
    """
    key = (k, d, m, na, ratio)
    lay = _LAYOUTS.get(key)
    if lay is not None:
        return lay
    K = m * k
    rn = k + 2 * na
    nn = m * rn + (1 if ratio else 0)
    R3, R4 = nn, nn + 3 * K
    i3 = 3 * np.arange(k)
    rb = rn + 3 * k + (0 if ratio else 4 * k)
    sel = np.zeros((rb, 3 * k))
    sel[np.arange(k), i3] = 1.0  # f_n
    f0 = rn + i3  # friction rows: (mu f_n, f_t1, f_t2)
    sel[f0 + 1, i3 + 1] = 1.0
    sel[f0 + 2, i3 + 2] = 1.0
    zr = np.arange(rb)
    if not ratio:  # norm rows: (t, u)
        q0 = rn + 3 * k + 4 * np.arange(k)
        for c in range(3):
            sel[q0 + 1 + c, i3 + c] = 1.0
        zr = np.delete(zr, q0)
    j = np.arange(m)[:, None]
    sections = [j * rn + np.arange(rn), R3 + 3 * k * j + np.arange(3 * k)]
    order = [j * rb + np.arange(rn), j * rb + rn + np.arange(3 * k)]  # block row -> conic row
    if not ratio:
        sections.append(R4 + 4 * k * j + np.arange(4 * k))
        order.append(j * rb + rn + 3 * k + np.arange(4 * k))
    rows_j = np.concatenate(sections, axis=1)  # (m, rb), ascending
    idx_z = np.repeat(rows_j[:, None, zr], d, axis=1).ravel()
    idx_s = np.append((j * rn + k + np.arange(2 * na)).ravel(), nn - 1) if ratio else R4 + 4 * np.arange(K)
    indices = np.concatenate([idx_z, idx_s]).astype(np.int64)
    indptr = np.append(np.arange(m * d + 1) * zr.size, m * d * zr.size + idx_s.size).astype(np.int64)
    perm = np.concatenate([order[0].ravel()] + ([np.array([m * rb])] if ratio else [])
                          + [o.ravel() for o in order[1:]])
    n_rows = R4 + (0 if ratio else 4 * K)
    socs = [3] * K + ([] if ratio else [4] * K)
    lay = (sel, (f0, i3, zr), indices, indptr, (n_rows, m * d + 1), nn, socs, perm, np.full(K, -1.0))
    for a in (sel, f0, i3, zr, indices, indptr, perm, lay[-1]):
        a.setflags(write=False)  # shared by every call of this size
    if len(_LAYOUTS) > 64:
        _LAYOUTS.clear()
    _LAYOUTS[key] = lay
    return lay


def _assemble(prob: _Problem, up: np.ndarray, torque: str | None):
    """Conic data of the reduced problem: A x + s = b, s in the cones, minimise x[-1].

    x = (z^1, ..., z^m, s) in units of sigma [N] with u^j = u_p^j + N z^j,
    s = t (torque None or "limit"), or s = r (torque "ratio": |tau^j| <= r
    tau_max, no norm cones). Torque rows are scaled by sigma / tau_max.
    Rows as in :func:`_layout`. Returns CSC data, b and the cone sizes.
    """
    k, N = prob.k, prob.N
    d = N.shape[1]
    m = up.shape[0]
    na = 0 if (torque is None or prob.active is None) else prob.active.size
    ratio = torque == "ratio"
    sel0, (f0, i3, zr), indices, indptr, shape, nn, socs, perm, data_t = _layout(k, d, m, na, ratio)
    sigma = max(prob.f_min, float(np.abs(up).max()) if up.size else 0.0) or 1.0
    sel = sel0.copy()
    sel[f0, i3] = prob.mu
    const = np.zeros(sel.shape[0])
    const[:k] = -prob.f_min / sigma
    if na:
        tau = prob.tau_max[prob.active]
        pos = tau > 0
        cT = np.where(pos, sigma / np.where(pos, tau, 1.0), 1.0)[:, None] * prob.T
        sel[k:k + na] = -cT
        sel[k + na:k + 2 * na] = cT
        if not ratio:
            const[k:k + 2 * na] = np.tile(pos, 2)  # c tau / sigma = 1 where tau > 0
    bmat = (up / sigma) @ sel.T + const  # (m, rb)
    b = (np.append(bmat, 0.0) if ratio else bmat.ravel()).take(perm)
    nz = m * d * zr.size
    data = np.empty(indices.size)
    data[:nz].reshape(m, -1)[:] = (sel[zr] @ N).T.ravel()  # z columns: the same block for every j
    data[:nz] *= -1.0
    if ratio:
        data[nz:-1].reshape(m, 2, na)[:] = -pos.astype(float)
        data[-1] = -1.0
    else:
        data[nz:] = data_t
    return data, indices, indptr, shape, b, nn, socs, sigma


# ---------------------------------------------------------------------------- solvers


_LAYOUTS: dict = {}  # static conic data per problem size


@dataclass
class _Solve:
    outcome: str  # "solved", "infeasible", "failed"
    status: str
    directional: np.ndarray | None  # (m, k, 3) [N]
    value: float  # objective x[-1] (t [N], or r)
    iterations: int
    seconds: float
    max_torques: np.ndarray | None = None  # (nv,) of ``directional``, when computed


def _solve(prob: _Problem, up: np.ndarray, torque: str | None) -> _Solve:
    data, indices, indptr, shape, b, nn, socs, sigma = _assemble(prob, up, torque)
    key = (shape, nn, torque == "ratio", prob.solver, tuple(CLARABEL_FAST.items()))
    t0 = time.perf_counter()
    try:
        x, status, outcome, iters = RUNNERS[prob.solver](key, data, indices, indptr, shape, b, nn, socs)
    except ImportError as exc:
        raise InputError(f"optimise_forces: solver={prob.solver!r} needs the {prob.solver} package "
                         f"(pip install {prob.solver}): {exc}") from None
    except Exception as exc:  # noqa: BLE001 - a solver's own failure is reported, not raised
        forget(key)
        return _Solve("failed", f"error: {type(exc).__name__}: {exc}", None, np.nan, 0, time.perf_counter() - t0)
    seconds = time.perf_counter() - t0
    if outcome == "solved" and not math.isfinite(np.add.reduce(x)):
        outcome, status = "failed", f"{status} (non-finite solution)"
    if outcome != "solved":
        return _Solve(outcome, status, None, np.nan, iters, seconds)
    m = up.shape[0]
    u = (up + (x[:-1].reshape(m, -1) * sigma) @ prob.N.T).reshape(m, prob.k, 3)
    f = np.einsum("irc,jic->jir", prob.R, u)
    value = float(x[-1]) * (sigma if torque != "ratio" else 1.0)
    return _Solve(outcome, status, f, value, iters, seconds)


# ---------------------------------------------------------------------------- reasons


def _vec(v) -> str:
    return "(" + ", ".join(f"{x + 0.0:.3g}" for x in v) + ")"  # + 0.0: no "-0"


def _mu_text(mu: np.ndarray) -> str:
    return f"mu = {mu[0]:g}" if np.all(mu == mu[0]) else f"mu = {_vec(mu)}"


def _joint(prob: _Problem, q: int) -> str:
    return f"joint {q} ({prob.joint_names[q]!r})" if prob.joint_names is not None else f"joint {q}"


def _wrenches(w: np.ndarray, idx) -> str:
    return ", ".join(f"{j} (force {_vec(w[j, :3])} N, torque {_vec(w[j, 3:])} N m)" for j in idx)


def _cone_reason(prob: _Problem, w: np.ndarray, up: np.ndarray, spent: list) -> str:
    """Why no forces exist inside the cones: unloadable contacts, or which disturbances fail."""
    cones = f"inside the friction cones ({_mu_text(prob.mu)}) with every normal force >= f_min = {prob.f_min:g} N"
    if prob.f_min > 0:
        s = _solve(prob, np.zeros((1, 3 * prob.k)), None)
        spent.append(s)
        if s.outcome == "infeasible":
            return (f"no balanced squeeze exists {cones}: the {prob.k} contact{'s' if prob.k > 1 else ''} "
                    f"cannot all be loaded (lower f_min or change the contacts)")
    failing = []
    if up.shape[0] > 1:
        for j in range(up.shape[0]):
            s = _solve(prob, up[j:j + 1], None)
            spent.append(s)
            if s.outcome == "infeasible":
                failing.append(j)
    else:
        failing = [0]
    if not failing:
        return f"no contact forces {cones} balance all {w.shape[0]} disturbances (solver: infeasible)"
    many = len(failing) > 1
    return (f"disturbance{'s' if many else ''} {_wrenches(w, failing)} cannot be balanced by contact forces "
            f"{cones}: the grasp is not force closure for {'them' if many else 'it'}")


def _torque_reason(prob: _Problem, s: _Solve) -> str:
    """The least uniform scale r of tau_max that any force distribution needs (``s``, the solve of the
    "ratio" problem), and the joints at it."""
    act = prob.active
    tau = prob.tau_max[act]
    if s.outcome == "infeasible":
        names = ", ".join(_joint(prob, int(q)) for q in act[tau == 0])
        return f"the joint torque limits cannot be met: {names} must carry torque but tau_max is 0 N m there"
    if s.outcome != "solved" or s.value <= 1.0:
        return f"the joint torque limits tau_max cannot be met together (solver status {s.status})"
    need = np.max(np.abs(np.einsum("ica,jic->ja", prob.jacobians[:, :, act], s.directional)), axis=0)
    binding = np.flatnonzero((tau > 0) & (need >= (1 - 1e-3) * s.value * tau))
    listed = "; ".join(f"{_joint(prob, int(act[a]))} needs {need[a]:.3g} N m, tau_max is {tau[a]:g} N m"
                       for a in binding)
    return (f"joint torque limits exceeded: {listed} (the limits must grow by a factor {s.value:.3g} for any "
            f"force distribution to meet them; the joints named set that factor)")


def _max_torques(prob: _Problem, directional: np.ndarray) -> np.ndarray:
    """(nv,) max over j of |sum_i J_i^T f^j_i| [N m]."""
    return np.abs(np.einsum("icq,jic->jq", prob.jacobians, directional)).max(axis=0)


def _main_solve(prob: _Problem, w: np.ndarray, up: np.ndarray, spent: list, reasons: list) -> tuple:
    """The problem with every limit but f_max: (the solve whose forces are reported, status).

    Torque limits are left out first. When the optimum x0 of the problem without them (value t0)
    meets them, it is an optimum of the problem with them: that problem's feasible set is a subset
    of the other's, so its optimal value t* >= t0, and x0 is feasible for it, so t* <= t0; hence
    t* = t0 and x0 attains it (no convexity needed; with the solver's tolerance: x0 is optimal to
    it, so t* is). The check is exact (no slack) on the forces returned, so they satisfy every
    constraint. Only the choice among tied optima can differ from a solve with the limits (an
    interior point method returns a point of the optimal face that depends on all constraints,
    the inactive torque rows included); t* and the constraints met are the same.

    When x0 exceeds a limit, the least factor r* by which the limits must grow is solved for
    (the "ratio" problem, needed for the reason anyway): the problem with the limits is feasible
    iff r* <= 1, so for r* > 1 + _LIMIT_RTOL (or an infeasible ratio problem: a joint with
    tau_max = 0 must carry torque) it is infeasible without being solved, and the status says
    so ("PrimalInfeasible"); otherwise it is solved.
    """
    free = _solve(prob, up, None)
    spent.append(free)
    if free.outcome == "infeasible":  # the torque limits only shrink the feasible set
        reasons.append(_cone_reason(prob, w, up, spent))
        return free, free.status
    if free.outcome == "solved":
        if prob.jacobians is None:
            return free, free.status
        free.max_torques = _max_torques(prob, free.directional)
        # (a joint whose Jacobian column is all zero carries no torque: 0 <= tau_max; inf passes)
        if prob.tau_max is None or (free.max_torques <= prob.tau_max).all():
            return free, free.status
        _torque_rows(prob)  # not empty: a joint with a finite limit carries torque
        ratio = _solve(prob, up, "ratio")
        spent.append(ratio)
        if ratio.outcome == "infeasible" or (ratio.outcome == "solved" and ratio.value > 1 + _LIMIT_RTOL):
            reasons.append(_torque_reason(prob, ratio))
            return free, "PrimalInfeasible"
    elif not _torque_rows(prob):
        reasons.append(f"solver {prob.solver} stopped with status {free.status!r} after {free.iterations} "
                       f"iterations")
        return free, free.status
    main = _solve(prob, up, "limit")
    spent.append(main)
    if main.outcome == "solved":
        return main, main.status
    if main.outcome == "failed":
        reasons.append(f"solver {prob.solver} stopped with status {main.status!r} after {main.iterations} "
                       f"iterations")
        return main, main.status
    if free.outcome == "solved":  # (here the ratio problem was solved: r* within _LIMIT_RTOL of 1, or failed)
        reasons.append(_torque_reason(prob, ratio))
    else:
        reasons.append(f"solver {prob.solver} stopped with status {free.status!r} (problem without torque limits)")
    return free, main.status


# ---------------------------------------------------------------------------- main


def optimise_forces(
    points,
    normals,
    mu,
    center,
    disturbances,
    *,
    f_min: float = 0.5,
    f_max: float | None = None,
    jacobians=None,
    tau_max=None,
    joint_names: Sequence[str] | None = None,
    solver: str = "clarabel",
) -> ForceResult:
    """Smallest maximal finger force that balances every disturbance (an SOCP).

    Args:
        points: (k, 3) contact points [m], object frame.
        normals: (k, 3) the object's outward unit normals at the contacts.
        mu: friction coefficient(s) > 0, scalar or (k,).
        center: (3,) torque reference, the object's centre of mass [m].
        disturbances: (m, 6) wrenches w_j = (force [N], torque [N m]) to
            resist, e.g. :func:`disturbance_wrenches`; the forces f^j solve
            G f^j = -w_j. A symmetric set (w and -w) makes the squeeze
            forces (the mean of the f^j) balanced.
        f_min: least normal force of every contact [N], >= 0.
        f_max: finger force limit [N] (a hand's max_finger_force); the result
            is infeasible, with the needed force in the reason, when the
            optimal t exceeds it (t is optimised without it).
        jacobians: (k, 3, nv) positional Jacobians of the contact points in the
            object frame; gives the joint torques tau = sum_i J_i^T f_i.
        tau_max: (nv,) joint torque limits [N m], >= 0 (inf: unlimited):
            |sum_i J_i^T f^j_i| <= tau_max for every j; needs jacobians.
            Joints whose Jacobian columns are all zero are skipped.
        joint_names: (nv,) joint names for the reason (default: indices).
        solver: one of :data:`SOLVERS`.

    Returns:
        :class:`ForceResult`; infeasibility and solver failures are reported
        there (``feasible``, ``reason``, ``status``), never raised.

    Raises:
        InputError: bad shapes, non-finite values, mu <= 0, f_min < 0,
            f_max <= 0, tau_max < 0, unknown or missing solver.
    """
    prob, w, f_max = _validate(points, normals, mu, center, disturbances, f_min, f_max, jacobians, tau_max,
                               joint_names, solver)
    k, m = prob.k, w.shape[0]
    up, outside = _particular(prob, w)
    spent: list[_Solve] = []
    reasons = []
    found = None
    status = "not solved"
    if outside.any():
        bad = np.flatnonzero(outside)
        many = bad.size > 1
        reasons.append(f"disturbance{'s' if many else ''} {_wrenches(w, bad)} cannot be balanced by any contact "
                       f"forces: outside the span of the {k} contact{'s' if k > 1 else ''}' wrenches")
    else:
        found, status = _main_solve(prob, w, up, spent, reasons)

    if found is not None and found.outcome == "solved":
        directional = found.directional
        norms = np.sqrt(np.einsum("jic,jic->ji", directional, directional))
        max_force = float(norms.max())
        if f_max is not None and max_force > f_max * (1 + _LIMIT_RTOL):
            j, i = np.unravel_index(int(np.argmax(norms)), norms.shape)
            reasons.append(f"needs {max_force:.3g} N at a contact (contact {i}, disturbance {j}), "
                           f"f_max (max_finger_force) is {f_max:g} N")
    else:
        directional = np.full((m, k, 3), np.nan)
        max_force = float("nan")
    forces = np.add.reduce(directional, axis=0) / m
    torques = max_torques = None
    if prob.jacobians is not None:
        torques = np.einsum("icq,ic->q", prob.jacobians, forces)
        max_torques = found.max_torques if found is not None and found.max_torques is not None else \
            _max_torques(prob, directional)
    return ForceResult(
        feasible=not reasons,
        forces=forces,
        directional=directional,
        disturbances=w,
        max_force=max_force,
        torques=torques,
        max_torques=max_torques,
        reason="; ".join(reasons),
        status=status,
        elapsed=sum(s.seconds for s in spent),
        iterations=sum(s.iterations for s in spent),
    )
