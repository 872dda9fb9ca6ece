"""Tests of handplanner.hand against independent computations.

Every test runs on both hands (the DLR Hand II model built in robots/ and
example-robot-data's Allegro hand) through the same loading mechanism.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin
import pytest
from scipy.optimize import least_squares

from handplanner.errors import HandDescriptionError, InputError
from handplanner.hand import Hand, known_hands, robots_dir
from handplanner.distance import HandObjectDistance

HANDS = ["dlr_hand_ii", "allegro_right"]


@pytest.fixture(scope="module", params=HANDS)
def hand(request) -> Hand:
    return Hand.load(request.param)


def _random_q(hand: Hand, rng) -> np.ndarray:
    return rng.uniform(hand.lower_q, hand.upper_q)


def _object_in_hand(rng) -> pin.SE3:
    """A random object pose in the hand frame, around the grasp region."""
    R = pin.rpy.rpyToMatrix(*rng.uniform(-np.pi, np.pi, 3))
    return pin.SE3(R, np.array([0.06, 0.0, 0.1]) + rng.normal(0, 0.03, 3))


def test_known_hands_and_unknown_name():
    assert set(HANDS) <= set(known_hands())
    with pytest.raises(HandDescriptionError, match="dlr_hand_ii"):
        Hand.load("no_such_hand")


def test_load_by_path_and_folder():
    h = Hand.load(robots_dir() / "dlr_hand_ii")
    assert h.name == "dlr_hand_ii"
    assert Hand.load(robots_dir() / "dlr_hand_ii" / "hand.toml").joint_names == h.joint_names


def test_dlr_figures():
    h = Hand.load("dlr_hand_ii")
    assert len(h.joint_names) == 13  # 4 x 3 + palm
    assert len(h.coupled) == 4
    assert h.max_finger_force == 30.0
    assert h.model.nq == 13
    for f in h.fingers:
        assert h.lower[f.joints[0]] == pytest.approx(np.radians(-30)) and h.upper[f.joints[0]] == pytest.approx(np.radians(30))
        assert h.lower[f.joints[1]] == pytest.approx(np.radians(-20)) and h.upper[f.joints[1]] == pytest.approx(np.radians(86))
        assert h.upper[f.joints[2]] == pytest.approx(np.radians(105))


def test_stretched_finger_length(hand):
    q = hand.configuration({j: 0.0 for f in hand.fingers for j in f.joints[f.joints.index(f.length_from):]},
                           base=hand.preshape("open").q())
    pin.forwardKinematics(hand.model, hand.data, q)
    for f, c in zip(hand.fingers, hand.fingertip_positions(q)):
        base = hand.data.oMi[hand.model.getJointId(f.length_from)].translation
        assert np.linalg.norm(c - base) + f.tip_radius == pytest.approx(sum(f.link_lengths), abs=1e-9)


def test_distal_follows_medial(hand):
    if not hand.coupled:
        pytest.skip("hand has no coupled joints")
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = _random_q(hand, rng)
        for mimic, (src, mult, off) in hand.coupled.items():
            jm, js = hand.model.getJointId(mimic), hand.model.getJointId(src)
            pin.forwardKinematics(hand.model, hand.data, q)
            # relative rotation across the mimic joint, measured from the poses
            parent = hand.model.parents[jm]
            R_rel = hand.data.oMi[parent].rotation.T @ hand.data.oMi[jm].rotation
            R_rel = hand.model.jointPlacements[jm].rotation.T @ R_rel
            angle = np.arctan2(R_rel[0, 2], R_rel[0, 0])  # rotation about y
            assert angle == pytest.approx(mult * q[hand.joint_index(src)] + off, abs=1e-9)
            assert hand.mimic_values(q)[mimic] == pytest.approx(angle, abs=1e-9)
            assert js != jm


def test_joint_limits(hand):
    j = hand.joint_names[1]
    with pytest.raises(InputError, match=j.replace(".", r"\.")):
        hand.configuration({j: hand.upper[j] + 0.01})
    with pytest.raises(InputError, match="no joint"):
        hand.configuration({"bogus": 0.0})
    for name in hand.preshapes:
        q = hand.preshape(name).q()
        assert np.all(q >= hand.lower_q - 1e-12) and np.all(q <= hand.upper_q + 1e-12)
        vals = hand.joint_values(q)
        assert set(vals) == set(hand.joint_names)
        np.testing.assert_array_equal(hand.configuration(vals), q)


def test_mimic_joints_cannot_be_set():
    h = Hand.load("dlr_hand_ii")
    with pytest.raises(InputError, match="index_medial_flex"):
        h.configuration({"index_distal_flex": 0.1})


def test_closing_motion(hand):
    ps = hand.preshape("pinch")
    q0 = ps.q()
    np.testing.assert_allclose(ps.q_at(0.0), q0)
    q1 = ps.q_at({"index": 0.05})
    for j in hand.joint_names:
        i = hand.joint_index(j)
        moved = 0.05 * ps.closing[j] if j in hand.fingers[1].joints else 0.0
        expected = np.clip(q0[i] + moved, hand.lower_q[i], hand.upper_q[i])
        assert q1[i] == pytest.approx(expected)


def test_fingertip_jacobians_finite_differences(hand):
    rng = np.random.default_rng(1)
    T = pin.SE3(pin.rpy.rpyToMatrix(0.3, -0.2, 1.0), np.array([0.1, -0.2, 0.3]))
    eps = 1e-6
    for _ in range(3):
        q = rng.uniform(hand.lower_q + 0.01, hand.upper_q - 0.01)
        J = hand.fingertip_jacobians(q, T)
        p0 = hand.fingertip_positions(q, T)
        for k in range(hand.nq):
            dq = np.zeros(hand.nq)
            dq[k] = eps
            fd = (hand.fingertip_positions(q + dq, T) - hand.fingertip_positions(q - dq, T)) / (2 * eps)
            np.testing.assert_allclose(J[:, :, k], fd, atol=1e-7)
        # world positions agree with the frame poses composed by hand
        for f, c, Tf in zip(hand.fingers, p0, hand.fingertip_frames(q)):
            np.testing.assert_allclose(c, T.rotation @ Tf.translation + T.translation, atol=1e-12)


def test_collision_model(hand):
    gm = hand.collision_model
    assert len(gm.geometryObjects) > len(hand.fingers)
    assert len(gm.collisionPairs) > 0
    for f in hand.fingers:
        tips = [g for g in gm.geometryObjects if isinstance(g.geometry, coal.Sphere)
                and hand.model.frames[g.parentFrame].parentJoint == hand.model.frames[hand.model.getFrameId(f.tip_frame)].parentJoint]
        assert tips and tips[0].geometry.radius == pytest.approx(f.tip_radius)
    assert hand.self_collision(hand.preshape("open").q()) == []


def test_crossed_fingers_collide(hand):
    index, middle = hand.fingers[1], hand.fingers[2]
    ii = [hand.joint_index(j) for j in index.joints + middle.joints]
    q0 = hand.preshape("open").q()

    def gap(x):
        q = q0.copy()
        q[ii] = x
        p = hand.fingertip_positions(q)
        return [np.linalg.norm(p[1] - p[2])]

    lo, hi = hand.lower_q[ii], hand.upper_q[ii]
    sol = least_squares(gap, np.clip(q0[ii] + 0.3, lo, hi), bounds=(lo, hi))
    q = q0.copy()
    q[ii] = sol.x
    p = hand.fingertip_positions(q)
    # independent check: the two tip spheres overlap
    assert np.linalg.norm(p[1] - p[2]) < index.tip_radius + middle.tip_radius
    pairs = hand.self_collision(q)
    links = {hand.model.frames[hand.model.getFrameId(f.tip_frame)].name for f in (index, middle)}
    assert any(a in links or b in links for a, b in pairs), pairs


def test_dlr_pinch_closes_in_front_of_palm():
    h = Hand.load("dlr_hand_ii")
    ps = h.preshape("pinch")
    p = h.fingertip_positions(ps.q())
    assert np.linalg.norm(p[0] - p[1]) > 0.15  # open aperture (m)
    ts = np.linspace(0, 2, 41)
    best = min((np.linalg.norm(np.subtract(*h.fingertip_positions(ps.q_at({"thumb": a, "index": b}))[:2])), a, b)
               for a in ts for b in ts)
    assert best[0] < 2 * h.fingers[0].tip_radius  # tips meet
    mid = h.fingertip_positions(ps.q_at({"thumb": best[1], "index": best[2]}))[:2].mean(axis=0)
    assert mid @ h.approach > 0.03  # in front of the palm's inner face (x = 0)


def test_object_distance(hand):
    q = hand.preshape("power").q()
    center = hand.fingertip_positions(q)[1] + np.array([0.045, 0.0, 0.0])  # a gap: a BVH has no inside
    R = 0.02
    transform_object_to_hand = pin.SE3(np.eye(3), center)
    sphere = HandObjectDistance(hand, coal.Sphere(R))
    d = sphere.compute(q, transform_object_to_hand.inverse())
    tip_index = [i for i, g in enumerate(hand.collision_model.geometryObjects)
                 if hand.model.frames[g.parentFrame].name == hand.model.frames[hand.model.getFrameId(hand.fingers[1].tip_frame)].name]
    expected = np.linalg.norm(hand.fingertip_positions(q)[1] - center) - R - hand.fingers[1].tip_radius
    assert d[tip_index[0]] == pytest.approx(expected, abs=1e-6)
    # a faceted mesh, queried through its hull, agrees with coal on its BVH
    import trimesh
    mesh = trimesh.creation.icosphere(2, radius=R)
    md = HandObjectDistance(hand, mesh).compute(q, transform_object_to_hand.inverse())
    bvh = coal.BVHModelOBBRSS()
    bvh.beginModel(len(mesh.faces), len(mesh.vertices))
    bvh.addVertices(np.asarray(mesh.vertices, float))
    bvh.addTriangles(np.asarray(mesh.faces, np.int64))
    bvh.endModel()
    gd = pin.GeometryData(hand.collision_model)
    pin.updateGeometryPlacements(hand.model, hand.data, hand.collision_model, gd, q)
    for i in tip_index:
        g = hand.collision_model.geometryObjects[i].geometry
        ref = coal.distance(g, coal.Transform3s(gd.oMg[i].rotation, gd.oMg[i].translation), bvh,
                            coal.Transform3s(np.eye(3), center), coal.DistanceRequest(), coal.DistanceResult())
        assert md[i] == pytest.approx(ref, abs=1e-6)


# ----------------------------------------------------------- malformed input
def _copy_dlr(tmp_path: Path) -> Path:
    src = robots_dir() / "dlr_hand_ii"
    dst = tmp_path / "hand"
    dst.mkdir()
    for name in ("hand.toml", "dlr_hand_ii.urdf"):
        shutil.copy(src / name, dst / name)
    return dst


@pytest.mark.parametrize(
    "old, new, message",
    [
        ('tip_frame = "index_tip"', 'tip_frame = "index_nail"', "index_nail"),
        ('joints = ["index_abduction"', 'joints = ["index_twist"', "index_twist"),
        ("thumb_base_flex = -0.349", "thumb_base_flex = -0.9", "outside its limits"),
        ('urdf = "dlr_hand_ii.urdf"', 'urdf = "missing.urdf"', "missing.urdf"),
        ('tip_frame = "ring_tip"\n', "\n", "missing 'tip_frame'"),
        ("max_finger_force = 30.0", "max_finger_force = -1", "max_finger_force"),
        ("[preshapes.open]", "[preshapes.open\n", "not valid TOML"),
    ],
)
def test_malformed_description(tmp_path, old, new, message):
    folder = _copy_dlr(tmp_path)
    toml = folder / "hand.toml"
    text = toml.read_text()
    assert old in text
    toml.write_text(text.replace(old, new, 1))
    with pytest.raises(HandDescriptionError, match=message):
        Hand.load(folder)


def test_malformed_urdf(tmp_path):
    folder = _copy_dlr(tmp_path)
    urdf = folder / "dlr_hand_ii.urdf"
    urdf.write_text(urdf.read_text().replace("</robot>", ""))
    with pytest.raises(HandDescriptionError, match="malformed URDF"):
        Hand.load(folder)


def test_missing_description(tmp_path):
    with pytest.raises(HandDescriptionError, match="does not exist"):
        Hand.load(tmp_path / "nothing.toml")


# ------------------------------------------- hand-object distance fast path
def _coal_mesh_reference(hand, q, transform_object_to_hand, mesh):
    """coal's exact distance from every collision geometry to the mesh's BVH."""
    bvh = coal.BVHModelOBBRSS()
    bvh.beginModel(len(mesh.faces), len(mesh.vertices))
    bvh.addVertices(np.asarray(mesh.vertices, float))
    bvh.addTriangles(np.asarray(mesh.faces, np.int64))
    bvh.endModel()
    gd = pin.GeometryData(hand.collision_model)
    pin.updateGeometryPlacements(hand.model, hand.data, hand.collision_model, gd, q)
    tf_o = coal.Transform3s(transform_object_to_hand.rotation, transform_object_to_hand.translation)
    return np.array([
        coal.distance(g.geometry, coal.Transform3s(gd.oMg[i].rotation, gd.oMg[i].translation), bvh, tf_o,
                      coal.DistanceRequest(), coal.DistanceResult())
        for i, g in enumerate(hand.collision_model.geometryObjects)])


def _nonconvex_meshes():
    import trimesh

    from handplanner import GraspObject
    return {
        "torus": trimesh.creation.torus(0.05, 0.02, major_sections=40, minor_sections=20),
        "mug": GraspObject.load("mug").mesh,
        "two boxes": trimesh.util.concatenate([trimesh.creation.box([0.08, 0.08, 0.08]).subdivide(),
                                               trimesh.creation.box([0.03, 0.03, 0.16]).subdivide()]),
    }


@pytest.mark.parametrize("mesh_name", ["torus", "mug", "two boxes"])
def test_nonconvex_fast_path_matches_coal(hand, mesh_name):
    """Random hand poses around a non-convex mesh: exact where exactness is claimed
    (0 < d < max_distance, and everywhere with max_distance = inf), a lower bound
    (d == max_distance) otherwise, and a non-positive value only where coal sees
    contact (or the geometry lies inside the mesh)."""
    mesh = _nonconvex_meshes()[mesh_name]
    query = HandObjectDistance(hand, mesh)
    assert not query.convex and query._kernel is not None
    rng = np.random.default_rng(7)
    max_d = 0.015
    n_exact = n_bound = 0
    for _ in range(15):
        q = _random_q(hand, rng)
        T = _object_in_hand(rng)
        ref = _coal_mesh_reference(hand, q, T, mesh)
        d_all = query.compute(q, T.inverse())
        d = query.compute(q, T.inverse(), max_d)
        inside = mesh.contains(np.array([gd.translation for gd in _placements(hand, q, T)]))
        for i in range(len(ref)):
            if ref[i] > 1e-6 and not inside[i]:
                assert d_all[i] == pytest.approx(ref[i], abs=2e-6)  # coal's GJK tolerance
                if ref[i] < max_d - 1e-6:
                    assert d[i] == pytest.approx(ref[i], abs=2e-6)
                    n_exact += 1
                elif ref[i] > max_d + 1e-6:
                    assert d[i] == max_d and d[i] <= ref[i]
                    n_bound += 1
            elif ref[i] > 1e-6 and inside[i]:
                assert d_all[i] == pytest.approx(-ref[i], abs=2e-6)  # wholly inside: minus the distance
            elif ref[i] <= 0.0:
                assert d[i] <= 1e-9
    assert n_exact > 5 and n_bound > 5


def _placements(hand, q, transform_object_to_hand):
    """Pose of every collision geometry in the object frame."""
    gd = pin.GeometryData(hand.collision_model)
    pin.updateGeometryPlacements(hand.model, hand.data, hand.collision_model, gd, q)
    return [transform_object_to_hand.inverse() * gd.oMg[i] for i in range(len(hand.collision_model.geometryObjects))]


def test_fast_path_kernels_against_coal_primitives():
    """The numba cylinder/box-vs-triangle distances (closed form and GJK) against
    coal on single triangles in random poses, cap cases included."""
    from handplanner import _distance_kernels as K

    rng = np.random.default_rng(3)
    Y, t9 = np.empty((4, 3)), np.empty(9)
    for kind, geom, prm in [(K.K_CYLINDER, coal.Cylinder(0.012, 0.03), [0.012, 0.015, 0.0]),
                            (K.K_BOX, coal.Box(0.02, 0.05, 0.03), [0.01, 0.025, 0.015])]:
        prm = np.array(prm)
        for _ in range(300):
            tri = rng.normal(0, 0.04, 9)
            R = pin.rpy.rpyToMatrix(*rng.uniform(-np.pi, np.pi, 3))
            c = rng.normal(0, 0.03, 3)
            one = coal.BVHModelOBBRSS()
            one.beginModel(1, 3)
            one.addVertices(tri.reshape(3, 3))
            one.addTriangles(np.array([[0, 1, 2]]))
            one.endModel()
            ref = coal.distance(geom, coal.Transform3s(R, c), one, coal.Transform3s(),
                                coal.DistanceRequest(), coal.DistanceResult())
            d = K.gjk_triangle(kind, np.ascontiguousarray(R), c, prm, tri, np.inf, Y, t9)
            if ref > 1e-6:
                assert d == pytest.approx(ref, abs=2e-6)
            else:
                assert d <= 1e-6


# ------------------------------------------- hand-object distance, convex path
def _convex_meshes():
    import trimesh

    return {
        "cylinder": trimesh.creation.cylinder(radius=0.04, height=0.15, sections=400),  # big planar caps
        "uv-sphere": trimesh.creation.uv_sphere(radius=0.05, count=[24, 24]),
        "box": trimesh.creation.box([0.05, 0.08, 0.1]),
    }


def _coal_hull_reference(hand, q, transform_object_to_hand, mesh):
    """coal's distance from every collision geometry to the hull of the mesh's
    vertices, built by coal itself (no neighbour lists: brute-force support)."""
    pts = coal.StdVec_Vec3s()
    pts.extend(list(np.asarray(mesh.vertices, float)))
    hull = coal.Convex.convexHull(pts, False, None)
    gd = pin.GeometryData(hand.collision_model)
    pin.updateGeometryPlacements(hand.model, hand.data, hand.collision_model, gd, q)
    tf_o = coal.Transform3s(transform_object_to_hand.rotation, transform_object_to_hand.translation)
    exact, dflt = coal.DistanceRequest(), coal.DistanceRequest()
    exact.gjk_tolerance = 1e-11  # separated: GJK far tighter than the fast path's 1e-9
    out = []
    for i, g in enumerate(hand.collision_model.geometryObjects):
        tf = coal.Transform3s(gd.oMg[i].rotation, gd.oMg[i].translation)
        d = coal.distance(g.geometry, tf, hull, tf_o, exact, coal.DistanceResult())
        if d <= 0.0:  # penetration: EPA at coal's default tolerance
            d = coal.distance(g.geometry, tf, hull, tf_o, dflt, coal.DistanceResult())
        out.append(d)
    return np.array(out)


def test_geometry_kinematics_match_pinocchio(hand):
    """The numba forward kinematics of the collision geometries against Pinocchio."""
    from handplanner import _distance_kernels as K

    kin = hand.geometry_kinematics
    assert kin is not None
    rng = np.random.default_rng(11)
    n = len(hand.collision_model.geometryObjects)
    gd = pin.GeometryData(hand.collision_model)
    for _ in range(10):
        q = _random_q(hand, rng)
        T = pin.SE3(pin.rpy.rpyToMatrix(*rng.uniform(-np.pi, np.pi, 3)), rng.normal(0, 0.1, 3))
        Rs, cs = np.empty((n, 3, 3)), np.empty((n, 3))
        K.fk_geometries(q, *kin, T.rotation, T.translation, Rs, cs)
        pin.updateGeometryPlacements(hand.model, hand.data, hand.collision_model, gd, q)
        for i in range(n):
            M = T * gd.oMg[i]
            np.testing.assert_allclose(Rs[i], M.rotation, atol=1e-12)
            np.testing.assert_allclose(cs[i], M.translation, atol=1e-12)


@pytest.mark.parametrize("mesh_name", ["cylinder", "uv-sphere", "box"])
def test_bounded_hull(mesh_name):
    """The hull's triangulation: closed, convex, the hull's volume, coal's vertex
    cap respected; hill-climbing support equals the brute-force maximum."""
    import trimesh

    from handplanner import _distance_kernels as K
    from handplanner import distance as D

    mesh = _convex_meshes()[mesh_name]
    h = D._bounded_hull(np.asarray(mesh.vertices, float))
    tm = trimesh.Trimesh(h.points, h.triangles, process=False)
    assert tm.is_watertight and tm.is_winding_consistent and tm.volume > 0
    assert tm.volume == pytest.approx(mesh.convex_hull.volume, rel=1e-9)
    assert np.max(np.diff(h.adj_start)) < 255
    assert h.geometry.neighbors is not None  # coal's support hill-climbs too
    np.testing.assert_array_less(h.points @ h.planes[:, :3].T - h.planes[:, 3], 1e-12)  # all points inside
    rng = np.random.default_rng(5)
    for start in rng.integers(0, len(h.points), 200):
        d = rng.normal(size=3)
        if rng.random() < 0.3:
            d = np.round(d)  # axis-aligned and diagonal directions: ties
            if not d.any():
                continue
        i = K.hull_support(h.points, h.adj_start, h.adj, h.seeds, int(start), *d)
        assert h.points[i] @ d >= np.max(h.points @ d) - 1e-15
        j = K.hull_support(h.points, h.adj_start, h.adj, h.seeds[:0].copy(), int(start), *d)  # climb only
        assert h.points[j] @ d >= np.max(h.points @ d) - 1e-15


@pytest.mark.parametrize("mesh_name", ["cylinder", "uv-sphere", "box"])
def test_convex_fast_path_matches_coal(hand, mesh_name):
    """Random hand poses around a convex mesh, against coal on the hull: exact
    where exactness is claimed (0 < d < max_distance, everywhere with
    max_distance = inf), d == max_distance a lower bound otherwise, and minus
    the penetration depth where they intersect (spheres exact; the others
    coal's EPA, to its 1e-6 tolerance); with penetration=False, 0 for
    intersecting non-spheres."""
    from handplanner import _distance_kernels as K

    mesh = _convex_meshes()[mesh_name]
    query = HandObjectDistance(hand, mesh)
    fast = HandObjectDistance(hand, mesh, penetration=False)
    assert query.convex and query._hull_kernel is not None
    rng = np.random.default_rng(17)
    max_d = 0.015
    sphere = query._kinds == K.K_SPHERE
    n_exact = n_bound = n_pen = 0
    for _ in range(25):
        q = _random_q(hand, rng)
        T = _object_in_hand(rng)
        ref = _coal_hull_reference(hand, q, T, mesh)
        d_all = query.compute(q, T.inverse())
        d = query.compute(q, T.inverse(), max_d)
        d_fast = fast.compute(q, T.inverse(), max_d)
        for i in range(len(ref)):
            if ref[i] > 1e-9:
                assert d_all[i] == pytest.approx(ref[i], abs=2e-9)
                if ref[i] < max_d - 1e-8:
                    assert d[i] == pytest.approx(ref[i], abs=2e-9)
                    n_exact += 1
                elif ref[i] > max_d + 1e-8:
                    assert d[i] == max_d and d[i] <= ref[i]
                    n_bound += 1
                assert d_fast[i] == pytest.approx(d[i], abs=2e-9)  # other warm starts
            elif ref[i] < -1e-6:
                n_pen += 1
                assert d_all[i] == pytest.approx(ref[i], abs=2e-6)
                assert d[i] == pytest.approx(ref[i], abs=2e-6)
                if sphere[i]:
                    assert d_fast[i] == pytest.approx(d[i], abs=2e-9)  # other warm starts
                else:
                    assert d_fast[i] == 0.0  # intersecting, depth not computed
    assert n_exact > 20 and n_bound > 20 and n_pen > 5


def test_convex_sphere_inside_depth():
    """A fingertip sphere whose centre is deep inside a box: minus (radius plus
    the centre's depth below the nearest face), in closed form."""
    import trimesh

    h = Hand.load("dlr_hand_ii")
    q = h.preshape("power").q()
    tip = [i for i, g in enumerate(h.collision_model.geometryObjects) if isinstance(g.geometry, coal.Sphere)][0]
    gd = pin.GeometryData(h.collision_model)
    pin.updateGeometryPlacements(h.model, h.data, h.collision_model, gd, q)
    c = gd.oMg[tip].translation
    half = np.array([0.03, 0.04, 0.05])
    offset = np.array([0.01, -0.005, 0.02])  # centre of the sphere in the box frame
    box = trimesh.creation.box(2 * half)
    T = pin.SE3(np.eye(3), c - offset)  # box frame in the hand frame
    d = HandObjectDistance(h, box).compute(q, T.inverse())
    r = h.collision_model.geometryObjects[tip].geometry.radius
    assert d[tip] == pytest.approx(-(r + np.min(half - np.abs(offset))), abs=1e-12)
