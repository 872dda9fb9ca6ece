"""Where the object is: a support plane, obstacles and the object's pose, in a world frame.

A :class:`World` is the scene a robot plans in: a table (a support plane,
z up, at ``table_height``), any number of obstacles (boxes, spheres and
meshes, each at a pose in the world) and the object's pose
(``transform_object_to_world``). ``World.on_table(obj, pose_index)`` puts an
object on the table in one of its stable poses
(:meth:`~handplanner.objects.GraspObject.stable_poses`). Everything the
planner checks is in the object frame, where grasps live:
:meth:`World.plane_in_object_frame` and :meth:`World.obstacles_in_object_frame`;
:meth:`World.collision_geometries` gives the coal geometries with their
placements for the hand's distance queries.

Units: metres; transforms are (4, 4) homogeneous arrays named by their
frames.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import InputError, as_number


#: The world's upward direction.
UP = np.array([0.0, 0.0, 1.0])


def _transform(T: Any, what: str) -> np.ndarray:
    try:
        M = np.asarray(getattr(T, "homogeneous", T), float)
    except (TypeError, ValueError):
        raise InputError(f"{what}: expected a (4, 4) homogeneous transform, got {T!r}") from None
    if M.shape != (4, 4) or not np.all(np.isfinite(M)):
        raise InputError(f"{what}: expected a finite (4, 4) homogeneous transform, got shape {M.shape}")
    R = M[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0 or not np.allclose(M[3], [0, 0, 0, 1]):
        raise InputError(f"{what}: its rotation is not a proper rotation matrix (or its last row not 0 0 0 1)")
    return M.copy()


def _finite(value: Any, what: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{what}={value!r} is not a number") from None
    if not np.isfinite(x):
        raise InputError(f"{what}={value!r} must be finite")
    return x


def translation(x: float, y: float, z: float) -> np.ndarray:
    """The (4, 4) transform that moves by (x, y, z) [m]."""
    T = np.eye(4)
    T[:3, 3] = x, y, z
    return T


@dataclass
class Obstacle:
    """A rigid obstacle: ``kind`` "box" (``size``: full side lengths (3,)),
    "sphere" (``radius``) or "mesh" (``vertices`` (n, 3), ``faces`` (m, 3),
    in its own frame); ``transform_obstacle_to_world`` places it."""

    kind: str
    transform_obstacle_to_world: np.ndarray
    size: np.ndarray | None = None
    radius: float | None = None
    vertices: np.ndarray | None = None
    faces: np.ndarray | None = None
    name: str = ""

    def geometry(self):
        """The coal geometry, in the obstacle's frame."""
        import coal

        if self.kind == "box":
            return coal.Box(*map(float, self.size))
        if self.kind == "sphere":
            return coal.Sphere(float(self.radius))
        bvh = coal.BVHModelOBBRSS()
        bvh.beginModel(len(self.faces), len(self.vertices))
        bvh.addVertices(np.asarray(self.vertices, float))
        bvh.addTriangles(np.asarray(self.faces, np.int64))
        bvh.endModel()
        return bvh

    def to_dict(self) -> dict:
        d: dict = {"kind": self.kind, "name": self.name,
                   "transform_obstacle_to_world": self.transform_obstacle_to_world.tolist()}
        if self.kind == "box":
            d["size"] = [float(s) for s in self.size]
        elif self.kind == "sphere":
            d["radius"] = float(self.radius)
        else:
            d["vertices"], d["faces"] = np.asarray(self.vertices).tolist(), np.asarray(self.faces).tolist()
        return d


@dataclass
class World:
    """A support plane, obstacles and the object's pose.

    Attributes:
        transform_object_to_world: (4, 4) pose of the object in the world.
        table_height: z of the support plane [m] (None: no table).
        obstacles: the :class:`Obstacle` list.
        stable_pose: the index of the object's stable pose when placed by
            :meth:`on_table` (None otherwise), and ``stable_probability`` its
            probability.
    """

    transform_object_to_world: np.ndarray = field(default_factory=lambda: np.eye(4))
    table_height: float | None = 0.0
    obstacles: list = field(default_factory=list)
    stable_pose: int | None = None
    stable_probability: float | None = None

    def __post_init__(self) -> None:
        self.transform_object_to_world = _transform(self.transform_object_to_world,
                                                    "World: transform_object_to_world")
        if self.table_height is not None:
            self.table_height = _finite(self.table_height, "World: table_height")

    # -- construction
    @classmethod
    def on_table(cls, obj, pose_index: int = 0, table_height: float = 0.0, x: float = 0.0, y: float = 0.0) -> "World":
        """``obj`` resting on a table (z = ``table_height``) in its stable
        pose ``pose_index`` (0: the most probable), its centre of mass above
        (x, y)."""
        poses = obj.stable_poses()
        if not isinstance(pose_index, (int, np.integer)) or not 0 <= int(pose_index) < len(poses):
            raise InputError(f"World.on_table: pose_index={pose_index!r} must be an integer in [0, {len(poses)}) "
                             f"({obj.name} has {len(poses)} stable poses)")
        h = _finite(table_height, "World.on_table: table_height")
        p = poses[int(pose_index)]
        T = translation(_finite(x, "World.on_table: x"), _finite(y, "World.on_table: y"), h) @ \
            p.transform_object_to_world
        return cls(T, h, [], int(pose_index), p.probability)

    def add_box(self, size, transform_box_to_world, name: str = "") -> "World":
        """A box of full side lengths ``size`` (3,) [m] centred at its frame."""
        s = np.asarray(size, float)
        if s.shape != (3,) or not np.all(np.isfinite(s)) or np.any(s <= 0):
            raise InputError(f"World.add_box: size={size!r} must be three positive side lengths [m]")
        self.obstacles.append(Obstacle("box", _transform(transform_box_to_world, "World.add_box: pose"), size=s,
                                       name=name or f"box{len(self.obstacles)}"))
        return self

    def add_sphere(self, radius: float, center, name: str = "") -> "World":
        r = as_number(radius, "World.add_sphere: radius", positive=True)
        c = np.asarray(center, float)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise InputError(f"World.add_sphere: center={center!r} must be a point (3,) [m]")
        self.obstacles.append(Obstacle("sphere", translation(*c), radius=r, name=name or f"sphere{len(self.obstacles)}"))
        return self

    def add_mesh(self, mesh, transform_mesh_to_world, name: str = "") -> "World":
        """A triangle mesh obstacle (``trimesh.Trimesh``)."""
        v, f = np.asarray(getattr(mesh, "vertices", None), float), np.asarray(getattr(mesh, "faces", None))
        if v.ndim != 2 or v.shape[1:] != (3,) or f.ndim != 2 or f.shape[1:] != (3,) or len(f) == 0:
            raise InputError(f"World.add_mesh: {mesh!r} is not a triangle mesh (vertices (n, 3), faces (m, 3))")
        self.obstacles.append(Obstacle("mesh", _transform(transform_mesh_to_world, "World.add_mesh: pose"),
                                       vertices=v, faces=f.astype(np.int64), name=name or f"mesh{len(self.obstacles)}"))
        return self

    # -- in the object frame
    @property
    def transform_world_to_object(self) -> np.ndarray:
        return np.linalg.inv(self.transform_object_to_world)

    @property
    def up_in_object_frame(self) -> np.ndarray:
        """The world's +z in the object frame (gravity pulls along minus this)."""
        return self.transform_object_to_world[:3, :3].T @ UP

    def plane_in_object_frame(self) -> tuple[np.ndarray, float] | None:
        """The table as (n, d) in the object frame: free space is n . x >= d
        (n the unit upward normal); None without a table."""
        if self.table_height is None:
            return None
        n = self.up_in_object_frame
        p = self.transform_world_to_object @ np.array([0.0, 0.0, self.table_height, 1.0])
        return n, float(n @ p[:3])

    def collision_geometries(self) -> list[tuple[str, Any, np.ndarray]]:
        """(name, coal geometry, (4, 4) transform of its frame into the object
        frame) of the table (a coal ``Halfspace`` in the object frame) and of
        every obstacle."""
        import coal

        out = []
        plane = self.plane_in_object_frame()
        if plane is not None:
            out.append(("table", coal.Halfspace(plane[0], plane[1]), np.eye(4)))
        Two = self.transform_world_to_object
        for o in self.obstacles:
            out.append((o.name, o.geometry(), Two @ o.transform_obstacle_to_world))
        return out

    # -- JSON
    def to_dict(self) -> dict:
        return {"transform_object_to_world": self.transform_object_to_world.tolist(),
                "table_height": self.table_height, "stable_pose": self.stable_pose,
                "stable_probability": self.stable_probability,
                "obstacles": [o.to_dict() for o in self.obstacles]}

    @classmethod
    def from_dict(cls, d: dict) -> "World":
        try:
            w = cls(np.asarray(d["transform_object_to_world"], float), d.get("table_height"), [],
                    d.get("stable_pose"), d.get("stable_probability"))
            for o in d.get("obstacles", []):
                T = np.asarray(o["transform_obstacle_to_world"], float)
                if o["kind"] == "box":
                    w.add_box(o["size"], T, o.get("name", ""))
                elif o["kind"] == "sphere":
                    w.add_sphere(o["radius"], T[:3, 3], o.get("name", ""))
                elif o["kind"] == "mesh":
                    import trimesh

                    w.add_mesh(trimesh.Trimesh(o["vertices"], o["faces"], process=False), T, o.get("name", ""))
                else:
                    raise InputError(f"World.from_dict: obstacle kind {o['kind']!r} is not box, sphere or mesh")
        except (KeyError, TypeError) as exc:
            raise InputError(f"World.from_dict: not a world description ({type(exc).__name__}: {exc})") from None
        return w
