"""Stable poses, the World (table, obstacles, the object's pose) and a hand's clearance from it."""

from __future__ import annotations

import json
import math

import numpy as np
import pinocchio as pin
import pytest
import trimesh

from handplanner.clearance import clearance
from handplanner.errors import InputError
from handplanner.objects import GraspObject
from handplanner.world import World, translation


def _placed(obj, T):
    return obj.mesh.vertices @ T[:3, :3].T + T[:3, 3]


def test_stable_poses_of_a_box_rest_on_its_faces():
    # a 6 x 4 x 2 cm box: six poses, one per face, opposite faces equally
    # likely, the largest face the likeliest; each pose puts the lowest
    # vertex at z = 0 and the centre of mass above the support polygon
    box = GraspObject.from_mesh(trimesh.creation.box((0.06, 0.04, 0.02)), name="box")
    poses = box.stable_poses()
    assert len(poses) == 6 and sum(p.probability for p in poses) == pytest.approx(1.0)
    assert [p.probability for p in poses] == sorted((p.probability for p in poses), reverse=True)
    ups = np.array([p.up for p in poses])
    assert np.allclose(np.abs(ups).max(axis=1), 1.0, atol=1e-9)  # a principal axis up
    assert np.allclose(np.abs(ups[0]), [0, 0, 1], atol=1e-9)  # the 6 x 4 face down
    for i in (0, 2, 4):
        assert np.allclose(ups[i], -ups[i + 1]) and poses[i].probability == pytest.approx(poses[i + 1].probability)
    for p in poses:
        v = _placed(box, p.transform_object_to_world)
        com = p.transform_object_to_world[:3, :3] @ box.center_of_mass + p.transform_object_to_world[:3, 3]
        assert v[:, 2].min() == pytest.approx(0.0, abs=1e-12)
        assert com[:2] == pytest.approx([0.0, 0.0], abs=1e-12)
        foot = v[v[:, 2] < 1e-9, :2]
        assert np.all(foot.min(axis=0) < com[:2]) and np.all(com[:2] < foot.max(axis=0))
        # the centre of mass at half the box's extent along the upward axis
        assert com[2] == pytest.approx(0.5 * box.extents @ np.abs(p.up), abs=1e-9)


def test_a_cylinder_lies_on_its_side(cylinder):
    # trimesh gives one pose per facet of the tessellated side; merged,
    # lying down is one pose, more probable than both caps together, with
    # the axis (the extent unlike the other two) horizontal
    poses = cylinder.stable_poses()
    e = cylinder.extents
    axis = np.eye(3)[int(np.argmax(np.abs(e - np.median(e))))]
    assert abs(poses[0].up @ axis) < 0.05 and poses[0].probability > 0.5
    assert len(poses) == 3 and sum(p.probability for p in poses) == pytest.approx(1.0)
    assert all(abs(abs(p.up @ axis) - 1) < 0.05 for p in poses[1:])  # the caps


def test_on_table_places_the_object_and_its_plane(mug):
    w = World.on_table(mug, pose_index=1, table_height=0.7, x=0.1, y=-0.2)
    assert w.stable_pose == 1 and w.stable_probability == pytest.approx(mug.stable_poses()[1].probability)
    v = _placed(mug, w.transform_object_to_world)
    assert v[:, 2].min() == pytest.approx(0.7, abs=1e-12)
    com = w.transform_object_to_world[:3, :3] @ mug.center_of_mass + w.transform_object_to_world[:3, 3]
    assert com[:2] == pytest.approx([0.1, -0.2], abs=1e-12)
    # the plane in the object frame: every vertex on its free side, the lowest on it
    n, d = w.plane_in_object_frame()
    s = mug.mesh.vertices @ n - d
    assert s.min() == pytest.approx(0.0, abs=1e-12) and np.linalg.norm(n) == pytest.approx(1.0)
    assert n == pytest.approx(w.transform_object_to_world[:3, :3].T @ [0, 0, 1])
    w.add_box((0.1, 0.1, 0.2), translation(0.3, 0, 0.8)).add_sphere(0.02, (0, 0.3, 0.72))
    back = World.from_dict(w.to_dict())
    assert np.allclose(back.transform_object_to_world, w.transform_object_to_world)
    assert [o.name for o in back.obstacles] == ["box0", "sphere1"] and back.stable_pose == 1
    with pytest.raises(InputError, match="pose_index=99"):
        World.on_table(mug, pose_index=99)
    with pytest.raises(InputError, match="size"):
        w.add_box((0.1, -0.1, 0.1), np.eye(4))
    with pytest.raises(InputError, match="rotation"):
        World(transform_object_to_world=np.diag([2.0, 1.0, 1.0, 1.0]))


def _plane_gap(hand, q, T_ho, n, d):
    """Closed-form distance of every primitive collision geometry to the
    plane n . x = d (object frame), minimum over the hand."""
    import coal

    pin.forwardKinematics(hand.model, hand.data, q)
    gd = pin.GeometryData(hand.collision_model)
    pin.updateGeometryPlacements(hand.model, hand.data, hand.collision_model, gd)
    gaps = []
    for g, M in zip(hand.collision_model.geometryObjects, gd.oMg):
        T = T_ho.homogeneous @ M.homogeneous
        R, c = T[:3, :3], T[:3, 3]
        a = R.T @ n
        s = g.geometry
        if isinstance(s, coal.Sphere):
            ext = s.radius
        elif isinstance(s, coal.Cylinder):
            ext = s.halfLength * abs(a[2]) + s.radius * math.sqrt(max(0.0, 1 - a[2] ** 2))
        elif isinstance(s, coal.Capsule):
            ext = s.halfLength * abs(a[2]) + s.radius
        elif isinstance(s, coal.Box):
            ext = np.abs(a) @ s.halfSide
        else:
            pytest.skip(f"{type(s).__name__} geometry: no closed form here")
        gaps.append(n @ c - ext - d)
    return min(gaps)


@pytest.mark.parametrize("hand_name", ["dlr", "allegro"])
def test_clearance_from_the_table_and_a_box_matches_a_closed_form(hand_name, request, cylinder):
    hand = request.getfixturevalue(hand_name)
    w = World.on_table(cylinder)
    n, d = w.plane_in_object_frame()
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = pin.randomConfiguration(hand.model)
        R = pin.exp3(rng.normal(size=3))
        T_ho = pin.SE3(R, n * rng.uniform(0.12, 0.2) + rng.normal(scale=0.02, size=3))
        got = clearance(hand, w, q, T_ho)
        assert got["table"] == pytest.approx(_plane_gap(hand, q, T_ho, n, d), abs=1e-7)
    # a 10 m slab whose top is 2 cm above the table, under the hand: the
    # same distance less 2 cm
    slab = World.on_table(cylinder).add_box((10.0, 10.0, 1.0), translation(0, 0, 0.02 - 0.5))
    got = clearance(hand, slab, q, T_ho)
    assert got["box0"] == pytest.approx(_plane_gap(hand, q, T_ho, n, d + 0.02), abs=1e-6)


def test_plan_on_a_table_keeps_every_link_clear(dlr, mug):
    """plan(scene=...): the grasps of the mug standing on a table, checked
    by clearance() (coal, independent of the planner's own queries) at the
    grasp, the pregrasp and the squeeze (its targets clipped to the joint
    limits): every link at least 5 mm from the table."""
    from handplanner import plan
    from handplanner.candidates import SCENE_CLEARANCE

    world = World.on_table(mug, 0)
    res = plan(mug, dlr, 3, evaluations=50, time_budget=1e6, seed=0, scene=world)
    assert len(res) >= 1
    m = dlr.model
    for g in res:
        squeeze = {j: float(np.clip(v, m.lowerPositionLimit[dlr.joint_index(j)], m.upperPositionLimit[dlr.joint_index(j)]))
                   for j, v in g.squeeze.items()}
        for values in (g.joint_values, g.pregrasp, squeeze):
            assert clearance(dlr, world, values, g.transform_hand_to_object)["table"] >= SCENE_CLEARANCE - 1e-6
        # the squeeze carries the weight: its contact forces sum to m g along
        # the world's up, with no torque about the centre of mass
        f, p = np.asarray(g.contact_forces), g.contacts.positions
        up = world.transform_object_to_world[:3, :3].T @ [0.0, 0.0, 1.0]
        np.testing.assert_allclose(f.sum(axis=0), mug.mass * 9.81 * up, atol=1e-5)
        np.testing.assert_allclose(np.cross(p - mug.center_of_mass, f).sum(axis=0), 0.0, atol=1e-6)
        # ... and the hand's pose in the world is the object's pose times the grasp's
        T = world.transform_object_to_world @ g.transform_hand_to_object.homogeneous
        np.testing.assert_allclose(g.transform_hand_to_world.homogeneous, T, atol=1e-12)
        back = type(g).from_dict(json.loads(json.dumps(g.to_dict())))
        np.testing.assert_allclose(back.transform_hand_to_world.homogeneous, T, atol=1e-12)
        assert back.to_dict()["transform_hand_to_world"] == g.to_dict()["transform_hand_to_world"]
    free = plan(mug, dlr, 1, evaluations=40, time_budget=1e6, seed=0)
    assert free and free[0].transform_hand_to_world is None and "transform_hand_to_world" not in free[0].to_dict()
    np.testing.assert_allclose(np.asarray(free[0].contact_forces).sum(axis=0), 0.0, atol=1e-6)  # balanced
    with pytest.raises(InputError, match="scene"):
        plan(mug, dlr, 1, evaluations=5, scene="table")


def test_plan_between_two_neighbours_clears_them(dlr, cylinder):
    """The cluttered case: the cylinder standing on the table between two
    6 x 6 x 12 cm boxes, 3 cm from it on either side; the grasps clear both
    boxes and the table by 5 mm (clearance(), coal)."""
    from handplanner import plan
    from handplanner.candidates import SCENE_CLEARANCE

    axis = np.eye(3)[int(np.argmax(cylinder.extents))]
    k = max(range(len(cylinder.stable_poses())), key=lambda i: abs(cylinder.stable_poses()[i].up @ axis))
    world = World.on_table(cylinder, k)
    radius = 0.5 * float(np.sort(cylinder.extents)[0])
    for side in (-1.0, 1.0):
        world.add_box((0.06, 0.06, 0.12), translation(side * (radius + 0.03 + 0.03), 0.0, 0.06))
    assert min(clearance(dlr, world, dlr.neutral(), pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.5]))).values()) > 0.1
    res = plan(cylinder, dlr, 3, evaluations=50, time_budget=1e6, seed=0, scene=world)
    assert len(res) >= 1
    for g in res:
        gaps = clearance(dlr, world, g.joint_values, g.transform_hand_to_object)
        assert set(gaps) == {"table", "box0", "box1"}
        assert min(gaps.values()) >= SCENE_CLEARANCE - 1e-6


def test_approach_directions_parse_and_bound_the_plan(dlr, mug):
    """Approach sets against their definitions, and plan(approach="top"):
    every grasp's approach axis (the hand's, in the world frame) within
    60 deg of straight down."""
    from handplanner import plan
    from handplanner.approach import parse

    top, side, both = parse("top"), parse("side"), parse(None)
    d = np.array([[0, 0, -1.0], [1, 0, 0], [0, 0, 1.0], [math.sin(0.9), 0, -math.cos(0.9)]])
    assert top.contains(d).tolist() == [True, False, False, math.degrees(0.9) <= 60]
    assert side.contains(d).tolist() == [False, True, False, False]
    assert both.contains(d).tolist() == [True, True, False, True]
    cone = parse("1,0,-1:20")
    assert cone.contains(np.array([1.0, 0, -1.0]) / math.sqrt(2)) and not cone.contains(np.array([1.0, 0, 0]))
    for bad in ("up", "1,0:30", "0,0,0:10", "1,0,0:0"):
        with pytest.raises(InputError, match="approach"):
            parse(bad)
    world = World.on_table(mug, 0)
    res = plan(mug, dlr, 3, evaluations=50, time_budget=1e6, seed=0, scene=world, approach="top")
    assert len(res) >= 1
    axis = np.asarray(dlr.approach, float) / np.linalg.norm(dlr.approach)
    for g in res:
        d_world = world.transform_object_to_world[:3, :3] @ np.asarray(g.transform_hand_to_object.rotation) @ axis
        assert d_world[2] <= -math.cos(math.radians(60)) + 1e-9
    with pytest.raises(InputError, match="scene"):
        plan(mug, dlr, 1, evaluations=5, approach="top")


@pytest.mark.parametrize("pose", [0, 1])
def test_the_weight_along_the_tables_down_is_in_the_ranking_space(mug, pose):
    """In a scene, the default ranking is QM_BF of the OWS with the object's
    mass (eq. 5 merged in): the weight pulling along the world's -z, as a
    wrench about the centre of mass (-m g up, 0), lies inside the OWS
    ellipsoid {c + A z : |z| <= 1}."""
    from handplanner.ows import ObjectWrenchSpace

    up = World.on_table(mug, pose).up_in_object_frame
    ows = ObjectWrenchSpace.from_mesh(mug, mu=0.5, mass=mug.mass)
    weight = np.concatenate([-mug.mass * 9.81 * up, np.zeros(3)])
    assert np.linalg.norm(ows.inverse_map @ (weight - ows.center)) <= 1.0
    heavy = ObjectWrenchSpace.from_mesh(mug, mu=0.5, mass=2.0)  # heavier than a unit disturbance
    assert np.linalg.norm(heavy.inverse_map @ (2.0 / mug.mass * weight - heavy.center)) <= 1.0


def test_table_goals_lift_the_links_off_the_table(dlr, mug):
    """A proposal's reach that ends with links at the table is followed by
    reaches with link goals (Starts._table_goals): one per hand geometry
    whose lowest sphere lies within 5 mm + the margin of the plane, that
    sphere moved straight up (along the plane's normal) to that height. A
    few reaches with them, two fingertips held where they are, take every
    link 5 mm off the table by coal's distances (clearance())."""
    from handplanner.candidates import SCENE_CLEARANCE, Problem
    from handplanner.closing import link_spheres
    from handplanner.reach import reach
    from handplanner.starts import PROPOSAL_LINK_MARGIN, PROPOSAL_TOLERANCE, SCENE_PUSHES, Starts

    world = World.on_table(mug, 0)
    starts = Starts(Problem(mug, dlr, 0.5, ["precision4"], world=world))
    n, d = world.plane_in_object_frame()
    q = dlr.preshape("precision4").q()
    # the fingers pointing up (the palm's z along n), the palm's lowest
    # point 1 cm under the table, the fingertips above it
    x = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    T = pin.SE3(np.column_stack([x, np.cross(n, x), n]), np.zeros(3))
    bottom = min(clearance(dlr, world, dlr.joint_values(q), T).values())
    T = pin.SE3(T.rotation, T.translation - (bottom + 0.01) * n)
    goals = starts._table_goals(q, T)
    need = SCENE_CLEARANCE + PROPOSAL_LINK_MARGIN
    gm = dlr.collision_model
    data = pin.GeometryData(gm)
    pin.updateGeometryPlacements(dlr.model, dlr.data, gm, data, q)
    expected = []  # (joint, the geometry's lowest sphere in the world, its goal)
    for i, go in enumerate(gm.geometryObjects):
        local, radii = link_spheres(go)
        M = (T * data.oMg[i]).homogeneous
        centres = local @ M[:3, :3].T + M[:3, 3]
        heights = centres @ n - d - radii
        j = int(np.argmin(heights))
        if heights[j] < need:
            expected.append((dlr.model.names[go.parentJoint], centres[j], centres[j] + (need - heights[j]) * n))
    assert len(expected) >= 1 and len(goals) == len(expected)
    for (joint, point, goal), (e_joint, e_centre, e_goal) in zip(goals, expected):
        assert joint == e_joint
        np.testing.assert_allclose((T * dlr.data.oMi[dlr.model.getJointId(joint)]).act(point), e_centre, atol=1e-12)
        np.testing.assert_allclose(goal, e_goal, atol=1e-12)
        assert np.linalg.norm(np.cross(goal - e_centre, n)) < 1e-9 and (goal - e_centre) @ n > 0  # straight up
    # reaches with them (thumb and index held where they are, as a
    # proposal's targets; the goals found again after each) clear the table
    # within SCENE_PUSHES
    tips = dlr.fingertip_positions(q, T)
    names = [f.name for f in dlr.fingers]
    targets = {"thumb": tips[names.index("thumb")], "index": tips[names.index("index")]}
    assert min(clearance(dlr, world, dlr.joint_values(q), T).values()) == pytest.approx(-0.01, abs=1e-9)
    for _ in range(SCENE_PUSHES):
        sol = reach(dlr, targets, q, T, [j for f in dlr.fingers for j in f.joints], link_goals=starts._table_goals(q, T))
        assert sol.residual <= PROPOSAL_TOLERANCE
        q, T = sol.q, sol.transform_hand_to_object
    assert min(clearance(dlr, world, dlr.joint_values(q), T).values()) >= SCENE_CLEARANCE


def test_a_proposal_on_a_table_reaches_for_at_most_scene_reaches_contact_sets(mug, dlr, monkeypatch):
    """On a table, Starts.propose reaches (without link goals: the first
    reach of a contact set, and its fallback from the same start) from at
    most SCENE_REACHES distinct start postures per call; the bound binds
    (calls that found no proposal stopped at it)."""
    import handplanner.starts as st
    from handplanner.candidates import Problem

    starts = st.Starts(Problem(mug, dlr, 0.5, ["precision4"], world=World.on_table(mug, 1)))
    starts.prepare(seed=0)
    seen = []
    original = st.reach

    def recording(hand, targets, q0, T, free, **kw):
        if not kw.get("link_goals"):
            seen.append(tuple(np.round(T.translation, 12)) + tuple(np.round(q0, 12)))
        return original(hand, targets, q0, T, free, **kw)

    monkeypatch.setattr(st, "reach", recording)
    rng = np.random.default_rng(0)
    calls = []  # (found a proposal, distinct starts reached from)
    for _ in range(16):  # (reaching for every set, the 15th call reaches from 5 starts)
        seen.clear()
        found = starts.propose(rng, "precision4", lift=False) is not None
        calls.append((found, len(set(seen))))
    assert all(n <= st.SCENE_REACHES for _, n in calls)
    assert any(not found and n == st.SCENE_REACHES for found, n in calls)


def test_a_walk_on_a_table_lifts_its_links_off_it(dlr, monkeypatch):
    """On a table, a walk's reach (Starts._reach_start) that ends with a
    link within SCENE_CLEARANCE of the table is followed by up to
    SCENE_PUSHES reaches that lift the links off it (Starts._table_goals),
    as a proposal's is, each from a reach that ended at the table; on
    generated irregular-5023 in its second stable pose, walks from a plan's
    grasps reach the table, and lifted ones end clear of it (the gaps by
    the problem's coal distances)."""
    import handplanner.starts as st
    from handplanner.candidates import SCENE_CLEARANCE, Problem
    from handplanner.generated import irregular
    from handplanner.planner import plan

    obj = irregular(5023)
    world = World.on_table(obj, 1)
    grasps = plan(obj, dlr, n=5, time_budget=1e9, seed=0, evaluations=60, scene=world)
    assert grasps, grasps.message
    problem = Problem(obj, dlr, obj.mu, ["precision4"], world=world)
    calls = []  # per _reach_start: (a lifting reach, the table gap it ended at) of each reach
    reach, reach_start = st.reach, st.Starts._reach_start

    def recording_reach(hand, targets, q0, T, free, **kw):
        sol = reach(hand, targets, q0, T, free, **kw)
        calls[-1].append((bool(kw.get("link_goals")), problem.world_gap(sol.q, sol.transform_hand_to_object)))
        return sol

    def recording_start(self, *args, **kw):
        calls.append([])
        return reach_start(self, *args, **kw)

    starts = st.Starts(problem)
    starts.prepare(seed=0)
    monkeypatch.setattr(st, "reach", recording_reach)
    monkeypatch.setattr(st.Starts, "_reach_start", recording_start)
    rng = np.random.default_rng(0)
    for i in range(40):
        starts.walk(grasps[i % len(grasps)], rng)
    at_table = [c for c in calls if c[0][1] < SCENE_CLEARANCE]
    assert at_table, "no walk reached the table"
    for c in calls:
        assert not c[0][0] and all(lifting for lifting, _ in c[1:]) and len(c) <= 1 + st.SCENE_PUSHES
        assert all(gap < SCENE_CLEARANCE for _, gap in c[:-1])  # a lift follows a reach at the table only
    assert any(len(c) > 1 and c[-1][1] >= SCENE_CLEARANCE for c in at_table), at_table


def test_a_start_on_a_table_makes_at_most_scene_proposal_attempts(mug, dlr, monkeypatch):
    """In a scene a proposal (or walk) start makes at most
    SCENE_PROPOSAL_ATTEMPTS proposals before it falls back to a random
    posture (in free space PROPOSAL_ATTEMPTS): between two evaluated
    candidates no more propose and walk calls than that, and the bound binds
    (a start whose attempts all failed)."""
    import handplanner.candidates as cand
    import handplanner.planner as planner
    import handplanner.starts as st

    assert planner.SCENE_PROPOSAL_ATTEMPTS < planner.PROPOSAL_ATTEMPTS
    events = []

    def recording(method, tag):
        def wrapped(self, *args, **kw):
            x = method(self, *args, **kw)
            events.append(tag if x is not None else tag.lower())
            return x
        return wrapped

    monkeypatch.setattr(st.Starts, "propose", recording(st.Starts.propose, "P"))
    monkeypatch.setattr(st.Starts, "walk", recording(st.Starts.walk, "W"))
    monkeypatch.setattr(cand.Problem, "evaluate", recording(cand.Problem.evaluate, "E"))
    planner.plan(mug, dlr, n=3, time_budget=1e9, seed=0, evaluations=60, scene=World.on_table(mug, 1))
    runs = [r for r in "".join(events).split("E") if r]
    assert runs and max(len(r) for r in runs) <= planner.SCENE_PROPOSAL_ATTEMPTS
    assert any(len(r) == planner.SCENE_PROPOSAL_ATTEMPTS and r.islower() for r in runs), runs


def test_proposals_on_a_table_come_from_the_sides_the_approach_allows(dlr, monkeypatch):
    """On a table a proposal's rolls reach SCENE_ROLL from the most
    downward one and keep to the plan's approach. On the bottle standing
    (22.5 cm tall) with approach "side": proposals, each with its approach
    axis (world frame) within the side cone, and at 60 deg of roll fewer
    than half as many (the palm would sit on the bottle's top or in its
    side). With "top" every proposal comes from above; with no approach
    some do not."""
    import handplanner.starts as st
    from handplanner.approach import parse
    from handplanner.candidates import Problem

    bottle = GraspObject.load("bottle")
    world = World.on_table(bottle, 1)
    assert np.ptp(_placed(bottle, world.transform_object_to_world)[:, 2]) > 0.2  # standing
    R_ow = world.transform_object_to_world[:3, :3]

    def approaches(approach, roll=120.0):
        """The world-frame approach axes of the proposals of 12 calls."""
        monkeypatch.setattr(st, "SCENE_ROLL", math.radians(roll))
        problem = Problem(bottle, dlr, 0.5, ["precision4"], world=world, approach=approach)
        starts = st.Starts(problem)
        starts.prepare(seed=0)
        rng = np.random.default_rng(0)
        found = [starts.propose(rng, "precision4", lift=False) for _ in range(12)]
        return np.array([R_ow @ problem.pose("precision4", x).rotation @ problem.approach_axis
                         for x in found if x is not None]).reshape(-1, 3)

    def sideways(d):  # within 30 deg of the horizontal
        return np.abs(d[:, 2]) <= math.sin(math.radians(30.0)) + 1e-9

    def from_above(d):  # within 60 deg of straight down
        return -d[:, 2] >= math.cos(math.radians(60.0)) - 1e-9

    from_side = approaches(parse("side"))
    assert len(from_side) and sideways(from_side).all()
    assert len(from_side) > 2 * len(approaches(parse("side"), roll=60.0))
    from_top = approaches(parse("top"))
    assert len(from_top) and from_above(from_top).all()
    assert not from_above(approaches(None)).all()
