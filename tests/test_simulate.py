"""MuJoCo validation (issue 14): the scene against the models it is built
from, the pushes against rigid-body mechanics, the protocol's rules on
grasps made to fail, and the command line / database paths."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import os
import sqlite3

import numpy as np
import pinocchio as pin
import pytest

mujoco = pytest.importorskip("mujoco")

from handplanner import Grasp, GraspObject  # noqa: E402
from handplanner.cli import main  # noqa: E402
from handplanner.planner import plan  # noqa: E402
from handplanner import simulate as sim  # noqa: E402
from handplanner import viz  # noqa: E402


@pytest.fixture(scope="module")
def grasps(dlr, cylinder):
    gs = plan(cylinder, dlr, n=2, time_budget=300, seed=0, evaluations=150)
    assert len(gs) == 2
    return gs


@pytest.fixture(scope="module")
def scene(dlr, cylinder):
    return sim.Scene(dlr, cylinder)


def test_scene_matches_the_hand_and_object(dlr, cylinder, scene, grasps):
    m = scene.model
    # the object: a free body with the mesh's mass properties (trimesh, independently)
    mp = cylinder.mesh.mass_properties
    b = scene.object_id
    assert m.body_mass[b] == pytest.approx(cylinder.mass, rel=1e-9)
    assert m.body_ipos[b] == pytest.approx(np.asarray(mp["center_mass"]), abs=1e-9)
    I_mj = np.sort(m.body_inertia[b])
    I_tm = np.sort(np.linalg.eigvalsh(np.asarray(mp["inertia"]) * cylinder.mass / mp["mass"]))
    np.testing.assert_allclose(I_mj, I_tm, rtol=1e-6)
    assert m.jnt_type[m.joint("object_free").id] == mujoco.mjtJoint.mjJNT_FREE
    # protocol options
    assert np.all(m.opt.gravity == 0) and m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert m.opt.impratio == 10 and m.opt.noslip_iterations == 2
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert np.all(m.geom_condim == 3)
    # actuators: one position actuator per independent joint, K and torque limit of the description
    assert m.nu == len(dlr.joint_names)
    for i in range(m.nu):
        j = m.actuator(i).name
        assert m.actuator_gainprm[i, 0] == pytest.approx(dlr.joint_stiffness[j])
        assert m.actuator_biasprm[i, 1] == pytest.approx(-dlr.joint_stiffness[j])
        assert m.actuator_forcerange[i] == pytest.approx([-dlr.torque_limits[j], dlr.torque_limits[j]])
        assert m.jnt_qposadr[m.actuator_trnid[i, 0]] == scene.hand_qadr[j]
    # coupled joints as joint equalities with the URDF's multiplier and offset
    assert m.neq == len(dlr.coupled)
    for e in range(m.neq):
        mimic, src = m.joint(m.eq_obj1id[e]).name, m.joint(m.eq_obj2id[e]).name
        assert dlr.coupled[mimic][0] == src
        assert m.eq_data[e, :2] == pytest.approx([dlr.coupled[mimic][2], dlr.coupled[mimic][1]])
    # URDF damping and friction ignored
    assert np.all(m.dof_damping == 0) and np.all(m.dof_frictionloss == 0)
    # self-collision excluded for the thumb mount and up to two joints apart
    excluded = {frozenset((m.body(m.exclude_signature[k] >> 16).name, m.body(m.exclude_signature[k] & 0xFFFF).name))
                for k in range(m.nexclude)}
    assert frozenset(("thumb_mount", "thumb_proximal")) in excluded
    assert frozenset(("index_proximal", "index_distal")) in excluded
    assert frozenset(("index_distal", "middle_distal")) not in excluded
    # the root at transform_hand_to_object, fingers at the joint values: the
    # fingertip frames where Pinocchio puts them
    g = grasps[0]
    scene.set_grasp(g)
    scene.set_posture(g.joint_values)
    T = g.transform_hand_to_object
    tips = dlr.fingertip_positions(dlr.configuration(g.joint_values), T)
    for f, p in zip(dlr.fingers, tips):
        assert scene.data.xpos[m.body(f.tip_frame).id] == pytest.approx(p, abs=1e-9)
    assert np.all(m.geom_friction[:, 0] == g.contacts.mu)
    # the actuators at the grasp's joint_stiffness (its squeeze's targets
    # are for it), the damping time the options'; a grasp without one at the hand's
    assert g.joint_stiffness is not None
    assert any(g.joint_stiffness[j] < dlr.joint_stiffness[j] for j in dlr.joint_names)
    for i in range(m.nu):
        j = m.actuator(i).name
        assert m.actuator_gainprm[i, 0] == pytest.approx(g.joint_stiffness[j])
        assert m.actuator_biasprm[i, 1] == pytest.approx(-g.joint_stiffness[j])
        assert m.actuator_biasprm[i, 2] == pytest.approx(-scene.options.damping_time * g.joint_stiffness[j])
    scene.set_grasp(dataclasses.replace(g, joint_stiffness=None))
    assert [m.actuator_gainprm[i, 0] for i in range(m.nu)] == pytest.approx(
        [dlr.joint_stiffness[m.actuator(i).name] for i in range(m.nu)])


def test_a_free_object_follows_newton(dlr, cylinder, grasps):
    """Fingers far away: the push accelerates the free body at F/m, no
    rotation (the force acts at the centre of mass, here 2 cm off the mesh
    origin); a torque turns it at tau/I about a principal axis."""
    import trimesh

    mesh = trimesh.creation.cylinder(radius=0.03, height=0.12, sections=64)
    mesh.apply_translation([0.02, -0.01, 0.0])
    shifted = GraspObject.from_mesh(mesh, name="shifted", density=400.0)
    assert np.linalg.norm(shifted.center_of_mass) > 0.02
    scene = sim.Scene(dlr, shifted)
    # grasps[1]: with grasps[0] of the ninth pass's closing (thumb_base_flex
    # 0.03 rad from its lower limit) the hand alone, 0.5 m from the object,
    # goes unstable in MuJoCo at 0.82 s (QACC at the first hand joint): an
    # open finding of the simulation (README), not of this free body's law
    g = copy.deepcopy(grasps[1])
    T = g.transform_hand_to_object
    g.transform_hand_to_object = pin.SE3(T.rotation, T.translation + 0.5 * np.array([0.0, 0.0, 1.0]))
    run = sim._Runner(scene, g, None, False)
    cylinder = shifted
    assert run.contacts == 0 and np.linalg.norm(run.p1 - run.p0) < 1e-12
    opt = scene.options
    a = 1.5  # m/s^2
    r = run.push(np.array([a * scene.mass, 0, 0, 0, 0, 0]), stop_early=False)
    x_expected = 0.5 * a * opt.push_time**2
    euler = 2 * opt.timestep / opt.push_time  # the integrator's error, of order dt / T
    assert r.displacement == pytest.approx(x_expected, rel=euler)
    assert r.rotation < 1e-6
    assert not r.held
    # a torque about a principal axis: angle = tau t^2 / (2 I)
    w, V = np.linalg.eigh(np.asarray(cylinder.inertia))
    axis, inertia = V[:, 0], w[0]
    alpha = math.radians(3.0) / opt.push_time**2 * 2  # 3 deg over the push
    r = run.push(np.concatenate([np.zeros(3), alpha * inertia * axis]), stop_early=False)
    assert r.rotation == pytest.approx(math.radians(3.0), rel=euler)
    assert r.displacement < 1e-6 and r.held
    # an accelerating object never counts as settled: a push that would
    # move it 4 cm (held, but more than the settling margin) runs its full
    # time, and an object at rest ends the push at the settling time
    a = 0.02
    r = run.push(np.array([a * scene.mass, 0, 0, 0, 0, 0]))
    assert r.held and r.duration == pytest.approx(opt.push_time)
    assert r.displacement == pytest.approx(0.5 * a * opt.push_time**2, rel=euler)
    r = run.push(np.zeros(6))
    assert r.held and r.duration == pytest.approx(opt.settle[0][0], abs=sim.SAMPLE_TIME)


def test_settling_projects_speed_and_acceleration():
    """sim._settled against hand-made trajectories (samples every 50 ms, a
    window of 2 samples, 1.6 s left), for the default's two stages: the
    displacement now plus s times what the speed and acceleration add by the
    end, x + s (v r + max(a, 0) r^2 / 2), below m times 5 cm (and 15 deg):
    (s, m) = (1, 1/4) and (2, 3/4)."""
    opt = sim.SimulationOptions()
    assert [(s, m) for _, s, m in opt.settle] == [(1.0, 0.25), (2.0, 0.75)]
    q = np.array([1.0, 0.0, 0.0, 0.0])
    dt, lag, r = 0.05, 2, 1.6

    def settled(traj, dx, dr, stage):
        return sim._settled(traj, lag, dt, r, dx, dr, opt, *opt.settle[stage][1:])

    def moved(x):
        return [(np.array([xi, 0.0, 0.0]), q) for xi in x]

    def turned(angles):
        return [(np.zeros(3), np.array([math.cos(a / 2), 0.0, 0.0, math.sin(a / 2)])) for a in angles]

    t = dt * np.arange(9)
    at_rest = moved(0.002 + 0 * t)
    assert settled(at_rest, 0.002, 0.0, 0) and settled(at_rest, 0.002, 0.0, 1)
    slow = 0.002 + 0.001 * t  # 1 mm/s: 0.24 + 0.16 = 0.4 cm < 1.25 cm; 0.24 + 0.32 < 3.75 cm
    assert settled(moved(slow), slow[-1], 0.0, 0) and settled(moved(slow), slow[-1], 0.0, 1)
    creep = 0.002 + 0.008 * t  # 8 mm/s: 0.52 + 1.28 = 1.8 cm > 1.25 cm; 0.52 + 2.56 = 3.1 cm < 3.75 cm
    assert not settled(moved(creep), creep[-1], 0.0, 0) and settled(moved(creep), creep[-1], 0.0, 1)
    faster = 0.002 + 0.012 * t  # 12 mm/s: 0.68 + 2 * 1.92 = 4.5 cm > 3.75 cm
    assert not settled(moved(faster), faster[-1], 0.0, 1)
    accelerating = 0.002 + 0.5 * 0.01 * t**2  # 1 cm/s^2: 0.28 + 0.56 + 1.28 = 2.1 cm > 1.25 cm
    assert not settled(moved(accelerating), accelerating[-1], 0.0, 0)
    accelerating = 0.002 + 0.5 * 0.02 * t**2  # 2 cm/s^2: 0.36 + 2 * (0.7 * 1.6 + 2.56) = 7.7 cm
    assert not settled(moved(accelerating), accelerating[-1], 0.0, 1)
    decelerating = 0.004 - 0.5 * 0.01 * (t[-1] - t) ** 2  # slowing to rest
    assert settled(moved(decelerating), decelerating[-1], 0.0, 0)
    # the rotation the same way: at rest after turning 8 deg, more than a
    # quarter of 15 deg but less than 3/4, only the second stage; turning on
    # at 1 deg/s, 8.4 + 2 * 1.6 deg > 11.25 deg, neither
    still = math.radians(8.0) + 0 * t
    assert not settled(turned(still), 0.0, still[-1], 0) and settled(turned(still), 0.0, still[-1], 1)
    turning = still + math.radians(1.0) * t
    assert not settled(turned(turning), 0.0, turning[-1], 1)


def test_planned_grasps_hold_and_an_open_hand_does_not(dlr, cylinder, scene, grasps):
    res = sim.simulate(grasps, cylinder, dlr)
    for r in res:  # the result is consistent with its directions
        assert len(r.directions) == 6 and r.force == pytest.approx(10.0 * cylinder.mass)
        held = [d.displacement < 0.05 and d.rotation < math.radians(15) for d in r.directions]
        assert [d.held for d in r.directions] == held and r.held_directions == sum(held)
        assert r.held == all(held) and (r.reason == "") == r.held
        np.testing.assert_allclose([d.wrench[:3] for d in r.directions], r.force * sim.DIRECTIONS)
    # the best planned grasp holds (measured: all 6 directions, < 1 cm)
    assert res[0].held and res[0].contacts >= 3 and res[0].penetration < 0.002
    # the same grasp with a squeeze that opens the hand: nothing holds
    opened = copy.deepcopy(grasps[0])
    opened.squeeze = dict(opened.pregrasp)
    r = sim.simulate_grasp(opened, scene=scene)
    assert not r.held and r.held_directions == 0
    # and with no preload (squeeze = the touching posture) the grasp is weaker
    # than the planned one: its largest held push is smaller
    limp = copy.deepcopy(grasps[0])
    limp.squeeze = dict(limp.joint_values)
    strong = sim.simulate_grasp(grasps[0], scene=scene, bisect=True)
    weak = sim.simulate_grasp(limp, scene=scene, bisect=True)
    assert strong.max_force_multiple >= 10.0
    assert weak.max_force_multiple < strong.max_force_multiple


def test_deterministic(dlr, scene, grasps):
    a = sim.simulate_grasp(grasps[1], scene=scene).to_dict()
    b = sim.simulate_grasp(grasps[1], scene=scene).to_dict()
    a.pop("elapsed"), b.pop("elapsed")
    assert a == b
    # every push starts from the same state: the order of the pushes does not matter
    run = sim._Runner(scene, grasps[0], None, False)
    w = np.array([0.0, 0.0, 3.0, 0.0, 0.0, 0.0])
    first = run.push(w)
    run.push(-w)
    again = run.push(w)
    assert (first.held, first.displacement, first.rotation) == (again.held, again.displacement, again.rotation)
    # the coupled joints followed their joint through the closing and squeeze
    m, d = scene.model, scene.data
    mujoco.mj_setState(m, d, run.state, run.kind)
    for mimic, (src, mult, off) in dlr.coupled.items():
        q_m, q_s = d.qpos[m.jnt_qposadr[m.joint(mimic).id]], d.qpos[m.jnt_qposadr[m.joint(src).id]]
        assert abs(q_m - (mult * q_s + off)) < 2e-3


def test_workers_give_the_serial_results(dlr, cylinder, grasps):
    kwargs = dict(pose_noise=(0.004, math.radians(4.0)), trials=1, seed=3)
    serial = sim.simulate(grasps, cylinder, dlr, **kwargs)
    seen = []
    parallel = sim.simulate(grasps, [cylinder] * len(grasps), dlr, workers=2,
                            progress=lambda i, g, r: seen.append((i, g is grasps[i])), **kwargs)
    assert seen == [(0, True), (1, True)]
    for a, b in zip(serial, parallel):
        a, b = a.to_dict(), b.to_dict()
        a.pop("elapsed"), b.pop("elapsed")
        assert a == b
    with pytest.raises(sim.InputError, match="workers=0"):
        sim.simulate(grasps, cylinder, dlr, workers=0)
    with pytest.raises(sim.InputError, match="3 objects for 2 grasps"):
        sim.simulate(grasps, [cylinder] * 3, dlr)


def test_workers_in_an_unguarded_script_are_a_clear_error(tmp_path, grasps):
    """Spawned workers import the main script again: one without
    ``if __name__ == "__main__":`` gets an error saying so, not a hang."""
    import subprocess
    import sys

    path = tmp_path / "grasps.json"
    path.write_text(json.dumps([g.to_dict() for g in grasps]))
    script = tmp_path / "unguarded.py"
    script.write_text("import json\nfrom handplanner import Grasp, simulate\n"
                      f"gs = [Grasp.from_dict(d) for d in json.load(open({str(path)!r}))]\n"
                      "simulate.simulate(gs, workers=2)\n")
    p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300)
    assert p.returncode != 0
    assert "SimulationError" in p.stderr and 'if __name__ == "__main__":' in p.stderr


def test_task_wrench_multiple_is_where_the_pushes_stop_holding(dlr, scene, grasps):
    """simulate_grasp(task_wrench=w): the largest s with s w and -s w held
    (a torque about the cylinder's axis, object frame): at s both pushes
    hold, at 1.1 s one does not (the bisection's last bracket is s/64
    wide at most, from doubling)."""
    w = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.01])
    r = sim.simulate_grasp(grasps[0], scene=scene, task_wrench=w)
    s = r.max_task_multiple
    assert s > 0 and np.allclose(r.task_wrench, w)
    run = sim._Runner(scene, grasps[0], None, False)
    R1 = np.zeros(9)
    mujoco.mju_quat2Mat(R1, run.q1)
    R1 = R1.reshape(3, 3)
    world = np.concatenate([R1 @ w[:3], R1 @ w[3:]])
    assert run.push(s * world).held and run.push(-s * world).held
    assert not (run.push(1.1 * s * world).held and run.push(-1.1 * s * world).held)
    assert r.to_dict()["max_task_multiple"] == s


def test_a_penetrating_start_fails(dlr, scene, grasps):
    g = copy.deepcopy(grasps[0])
    T = g.transform_hand_to_object
    # move the hand 15 mm into the object along the first contact's inward normal
    g.transform_hand_to_object = pin.SE3(T.rotation, T.translation - 0.015 * g.contacts.normals[0])
    r = sim.simulate_grasp(g, scene=scene)
    assert r.penetration > 0.01 and not r.held and r.directions == []
    assert "penetrates the object by" in r.reason


def test_ows_disturbance_samples_are_unit_pushes_in_the_cone(cylinder):
    from handplanner.ows import disturbance_samples

    W = disturbance_samples(cylinder, 500, mu=0.5, seed=3)
    f, tau = W[:, :3], W[:, 3:]
    np.testing.assert_allclose(np.linalg.norm(f, axis=1), 1.0, atol=1e-12)
    assert np.abs(np.einsum("ij,ij->i", f, tau)).max() < 1e-12  # tau = r x f is orthogonal to f
    r_max = np.linalg.norm(cylinder.mesh.vertices - cylinder.center_of_mass, axis=1).max()
    assert np.linalg.norm(tau, axis=1).max() <= r_max + 1e-12
    np.testing.assert_array_equal(W, disturbance_samples(cylinder, 500, mu=0.5, seed=3))


def test_convex_parts_cached(tmp_path, monkeypatch, caplog):
    import logging
    import time

    import trimesh

    from handplanner import decomposition
    from handplanner.decomposition import convex_parts

    monkeypatch.setenv("HANDPLANNER_CACHE", str(tmp_path))
    box = trimesh.creation.box((0.05, 0.04, 0.03))
    parts = convex_parts(box)
    assert len(parts) == 1 and len(parts[0][0]) == len(box.vertices)  # convex: as it is
    pytest.importorskip("coacd")
    # a non-convex L of two boxes (decomposed in well under a second, unlike a mug)
    a = trimesh.creation.box((0.06, 0.02, 0.02))
    b = trimesh.creation.box((0.02, 0.06, 0.02))
    a.apply_translation((0.02, 0.0, 0.0))
    b.apply_translation((0.0, 0.02, 0.0))
    ell = a.union(b)
    assert not ell.is_convex
    import coacd

    slow = coacd.run_coacd

    def slow_coacd(*a, **k):  # a decomposition that takes a while: the heartbeat speaks
        time.sleep(0.5)
        return slow(*a, **k)

    monkeypatch.setattr(coacd, "run_coacd", slow_coacd)
    monkeypatch.setattr(decomposition, "PROGRESS_EVERY", 0.1)
    with caplog.at_level(logging.INFO, logger="handplanner"):
        first = convex_parts(ell, name="ell.stl")
    said = [r.getMessage() for r in caplog.records if r.name == "handplanner"]
    assert said[0].startswith("decomposing ell.stl (") and str(tmp_path / "coacd") in said[0]
    assert any(m.startswith("... still decomposing ell.stl") for m in said)
    assert said[-1].startswith(f"decomposed ell.stl ({len(ell.faces)} faces) into {len(first)} convex parts")
    files = list((tmp_path / "coacd").glob("*.npz"))
    assert len(files) == 1 and len(first) > 1
    caplog.clear()

    def boom(*a, **k):
        raise AssertionError("CoACD ran again: the cache was not read")

    monkeypatch.setattr(coacd, "run_coacd", boom)
    with caplog.at_level(logging.INFO, logger="handplanner"):
        again = convex_parts(ell, name="ell.stl")
    assert not [r for r in caplog.records if r.name == "handplanner"]  # read from the cache: nothing to say
    assert len(again) == len(first) and all(np.array_equal(a[0], b[0]) for a, b in zip(first, again))
    # a damaged cache file is decomposed again, not an error
    files[0].write_bytes(b"not an npz")
    monkeypatch.undo()
    monkeypatch.setenv("HANDPLANNER_CACHE", str(tmp_path))
    assert len(convex_parts(ell)) == len(first)
    # every piece is convex and inside the mesh's bounds (up to CoACD's slack)
    for v, f in first:
        piece = trimesh.Trimesh(v, f)
        assert piece.is_convex
        assert np.all(v >= ell.bounds[0] - 0.003) and np.all(v <= ell.bounds[1] + 0.003)


def test_hands_load_after_a_decomposition(tmp_path):
    """CoACD, imported by a decomposition, must not break Pinocchio's URDF
    parser (they share symbols; the first loaded wins): a fresh process that
    decomposes first, then loads both hands."""
    import subprocess
    import sys

    pytest.importorskip("coacd")
    code = ("import trimesh\n"
            "from handplanner import decomposition\n"
            "a = trimesh.creation.box((0.06, 0.02, 0.02))\n"
            "b = trimesh.creation.box((0.02, 0.06, 0.02))\n"
            "mesh = a.union(b)\n"
            "assert not mesh.is_convex and len(decomposition.convex_parts(mesh)) > 1\n"
            "from handplanner import Hand\n"
            "print(Hand.load('dlr_hand_ii').nq, Hand.load('allegro_right').nq)\n")
    env = dict(os.environ, HANDPLANNER_CACHE=str(tmp_path))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env)
    assert out.returncode == 0, out.stderr[-2000:]


def test_bad_input_is_a_clear_error(grasps, cylinder, dlr):
    g = copy.deepcopy(grasps[0])
    g.squeeze = None
    with pytest.raises(sim.SimulationError, match="no squeeze"):
        sim.simulate([g], cylinder, dlr)
    with pytest.raises(sim.InputError, match="expected Grasp"):
        sim.simulate(["not a grasp"], cylinder, dlr)
    with pytest.raises(sim.InputError, match="mass"):
        sim.Scene(dlr, cylinder, mass=-1.0)
    with pytest.raises(sim.InputError, match="simulate: mu"):
        sim.simulate(grasps[:1], cylinder, dlr, mu=-0.5)
    with pytest.raises(sim.InputError, match="ows_samples"):
        sim.simulate(grasps[:1], cylinder, dlr, ows_samples=-3)


def test_db_simulate_on_a_missing_file_is_a_clear_error(tmp_path, capsys):
    missing = tmp_path / "typo.sqlite"
    assert main(["db", "simulate", str(missing)]) == 2
    assert "no such database" in capsys.readouterr().err and not missing.exists()


def test_cli_simulate_and_replay(tmp_path, grasps, cylinder, capsys):
    path = tmp_path / "g.json"
    doc = {"object": {"name": cylinder.name, "path": str(cylinder.path), "scale": 1.0}, "hand": "dlr_hand_ii",
           "grasps": [g.to_dict() for g in grasps]}
    path.write_text(json.dumps(doc))
    out, html = tmp_path / "sim.json", tmp_path / "replay.html"
    assert main(["simulate", str(path), "--rank", "1", "--out", str(out), "--html", str(html)]) == 0
    text = capsys.readouterr().out
    assert "1 of 1 grasps held" in text and " 6/6 " in text
    back = json.loads(out.read_text())
    assert back["grasps"][0]["simulation"]["held"] is True and back["grasps"][1]["simulation"] is None
    g = Grasp.from_dict(back["grasps"][0])
    assert g.simulation["held_directions"] == 6
    page = html.read_text()
    assert "<title>" in page and len(page) > 100_000
    # the recorded trajectory: the closing (0.8 s) then the 6 pushes, a
    # frame every 20 ms; a push of a grasp that holds ends once settled
    # (from 0.4 s on), in the reference protocol after the full 2 s
    for opt in (sim.SimulationOptions(), sim.SimulationOptions.reference()):
        r = sim.simulate_grasp(grasps[0], cylinder, record=True, options=opt)
        frames = r.trajectory["frames"]
        times = np.array([f[0] for f in frames])
        durations = [d.duration for d in r.directions]
        first = min((start for start, *_ in opt.settle), default=opt.push_time)
        assert r.held and all(first - 1e-9 <= t <= 2.0 + 1e-9 for t in durations)
        assert len(frames) == 1 + 40 + sum(int(t / 0.02 + 1e-9) for t in durations)
        assert np.all(np.diff(times) > 0) and 0.8 + sum(durations) - 0.02 * 6 < times[-1] <= 0.8 + sum(durations)
        assert all(set(f[1]) == set(grasps[0].joint_values) for f in frames)
    assert durations == [pytest.approx(2.0)] * 6
    assert main(["simulate", str(path), "--rank", "7"]) == 2
    assert "--rank 7" in capsys.readouterr().err


def test_database_stores_the_simulation(tmp_path, capsys):
    from handplanner.database import GraspDatabase, build
    from handplanner.objects import objects_dir

    db = str(tmp_path / "g.sqlite")
    build([str(objects_dir() / "cylinder.stl")], db, n=2, time_budget=120.0, seed=0, evaluations=150, workers=1)
    with GraspDatabase(db) as d:
        before = d.rows()
        assert before and all(r["simulation"] is None for r in before)
    assert main(["db", "simulate", db, "--top", "1"]) == 0
    assert "simulated 1 grasps" in capsys.readouterr().out
    con = sqlite3.connect(db)
    rows = con.execute("SELECT rank, held, simulation FROM grasps ORDER BY rank").fetchall()
    con.close()
    assert rows[0][1] == 1 and json.loads(rows[0][2])["held"] is True  # rank 1 holds (measured)
    assert rows[1][1] is None and rows[1][2] is None  # --top 1
    with GraspDatabase(db) as d:
        held = d.rows(held=True)
        assert [r["rank"] for r in held] == ([1] if rows[0][1] else [])
    # again: skips what was simulated
    assert main(["db", "simulate", db]) == 0
    assert "simulated 1 grasps (1 already simulated)" in capsys.readouterr().out
    assert main(["db", "query", db, "--held"]) == 0
    # noise trials (without noise: each trial is the nominal test) fill the held_share column
    assert main(["db", "simulate", db, "--again", "--top", "1", "--trials", "2", "--pose-noise", "0,0"]) == 0
    con = sqlite3.connect(db)
    share = con.execute("SELECT held, held_share FROM grasps WHERE rank = 1").fetchone()
    con.close()
    assert share[1] == float(share[0])
    with GraspDatabase(db) as d:
        assert [r["rank"] for r in d.rows(min_held_share=0.5)] == ([1] if share[0] else [])


def test_db_build_simulates_with_noise_trials(tmp_path, capsys):
    from handplanner.objects import objects_dir

    db = str(tmp_path / "g.sqlite")
    cyl = str(objects_dir() / "cylinder.stl")
    # refused before the build: trials need the noise
    assert main(["db", "build", cyl, "--out", db, "--simulate", "--trials", "2"]) == 2
    assert "--pose-noise" in capsys.readouterr().err and not os.path.exists(db)
    # without noise each trial is the nominal test: the share equals the nominal outcome
    assert main(["db", "build", cyl, "--out", db, "-n", "1", "--evaluations", "60", "--workers", "1",
                 "--simulate", "--trials", "2", "--pose-noise", "0,0"]) == 0
    con = sqlite3.connect(db)
    held, share = con.execute("SELECT held, held_share FROM grasps WHERE rank = 1").fetchone()
    con.close()
    assert held is not None and share == float(held)


def test_replay_bar_spans_the_force():
    """meshcat animates position, orientation and scale: the bar's rigid
    transform and y scale map the unit cylinder's ends (0, -+1/2, 0) onto
    the start and the end of the force."""
    rng = np.random.default_rng(0)
    for _ in range(5):
        start, v = rng.normal(size=3), rng.normal(size=3)
        M, scale = viz._bar(start, v)
        R = M[:3, :3]
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        for end, target in ((-0.5, start), (0.5, start + v)):
            p = R @ (np.array(scale) * np.array([0.0, end, 0.0])) + M[:3, 3]
            np.testing.assert_allclose(p, target, atol=1e-12)
    M, scale = viz._bar(np.ones(3), np.zeros(3))
    assert max(scale) <= 1e-6  # an unused bar vanishes


def test_the_rerank_replays_further_pools_until_n_hold(dlr, cylinder, monkeypatch):
    """simulate.rerank replays the best SIMULATE_POOL * n distinct
    grasps, then the next pool while fewer than n of those replayed hold, up
    to SIMULATE_ROUNDS pools; holding grasps rank first. The simulator is
    replaced by a scripted one (which grasps hold is set by the order of the
    replays), and the order is checked against the same search without
    re-ranking (same seed and budget: the same grasps)."""
    n = 2
    size = sim.SIMULATE_POOL * n
    ref = plan(cylinder, dlr, n=sim.SIMULATE_ROUNDS * size, time_budget=300, seed=0, evaluations=60)
    assert len(ref) == sim.SIMULATE_ROUNDS * size
    for holding_from in (size + 3, math.inf):  # the 4th grasp of the second pool on; none
        replayed = []

        class Scripted:
            def __init__(self, held):
                self.held = held

            def to_dict(self):
                return {"held": self.held, "held_directions": 6 if self.held else 2}

        def scripted(g, scene=None, mu=None):
            replayed.append(g.qualities["qm_bf"])
            return Scripted(len(replayed) > holding_from)

        masses = []
        monkeypatch.setattr(sim, "simulate_grasp", scripted)
        monkeypatch.setattr(sim, "Scene", lambda dlr, obj, mass=None, options=None, world=None: masses.append(mass))
        res = sim.rerank(plan(cylinder, dlr, n=n, time_budget=300, seed=0, evaluations=60), mass=0.1)
        assert masses == [0.1]  # one scene, at the mass asked for
        q_ref = [g.qualities["qm_bf"] for g in ref]
        assert replayed == q_ref[:res.simulated]  # in QM_BF order, pool by pool
        got = [g.qualities["qm_bf"] for g in res]
        if holding_from < math.inf:
            # the second pool's 3 holding grasps are enough: no third pool
            assert res.simulated == 2 * size
            assert all(g.simulation["held"] for g in res) and got == q_ref[size + 3:size + 3 + n]
        else:
            assert res.simulated == sim.SIMULATE_ROUNDS * size
            assert not any(g.simulation["held"] for g in res) and got == q_ref[:n]


def test_noise_trials_displace_the_object_and_scale_the_friction(dlr, cylinder, scene, grasps, capsys, tmp_path):
    """Noise trials: without noise each trial is the nominal test again
    (the same outcome, direction for direction, and the same closing); the
    object 5 cm off puts the hand into it (every trial fails);
    friction_scale multiplies the grasp's mu in the scene; the CLI prints
    the trials held."""
    g = grasps[0]
    nominal = sim.simulate_grasp(g, scene=scene)
    r = sim.simulate_grasp(g, scene=scene, pose_noise=(0.0, 0.0), trials=2)
    assert r.held == nominal.held and len(r.trials) == 2
    assert all(t["held"] == nominal.held and t["held_directions"] == nominal.held_directions for t in r.trials)
    # ... and its closing the nominal one: the object's motion, the hand bodies touching it
    for t in r.trials:
        assert t["closing_displacement"] == pytest.approx(nominal.closing_displacement, abs=1e-9)
        assert t["closing_rotation"] == pytest.approx(nominal.closing_rotation, abs=1e-9)
        assert t["fingers_in_contact"] == list(nominal.fingers_in_contact)
    assert r.held_share == float(nominal.held)
    far = sim.simulate_grasp(g, scene=scene, pose_noise=(0.05, 0.0), trials=2)
    assert far.held == nominal.held and far.held_share == 0.0
    sim.simulate_grasp(g, scene=scene, friction_scale=0.5)
    assert scene.mu == pytest.approx(0.5 * float(g.contacts.mu))
    with pytest.raises(sim.InputError, match="pose_noise"):
        sim.simulate_grasp(g, scene=scene, trials=2)
    path = tmp_path / "g.json"
    path.write_text(json.dumps({"object": {"name": cylinder.name, "path": str(cylinder.path), "scale": 1.0},
                                "hand": "dlr_hand_ii", "grasps": [g.to_dict()]}))
    assert main(["simulate", str(path), "--trials", "2", "--pose-noise", "0,0"]) == 0
    assert f"  {2 * int(nominal.held)}/2 " in capsys.readouterr().out
    assert main(["simulate", str(path), "--trials", "2"]) == 2
    assert "--pose-noise" in capsys.readouterr().err


def test_plan_simulate_ranks_by_noise_trials(capsys):
    """plan --simulate --trials K --pose-noise: the re-rank replays each
    grasp K more times and prints the trials held (without noise each trial
    repeats the nominal test, so the trials held equal the nominal outcome)."""
    import re

    assert main(["plan", "cylinder", "-n", "1", "--evaluations", "60", "--time", "300", "--simulate",
                 "--trials", "1", "--pose-noise", "0,0"]) == 0
    out = capsys.readouterr().out
    m = re.search(r"held (\d)/6, trials (\d)/1", out)
    assert m and "noise trials" in out, out
    assert int(m.group(2)) == int(m.group(1) == "6")
