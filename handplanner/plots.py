"""The paper's wrench-space plots (matplotlib, written as PNG).

- :func:`ows_projections`: projections of the object wrench space onto
  coordinate planes of wrench space, as in the paper's Figs. 8 and 10-13: the
  sampled disturbance wrenches, the outline of their convex hull's
  projection and the projection of the enclosing ellipsoid (which contains
  them, since the ellipsoid contains every sample).
- :func:`tws_projections`: a task wrench space's projections beside the
  OWS (:func:`tws_outline` gives the numbers).
- :func:`gws_slice`: a planar slice (through the origin) of a grasp's GWS,
  with the OWS ellipsoid scaled by QM_BF inside it.

The numbers behind the pictures are public too (:func:`ellipse_projection`,
:func:`slice_radii`), so that tests check geometry, not pixels.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
import pinocchio as pin

from .errors import HandplannerError, InputError

#: Axis labels of the six wrench coordinates.
LABELS = ("$f_x$ [N]", "$f_y$ [N]", "$f_z$ [N]", "$\\tau_x$ [N m]", "$\\tau_y$ [N m]", "$\\tau_z$ [N m]")
#: Default planes of :func:`ows_projections`: force-force, force-torque, torque-torque.
DEFAULT_PLANES = ((0, 1), (0, 4), (3, 4))


def _plt():
    """pyplot (matplotlib picks the non-interactive Agg backend without a display)."""
    import matplotlib.pyplot as plt

    return plt


def _plane(plane) -> tuple[int, int]:
    try:
        i, j = (int(x) for x in plane)
    except (TypeError, ValueError):
        raise InputError(f"plane={plane!r} must be two wrench coordinates (0-5)") from None
    if not (0 <= i < 6 and 0 <= j < 6) or i == j:
        raise InputError(f"plane={plane!r} must be two different wrench coordinates in 0..5")
    return i, j


def ellipse_projection(ows, plane=(0, 1)) -> tuple[np.ndarray, np.ndarray]:
    """Projection of the OWS ellipsoid {c + A z : |z| <= 1} onto coordinates
    (i, j): the ellipse {x : (x - c_ij)^T M^{-1} (x - c_ij) <= 1} with
    M = A_ij A_ij^T. Returns (c_ij (2,), M (2, 2))."""
    i, j = _plane(plane)
    A = ows.linear_map[[i, j], :]
    return np.asarray(ows.center, dtype=float)[[i, j]].copy(), A @ A.T


def ellipse_outline(center: np.ndarray, M: np.ndarray, n: int = 200) -> np.ndarray:
    """(n, 2) boundary points of {x : (x - c)^T M^{-1} (x - c) <= 1}."""
    L = np.linalg.cholesky(M + 1e-300 * np.eye(2))
    t = np.linspace(0.0, 2.0 * math.pi, n)
    return center + np.stack([np.cos(t), np.sin(t)], axis=1) @ L.T


def hull_outline(points: np.ndarray) -> np.ndarray:
    """Closed outline (m+1, 2) of the 2D convex hull of points."""
    from scipy.spatial import ConvexHull, QhullError

    pts = np.asarray(points, dtype=float)
    try:
        h = ConvexHull(pts)
    except (QhullError, ValueError):  # collinear: the segment between extremes
        d = pts - pts.mean(axis=0)
        _, _, vt = np.linalg.svd(d, full_matrices=False)
        s = d @ vt[0]
        return pts[[int(np.argmin(s)), int(np.argmax(s)), int(np.argmin(s))]]
    v = pts[h.vertices]
    return np.vstack([v, v[:1]])


def ows_projections(ows, out=None, planes: Sequence = DEFAULT_PLANES, title: str | None = None,
                    max_points: int = 4000, seed: int = 0):
    """Plot the OWS projected onto each plane (i, j) of wrench coordinates.

    Args:
        ows: :class:`handplanner.ows.ObjectWrenchSpace`.
        out: PNG path to write (None: only return the figure).
        planes: coordinate pairs, 0-2 force, 3-5 torque.
        max_points: samples scattered (a random subset of larger sets; the
            hull outline uses all samples).

    Returns:
        the matplotlib Figure.
    """
    plt = _plt()
    planes = [_plane(p) for p in planes]
    S = np.asarray(ows.samples, dtype=float)
    rng = np.random.default_rng(seed)
    shown = S if len(S) <= max_points else S[rng.choice(len(S), max_points, replace=False)]
    fig, axes = plt.subplots(1, len(planes), figsize=(4.6 * len(planes), 4.4), squeeze=False)
    for ax, (i, j) in zip(axes[0], planes):
        ax.scatter(shown[:, i], shown[:, j], s=3, c="tab:blue", alpha=0.35, linewidths=0, label="OWS samples")
        hull = hull_outline(S[:, [i, j]])
        ax.plot(hull[:, 0], hull[:, 1], "-", color="tab:blue", lw=1.2, label="hull of the samples")
        c, M = ellipse_projection(ows, (i, j))
        e = ellipse_outline(c, M)
        ax.plot(e[:, 0], e[:, 1], "-", color="tab:red", lw=1.5, label="enclosing ellipsoid")
        ax.plot([c[0]], [c[1]], "+", color="tab:red")
        _label(ax, i, j)
    return _finish(fig, axes, title or f"object wrench space: {len(S)} samples, projections (mu {ows.mu:g})", out)


def _label(ax, i: int, j: int) -> None:
    ax.set_xlabel(LABELS[i])
    ax.set_ylabel(LABELS[j])
    ax.grid(alpha=0.3)
    ax.ticklabel_format(style="sci", scilimits=(-3, 3))


def _finish(fig, axes, title: str, out):
    """Legend, title and layout of a row of projections; written to ``out`` (PNG) when given."""
    axes[0][0].legend(loc="upper left", fontsize=8, framealpha=0.8)
    fig.suptitle(title)
    fig.tight_layout()
    if out is not None:
        fig.savefig(out, dpi=110)
        _plt().close(fig)
    return fig


def tws_outline(space, plane=(0, 1), n: int = 360) -> np.ndarray:
    """Closed outline (m+1, 2) of a task wrench space's projection onto
    wrench coordinates (i, j): the 2D hull of its support points in n
    in-plane directions d (a point set's maximiser of w . d, an ellipsoid's
    c + A A^T d / |A^T d|), so the outline's support in every in-plane
    direction is the space's h_TWS there (to the angular sampling)."""
    i, j = _plane(plane)
    t = np.linspace(0.0, 2.0 * math.pi, int(n), endpoint=False)
    U = np.zeros((len(t), 6))
    U[:, i], U[:, j] = np.cos(t), np.sin(t)
    cand = []
    if len(space.points):
        cand.append(space.points[np.argmax(U @ space.points.T, axis=1)])
    for c, A in zip(space.centers, space.maps):
        g = U @ A  # (n, 6) = (A^T d)^T
        norm = np.linalg.norm(g, axis=1, keepdims=True)
        cand.append(c + np.where(norm > 1e-300, g / np.maximum(norm, 1e-300), 0.0) @ A.T)
    pts = np.vstack(cand)[:, [i, j]]
    return hull_outline(pts)


#: Default planes of :func:`tws_projections`: those of the OWS plots and force-torque about z.
TWS_PLANES = DEFAULT_PLANES + ((2, 5),)


def tws_projections(space, ows=None, out=None, planes: Sequence = TWS_PLANES, title: str | None = None,
                    max_points: int = 4000, seed: int = 0):
    """Plot a task wrench space projected onto planes (i, j) of wrench
    coordinates, beside the object wrench space (its samples and enclosing
    ellipsoid, as :func:`ows_projections`) when ``ows`` is given: the
    paper's Figs. 10-13 with the task's space drawn in. Both about the
    space's reference (the OWS is moved there when they differ).

    Returns:
        the matplotlib Figure.
    """
    plt = _plt()
    planes = [_plane(p) for p in planes]
    if ows is not None and not np.allclose(ows.reference, space.reference, rtol=0, atol=1e-12):
        ows = ows.moved(space.reference)
    fig, axes = plt.subplots(1, len(planes), figsize=(4.6 * len(planes), 4.4), squeeze=False)
    rng = np.random.default_rng(seed)
    for ax, (i, j) in zip(axes[0], planes):
        if ows is not None:
            S = np.asarray(ows.samples, dtype=float)
            shown = S if len(S) <= max_points else S[rng.choice(len(S), max_points, replace=False)]
            ax.scatter(shown[:, i], shown[:, j], s=3, c="tab:blue", alpha=0.25, linewidths=0, label="OWS samples")
            c, M = ellipse_projection(ows, (i, j))
            e = ellipse_outline(c, M)
            ax.plot(e[:, 0], e[:, 1], "-", color="tab:blue", lw=1.0, label="OWS ellipsoid")
        outline = tws_outline(space, (i, j))
        ax.fill(outline[:, 0], outline[:, 1], color="tab:orange", alpha=0.3, lw=0)
        ax.plot(outline[:, 0], outline[:, 1], "-", color="tab:orange", lw=1.8, label="task wrench space")
        ax.plot([0.0], [0.0], "k+")
        _label(ax, i, j)
    kind = space.description.get("kind", "task wrench space")
    return _finish(fig, axes, title or f"task wrench space ({kind}), projections", out)


# ------------------------------------------------------------------ GWS slice
def slice_radii(contacts, reference, directions_2d: np.ndarray, plane=(0, 1), model: str = "minkowski"
                ) -> np.ndarray:
    """Radial function of the GWS slice in the plane spanned by e_i, e_j.

    For an in-plane unit direction d (6D), the slice's boundary is at
    r(d) = max{t : t d in GWS}, a second-order cone program solved exactly
    (Clarabel, to ~1e-9): with G_i f_i = (f_i, (c_i - r) x f_i),

        max t  s.t.  sum_i G_i f_i = t d,  |f_{i,t}| <= mu f_{i,n},
                     |f_i| <= 1 ("minkowski", eq. 3)  or
                     |f_i| <= s_i, sum_i s_i <= 1 ("l1").

    (0 where the origin is on the boundary). Exact where the former
    BFGS descent on min{h(u) : u . d = 1} (the support function is not
    smooth) stopped up to 1 % outside the GWS.
    """
    import clarabel
    import scipy.sparse as sp

    from .contacts import tangent_basis
    from .wrench import MODELS

    if model not in MODELS:
        raise InputError(f"slice_radii: model must be one of {MODELS}, got {model!r}")
    i, j = _plane(plane)
    D = np.asarray(directions_2d, dtype=float).reshape(-1, 2)
    ref = np.asarray(reference, dtype=float)
    c = np.asarray(contacts.positions, float) - ref
    a = -np.asarray(contacts.normals, float)
    e1, e2 = tangent_basis(a)
    mu = float(contacts.mu)
    n = len(c)
    l1 = model == "l1"
    # unknowns x = [f_1 .. f_n (3 each), s_1 .. s_n (l1 only), t]
    nx = 3 * n + (n if l1 else 0) + 1
    it = nx - 1
    rows, b, cones = [], [], []
    G = np.zeros((6, nx))
    for k in range(n):  # G f - t d = 0: the t column is filled per direction
        G[:3, 3 * k:3 * k + 3] = np.eye(3)
        G[3:, 3 * k:3 * k + 3] = pin.skew(c[k])
    for k in range(n):
        # friction cone: (mu a.f, e1.f, e2.f) in SOC  <=>  s = -A x with A = -[mu a; e1; e2]
        A = np.zeros((3, nx))
        A[0, 3 * k:3 * k + 3] = -mu * a[k]
        A[1, 3 * k:3 * k + 3] = -e1[k]
        A[2, 3 * k:3 * k + 3] = -e2[k]
        rows.append(A)
        b.append(np.zeros(3))
        cones.append(clarabel.SecondOrderConeT(3))
        # magnitude: (1, f) or (s_k, f) in SOC
        A = np.zeros((4, nx))
        A[1:, 3 * k:3 * k + 3] = -np.eye(3)
        bk = np.zeros(4)
        if l1:
            A[0, 3 * n + k] = -1.0
        else:
            bk[0] = 1.0
        rows.append(A)
        b.append(bk)
        cones.append(clarabel.SecondOrderConeT(4))
    extra, extra_b = [], []
    if l1:  # sum s <= 1
        A = np.zeros((1, nx))
        A[0, 3 * n:4 * n] = 1.0
        extra, extra_b = [A], [np.ones(1)]
    # the same for every direction: the inequality rows, the cones, the objective (max t)
    A_rest = np.vstack(extra + rows)
    bb = np.concatenate([np.zeros(6)] + extra_b + b)
    cone_list = [clarabel.ZeroConeT(6)] + ([clarabel.NonnegativeConeT(1)] if l1 else []) + cones
    q = np.zeros(nx)
    q[it] = -1.0
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    out = np.zeros(len(D))
    for m, d2 in enumerate(D):
        d = np.zeros(6)
        d[i], d[j] = d2
        d /= np.linalg.norm(d)
        G[:, it] = -d
        A = np.vstack([G, A_rest])
        solver = clarabel.DefaultSolver(sp.csc_matrix((nx, nx)), q, sp.csc_matrix(A), bb, cone_list, settings)
        sol = solver.solve()
        if str(sol.status) not in ("Solved", "AlmostSolved"):
            raise HandplannerError(f"slice_radii: the cone program for direction {d2} ended {sol.status}")
        out[m] = max(float(sol.x[it]), 0.0)
    return out


def _ellipsoid_slice_radii(ows, k: float, plane, directions_2d) -> np.ndarray:
    """max t with t d in k * ellipsoid (d in the plane), the origin inside."""
    i, j = _plane(plane)
    Q = ows.ellipsoid
    c = k * np.asarray(ows.center, dtype=float)
    out = []
    for d2 in np.asarray(directions_2d, dtype=float).reshape(-1, 2):
        d = np.zeros(6)
        d[i], d[j] = d2
        d /= np.linalg.norm(d)
        # (t d - c)^T Q (t d - c) = k^2
        a = d @ Q @ d
        b = -2.0 * d @ Q @ c
        cc = c @ Q @ c - k * k
        disc = b * b - 4 * a * cc
        out.append(max((-b + math.sqrt(max(disc, 0.0))) / (2 * a), 0.0))
    return np.array(out)


def gws_slice(contacts, ows, plane=(0, 1), out=None, n: int = 120, k: float | None = None, ax=None,
              model: str = "minkowski", title: str | None = None):
    """Plot the slice of a grasp's GWS by the plane of wrench coordinates
    (i, j) through the origin, and the slice of the OWS ellipsoid scaled by
    QM_BF (``k``; default computed) inside it. The dashed outline is the
    GWS's projection onto the plane (support lines u . w = h(u), u in the
    plane), which contains the slice.

    Returns the Figure; ``fig.slice_data`` holds the numbers
    (angles, gws_radius, tws_radius, k, projection outline).
    """
    from .quality import qm_bf
    from .wrench import support

    plt = _plt()
    i, j = _plane(plane)
    if k is None:
        k = float(qm_bf(contacts, ows, model=model).lower)
    ref = np.asarray(ows.reference, dtype=float)
    t = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    D = np.stack([np.cos(t), np.sin(t)], axis=1)
    r_gws = slice_radii(contacts, ref, D, plane=(i, j), model=model)
    r_tws = _ellipsoid_slice_radii(ows, max(k, 0.0), (i, j), D) if k > 0 else np.zeros(n)
    # projection: vertices of the support-line polygon, the support points' projections
    U = np.zeros((n, 6))
    U[:, i], U[:, j] = D[:, 0], D[:, 1]
    _, pts = support(contacts, U, ref, model=model)
    proj = pts[:, [i, j]]
    if ax is None:
        fig, ax = plt.subplots(figsize=(5.2, 5.0))
    else:
        fig = ax.figure
    close = lambda a: np.vstack([a, a[:1]])  # noqa: E731
    g = close(r_gws[:, None] * D)
    w = close(r_tws[:, None] * D)
    ax.fill(g[:, 0], g[:, 1], color="tab:green", alpha=0.25, lw=0)
    ax.plot(g[:, 0], g[:, 1], "-", color="tab:green", lw=1.6, label="GWS slice")
    ax.plot(*close(proj).T, "--", color="tab:green", lw=0.9, label="GWS projection (support lines)")
    ax.fill(w[:, 0], w[:, 1], color="tab:red", alpha=0.3, lw=0)
    ax.plot(w[:, 0], w[:, 1], "-", color="tab:red", lw=1.4, label=f"OWS ellipsoid x QM_BF ({k:.4f})")
    ax.plot([0], [0], "k+")
    ax.set_xlabel(LABELS[i])
    ax.set_ylabel(LABELS[j])
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=8, framealpha=0.8)
    ax.set_title(title or f"GWS slice, plane ({LABELS[i]}, {LABELS[j]})", fontsize=10)
    fig.slice_data = {"angles": t, "gws_radius": r_gws, "tws_radius": r_tws, "k": k, "projection": proj}
    if out is not None:
        fig.tight_layout()
        fig.savefig(out, dpi=110)
        plt.close(fig)
    return fig
