"""Hand-object distances: every collision geometry of a hand to one object.

:class:`HandObjectDistance` (made by :meth:`handplanner.hand.Hand.object_distance`)
answers, for a configuration ``q`` and ``transform_hand_to_object``, the
distance (m) from each of the hand's collision geometries to the object:
through the object's convex hull for a convex mesh, an AABB tree of its
triangles for a non-convex one (both with the numba kernels of
:mod:`handplanner._distance_kernels`), coal for everything else.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import coal
import numpy as np
import pinocchio as pin

from handplanner import _mesh_kernels as _mk
from handplanner._distance_kernels import (
    K_BOX,
    K_CAPSULE,
    K_CYLINDER,
    K_OTHER,
    K_SPHERE,
    capsule_segments,
    fk_geometries,
    links_hull_distance,
    links_mesh_distance,
)
from handplanner.errors import InputError

if TYPE_CHECKING:
    from handplanner.hand import Hand

__all__ = ["HandObjectDistance"]


class HandObjectDistance:
    """Distances from every hand collision geometry to one object (m).

    ``d_i = dist(G_i(q), O)`` for collision geometry ``G_i``, with the object
    placed by ``transform_hand_to_object`` (object frame <- hand root frame).
    With ``max_distance`` = m (default ``inf``: every value exact):

    **A convex triangle mesh** is queried through the convex hull of its
    vertices, by a numba GJK for primitive hand geometries (spheres, capsules,
    cylinders, boxes) whose support function on the hull hill-climbs a
    bounded-degree triangulation of the hull (warm-started from the previous
    call's support vertex):

    - ``0 < d_i < m``: the exact distance from ``G_i`` to the hull (GJK to
      1e-9 m; spheres and capsules as points and segments, minus the radius).
    - ``d_i == m``: the distance is ``>= m`` (a lower bound: an AABB test on
      the hull, or GJK stopped as soon as its lower bound reached m).
    - ``d_i <= 0``: ``G_i`` intersects the hull; the value is minus the
      penetration depth, exact for a sphere or capsule (radius minus the
      distance of its centre or segment to the hull, or for a sphere whose
      centre is inside, minus the radius plus the centre's depth below the
      hull's facet planes), coal's EPA on the hull (to its tolerance, 1e-6 m)
      for boxes, cylinders and capsules whose segment is inside.  With
      ``penetration=False`` those last ones get 0 instead (a witness of the
      intersection, >= minus the depth), which skips EPA.

    Other hand geometries (meshes, inflated primitives), and the rare GJK that
    does not converge in 128 iterations, use coal's GJK/EPA on the hull
    (exact, every distance).

    **A non-convex triangle mesh** (``trimesh.Trimesh``, ``(vertices, faces)``
    or a :class:`~handplanner.objects.GraspObject`) is queried by numba kernels
    on an AABB tree of its triangles for primitive hand geometries:

    - ``0 < d_i < m``: the exact distance from ``G_i`` to the mesh surface
      (closed form for spheres, capsules and cylinders touched on their lateral
      surface; GJK to 1e-9 m for boxes and cylinder caps).
    - ``d_i == m``: the distance is ``>= m`` (a lower bound; the search stops
      there).
    - ``d_i <= 0``: ``G_i`` touches or crosses the surface (the search stops at
      the first triangle that proves it: the value is a witness, not a
      penetration depth).
    - A geometry wholly inside a watertight mesh gets ``-(distance to the
      surface)``, exact above ``-m``, else ``-m``.

    Other hand geometries (meshes) on a non-convex mesh use coal: GJK on the
    convex hull (a lower bound), then coal's BVH distance for those nearer
    than ``max_distance``.

    **A coal geometry** (primitive, ``Convex`` or BVH) is queried with coal,
    exactly, in one stage (a BVH knows no inside); ``max_distance`` is ignored.

    Poses of the hand geometries come from a numba forward kinematics checked
    against Pinocchio's at construction (Pinocchio's own placements otherwise).

    Args:
        hand: the hand.
        geometry: a mesh (see above) or a coal geometry.
        convex: whether the mesh is convex; ``None`` asks trimesh.
        penetration: convex meshes only: compute the penetration depth of
            intersecting boxes, cylinders and capsules (coal's EPA; default), or
            report 0 for them.
    """

    def __init__(self, hand: "Hand", geometry, convex: bool | None = None, penetration: bool = True) -> None:
        self.hand = hand
        self.penetration = bool(penetration)
        self._coal_status = 2 if self.penetration else 1  # statuses 1..this go to coal
        self._mesh_geometry: coal.CollisionGeometry | None = None
        self.hull_geometry: coal.CollisionGeometry | None = None
        self._n = n = len(hand.collision_model.geometryObjects)
        self.geometry_names = tuple(g.name for g in hand.collision_model.geometryObjects)
        self.geometry_links = hand.geometry_links
        self._req = coal.DistanceRequest()
        self._res = coal.DistanceResult()
        self._out = np.empty(n)
        self._kernel = None
        self._hull_kernel = None
        self._kin = hand.geometry_kinematics
        self._Rs, self._cs = np.empty((n, 3, 3)), np.empty((n, 3))
        self._setup_primitives()
        if isinstance(geometry, coal.CollisionGeometry):
            self.hull_geometry = geometry  # primitive, Convex or BVH: exact in one stage
            self.convex = True
            self._verts = None
        else:
            verts, faces, is_convex, mesh = _mesh_arrays(geometry)
            self._verts, self._faces = verts, faces
            self.convex = bool(is_convex if convex is None else convex)
            hull = _bounded_hull(verts)
            self.hull_geometry = hull.geometry
            if self.convex:
                self._hull = hull
                self._hints = np.zeros(n, np.int64)  # support vertex of the last call, per geometry
                self._hull_kernel = True
            else:
                self._kernel = True
                self._setup_mesh(verts, faces, mesh)
        gm = pin.GeometryModel()
        for g in hand.collision_model.geometryObjects:
            gm.addGeometryObject(pin.GeometryObject(g))
        self._obj = gm.addGeometryObject(pin.GeometryObject("object", 0, 0, pin.SE3.Identity(), self.hull_geometry))
        if self._kernel is None and self._hull_kernel is None:
            coal_pairs = range(n)
        else:
            coal_pairs = np.flatnonzero(self._kinds == K_OTHER)
        for i in coal_pairs:
            gm.addCollisionPair(pin.CollisionPair(int(i), self._obj))
        self._coal_pairs = [int(i) for i in coal_pairs]
        self.geometry_model = gm
        self.geometry_data = pin.GeometryData(gm)
        self._mesh_tf = coal.Transform3s()
        self._identity_tf = coal.Transform3s()

    def _setup_mesh(self, verts, faces, mesh) -> None:
        """AABB tree of the triangles and, for a watertight mesh, pseudo-normals."""
        tris = verts[faces]
        bvh = _mk.build_bvh(tris.min(axis=1), tris.max(axis=1), tris.mean(axis=1), _mk.LEAF_SIZE)
        self._bvh = bvh[:6]
        self._tris = np.ascontiguousarray(tris[bvh[6]].reshape(-1, 9))
        self._bounds = np.array([verts.min(axis=0), verts.max(axis=0)])
        self._watertight = bool(mesh is not None and mesh.is_watertight and mesh.is_winding_consistent)
        self._order = bvh[6]
        self._fn7 = None
        if self._watertight:  # pseudo-normals, original face order, for the inside test
            self._fn7 = _mk.feature_normals(
                np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int64),
                np.asarray(mesh.face_normals, float), np.asarray(mesh.face_angles, float),
                np.asarray(mesh.faces_unique_edges), len(mesh.edges_unique))
            if mesh.volume < 0:  # inward winding: flip the normals
                self._fn7 = -self._fn7

    @property
    def mesh_geometry(self) -> coal.BVHModelOBBRSS | None:
        """coal BVH of the mesh (built on first use), None for a coal geometry."""
        if self._mesh_geometry is None and self._verts is not None:
            self._mesh_geometry = _bvh(self._verts, self._faces)
        return self._mesh_geometry

    def _setup_primitives(self) -> None:
        """Kind, parameters and enclosing capsule (in the geometry frame) of each geometry."""
        n = self._n
        kinds = np.full(n, K_OTHER, np.int64)
        prms = np.zeros((n, 3))
        seg_local = np.zeros((n, 2, 3))
        rhos = np.zeros(n)
        for i, go in enumerate(self.hand.collision_model.geometryObjects):
            g = go.geometry
            if isinstance(g, coal.Sphere):
                kinds[i], prms[i, 0], rhos[i] = K_SPHERE, g.radius, g.radius
            elif isinstance(g, (coal.Cylinder, coal.Capsule)):
                kinds[i] = K_CYLINDER if isinstance(g, coal.Cylinder) else K_CAPSULE
                prms[i, :2] = g.radius, g.halfLength
                seg_local[i, 0, 2], seg_local[i, 1, 2] = -g.halfLength, g.halfLength
                rhos[i] = g.radius
            elif isinstance(g, coal.Box):
                h = np.asarray(g.halfSide, float)
                k = int(np.argmax(h))
                kinds[i], prms[i] = K_BOX, h
                seg_local[i, 0, k], seg_local[i, 1, k] = -h[k], h[k]
                rhos[i] = float(np.sqrt(np.sum(np.delete(h, k) ** 2)))
            if kinds[i] != K_OTHER and g.getSweptSphereRadius() != 0.0:
                kinds[i] = K_OTHER  # inflated primitives: left to coal
        self._kinds, self._prms, self._seg_local, self._rhos = kinds, prms, seg_local, rhos
        self._prim = kinds != K_OTHER

    def _poses(self, q: np.ndarray, transform_hand_to_object: pin.SE3):
        """Rotation (n, 3, 3) and origin (n, 3) of every hand geometry in the object
        frame, and the segments (n, 6) of their enclosing capsules."""
        Rho, pho = transform_hand_to_object.rotation, transform_hand_to_object.translation
        Rs, cs = self._Rs, self._cs
        if self._kin is not None:
            fk_geometries(q, *self._kin, Rho, pho, Rs, cs)
        else:
            hand, gd = self.hand, self.geometry_data
            pin.forwardKinematics(hand.model, hand.data, q)
            pin.updateGeometryPlacements(hand.model, hand.data, self.geometry_model, gd)
            M = np.array([m.homogeneous for m in gd.oMg[: self._n]])
            Rs[:] = np.einsum("ij,gjk->gik", Rho, M[:, :3, :3])
            cs[:] = M[:, :3, 3] @ Rho.T + pho
        return Rs, cs, capsule_segments(Rs, cs, self._seg_local)

    def compute(self, q, transform_hand_to_object: pin.SE3, max_distance: float = math.inf) -> np.ndarray:
        """Distance (m) from each collision geometry (order of
        ``hand.collision_model``) to the object; see the class docstring."""
        hand = self.hand
        q = hand.as_q(q)
        gd = self.geometry_data
        out = self._out
        if self._hull_kernel is not None:
            Rs, cs, seg = self._poses(q, transform_hand_to_object)
            h = self._hull
            status = links_hull_distance(self._kinds, Rs, cs, self._prms, seg, self._rhos, float(max_distance),
                                          h.points, h.adj_start, h.adj, h.seeds, h.planes, h.plane_clusters,
                                          h.bmin, h.bmax, self._hints, out)
            for i in np.flatnonzero((status > 0) & (status <= self._coal_status)):  # coal, see links_hull_distance
                out[i] = self._coal_hull_distance(int(i), Rs[i], cs[i])
            return out.copy()
        if self._kernel is not None:
            Rs, cs, seg = self._poses(q, transform_hand_to_object)
            limit = np.full(self._n, float(max_distance))
            out[:] = links_mesh_distance(self._kinds, Rs, cs, self._prms, seg,
                                          self._rhos, self._prim, limit, self._tris, *self._bvh)
            if self._watertight:
                self._inside(out, Rs, cs, seg, max_distance)
        if self._coal_pairs:
            transform_object_to_hand = transform_hand_to_object.inverse()
            pin.forwardKinematics(hand.model, hand.data, q)
            pin.updateGeometryPlacements(hand.model, hand.data, self.geometry_model, gd)
            gd.oMg[self._obj] = transform_object_to_hand
            pin.computeDistances(self.geometry_model, gd)
            for k, i in enumerate(self._coal_pairs):
                out[i] = gd.distanceResults[k].min_distance
            if self._verts is not None and not self.convex:
                for i in self._coal_pairs:
                    if out[i] < max_distance:
                        out[i] = self._coal_distance(i, self.mesh_geometry, transform_object_to_hand)
        return out.copy()

    def _coal_hull_distance(self, i: int, R: np.ndarray, c: np.ndarray) -> float:
        """coal's distance (GJK/EPA) from geometry i, posed (R, c) in the object
        frame, to the hull."""
        self._res.clear()
        g = self.hand.collision_model.geometryObjects[i].geometry
        return coal.distance(g, coal.Transform3s(R, c), self.hull_geometry, self._identity_tf, self._req, self._res)

    def _inside_mask(self, points: np.ndarray) -> np.ndarray:
        """Whether each point is inside the (watertight) mesh."""
        if not self._watertight or len(points) == 0:
            return np.zeros(len(points), bool)
        sd = _mk.closest_points(np.ascontiguousarray(points), self._tris, self._fn7, *self._bvh, self._order)[2]
        return sd < 0.0

    def _inside(self, out, Rs, cs, seg, max_distance) -> None:
        """Geometries apart from the surface whose centre is inside the mesh are
        wholly inside: report minus their distance to the surface (exact above
        ``-max_distance``, else ``-max_distance``)."""
        lo, hi = self._bounds
        cand = np.flatnonzero(self._prim & (out > 0.0) & np.all((cs > lo) & (cs < hi), axis=1))
        if cand.size == 0:
            return
        inside = cand[self._inside_mask(cs[cand])]
        if inside.size == 0:
            return
        todo = np.zeros(self._n, bool)
        todo[inside] = True
        d = links_mesh_distance(self._kinds, Rs, cs, self._prms, np.ascontiguousarray(seg.reshape(-1, 6)),
                                 self._rhos, todo, np.full(self._n, float(max_distance)), self._tris, *self._bvh)
        out[inside] = -d[inside]

    def _coal_distance(self, i: int, geometry, transform_object_to_hand: pin.SE3) -> float:
        self._mesh_tf.setRotation(transform_object_to_hand.rotation)
        self._mesh_tf.setTranslation(transform_object_to_hand.translation)
        self._res.clear()
        oMg = self.geometry_data.oMg[i]
        tf = coal.Transform3s(oMg.rotation, oMg.translation)
        g = self.geometry_model.geometryObjects[i].geometry
        return coal.distance(g, tf, geometry, self._mesh_tf, self._req, self._res)

    def nearest_points(self, q, transform_hand_to_object: pin.SE3, i: int) -> tuple[np.ndarray, np.ndarray, float]:
        """The closest-point pair of collision geometry ``i`` and the object
        (coal's exact distance against the mesh's BVH): the point on the
        link and the point on the object surface, both in the object frame
        [m], and their distance (<= 0 when they intersect: then the points
        are coal's witnesses, not a closest pair)."""
        hand = self.hand
        q = hand.as_q(q)
        pin.updateGeometryPlacements(hand.model, hand.data, self.geometry_model, self.geometry_data, q)
        geometry = self.mesh_geometry if self.mesh_geometry is not None else self.hull_geometry
        d = float(self._coal_distance(int(i), geometry, transform_hand_to_object.inverse()))
        T = transform_hand_to_object
        p_link = T.act(np.asarray(self._res.getNearestPoint1(), float))
        p_object = T.act(np.asarray(self._res.getNearestPoint2(), float))
        return p_link, p_object, d

    def minimum(self, q, transform_hand_to_object: pin.SE3) -> tuple[float, str]:
        """Smallest hand-object distance (m) and the link that achieves it."""
        d = self.compute(q, transform_hand_to_object)
        i = int(np.argmin(d))
        return float(d[i]), self.geometry_links[i]


# ---------------------------------------------------------------- helpers
def _mesh_arrays(geometry):
    """(vertices, faces, is_convex, trimesh.Trimesh or None) of a mesh-like object."""
    import trimesh

    from handplanner.objects import GraspObject

    if isinstance(geometry, GraspObject):
        geometry = geometry.mesh
    if isinstance(geometry, trimesh.Trimesh):
        return (np.asarray(geometry.vertices, float), np.asarray(geometry.faces, np.int64),
                bool(geometry.is_convex), geometry)
    try:
        verts, faces = geometry
        verts = np.asarray(verts, float).reshape(-1, 3)
        faces = np.asarray(faces, np.int64).reshape(-1, 3)
    except (TypeError, ValueError):
        raise InputError("object geometry must be a trimesh.Trimesh, a GraspObject, a (vertices, faces) pair "
                         "or a coal geometry") from None
    mesh = trimesh.Trimesh(verts, faces, process=False)
    return verts, faces, bool(mesh.is_convex), mesh


def _bvh(verts: np.ndarray, faces: np.ndarray) -> coal.BVHModelOBBRSS:
    bvh = coal.BVHModelOBBRSS()
    bvh.beginModel(len(faces), len(verts))
    bvh.addVertices(verts)
    bvh.addTriangles(faces)
    bvh.endModel()
    return bvh


@dataclass(frozen=True)
class _Hull:
    """Convex hull of a point set: its vertices, a triangulation of its boundary
    in which no vertex has more than O(log n) neighbours per facet (big planar
    facets, such as a cylinder's caps, are split hierarchically rather than as a
    fan), the vertex adjacency of that triangulation (CSR), the facet planes
    ``n . x <= b`` (rows ``n, b``), the bounding box and the coal ``Convex``."""

    points: np.ndarray
    triangles: np.ndarray
    adj_start: np.ndarray
    adj: np.ndarray
    seeds: np.ndarray
    planes: np.ndarray
    plane_clusters: tuple
    bmin: np.ndarray
    bmax: np.ndarray
    geometry: coal.CollisionGeometry


_N_SEEDS = 64


def _bounded_hull(verts: np.ndarray) -> _Hull:
    """Hull of ``verts`` whose support function can hill-climb (see :class:`_Hull`).

    Hill-climbing over the vertex graph of a triangulated convex surface finds
    the maximum of any linear function: the graph holds every edge of the
    polytope (a planar triangle cannot bend over one), and at a vertex that is
    not a maximiser some polytope edge increases the function strictly.  Chords
    inside a facet only add shortcuts.
    """
    from scipy.spatial import ConvexHull

    h = ConvexHull(np.asarray(verts, float))
    used = np.unique(h.simplices)
    remap = np.full(len(verts), -1, np.int64)
    remap[used] = np.arange(len(used))
    pts = np.ascontiguousarray(np.asarray(verts, float)[used])
    simp = remap[h.simplices]
    eq = h.equations
    a, b, c = pts[simp[:, 0]], pts[simp[:, 1]], pts[simp[:, 2]]
    flip = np.einsum("ij,ij->i", np.cross(b - a, c - a), eq[:, :3]) < 0.0
    simp[flip] = simp[flip][:, [0, 2, 1]]  # outward winding
    # qhull's triangulated output gives the triangles of one merged facet one hyperplane
    planes, group = np.unique(eq, axis=0, return_inverse=True)
    group = group.ravel()
    order = np.argsort(group, kind="stable")
    bounds = np.searchsorted(group[order], np.arange(len(planes) + 1))
    tris = []
    for f in range(len(planes)):
        grp = simp[order[bounds[f]:bounds[f + 1]]]
        cyc = _facet_cycle(grp) if len(grp) >= 3 else None
        if cyc is None:
            tris.extend(grp.tolist())
            continue
        stack = [(0, len(cyc) - 1)]  # fan-free triangulation: split each arc at its middle
        while stack:
            i, j = stack.pop()
            if j - i >= 2:
                mid = (i + j) // 2
                tris.append((cyc[i], cyc[mid], cyc[j]))
                stack.append((i, mid))
                stack.append((mid, j))
    tris = np.array(tris, np.int64).reshape(-1, 3)
    e = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    e = np.unique(np.concatenate([e, e[:, ::-1]]), axis=0)  # sorted by first vertex
    adj_start = np.searchsorted(e[:, 0], np.arange(len(pts) + 1)).astype(np.int64)
    adj = np.ascontiguousarray(e[:, 1], dtype=np.int64)
    pv = coal.StdVec_Vec3s()
    pv.extend(list(pts))
    try:  # with neighbour lists, coal's GJK/EPA support hill-climbs too
        if np.max(np.diff(adj_start)) >= 255:  # coal's cap on a vertex's neighbour count
            raise RuntimeError
        tv = coal.StdVec_Triangle()
        tv.extend([coal.Triangle(int(i), int(j), int(k)) for i, j, k in tris])
        geometry = coal.Convex(pv, tv)
    except RuntimeError:
        geometry = coal.Convex.convexHull(pv, False, None)
    nb = np.ascontiguousarray(np.column_stack([planes[:, :3], -planes[:, 3]]))
    # seeds: supports of _N_SEEDS directions spread over the sphere (Fibonacci lattice)
    k = np.arange(_N_SEEDS) + 0.5
    z = 1.0 - 2.0 * k / _N_SEEDS
    phi = np.pi * (1.0 + 5.0 ** 0.5) * k
    dirs = np.column_stack([np.sqrt(1.0 - z * z) * np.cos(phi), np.sqrt(1.0 - z * z) * np.sin(phi), z])
    seeds = np.unique(np.argmax(pts @ dirs.T, axis=0)).astype(np.int64)
    # facet planes clustered by the nearest of those directions, for _inner_depth
    centre = pts.mean(axis=0)
    cl = np.argmax(nb[:, :3] @ dirs.T, axis=1)
    order = np.argsort(cl, kind="stable")
    nb, cl = np.ascontiguousarray(nb[order]), cl[order]
    start = np.searchsorted(cl, np.arange(_N_SEEDS + 1)).astype(np.int64)
    eps = np.zeros(_N_SEEDS)
    minb = np.full(_N_SEEDS, np.inf)
    b0 = nb[:, 3] - nb[:, :3] @ centre  # distance from the centre to each plane
    for k in range(_N_SEEDS):
        if start[k + 1] > start[k]:
            eps[k] = np.max(np.linalg.norm(nb[start[k]:start[k + 1], :3] - dirs[k], axis=1)) * (1 + 1e-12) + 1e-15
            minb[k] = np.min(b0[start[k]:start[k + 1]])
    clusters = (centre, np.ascontiguousarray(dirs), start, eps, minb)
    return _Hull(pts, tris, adj_start, adj, seeds, nb, clusters, pts.min(axis=0), pts.max(axis=0), geometry)


def _facet_cycle(grp: np.ndarray) -> list[int] | None:
    """Boundary of a facet made of the outward-wound triangles ``grp``, as one
    vertex cycle, or None if it is not a single simple loop."""
    edges: dict[tuple[int, int], None] = {}
    for t in grp.tolist():
        for k in range(3):
            u, v = t[k], t[(k + 1) % 3]
            if (v, u) in edges:
                del edges[(v, u)]
            else:
                edges[(u, v)] = None
    nxt: dict[int, int] = {}
    for u, v in edges:
        if u in nxt:
            return None
        nxt[u] = v
    if not nxt:
        return None
    start = next(iter(nxt))
    cyc = [start]
    while True:
        v = nxt.get(cyc[-1])
        if v is None:
            return None
        if v == start:
            break
        cyc.append(v)
        if len(cyc) > len(nxt):
            return None
    return cyc if len(cyc) == len(nxt) else None
