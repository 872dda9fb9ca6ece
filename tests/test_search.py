"""The contact-first search (issue 15): antipodal chords, fingertip inverse
kinematics, link spheres, and the planner on generated meshes."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
import trimesh

from handplanner import GraspObject, Hand, InputError
from handplanner.closing import _rotation_between, geometry_surface_points, link_spheres
from handplanner.generated import irregular
from handplanner.planner import PlanOptions, plan
from handplanner.proposals import antipodal_chords
from handplanner.reach import reach

from helpers import recheck, recheck_execution, urdf_finger, urdf_link


def test_chords_of_a_box_are_its_widths_within_the_cone():
    dims = np.array([0.04, 0.06, 0.08])
    obj = GraspObject.from_mesh(trimesh.creation.box(extents=dims), name="box")
    cone = math.radians(15.0)
    ch = antipodal_chords(obj, 800, width_range=(0.0, 0.2), cone=cone, shift=0.004, tip_radius=0.01, seed=3)
    assert len(ch) > 100 and len(ch) % 2 == 0
    a = ch.axes
    # antipodal: the chord within the cone of both ends' normals (inward at the start, outward at the end)
    assert np.all(np.einsum("ij,ij->i", a, -ch.start_normals) >= math.cos(cone) - 1e-9)
    assert np.all(np.einsum("ij,ij->i", a, ch.end_normals) >= math.cos(cone) - 1e-9)
    # both ends on the surface, and on opposite faces: the width is the box's
    # width across them divided by the cosine of the chord's tilt
    assert np.abs(obj.signed_distance(np.vstack([ch.start, ch.end]))).max() < 1e-6
    axis = np.argmax(np.abs(ch.start_normals), axis=1)
    expected = dims[axis] / np.abs(a[np.arange(len(a)), axis])
    assert np.allclose(ch.width, expected, atol=1e-6)
    # the untilted rays give the widths exactly; every chord appears in both directions
    assert np.isclose(ch.width, dims[axis], atol=1e-6).sum() >= len(ch) // 4
    n = len(ch) // 2
    assert np.allclose(ch.start[:n], ch.end[n:]) and np.allclose(ch.start_normals[:n], ch.end_normals[n:])
    # the width range filters, and no chord ends within 4 mm of an edge (the spread test)
    narrow = antipodal_chords(obj, 800, width_range=(0.0, 0.05), cone=cone, seed=3)
    assert len(narrow) and narrow.width.max() <= 0.05
    # (a 10 mm sphere shifted 4 mm along one of 4 tangents 90 deg apart, so
    # at least 4 cos 45 = 2.83 mm toward an edge, turns its normal by more
    # than 15 deg once it overhangs by 10 tan 15 = 2.68 mm)
    lo = dims[None, :] / 2 - np.abs(np.vstack([ch.start, ch.end]))  # distance to each face plane
    in_face = np.sort(lo, axis=1)[:, 1]  # to the nearest edge, across the touched face
    assert in_face.min() >= 0.004 * math.cos(math.pi / 4) - 0.010 * math.tan(math.radians(15)) - 1e-6
    edge = GraspObject.from_mesh(trimesh.creation.box(extents=dims), name="box")
    loose = antipodal_chords(edge, 800, width_range=(0.0, 0.2), cone=cone, shift=0.004, tip_radius=0.01,
                             max_spread=math.pi, seed=3)
    lo = dims[None, :] / 2 - np.abs(np.vstack([loose.start, loose.end]))
    assert np.sort(lo, axis=1)[:, 1].min() < 0.00015  # without the test, chords end at the edges


def test_chords_of_a_ball_pass_near_its_centre():
    R = 0.03
    obj = GraspObject.from_mesh(trimesh.creation.icosphere(subdivisions=4, radius=R), name="ball")
    cone = math.radians(20.0)
    ch = antipodal_chords(obj, 500, cone=cone, tilts=3, seed=0)
    # a chord tilted by alpha from the normal has length 2 R cos(alpha) (facets: 1 %)
    assert np.all(ch.width <= 2 * R * 1.001) and np.all(ch.width >= 2 * R * math.cos(cone) * 0.99)
    assert np.all(ch.cosine >= math.cos(cone) - 1e-9)


def test_chords_cross_a_thin_wall_to_the_far_side():
    """A tube (outer radius R, wall w): the first exit of a radial ray is the
    wall's inner face (width w); past the cavity the ray leaves the far wall,
    a chord of width 2 R across the whole tube, which ``layers=1`` never
    gives."""
    R, w, h = 0.03, 0.003, 0.1
    outer = trimesh.creation.cylinder(radius=R, height=h, sections=96)
    inner = trimesh.creation.cylinder(radius=R - w, height=h + 0.01, sections=96)
    obj = GraspObject.from_mesh(outer.difference(inner), name="tube")
    cone = math.radians(10.0)
    kw = dict(width_range=(0.001, 0.1), cone=cone, tilts=1, seed=2)
    one = antipodal_chords(obj, 1500, layers=1, **kw)
    two = antipodal_chords(obj, 1500, layers=2, **kw)
    across = lambda ch: np.abs(ch.width - 2 * R) < 0.002
    assert len(one) and not across(one).any()
    assert np.allclose(one.width[np.abs(one.start_normals[:, 2]) < 0.5], w, atol=3e-4)  # the wall, radially
    assert across(two).sum() >= 50
    # the across chords join outer faces on opposite sides: antipodal, through the axis
    a = two.axes[across(two)]
    assert np.all(np.einsum("ij,ij->i", a, -two.start_normals[across(two)]) >= math.cos(cone) - 1e-9)
    assert np.all(np.einsum("ij,ij->i", a, two.end_normals[across(two)]) >= math.cos(cone) - 1e-9)
    mid = 0.5 * (two.start + two.end)[across(two)]
    assert np.abs(np.linalg.norm(two.start[across(two)][:, :2], axis=1) - R).max() < 1e-3
    assert np.linalg.norm(mid[:, :2], axis=1).max() < 0.003
    # the wall chords are still there, and every chord's ends are on the surface
    assert np.isclose(two.width, w, atol=3e-4).sum() >= np.isclose(one.width, w, atol=3e-4).sum() // 2
    assert np.abs(obj.signed_distance(np.vstack([two.start, two.end]))).max() < 1e-6


def test_chords_refuse_bad_arguments():
    obj = GraspObject.load("cube")
    for kw, word in ((dict(width_range=(0.1, 0.05)), "width_range"), (dict(cone=2.0), "cone"),
                     (dict(n_samples=0), "n_samples")):
        with pytest.raises(InputError, match=word):
            antipodal_chords(obj, **kw) if "n_samples" not in kw else antipodal_chords(obj, kw["n_samples"])


def test_reach_puts_two_fingertips_on_reachable_targets(dlr):
    rng = np.random.default_rng(1)
    ps = dlr.preshape("precision4")
    for trial in range(5):
        # targets from a known configuration and pose: reachable by construction
        q_true = ps.q_at(float(rng.uniform(0.2, 0.8)))
        T_true = pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(size=3) * 0.05)
        tips = dlr.fingertip_positions(q_true, T_true)
        targets = {"thumb": tips[0], "middle": tips[2]}
        # start 2 cm and ~10 deg away, in the preshape's start configuration
        T0 = pin.SE3(pin.exp3(rng.normal(size=3) * 0.1), rng.normal(size=3) * 0.01) * T_true
        free = [j for f in dlr.fingers if f.name in targets for j in f.joints]
        sol = reach(dlr, targets, ps.q_at(0.5), T0, free)
        got = dlr.fingertip_positions(sol.q, sol.transform_hand_to_object)  # an independent FK
        assert sol.residual <= 2e-4
        assert np.linalg.norm(got[0] - tips[0]) <= 2e-4 and np.linalg.norm(got[2] - tips[2]) <= 2e-4
        assert np.all(sol.q >= dlr.lower_q - 1e-12) and np.all(sol.q <= dlr.upper_q + 1e-12)
        # joints it was not given stay
        fixed = [dlr.joint_index(j) for j in dlr.joint_names if j not in free]
        assert np.allclose(sol.q[fixed], ps.q_at(0.5)[fixed])


def test_reach_aims_the_last_link_without_leaving_the_target(dlr):
    ps = dlr.preshape("precision4")
    q0 = ps.q_at(0.5)
    T0 = pin.SE3.Identity()
    tips = dlr.fingertip_positions(q0)
    target = {"thumb": tips[0] + np.array([0.0, 0.0, 0.01]), "index": tips[1]}
    free = [j for f in dlr.fingers if f.name in target for j in f.joints]

    def direction(q, T):
        fid = dlr.model.getFrameId(dlr.fingers[0].tip_frame)
        tip = dlr.fingertip_positions(q, T)[0]
        joint = T.act(dlr.data.oMi[dlr.model.frames[fid].parentJoint].translation)
        return (tip - joint) / np.linalg.norm(tip - joint)

    plain = reach(dlr, target, q0, T0, free)
    u0 = direction(plain.q, plain.transform_hand_to_object)
    side = np.cross(u0, [0.0, 0.0, 1.0])
    aim = pin.exp3(math.radians(30.0) * side / np.linalg.norm(side)) @ u0  # 30 deg off
    aimed = reach(dlr, target, q0, T0, free, aims={"thumb": aim})
    assert aimed.residual <= 2e-4  # the targets come first
    u1 = direction(aimed.q, aimed.transform_hand_to_object)
    before, after = (math.degrees(math.acos(min(1.0, float(u @ aim)))) for u in (u0, u1))
    assert after < 0.5 * before, (before, after)
    with pytest.raises(InputError, match="no target"):
        reach(dlr, target, q0, T0, free, aims={"ring": aim})
    with pytest.raises(InputError, match="not fingers"):
        reach(dlr, {"pinky": tips[0]}, q0, T0, free)


def test_reach_meets_its_targets_with_aims_at_joint_limits(dlr):
    """Targets from configurations with joints at their limits, and aims
    that pull the last links further into those limits: the aims are a
    second task, so the tips still reach their targets (the limits hold the
    joints that would pass them)."""
    rng = np.random.default_rng(4)
    ps = dlr.preshape("precision4")
    names = ("thumb", "index")
    free = [j for f in dlr.fingers if f.name in names for j in f.joints]
    idx = [dlr.joint_index(j) for j in free]
    worst = 0.0
    for trial in range(6):
        q_true = ps.q_at(0.4)
        span = dlr.upper_q[idx] - dlr.lower_q[idx]
        # half the free joints beyond their limits, clipped onto them
        q_true[idx] = np.clip(dlr.lower_q[idx] + rng.uniform(-0.5, 1.5, len(idx)) * span, dlr.lower_q[idx],
                              dlr.upper_q[idx])
        T = pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(size=3) * 0.05)
        tips = dlr.fingertip_positions(q_true, T)
        targets = {"thumb": tips[0], "index": tips[1]}
        aims = {f: rng.normal(size=3) for f in names}  # anywhere: often into a limit
        sol = reach(dlr, targets, ps.q_at(0.4), T, free, aims=aims, iterations=60)
        got = dlr.fingertip_positions(sol.q, sol.transform_hand_to_object)
        worst = max(worst, float(np.max(np.linalg.norm(got[:2] - tips[:2], axis=1))))
        assert np.all(sol.q >= dlr.lower_q - 1e-12) and np.all(sol.q <= dlr.upper_q + 1e-12)
    assert worst <= 1e-3, worst


def test_reach_link_goals_move_a_link_and_keep_the_targets(dlr):
    """A link goal (a point of the index's medial link) that a known
    configuration meets together with the tip targets: the reach meets the
    targets and brings the point to its goal, which it misses without it."""
    rng = np.random.default_rng(3)
    ps = dlr.preshape("precision4")
    free = [j for f in dlr.fingers if f.name in ("thumb", "index") for j in f.joints]
    idx = [dlr.joint_index(j) for j in free]
    point = np.array([0.015, 0.005, 0.0])  # in the index_medial_flex joint's frame
    jid = dlr.model.getJointId("index_medial_flex")
    linked_err, plain_err = [], []
    for trial in range(6):
        q_true = ps.q_at(0.5)
        q_true[idx] = np.clip(q_true[idx] + rng.uniform(-0.4, 0.4, len(idx)), dlr.lower_q[idx], dlr.upper_q[idx])
        T = pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(size=3) * 0.05)
        tips = dlr.fingertip_positions(q_true, T)
        pin.forwardKinematics(dlr.model, dlr.data, q_true)
        goal = T.act(dlr.data.oMi[jid].act(point))
        targets = {"thumb": tips[0], "index": tips[1]}
        for goals, errs in (([("index_medial_flex", point, goal)], linked_err), (None, plain_err)):
            sol = reach(dlr, targets, ps.q_at(0.5), T, free, link_goals=goals, iterations=60)
            got = dlr.fingertip_positions(sol.q, sol.transform_hand_to_object)
            assert np.max(np.linalg.norm(got[:2] - tips[:2], axis=1)) <= 1e-3
            pin.forwardKinematics(dlr.model, dlr.data, sol.q)
            errs.append(float(np.linalg.norm(sol.transform_hand_to_object.act(dlr.data.oMi[jid].act(point)) - goal)))
    assert np.median(linked_err) <= 2e-3 and np.median(plain_err) >= 3 * np.median(linked_err), (linked_err, plain_err)
    with pytest.raises(InputError, match="not a joint"):
        reach(dlr, targets, ps.q_at(0.5), T, free, link_goals=[("elbow", point, goal)])


def _numpy_step(tips, J_tip, e, bp, Jb, e2_0, at_lo, at_hi, scale, damping, aim_damping, aim_weight, max_step):
    """reach's step in plain numpy (the formula of the reach module's docstring)."""
    def rows(points, J):
        return np.vstack([np.hstack([np.eye(3), -pin.skew(c), Jq]) for c, Jq in zip(points, J)]) / scale

    def pinv(J, lam):
        return J.T @ np.linalg.inv(J @ J.T + lam**2 * np.eye(len(J)))

    J1, J2 = rows(tips, J_tip), rows(bp, Jb)
    held = np.zeros(len(at_lo), bool)
    for _ in range(3):
        cols = np.concatenate([np.ones(6, bool), ~held]).astype(float)
        A1, A2 = J1 * cols, J2 * cols
        P1 = pinv(A1, damping)
        dx = P1 @ e.ravel()
        N1 = (np.eye(len(dx)) - P1 @ A1) * cols
        dx = dx + aim_weight * N1 @ (pinv(A2 @ N1, aim_damping) @ (e2_0.ravel() - A2 @ dx))
        push = ~held & ((at_lo & (dx[6:] < 0)) | (at_hi & (dx[6:] > 0)))
        if not push.any():
            break
        held |= push
    if np.linalg.norm(dx) > max_step:
        dx *= max_step / np.linalg.norm(dx)
    return dx / scale


def test_reach_step_kernel_matches_the_numpy_formula():
    """The compiled step of reach against the same damped least squares
    and null-space aims written in numpy, with joints held at their limits."""
    from handplanner import _reach_kernels as rk

    rng = np.random.default_rng(7)
    for trial in range(20):
        k, n = int(rng.integers(1, 5)), int(rng.integers(3, 10))
        tips, bp = rng.normal(size=(k, 3)) * 0.05, rng.normal(size=(k, 3)) * 0.05
        J_tip, Jb = rng.normal(size=(k, 3, n)) * 0.05, rng.normal(size=(k, 3, n)) * 0.05
        e, e2 = rng.normal(size=(k, 3)) * 0.01, rng.normal(size=(k, 3)) * 0.01
        at_lo, at_hi = rng.random(n) < 0.3, rng.random(n) < 0.3
        at_hi &= ~at_lo
        scale = np.concatenate([np.ones(3), np.full(3, 0.1), np.ones(n)])
        max_step = 0.03 if trial % 2 else 10.0  # the trust region active, or not
        got = rk.step(tips, J_tip, e, bp, Jb, e2, at_lo, at_hi, scale, True, 1e-3, 0.02, 0.5, max_step)
        want = _numpy_step(tips, J_tip, e, bp, Jb, e2, at_lo, at_hi, scale, 1e-3, 0.02, 0.5, max_step)
        np.testing.assert_allclose(got, want, rtol=1e-7, atol=1e-9 * np.abs(want).max())


def test_a_later_preshape_joins_after_its_candidates(dlr, monkeypatch):
    """The second preshape joins the bandit after PRESHAPE_JOIN candidates:
    before, the search is the first preshape's alone, grasp for grasp; after,
    it gets starts."""
    import handplanner.planner as planner

    monkeypatch.setattr(planner, "PRESHAPE_JOIN", 40)
    obj = GraspObject.load("cube")
    alone = plan(obj, dlr, n=3, time_budget=120, seed=0, evaluations=35, preshapes=["precision4"])
    both = plan(obj, dlr, n=3, time_budget=120, seed=0, evaluations=35, preshapes=["precision4", "open"])
    assert both.preshape_starts["open"] == [0, 0] and len(alone) > 0
    assert [g.joint_values for g in both] == [g.joint_values for g in alone]
    assert both.reasons == alone.reasons
    later = plan(obj, dlr, n=3, time_budget=120, seed=0, evaluations=70, preshapes=["precision4", "open"])
    assert later.preshape_starts["open"][0] > 0


def test_link_spheres_cover_every_link(dlr):
    import coal

    for go in dlr.collision_model.geometryObjects:
        centres, radii = link_spheres(go, spacing=0.01)
        pts = geometry_surface_points(go, pin.SE3.Identity(), 400)
        d = np.linalg.norm(pts[:, None, :] - centres[None], axis=2) - radii[None]
        if isinstance(go.geometry, coal.Box):
            # a sample of the faces: every surface point within spacing / sqrt(2) of one
            assert np.all(np.abs(np.abs(centres) - go.geometry.halfSide).min(axis=1) < 1e-12)
            assert d.min(axis=1).max() <= 0.01 / math.sqrt(2) + 1e-9, go.name
        else:
            # spheres of the link's own radius, s apart: a surface point (a
            # cylinder's side) is outside them by at most r - sqrt(r^2 - s^2 / 4)
            r = go.geometry.radius
            assert np.allclose(radii, r)
            s = np.max(np.diff(centres[:, 2])) if len(centres) > 1 else 0.0
            assert s <= 0.01 + 1e-12
            assert d.min(axis=1).max() <= r - math.sqrt(r * r - s * s / 4) + 1e-9, go.name


@pytest.mark.parametrize("seed", [5001, 5002, 5003])
def test_generated_objects_get_valid_grasps_within_60_candidates(dlr, seed):
    """Objects of seeds the search was not developed on (the benchmark's are
    0-49 and 1000-1049): a valid grasp within 60 candidates, passing the
    independent checks."""
    obj = irregular(seed)
    res = plan(obj, dlr, n=1, time_budget=1e9, seed=0, evaluations=60)
    assert res, res.message
    assert res.first_valid is not None and res.first_valid <= 60
    assert res.first_valid <= min(g.stats["evaluation"] for g in res)
    assert res.valid + sum(res.reasons.values()) == res.evaluated == 60
    assert res.starts["proposal"][0] > 0 and res.starts["proposal"][1] + res.starts["random"][1] <= res.valid
    for g in res:
        recheck(g, dlr, obj)
        recheck_execution(g, dlr, obj)


def test_proposals_find_what_random_postures_miss(dlr):
    """Within 40 candidates, on 4 generated objects: the contact-first search
    finds valid grasps on more objects, and more of them, than the
    random-posture search alone (plan(proposals=False))."""
    found = {True: [0, 0], False: [0, 0]}
    for seed in (5004, 5005, 5006, 5007):
        obj = irregular(seed)
        for proposals in (True, False):
            res = plan(obj, dlr, n=1, time_budget=1e9, seed=0, evaluations=40,
                       options=PlanOptions(proposals=proposals))
            found[proposals][0] += int(res.valid > 0)
            found[proposals][1] += res.valid
            if not proposals:
                assert res.starts["proposal"] == [0, 0]
    assert found[True][0] > found[False][0] and found[True][1] > 3 * found[False][1]


def test_sphere_gaps_are_exact_near_the_object_and_a_bound_far_from_it(dlr):
    """Starts._sphere_gaps: the signed distance minus the radius where that
    is below SPHERE_GAP_EXACT, a lower bound of it (and itself above the
    threshold) elsewhere."""
    from handplanner.candidates import Problem
    from handplanner.starts import SPHERE_GAP_EXACT, Starts

    obj = GraspObject.load("mug")
    problem = Problem(obj, dlr, 0.5, ["precision4"])
    rng = np.random.default_rng(0)
    centres = problem.com + rng.normal(size=(3000, 3)) * 0.06
    radii = rng.uniform(0.0, 0.01, len(centres))
    exact = obj.signed_distance(centres) - radii
    gaps = Starts(problem)._sphere_gaps(centres, radii)
    near = exact < SPHERE_GAP_EXACT
    assert near.sum() > 500 and (~near).sum() > 500
    assert np.allclose(gaps[near], exact[near], atol=1e-12)
    assert np.all(gaps <= exact + 1e-12)
    assert np.all(gaps[~near] >= SPHERE_GAP_EXACT - 1e-12)  # no threshold below it changes


def test_proposals_start_clear_of_the_object(dlr):
    """Every proposal's start (its fingers opened along the closing) is free
    of the object and of self-collision, on a thin-walled bowl too (where a
    thumb inside un-curls into the wall at the full opening)."""
    from handplanner.candidates import Problem
    from handplanner.starts import Starts

    for name in ("bowl", "mug"):
        obj = GraspObject.load(name)
        problem = Problem(obj, dlr, float(obj.mu), ["precision4"])
        starts = Starts(problem)
        problem.warm_up()
        starts.prepare(0)
        rng = np.random.default_rng(1)
        made = 0
        for _ in range(12):
            x = starts.propose(rng, "precision4")
            if x is None:
                continue
            made += 1
            q = problem.preshape_for("precision4", x).q()
            T = problem.pose("precision4", x)
            assert not dlr.self_collision(q)
            assert np.min(problem.distance.compute(q, T, max_distance=0.005)) > 0.0
            assert problem.evaluate("precision4", x).reason != "preshape collides"
        assert made >= 3, name


def _index_closing(dlr):
    """precision4's start q, the index finger's row k, its tip centre after t
    rad of closing (tip(t)) and its tip radius."""
    ps = dlr.preshape("precision4")
    q = ps.q()
    k = [f.name for f in dlr.fingers].index("index")
    direction = np.zeros(len(q))
    for j in dlr.fingers[k].joints:
        if ps.closing.get(j, 0):
            direction[dlr.joint_index(j)] = ps.closing[j]

    def tip(t: float) -> np.ndarray:
        return dlr.fingertip_positions(np.clip(q + t * direction, dlr.lower_q, dlr.upper_q))[k]

    return q, k, tip, dlr.fingers[k].tip_radius


def test_closing_contacts_sweep_the_tips_along_the_closing(dlr):
    """Starts._closing_contacts on a wall placed across the index tip's
    path: the tip sphere touches it at closing step t_wall = 0.25 rad,
    between the sweep's steps 0.2 and 0.3, so the prediction is where the
    sphere first touches (the tangent point, to the bisection's resolution
    of 0.1 / 2^PREDICT_BISECTIONS rad); a wall beyond the swept travel
    predicts nothing."""
    from handplanner.candidates import Problem
    from handplanner.starts import PREDICT_BISECTIONS, PREDICT_STEPS, PREDICT_TRAVEL, Starts

    assert np.isclose(PREDICT_TRAVEL / PREDICT_STEPS, 0.1)
    q, k, tip, r = _index_closing(dlr)
    resolution = 0.1 / 2**PREDICT_BISECTIONS
    for t_wall in (0.25, PREDICT_TRAVEL + 0.15):
        v = tip(t_wall + 0.01) - tip(t_wall - 0.01)
        v /= np.linalg.norm(v)
        # a 20 cm slab whose face, normal -v, is tangent to the tip sphere at t_wall
        face = tip(t_wall) + r * v
        slab = trimesh.creation.box(extents=(0.2, 0.2, 0.05))
        R = _rotation_between(np.array([0.0, 0.0, -1.0]), -v)  # the slab's -z face turned to face the tip
        slab.apply_transform(np.block([[R, (face + 0.025 * v)[:, None]], [np.zeros((1, 3)), np.ones((1, 1))]]))
        obj = GraspObject.from_mesh(slab, name="wall")
        pts, nrm = Starts(Problem(obj, dlr, 0.5, ["precision4"]))._closing_contacts("precision4", q, pin.SE3.Identity(), [k])
        if t_wall > PREDICT_TRAVEL:
            assert len(pts) == 0
            continue
        assert len(pts) == 1
        # within one bisection bracket of the tangent point (the tip moves
        # |tip(t + resolution) - tip(t)| in a bracket)
        bound = np.linalg.norm(tip(t_wall + resolution) - tip(t_wall))
        assert np.linalg.norm(pts[0] - face) <= bound + 1e-6
        assert np.allclose(nrm[0], -v, atol=1e-6)


def test_closing_contacts_on_an_edge_predict_the_spheres_normal(dlr):
    """A wall whose edge the index tip sweeps onto: at closing step 0.3 rad
    the tip centre is 0.6 r short of the wall's face plane and 0.5 r beside
    the wall (0.78 r from the edge), and at 0.2 rad more than r from the
    wall. The predicted contact is where the sphere first touches the edge,
    t* with dist(tip(t*), edge line) = r (solved here with brentq), and its
    normal the touching sphere's, from the edge point toward the centre (as
    closing.contact_normals gives it: 60 deg from the face normal), not the
    edge's pseudo-normal (45 deg) nor the normal at step 0.3 (40 deg)."""
    from scipy.optimize import brentq

    from handplanner.candidates import Problem
    from handplanner.starts import PREDICT_BISECTIONS, PREDICT_STEPS, PREDICT_TRAVEL, Starts

    assert np.isclose(PREDICT_TRAVEL / PREDICT_STEPS, 0.1)
    q, k, tip, r = _index_closing(dlr)
    c = tip(0.3)
    v = tip(0.31) - tip(0.29)
    v /= np.linalg.norm(v)
    # a 20 cm slab, its -z face (normal -v) 0.6 r ahead of the centre, its
    # -y side (normal -u) 0.5 r beside it
    slab = trimesh.creation.box(extents=(0.2, 0.2, 0.05))
    R = _rotation_between(np.array([0.0, 0.0, -1.0]), -v)
    u, w = R[:, 1], R[:, 0]  # w: along the edge
    centre = c + (0.6 * r + 0.025) * v + (0.5 * r + 0.1) * u
    slab.apply_transform(np.block([[R, centre[:, None]], [np.zeros((1, 3)), np.ones((1, 1))]]))
    obj = GraspObject.from_mesh(slab, name="edge")
    assert obj.signed_distance(tip(0.2)[None])[0] > r  # the step before does not touch
    edge_point = c + 0.6 * r * v + 0.5 * r * u

    def on_edge(t: float) -> np.ndarray:
        """The edge line's point nearest the tip centre at t."""
        return edge_point + ((tip(t) - edge_point) @ w) * w

    t_star = brentq(lambda t: np.linalg.norm(tip(t) - on_edge(t)) - r, 0.2, 0.3, xtol=1e-12)
    # the sphere meets the edge before its face or side (so the edge is the contact)
    assert (on_edge(t_star) - tip(t_star)) @ v > 0 and (on_edge(t_star) - tip(t_star)) @ u > 0
    pts, nrm = Starts(Problem(obj, dlr, 0.5, ["precision4"]))._closing_contacts("precision4", q, pin.SE3.Identity(), [k])
    assert len(pts) == 1
    bound = np.linalg.norm(tip(t_star + 0.1 / 2**PREDICT_BISECTIONS) - tip(t_star))
    assert np.linalg.norm(pts[0] - on_edge(t_star)) <= bound + 1e-6
    expected = (tip(t_star) - on_edge(t_star)) / r
    assert np.degrees(np.arccos(np.clip(nrm[0] @ expected, -1, 1))) < np.degrees(bound / r) + 0.1
    pseudo = -(u + v) / np.sqrt(2.0)  # the edge's pseudo-normal, 45 deg from each face
    assert np.degrees(np.arccos(expected @ pseudo)) > 3 * (np.degrees(bound / r) + 0.1)


def test_slide_off_edges_moves_an_edge_contact_onto_the_face():
    """closing.slide_off_edges on a 4 cm box: a fingertip sphere (r = 10.5
    mm) on the top face 1 mm from an edge is fragile (a 4 mm shift over the
    edge turns its normal by atan(3 / 10.5) = 16 deg > 15 deg). It slides
    straight away from that edge, stays on the top face (normal +z, centre r
    above it), and ends at least shift - r tan(15 deg) = 1.19 mm from the
    edge, where a 4 mm shift turns its normal by at most 15 deg; a sphere at
    the face's centre stays."""
    from handplanner.closing import contact_spread, slide_off_edges

    obj = GraspObject(trimesh.creation.box(extents=(0.04, 0.04, 0.04)), name="box")
    r, shift, limit = 0.0105, 4e-3, math.radians(15.0)
    centres = np.array([[0.019, 0.003, 0.02 + r], [0.0, 0.0, 0.02 + r]])
    normals = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    before = contact_spread(obj, centres, normals, shift, 8)
    assert before[0] > limit and before[1] < 1e-6
    moved, n, ok = slide_off_edges(obj, centres, normals, [r, r], shift, limit)
    assert ok.all()
    np.testing.assert_allclose(moved[1], centres[1], atol=1e-12)
    np.testing.assert_allclose(n, normals, atol=1e-6)
    np.testing.assert_allclose(moved[:, 2], 0.02 + r, atol=1e-6)
    assert abs(moved[0, 1] - centres[0, 1]) < 1e-6  # away from the x edge, not along it
    assert 0.02 - moved[0, 0] >= shift - r * math.tan(limit) - 1e-6
    assert moved[0, 0] < centres[0, 0]
    assert contact_spread(obj, moved, n, shift, 8)[0] <= limit + 1e-9


def test_slide_off_edges_moves_a_corner_contact_away_from_both_edges():
    """The same box, the sphere on the top face 1 mm from two edges (the
    corner at x = y = 2 cm): it slides away from both, onto the top face,
    at least 1.19 mm (shift - r tan 15 deg) from each edge."""
    from handplanner.closing import contact_spread, slide_off_edges

    obj = GraspObject(trimesh.creation.box(extents=(0.04, 0.04, 0.04)), name="box")
    r, shift, limit = 0.0105, 4e-3, math.radians(15.0)
    c = np.array([[0.019, 0.019, 0.02 + r]])
    n0 = np.array([[0.0, 0.0, 1.0]])
    assert contact_spread(obj, c, n0, shift, 8)[0] > limit
    moved, n, ok = slide_off_edges(obj, c, n0, [r], shift, limit)
    assert ok[0]
    np.testing.assert_allclose(n[0], [0.0, 0.0, 1.0], atol=1e-6)
    assert abs(moved[0, 2] - (0.02 + r)) < 1e-6
    assert np.all(0.02 - moved[0, :2] >= shift - r * math.tan(limit) - 1e-6)
    assert contact_spread(obj, moved, n, shift, 8)[0] <= limit + 1e-9


def test_slides_turn_fragile_candidates_into_valid_grasps(dlr, monkeypatch):
    """The slide (Starts.slide) on two small generated objects of unseen
    seeds within 100 candidates: more valid grasps than without it
    (SLIDES = 0), every one passing the independent checks, and the
    candidates still counted once each."""
    import handplanner.planner as planner

    valid = {}
    for slides in (0, planner.SLIDES):
        monkeypatch.setattr(planner, "SLIDES", slides)
        valid[slides] = 0
        for seed in (5008, 5009):
            obj = irregular(seed, size=(0.05, 0.07))
            res = plan(obj, dlr, n=2, time_budget=1e9, seed=0, evaluations=100)
            assert res.valid + sum(res.reasons.values()) == res.evaluated == 100
            valid[slides] += res.valid
            if slides:
                assert res.slides[0] > 0
                for g in res:
                    recheck(g, dlr, obj)
                    recheck_execution(g, dlr, obj)
            else:
                assert res.slides == [0, 0]
    assert valid[planner.SLIDES] > valid[0], valid


@pytest.mark.parametrize("hand_name, seed", [("dlr_hand_ii", 3), ("allegro_right", 11)])
def test_a_power_closing_wraps_the_fingers_beyond_a_touching_phalanx(dlr, hand_name, seed):
    """close_fingers(use_links=True, wrap=2) on the bundled cylinder, from
    power postures where a phalanx touches before its fingertip: the joints
    that move the touching link keep their values, the finger's joints
    beyond it close on (in their closing sense, to a further contact),
    the contacts of the first stage are kept, and every contact lies on the
    surface (trimesh) and no link goes more than 1 mm deep; the wrap counts
    no finger twice (its sphere and the link carrying it, the Allegro's
    distal box, both as contacts, where the first stage had one)."""
    from handplanner.candidates import Problem
    from handplanner.closing import close_fingers

    hand = dlr if hand_name == "dlr_hand_ii" else Hand.load(hand_name)
    obj = GraspObject.load("cylinder")
    problem = Problem(obj, hand, 0.5, ["power"])
    ps = problem.preshapes["power"]
    geom_finger, geom_tip, geom_tip_side = hand.finger_geometries
    # per finger, the links that carry its fingertip sphere (the Allegro's distal box)
    tip_links = {f.name: {hand.geometry_links[i] for i in np.flatnonzero((geom_finger == k) & geom_tip_side & ~geom_tip)}
                 for k, f in enumerate(hand.fingers)}
    rng = np.random.default_rng(seed)
    directions = np.vstack([problem.axes.T, -problem.axes.T])
    names = [f.name for f in hand.fingers]
    wrapped = 0
    for _ in range(60):
        T = problem.pose("power", problem.random_posture(rng, directions, "power"))
        one = close_fingers(hand, obj, ps, T, 0.5, distance=problem.distance, use_links=True)
        if one.contacts is None or one.link_contacts:
            continue
        links = [lab for lab in one.contacts.labels if lab not in names and lab != "palm"
                 and lab not in one.tip_links.values()]
        if not links:
            continue
        two = close_fingers(hand, obj, ps, T, 0.5, distance=problem.distance, use_links=True, wrap=2)
        assert set(one.contacts.labels) <= set(two.contacts.labels)
        closing = np.array([ps.closing[j] for j in hand.joint_names], float)
        dq = (two.q - one.q)[[hand.joint_index(j) for j in hand.joint_names]] * closing
        assert dq.min() >= -1e-9  # nothing opens
        for lab in links:  # the joints moving a touching link hold
            j = hand.model.frames[hand.model.getFrameId(lab)].parentJoint
            while j > 0:
                name = hand.model.names[j]
                if name in hand.joint_names:
                    assert abs(two.q[hand.joint_index(name)] - one.q[hand.joint_index(name)]) < 1e-12, (lab, name)
                j = hand.model.parents[j]
        if dq.max() > 1e-3:
            wrapped += 1
            assert len(two.contacts.labels) > len(one.contacts.labels)
        def doubled(closure):  # fingers whose sphere and the link carrying it are both contacts
            return {f for f, carriers in tip_links.items()
                    if f in closure.contacts.labels and carriers & set(closure.contacts.labels)}

        assert doubled(two) <= doubled(one), (two.contacts.labels, one.contacts.labels)
        _, dist, _ = trimesh.proximity.closest_point(obj.mesh, two.contacts.positions)
        assert dist.max() <= 1e-3
        # no link goes deeper than 1 mm that was not as deep before (the
        # palm of a random posture may start there)
        d1, d2 = problem.distance.compute(one.q, T), problem.distance.compute(two.q, T)
        assert np.all(d2 >= np.minimum(d1, -1e-3) - 1e-9)
    assert wrapped >= 3, wrapped


def test_plan_without_proposals_slides_its_candidates(dlr):
    """plan(proposals=False), the random-posture search alone, still slides
    fragile candidates off their edges (the link spheres a slide checks were
    prepared only with the proposals: it raised AttributeError on the first
    slide), and counts every candidate once."""
    res = plan(GraspObject.load("box"), dlr, n=3, time_budget=1e9, seed=0, evaluations=150,
               options=PlanOptions(proposals=False))
    assert res.starts["proposal"] == [0, 0]
    assert res.slides[0] > 0
    assert res.valid + sum(res.reasons.values()) == res.evaluated == 150



def test_proposals_roll_the_fingers_along_a_small_object(dlr):
    """On a 6 x 2.5 x 2.5 cm bar, a chord across its 2.5 cm width with the
    middle finger as the thumb's partner: the index and ring fingertips,
    21-26 mm to either side of the middle's, land on the bar only when the
    fingers' row lies along its 6 cm axis. _contact_set rolls the hand
    there: at least one neighbour contact is predicted (at least one side
    is within the bar wherever along it the chord is), on the partner's
    face, as far across the chord from the partner's sphere as the
    fingertips are apart. (Rolled for
    clearance alone, as before, 28 of these 79 chords had none.)"""
    from handplanner.candidates import Problem
    from handplanner.starts import Starts

    obj = GraspObject.from_mesh(trimesh.creation.box((0.06, 0.025, 0.025)), name="bar")
    problem = Starts(Problem(obj, dlr, 0.5, ["precision4"]))
    problem.prepare(0)
    ts, tips, points, partners = problem.tables["precision4"]
    middle = [f.name for f in dlr.fingers].index("middle")
    # each neighbour's offset from the middle fingertip across the
    # thumb-middle line, along the closing (the fingers converge as they close)
    th = problem.thumb_index
    axis = tips[:, middle] - tips[:, th]
    axis /= np.linalg.norm(axis, axis=1)[:, None]
    across = []
    for m in partners:
        if m != middle:
            off = tips[:, m] - tips[:, middle]
            across.append(np.linalg.norm(off - np.sum(off * axis, axis=1)[:, None] * axis, axis=1))
    lo, hi = float(np.min(across)), float(np.max(across))
    rng = np.random.default_rng(0)
    counted = with_neighbour = 0
    for _ in range(400):
        c = problem._contact_set(rng, "precision4", problem.chords, ts, tips, points, partners)
        if c is None or c["partner"] != middle:
            continue
        p1, p2 = c["points"][:2]
        a = (c["c2"] - c["c1"]) / np.linalg.norm(c["c2"] - c["c1"])  # the chord between the sphere centres
        if abs(a[0]) > 0.2 or abs(p2[0]) > 0.02:  # across the width, the partner's contact within 2 cm of the middle
            continue
        counted += 1
        with_neighbour += bool(c["neighbours"])
        face = np.argmax(np.abs(c["normals"][1]))
        sides = []
        for p, n in zip(c["points"][2:], c["normals"][2:]):
            assert np.argmax(np.abs(n)) == face and np.sign(n[face]) == np.sign(c["normals"][1][face])
            # moved as the partner's tip was: as far from it across the chord
            # as the fingertips are across the thumb-middle line
            d = (p - c["c2"]) - ((p - c["c2"]) @ a) * a  # from the partner's sphere centre
            assert lo - 1e-3 <= np.linalg.norm(d) <= hi + 1e-3, (np.linalg.norm(d), lo, hi)
            sides.append(d)
        if len(sides) == 2:  # index and ring: on either side of the middle finger
            assert sides[0] @ sides[1] < 0
    assert counted >= 10, counted
    assert with_neighbour == counted, (with_neighbour, counted)


def test_a_hand_with_fingertip_geometry_only_plans_with_and_without_proposals(tmp_path):
    """A URDF hand whose only collision geometry is its fingertip spheres
    (no link may stay off the object: the proposals' and slides' link
    spheres are none) plans with and without proposals, every candidate
    counted once, every grasp passing the independent checks. (The sphere
    tables raised ValueError on such a hand.)"""
    body = (urdf_finger("a", (0.0, 0.025, 0.03), (0, 0, 0), links=False)
            + urdf_finger("b", (0.0, -0.025, 0.03), (0, 0, 0), links=False)
            + urdf_finger("t", (0.06, 0.0, 0.0), (0, 0, math.pi), links=False))
    path = tmp_path / "tipsonly.urdf"
    path.write_text('<robot name="tipsonly">' + urdf_link("palm") + "".join(body) + "</robot>")
    hand = Hand.from_urdf(path)
    obj = GraspObject.load("cylinder", scale=0.6)
    for proposals in (False, True):
        res = plan(obj, hand, n=3, time_budget=1e9, seed=0, evaluations=20,
                       options=PlanOptions(proposals=proposals))
        assert res.valid + sum(res.reasons.values()) == res.evaluated == 20
        for g in res:
            recheck(g, hand, obj)


def test_distinct_set_agrees_with_the_pairwise_test(dlr):
    """_DistinctSet.add (every kept grasp at once, the angle by its trace)
    against a pairwise test (one pair at a time, the angle by acos): the
    same grasps are kept, and both outcomes occur."""
    from types import SimpleNamespace

    from handplanner.planner import MIN_JOINT_DISTANCE, MIN_ROTATION, MIN_TRANSLATION, _DistinctSet

    def _distinct(g, others):
        for o in others:
            dt = np.linalg.norm(g.transform_hand_to_object.translation - o.transform_hand_to_object.translation)
            Rrel = g.transform_hand_to_object.rotation.T @ o.transform_hand_to_object.rotation
            angle = math.acos(max(-1.0, min(1.0, (np.trace(Rrel) - 1) / 2)))
            dq = max(abs(g.joint_values[j] - o.joint_values.get(j, 0.0)) for j in g.joint_values)
            if dt < MIN_TRANSLATION and angle < MIN_ROTATION and dq < MIN_JOINT_DISTANCE:
                return False
        return True

    rng = np.random.default_rng(0)
    joints = list(dlr.joint_values(dlr.neutral()))
    kept, fast, outcomes = [], _DistinctSet(dlr), set()
    for _ in range(400):
        T = pin.SE3(pin.exp3(rng.normal(size=3) * 0.15), rng.normal(size=3) * 0.008)
        g = SimpleNamespace(transform_hand_to_object=T,
                            joint_values={j: float(v) for j, v in zip(joints, rng.normal(size=len(joints)) * 0.12)})
        slow = _distinct(g, kept)
        if slow:
            kept.append(g)
        assert fast.add(g) == slow
        outcomes.add(slow)
    assert outcomes == {True, False} and len(fast) == len(kept)


def test_walks_keep_the_contacts_that_posture_moves_lose(dlr, monkeypatch):
    """Walks (Starts.walk: one fingertip of a valid grasp moved over the
    surface to a robust spot, the others held) on a small generated object
    of an unseen seed within 120 candidates: a walk's start is valid far
    more often than a random posture's, the walked grasps pass the
    independent checks, and with WALK_CHOICES = 0 (no walk reaches) there
    are none in 80 (the first valid grasp, after which walks are tried,
    comes within a few candidates)."""
    import handplanner.starts as starts

    obj = irregular(5013, size=(0.05, 0.06))
    for choices, budget in ((0, 80), (starts.WALK_CHOICES, 120)):
        monkeypatch.setattr(starts, "WALK_CHOICES", choices)
        res = plan(obj, dlr, n=1000, time_budget=1e9, seed=0, evaluations=budget)
        assert res.valid + sum(res.reasons.values()) == res.evaluated == budget
        assert res.first_valid is not None and res.first_valid < budget // 2
        walked = [g for g in res if g.stats.get("walked")]
        if not choices:
            assert res.starts["walk"] == [0, 0] and not walked
            continue
        (walks, walk_valid), (randoms, random_valid) = res.starts["walk"], res.starts["random"]
        assert walks >= 10 and walked
        assert walk_valid / walks >= 0.2 > random_valid / max(randoms, 1), res.starts
        for g in walked[:3]:
            recheck(g, dlr, obj)
            recheck_execution(g, dlr, obj)
