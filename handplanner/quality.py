r"""Grasp quality measures on exact grasp wrench spaces.

Every measure here is the largest scaling k of a task wrench space (TWS)
that fits in the grasp wrench space (GWS) (the paper's eq. 6),

    k* = max {k : k * TWS subset GWS} = min_u h_GWS(u) / h_TWS(u),

computed by the paper's iterative "weakest region" algorithm (section IV,
see :func:`handplanner._kernels.weakest_region`) on the exact support
function of :mod:`handplanner.wrench`: no friction-cone discretisation.

- :func:`inscribed_ball`: TWS = unit ball (raw units, Kirkpatrick et al.),
  or with ``torque_scale=L`` the ball of (f, tau / L) (Pollard).
- :func:`qm_bf`: TWS = the object wrench space, as its enclosing ellipsoid
  (the paper's fast path) or as the convex hull of its samples (exact).

Eq. 6 scales the TWS about the ORIGIN. The paper instead subtracts the
ellipsoid's centre mu_T from every GWS vector, i.e. it scales the ellipsoid
about its own centre; that keeps the mean disturbance unscaled, so a grasp
whose GWS does not contain mu_T would get no value at all. We keep eq. 6
exactly: h_TWS(u) = center . u + |A u| includes the centre, and the kernel
works in the task space y = A^{-1} w where the ellipsoid is a unit ball
shifted by A^{-1} center (the paper's "linear transformation of ellipsoid
and GWS"). The origin must lie inside the TWS (it does for any OWS whose
disturbances can cancel, e.g. opposite pushes).

The GWS always contains the origin (all fingers at zero force), so a grasp
that is not force closure has the origin on the GWS's boundary and k* = 0.
To give an optimiser a signal that grows toward force closure, such grasps
get minus the distance (in the TWS metric) from the origin to
S = conv(union of the contacts' unit-force wrenches), whose interior holds
the origin exactly when the grasp is force closure (a GJK-style
minimum-norm-point iteration on S's support function). So ``value`` is
continuous across the force-closure boundary: positive inside, negative
outside. A task space (:mod:`handplanner.tws`) need not surround the origin
(a force one way, the flat gravity space), so QM of it can be positive
without force closure: such a grasp gets the weakest-region bracket, whose
inner polytope is still inside the GWS (:func:`_without_force_closure`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import _kernels as K
from .contacts import Contacts
from .errors import InputError, as_number

#: Default relative tolerance of the certified bracket (upper - lower).
DEFAULT_TOL = 1e-6
#: Absolute floor of the bracket tolerance (task-space units).
ABSOLUTE_TOL = 1e-10
#: Iteration cap of the weakest-region algorithm.
MAX_ITERATIONS = 2000

_STATUS = {
    K.STATUS_CONVERGED: "converged",
    K.STATUS_MAX_ITER: "max_iterations",
    K.STATUS_NOT_FORCE_CLOSURE: "not_force_closure",
    K.STATUS_DEGENERATE: "degenerate",
    K.STATUS_NUMERICAL: "numerical_limit",
}

_INIT_DIRECTIONS = np.vstack([np.eye(6), -np.eye(6)])
_EXTRA_DIRECTIONS = np.random.default_rng(20031027).normal(size=(48, 6))


@dataclass(frozen=True)
class QualityResult:
    """A grasp quality with its certificate and diagnostics.

    Attributes:
        value: the quality: k* when the grasp is force closure (its certified
            lower bound), else minus the distance to force closure (<= 0).
        lower, upper: certified bracket of the exact value.
        direction: (6,) unit wrench-space direction u of the weakest region:
            the GWS's supporting hyperplane where k* TWS touches it (for a
            grasp that is not force closure, a direction it cannot resist).
        iterations: support queries of the weakest-region iteration.
        force_closure: True when certified (lower > 0).
        status: "converged", "not_force_closure", "max_iterations",
            "degenerate" (GWS flat: not force closure) or "numerical_limit".
        measure: what was computed ("inscribed_ball", "qm_bf", ...).
        model: "minkowski" or "l1".
        n_points: support points in the final inner polytope.
        n_facets: its facets.
    """

    value: float
    lower: float
    upper: float
    direction: np.ndarray
    iterations: int
    force_closure: bool
    status: str
    measure: str
    model: str = "minkowski"
    n_points: int = 0
    n_facets: int = 0
    extra: dict = field(default_factory=dict, repr=False)

    @property
    def gap(self) -> float:
        """upper - lower."""
        return self.upper - self.lower

    def __float__(self) -> float:
        return float(self.value)


# ---------------------------------------------------------------------------
# public measures
# ---------------------------------------------------------------------------


def inscribed_ball(
    contacts: Contacts,
    reference: np.ndarray | None = None,
    model: str = "minkowski",
    tol: float = DEFAULT_TOL,
    torque_scale: float | None = None,
    max_iterations: int = MAX_ITERATIONS,
) -> QualityResult:
    """Radius of the largest origin-centred ball inside the GWS.

    Args:
        contacts: the grasp.
        reference: torque reference r (3,) [m]; default the contacts' frame origin.
        model: "minkowski" (eq. 3, each finger |f| <= 1) or "l1" (sum |f| <= 1:
            GraspIt!'s / Dex-Net's epsilon quality).
        tol: relative tolerance of the bracket.
        torque_scale: None for raw units (the ball of |(f, tau)|); a length L
            [m] for Pollard's measure, the ball of (f, tau / L) (L: the
            object's longest axis).

    Returns:
        :class:`QualityResult`; ``value`` in units of the unit finger force.
    """
    from . import tws

    measure = "inscribed_ball" if torque_scale is None else "inscribed_ball_torque_scaled"
    if torque_scale is not None:
        torque_scale = as_number(torque_scale, "torque_scale", positive=True)
    r = np.zeros(3) if reference is None else _reference(reference, measure)
    return _qm(contacts, tws.ball(1.0, torque_scale, r), model, tol, max_iterations, measure)


def epsilon_l1(contacts: Contacts, reference: np.ndarray | None = None, tol: float = DEFAULT_TOL) -> QualityResult:
    """GraspIt!'s epsilon: the inscribed ball of the L1 GWS (sum |f_i| <= 1)."""
    return inscribed_ball(contacts, reference, model="l1", tol=tol)


def qm_bf(
    contacts: Contacts,
    ows,
    method: str = "ellipsoid",
    tol: float = DEFAULT_TOL,
    model: str = "minkowski",
    max_iterations: int = MAX_ITERATIONS,
) -> QualityResult:
    """The paper's QM_BF (eq. 6): the largest k with k * OWS inside the GWS.

    Args:
        contacts: the grasp, in the same frame as the OWS.
        ows: :class:`handplanner.ows.ObjectWrenchSpace`; its ``reference`` is
            the torque reference of both wrench spaces.
        method: "ellipsoid" (TWS = the OWS's enclosing ellipsoid, Fig. 7
            level 3-4, the paper's fast path) or "hull" (TWS = the convex hull
            of the OWS samples, Fig. 7 level 2: the exact measure; slower, as
            h_TWS is a max over the samples, evaluated lazily with the
            ellipsoid as a bound).
        tol: relative tolerance of the bracket.
        model: "minkowski" (the paper's GWS) or "l1".

    Returns:
        :class:`QualityResult` with ``value`` = k (dimensionless: multiples of
        the unit disturbance that each unit finger force can resist).
    """
    from . import tws

    if method not in ("ellipsoid", "hull"):
        raise InputError(f"qm_bf: method={method!r} must be 'ellipsoid' or 'hull'")
    return _qm(contacts, tws.from_ows(ows, method), model, tol, max_iterations, f"qm_bf_{method}")


def qm(
    contacts: Contacts,
    tws,
    tol: float = DEFAULT_TOL,
    model: str = "minkowski",
    max_iterations: int = MAX_ITERATIONS,
) -> QualityResult:
    """The largest k with k * TWS inside the GWS (eq. 6), for any task wrench space.

    Args:
        contacts: the grasp, in the frame of the TWS (its torques about
            ``tws.reference``).
        tws: a :class:`handplanner.tws.TaskWrenchSpace` (``handplanner.tws``'s
            constructors: ball, from_ows, gravity, ellipsoid, from_wrenches,
            force_at, torque_about, union, scaling).
        tol: relative tolerance of the certified bracket.
        model: "minkowski" (the paper's GWS) or "l1".

    Returns:
        :class:`QualityResult`, ``value`` = k: the multiple of the TWS that
        unit finger forces resist (``qm(c, tws.from_ows(ows))`` is
        :func:`qm_bf`, ``qm(c, tws.ball())`` :func:`inscribed_ball`).
    """
    from .tws import TaskWrenchSpace

    if not isinstance(tws, TaskWrenchSpace):
        raise InputError(f"qm: tws must be a handplanner.tws.TaskWrenchSpace, got {type(tws).__name__}")
    return _qm(contacts, tws, model, tol, max_iterations, "qm")


def _qm(contacts, space, model, tol, max_iterations, measure) -> QualityResult:
    Minv, center, samples, ellipsoids = space.kernel_inputs
    return _evaluate(contacts, space.reference, model, Minv, center, samples, ellipsoids, tol, max_iterations, measure)


def _reference(reference, measure: str) -> np.ndarray:
    r = np.asarray(reference, dtype=float).reshape(-1)
    if r.shape != (3,) or not np.all(np.isfinite(r)):
        raise InputError(f"{measure}: reference {r.tolist()} must be 3 finite numbers")
    return r


def force_closure(contacts: Contacts, reference: np.ndarray | None = None) -> bool:
    """True when the contacts' wrenches positively span R^6 (certified)."""
    return inscribed_ball(contacts, reference, tol=1e-3).force_closure


def gws_volume(
    contacts: Contacts,
    reference: np.ndarray | None = None,
    model: str = "minkowski",
    n_directions: int = 1500,
    seed: int | np.random.Generator = 0,
) -> float:
    """Volume of the GWS (the "volume of GWS" row of the paper's Fig. 4).

    A documented estimate: the volume of the convex hull of exact support
    points in ``n_directions`` random directions, i.e. an inner polytope and
    so a lower bound that converges (slowly, ~n^(-2/5) in 6D) as
    n_directions grows. The directions are drawn uniformly in a whitened
    frame (W = C^(-1/2), C the covariance of a first batch of support
    points) so that the estimate barely depends on the torque units or the
    reference point, as the exact volume does not (moving the reference is
    a shear of determinant 1). Returns 0 for a flat GWS. Units:
    [N^3 (N m)^3] for unit finger forces.
    """
    from scipy.spatial import ConvexHull, QhullError

    from .wrench import support

    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    n = int(n_directions)
    if n < 50:
        raise InputError(f"gws_volume: n_directions={n_directions} must be >= 50")
    U = rng.normal(size=(n, 6))
    U /= np.linalg.norm(U, axis=1, keepdims=True)
    _, first = support(contacts, U[: n // 3], reference, model)
    C = np.cov(first.T)
    lam, R = np.linalg.eigh(C)
    if lam.min() <= 1e-14 * max(lam.max(), 1e-300):
        return 0.0
    W = R @ np.diag(lam**-0.5) @ R.T
    # support of W * GWS in direction v is h(W^T v) with point W y
    _, points = support(contacts, U, reference, model, linear_map=W)
    try:
        return float(ConvexHull(points).volume) / float(np.linalg.det(W))
    except (QhullError, ValueError):
        return 0.0


def qm_bf_batch(contacts_list, ows, method: str = "ellipsoid", tol: float = DEFAULT_TOL) -> list[QualityResult]:
    """:func:`qm_bf` for many grasps on one object."""
    return [qm_bf(c, ows, method=method, tol=tol) for c in contacts_list]


def inscribed_ball_batch(contacts_list, reference=None, model="minkowski", tol: float = DEFAULT_TOL):
    """:func:`inscribed_ball` for many grasps."""
    return [inscribed_ball(c, reference, model=model, tol=tol) for c in contacts_list]


# ---------------------------------------------------------------------------
# the evaluation shared by every measure
# ---------------------------------------------------------------------------


def _without_force_closure(P, AX, MU, kmodel, Minv, center, samples, ellipsoids, tol, max_iterations, dist_up, u,
                           gjk_it, measure, model) -> QualityResult:
    """QM of a task space for a grasp that is not force closure: the
    weakest-region bracket (its inner polytope is still a subset of the GWS,
    so its lower bound holds; facets through the origin give 0), reported
    with force_closure False. When that lower bound is not positive the
    value is minus the distance to force closure (the optimiser's signal;
    k* >= 0 > it, so the bracket stays honest) and the upper bound the
    kernel's."""
    init = np.vstack([_INIT_DIRECTIONS, _EXTRA_DIRECTIONS])
    out = K.weakest_region(P, AX, MU, kmodel, Minv, center, samples, ellipsoids, init, tol, ABSOLUTE_TOL,
                           max_iterations, K.TILT)
    lower, upper, n, iterations, status, npts, nfacets = out[:7]
    ok = status not in (K.STATUS_DEGENERATE, K.STATUS_NOT_FORCE_CLOSURE) and lower > 0.0
    d = Minv.T @ n
    direction = d / np.linalg.norm(d) if ok and np.linalg.norm(d) > 0 else u / np.linalg.norm(u)
    upper = float(upper) if np.isfinite(upper) else np.inf
    return QualityResult(
        value=float(lower) if ok else -dist_up,
        lower=float(lower) if ok else -dist_up,
        upper=max(upper, 0.0),
        direction=direction,
        iterations=gjk_it + int(iterations),
        force_closure=False,
        status=_STATUS[int(status)] if ok else "not_force_closure",
        measure=measure,
        model=model,
        n_points=int(npts),
        n_facets=int(nfacets),
    )


def _evaluate(contacts, reference, model, Minv, center, samples, ellipsoids, tol, max_iterations,
              measure) -> QualityResult:
    if not isinstance(contacts, Contacts):
        raise InputError(f"{measure}: contacts must be a handplanner.Contacts, got {type(contacts).__name__}")
    if model not in ("minkowski", "l1"):
        raise InputError(f"{measure}: model={model!r} must be 'minkowski' or 'l1'")
    tol = as_number(tol, "tol", positive=True)
    max_iterations = int(max_iterations)
    if max_iterations < 1:
        raise InputError(f"{measure}: max_iterations={max_iterations} must be >= 1")
    r = _reference(reference, measure)
    P = np.ascontiguousarray(contacts.positions - r)
    AX = np.ascontiguousarray(-contacts.normals)
    MU = np.full(len(P), contacts.mu)
    Minv = np.ascontiguousarray(Minv, dtype=float)
    kmodel = K.MODEL_MINKOWSKI if model == "minkowski" else K.MODEL_L1
    dist_lo, dist_up, x, interior, gjk_it = K.min_norm_point(P, AX, MU, Minv, 1e-13, 500)
    general = len(samples) + len(ellipsoids) > 0
    if dist_lo > ABSOLUTE_TOL and not interior:
        # certified outside: a separating direction exists
        u = Minv.T @ (-x / np.linalg.norm(x))
        if general:
            # a task space need not surround the origin (a force one way, a
            # flat gravity space): its k* may be positive without force closure
            return _without_force_closure(P, AX, MU, kmodel, Minv, center, samples, ellipsoids, tol,
                                          max_iterations, dist_up, u, int(gjk_it), measure, model)
        return QualityResult(
            value=-dist_up,
            lower=-dist_up,
            upper=-dist_lo,
            direction=u / np.linalg.norm(u),
            iterations=int(gjk_it),
            force_closure=False,
            status="not_force_closure",
            measure=measure,
            model=model,
        )
    init = _INIT_DIRECTIONS
    out = K.weakest_region(P, AX, MU, kmodel, Minv, center, samples, ellipsoids, init, tol, ABSOLUTE_TOL,
                           max_iterations, K.TILT)
    if out[4] == K.STATUS_DEGENERATE:
        init = np.vstack([_INIT_DIRECTIONS, _EXTRA_DIRECTIONS])
        out = K.weakest_region(P, AX, MU, kmodel, Minv, center, samples, ellipsoids, init, tol, ABSOLUTE_TOL,
                               max_iterations, K.TILT)
    if out[4] == K.STATUS_NUMERICAL and out[1] - out[0] > tol * abs(out[1]) and len(samples) + len(ellipsoids):
        # round-off stopped a task space's iteration short of the tolerance:
        # again from more initial directions; both brackets are certified, so
        # their intersection is (today's OWS ellipsoid and ball keep their bits)
        init = np.vstack([_INIT_DIRECTIONS, _EXTRA_DIRECTIONS])
        again = K.weakest_region(P, AX, MU, kmodel, Minv, center, samples, ellipsoids, init, tol, ABSOLUTE_TOL,
                                 max_iterations, K.TILT)
        if again[4] not in (K.STATUS_DEGENERATE, K.STATUS_NOT_FORCE_CLOSURE):
            lo, up = max(out[0], again[0]), min(out[1], again[1])
            best = again if again[1] <= out[1] else out
            status = K.STATUS_CONVERGED if up - lo <= max(tol * abs(up), ABSOLUTE_TOL) else best[4]
            out = (lo, up, best[2], out[3] + again[3], status, *best[5:])
    lower, upper, n, iterations, status, npts, nfacets = out[:7]
    fc = bool(lower > 0.0 and status not in (K.STATUS_DEGENERATE, K.STATUS_NOT_FORCE_CLOSURE))
    if not fc:
        # not certified: the value lies between -(distance to force closure) and upper
        lower = max(min(lower, 0.0), -dist_up)
        upper = max(upper, lower)
    u = Minv.T @ n
    norm = np.linalg.norm(u)
    return QualityResult(
        value=float(lower),
        lower=float(lower),
        upper=float(upper),
        direction=u / norm if norm > 0 else u,
        iterations=int(iterations),
        force_closure=fc,
        status=_STATUS[int(status)],
        measure=measure,
        model=model,
        n_points=int(npts),
        n_facets=int(nfacets),
    )
