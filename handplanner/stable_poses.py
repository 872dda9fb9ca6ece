"""How an object can rest on a flat support: its stable poses with their probabilities.

``stable_poses(obj)`` is trimesh's quasi-static estimate
(:func:`trimesh.poses.compute_stable_poses`: the object dropped in a random
orientation rolls onto a face of its convex hull; a face's probability is
the solid angle, seen from the centre of mass, of the orientations that end
on it), made usable for planning:

- computed on the convex hull decimated to at most ``max_faces`` faces (a
  tessellated sphere's 5,000 hull facets took 6.5 s; the decimated hull
  well under a second), with the object's own centre of mass;
- **merged**: a tessellated curved side gives one raw pose per facet (a
  cylinder lying on its side came out as dozens of 2-5 % poses, below its
  caps); poses whose upward directions (in the object frame) lie within
  ``merge_angle`` of each other, single linkage, are one pose, with their
  probabilities summed and the likeliest member's transform;
- **seated**: the transform puts the full mesh's lowest vertex on z = 0
  and the centre of mass above the origin (x = y = 0).

The poses come sorted by probability, most probable first; the
probabilities sum to 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import trimesh

from .errors import InputError, MeshError, as_number

#: Poses whose upward directions differ by less than this are one [deg].
MERGE_ANGLE = 12.0

#: The hull is decimated to at most this many faces first.
MAX_FACES = 400


@dataclass(frozen=True)
class StablePose:
    """One way the object rests on a horizontal support (z up, the support
    at z = 0).

    Attributes:
        transform_object_to_world: (4, 4) homogeneous transform of object
            coordinates into the world frame.
        probability: the share of random drops that end in this pose.
        up: the world's upward direction (+z) in the object frame.
    """

    transform_object_to_world: np.ndarray
    probability: float

    @property
    def up(self) -> np.ndarray:
        return self.transform_object_to_world[:3, :3].T @ np.array([0.0, 0.0, 1.0])


def _hull(obj, max_faces: int) -> trimesh.Trimesh:
    hull = obj.mesh.convex_hull
    if len(hull.faces) > max_faces:
        import fast_simplification

        v, f = fast_simplification.simplify(np.asarray(hull.vertices, np.float64), np.asarray(hull.faces, np.int64),
                                            target_reduction=1.0 - max_faces / len(hull.faces))
        hull = trimesh.Trimesh(v, f).convex_hull
    return hull


def _clusters(up: np.ndarray, angle: float) -> np.ndarray:
    """Single-linkage labels of unit vectors ``up`` (n, 3) within ``angle`` [rad]."""
    n = len(up)
    label = np.arange(n)
    close = up @ up.T >= math.cos(angle)
    for i in range(n):  # union-find over the "close" graph (n is a few hundred at most)
        for j in np.flatnonzero(close[i, i + 1:]) + i + 1:
            a, b = label[i], label[j]
            if a != b:
                label[label == b] = a
    return label


def stable_poses(obj, merge_angle: float = MERGE_ANGLE, max_faces: int = MAX_FACES) -> list[StablePose]:
    """The stable poses of ``obj`` (a :class:`~handplanner.objects.GraspObject`)
    on a horizontal plane, most probable first (see the module docstring).

    ``merge_angle`` [deg]: poses whose upward directions lie closer are
    merged. ``max_faces``: the hull is decimated to this many faces."""
    merge = as_number(merge_angle, "stable_poses: merge_angle")
    if not 0.0 <= merge < 90.0:
        raise InputError(f"stable_poses: merge_angle={merge_angle!r} must be in [0, 90) degrees")
    if int(max_faces) < 8:
        raise InputError(f"stable_poses: max_faces={max_faces!r} must be >= 8")
    hull = _hull(obj, int(max_faces))
    com = np.asarray(obj.center_of_mass, float)
    try:
        transforms, probs = trimesh.poses.compute_stable_poses(hull, center_mass=com)
    except Exception as exc:  # trimesh's own failure on a degenerate hull
        raise MeshError(f"{obj.name}: trimesh cannot compute stable poses of its convex hull: {exc}") from exc
    probs = np.asarray(probs, float)
    if len(probs) == 0 or probs.sum() <= 0:
        raise MeshError(f"{obj.name}: no stable pose found on its convex hull")
    ups = np.array([T[:3, :3].T @ np.array([0.0, 0.0, 1.0]) for T in transforms])
    label = _clusters(ups, math.radians(merge))
    vertices = np.asarray(obj.mesh.vertices, float)
    out = []
    for lab in np.unique(label):
        members = np.flatnonzero(label == lab)
        best = members[np.argmax(probs[members])]
        R = np.asarray(transforms[best], float)[:3, :3]
        z = vertices @ R[2]
        c = R @ com
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = [-c[0], -c[1], -z.min()]
        out.append(StablePose(T, float(probs[members].sum() / probs.sum())))
    out.sort(key=lambda p: -p.probability)
    return out


def likeliest(poses: list[StablePose], coverage: float = 0.9, at_most: int = 5) -> list[int]:
    """The indices of the most probable poses (``poses`` most probable
    first) whose probabilities sum to at least ``coverage``, at most
    ``at_most`` of them (a database plans an object in each)."""
    coverage = float(coverage)
    if not 0.0 < coverage <= 1.0:
        raise InputError(f"likeliest: coverage={coverage!r} must be in (0, 1]")
    if int(at_most) < 1:
        raise InputError(f"likeliest: at_most={at_most!r} must be >= 1")
    out, total = [], 0.0
    for k, p in enumerate(poses[:int(at_most)]):
        out.append(k)
        total += p.probability
        if total >= coverage - 1e-12:
            break
    return out
