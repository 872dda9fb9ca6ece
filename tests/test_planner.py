"""The planner's grasps, rechecked with code independent of the search."""

from __future__ import annotations

import json

import numpy as np
import pinocchio as pin
import pytest
import trimesh

from handplanner import GraspObject, InputError
from handplanner.candidates import MAX_CONTACT_SPREAD, MIN_QUALITY
from handplanner.closing import close_fingers, hand_pose
from handplanner.distance import HandObjectDistance
from handplanner.grasp import Grasp
from handplanner.objects import library_objects
from handplanner.planner import PlanOptions, plan
from helpers import recheck

HANDS = ("dlr_hand_ii", "allegro_right")


# The default run plans a representative subset with small budgets (a
# non-convex mug, a long thin screwdriver, a torus, flat faces (the cube), a
# cylinder; the viewer's tests plan on the mug, the simulator's on the
# cylinder; tests/test_search.py plans on generated objects). The Allegro's
# object was the box until issue 15: the random-posture search found its
# first grasp there at candidate 292 of 300, the contact-first search none
# in 300 (its proposals end on the Allegro's distal boxes, wider than its
# fingertips: issue 17) but grasps on the cube (then at candidate 123, now
# 10), the cylinder and the sphere, where the random search found none or
# later. The full sweep, every object with both hands at 1500 candidates, is
# the slow suite (`python -m pytest -m slow`) and benchmarks/bench_planner.py.
# Each default pair's budget is at least about twice the candidate of its
# first valid grasp at seed 0 when the budgets were set (DLR Hand II: mug 1,
# screwdriver 48, torus 3, in issue 15's fourth pass 1, 6, 2; the Allegro's
# cube 10), 100 at least.
DEFAULT_SWEEP = {("dlr_hand_ii", "mug"): 100, ("dlr_hand_ii", "screwdriver"): 100, ("dlr_hand_ii", "torus"): 100,
                 ("allegro_right", "cube"): 100}
FULL_BUDGET = 1500
#: Pairs where the search finds no executable grasp at FULL_BUDGET (nor at
#: 3000 candidates) since grasps must be realisable within the hand's force
#: and torque limits (issue 13): the bottle (0.75 kg, mu 0.35: the best
#: force-closure grasp the search meets needs 44 N at a contact, the DLR
#: Hand II has 30) and, with the Allegro's 10 N and its distal boxes wider
#: than its fingertips, the bowl, the champagne glass and the torus. Known
#: limitations of the search, not of the checks: they run when it succeeds.
#: Since fingertip contacts must be robust and opposed by the thumb (issue
#: 14) also the champagne glass with the DLR Hand II (its grasps sat on the
#: rims of its foot and cup), and the bar and the mug with the Allegro.
NO_EXECUTABLE_GRASP = {("dlr_hand_ii", "bottle"), ("allegro_right", "bottle"), ("allegro_right", "bowl"),
                       ("allegro_right", "champagne_glass"), ("allegro_right", "torus"),
                       ("dlr_hand_ii", "champagne_glass"), ("allegro_right", "bar"), ("allegro_right", "mug")}


def _found(grasps, hand_name: str, name: str) -> None:
    """Assert the search found a grasp; a known pair without one is an
    expected failure (only the finding: a grasp found is checked in full)."""
    if not grasps and (hand_name, name) in NO_EXECUTABLE_GRASP:
        pytest.xfail(f"{name} with {hand_name}: {grasps.message}")
    assert grasps, f"{name}: {grasps.message}"


def _sweep(default: dict):
    """(hand, object, budget) cases: the ``default`` pairs at their budgets;
    every pair at the full budget, in the slow suite."""
    cases = []
    for hand_name in HANDS:
        for name in library_objects():
            if (hand_name, name) in default:
                cases.append(pytest.param(hand_name, name, default[hand_name, name], id=f"{name}-{hand_name}"))
            cases.append(pytest.param(hand_name, name, FULL_BUDGET, id=f"{name}-{hand_name}-full",
                                      marks=pytest.mark.slow))
    return cases


@pytest.mark.parametrize("hand_name, name, budget",
                         [pytest.param("dlr_hand_ii", "mug", 150, id="mug-dlr_hand_ii"),
                          # (the Allegro on the 320 g mug: executable grasps within its
                          # 10 N in 2 of 6 seeds at this budget, so not this object)
                          pytest.param("allegro_right", "cylinder", 160, id="cylinder-allegro_right"),
                          *(pytest.param(h, "champagne_glass", FULL_BUDGET, id=f"champagne_glass-{h}-full",
                                         marks=pytest.mark.slow) for h in HANDS)])
def test_planned_grasps_are_valid_by_independent_checks(hands, hand_name, name, budget):
    obj = GraspObject.load(name)
    hand = hands[hand_name]
    grasps = plan(obj, hand, n=4, time_budget=120, seed=1, evaluations=budget)
    _found(grasps, hand_name, name)
    qualities = [g.qualities["robust"] for g in grasps]  # the default ranking
    assert qualities == sorted(qualities, reverse=True)
    for g in grasps:
        assert g.force_closure and g.quality >= MIN_QUALITY
        recheck(g, hand, obj)


@pytest.mark.parametrize("hand_name, name, budget", _sweep(DEFAULT_SWEEP))
def test_every_object_gets_a_valid_grasp(hands, hand_name, name, budget):
    obj = GraspObject.load(name)
    grasps = plan(obj, hands[hand_name], n=1, time_budget=120, seed=0, evaluations=budget)
    _found(grasps, hand_name, name)
    recheck(grasps[0], hands[hand_name], obj)


@pytest.mark.parametrize("hand_name", HANDS)
def test_power_grasps_use_phalanx_contacts(hands, hand_name):
    obj = GraspObject.load("cylinder")
    grasps = plan(obj, hands[hand_name], n=3, time_budget=120, seed=0, preshapes=["power"], evaluations=200)
    assert grasps, grasps.message
    assert any(label not in [f.name for f in hands[hand_name].fingers] for g in grasps for label in g.contacts.labels)
    for g in grasps:
        recheck(g, hands[hand_name], obj)


def test_same_seed_same_grasps(hands):
    obj = GraspObject.load("mug")
    a = plan(obj, hands["dlr_hand_ii"], n=3, time_budget=60, seed=5, evaluations=80)
    b = plan(obj, hands["dlr_hand_ii"], n=3, time_budget=60, seed=5, evaluations=80)
    assert len(a) == len(b) > 0
    for ga, gb in zip(a, b):
        assert ga.joint_values == gb.joint_values
        assert np.array_equal(ga.transform_hand_to_object.homogeneous, gb.transform_hand_to_object.homogeneous)


def test_returned_grasps_are_distinct(hands):
    obj = GraspObject.load("cylinder")
    grasps = plan(obj, hands["dlr_hand_ii"], n=8, time_budget=60, seed=2, evaluations=100)
    assert len(grasps) >= 2
    for i, g in enumerate(grasps):
        for h in grasps[:i]:
            dt = np.linalg.norm(g.transform_hand_to_object.translation - h.transform_hand_to_object.translation)
            R = g.transform_hand_to_object.rotation.T @ h.transform_hand_to_object.rotation
            angle = np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))
            dq = max(abs(g.joint_values[j] - h.joint_values[j]) for j in g.joint_values)
            assert dt >= 0.01 or angle >= np.radians(15) or dq >= 0.25


def test_grasp_json_round_trip(hands):
    grasps = plan("cube", hands["dlr_hand_ii"], n=1, time_budget=60, seed=0, evaluations=100)
    g = grasps[0]
    back = Grasp.from_dict(json.loads(json.dumps(g.to_dict())))
    assert back.joint_values == g.joint_values
    assert np.allclose(back.transform_hand_to_object.homogeneous, g.transform_hand_to_object.homogeneous)
    assert np.allclose(back.contacts.positions, g.contacts.positions)
    assert back.pregrasp == g.pregrasp and back.squeeze == g.squeeze and back.joint_torques == g.joint_torques
    np.testing.assert_array_equal(back.contact_forces, g.contact_forces)
    assert back.forces == g.forces
    assert back.joint_stiffness == g.joint_stiffness and set(g.joint_stiffness) == set(hands["dlr_hand_ii"].joint_names)
    with pytest.raises(InputError, match="joint_stiffness must be positive"):
        Grasp.from_dict({**g.to_dict(), "joint_stiffness": {**g.joint_stiffness, "index_abduction": -1.0}})
    # a file from before grasps were executable loads, and says what it lacks
    old = {k: v for k, v in g.to_dict().items() if k not in Grasp.EXECUTION_KEYS + ("forces",)}
    with pytest.warns(UserWarning, match="no pregrasp, squeeze, contact_forces, joint_torques"):
        back = Grasp.from_dict(old)
    assert back.squeeze is None and back.contact_forces is None and back.joint_values == g.joint_values
    with pytest.raises(InputError, match="contact_forces must be"):
        Grasp.from_dict({**g.to_dict(), "contact_forces": [[1.0, 2.0, 3.0]] * (len(g.contacts) + 1)})
    assert back.contacts.labels == g.contacts.labels
    assert back.qualities == pytest.approx(g.qualities)
    assert back.object_path and back.object_path.endswith("cube.stl")
    assert set(g.to_dict()["joint_values"]) == set(hands["dlr_hand_ii"].joint_names)


def test_closing_stops_each_fingertip_on_the_surface(hands):
    hand = hands["dlr_hand_ii"]
    obj = GraspObject.load("sphere")
    ps = hand.preshape("precision4")
    # fingertips converge in front of the palm: put the sphere there
    T = hand_pose(np.array([0.0, 0, -1.0]), 0.3, np.zeros(3), hand.approach)
    for depth in np.linspace(0.09, 0.2, 12):
        T = pin.SE3(T.rotation, obj.center_of_mass - T.rotation @ np.array([depth, 0, 0.17]))
        closure = close_fingers(hand, obj, ps, T, 0.5, distance=HandObjectDistance(hand, obj))
        tips = hand.fingertip_positions(closure.q, T)
        for n in closure.touching:
            f = next(f for f in hand.fingers if f.name == n)
            centre = tips[[g.name for g in hand.fingers].index(n)]
            # analytic: the sphere object of radius R at its centre
            R = obj.extents[0] / 2
            assert abs(np.linalg.norm(centre - obj.center_of_mass) - (R + f.tip_radius)) <= 1.5e-3


def test_closing_finds_a_corner_the_grid_steps_over(hands, monkeypatch):
    """A plate 1 mm thick, its face 10 mm beside the index fingertip's path
    (its sphere: 10.5 mm), half-way between two of the closing's grid
    steps (about 12 mm of travel apart): the sphere touches it over about
    7 mm of travel, where no grid step lands. The closing stops the index
    where a fine sweep of the same motion (4,000 steps, independent of the
    closing's search) first touches the plate; the grid alone would pass
    through it."""
    import handplanner.closing as C

    hand = hands["dlr_hand_ii"]
    ps = hand.preshape("precision4")
    index = [f.name for f in hand.fingers].index("index")
    r = hand.fingers[index].tip_radius
    t_max = ps.closing_range
    ts = np.linspace(0.0, t_max, C.GRID_STEPS + 1)
    k = 8  # between grid steps 8 and 9
    t_star = 0.5 * (ts[k] + ts[k + 1])
    tip = lambda t: hand.fingertip_positions(ps.q_at({"index": t}))[index]
    velocity = (tip(t_star + 1e-4) - tip(t_star - 1e-4)) / 2e-4
    side = np.cross(velocity, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    along = velocity / np.linalg.norm(velocity)
    frame = np.eye(4)
    frame[:3, :3] = np.column_stack([along, side, np.cross(along, side)])
    # a plate 1 mm thick along the path, 6 mm wide, its face 10 mm beside the path
    frame[:3, 3] = tip(t_star) + (r - 0.0005 + 0.003) * side
    obj = GraspObject.from_mesh(trimesh.creation.box([0.001, 0.006, 0.006], transform=frame), name="plate")
    fine = np.linspace(ts[k], ts[k + 1], 4001)
    gaps = obj.signed_distance(np.array([tip(t) for t in fine])) - r
    assert gaps[0] > 1e-3 and gaps[-1] > 1e-3 and gaps.min() < -4e-4  # grazes it between the steps only
    first = fine[np.argmax(gaps <= C.TOUCH_TOLERANCE)]
    closure = close_fingers(hand, obj, ps, pin.SE3.Identity(), 0.5)
    assert "index" in closure.touching
    assert closure.t["index"] == pytest.approx(first, abs=2e-3)
    monkeypatch.setattr(C, "GRAZE_DEPTH", 0)  # the grid and bisection alone: it passes through
    assert "index" not in close_fingers(hand, obj, ps, pin.SE3.Identity(), 0.5).touching


def test_bad_planning_input_is_refused(hands):
    with pytest.raises(InputError, match="time_budget"):
        plan("cube", hands["dlr_hand_ii"], time_budget=0)
    with pytest.raises(InputError, match="time_budget"):
        plan("cube", hands["dlr_hand_ii"], time_budget=-1)
    with pytest.raises(InputError, match="preshape"):
        plan("cube", hands["dlr_hand_ii"], preshapes=["claw"])
    big = GraspObject.from_mesh(trimesh.creation.box([0.9, 0.9, 0.9]), name="crate")
    result = plan(big, hands["dlr_hand_ii"], time_budget=1)
    assert not result and "too large" in result.message
    small = GraspObject.from_mesh(trimesh.creation.icosphere(radius=0.01), name="bead")
    result = plan(small, hands["dlr_hand_ii"], time_budget=1)
    assert not result and "too small" in result.message
    with pytest.raises(InputError, match="strategy"):
        PlanOptions(strategy="genetic")
    with pytest.raises(InputError, match="options"):
        plan("cube", hands["dlr_hand_ii"], options={"strategy": "anneal"})
    with pytest.raises(InputError, match="evaluations"):
        plan("cube", hands["dlr_hand_ii"], evaluations=0)
    with pytest.raises(InputError, match="rank_by='qm_bff' is neither a measure"):
        plan("cube", hands["dlr_hand_ii"], rank_by="qm_bff")
    with pytest.raises(TypeError, match="max_evaluation"):
        plan("cube", hands["dlr_hand_ii"], max_evaluation=3)
    # frictionless contacts are refused, never replaced by another friction
    with pytest.raises(InputError, match="mu=0.0"):
        plan("cube", hands["dlr_hand_ii"], mu=0.0)
    with pytest.raises(InputError, match="object 'cube': mu=0.0"):
        plan(GraspObject.load("cube", mu=0.0), hands["dlr_hand_ii"])


def test_fingertip_inside_overlapping_shells_is_rejected(hands):
    """A mesh of two overlapping boxes (b half inside a): a fingertip sphere
    wholly inside the solid, in the overlap or inside a only but nearest to
    b's face that lies inside a, is inside: its distance is negative and the
    closing rejects the finger as too deep."""
    hand = hands["dlr_hand_ii"]
    a = trimesh.creation.box(extents=[0.12, 0.08, 0.08])
    b = trimesh.creation.box(extents=[0.05, 0.05, 0.05])
    b.apply_translation([0.06, 0.0, 0.0])  # its face x = 0.035 lies inside a
    raw = trimesh.util.concatenate([a, b])
    obj = GraspObject.from_mesh(raw, name="two boxes")
    ps = hand.preshape("precision4")
    q = ps.q()
    thumb = [f.name for f in hand.fingers].index("thumb")
    tip = hand.fingertip_positions(q)[thumb]
    radius = hand.fingers[thumb].tip_radius
    distance = HandObjectDistance(hand, obj)
    finger, is_tip, _ = hand.finger_geometries
    sphere = np.flatnonzero(is_tip & (finger == thumb))
    # depths below the union's outer surface: b's side faces beyond a, a's side faces
    for centre, depth in (([0.0475, 0.0, 0.0], np.hypot(0.0125, 0.025)), ([0.022, 0.0, 0.0], 0.040)):
        # the sphere is clear of every face of the file (more than its radius away)
        assert trimesh.proximity.closest_point(raw, [centre])[1][0] > radius
        T = pin.SE3(np.eye(3), np.asarray(centre) - tip)  # the thumb's sphere centre on `centre`
        assert obj.signed_distance(np.asarray([centre]))[0] == pytest.approx(-depth, abs=1e-12)
        d = distance.compute(q, T)
        assert len(sphere) == 1 and d[sphere[0]] == pytest.approx(-(depth - radius), abs=1e-9)
        closure = close_fingers(hand, obj, ps, T, 0.5, distance=distance)
        assert "thumb" not in closure.touching and "deep" in closure.link_contacts["thumb"]


def test_time_budget_is_for_the_search_not_the_warm_up(hands, monkeypatch):
    """Compiling the kernels on a fresh installation takes about a minute
    inside the first plan(): that warm-up runs before the budget's clock
    starts (reported as `warmup`), so a 0.3 s budget still searches."""
    import time

    from handplanner.candidates import Problem

    real = Problem.warm_up

    def slow_warm_up(self):  # a first run on a fresh installation, in miniature
        time.sleep(0.5)
        real(self)

    monkeypatch.setattr(Problem, "warm_up", slow_warm_up)
    result = plan("sphere", hands["dlr_hand_ii"], n=1, time_budget=0.3, seed=0, evaluations=5)
    assert result.warmup >= 0.5 and result.evaluated >= 1  # charged to the budget, it would leave none


def test_link_contact_at_a_box_edge_is_the_closest_point_pair(hands):
    """A phalanx cylinder parallel to a box edge, 2 mm off it at 20 deg from
    one face: its closest-point pair (coal) is the edge point and the point of
    the cylinder's side facing it, and the contact normal points from the
    edge to the cylinder (at 20 deg: not the edge's pseudo-normal at 45 deg)."""
    from handplanner.closing import contact_normals

    hand = hands["dlr_hand_ii"]
    h = 0.04
    box = GraspObject.from_mesh(trimesh.creation.box(extents=[2 * h] * 3), name="box")
    distance = HandObjectDistance(hand, box)
    q = hand.preshape("precision4").q()
    i = hand.geometry_links.index("index_medial")
    gm, gd = hand.collision_model, pin.GeometryData(hand.collision_model)
    pin.updateGeometryPlacements(hand.model, hand.data, gm, gd, q)
    radius, gap = gm.geometryObjects[i].geometry.radius, 0.002
    u = np.array([np.cos(np.radians(20)), np.sin(np.radians(20)), 0.0])
    edge = np.array([h, h, 0.005])
    # the cylinder's axis along z through edge + (radius + gap) u
    want = pin.SE3(np.eye(3), edge + (radius + gap) * u)
    T = want * gd.oMg[i].inverse()  # transform_hand_to_object that puts the geometry there
    on_link, on_object, d = distance.nearest_points(q, T, i)
    # (coal's GJK: the distance to a micrometre, the point on the round side to 10)
    assert d == pytest.approx(gap, abs=1e-6)
    np.testing.assert_allclose(on_object[:2], edge[:2], atol=1e-6)
    np.testing.assert_allclose(on_link[:2], (edge + gap * u)[:2], atol=1e-5)
    _, pseudo, _ = box.closest_points(on_object[None])
    n = contact_normals(on_link[None], on_object[None], np.array([d]), pseudo)[0]
    assert np.degrees(np.arccos(min(1.0, n @ u))) < 0.5
    assert np.degrees(np.arccos(pseudo[0] @ u)) == pytest.approx(25.0, abs=1e-6)


def test_contact_normals_at_a_box_face_edge_and_vertex():
    """A sphere of radius r touching a box: the contact is the closest point
    to its centre and the normal points from there to the centre, exactly
    (the face normal on a face, the bisector on an edge, the diagonal at a
    vertex; not the mean of the faces' pseudo-normals)."""
    from handplanner.closing import contact_normals

    h = np.array([0.02, 0.015, 0.03])
    box = GraspObject.from_mesh(trimesh.creation.box(extents=2 * h), name="box")
    r = 0.0105
    cases = {"face": (np.array([h[0], 0.004, -0.01]), np.array([1.0, 0, 0])),
             "edge": (np.array([h[0], h[1], 0.005]), np.array([1.0, 2.0, 0]) / np.sqrt(5.0)),
             "vertex": (np.array(h), np.array([1.0, 1.0, 1.0]) / np.sqrt(3.0))}
    for where, (point, u) in cases.items():
        centre = point + r * u
        closest, pseudo, sd = box.closest_points(centre[None])
        np.testing.assert_allclose(closest[0], point, atol=1e-12, err_msg=where)
        n = contact_normals(centre[None], closest, sd, pseudo)[0]
        np.testing.assert_allclose(n, u, atol=1e-12, err_msg=where)
    # a point inside the box gets the outward direction
    inside = np.array([[h[0] - 0.002, 0.0, 0.0]])
    closest, pseudo, sd = box.closest_points(inside)
    np.testing.assert_allclose(contact_normals(inside, closest, sd, pseudo)[0], [1.0, 0, 0], atol=1e-12)


def test_every_candidate_is_valid_or_has_a_rejection_reason(hands):
    grasps = plan("bar", hands["dlr_hand_ii"], n=2, time_budget=60, seed=0, evaluations=60)
    assert grasps.valid + sum(grasps.reasons.values()) == grasps.evaluated == 60
    counts = list(grasps.reasons.values())
    assert counts == sorted(counts, reverse=True) and all(":" not in k for k in grasps.reasons)


def test_contact_spread_is_the_normal_turn_under_a_pose_error():
    """A sphere of radius R on a cylinder of radius rho, shifted by d around
    it, turns its normal by atan(d / (rho + R)); along the axis, or on a
    face's interior, not at all; on an edge, by far more."""
    from handplanner.closing import contact_spread

    R, rho, d = 0.0105, 0.03, 0.004
    cyl = GraspObject.from_mesh(trimesh.creation.cylinder(radius=rho, height=0.2, sections=720), name="cyl")
    n = np.array([[1.0, 0.0, 0.0]])
    got = contact_spread(cyl, (rho + R) * n, n, d)[0]
    # the tessellated cylinder's circumradius is rho, its inradius rho cos(pi/720)
    assert got == pytest.approx(np.arctan(d / (rho + R)), abs=np.radians(0.3))
    box = GraspObject.from_mesh(trimesh.creation.box(extents=(0.06, 0.06, 0.06)), name="box")
    face = contact_spread(box, np.array([[0.03 + R, 0.0, 0.0]]), n, d)[0]
    assert face == pytest.approx(0.0, abs=1e-9)
    u = np.array([[1.0, 1.0, 0.0]]) / np.sqrt(2.0)
    edge = contact_spread(box, np.array([[0.03, 0.03, 0.0]]) + R * u, u, d)[0]
    # on the edge the shifted centre still faces the edge (atan(d / R) = 21
    # deg < 45 deg): the normal turns by atan(d / R), a cylinder of radius 0
    assert edge == pytest.approx(np.arctan(d / R), abs=1e-9)
    assert edge > MAX_CONTACT_SPREAD > face


def test_thumb_opposition_is_required(hands):
    """A precision grasp whose preshape closes the thumb must touch with the
    thumb against the other fingers (n_thumb . mean n_others < 0)."""
    from types import SimpleNamespace

    from handplanner.contacts import Contacts
    from handplanner.candidates import Problem

    hand = hands["dlr_hand_ii"]
    problem = Problem(GraspObject.load("cube"), hand, 0.5, ["precision4"])
    ps = hand.preshape("precision4")

    def closure(labels, normals):
        n = np.asarray(normals, float)
        return SimpleNamespace(contacts=Contacts(np.zeros((len(n), 3)), n, 0.5, labels))

    x, y = [1.0, 0, 0], [0, 1.0, 0]
    opposed = closure(["thumb", "index", "middle"], [[-1.0, 0, 0], x, x])
    assert problem.opposition(opposed, ps) is None
    assert problem.opposition(closure(["thumb_distal", "index"], [[-1.0, 0, 0], x]), ps) is None  # a thumb link
    same_side = closure(["thumb", "index", "middle"], [x, x, y])
    assert problem.opposition(same_side, ps) == pytest.approx(1.0 + 0.5)
    assert problem.opposition(closure(["index", "middle", "ring"], [x, [-1.0, 0, 0], y]), ps) == 2.0


def test_the_keywords_of_earlier_releases_warn_and_plan_the_same(hands):
    """plan()'s keywords before PlanOptions and rank_by (max_evaluations,
    measure, tws, exact_hull, proposals) still work for one release: each
    warns (DeprecationWarning) and the plan is the one of the new keywords,
    grasp for grasp (the exact hull's QM_BF too)."""
    hand = hands["dlr_hand_ii"]
    cases = [
        (dict(max_evaluations=20, measure="inscribed_ball", proposals=True),
         dict(evaluations=20, rank_by="inscribed_ball", options=PlanOptions(proposals=True))),
        (dict(max_evaluations=20, tws="gravity", exact_hull=True),
         dict(evaluations=20, rank_by="gravity", options=PlanOptions(exact_hull=True))),
    ]
    for old, new in cases:
        with pytest.warns(DeprecationWarning) as record:
            a = plan("mug", hand, n=3, time_budget=1e9, seed=2, **old)
        assert {str(w.message).split("(")[1].split("=")[0] for w in record} == set(old)
        b = plan("mug", hand, n=3, time_budget=1e9, seed=2, **new)
        assert a and [g.to_dict()["qualities"] for g in a] == [g.to_dict()["qualities"] for g in b]
        assert [g.joint_values for g in a] == [g.joint_values for g in b]
        assert a.evaluated == b.evaluated == 20 and a.reasons == b.reasons


def test_robust_score_puts_tolerant_contacts_first(hands):
    """The robust score (plan's default): each grasp's contact_spread is the
    largest turn of a fingertip normal under a 7 mm shift of its sphere
    (recomputed here from the contacts: the sphere's centre lies R along
    the outward normal), its "robust" quality QM_BF, times ROBUST_PENALTY
    when that passes 15 deg, and the grasps come in the order of it. On the
    cube, where the measure alone prefers contacts near the edges, the
    robust search returns tolerant ones first."""
    from handplanner.candidates import MIN_SQUEEZE_DEPTH, ROBUST_PENALTY, ROBUST_SHIFT
    from handplanner.closing import contact_spread

    hand = hands["dlr_hand_ii"]
    cube = GraspObject.load("cube")
    tips = {f.name: f.tip_radius for f in hand.fingers}
    got = {}
    for robust in (True, False):
        res = got[robust] = plan(cube, hand, n=5, time_budget=1e6, seed=0, evaluations=60, robust=robust)
        assert len(res) == 5
        for g in res:
            c = g.contacts
            rows = [i for i, lab in enumerate(c.labels) if lab in tips]
            centres = c.positions[rows] + np.array([[tips[c.labels[i]]] for i in rows]) * c.normals[rows]
            spread = float(np.max(contact_spread(cube, centres, c.normals[rows], ROBUST_SHIFT)))
            assert g.qualities["contact_spread"] == pytest.approx(spread, abs=np.radians(0.5))
            factor = ROBUST_PENALTY if g.qualities["contact_spread"] > MAX_CONTACT_SPREAD else 1.0
            factor *= ROBUST_PENALTY if g.qualities["squeeze_depth"] < MIN_SQUEEZE_DEPTH else 1.0
            assert g.qualities["robust"] == pytest.approx(factor * g.qualities["qm_bf"], rel=1e-12)
        key = "robust" if robust else "qm_bf"
        assert [g.qualities[key] for g in res] == sorted((g.qualities[key] for g in res), reverse=True)
    tolerant = {k: sum(g.qualities["contact_spread"] <= MAX_CONTACT_SPREAD for g in v) for k, v in got.items()}
    assert got[True][0].qualities["contact_spread"] <= MAX_CONTACT_SPREAD and tolerant[True] > tolerant[False]


def test_the_squeeze_prefers_less_friction_and_falls_back(hands, monkeypatch):
    """The squeeze lies within SQUEEZE_FRICTION_PREFERRED of mu where the
    grasp allows it; where it does not (here: a preferred share no squeeze
    meets) the synthesis is the one within SQUEEZE_FRICTION, whatever step
    of it the preferred share failed at: the same grasps as a planner
    without the preference."""
    from handplanner import execution

    hand = hands["dlr_hand_ii"]
    preferred = execution.SQUEEZE_FRICTION_PREFERRED

    def run():
        return plan("cylinder", hand, n=3, time_budget=1e9, seed=0, evaluations=40)

    default = run()
    monkeypatch.setattr(execution, "SQUEEZE_FRICTION_PREFERRED", 1e-3)
    fallback = run()
    monkeypatch.setattr(execution, "SQUEEZE_FRICTION_PREFERRED", execution.SQUEEZE_FRICTION)
    without = run()
    assert fallback and [g.squeeze for g in fallback] == [g.squeeze for g in without]
    assert [g.qualities for g in fallback] == [g.qualities for g in without]

    def share(g):  # the largest tan(angle from the normal) / mu of the squeeze's forces
        c, f = g.contacts, np.asarray(g.contact_forces)
        fn = -np.einsum("ij,ij->i", f, c.normals)
        return float(np.max(np.linalg.norm(f + fn[:, None] * c.normals, axis=1) / (c.mu * fn)))

    assert all(share(g) <= execution.SQUEEZE_FRICTION + 1e-4 for g in without)
    # on the cylinder every grasp's squeeze meets the preferred share, and
    # without the preference some use more of the friction
    assert all(share(g) <= preferred + 1e-4 for g in default)
    assert any(share(g) > preferred + 1e-3 for g in without)
