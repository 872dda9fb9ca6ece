"""A fingertip's contact sphere, read off a URDF link's collision shapes.

:func:`tip_sphere` is how :func:`handplanner.describe.describe_urdf` finds
where a generated finger touches: a sphere; a capsule's or a cylinder's far
end; else a sphere fitted to the cap of a box or mesh, as wide as the link
allows.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .errors import HandDescriptionError

__all__ = ["tip_sphere"]


def _sphere_fit(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares sphere through points: |p|^2 = 2 c.p + (r^2 - |c|^2)."""
    A = np.hstack([2.0 * points, np.ones((len(points), 1))])
    b = np.einsum("ij,ij->i", points, points)
    sol, *_ = np.linalg.lstsq(A, b, rcond=None)
    c = sol[:3]
    return c, float(math.sqrt(max(sol[3] + c @ c, 0.0)))


def _surface_points(geometry, placement) -> np.ndarray | None:
    """Points on a box's or mesh's surface (in the frame of ``placement``),
    or None for a shape without a surface this reads."""
    import coal
    import trimesh

    if isinstance(geometry, coal.Box):
        mesh = trimesh.creation.box(extents=2.0 * np.asarray(geometry.halfSide))
    elif hasattr(geometry, "tri_indices") and getattr(geometry, "num_tris", 0):
        V = np.array(geometry.vertices(), float).reshape(-1, 3)
        F = np.array([[t[0], t[1], t[2]] for t in (geometry.tri_indices(i) for i in range(geometry.num_tris))], int)
        mesh = trimesh.Trimesh(V, F, process=False)
    else:
        return None
    P, _ = trimesh.sample.sample_surface(mesh, 3000, seed=0)
    P = np.vstack([np.asarray(P, float), np.asarray(mesh.vertices, float)])
    return P @ placement.rotation.T + placement.translation


def tip_sphere(urdf: Path, link: str, shapes: list, joint_origin: np.ndarray) -> tuple[np.ndarray, float, str]:
    """The contact sphere (centre in the tip link's frame, radius, source) of
    a tip link from its collision shapes [(geometry, placement in the link
    frame)]: a sphere; a capsule's or a cylinder's far end; a sphere fitted
    to a mesh's or box's cap. ``joint_origin``: the finger's last actuated
    joint in the link frame (the far end is the one away from it)."""
    import coal

    spheres = [(g, M) for g, M in shapes if isinstance(g, coal.Sphere)]
    if spheres:
        # the sphere farthest from the finger's last joint (a pad sphere over a knuckle sphere)
        g, M = max(spheres, key=lambda s: np.linalg.norm(s[1].translation - joint_origin))
        return np.array(M.translation), float(g.radius), "sphere"
    ends = []
    for g, M in shapes:
        if isinstance(g, (coal.Capsule, coal.Cylinder)):
            r, h = float(g.radius), float(g.halfLength)
            inset = h if isinstance(g, coal.Capsule) else max(h - r, 0.0)
            for s in (inset, -inset):
                ends.append((M.act(np.array([0.0, 0.0, s])), r, type(g).__name__.lower()))
    if ends:
        return max(ends, key=lambda e: np.linalg.norm(e[0] - joint_origin))
    P = [p for p in (_surface_points(g, M) for g, M in shapes) if p is not None]
    if not P:
        raise HandDescriptionError(f"{urdf}: the fingertip link {link!r} has collision geometry of no shape this reads "
                         f"({[type(g).__name__ for g, _ in shapes]}); give it a sphere, a capsule, a cylinder, a box or a mesh")
    P = np.vstack(P)
    a = P.mean(axis=0) - joint_origin
    if np.linalg.norm(a) < 1e-9:
        a = np.array([0.0, 0.0, 1.0])
    a /= np.linalg.norm(a)
    s = P @ a
    lateral = P - np.outer(s, a)
    top = s >= s.max() - 0.3 * (s.max() - s.min())
    L = lateral[top]
    # the link's half width: its least half extent across the last link, over
    # 36 directions in the plane normal to a (a square's diagonal is not it)
    e1 = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)
    best = None
    for phi in np.linspace(0.0, math.pi, 36, endpoint=False):
        e = math.cos(phi) * e1 + math.sin(phi) * e2
        proj = L @ e
        half = 0.5 * (float(proj.max()) - float(proj.min()))
        if best is None or half < best[0]:
            best = (half, e, 0.5 * (float(proj.max()) + float(proj.min())))
    width, e, mid = best
    f = np.cross(a, e)
    proj = L @ f
    axis_point = mid * e + 0.5 * (float(proj.max()) + float(proj.min())) * f
    # ... and at most half the tip link's length along a
    width = min(width, 0.5 * float(s.max() - s.min()))
    r = width
    centre = axis_point + (s.max() - r) * a
    for _ in range(3):
        cap = P[s >= s.max() - r]
        if len(cap) < 10:
            break
        c_fit, r_fit = _sphere_fit(cap)
        # a fitted sphere must fit the link and reach its far end (0.5 mm)
        if r_fit <= width and abs(float(c_fit @ a) + r_fit - float(s.max())) <= 5e-4:
            centre, r = c_fit, r_fit
        else:  # a flat or blunt end: the widest sphere that fits, touching the far end
            r = width
            centre = axis_point + (s.max() - r) * a
            break
    return centre, float(r), "fitted to the mesh's cap"
