r"""Task wrench spaces (TWS): what a grasp must resist, for the quality QM.

The paper's question is which TWS to scale into the grasp wrench space
(eq. 6, k* = max {k : k TWS inside GWS}). A :class:`TaskWrenchSpace` is the
convex hull of a set of wrench points and of ellipsoids,

    TWS = conv( {w_j} union  U_e {c_e + A_e z : |z| <= 1} ),

all about one torque reference r (object frame, wrench = (force [N],
torque [N m])): the wrenches the grasp must be able to exert on the
object (eq. 6 scales the TWS into the GWS, the wrenches the fingers
exert; to resist a disturbance w a grasp exerts -w, so for the symmetric
spaces, the OWS's ellipsoid, a ball, gravity, a two-sense torque, the
two readings agree). An ellipsoid's map A_e may be singular: a flat ellipsoid
(gravity's wrenches, a disc of tool-tip forces) or a point (A_e = 0).
Its support function, vectorised over directions u (n, 6), is

    h_TWS(u) = max( max_j w_j . u,  max_e c_e . u + |A_e^T u| ).

Constructors (each a small, exact space; combine them with :func:`union`
and scale them with ``k * tws``):

- :func:`ball`: the unit ball of Ferrari and Canny (``torque_scale`` L:
  the ball of (f, tau / L), Pollard's scaling);
- :func:`from_ows`: the object wrench space, as its enclosing ellipsoid
  (the paper's QM_BF fast path) or as the hull of its samples;
- :func:`gravity`: the mass wrench space of eq. 5, the weight m g in any
  direction acting at the centre of mass;
- :func:`ellipsoid` and :func:`from_wrenches`: a user's ellipsoid or wrench
  samples;
- :func:`force_at`: a force at a point (a tool tip), along given directions
  or in a cone;
- :func:`torque_about`: a torque about an axis (driving a screw, opening a
  lid).

For the weakest-region kernel a space also carries a *metric*: a
non-singular ellipsoid {m + M z : |z| <= 1} that encloses it and the
origin strictly. The kernel works in the task coordinates y = M^{-1} w
where the metric is a unit ball, uses the metric's support as a cheap
bound and the exact h_TWS to certify; the metric changes the iteration's
path, never the value. A single non-singular ellipsoid containing the
origin is its own metric (the fast path of :func:`handplanner.quality.qm_bf`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from .errors import InputError, as_number

#: Length [m] that relates a force to a torque in a metric when the space
#: has no extent in one of the two (a pure torque, a force through the
#: reference): the metric's torque radius is this times its force radius.
#: It only shapes the kernel's task coordinates (their conditioning), never
#: the value.
METRIC_LENGTH = 0.05
#: A map with singular values below this fraction of its largest is
#: singular (a flat ellipsoid): it cannot be the metric itself.
SINGULAR = 1e-9


def _vector(value, n: int, what: str) -> np.ndarray:
    try:
        v = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(f"{what}={value!r} must be {n} numbers") from None
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise InputError(f"{what}={np.asarray(value).tolist()!r} must be {n} finite numbers")
    return v


def _unit(value, what: str) -> np.ndarray:
    v = _vector(value, 3, what)
    norm = float(np.linalg.norm(v))
    if norm <= 1e-12:
        raise InputError(f"{what}={v.tolist()} must be a non-zero direction")
    return v / norm


def _cross_matrix(d: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -d[2], d[1]], [d[2], 0.0, -d[0]], [-d[1], d[0], 0.0]])


def _force_map(point: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """(6, 3) G with G f = (f, (point - reference) x f): the wrench of a force at a point."""
    return np.vstack([np.eye(3), _cross_matrix(point - reference)])


@dataclass(frozen=True, eq=False)
class TaskWrenchSpace:
    """A task wrench space: the convex hull of wrench points and ellipsoids.

    Attributes:
        reference: (3,) torque reference r [m] (object frame).
        points: (m, 6) wrench points w_j [N, N m].
        centers: (E, 6) ellipsoid centres c_e.
        maps: (E, 6, 6) ellipsoid maps A_e (ellipsoid {c_e + A_e z : |z| <= 1}).
        description: what the space is, JSON-able: {"kind": ..., parameters};
            recorded with every grasp ranked by it.
        metric: None, or a given enclosing ellipsoid (centre (6,), inverse
            map M^{-1} (6, 6)) that contains the space and the origin
            strictly; when None it is computed (:attr:`kernel_inputs`).
    """

    reference: np.ndarray
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    centers: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    maps: np.ndarray = field(default_factory=lambda: np.zeros((0, 6, 6)))
    description: dict = field(default_factory=dict)
    metric: tuple | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "reference", _vector(self.reference, 3, "TaskWrenchSpace: reference"))
        try:
            pts = np.asarray(self.points, dtype=float).reshape(-1, 6)
            c = np.asarray(self.centers, dtype=float).reshape(-1, 6)
            A = np.asarray(self.maps, dtype=float).reshape(-1, 6, 6)
        except (TypeError, ValueError):
            raise InputError("TaskWrenchSpace: points must be rows of 6 numbers (force, torque), centers rows "
                             "of 6 and maps 6 x 6 matrices") from None
        if not isinstance(self.description, dict):
            raise InputError(f"TaskWrenchSpace: description must be a dict, got {self.description!r:.60}")
        if len(c) != len(A):
            raise InputError(f"TaskWrenchSpace: {len(c)} ellipsoid centres but {len(A)} maps")
        if len(pts) + len(c) == 0:
            raise InputError("TaskWrenchSpace: the space is empty (no wrench points and no ellipsoids)")
        for what, arr in (("points", pts), ("centers", c), ("maps", A)):
            if not np.all(np.isfinite(arr)):
                raise InputError(f"TaskWrenchSpace: {what} contain NaN or inf")
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "centers", c)
        object.__setattr__(self, "maps", A)
        if not np.any(pts) and not np.any(c) and not np.any(A):
            raise InputError("TaskWrenchSpace: the space is the origin alone: no grasp quality scales it")

    # ------------------------------------------------------------------
    def support(self, directions: np.ndarray) -> np.ndarray:
        """h_TWS(u) for (n, 6) (or (6,)) directions u: (n,) (or a float)."""
        u = np.asarray(directions, dtype=float)
        single = u.ndim == 1
        u = np.atleast_2d(u)
        h = np.full(len(u), -np.inf)
        if len(self.points):
            h = np.maximum(h, np.max(u @ self.points.T, axis=1))
        if len(self.centers):
            ell = u @ self.centers.T + np.linalg.norm(np.einsum("nk,ekj->nej", u, self.maps), axis=2)
            h = np.maximum(h, np.max(ell, axis=1))
        return float(h[0]) if single else h

    def __mul__(self, k) -> "TaskWrenchSpace":
        k = as_number(k, "TaskWrenchSpace scaling", positive=True)
        metric = None
        if self.metric is not None:
            metric = (k * self.metric[0], self.metric[1] / k)
        return TaskWrenchSpace(self.reference, k * self.points, k * self.centers, k * self.maps,
                               {"kind": "scaled", "factor": k, "of": self.description}, metric)

    __rmul__ = __mul__

    def scaled(self, k: float) -> "TaskWrenchSpace":
        """k * TWS (k > 0): QM of the scaled space is QM / k."""
        return self * k

    def moved(self, reference) -> "TaskWrenchSpace":
        """The same wrenches with torques about another reference point
        (t' = t + (r - r') x f)."""
        from .wrench import moved_reference_map

        reference = _vector(reference, 3, "TaskWrenchSpace.moved: reference")
        T = moved_reference_map(self.reference, reference)
        return TaskWrenchSpace(reference, self.points @ T.T, self.centers @ T.T, np.einsum("ij,ejk->eik", T, self.maps),
                               dict(self.description))

    # ------------------------------------------------------------------
    @cached_property
    def kernel_inputs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(M^{-1} (6, 6), metric centre in task coordinates (6,), points
        (m, 6) and packed ellipsoids (7 E, 6) in task coordinates) for
        :func:`handplanner._kernels.weakest_region`. A single non-singular
        ellipsoid that holds the origin strictly is its own metric: then
        points and ellipsoids are empty and the kernel's h_TWS is
        centre . n + 1 (the QM_BF fast path)."""
        single = len(self.points) == 0 and len(self.centers) == 1
        if self.metric is not None:
            m, Minv = (np.asarray(a, dtype=float) for a in self.metric)
            own = single and np.array_equal(m, self.centers[0]) and \
                np.allclose(Minv @ self.maps[0], np.eye(6), rtol=0, atol=1e-12)
        elif single and _own_metric(self.centers[0], self.maps[0]):
            m, Minv, own = self.centers[0], np.linalg.inv(self.maps[0]), True
        else:
            (m, Minv), own = self._enclosing_metric(), False
        Minv = np.ascontiguousarray(Minv)
        if own:
            return Minv, Minv @ m, np.zeros((0, 6)), np.zeros((0, 6))
        blocks = np.zeros((7 * len(self.centers), 6))
        for e, (c, A) in enumerate(zip(self.centers, self.maps)):
            blocks[7 * e] = Minv @ c
            blocks[7 * e + 1:7 * e + 7] = (Minv @ A).T
        return Minv, Minv @ m, np.ascontiguousarray(self.points @ Minv.T), blocks

    def _enclosing_metric(self) -> tuple[np.ndarray, np.ndarray]:
        """An origin-centred block ellipsoid {|f|^2 / a^2 + |t|^2 / b^2 <= 1}
        that encloses the space: a = sqrt(2) F, b = sqrt(2) T_max with F and
        T_max the space's largest force and torque (it then holds the
        "cylinder" |f| <= F, |t| <= T_max, as the OWS's ellipsoid does, and
        the origin at its centre); a radius of zero becomes the other one
        times (or over) METRIC_LENGTH."""
        F, T = self._block_radii()
        if F <= 0.0:
            F = T / METRIC_LENGTH
        if T <= 0.0:
            T = F * METRIC_LENGTH
        a, b = np.sqrt(2.0) * F, np.sqrt(2.0) * T
        return np.zeros(6), np.diag([1 / a] * 3 + [1 / b] * 3)

    def _block_radii(self) -> tuple[float, float]:
        """Largest |force| and |torque| over the space (exact maxima of the
        norms of affine images of balls bounded by |c| + |A|_2)."""
        F = T = 0.0
        if len(self.points):
            F = float(np.max(np.linalg.norm(self.points[:, :3], axis=1)))
            T = float(np.max(np.linalg.norm(self.points[:, 3:], axis=1)))
        for c, A in zip(self.centers, self.maps):
            F = max(F, float(np.linalg.norm(c[:3]) + np.linalg.norm(A[:3], ord=2)))
            T = max(T, float(np.linalg.norm(c[3:]) + np.linalg.norm(A[3:], ord=2)))
        return F, T

    # ------------------------------------------------------------------
    def to_dict(self) -> dict:
        """JSON-able: reference, points, ellipsoids and the description."""
        return {"reference": self.reference.tolist(), "points": self.points.tolist(),
                "ellipsoids": [{"center": c.tolist(), "map": A.tolist()} for c, A in zip(self.centers, self.maps)],
                "description": self.description}

    @classmethod
    def from_dict(cls, data: dict, where: str = "TaskWrenchSpace.from_dict") -> "TaskWrenchSpace":
        """Inverse of :meth:`to_dict`; ``{"wrenches": [[fx, fy, fz, tx, ty,
        tz], ...], "reference": [x, y, z]}`` is accepted too (the hull of a
        user's wrench samples)."""
        if not isinstance(data, dict):
            raise InputError(f"{where}: a task wrench space must be a JSON object, got {type(data).__name__}")
        if "reference" not in data:
            raise InputError(f"{where}: missing 'reference' (the torque reference [x, y, z] in metres)")
        if "wrenches" in data:
            return from_wrenches(_matrix(data["wrenches"], 6, f"{where}: wrenches"), data["reference"])
        ells = data.get("ellipsoids", [])
        if not isinstance(ells, list) or not all(isinstance(e, dict) and {"center", "map"} <= set(e) for e in ells):
            raise InputError(f"{where}: 'ellipsoids' must be a list of {{'center': [6], 'map': [[6] x 6]}}")
        centers = np.array([_vector(e["center"], 6, f"{where}: ellipsoid center") for e in ells]).reshape(-1, 6)
        maps = []
        for e in ells:
            M = _matrix(e["map"], 6, f"{where}: ellipsoid map")
            if M.shape != (6, 6):
                raise InputError(f"{where}: an ellipsoid map must be 6 x 6, got {M.shape[0]} x {M.shape[1]}")
            maps.append(M)
        maps = np.array(maps).reshape(-1, 6, 6)
        if not isinstance(data.get("description", {}), dict):
            raise InputError(f"{where}: 'description' must be a JSON object")
        points = _matrix(data.get("points", []), 6, f"{where}: points") if data.get("points") else np.zeros((0, 6))
        return cls(data["reference"], points, centers, maps, dict(data.get("description", {"kind": "file"})))

    @classmethod
    def load(cls, path) -> "TaskWrenchSpace":
        """A space from a JSON file (:meth:`to_dict`'s form or ``{"wrenches": ..., "reference": ...}``)."""
        p = Path(path)
        try:
            data = json.loads(p.read_text())
        except OSError as e:
            raise InputError(f"task wrench space file {str(p)!r} cannot be read: {e.strerror}") from None
        except json.JSONDecodeError as e:
            raise InputError(f"task wrench space file {str(p)!r} is not JSON: {e}") from None
        tws = cls.from_dict(data, where=f"task wrench space file {str(p)!r}")
        desc = dict(tws.description)
        desc.setdefault("file", str(p))
        object.__setattr__(tws, "description", desc)
        return tws

    def save(self, path) -> None:
        Path(path).write_text(json.dumps(self.to_dict()))


def _matrix(value, n: int, what: str) -> np.ndarray:
    try:
        M = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{what} must be rows of {n} numbers") from None
    if M.ndim != 2 or M.shape[1] != n or not np.all(np.isfinite(M)):
        raise InputError(f"{what} must be rows of {n} finite numbers, got shape {M.shape}")
    return M


def _own_metric(c: np.ndarray, A: np.ndarray) -> bool:
    """Whether ellipsoid (c, A) can be its own metric: A non-singular and the
    origin strictly inside (|A^{-1} c| < 1)."""
    s = np.linalg.svd(A, compute_uv=False)
    if s[-1] <= SINGULAR * s[0]:
        return False
    return float(np.linalg.norm(np.linalg.solve(A, c))) < 1.0 - 1e-9


# ---------------------------------------------------------------------------
# constructors
# ---------------------------------------------------------------------------


def ball(radius: float = 1.0, torque_scale: float | None = None, reference=(0.0, 0.0, 0.0)) -> TaskWrenchSpace:
    """The ball |(f, tau / L)| <= radius about ``reference`` (Ferrari-Canny's
    unit ball for radius 1 and L = 1; ``torque_scale`` L [m]: Pollard's
    scaling, torque measured against force times a length, e.g. the
    object's longest axis). QM of it is the inscribed-ball radius over
    ``radius``."""
    radius = as_number(radius, "tws.ball: radius", positive=True)
    L = 1.0 if torque_scale is None else as_number(torque_scale, "tws.ball: torque_scale", positive=True)
    A = np.diag([radius] * 3 + [radius * L] * 3)
    Minv = np.diag([1.0 / radius] * 3 + [1.0 / (radius * L)] * 3)
    desc = {"kind": "ball", "radius": radius, "torque_scale": torque_scale}
    return TaskWrenchSpace(reference, centers=np.zeros((1, 6)), maps=A[None], description=desc,
                           metric=(np.zeros(6), Minv))


def from_ows(ows, method: str = "ellipsoid") -> TaskWrenchSpace:
    """The object wrench space (:class:`handplanner.ows.ObjectWrenchSpace`)
    about its reference: its enclosing ellipsoid (``method="ellipsoid"``,
    the paper's fast path) or the hull of its samples (``"hull"``, exact;
    the ellipsoid is then the metric). QM of it is QM_BF."""
    cache = ows.__dict__.setdefault("_task_wrench_spaces", {})  # one per OWS and method (both immutable)
    if method in cache:
        return cache[method]
    if method not in ("ellipsoid", "hull"):
        raise InputError(f"tws.from_ows: method={method!r} must be 'ellipsoid' or 'hull'")
    Minv = ows.inverse_map
    if float(np.linalg.norm(Minv @ ows.center)) >= 1.0:
        raise InputError(
            "tws.from_ows: the OWS ellipsoid does not contain the origin; eq. 6 scales about "
            "the origin, so choose a torque reference inside the object"
        )
    desc = {"kind": "ows", "method": method, "mu": float(ows.mu), "mass": ows.mass, "samples": len(ows)}
    if method == "ellipsoid":
        space = TaskWrenchSpace(ows.reference, centers=ows.center[None], maps=ows.linear_map[None],
                                description=desc, metric=(ows.center, Minv))
    else:
        space = TaskWrenchSpace(ows.reference, points=ows.samples, description=desc, metric=(ows.center, Minv))
    cache[method] = space
    return space


def gravity(mass: float, center_of_mass, reference=None, g: float = 9.81) -> TaskWrenchSpace:
    """The mass wrench space of eq. 5: the weight m g in any direction d,
    acting at the centre of mass c, about ``reference`` r (default c):
    {(m g d, (c - r) x m g d) : |d| <= 1}, a flat (rank-3) ellipsoid. A
    grasp with QM >= 1 holds the object against gravity in every
    orientation with unit finger forces; QM is how many times its weight."""
    mass = as_number(mass, "tws.gravity: mass", positive=True)
    g = as_number(g, "tws.gravity: g", positive=True)
    c = _vector(center_of_mass, 3, "tws.gravity: center_of_mass")
    r = c if reference is None else _vector(reference, 3, "tws.gravity: reference")
    A = np.zeros((6, 6))
    A[:, :3] = mass * g * _force_map(c, r)
    desc = {"kind": "gravity", "mass": mass, "center_of_mass": c.tolist(), "g": g}
    return TaskWrenchSpace(r, centers=np.zeros((1, 6)), maps=A[None], description=desc)


def ellipsoid(center, matrix, reference=(0.0, 0.0, 0.0)) -> TaskWrenchSpace:
    """The ellipsoid {center + matrix z : |z| <= 1} (center (6,), matrix (6, 6),
    any rank) about ``reference``. For an ellipsoid given as (w - c)^T Q (w - c)
    <= 1, matrix = Q^{-1/2}."""
    c = _vector(center, 6, "tws.ellipsoid: center")
    A = _matrix(matrix, 6, "tws.ellipsoid: matrix")
    if A.shape != (6, 6):
        raise InputError(f"tws.ellipsoid: matrix must be 6 x 6, got {A.shape}")
    return TaskWrenchSpace(reference, centers=c[None], maps=A[None], description={"kind": "ellipsoid"})


def from_wrenches(wrenches, reference=(0.0, 0.0, 0.0)) -> TaskWrenchSpace:
    """The convex hull of a user's wrench samples (m, 6) about ``reference``."""
    W = _matrix(wrenches, 6, "tws.from_wrenches: wrenches")
    if len(W) == 0:
        raise InputError("tws.from_wrenches: no wrenches")
    return TaskWrenchSpace(reference, points=W, description={"kind": "wrenches", "count": len(W)})


def force_at(point, magnitude: float, directions=None, axis=None, mu: float | None = None,
             reference=(0.0, 0.0, 0.0)) -> TaskWrenchSpace:
    """Forces the grasp exerts at ``point`` (pressing a tool tip onto a surface, a button) about ``reference``.

    Either ``directions`` (k, 3): forces of ``magnitude`` [N] along each
    (their hull), or ``axis`` with ``mu``: the friction cone of a contact
    at the point, {f : f . a <= magnitude, |f - (f . a) a| <= mu f . a}
    (an axial push of up to ``magnitude`` with tangential force up to mu
    times it: the hull of the origin and a disc, exact). The torque of
    each force f about r is (point - r) x f."""
    magnitude = as_number(magnitude, "tws.force_at: magnitude", positive=True)
    p = _vector(point, 3, "tws.force_at: point")
    r = _vector(reference, 3, "tws.force_at: reference")
    G = _force_map(p, r)
    if (directions is None) == (axis is None):
        raise InputError("tws.force_at: give either directions (k, 3) or axis (with mu)")
    if directions is not None:
        D = _matrix(np.atleast_2d(np.asarray(directions, dtype=float)), 3, "tws.force_at: directions")
        norms = np.linalg.norm(D, axis=1)
        if len(D) == 0 or np.any(norms <= 1e-12):
            raise InputError("tws.force_at: directions must be non-zero 3-vectors")
        F = magnitude * D / norms[:, None]
        desc = {"kind": "force", "point": p.tolist(), "magnitude": magnitude, "directions": (D / norms[:, None]).tolist()}
        return TaskWrenchSpace(r, points=F @ G.T, description=desc)
    a = _unit(axis, "tws.force_at: axis")
    mu = 0.0 if mu is None else as_number(mu, "tws.force_at: mu")
    e1 = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)
    A = np.zeros((6, 6))
    A[:, 0] = G @ (magnitude * mu * e1)
    A[:, 1] = G @ (magnitude * mu * e2)
    desc = {"kind": "force", "point": p.tolist(), "magnitude": magnitude, "axis": a.tolist(), "mu": mu}
    return TaskWrenchSpace(r, points=np.zeros((1, 6)), centers=(G @ (magnitude * a))[None], maps=A[None],
                           description=desc)


def torque_about(axis, magnitude: float, point=None, both_senses: bool = True,
                 reference=(0.0, 0.0, 0.0)) -> TaskWrenchSpace:
    """A torque of up to ``magnitude`` [N m] about ``axis`` (driving a screw,
    opening a lid): the segment {(0, s a) : |s| <= magnitude} (``both_senses``)
    or {0 <= s <= magnitude}. A pure torque (a couple) is the same about every
    point; ``point`` (on the axis) is recorded only."""
    a = _unit(axis, "tws.torque_about: axis")
    magnitude = as_number(magnitude, "tws.torque_about: magnitude", positive=True)
    w = np.concatenate([np.zeros(3), magnitude * a])
    pts = np.vstack([w, -w]) if both_senses else np.vstack([w, np.zeros(6)])
    desc = {"kind": "torque", "axis": a.tolist(), "magnitude": magnitude, "both_senses": bool(both_senses)}
    if point is not None:
        desc["point"] = _vector(point, 3, "tws.torque_about: point").tolist()
    return TaskWrenchSpace(reference, points=pts, description=desc)


def has_magnitudes(space: TaskWrenchSpace) -> bool:
    """Whether the space states physical magnitudes (gravity, a torque, a
    force, a user's wrenches or ellipsoid, a file), so that a grasp must
    produce its wrenches as they are; a ball and the OWS (unit
    disturbances) are scale-free: only their QM, a ratio, matters."""
    def physical(desc: dict) -> bool:
        kind = desc.get("kind")
        if kind in ("ball", "ows"):
            return False
        if kind == "scaled":
            return physical(desc.get("of", {}))
        if kind == "union":
            return all(physical(d) for d in desc.get("of", []))
        return True

    return physical(space.description)


def vertices(space: TaskWrenchSpace) -> np.ndarray:
    """(k, 6) wrenches that span the space for a force optimisation: its
    points (the origin dropped) and each ellipsoid's c +- A e_i for its
    non-zero columns (exact for points, segments and a point ellipsoid; for
    a round ellipsoid the vertices of an inscribed cross-polytope)."""
    rows = [w for w in space.points if np.any(w)]
    for c, A in zip(space.centers, space.maps):
        cols = [A[:, i] for i in range(6) if np.any(A[:, i])]
        rows += [c + a for a in cols] + [c - a for a in cols] if cols else [c]
    rows = [w for w in rows if np.any(w)]
    return np.array(rows).reshape(-1, 6)


def union(*spaces: TaskWrenchSpace) -> TaskWrenchSpace:
    """The convex hull of several spaces (e.g. gravity and a task force), all
    about one reference (use :meth:`TaskWrenchSpace.moved` first)."""
    if not spaces:
        raise InputError("tws.union: no spaces")
    for s in spaces:
        if not isinstance(s, TaskWrenchSpace):
            raise InputError(f"tws.union: {type(s).__name__} is not a TaskWrenchSpace")
    r = spaces[0].reference
    for s in spaces[1:]:
        if not np.allclose(s.reference, r, rtol=0, atol=1e-12):
            raise InputError(f"tws.union: references differ ({r.tolist()} and {s.reference.tolist()}); "
                             "move the spaces to one reference first")
    return TaskWrenchSpace(r, np.vstack([s.points for s in spaces]), np.vstack([s.centers for s in spaces]),
                           np.concatenate([s.maps for s in spaces]),
                           {"kind": "union", "of": [s.description for s in spaces]})


def parse(spec, obj, ows=None) -> TaskWrenchSpace:
    """A space from a command-line spec, for object ``obj`` (its torques
    about ``ows.reference`` when an OWS is given, else about its centre of
    mass):

    - ``ows``: the object wrench space's ellipsoid (QM_BF; needs ``ows``);
    - ``ball``: the unit ball;
    - ``gravity``: the object's weight in any direction (eq. 5);
    - ``torque:AXIS:NM``: a torque of NM [N m] about AXIS (``x``, ``y``,
      ``z`` or ``ax,ay,az``, object frame), both senses;
    - ``force:X,Y,Z:N[@PX,PY,PZ]``: a force of N [N] along (X, Y, Z) at
      the point (PX, PY, PZ) [m] (default the centre of mass);
    - a path ending in ``.json``: :meth:`TaskWrenchSpace.load`;
    - a space's dict (:meth:`TaskWrenchSpace.to_dict`, as :func:`portable`
      stores a .json file's space).
    """
    if isinstance(spec, TaskWrenchSpace):
        return spec
    if isinstance(spec, dict):
        return TaskWrenchSpace.from_dict(spec)
    if not isinstance(spec, str) or not spec.strip():
        raise InputError(f"tws spec {spec!r} must be ows, ball, gravity, torque:AXIS:NM, force:X,Y,Z:N or a .json file")
    s = spec.strip()
    com = np.asarray(obj.center_of_mass, dtype=float)
    r = np.asarray(ows.reference, dtype=float) if ows is not None else com
    kind, _, rest = s.partition(":")
    if s.endswith(".json"):
        space = TaskWrenchSpace.load(s)
        if not np.allclose(space.reference, r, rtol=0, atol=1e-12):
            space = space.moved(r)
        return space
    if kind == "ows" and not rest:
        if ows is None:
            raise InputError("tws spec 'ows' needs the object's wrench space")
        return from_ows(ows)
    if kind == "ball" and not rest:
        return ball(reference=r)
    if kind == "gravity" and not rest:
        if not getattr(obj, "mass", None):
            raise InputError(f"tws spec 'gravity': object {getattr(obj, 'name', '?')!r} has no mass")
        return gravity(obj.mass, com, reference=r)
    parts = rest.split(":")
    if kind == "torque" and len(parts) == 2:
        axis = {"x": [1.0, 0, 0], "y": [0, 1.0, 0], "z": [0, 0, 1.0]}.get(parts[0].strip().lower())
        axis = axis if axis is not None else _numbers(parts[0], 3, spec, "AXIS")
        return torque_about(axis, _numbers(parts[1], 1, spec, "NM")[0], reference=r)
    if kind == "force" and len(parts) == 2:
        direction = _numbers(parts[0], 3, spec, "X,Y,Z")
        magnitude, _, at = parts[1].partition("@")
        point = _numbers(at, 3, spec, "PX,PY,PZ") if at else com
        return force_at(point, _numbers(magnitude, 1, spec, "N")[0], directions=[direction], reference=r)
    raise InputError(f"tws spec {spec!r} is not one of ows, ball, gravity, torque:AXIS:NM, "
                     "force:X,Y,Z:N[@PX,PY,PZ] or a .json file")


def _numbers(text: str, n: int, spec: str, what: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != n or not all(np.isfinite(values)):
        raise InputError(f"tws spec {spec!r}: {what} must be {n} number{'s' if n > 1 else ''}, got {text!r}")
    return values


class _SpecProbe:
    """A stand-in object for checking a spec's syntax: a unit mass at the origin."""

    name = "probe"
    mass = 1.0
    center_of_mass = np.zeros(3)


def portable(spec) -> str | dict | None:
    """A task space spec as it crosses process and database boundaries: None
    for the OWS (``None`` or "ows"), the spec string, checked now (a bad spec
    fails before any work, with :func:`parse`'s error), or for a
    :class:`TaskWrenchSpace` or a .json file the space's dict (workers and
    readers need not see the file). :func:`parse` resolves it on each object."""
    if spec is None or (isinstance(spec, str) and spec.strip() == "ows"):
        return None
    if isinstance(spec, TaskWrenchSpace):
        return spec.to_dict()
    if isinstance(spec, dict):
        return TaskWrenchSpace.from_dict(spec).to_dict()
    if isinstance(spec, str) and spec.strip().endswith(".json"):
        return TaskWrenchSpace.load(spec.strip()).to_dict()
    parse(spec, _SpecProbe())  # a clear error for a bad spec
    return str(spec).strip()
