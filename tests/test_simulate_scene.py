"""MuJoCo in a world (issue 35): the table, obstacles and gravity in the
scene, the object resting on the table, the hand's root on world-axis
slides lifting a planned grasp, and the lift protocol's rules."""

from __future__ import annotations

import copy
import json
import math
import types

import numpy as np
import pinocchio as pin
import pytest

mujoco = pytest.importorskip("mujoco")

import trimesh  # noqa: E402

from handplanner.errors import InputError  # noqa: E402
from handplanner.planner import plan  # noqa: E402
from handplanner import simulate as sim  # noqa: E402
from handplanner.world import World, translation  # noqa: E402

#: Where the hand waits, far above the object, when a test needs it out of the way [m, world].
ABOVE = 0.5


@pytest.fixture(scope="module")
def world(cylinder):
    return World.on_table(cylinder, 0)


@pytest.fixture(scope="module")
def scene(dlr, cylinder, world):
    return sim.Scene(dlr, cylinder, world=world)


@pytest.fixture(scope="module")
def grasp(dlr, cylinder, world):
    gs = plan(cylinder, dlr, 1, evaluations=50, time_budget=1e6, seed=0, scene=world)
    assert len(gs) == 1
    return gs[0]


def _open(grasp):
    """The grasp with the hand left open: grasp and squeeze at the pregrasp."""
    g = copy.copy(grasp)
    g.joint_values = g.squeeze = dict(grasp.pregrasp)
    return g


def _hand_at(world, T_hand_to_world):
    """A stand-in grasp putting the hand's root at ``T_hand_to_world``."""
    T = world.transform_world_to_object @ T_hand_to_world
    return types.SimpleNamespace(transform_hand_to_object=pin.SE3(T[:3, :3], T[:3, 3]))


def test_the_scene_is_the_world_and_the_object_rests_on_its_table(dlr, cylinder, world):
    w = World.on_table(cylinder, 0)
    w.add_box([0.04, 0.05, 0.06], translation(0.3, 0.0, 0.03), name="box")
    w.add_sphere(0.02, [0.0, 0.3, 0.02])
    Rm = pin.rpy.rpyToMatrix(0.3, -0.2, 0.5)
    Tm = translation(-0.3, 0.0, 0.05)
    Tm[:3, :3] = Rm
    w.add_mesh(trimesh.creation.box([0.03, 0.04, 0.05]), Tm, name="crate")
    s = sim.Scene(dlr, cylinder, world=w)
    m, d = s.model, s.data
    assert np.allclose(m.opt.gravity, [0, 0, -9.81])
    table = m.geom("table")
    assert m.geom_type[table.id] == mujoco.mjtGeom.mjGEOM_PLANE and m.geom_bodyid[table.id] == 0
    # the hand out of the way, a rotated root: its slides move it along the world's axes
    T = translation(0.0, 0.0, ABOVE)
    T[:3, :3] = pin.rpy.rpyToMatrix(0.4, 0.9, -1.2)
    s.set_grasp(_hand_at(w, T), mu=0.5)
    s.set_posture({j: 0.0 for j in dlr.joint_names})
    assert np.allclose(d.xpos[s.root_id], T[:3, 3]) and np.allclose(d.xmat[s.root_id].reshape(3, 3), T[:3, :3])
    for k in range(3):
        d.qpos[s.slide_qadr] = 0.0
        d.qpos[s.slide_qadr[k]] = 0.01
        mujoco.mj_kinematics(m, d)
        assert np.allclose(d.xpos[s.root_id] - T[:3, 3], 0.01 * np.eye(3)[k], atol=1e-12)
    s.set_posture({j: 0.0 for j in dlr.joint_names})
    # the object at its world pose, on the table
    M = w.transform_object_to_world
    assert np.allclose(d.xpos[s.object_id], M[:3, 3]) and np.allclose(d.xmat[s.object_id].reshape(3, 3), M[:3, :3])
    # the obstacles at their world poses: box and sphere by size, the mesh by its vertices
    assert np.allclose(m.geom_size[m.geom("box").id], [0.02, 0.025, 0.03])
    assert np.allclose(d.geom_xpos[m.geom("box").id], [0.3, 0.0, 0.03])
    assert np.isclose(m.geom_size[m.geom("sphere1").id][0], 0.02)
    assert np.allclose(d.geom_xpos[m.geom("sphere1").id], [0.0, 0.3, 0.02])
    g = m.geom("crate_part0").id
    mesh = m.geom_dataid[g]
    v = m.mesh_vert[m.mesh_vertadr[mesh]:m.mesh_vertadr[mesh] + m.mesh_vertnum[mesh]]
    world_v = v @ d.geom_xmat[g].reshape(3, 3).T + d.geom_xpos[g]
    expected = trimesh.creation.box([0.03, 0.04, 0.05]).vertices @ Rm.T + Tm[:3, 3]
    assert np.allclose(np.sort(world_v, axis=0), np.sort(expected, axis=0), atol=1e-9)
    # gravity on, 1 s: the object stays put; the hand's weight is compensated
    p0, q0 = s.object_pose()
    for _ in range(int(round(1.0 / m.opt.timestep))):
        mujoco.mj_step(m, d)
    p1, q1 = s.object_pose()
    assert np.linalg.norm(p1 - p0) < 1e-3 and sim._rotation_angle(q0, q1) < math.radians(0.5)
    assert np.all(np.abs(d.actuator_force[s.slide_ctrl]) < 0.01 * 9.81 * m.body_subtreemass[s.root_id])


def test_a_planned_grasp_lifts_the_object_10_cm(dlr, cylinder, world, scene, grasp):
    opt = scene.options
    r = sim.simulate_grasp(grasp, scene=scene, record=True)
    assert r.lifted and r.held, r.reason
    assert r.reason == "" and r.world_penetration <= opt.max_penetration
    assert abs(r.lift_height - opt.lift_height) < 0.01  # the commanded 10 cm, the grip's give aside
    assert r.lift_displacement < 0.01 and r.lift_rotation < math.radians(5)
    # the recording: the closing and the lift, the root rising the commanded height
    roots = np.array(r.trajectory["root"])
    assert len(roots) == len(r.trajectory["frames"])
    assert abs((roots[-1] - roots[0])[2] - opt.lift_height) < 2e-3 and np.linalg.norm((roots[-1] - roots[0])[:2]) < 2e-3
    d = json.loads(json.dumps(r.to_dict()))
    assert d["lifted"] is True and d["lift_height"] == pytest.approx(r.lift_height)
    assert {"lift_displacement", "lift_rotation", "world_penetration"} <= set(d)
    # simulate() with world= compiles its own scene: the same outcome
    (again,) = sim.simulate([grasp], cylinder, dlr, world=world)
    a, b = again.to_dict(), r.to_dict()
    a.pop("elapsed"), b.pop("elapsed")
    assert a == b


def test_workers_and_noise_trials_in_a_world(dlr, cylinder, world, scene, grasp, monkeypatch):
    from handplanner import simulate_workers

    seen = {}

    def serial(items, workers, simulate_one, scene_kwargs, grasp_kwargs, progress=None):
        # the pool's workers build Scene(hand, obj, **scene_kwargs): the world goes with it
        seen.update(scene_kwargs)
        return [simulate_one(g, scene=sim.Scene(h, o, **scene_kwargs), **grasp_kwargs) for g, o, h in items]

    monkeypatch.setattr(simulate_workers, "run", serial)
    a, b = sim.simulate([grasp, _open(grasp)], cylinder, dlr, world=world, workers=2)
    assert seen["world"] is world and a.lifted and not b.lifted
    r = sim.simulate_grasp(grasp, scene=scene, pose_noise=(0.002, 0.02), trials=2)
    assert len(r.trials) == 2 and all(t["lifted"] == t["held"] for t in r.trials)
    assert r.held_share == np.mean([t["lifted"] for t in r.trials])


def test_an_open_hand_leaves_the_object_on_the_table(scene, grasp):
    r = sim.simulate_grasp(_open(grasp), scene=scene)
    assert r.lifted is False and not r.held
    assert abs(r.lift_height) < 0.005 and r.reason.startswith("not lifted")


def test_without_a_table_the_object_falls_out_of_an_open_hand(dlr, cylinder, world, grasp):
    w = World(world.transform_object_to_world, table_height=None)
    s = sim.Scene(dlr, cylinder, world=w)
    r = sim.simulate_grasp(_open(grasp), scene=s)
    assert not r.lifted and r.contacts == 0
    t = 2 * s.options.stage_time  # free fall while the hand closes: g t^2 / 2
    assert r.closing_displacement == pytest.approx(0.5 * 9.81 * t**2, rel=0.02)


def test_a_hand_in_an_obstacle_fails_before_it_starts(dlr, cylinder, world, grasp):
    T = world.transform_object_to_world @ grasp.transform_hand_to_object.homogeneous
    w = World.on_table(cylinder, 0).add_sphere(0.02, T[:3, 3], name="post")  # inside the palm
    r = sim.simulate_grasp(grasp, cylinder, dlr, world=w)
    assert not r.lifted and r.lift_height is None and r.world_penetration > 0.01
    assert "penetrates the world" in r.reason and "post" in r.reason


def test_bad_input_is_a_clear_error(dlr, cylinder, world, scene, grasp):
    with pytest.raises(InputError, match="not a handplanner.World"):
        sim.simulate_grasp(grasp, cylinder, dlr, world="table")
    with pytest.raises(InputError, match="not a handplanner.World"):
        sim.Scene(dlr, cylinder, world=3)
    with pytest.raises(InputError, match="not a handplanner.World"):
        sim.simulate([grasp], cylinder, dlr, world=[world])
    with pytest.raises(InputError, match="belong to the scene"):
        sim.simulate_grasp(grasp, scene=scene, world=world)
    with pytest.raises(InputError, match="in a world"):
        sim.simulate_grasp(grasp, scene=scene, bisect=True)
    with pytest.raises(InputError, match="in a world"):
        sim.simulate([grasp], cylinder, dlr, world=world, ows_samples=4)
    with pytest.raises(InputError, match="one object"):
        sim.simulate([grasp, grasp], [cylinder, copy.copy(cylinder)], dlr, world=world)


def test_a_plan_on_the_table_is_re_ranked_by_lifting(dlr, cylinder):
    """rerank() of a plan(scene=world) replays its grasps in that world:
    every replayed grasp was lifted or not (no pushes), the lifted first."""
    from handplanner import World, plan
    from handplanner.simulate import rerank

    world = World.on_table(cylinder, 0)
    res = plan(cylinder, dlr, 2, evaluations=40, time_budget=1e6, seed=0, scene=world)
    assert res.world is world and len(res) >= 1
    rerank(res)
    assert res.simulated >= len(res)
    sims = [g.simulation for g in res]
    assert all(s["lifted"] is not None and s["held"] == s["lifted"] and not s["directions"] for s in sims)
    assert [s["held"] for s in sims] == sorted((s["held"] for s in sims), reverse=True)
