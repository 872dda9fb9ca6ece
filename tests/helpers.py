"""Independent checks and synthetic hands shared by the tests.

- :func:`recheck` and :func:`recheck_execution`: a returned grasp's validity
  and execution, recomputed with trimesh, Pinocchio (finite differences)
  and qhull, independently of the planner's code;
- ``urdf_*``: URDF text of synthetic hands (links, joints, fingers), for
  the description generator's and the planner's tests.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
import trimesh
from scipy.spatial import ConvexHull, QhullError

from handplanner import GraspObject, Hand
from handplanner.execution import (MIN_NORMAL_FORCE, MIN_NORMAL_SHARE, MIN_STIFFNESS_SHARE, SQUEEZE_DEPTH,
                                   SQUEEZE_FRICTION)
from handplanner.grasp import Grasp


# ------------------------------------------------------------ checks of grasps
def geometry_surface_points(geometry_object, placement: pin.SE3, n: int = 200) -> np.ndarray:
    """Points on a collision geometry's surface, in the hand's root frame."""
    import coal

    g = geometry_object.geometry
    rng = np.random.default_rng(0)
    if isinstance(g, coal.Sphere):
        d = rng.normal(size=(n, 3))
        pts = g.radius * d / np.linalg.norm(d, axis=1, keepdims=True)
    elif isinstance(g, (coal.Cylinder, coal.Capsule)):
        th = rng.uniform(0, 2 * np.pi, n)
        z = rng.uniform(-g.halfLength, g.halfLength, n)
        pts = np.stack([g.radius * np.cos(th), g.radius * np.sin(th), z], axis=1)
    elif isinstance(g, coal.Box):
        h = np.asarray(g.halfSide)
        pts = rng.uniform(-h, h, size=(n, 3))
        axis = rng.integers(3, size=n)
        pts[np.arange(n), axis] = np.sign(rng.normal(size=n)) * h[axis]
    else:  # a mesh: its vertices
        pts = np.array([g.getVertex(i) for i in range(g.num_vertices)]) if hasattr(g, "getVertex") else np.zeros((0, 3))
        if len(pts) == 0 and hasattr(g, "vertices"):
            pts = np.asarray(g.vertices())
        pts = pts * np.asarray(geometry_object.meshScale)
    return pts @ placement.rotation.T + placement.translation


def recheck(grasp: Grasp, hand: Hand, obj: GraspObject):
    """Validity of a returned grasp, by trimesh, Pinocchio and qhull."""
    q = hand.configuration(grasp.joint_values)
    T = grasp.transform_hand_to_object
    mesh = obj.mesh
    # joints within limits
    for j, v in grasp.joint_values.items():
        assert hand.lower[j] - 1e-9 <= v <= hand.upper[j] + 1e-9
    # no self-collision (Pinocchio's own collision pass)
    gm = hand.collision_model
    gd = pin.GeometryData(gm)
    pin.updateGeometryPlacements(hand.model, hand.data, gm, gd, q)
    assert not hand.self_collision(q)
    # no hand link deeper than 1 mm in the object (trimesh signed distance: > 0
    # inside), in one query for the points inside the object's bounding box
    # (a point outside it is outside the object)
    pts = [geometry_surface_points(go, gd.oMg[i]) for i, go in enumerate(gm.geometryObjects)]
    owner = np.concatenate([np.full(len(p), i) for i, p in enumerate(pts)])
    pts = np.concatenate(pts) @ T.rotation.T + T.translation
    near = np.all((pts > mesh.bounds[0]) & (pts < mesh.bounds[1]), axis=1)
    depth = np.full(len(pts), -np.inf)
    if near.any():
        depth[near] = trimesh.proximity.signed_distance(mesh, pts[near])
    worst = int(np.argmax(depth))
    assert depth[worst] <= 1e-3 + 1e-6, (f"{gm.geometryObjects[owner[worst]].name} penetrates by "
                                         f"{depth[worst] * 1e3:.2f} mm")
    # every contact within 1 mm of the surface, at a touching fingertip
    c = grasp.contacts
    _, dist, _ = trimesh.proximity.closest_point(mesh, c.positions)
    assert dist.max() <= 1e-3
    tips = hand.fingertip_positions(q, T)
    names = [f.name for f in hand.fingers]
    for label, p in zip(c.labels, c.positions):
        if label not in names:
            assert label in hand.geometry_links  # a phalanx or palm contact (power grasps)
            continue
        f = hand.fingers[names.index(label)]
        assert abs(np.linalg.norm(tips[names.index(label)] - p) - f.tip_radius) <= 1.2e-3
    # every fingertip contact's normal is the physical one: from the contact to the sphere's centre
    for label, p, n in zip(c.labels, c.positions, c.normals):
        if label in names:
            u = tips[names.index(label)] - p
            angle = np.degrees(np.arccos(np.clip(n @ u / np.linalg.norm(u), -1.0, 1.0)))
            assert angle <= 1.0, f"{label}: normal {angle:.2f} deg off the direction to the tip centre"
    # a precision grasp touches with its contacts' fingertip spheres only:
    # every other geometry at least 0.5 mm from the surface (dense surface
    # samples overestimate a geometry's distance, never underestimate it)
    if hand.preshape(grasp.preshape).kind == "precision":
        geom_finger, geom_tip, _ = hand.finger_geometries
        links = np.asarray(hand.geometry_links)
        # the contacts' geometries: a fingertip sphere, or the link carrying
        # it when that touched (with its sphere: one rigid fingertip)
        on_link = [l for l in c.labels if l not in names]
        fingers = {names.index(l) for l in c.labels if l in names}
        fingers |= {int(geom_finger[i]) for i in np.flatnonzero(np.isin(links, on_link))}
        contact_geometry = (np.isin(geom_finger, list(fingers)) & geom_tip) | np.isin(links, on_link)
        for i, go in enumerate(gm.geometryObjects):
            if contact_geometry[i]:
                continue
            sample = geometry_surface_points(go, gd.oMg[i], n=3000) @ T.rotation.T + T.translation
            sample = sample[np.all((sample > mesh.bounds[0] - 2e-3) & (sample < mesh.bounds[1] + 2e-3), axis=1)]
            if len(sample):
                gap = -trimesh.proximity.signed_distance(mesh, sample).max()
                assert gap >= 5e-4, f"{go.name} is {gap * 1e3:.2f} mm from the object"
    recheck_execution(grasp, hand, obj)
    # force closure: the origin strictly inside the hull of 32-edge cone wrenches
    # (an inner approximation of the L1 GWS, so this is sufficient)
    wrenches = []
    r = obj.center_of_mass
    # torques in units of the contacts' spread: a linear map of wrench space,
    # which keeps the origin inside or outside, and keeps qhull well scaled
    # (raw N m beside N gave a topology error on a long bar)
    L = float(np.max(np.linalg.norm(c.positions - r, axis=1)))
    for p, n in zip(c.positions, c.normals):
        a = -n
        e1 = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(a, e1)
        al = np.arctan(c.mu)
        for th in np.linspace(0, 2 * np.pi, 32, endpoint=False):
            f = np.cos(al) * a + np.sin(al) * (np.cos(th) * e1 + np.sin(th) * e2)
            wrenches.append(np.concatenate([f, np.cross(p - r, f) / L]))
    wrenches = np.array(wrenches)
    margin = 0.0
    try:
        hull = ConvexHull(wrenches)
    except QhullError:
        # input qhull's exact arithmetic cannot resolve (three of four
        # fingertips along a cylinder's side line, their normals parallel):
        # the wrenches must span the 6-D space (contacts in a subspace are
        # never force closure), and then qhull's joggle (QJ, which perturbs
        # the input by up to about 1e-7 here) gives a simplicial hull of
        # nearly the same body, the origin inside it by more than the joggle
        assert np.linalg.matrix_rank(wrenches, tol=1e-9) == 6
        hull = ConvexHull(wrenches, qhull_options="QJ")
        margin = 1e-5
    assert np.min(-hull.equations[:, -1]) > margin


def recheck_execution(grasp: Grasp, hand: Hand, obj: GraspObject):
    """Pregrasp, squeeze, contact forces and joint torques, checked with
    numpy and finite differences of Pinocchio's forward kinematics."""
    c, T, mesh = grasp.contacts, grasp.transform_hand_to_object, obj.mesh
    f = np.asarray(grasp.contact_forces)
    assert f.shape == (len(c), 3)
    # the squeeze forces are balanced, inside SQUEEZE_FRICTION of their
    # friction cones, every contact loaded, none above the hand's force limit
    r = c.positions - obj.center_of_mass
    assert np.abs(f.sum(axis=0)).max() <= 1e-4 * max(1.0, np.abs(f).max())
    assert np.abs(np.cross(r, f).sum(axis=0)).max() <= 1e-4 * max(1.0, np.abs(f).max())
    fn = -np.einsum("ij,ij->i", f, c.normals)
    ft = np.linalg.norm(f + fn[:, None] * c.normals, axis=1)
    assert grasp.forces["min_normal_force"] == pytest.approx(max(MIN_NORMAL_FORCE, MIN_NORMAL_SHARE * hand.squeeze_force))
    assert np.all(fn >= grasp.forces["min_normal_force"] - 1e-4)
    assert np.all(ft <= SQUEEZE_FRICTION * c.mu * fn + 1e-4)
    assert np.linalg.norm(f, axis=1).max() <= hand.max_finger_force + 1e-4
    assert grasp.forces["max_force"] <= hand.max_finger_force + 1e-6
    # joint torques tau = sum_i J_i^T f_i, J_i by central differences of each
    # contact point carried by its link
    q = hand.configuration(grasp.joint_values)
    names = [fg.name for fg in hand.fingers]
    tau = np.zeros(len(hand.joint_names))
    J = np.zeros((len(c), 3, len(hand.joint_names)))  # contact point motion per joint [m/rad]
    for i, (p, label, fi) in enumerate(zip(c.positions, c.labels, f)):
        frame = hand.fingers[names.index(label)].tip_frame if label in names else label
        local = hand.frame_placement(q, frame).actInv(T.actInv(p))
        for k, j in enumerate(hand.joint_names):
            dq = np.zeros(hand.nq)
            dq[hand.joint_index(j)] = 1e-6
            J[i, :, k] = (T.act(hand.frame_placement(q + dq, frame).act(local))
                          - T.act(hand.frame_placement(q - dq, frame).act(local))) / 2e-6
            tau[k] += J[i, :, k] @ fi
    got = np.array([grasp.joint_torques[j] for j in hand.joint_names])
    np.testing.assert_allclose(got, tau, atol=1e-5 * max(1.0, np.abs(tau).max()))
    assert np.all(np.abs(got) <= np.array([hand.torque_limits[j] for j in hand.joint_names]) + 1e-6)
    # the squeeze is preloaded to the hand's squeeze_force unless a torque
    # limit or a joint limit stops it first (or the least forces exceed it)
    largest = np.linalg.norm(f, axis=1).max()
    assert grasp.forces["squeeze_force"] == pytest.approx(largest, rel=1e-9)
    if largest < hand.squeeze_force * (1 - 1e-6):
        lim = np.array([hand.torque_limits[j] for j in hand.joint_names])
        at_torque = np.isclose(np.abs(got), lim, rtol=1e-6)
        at_joint = [min(abs(grasp.squeeze[j] - hand.upper[j]), abs(grasp.squeeze[j] - hand.lower[j])) < 1e-7
                    for j in hand.joint_names]
        assert at_torque.any() or any(at_joint), (largest, hand.squeeze_force)
    # the squeeze's stiffness: each contact i asks for the share
    # clip(max(d_i / SQUEEZE_DEPTH, |f_i| / max |f|), MIN_STIFFNESS_SHARE, 1)
    # of the hand's K (d_i its depth -n_i . J_i K^-1 tau), each joint takes
    # the largest share of the contacts it moves, or what keeps its target
    # within its limits
    K = np.array([hand.joint_stiffness[j] for j in hand.joint_names])
    depth = -np.einsum("ij,ijk,k->i", c.normals, J, got / K)
    fn_all = np.linalg.norm(f, axis=1)
    ask = np.clip(np.maximum(depth / SQUEEZE_DEPTH, fn_all / fn_all.max()), MIN_STIFFNESS_SHARE, 1.0)
    K_grasp = np.array([grasp.joint_stiffness[j] for j in hand.joint_names])
    for k, j in enumerate(hand.joint_names):
        v, t = grasp.joint_values[j], got[k]
        moved = [ask[i] for i in range(len(c)) if np.linalg.norm(J[i, :, k]) > 1e-6]
        room = (hand.upper[j] - v) if t > 0 else (v - hand.lower[j])
        if abs(t) < 1e-9 or room <= 1e-6 or not moved:
            assert K_grasp[k] == pytest.approx(K[k], rel=1e-9), j
        else:
            share = max(max(moved), min(abs(t) / (K[k] * room), 1.0))
            assert K_grasp[k] == pytest.approx(share * K[k], rel=1e-5, abs=1e-6), (j, moved)
    # the squeeze's least depth: how far a target lies past its contact at that stiffness
    if "squeeze_depth" in grasp.qualities:
        assert grasp.qualities["squeeze_depth"] == pytest.approx(
            np.min(-np.einsum("ij,ijk,k->i", c.normals, J, got / K_grasp)), abs=1e-6)
    # squeeze = grasp + tau / K, within the joint limits, except for a joint
    # at a limit whose torque pushes into its stop (its target lies beyond)
    for j in hand.joint_names:
        v, t = grasp.joint_values[j], grasp.joint_torques[j]
        assert grasp.squeeze[j] == pytest.approx(v + t / grasp.joint_stiffness[j], abs=1e-9)
        if not ((v >= hand.upper[j] - 1e-6 and t > 0) or (v <= hand.lower[j] + 1e-6 and t < 0)):
            assert hand.lower[j] - 1e-9 <= grasp.squeeze[j] <= hand.upper[j] + 1e-9
        assert hand.lower[j] - 1e-9 <= grasp.pregrasp[j] <= hand.upper[j] + 1e-9
    # the pregrasp is open: no hand geometry inside the object
    qp = hand.configuration(grasp.pregrasp)
    gm = hand.collision_model
    gd = pin.GeometryData(gm)
    pin.updateGeometryPlacements(hand.model, hand.data, gm, gd, qp)
    pts = np.concatenate([geometry_surface_points(go, gd.oMg[i]) for i, go in enumerate(gm.geometryObjects)])
    pts = pts @ T.rotation.T + T.translation
    pts = pts[np.all((pts > mesh.bounds[0]) & (pts < mesh.bounds[1]), axis=1)]
    if len(pts):
        assert trimesh.proximity.signed_distance(mesh, pts).max() < 0.0, "the pregrasp touches the object"


# ------------------------------------------------------------ synthetic URDFs
def urdf_geometry(g) -> str:
    kind = g[0]
    if kind == "sphere":
        return f'<sphere radius="{g[1]}"/>'
    if kind == "cylinder":
        return f'<cylinder radius="{g[1]}" length="{g[2]}"/>'
    if kind == "box":
        return f'<box size="{g[1]} {g[2]} {g[3]}"/>'
    if kind == "mesh":
        return f'<mesh filename="{g[1]}"/>'
    raise ValueError(kind)


def urdf_link(name: str, geometry=None, xyz=(0.0, 0.0, 0.0)) -> str:
    if geometry is None:
        return f'<link name="{name}"/>'
    x = " ".join(str(v) for v in xyz)
    return (f'<link name="{name}"><collision><origin xyz="{x}" rpy="0 0 0"/><geometry>{urdf_geometry(geometry)}'
            f'</geometry></collision></link>')


def urdf_joint(name, kind, parent, child, xyz=(0, 0, 0), rpy=(0, 0, 0), axis=(0, 1, 0), limits=(-0.2, 1.5), mimic=None):
    x, r, a = (" ".join(str(v) for v in t) for t in (xyz, rpy, axis))
    out = f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/><origin xyz="{x}" rpy="{r}"/>'
    if kind != "fixed":
        out += f'<axis xyz="{a}"/>'
        if limits is not None:
            out += f'<limit lower="{limits[0]}" upper="{limits[1]}" effort="2" velocity="3"/>'
    if mimic:
        out += f'<mimic joint="{mimic}" multiplier="1" offset="0"/>'
    return out + "</joint>"


def urdf_finger(name, base_xyz, base_rpy, tip=("sphere", 0.009), flex_axis=(0, 1, 0), lengths=(0.05, 0.035),
            abduction=True, limits=(-0.2, 1.5), links=True):
    """A finger of links along its z: abduction (about x), flexion joints
    (about flex_axis), a fixed tip link carrying ``tip`` at its origin."""
    parts, parent = [], "palm"
    if abduction:
        parts += [urdf_link(f"{name}_knuckle"),
                  urdf_joint(f"{name}_abduction", "revolute", "palm", f"{name}_knuckle", base_xyz, base_rpy, (1, 0, 0), (-0.4, 0.4))]
        parent, xyz, rpy = f"{name}_knuckle", (0, 0, 0), (0, 0, 0)
    else:
        xyz, rpy = base_xyz, base_rpy
    for k, length in enumerate(lengths):
        link = f"{name}_link{k}"
        parts += [urdf_link(link, ("cylinder", 0.008, length) if links else None, (0, 0, length / 2)),
                  urdf_joint(f"{name}_flex{k}", "revolute", parent, link, xyz, rpy, flex_axis, limits)]
        parent, xyz, rpy = link, (0, 0, length), (0, 0, 0)
    parts += [urdf_link(f"{name}_tip", tip), urdf_joint(f"{name}_tip_joint", "fixed", parent, f"{name}_tip", xyz)]
    return parts


def urdf_file(tmp_path, body: list[str], name="hand", palm=("box", 0.03, 0.08, 0.06)) -> str:
    path = tmp_path / f"{name}.urdf"
    path.write_text(f'<robot name="{name}">' + urdf_link("palm", palm, (0, 0, 0.0)) + "".join(body) + "</robot>")
    return str(path)
