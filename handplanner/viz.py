"""Visual inspection of grasps in meshcat.

The scene is built in the object frame:

- ``object``: the object's mesh (light blue);
- ``grasps/<rank>``: one subtree per grasp (rank 0 = best), holding
  ``hand`` (the hand's visual geometry, orange links and a grey palm, placed
  at ``transform_hand_to_object`` and posed at ``joint_values``),
  ``contacts`` (red spheres), ``cones`` (translucent green friction cones),
  ``forces`` (yellow arrows: the squeeze's contact forces, drawn outside the
  object ending at their contact and pointing in the direction the finger
  pushes, the largest 0.4 object sizes long) and ``weakest`` (the force part of the weakest wrench direction of QM_BF,
  a purple arrow from the centre of mass). Only the best grasp is visible at
  first; tick the others in the meshcat "Open Controls" tree to step through
  the ranking (:meth:`GraspViewer.select` does it from Python);
- ``world`` (a grasp planned in a scene, :class:`handplanner.World`): the
  table (a grey slab whose top face is the support plane) and the
  obstacles (dark grey), drawn in the object frame (:func:`world_parts`);
- an animation (Open Controls -> Animations -> play) of every grasp's
  approach: the hand in its preshape backed off along its approach
  direction moves in to the grasp pose and closes to the grasp's joint
  values. It is loaded paused, so the page opens on the closed grasps.

Friction cones: a contact force pushes into the object inside the cone of
half-angle atan(mu) around -n. It is drawn as the cone of force vectors that
end at the contact point (apex at the contact, opening outward along +n), so
that it stays visible outside the opaque object.

Example::

    from handplanner import plan, viz
    grasps = plan("champagne_glass", n=5)
    viewer = viz.show(grasps, open=True)     # prints the URL
    viewer.save_html("grasps.html")          # a self-contained static page
    viewer.close()                           # stops the meshcat server
"""

from __future__ import annotations

import math
import os
import webbrowser
from functools import lru_cache
from typing import Sequence

import numpy as np
import pinocchio as pin

from .errors import InputError

#: Colours (0xRRGGBB) of the scene's parts.
COLORS = {
    "object": 0x7FB8F0,   # light blue
    "hand": 0xFF8C1A,     # orange links
    "palm": 0x7A7A7A,     # grey palm / mounts
    "contact": 0xE01010,  # red contact points
    "cone": 0x20C040,     # translucent green friction cones
    "weakest": 0xA020D0,  # purple weakest-direction arrow
    "force": 0xD8D800,    # yellow contact-force arrows
    "table": 0xB0A898,    # a grey table
    "obstacle": 0x505050,  # dark grey obstacles
}
#: The drawn table: a slab this thick [m], at least TABLE_SIDE wide or
#: TABLE_SIDES object sizes.
TABLE_THICKNESS = 0.01
TABLE_SIDE = 0.4
TABLE_SIDES = 6.0
#: Colours of the fingers in :meth:`GraspViewer.show_hand` (thumb first).
FINGER_COLORS = (0xE41A1C, 0x377EB8, 0x4DAF4A, 0xFF7F00, 0x984EA3, 0xA65628)
CONE_OPACITY = 0.45
BACKGROUND = (1.0, 1.0, 1.0)  # white, so that every part's colour stands out


def _meshcat():
    import meshcat
    import meshcat.geometry as g

    return meshcat, g


def _rgb(c: int) -> np.ndarray:
    return np.array([(c >> 16) & 255, (c >> 8) & 255, c & 255], dtype=float)


# ---------------------------------------------------------------- geometry
def _rot_y_to_z() -> np.ndarray:
    """meshcat's cylinders run along y, coal's along z."""
    T = np.eye(4)
    T[:3, :3] = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
    return T


@lru_cache(maxsize=64)
def _mesh_file(path: str, sx: float, sy: float, sz: float):
    import trimesh

    m = trimesh.load(path, force="mesh")
    return np.asarray(m.vertices, dtype=float) * np.array([sx, sy, sz]), np.asarray(m.faces)


def _shape_parts(geom: pin.GeometryObject) -> list[tuple[object, np.ndarray]]:
    """meshcat geometries (with an offset transform in the geometry frame)
    for one Pinocchio geometry object: coal primitives or its mesh file."""
    import coal

    _, g = _meshcat()
    s = geom.geometry
    I = np.eye(4)
    if isinstance(s, coal.Box):
        return [(g.Box((2.0 * np.asarray(s.halfSide)).tolist()), I)]
    if isinstance(s, coal.Sphere):
        return [(g.Sphere(float(s.radius)), I)]
    if isinstance(s, coal.Cylinder):
        return [(g.Cylinder(2.0 * float(s.halfLength), float(s.radius)), _rot_y_to_z())]
    if isinstance(s, coal.Capsule):
        h = float(s.halfLength)
        top, bottom = np.eye(4), np.eye(4)
        top[2, 3], bottom[2, 3] = h, -h
        return [(g.Cylinder(2.0 * h, float(s.radius)), _rot_y_to_z()),
                (g.Sphere(float(s.radius)), top), (g.Sphere(float(s.radius)), bottom)]
    if isinstance(s, coal.Cone):
        return [(g.Cylinder(2.0 * float(s.halfLength), radiusTop=0.0, radiusBottom=float(s.radius)), _rot_y_to_z())]
    path = getattr(geom, "meshPath", "")
    if path and os.path.isfile(path):
        v, f = _mesh_file(path, *map(float, geom.meshScale))
        return [(g.TriangularMeshGeometry(v, f), I)]
    return []  # unsupported shape: not drawn


def cone_mesh(apex: np.ndarray, axis: np.ndarray, half_angle: float, height: float, segments: int = 24):
    """(vertices, faces) of a closed cone: apex, unit axis, half-angle [rad], height [m]."""
    axis = np.asarray(axis, dtype=float)
    axis = axis / np.linalg.norm(axis)
    a = np.array([1.0, 0, 0]) if abs(axis[0]) < 0.9 else np.array([0, 1.0, 0])
    e1 = np.cross(axis, a)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    r = height * math.tan(half_angle)
    t = np.linspace(0.0, 2.0 * math.pi, segments, endpoint=False)
    rim = apex + height * axis + r * (np.cos(t)[:, None] * e1 + np.sin(t)[:, None] * e2)
    verts = np.vstack([apex, rim, apex + height * axis])
    n = segments
    side = [(0, 1 + i, 1 + (i + 1) % n) for i in range(n)]
    cap = [(n + 1, 1 + (i + 1) % n, 1 + i) for i in range(n)]
    return verts, np.array(side + cap)


def arrow_parts(start: np.ndarray, vector: np.ndarray, radius: float):
    """meshcat (geometry, transform) pairs of an arrow (shaft + head)."""
    _, g = _meshcat()
    L = float(np.linalg.norm(vector))
    d = np.asarray(vector, dtype=float) / L
    head = min(0.3 * L, 6.0 * radius)
    shaft = L - head
    # rotation taking meshcat's y axis onto d
    y = np.array([0.0, 1.0, 0.0])
    v = np.cross(y, d)
    c = float(y @ d)
    if np.linalg.norm(v) < 1e-12:
        R = np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    else:
        vx = pin.skew(v)
        R = np.eye(3) + vx + vx @ vx * (1.0 / (1.0 + c))
    T1, T2 = np.eye(4), np.eye(4)
    T1[:3, :3] = T2[:3, :3] = R
    T1[:3, 3] = start + 0.5 * shaft * d
    T2[:3, 3] = start + (shaft + 0.5 * head) * d
    return [(g.Cylinder(shaft, radius), T1), (g.Cylinder(head, radiusTop=0.0, radiusBottom=2.5 * radius), T2)]


def force_arrows(positions: np.ndarray, forces: np.ndarray, longest: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """(start, vector) of each contact force's arrow [m]: it ends at its
    contact, points the way the finger pushes, and the largest force is
    ``longest`` long (the others in proportion; zero forces are skipped)."""
    positions = np.asarray(positions, dtype=float)
    forces = np.asarray(forces, dtype=float)
    if forces.shape != positions.shape:
        raise InputError(f"force_arrows: {len(forces)} forces for {len(positions)} contacts")
    norms = np.linalg.norm(forces, axis=1)
    if not len(norms) or norms.max() <= 0.0:
        return []
    scale = longest / norms.max()
    return [(p - scale * f, scale * f) for p, f, n in zip(positions, forces, norms) if n * scale > 1e-6]


# ---------------------------------------------------------------- the hand
class _HandDrawing:
    """The hand's visual geometry under one meshcat path."""

    def __init__(self, hand, geometry: str = "visual") -> None:
        self.hand = hand
        self.gm = hand.visual_model if geometry == "visual" else hand.collision_model
        self.gdata = self.gm.createData()
        self.data = hand.model.createData()
        self.parts = [_shape_parts(go) for go in self.gm.geometryObjects]
        self.names = [go.name for go in self.gm.geometryObjects]
        # geometry fixed to the root (palm) in grey, everything that moves in orange
        self.is_finger = [hand.model.frames[go.parentFrame].parentJoint != 0 for go in self.gm.geometryObjects]

    def draw(self, node) -> None:
        _, g = _meshcat()
        for name, parts, finger in zip(self.names, self.parts, self.is_finger):
            color = COLORS["hand"] if finger else COLORS["palm"]
            for k, (geom, offset) in enumerate(parts):
                sub = node[name][str(k)]
                sub.set_object(geom, g.MeshLambertMaterial(color=color))
                sub.set_transform(offset)

    def placements(self, q: np.ndarray) -> list[np.ndarray]:
        pin.forwardKinematics(self.hand.model, self.data, q)
        pin.updateGeometryPlacements(self.hand.model, self.data, self.gm, self.gdata, q)
        return [M.homogeneous for M in self.gdata.oMg]

    def pose(self, node, q: np.ndarray) -> None:
        for name, M in zip(self.names, self.placements(q)):
            node[name].set_transform(M)


# ---------------------------------------------------------------- viewer
class GraspViewer:
    """A meshcat scene of an object and its grasps.

    Args:
        vis: an existing ``meshcat.Visualizer``; None starts a meshcat
            server subprocess (stopped by :meth:`close`).
        open: also open the page in a web browser.
    """

    def __init__(self, vis=None, open: bool = False) -> None:
        meshcat, _ = _meshcat()
        self._owns_server = vis is None
        self.vis = vis if vis is not None else meshcat.Visualizer()
        self.grasps: list = []
        self._hands: dict[str, _HandDrawing] = {}
        if open:
            webbrowser.open(self.url())

    # -- life cycle
    def url(self) -> str:
        return self.vis.url()

    def close(self) -> None:
        """Stop the meshcat server subprocess (if this viewer started it)."""
        proc = getattr(self.vis.window, "server_proc", None)
        if self._owns_server and proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        try:
            self.vis.window.zmq_socket.close(linger=0)
        except Exception:
            pass

    def __enter__(self) -> "GraspViewer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def static_html(self) -> str:
        """The scene as one self-contained HTML page (opens offline), titled
        with the object, the hand and the grasps' QM_BF."""
        import html as _html

        page = self.vis.static_html()
        title = _html.escape(self.title())
        page = page.replace("<title>MeshCat</title>", f"<title>{title}</title>", 1)
        caption = (
            '<div id="handplanner-caption" style="position:absolute;left:8px;top:6px;'
            'font:13px sans-serif;color:#333;background:rgba(255,255,255,0.7);padding:2px 6px;'
            f'pointer-events:none">{title}</div>'
        )
        return page.replace('<div id="meshcat-pane">', caption + '<div id="meshcat-pane">', 1)

    def title(self) -> str:
        obj = getattr(self, "object", None)
        if obj is None and getattr(self, "hand", None) is not None:
            h = self.hand
            return (f"handplanner: hand {h.name}: " + ", ".join(f.name for f in h.fingers)
                    + f" (thumb {h.thumb}); approach {np.round(h.approach, 3).tolist()}")
        parts = [f"handplanner: {getattr(obj, 'name', 'scene')}"]
        if self.grasps:
            hand = self.grasps[0][2].name
            q = ", ".join(f"{g.quality:.4f}" for _, g, _ in self.grasps[:5])
            more = ", ..." if len(self.grasps) > 5 else ""
            parts.append(f"with {hand}: {len(self.grasps)} grasps, QM_BF {q}{more}")
        return " ".join(parts)

    def save_html(self, path: str | os.PathLike) -> str:
        html = self.static_html()
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(html)
        return str(path)

    # -- scene
    def clear(self) -> None:
        self.vis.delete()
        self.grasps = []

    def _setup_view(self, center: np.ndarray, size: float) -> None:
        v = self.vis
        v["/Background"].set_property("top_color", list(BACKGROUND))
        v["/Background"].set_property("bottom_color", list(BACKGROUND))
        v["/Grid"].set_property("visible", False)
        v["/Axes"].set_property("visible", False)
        # the scene (object frame) is shifted so that the centre of mass sits at
        # the origin, where meshcat's orbit controls look
        T = np.eye(4)
        T[:3, 3] = -np.asarray(center, dtype=float)
        v.set_transform(T)
        # camera position in the three.js (y-up) frame of "rotated"
        d = 1.5 * size
        v["/Cameras/default/rotated/<object>"].set_property("position", [0.8 * d, 0.45 * d, 0.8 * d])

    def show_object(self, obj, title: str | None = None) -> None:
        """Draw the object's mesh (object frame) and aim the camera at it."""
        _, g = _meshcat()
        self.object = obj
        mesh = obj.mesh
        self.vis["object"].set_object(
            g.TriangularMeshGeometry(np.asarray(mesh.vertices), np.asarray(mesh.faces)),
            g.MeshLambertMaterial(color=COLORS["object"]),
        )
        self._size = float(np.max(mesh.extents))
        self._setup_view(np.asarray(obj.center_of_mass, dtype=float), self._size)

    def show_world(self, world) -> None:
        """Draw a :class:`handplanner.World`'s table and obstacles under
        ``world`` (object frame, :func:`world_parts`)."""
        _, g = _meshcat()
        for name, shape, T in world_parts(world, getattr(self, "_size", 0.1)):
            kind = shape["kind"]
            if kind == "box":
                geom = g.Box(list(shape["size"]))
            elif kind == "sphere":
                geom = g.Sphere(float(shape["radius"]))
            else:
                geom = g.TriangularMeshGeometry(np.asarray(shape["vertices"]), np.asarray(shape["faces"]))
            color = COLORS["table"] if name == "table" else COLORS["obstacle"]
            self.vis["world"][name].set_object(geom, g.MeshLambertMaterial(color=color))
            self.vis["world"][name].set_transform(T)
        self.world = world

    def _hand(self, hand) -> _HandDrawing:
        if hand.name not in self._hands:
            self._hands[hand.name] = _HandDrawing(hand)
        return self._hands[hand.name]

    def add_grasp(self, grasp, hand, rank: int, ows=None, visible: bool = True) -> None:
        """Draw one grasp under ``grasps/<rank>``."""
        _, g = _meshcat()
        size = getattr(self, "_size", 0.1)
        node = self.vis["grasps"][str(rank)]
        drawing = self._hand(hand)
        hnode = node["hand"]
        drawing.draw(hnode)
        q = hand.configuration(grasp.joint_values)
        drawing.pose(hnode, q)
        hnode.set_transform(grasp.transform_hand_to_object.homogeneous)
        c = grasp.contacts
        r = max(0.003, 0.035 * size)
        for i, (p, n) in enumerate(zip(c.positions, c.normals)):
            T = np.eye(4)
            T[:3, 3] = p
            node["contacts"][str(i)].set_object(g.Sphere(r), g.MeshLambertMaterial(color=COLORS["contact"]))
            node["contacts"][str(i)].set_transform(T)
            v, f = cone_mesh(p, n, math.atan(c.mu), 0.25 * size)
            node["cones"][str(i)].set_object(
                g.TriangularMeshGeometry(v, f),
                g.MeshLambertMaterial(color=COLORS["cone"], transparent=True, opacity=CONE_OPACITY),
            )
        forces = getattr(grasp, "contact_forces", None)
        if forces is not None:
            for i, (start, vec) in enumerate(force_arrows(c.positions, forces, 0.4 * size)):
                for k, (geom, T) in enumerate(arrow_parts(start, vec, 0.008 * size)):
                    node["forces"][str(i)][str(k)].set_object(geom, g.MeshLambertMaterial(color=COLORS["force"]))
                    node["forces"][str(i)][str(k)].set_transform(T)
        if ows is not None:
            from .quality import qm_bf

            res = qm_bf(c, ows, tol=1e-4)
            u = np.asarray(res.direction, dtype=float)[:3]
            if np.linalg.norm(u) > 1e-9:
                vec = 0.6 * size * u / np.linalg.norm(u)
                for k, (geom, T) in enumerate(arrow_parts(np.asarray(ows.reference, dtype=float), vec, 0.006 * size)):
                    node["weakest"][str(k)].set_object(geom, g.MeshLambertMaterial(color=COLORS["weakest"]))
                    node["weakest"][str(k)].set_transform(T)
        node.set_property("visible", bool(visible))
        self.grasps.append((rank, grasp, hand))

    def show_hand(self, hand, preshape: str | None = None) -> None:
        """Draw a hand's description (what :mod:`handplanner.describe`
        generates) in its root frame at a preshape's start (default the
        first): every finger's collision geometry in a colour of its own
        (FINGER_COLORS; the palm grey), each fingertip's contact sphere
        (translucent) and the approach direction as an arrow that ends at
        the fingertips' centroid (it starts on the palm's side)."""
        _, g = _meshcat()

        ps = hand.preshape(preshape or hand.preshapes[0])
        q = ps.q()
        self.hand = hand
        gm = hand.collision_model
        data, gdata = hand.model.createData(), gm.createData()
        pin.forwardKinematics(hand.model, data, q)
        pin.updateGeometryPlacements(hand.model, data, gm, gdata, q)
        finger_of, _, _ = hand.finger_geometries
        for i, go in enumerate(gm.geometryObjects):
            color = COLORS["palm"] if finger_of[i] < 0 else FINGER_COLORS[finger_of[i] % len(FINGER_COLORS)]
            for k, (geom, offset) in enumerate(_shape_parts(go)):
                node = self.vis["hand"]["links"][go.name][str(k)]
                node.set_object(geom, g.MeshLambertMaterial(color=color))
                node.set_transform(gdata.oMg[i].homogeneous @ offset)
        tips = hand.fingertip_positions(q)
        for k, (f, c) in enumerate(zip(hand.fingers, tips)):
            T = np.eye(4)
            T[:3, 3] = c
            node = self.vis["hand"]["tips"][f.name]
            node.set_object(g.Sphere(1.05 * f.tip_radius), g.MeshLambertMaterial(
                color=FINGER_COLORS[k % len(FINGER_COLORS)], transparent=True, opacity=0.5))
            node.set_transform(T)
        size = float(np.max(np.ptp(np.vstack([tips, [np.zeros(3)]]), axis=0)))
        centre = tips.mean(axis=0)
        for k, (geom, T) in enumerate(arrow_parts(centre - 0.6 * size * hand.approach, 0.6 * size * hand.approach,
                                                  0.01 * size)):
            self.vis["hand"]["approach"][str(k)].set_object(geom, g.MeshLambertMaterial(color=COLORS["weakest"]))
            self.vis["hand"]["approach"][str(k)].set_transform(T)
        self._size = size
        self._setup_view(0.5 * centre, size)

    def select(self, rank: int) -> None:
        """Show only grasp ``rank``."""
        for r, _, _ in self.grasps:
            self.vis["grasps"][str(r)].set_property("visible", r == rank)

    def animate_approach(self, back_off: float | None = None, seconds: float = 2.0, fps: int = 30,
                         play: bool = False) -> None:
        """A meshcat animation of every drawn grasp: the preshape backed off
        along the hand's approach direction, moving in, then closing."""
        meshcat, _ = _meshcat()
        from meshcat.animation import Animation

        size = getattr(self, "_size", 0.1)
        back = 0.6 * size if back_off is None else float(back_off)
        anim = Animation(default_framerate=fps)
        n = max(int(seconds * fps), 2)
        half = n // 2
        for rank, grasp, hand in self.grasps:
            drawing = self._hand(hand)
            q1 = hand.configuration(grasp.joint_values)
            try:
                q0 = hand.preshape(grasp.preshape).q()
            except Exception:
                q0 = hand.neutral()
            T1 = grasp.transform_hand_to_object.homogeneous
            approach = T1[:3, :3] @ np.asarray(hand.approach, dtype=float)
            for k in range(n + 1):
                if k <= half:
                    s = k / half
                    q = q0
                else:
                    s = 1.0
                    q = q0 + (q1 - q0) * (k - half) / (n - half)
                T = T1.copy()
                T[:3, 3] = T1[:3, 3] - (1.0 - s) * back * approach
                with anim.at_frame(self.vis, k) as frame:
                    hnode = frame["grasps"][str(rank)]["hand"]
                    hnode.set_transform(T)
                    for name, M in zip(drawing.names, drawing.placements(q)):
                        hnode[name].set_transform(M)
        self.vis.set_animation(anim, play=play, repetitions=1)


def world_parts(world, size: float = 0.1) -> list[tuple[str, dict, np.ndarray]]:
    """What the viewer draws of a :class:`handplanner.World`, in the object
    frame: (name, shape, (4, 4) transform of the shape's frame into the
    object frame) for the table (``"table"``: a box TABLE_THICKNESS thick,
    max(TABLE_SIDE, TABLE_SIDES * size) wide, its top face on the support
    plane, centred under the object) and every obstacle (its own name; a
    "box" with ``size``, a "sphere" with ``radius``, a "mesh" with
    ``vertices`` and ``faces``)."""
    T_wo = world.transform_world_to_object
    out = []
    if world.table_height is not None:
        side = max(TABLE_SIDE, TABLE_SIDES * float(size))
        centre = np.eye(4)
        centre[:3, 3] = (*world.transform_object_to_world[:2, 3], world.table_height - 0.5 * TABLE_THICKNESS)
        out.append(("table", {"kind": "box", "size": (side, side, TABLE_THICKNESS)}, T_wo @ centre))
    for o in world.obstacles:
        shape = {"kind": o.kind}
        if o.kind == "box":
            shape["size"] = tuple(float(v) for v in o.size)
        elif o.kind == "sphere":
            shape["radius"] = float(o.radius)
        else:
            shape["vertices"], shape["faces"] = o.vertices, o.faces
        out.append((o.name, shape, T_wo @ o.transform_obstacle_to_world))
    return out


def show(grasps: Sequence, obj=None, hand=None, vis=None, open: bool = False, ows=None, weakest: bool = True,
         animate: bool = True, viewer: GraspViewer | None = None, world=None) -> GraspViewer:
    """Show an object with one or many grasps (best first) in meshcat.

    Args:
        grasps: a :class:`handplanner.Grasp` or a list of them (e.g. what
            :func:`handplanner.plan` returns).
        obj: the :class:`GraspObject` (default: reloaded from the grasp's
            object path/name and scale).
        hand: the :class:`Hand` (default: loaded by the grasp's hand name).
        vis: an existing ``meshcat.Visualizer`` (default: start a server).
        open: open the page in a browser.
        ows: OWS for the weakest wrench direction (default: the planner's,
            mu 0.5 with gravity) when ``weakest``.
        animate: add the approach animation (loaded paused).
        world: the :class:`handplanner.World` the grasps were planned in
            (default: the ``world`` of a :class:`handplanner.PlanResult`
            given as ``grasps``; none in free space): its table and
            obstacles are drawn.
    """
    from .hand import Hand
    from .objects import GraspObject

    if hasattr(grasps, "joint_values"):
        grasps = [grasps]
    if world is None:
        world = getattr(grasps, "world", None)
    grasps = list(grasps)
    if obj is None:
        if not grasps:
            raise InputError("viz.show: no grasps and no object given")
        g0 = grasps[0]
        obj = GraspObject.load(g0.object_path or g0.object_name, scale=g0.object_scale)
    if hand is None and grasps:
        hand = Hand.load(grasps[0].hand_name)
    elif isinstance(hand, str):
        hand = Hand.load(hand)
    if weakest and ows is None and grasps:
        from .ows import ObjectWrenchSpace

        ows = ObjectWrenchSpace.from_mesh(obj, mu=0.5, mass=obj.mass)
    v = viewer if viewer is not None else GraspViewer(vis=vis, open=open)
    try:
        v.clear()
        v.show_object(obj)
        if world is not None:
            v.show_world(world)
        for rank, grasp in enumerate(grasps):
            v.add_grasp(grasp, hand, rank, ows=ows if weakest else None, visible=rank == 0)
        if animate and grasps:
            v.animate_approach()
    except BaseException:
        if viewer is None:
            v.close()
        raise
    return v


def load_grasps_file(path: str | os.PathLike):
    """(object, hand, grasps) of a JSON file written by ``handplanner plan --out``."""
    from .grasp import Grasp
    from .hand import Hand
    from .objects import GraspObject

    doc = _read_grasps_json(path)
    try:
        o = doc["object"]
        grasps = [Grasp.from_dict(d) for d in doc["grasps"]]
        obj = GraspObject.load(o.get("path") or o["name"], scale=float(o.get("scale", 1.0)))
        if "hand_ref" in doc:  # the hand as planned with (also a bare URDF's), its files checked
            from .hand_ref import HandRef

            hand = Hand.from_ref(HandRef.from_dict(doc["hand_ref"]))
        else:
            hand = Hand.load(doc["hand"])
    except (KeyError, TypeError) as exc:
        raise InputError(f"{path}: not a grasps JSON file written by 'handplanner plan --out' (missing {exc})") from None
    return obj, hand, grasps


def load_world(path: str | os.PathLike):
    """The :class:`handplanner.World` of a grasps JSON file written by
    ``handplanner plan --on-table --out`` (its ``world``), or None (planned
    in free space)."""
    from .world import World

    doc = _read_grasps_json(path)
    return None if not isinstance(doc, dict) or doc.get("world") is None else World.from_dict(doc["world"])


def _read_grasps_json(path: str | os.PathLike):
    """The parsed JSON of a grasps file, with clear errors for a missing or broken file."""
    import json

    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: not a grasps JSON file ({exc})") from None


def find_chromium() -> str | None:
    """Path of a Chromium/Chrome binary ($CHROMIUM, then the usual names)."""
    import shutil

    for p in (os.environ.get("CHROMIUM"), "/usr/bin/chromium", shutil.which("chromium"),
              shutil.which("chromium-browser"), shutil.which("google-chrome")):
        if p and os.path.exists(p):
            return p
    return None


def screenshot(url: str, out: str | os.PathLike, size: tuple[int, int] = (800, 600), timeout: float = 120.0,
               chromium: str | None = None) -> str:
    """PNG screenshot of a meshcat page (live URL or file:// of a static page)
    with headless Chromium (software WebGL); the browser is always stopped."""
    import signal
    import subprocess
    import tempfile

    exe = chromium or find_chromium()
    if exe is None:
        raise InputError("screenshot: no Chromium found (apt-get install chromium, or set $CHROMIUM)")
    out = os.path.abspath(os.fspath(out))
    with tempfile.TemporaryDirectory(prefix="handplanner-chromium-") as profile:
        args = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
                "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run",
                "--disable-dev-shm-usage", f"--user-data-dir={profile}", f"--screenshot={out}",
                f"--window-size={int(size[0])},{int(size[1])}", "--virtual-time-budget=10000", url]
        proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
        try:
            _, err = proc.communicate(timeout=timeout)
        finally:
            try:  # the browser's helper processes share its session
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait()
    if not os.path.isfile(out):
        raise InputError(f"screenshot: Chromium wrote no {out} (exit {proc.returncode}): {err.decode()[-500:]}")
    return out


def replay_html(result, grasp, obj, hand, path) -> str:
    """Write a self-contained meshcat page of a recorded simulation
    (:func:`handplanner.simulate.simulate` with ``record=True``): the object (light blue) moving, the
    hand (orange) closing and squeezing, the hand-object contact forces as
    yellow bars (pointing along the force on the object, the largest 0.4
    object sizes long), then each of the 6 pushes in turn (+x, -x, +y, -y,
    +z, -z, 2 s each, from the state after the squeeze). Play it under Open
    Controls -> Animations."""
    from meshcat.animation import Animation

    if not result.trajectory or not result.trajectory.get("frames"):
        raise InputError("replay_html: the result has no trajectory: simulate with record=True")
    frames = result.trajectory["frames"]
    _, g = _meshcat()
    viewer = GraspViewer()
    try:
        viewer.show_object(obj)
        viewer.add_grasp(grasp, hand, 0)
        drawing = viewer._hand(hand)
        size = float(np.max(obj.mesh.extents))
        fmax = max((float(np.linalg.norm(f)) for fr in frames for _, f in fr[4]), default=1.0) or 1.0
        slots = max((len(fr[4]) for fr in frames), default=0)
        bar = g.Cylinder(height=1.0, radius=0.006 * size)
        for i in range(slots):
            viewer.vis["simforces"][str(i)].set_object(bar, g.MeshLambertMaterial(color=COLORS["force"]))
            viewer.vis["simforces"][str(i)].set_transform(_bar(np.zeros(3), np.zeros(3))[0])
        fps = int(round(1.0 / result.trajectory["interval"]))  # one key frame per record
        anim = Animation(default_framerate=fps)
        for t, qd, p, R, forces in frames:
            # the simulator's soft limits let a joint overshoot a little: drawn at its limit
            q = hand.configuration({j: min(max(v, hand.lower[j]), hand.upper[j]) for j, v in qd.items()})
            with anim.at_frame(viewer.vis, int(round(t * fps))) as frame:
                M = np.eye(4)
                M[:3, :3], M[:3, 3] = R, p
                frame["object"].set_transform(M)
                hnode = frame["grasps"]["0"]["hand"]
                for name, P in zip(drawing.names, drawing.placements(q)):
                    hnode[name].set_transform(P)
                for i in range(slots):
                    # meshcat animates position, orientation and scale, not a
                    # matrix: the bar's length is its y scale
                    if i < len(forces):
                        pos, f = forces[i]
                        v = 0.4 * size * f / fmax  # a bar ending at the contact, pointing as it pushes
                        M, scale = _bar(pos - v, v)
                    else:
                        M, scale = _bar(np.zeros(3), np.zeros(3))
                    frame["simforces"][str(i)].set_transform(M)
                    frame["simforces"][str(i)].set_property("scale", "vector3", scale)
        for part in ("contacts", "cones", "forces"):
            viewer.vis["grasps"]["0"][part].set_property("visible", False)
        viewer.vis.set_animation(anim, play=False, repetitions=1)
        return viewer.save_html(path)
    finally:
        viewer.close()


def _bar(start: np.ndarray, vector: np.ndarray) -> tuple[np.ndarray, list[float]]:
    """Rigid transform and scale of meshcat's unit cylinder (along y,
    centred) onto the bar from ``start`` along ``vector`` (a vanishing bar
    for a zero vector)."""
    L = float(np.linalg.norm(vector))
    M = np.eye(4)
    if L < 1e-9:
        M[:3, 3] = start
        return M, [1e-6, 1e-6, 1e-6]
    y = np.asarray(vector, float) / L
    a = np.array([1.0, 0, 0]) if abs(y[0]) < 0.9 else np.array([0, 0, 1.0])
    x = np.cross(y, a)
    x /= np.linalg.norm(x)
    z = np.cross(x, y)
    M[:3, :3] = np.column_stack([x, y, z])
    M[:3, 3] = np.asarray(start, float) + 0.5 * np.asarray(vector, float)
    return M, [1.0, L, 1.0]
