"""Seeded benchmark objects: irregular unions of primitives and scan-like meshes.

Pure functions; the same arguments give the same mesh (vertex for vertex)
with the same numpy/manifold3d versions. SI units: metres, kilograms.

- :func:`irregular`: one connected union of 2-8 random boxes, cylinders,
  spheres and capsules in random poses, scaled so that its largest
  bounding-box extent is a drawn size (5-12 cm by default). No feature is
  thinner than ``min_feature`` (8 mm): knobs and spikes, but no hairs.
- :func:`irregular_set`: ``n`` of those with seeds derived from one seed.
- :func:`scan_like`: a noisy, re-meshed copy of an object, as a 3-D scan
  of it would come out (Gaussian noise along the normals, ~2000 faces).

Every mesh is built with manifold3d's exact booleans, so it is one closed,
oriented 2-manifold (watertight) with positive volume, and
:class:`~handplanner.objects.GraspObject` needs no repair on it.

Example::

    from handplanner.generated import irregular, irregular_set, scan_like
    obj = irregular(7)                 # GraspObject "irregular-0007"
    objs = irregular_set(20, seed=0)   # seeds 0..19
    scan = scan_like(obj, seed=1)      # "irregular-0007-scan"
    obj.metadata["generator"]["primitives"]   # what it is made of, in metres
"""

from __future__ import annotations

import math
from numbers import Integral
from typing import Any

import numpy as np
import trimesh

from handplanner.errors import InputError, as_number
from handplanner.objects import MAX_EXTENT, GraspObject

__all__ = [
    "CLEAN_TOLERANCE",
    "KINDS",
    "MAX_PRIMITIVES",
    "MIN_FEATURE",
    "irregular",
    "irregular_set",
    "scan_like",
]

#: Primitive kinds drawn by :func:`irregular`, equally likely.
KINDS = ("box", "cylinder", "sphere", "capsule")
#: Default smallest primitive dimension (m) after scaling: thinner parts
#: (wires, hairs) are not what a hand grasps and break contact models.
MIN_FEATURE = 0.008
#: Most primitives in one object (keeps meshes below ~5,000 faces).
MAX_PRIMITIVES = 16
#: Segments of a full circle for spheres, cylinders and capsules: about 290
#: triangles per sphere, 90 per cylinder.
SEGMENTS = 24
#: Probability that a box, cylinder or capsule (not the first) is a knob or
#: spike sticking out of its parent along the surface normal.
_SPIKE_P = 0.35
#: Largest tilt (rad) of a spike from its parent's surface normal.
_SPIKE_TILT = math.radians(30.0)
#: Relative margin kept above the smallest dimension (covers the rescale after cleaning).
_FEATURE_MARGIN = 0.01
#: Tolerance (m) of the edge-collapse clean-up of the union: removes part of
#: the sliver triangles of boolean seams; moves the surface by about 0.1 mm.
CLEAN_TOLERANCE = 1e-4


# ---------------------------------------------------------------------------
# argument checks
# ---------------------------------------------------------------------------
def _seed(seed: Any, what: str) -> int:
    if isinstance(seed, bool) or not isinstance(seed, Integral):
        raise InputError(f"{what}: seed must be an int >= 0, got {seed!r}")
    if seed < 0:
        raise InputError(f"{what}: seed must be an int >= 0, got {seed!r}")
    return int(seed)


def _pair(value: Any, what: str) -> tuple[Any, Any]:
    try:
        lo, hi = value
    except (TypeError, ValueError):
        raise InputError(f"{what} must be a pair (min, max), got {value!r}") from None
    return lo, hi


def _int_range(value: Any, what: str) -> tuple[int, int]:
    lo, hi = _pair(value, what)
    for v in (lo, hi):
        if isinstance(v, bool) or not isinstance(v, Integral):
            raise InputError(f"{what}={value!r}: both bounds must be ints")
    lo, hi = int(lo), int(hi)
    if not 1 <= lo <= hi <= MAX_PRIMITIVES:
        raise InputError(f"{what}={value!r}: need 1 <= min <= max <= {MAX_PRIMITIVES}")
    return lo, hi


def _size_range(value: Any, what: str, min_feature: float) -> tuple[float, float]:
    lo, hi = _pair(value, what)
    lo = as_number(lo, f"{what} min", positive=True)
    hi = as_number(hi, f"{what} max", positive=True)
    if lo > hi:
        raise InputError(f"{what}={value!r}: min {lo:g} m is larger than max {hi:g} m")
    smallest = 3.0 * min_feature
    if lo < smallest:
        raise InputError(f"{what}={value!r}: min {lo:g} m is below 3 x min_feature = "
                         f"{smallest:g} m; an object that small cannot be a union of parts "
                         f"at least {min_feature * 1000:g} mm thick (sizes are in metres)")
    if hi > MAX_EXTENT:
        raise InputError(f"{what}={value!r}: max {hi:g} m is above {MAX_EXTENT:g} m "
                         f"(sizes are in metres)")
    return lo, hi


# ---------------------------------------------------------------------------
# primitives (unit frame: the first primitive is about 1 across)
# ---------------------------------------------------------------------------
def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly distributed rotation (3, 3) from a normalised Gaussian quaternion."""
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _frame_with_z(axis: np.ndarray, spin: float) -> np.ndarray:
    """A rotation (3, 3) whose third column is the unit vector ``axis``, spun by ``spin`` rad."""
    a = axis / np.linalg.norm(axis)
    helper = np.eye(3)[int(np.argmin(np.abs(a)))]
    e1 = np.cross(a, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)
    c, s = math.cos(spin), math.sin(spin)
    return np.column_stack([c * e1 + s * e2, -s * e1 + c * e2, a])


def _tilted(normal: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``normal`` tilted by up to :data:`_SPIKE_TILT` in a random direction."""
    frame = _frame_with_z(normal, float(rng.uniform(0.0, 2.0 * math.pi)))
    tilt = float(rng.uniform(0.0, _SPIKE_TILT))
    return frame @ np.array([math.sin(tilt), 0.0, math.cos(tilt)])


def _draw_dims(kind: str, rng: np.random.Generator, role: str) -> np.ndarray:
    """Nominal dimensions in the unit frame.

    box: (x, y, z) sides; cylinder: (diameter, length along z); sphere:
    (diameter,); capsule: (diameter, total length along z, caps included).
    ``role``: "base" (the first primitive), "blob" or "spike" (long along z).
    """
    u = rng.uniform
    if role == "spike":
        thick, length = u(0.06, 0.2), u(0.35, 0.8)
        if kind == "box":
            return np.array([thick * u(0.8, 1.6), thick, length])
        return np.array([thick, max(length, thick)])
    lo, hi = (0.4, 1.0) if role == "base" else (0.15, 0.6)
    if kind == "box":
        return u(lo, hi, size=3)
    if kind == "cylinder":
        return np.array([u(lo, hi), u(lo, hi * 1.2)])
    if kind == "sphere":
        return np.array([u(max(lo, 0.2) * 1.2, hi)])
    d = u(lo * 0.8, hi * 0.7)
    return np.array([d, d + u(0.2, 0.8) * hi])


def _clamp_dims(kind: str, dims: np.ndarray, least: float) -> np.ndarray:
    out = np.maximum(dims, least)
    if kind == "capsule":
        out[1] = max(out[1], out[0])  # total length >= diameter
    return out


def _min_half(kind: str, dims: np.ndarray) -> float:
    """Radius of a ball about the centre that lies inside the primitive."""
    return 0.5 * float(dims[0] if kind == "capsule" else dims.min())


def _manifold(kind: str, dims: np.ndarray, rotation: np.ndarray, centre: np.ndarray) -> Any:
    import manifold3d as m3d

    if kind == "box":
        solid = m3d.Manifold.cube(tuple(float(d) for d in dims), center=True)
    elif kind == "cylinder":
        solid = m3d.Manifold.cylinder(float(dims[1]), float(dims[0]) / 2, -1.0, SEGMENTS, True)
    elif kind == "sphere":
        solid = m3d.Manifold.sphere(float(dims[0]) / 2, SEGMENTS)
    else:
        r, half = float(dims[0]) / 2, (float(dims[1]) - float(dims[0])) / 2
        ball = m3d.Manifold.sphere(r, SEGMENTS)
        solid = (m3d.Manifold.batch_hull([ball.translate((0.0, 0.0, -half)),
                                          ball.translate((0.0, 0.0, half))])
                 if half > 0 else ball)
    return solid.transform(np.column_stack([rotation, centre]).tolist())


def _surface_point(solid: Any, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """An area-weighted random point on a manifold's surface and the face's outward normal."""
    mesh = solid.to_mesh64()
    v = np.asarray(mesh.vert_properties[:, :3], dtype=np.float64)
    tri = v[np.asarray(mesh.tri_verts, dtype=np.int64)]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = np.linalg.norm(cross, axis=1)
    cdf = np.cumsum(area)
    face = min(int(np.searchsorted(cdf, rng.random() * cdf[-1], side="right")), len(cdf) - 1)
    a, b = rng.random(2)
    if a + b > 1.0:
        a, b = 1.0 - a, 1.0 - b
    t = tri[face]
    return t[0] + a * (t[1] - t[0]) + b * (t[2] - t[0]), cross[face] / area[face]


def _layout(n: int, rng: np.random.Generator) -> list[dict[str, Any]]:
    """Kinds, nominal dimensions and poses of ``n`` primitives, unit frame.

    The first sits at the origin in a random orientation. Each next one
    picks an earlier one (its parent) and a random point p on the parent's
    surface, and contains p strictly inside:

    - a *blob* (any kind, random orientation) has its centre at p pushed
      into the parent by up to 0.6 of the blob's inner radius;
    - a *spike* (box, cylinder or capsule, with probability 0.35) points
      along the surface normal at p (tilted by up to 30 deg) with 20-40 % of
      its length inside the parent.

    Since p is on the parent's surface and inside the child, the two overlap
    in a positive volume: the union is one connected body. Making any
    primitive thicker about its centre keeps that true.
    """
    prims: list[dict[str, Any]] = []
    for i in range(n):
        kind = KINDS[int(rng.integers(len(KINDS)))]
        if i == 0:
            dims = _draw_dims(kind, rng, "base")
            prims.append({"kind": kind, "role": "base", "dims": dims, "rotation": _random_rotation(rng),
                              "centre": np.zeros(3), "parent": None})
            continue
        parent = int(rng.integers(i))
        pp = prims[parent]
        p, normal = _surface_point(_manifold(pp["kind"], pp["dims"], pp["rotation"], pp["centre"]), rng)
        spike = kind != "sphere" and rng.random() < _SPIKE_P
        if spike:
            dims = _draw_dims(kind, rng, "spike")
            axis = _tilted(normal, rng)
            rotation = _frame_with_z(axis, float(rng.uniform(0.0, 2.0 * math.pi)))
            inside = float(rng.uniform(0.2, 0.4)) * float(dims[-1])
            centre = p + axis * (0.5 * float(dims[-1]) - inside)
        else:
            dims = _draw_dims(kind, rng, "blob")
            rotation = _random_rotation(rng)
            centre = p - normal * float(rng.uniform(0.0, 0.6)) * _min_half(kind, dims)
        prims.append({"kind": kind, "role": "spike" if spike else "blob", "dims": dims,
                          "rotation": rotation, "centre": centre, "parent": parent})
    return prims


def _thicken(prims: list[dict[str, Any]], size: float, min_feature: float) -> list[Any]:
    """Thicken the primitives (about their centres) until none is thinner than
    ``min_feature`` once the union is scaled to ``size``; their manifolds.

    The bounding box of a union is the box around the primitives' boxes, so
    the final scale is known before the boolean. Thickening grows the box a
    little, hence the fixed-point iteration (it contracts: a primitive at
    least 3x thinner than the object moves its extent by less than itself).
    """
    for _ in range(100):
        solids = [_manifold(p["kind"], p["dims"], p["rotation"], p["centre"]) for p in prims]
        boxes = np.array([s.bounding_box() for s in solids])
        extent = float((boxes[:, 3:].max(axis=0) - boxes[:, :3].min(axis=0)).max())
        least = min_feature * extent / size * (1.0 + _FEATURE_MARGIN)
        changed = False
        for p in prims:
            new = _clamp_dims(p["kind"], p["dims"], least)
            if np.any(new > p["dims"] * (1.0 + 1e-12)):
                changed = True
            p["dims"] = new
        if not changed:
            return solids
    raise RuntimeError("irregular: thickening the primitives did not converge")  # pragma: no cover


def _fill_cavities(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Keep the outer shell only: drop the enclosed voids (inward-wound shells)
    that overlapping primitives can leave inside a union, so the body is solid."""
    labels = trimesh.graph.connected_component_labels(
        trimesh.Trimesh(vertices, faces, process=False).face_adjacency, node_count=len(faces))
    if labels.max() == 0:
        return vertices, faces
    tri = vertices[faces]
    signed = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) / 6.0
    volume = np.bincount(labels, weights=signed)
    keep = faces[labels == int(np.argmax(volume))]
    used, local = np.unique(keep, return_inverse=True)
    return vertices[used], local.reshape(-1, 3)


# ---------------------------------------------------------------------------
# public API
# ---------------------------------------------------------------------------
def irregular(seed: int, *, n_primitives: tuple[int, int] = (2, 8),
              size: tuple[float, float] = (0.05, 0.12), name: str | None = None,
              mass: float | None = None, density: float | None = None, mu: float | None = None,
              min_feature: float = MIN_FEATURE) -> GraspObject:
    """A random irregular object: one connected union of primitives.

    Everything is drawn from ``np.random.default_rng(seed)``:

    1. the number of primitives n, uniform in ``n_primitives`` (inclusive);
    2. the size S (m), uniform in ``size``: the object's largest
       axis-aligned bounding-box extent;
    3. n primitives (box, cylinder, sphere, capsule, equally likely) with
       random dimensions and orientations, each but the first overlapping an
       earlier one as a blob or a knob/spike (see :func:`_layout`), so the
       union is one body; spheres, cylinders and capsules have 24 segments
       around.

    Primitives are then thickened where needed so that every nominal
    dimension (box side, diameter, cylinder length, capsule total length) is
    at least ``min_feature`` after scaling. Their manifold3d union is scaled
    to metres, cleaned by edge collapse (``Manifold.simplify`` with
    :data:`CLEAN_TOLERANCE` = 0.1 mm: fewer sliver triangles at the seams),
    centred on its bounding box and scaled so that its largest extent is S
    (to rounding).

    Parameters
    ----------
    seed : int >= 0.
    n_primitives : (min, max) number of primitives, 1 <= min <= max <= 16.
    size : (min, max) largest extent in metres; min >= 3 x ``min_feature``,
        max <= 1 m.
    name : default ``"irregular-%04d" % seed``.
    mass : kg; default ``density`` x volume.
    density : kg/m^3 (default :data:`~handplanner.objects.DEFAULT_DENSITY`).
    mu : friction coefficient (default :data:`~handplanner.contacts.DEFAULT_MU`).
    min_feature : smallest primitive dimension in metres (default 8 mm).

    Returns
    -------
    GraspObject
        Watertight, one body, positive volume, at most a few thousand
        faces. ``metadata["generator"]`` holds the seed, n, S and each
        primitive's kind, role, nominal dimensions (m), rotation and centre
        (m) in the object frame.

    Raises
    ------
    InputError naming the parameter for a bad seed, range or number.
    """
    seed = _seed(seed, "irregular")
    min_feature = as_number(min_feature, "irregular: min_feature", positive=True)
    n_lo, n_hi = _int_range(n_primitives, "irregular: n_primitives")
    s_lo, s_hi = _size_range(size, "irregular: size", min_feature)

    rng = np.random.default_rng(seed)
    n = int(rng.integers(n_lo, n_hi + 1))
    target = float(rng.uniform(s_lo, s_hi))
    prims = _layout(n, rng)
    solids = _thicken(prims, target, min_feature)

    import manifold3d as m3d

    union = m3d.Manifold.batch_boolean(solids, m3d.OpType.Add)
    lo, hi = np.split(np.asarray(union.bounding_box(), dtype=np.float64), 2)
    k0 = target / float((hi - lo).max())
    union = union.scale((k0, k0, k0)).simplify(CLEAN_TOLERANCE)
    bodies = len(union.decompose())
    if bodies != 1:  # pragma: no cover - excluded by construction (_layout)
        raise RuntimeError(f"irregular({seed}): the union has {bodies} bodies")
    out = union.to_mesh64()
    vertices, faces = _fill_cavities(np.asarray(out.vert_properties[:, :3], dtype=np.float64),
                                     np.asarray(out.tri_verts, dtype=np.int64))
    # exact size: the clean-up may have moved the box by ~CLEAN_TOLERANCE
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    centre = 0.5 * (lo + hi)
    k1 = target / float((hi - lo).max())
    vertices = (vertices - centre) * k1
    k = k0 * k1

    meta = {
        "generator": {
            "function": "handplanner.generated.irregular",
            "seed": seed, "n_primitives": n, "size": target, "min_feature": min_feature,
            "primitives": [
                {"kind": p["kind"], "role": p["role"], "parent": p["parent"],
                 "dims": (p["dims"] * k).tolist(), "rotation": p["rotation"].tolist(),
                 "centre": (p["centre"] * k - centre * k1).tolist()}
                for p in prims],
        }
    }
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    return GraspObject(mesh, name=name or f"irregular-{seed:04d}", mass=mass, density=density,
                       mu=mu, metadata=meta)


def irregular_set(n: int = 20, seed: int = 0, **kw: Any) -> list[GraspObject]:
    """``n`` irregular objects, ``irregular(seed * 1000 + i, **kw)`` for i < n.

    Names ("irregular-0000", ...) are unique within a set; sets of up to
    1000 objects with different ``seed`` share no object. ``kw`` are
    :func:`irregular`'s keyword arguments except ``name``.
    """
    if isinstance(n, bool) or not isinstance(n, Integral) or n < 0:
        raise InputError(f"irregular_set: n must be an int >= 0, got {n!r}")
    seed = _seed(seed, "irregular_set")
    if "name" in kw:
        raise InputError("irregular_set: name cannot be given (each object is named after its seed)")
    return [irregular(seed * 1000 + i, **kw) for i in range(int(n))]


def _bisect(make: Any, lo: float, hi: float, faces: int, start: Any) -> tuple[Any, float]:
    """Bisect ``make(x)`` (a manifold whose triangle count falls as x grows)
    on ``log x`` in [lo, hi] for the most triangles not above ``faces``;
    stops at 95 % of it. Returns (manifold, x), or (``start``, nan) if no
    try is closer to ``faces`` than ``start``."""
    best, best_x = start, float("nan")
    lo, hi = math.log(lo), math.log(hi)
    for _ in range(24):
        mid = 0.5 * (lo + hi)
        cand = make(math.exp(mid))
        if cand.num_tri() > faces:
            lo = mid
        else:
            hi = mid
            if best is None or cand.num_tri() > best.num_tri():
                best, best_x = cand, math.exp(mid)
        if best is not None and best.num_tri() >= 0.95 * faces:
            break
    return best, best_x


def _remesh(solid: Any, faces: int, scale: float) -> tuple[Any, dict[str, Any]]:
    """About ``faces`` triangles (at most ``faces``) with manifold3d; see :func:`scan_like`."""
    info: dict[str, Any] = {}
    if solid.num_tri() > faces:
        simplified, tol = _bisect(solid.simplify, 1e-7 * scale, 5e-2 * scale, faces, None)
        if simplified is None:  # pragma: no cover - 5 % of the size leaves almost nothing
            tol = 5e-2 * scale
            simplified = solid.simplify(tol)
        solid = simplified
        info["simplify_tolerance"] = tol
    if 2 * solid.num_tri() < faces:
        # edge lengths to try: from the longest edge (no split) down to 1/1000 of it
        mesh = solid.to_mesh64()
        v = np.asarray(mesh.vert_properties[:, :3], dtype=np.float64)
        tri = v[np.asarray(mesh.tri_verts, dtype=np.int64)]
        longest = float(np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max())
        refined, length = _bisect(solid.refine_to_length, 1e-3 * longest, longest, faces, solid)
        if refined is not solid:
            solid = refined
            info["refine_length"] = length
    return solid, info


def _normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unnormalised face normals (F, 3): twice the area times the unit normal."""
    tri = vertices[faces]
    return np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])


def scan_like(obj: GraspObject, seed: int, *, noise: float = 0.0005,
              faces: int | None = 2000) -> GraspObject:
    """A noisy, re-meshed copy of ``obj``, like a 3-D scan of it.

    1. Re-mesh to about ``faces`` triangles (at most ``faces``, usually
       90-100 % of it) with manifold3d, which keeps the mesh a closed
       2-manifold: a denser mesh is simplified by edge collapse
       (``Manifold.simplify``, its tolerance bisected; vertices may move by
       up to about that tolerance, recorded); one that has, or is left
       with, fewer than ``faces / 2`` triangles (flat faces collapse to a
       few big triangles) gets its long edges split
       (``Manifold.refine_to_length``, flat: the shape is unchanged).
       ``faces=None``: the mesh is kept as it is.
    2. Move every vertex along its (area-weighted) vertex normal by a
       Gaussian distance of standard deviation ``noise`` (m), drawn from
       ``np.random.default_rng(seed)``: a mean |displacement| of
       ``noise * sqrt(2/pi)`` (0.4 mm at the default 0.5 mm). Where this
       would turn a triangle over (its normal by more than 90 degrees: a
       local fold, on sliver triangles of boolean seams) the offsets of its
       corners are halved, repeatedly, then zeroed (count recorded). The
       connectivity is unchanged, so the mesh stays watertight.

    Decimation does not use trimesh's ``simplify_quadric_decimation``: it
    needs the optional ``fast_simplification`` package (not a dependency)
    and does not guarantee a watertight result.

    Parameters
    ----------
    obj : a watertight GraspObject (not ``approximate``).
    seed : int >= 0.
    noise : standard deviation (m) of the normal displacement, >= 0 and at
        most 2 % of the object's largest extent.
    faces : target number of triangles (>= 100), or None.

    Returns
    -------
    GraspObject named ``"<obj.name>-scan"`` with ``obj``'s mass and mu;
    ``metadata["scan"]`` records the source, seed, noise, target, the
    re-meshing (``simplify_tolerance``, ``refine_length``, m) and
    ``damped_vertices``.

    Caveat: only local folds are prevented; walls thinner than a few times
    ``noise`` could be pushed through each other.
    """
    if not isinstance(obj, GraspObject):
        raise InputError(f"scan_like: obj must be a GraspObject, got {type(obj).__name__}")
    if obj.approximate:
        raise InputError(f"scan_like: {obj.name!r} is not watertight (approximate); "
                         f"a scan of it cannot be made watertight")
    seed = _seed(seed, "scan_like")
    noise = as_number(noise, "scan_like: noise")
    largest = float(obj.extents.max())
    if noise > 0.02 * largest:
        raise InputError(f"scan_like: noise={noise!r} m is more than 2 % of {obj.name!r}'s "
                         f"largest extent ({largest:.4g} m); noise is a standard deviation in metres")
    if faces is not None:
        if isinstance(faces, bool) or not isinstance(faces, Integral) or faces < 100:
            raise InputError(f"scan_like: faces must be an int >= 100 or None, got {faces!r}")
        faces = int(faces)

    import manifold3d as m3d

    solid = m3d.Manifold(m3d.Mesh64(np.ascontiguousarray(obj.mesh.vertices, dtype=np.float64),
                                    np.ascontiguousarray(obj.mesh.faces, dtype=np.uint64)))
    remesh: dict[str, Any] = {}
    if faces is not None:
        solid, remesh = _remesh(solid, faces, largest)
    out = solid.to_mesh64()
    vertices = np.asarray(out.vert_properties[:, :3], dtype=np.float64)
    tris = np.asarray(out.tri_verts, dtype=np.int64)
    mesh = trimesh.Trimesh(vertices, tris, process=False)
    directions = np.asarray(mesh.vertex_normals, dtype=np.float64)
    before = _normals(vertices, tris)

    rng = np.random.default_rng(seed)
    offset = rng.normal(0.0, noise, len(vertices)) if noise > 0 else np.zeros(len(vertices))
    damped = np.zeros(len(vertices), dtype=bool)
    for attempt in range(len(vertices) + 40):  # each round zeroes >= 1 vertex after 30 halvings
        moved = vertices + directions * offset[:, None]
        folded = np.einsum("ij,ij->i", before, _normals(moved, tris)) < 0.0
        if not folded.any():
            break
        corners = np.unique(tris[folded])
        damped[corners] = True
        offset[corners] *= 0.5 if attempt < 30 else 0.0
    moved = vertices + directions * offset[:, None]
    meta = {"scan": {"function": "handplanner.generated.scan_like", "of": obj.name, "seed": seed,
                     "noise": noise, "faces": faces, "remesh": remesh,
                     "damped_vertices": int(damped.sum())}}
    return GraspObject(trimesh.Trimesh(moved, tris, process=False), name=f"{obj.name}-scan",
                       mass=obj.mass, mu=obj.mu, metadata=meta)
