r"""Physics validation of grasps in MuJoCo: DexGraspBench's force-closure test.

A grasp is good when it holds. :func:`simulate` replays planned grasps open
loop in MuJoCo under the protocol of DexGraspBench (the benchmark of BODex,
ICRA 2025):

- **Scene.** The object frame is the world frame. The object is a free body
  at its pose (mass :attr:`GraspObject.mass` or ``mass``, its centre of mass
  and inertia from the mesh), its collision geometry the convex decomposition
  of the mesh (CoACD, cached by mesh hash in :func:`handplanner.decomposition.cache_dir`; a convex mesh
  is used as it is). Gravity is off (in a world it is on: see below).
- **Hand.** The hand's URDF through ``mujoco.MjSpec``, its root fixed at
  ``transform_hand_to_object``; coupled (mimic) joints as joint equalities
  (as stiff as the time step allows); self-collision off between a body and
  its ancestors up to two moving joints up and for the hand description's
  ``[self_collision] ignore`` pairs; the URDF's joint friction and damping
  ignored; a rotor inertia (``armature``) on every joint. Position
  (impedance) actuators on the independent joints: stiffness K from the
  hand description (``joint_stiffness`` [N m/rad]), damping
  ``damping_time * K`` [N m s/rad], force limited to the URDF's effort
  (``Hand.torque_limits``).
- **Contacts.** condim 3 (point contacts with friction), the grasp's mu,
  elliptic cones, impratio 10, 2 noslip iterations, the implicitfast
  integrator, time step 4 ms (DexGraspBench's).
- **Execution.** The joints start at the grasp's ``pregrasp``; the actuator
  targets move linearly pregrasp -> grasp -> squeeze, 0.4 s per stage.
  A grasp whose hand penetrates the object by more than 1 cm at the grasp
  posture fails before it starts.
- **Test.** From the state after the squeeze, for each of the 6 directions
  +-x, +-y, +-z (object = world frame): an external force of
  ``force_multiple * mass`` [N] (default 10 m/s^2 x mass) at the centre of
  mass for 2 s. A direction holds when the object moved less than 5 cm and
  turned less than 15 deg from its pose before the force; the grasp holds
  when all 6 do. A push ends early once the object has left those
  thresholds, or once it has settled (from 0.4 s on, its speed and
  acceleration project less than a quarter of each threshold at 2 s; from
  0.6 s on, its displacement now plus twice what its speed and acceleration
  add by 2 s less than 3/4 of each: ``SimulationOptions.settle``);
  ``SimulationOptions.reference()`` is
  the slower protocol it agrees with: 2 ms, no push ends settled.
- **In a world** (``world=``, a :class:`handplanner.world.World`): the
  lift protocol of DexGraspBench's tabletop mode instead of the pushes.
  MuJoCo's world is the world's frame, gravity (0, 0, -9.81), the table a
  plane at ``table_height``, the obstacles static geoms, the object resting
  at ``transform_object_to_world``. The hand's root sits at
  ``transform_object_to_world * transform_hand_to_object`` on three slide
  joints along x, y, z (its orientation fixed; position actuators, 2e4 N/m,
  400 N s/m; every hand body gravity-compensated, the arm's job).
  A grasp whose hand penetrates the table or an obstacle (or the object) by
  more than 1 cm at the grasp posture fails before it starts. Pregrasp ->
  grasp -> squeeze as above, then the root rises 10 cm over 1 s (a smooth
  step) and holds 2 s. The grasp ``lifted`` (and ``held``) when the object
  rose at least 8 cm and, relative to the hand's root, moved less than 5 cm
  and turned less than 15 deg from its pose at the end of the squeeze (the
  lift ends early once it has left those thresholds). The 6-direction test,
  ``bisect``, ``ows_samples`` and ``task_wrench`` are not run in a world;
  noise trials are (each a lift).
- **Extras.** ``bisect=True``: the largest force multiple held in all 6
  directions (bisection). ``ows_samples=n``: the share of n random OWS
  disturbances held (the paper's disturbance model: a unit force at a surface
  point inside the inward friction cone, with its torque about the centre of
  mass, scaled to ``force_multiple * mass``).

Example::

    from handplanner import plan, simulate
    grasps = plan("mug", n=5, seed=0)
    for r in simulate.simulate(grasps):
        print(r.held, r.held_directions, r.max_displacement)

MuJoCo and CoACD are the optional ``sim`` extra: ``pip install -e ".[sim]"``.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from .errors import InputError, SimulationError, as_number
from .mujoco_scene import Scene, SimulationOptions, _mujoco, as_world
from .noise import check_pose_noise, hand_poses_under_error, pose_errors
from .ows import disturbance_samples
from .simulate_workers import cached_scene


def check_available() -> None:
    """Raise :class:`SimulationError` (saying how to install the ``sim``
    extra) when MuJoCo cannot be imported: before long work that ends in a
    simulation."""
    _mujoco()


#: A recorded trajectory keeps a frame every RECORD_TIME [s].
RECORD_TIME = 0.02
#: A push looks at the object every SAMPLE_TIME [s] (thresholds, settling).
SAMPLE_TIME = 0.05
#: The six test directions (object = world frame).
DIRECTIONS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)


@dataclass
class DirectionResult:
    """One external disturbance: ``wrench`` (force [N], torque [N m] about the
    centre of mass, object frame), whether it ``held``, the object's
    ``displacement`` [m] and ``rotation`` [rad] at the end (when it first
    left the thresholds, or when it settled), and the push's ``duration``
    [s] (``push_time`` unless it ended early)."""

    wrench: np.ndarray
    held: bool
    displacement: float
    rotation: float
    duration: float = 0.0

    def to_dict(self) -> dict:
        return {"wrench": [float(x) for x in self.wrench], "held": bool(self.held),
                "displacement": float(self.displacement), "rotation": float(self.rotation),
                "duration": float(self.duration)}


@dataclass
class SimulationResult:
    """The outcome of one simulated grasp (like qpsolvers' ``Solution``).

    Attributes:
        held: all 6 directions held (and the start was not penetrating);
            in a world: ``lifted``.
        held_directions: how many of the 6 held.
        directions: the 6 :class:`DirectionResult` (empty when the start
            failed, and in a world).
        penetration: deepest hand-object penetration at the grasp posture [m].
        closing_displacement, closing_rotation: how far the object moved
            [m] / turned [rad] while the hand closed and squeezed.
        contacts: hand-object contacts after the squeeze.
        fingers_in_contact: hand bodies touching the object after the squeeze.
        mass: object mass used [kg]; force: test force [N].
        max_force_multiple: with ``bisect``: the largest force multiple
            [N/kg] held in all 6 directions (0 if none; None if not run).
        ows_share: with ``ows_samples``: share of OWS disturbances held.
        task_wrench, max_task_multiple: with ``task_wrench`` w: it, and the
            largest s for which the pushes s w and -s w (object frame,
            torque about the centre of mass, for the push time each) both
            held (0 if even a tiny one did not; None if not run).
        trials, held_share: with noise trials: each trial's outcome
            ({"held", "held_directions", "reason", "closing_displacement"
            [m], "closing_rotation" [rad], "fingers_in_contact"; in a world
            also "lifted"}, in order) and the share of the trials that held
            (None without trials).
        reason: why it failed ("" when it held).
        lifted: in a world, the lift succeeded (None in free space).
        lift_height: in a world, how far the object's centre of mass rose
            during the lift and hold [m] (None in free space or when the
            lift did not run).
        lift_displacement, lift_rotation: ... and how far it moved [m] and
            turned [rad] relative to the hand's root, from its pose relative
            to the root at the end of the squeeze (at the end of the hold,
            or when it left the thresholds).
        world_penetration: in a world, the hand's deepest penetration into
            the table or an obstacle at the grasp posture [m].
        elapsed: wall-clock seconds of the pass/fail test and the trials
            (build excluded).
        trajectory: with ``record``: ``frames``, a list of (time [s], hand
            joint values by name, object position, object rotation, [(contact
            position, force on the object [N])]) every 20 ms of the closing
            and of the 6 pushes in turn (see :func:`handplanner.viz.replay_html`);
            in a world, of the closing and the lift, the object and the
            contacts drawn relative to the hand as planned (its root at
            ``transform_hand_to_object``), ``root`` the root's world
            position at each frame and ``world`` the world's ``to_dict()``.
    """

    held: bool
    held_directions: int
    directions: list[DirectionResult]
    penetration: float
    closing_displacement: float
    closing_rotation: float
    contacts: int
    fingers_in_contact: tuple[str, ...]
    mass: float
    force: float
    reason: str = ""
    max_force_multiple: float | None = None
    ows_share: float | None = None
    task_wrench: np.ndarray | None = None
    max_task_multiple: float | None = None
    trials: list[dict] | None = None
    held_share: float | None = None
    elapsed: float = 0.0
    trajectory: dict | None = field(default=None, repr=False)
    lifted: bool | None = None
    lift_height: float | None = None
    lift_displacement: float | None = None
    lift_rotation: float | None = None
    world_penetration: float | None = None

    @property
    def max_displacement(self) -> float:
        return max((d.displacement for d in self.directions), default=float("nan"))

    @property
    def max_disturbance(self) -> float | None:
        """The largest force held in all 6 directions [N] (with ``bisect``)."""
        return None if self.max_force_multiple is None else self.max_force_multiple * self.mass

    def to_dict(self) -> dict:
        """JSON-ready summary (no trajectory)."""
        return {
            "held": bool(self.held), "held_directions": int(self.held_directions),
            "directions": [d.to_dict() for d in self.directions],
            "penetration": float(self.penetration),
            "closing_displacement": float(self.closing_displacement),
            "closing_rotation": float(self.closing_rotation),
            "contacts": int(self.contacts), "fingers_in_contact": list(self.fingers_in_contact),
            "mass": float(self.mass), "force": float(self.force), "reason": self.reason,
            "max_force_multiple": None if self.max_force_multiple is None else float(self.max_force_multiple),
            "max_disturbance": None if self.max_disturbance is None else float(self.max_disturbance),
            "ows_share": None if self.ows_share is None else float(self.ows_share),
            "task_wrench": None if self.task_wrench is None else [float(x) for x in self.task_wrench],
            "max_task_multiple": None if self.max_task_multiple is None else float(self.max_task_multiple),
            "trials": None if self.trials is None else [dict(t) for t in self.trials],
            "held_share": None if self.held_share is None else float(self.held_share),
            "elapsed": float(self.elapsed),
            "lifted": None if self.lifted is None else bool(self.lifted),
            "lift_height": _optional(self.lift_height),
            "lift_displacement": _optional(self.lift_displacement),
            "lift_rotation": _optional(self.lift_rotation),
            "world_penetration": _optional(self.world_penetration),
        }


def _optional(x: float | None) -> float | None:
    return None if x is None else float(x)


def _smoothstep(u: float) -> float:
    u = min(1.0, max(0.0, u))
    return u * u * (3.0 - 2.0 * u)


def _rotation_angle(q0: np.ndarray, q1: np.ndarray) -> float:
    """Angle [rad] of the rotation from unit quaternion q0 to q1."""
    dot = abs(float(np.dot(q0, q1)))
    return 2.0 * math.acos(min(1.0, dot))


def _resolve(grasp, obj, hand, cache: dict):
    from .hand import Hand
    from .objects import GraspObject

    if hand is None:
        key = ("hand", grasp.hand_name)
        if key not in cache:
            cache[key] = Hand.load(grasp.hand_name)
        hand = cache[key]
    if obj is None:
        src = grasp.object_path or grasp.object_name
        key = ("object", src, grasp.object_scale)
        if key not in cache:
            cache[key] = GraspObject.load(src, scale=grasp.object_scale)
        obj = cache[key]
    return obj, hand


def _settled(samples: list, lag: int, dt: float, remaining: float, dx: float, dr: float, opt,
             safety: float, margin: float) -> bool:
    """Whether a push has settled: ``samples`` are the object's (position,
    quaternion) every ``dt`` [s], ``lag`` samples a window. Over the last two
    windows the speed v (the later window's) and its growth a project the
    displacement at the end, ``dx + safety (v r + max(a, 0) r^2 / 2)`` with
    r = ``remaining`` [s], below ``margin * max_displacement``; the same for
    the rotation (one stage of :class:`SimulationOptions`' ``settle``)."""
    (p0, q0), (p1, q1), (p2, q2) = samples[-1 - 2 * lag], samples[-1 - lag], samples[-1]
    w = lag * dt
    for now, a0, a1, limit in ((dx, float(np.linalg.norm(p1 - p0)), float(np.linalg.norm(p2 - p1)),
                                opt.max_displacement),
                               (dr, _rotation_angle(q0, q1), _rotation_angle(q1, q2), opt.max_rotation)):
        v, a = a1 / w, (a1 - a0) / w**2
        if now + safety * (v * remaining + 0.5 * max(a, 0.0) * remaining**2) >= margin * limit:
            return False
    return True


def _check_grasp(grasp) -> None:
    missing = [k for k in ("pregrasp", "squeeze") if getattr(grasp, k, None) is None]
    if missing:
        raise SimulationError(
            f"grasp ({grasp.object_name}, {grasp.hand_name}) has no {' or '.join(missing)}: a grasp planned "
            "before grasps were executable; re-plan it")


class _Runner:
    """Runs the protocol on a :class:`Scene` for one grasp."""

    def __init__(self, scene: Scene, grasp, mu: float | None, record: bool) -> None:
        mujoco = _mujoco()
        self.scene, self.grasp = scene, grasp
        scene.set_grasp(grasp, mu)
        opt = scene.options
        self.frames: list | None = [] if record else None
        self.clock = 0.0  # time of the recorded trajectory [s]: the closing, then each push in turn
        self.record_every = max(1, int(round(RECORD_TIME / opt.timestep)))
        m, d = scene.model, scene.data
        self.roots: list | None = [] if record and scene.world is not None else None
        # the start: penetration at the grasp posture
        scene.set_posture(grasp.joint_values)
        self.start_penetration = scene.penetration()
        self.world_penetration, self.world_where = scene.world_penetration()
        scene.set_posture(grasp.pregrasp)
        c_pre, c_gr, c_sq = (scene.targets(x, w) for x, w in ((grasp.pregrasp, "pregrasp"),
                                                                (grasp.joint_values, "joint_values"),
                                                                (grasp.squeeze, "squeeze")))
        self.p0, self.q0 = scene.object_pose()
        n = max(1, int(round(opt.stage_time / opt.timestep)))
        self._record(0.0)
        for a, b in ((c_pre, c_gr), (c_gr, c_sq)):
            for k in range(n):
                d.ctrl[scene.hand_ctrl] = a + (b - a) * (k + 1) / n
                mujoco.mj_step(m, d)
                if record and k % self.record_every == self.record_every - 1:
                    self._record(d.time)
        self.unstable = bool(d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number)
        self.clock = d.time
        self.p1, self.q1 = scene.object_pose()
        contacts = scene.hand_object_contacts()
        self.contacts = len(contacts)
        self.bodies = tuple(sorted({m.body(b).name for b, *_ in contacts}))
        self.kind = mujoco.mjtState.mjSTATE_INTEGRATION
        self.state = np.zeros(mujoco.mj_stateSize(m, self.kind))
        mujoco.mj_getState(m, d, self.state, self.kind)

    def _record(self, t: float) -> None:
        if self.frames is None:
            return
        s = self.scene
        d = s.data
        q = {j: float(d.qpos[a]) for j, a in s.hand_qadr.items()}
        p = d.xpos[s.object_id].copy()
        R = d.xmat[s.object_id].reshape(3, 3).copy()
        forces = [(pos, f) for _, _, pos, f in s.hand_object_contacts()]
        if self.roots is not None:  # in a world: relative to the hand, its root where the plan put it
            pr, Rr = s.root_pose()
            T = self.grasp.transform_hand_to_object
            A, b = np.asarray(T.rotation, float) @ Rr.T, np.asarray(T.translation, float)
            p, R = A @ (p - pr) + b, A @ R
            forces = [(A @ (pos - pr) + b, A @ f) for pos, f in forces]
            self.roots.append(pr)
        self.frames.append((float(t), q, p, R, forces))

    def _restore(self) -> None:
        """Back to the state after the squeeze, MuJoCo's instability warning cleared."""
        mujoco = _mujoco()
        m, d = self.scene.model, self.scene.data
        mujoco.mj_setState(m, d, self.state, self.kind)
        mujoco.mj_forward(m, d)
        d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number = 0

    def push(self, wrench: np.ndarray, stop_early: bool = True) -> DirectionResult:
        """Apply ``wrench`` (force, torque about the centre of mass) for the
        push time from the state after the squeeze. The object is looked at
        every SAMPLE_TIME: with ``stop_early`` the push ends when it has
        left the thresholds, or when it has settled (see
        :class:`SimulationOptions`' ``settle``)."""
        mujoco = _mujoco()
        s, opt = self.scene, self.scene.options
        m, d = s.model, s.data
        self._restore()
        d.xfrc_applied[:] = 0.0
        d.xfrc_applied[s.object_id] = wrench
        n = int(round(opt.push_time / opt.timestep))
        every = max(1, int(round(SAMPLE_TIME / opt.timestep)))
        lag = max(1, int(round(opt.settle_window / (every * opt.timestep))))  # samples per window
        stages = opt.settle if stop_early else ()
        t0 = d.time
        dx = dr = 0.0
        samples: list[tuple[np.ndarray, np.ndarray]] = [(self.p1, self.q1)]
        for k in range(n):
            mujoco.mj_step(m, d)
            if self.frames is not None and k % self.record_every == self.record_every - 1:
                self._record(self.clock + d.time - t0)
            if k % every == every - 1 or k == n - 1:
                p, q = s.object_pose()
                dx, dr = float(np.linalg.norm(p - self.p1)), _rotation_angle(self.q1, q)
                if stop_early and (dx >= opt.max_displacement or dr >= opt.max_rotation):
                    break
                samples.append((p, q))
                t, left = (k + 1) * opt.timestep, (n - k - 1) * opt.timestep
                if len(samples) > 2 * lag and any(t >= start - 1e-9 and _settled(
                        samples, lag, every * opt.timestep, left, dx, dr, opt, safety, margin)
                        for start, safety, margin in stages):
                    break
        d.xfrc_applied[:] = 0.0
        duration = d.time - t0
        self.clock += duration
        if d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number:  # MuJoCo reset an unstable state
            self.unstable = True
            return DirectionResult(np.asarray(wrench, float).copy(), False, math.inf, math.inf, duration)
        held = dx < opt.max_displacement and dr < opt.max_rotation
        return DirectionResult(np.asarray(wrench, float).copy(), bool(held), dx, dr, duration)

    def lift(self) -> tuple[bool, float, float, float, str]:
        """In a world, from the state after the squeeze: the root rises
        ``lift_height`` over ``lift_time`` (a smooth step) and holds
        ``hold_time``; the object is looked at every SAMPLE_TIME and the lift
        ends once it has left the thresholds relative to the root. Returns
        (lifted, the object's rise [m], its displacement [m] and rotation
        [rad] relative to the root, the reason when it failed)."""
        mujoco = _mujoco()
        s, opt = self.scene, self.scene.options
        m, d = s.model, s.data
        self._restore()

        def relative():
            pr, Rr = s.root_pose()
            po, Ro = d.xipos[s.object_id], d.xmat[s.object_id].reshape(3, 3)
            return Rr.T @ (po - pr), Rr.T @ Ro, float(po[2])

        p0, R0, z0 = relative()
        n_lift = max(1, int(round(opt.lift_time / opt.timestep)))
        n = n_lift + int(round(opt.hold_time / opt.timestep))
        every = max(1, int(round(SAMPLE_TIME / opt.timestep)))
        zc = int(s.slide_ctrl[2])
        t0 = d.time
        dx = dr = rise = 0.0
        for k in range(n):
            d.ctrl[zc] = opt.lift_height * _smoothstep((k + 1) / n_lift)
            mujoco.mj_step(m, d)
            if self.frames is not None and k % self.record_every == self.record_every - 1:
                self._record(self.clock + d.time - t0)
            if k % every == every - 1 or k == n - 1:
                p, R, z = relative()
                dx, rise = float(np.linalg.norm(p - p0)), z - z0
                dr = math.acos(min(1.0, max(-1.0, 0.5 * (float(np.trace(R0.T @ R)) - 1.0))))
                if dx >= opt.max_displacement or dr >= opt.max_rotation:
                    break
        t = d.time - t0
        self.clock += t
        if d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number:  # MuJoCo reset an unstable state
            self.unstable = True
            return False, rise, math.inf, math.inf, "the simulation was unstable during the lift"
        if dx >= opt.max_displacement or dr >= opt.max_rotation:
            up = 100 * opt.lift_height * _smoothstep(t / opt.lift_time)
            what = "not lifted" if rise < 0.1 * opt.min_lift else "dropped"
            return False, rise, dx, dr, (
                f"{what}: {t:.2f} s into the lift, the hand {up:.1f} cm up and the object {100 * rise:.1f} cm, it had "
                f"moved {100 * dx:.1f} cm and turned {math.degrees(dr):.0f} deg relative to the hand (thresholds "
                f"{100 * opt.max_displacement:.0f} cm, {math.degrees(opt.max_rotation):.0f} deg)")
        if rise < opt.min_lift:
            return False, rise, dx, dr, (f"the object rose {100 * rise:.1f} cm (< {100 * opt.min_lift:.0f} cm) with "
                                         f"the hand")
        return True, rise, dx, dr, ""

    def six(self, force: float, stop_on_failure: bool = False) -> list[DirectionResult]:
        out = []
        for u in DIRECTIONS:
            r = self.push(np.concatenate([force * u, np.zeros(3)]))
            out.append(r)
            if stop_on_failure and not r.held:
                break
        return out


def simulate_grasp(grasp, obj=None, hand=None, *, scene: Scene | None = None, mass: float | None = None,
                   mu: float | None = None, bisect: bool = False, ows_samples: int = 0, seed: int = 0,
                   record: bool = False, options: SimulationOptions | None = None,
                   task_wrench=None, pose_noise=None, trials: int = 0,
                   friction_scale: float = 1.0, world=None) -> SimulationResult:
    """Simulate one grasp (see the module docstring for the protocol).

    Args:
        grasp: a :class:`handplanner.Grasp` with ``pregrasp`` and ``squeeze``.
        obj, hand: its object and hand (default: loaded from the grasp's
            names); or ``scene``, a :class:`Scene` built for them (reused
            across grasps of the same hand and object).
        world: a :class:`handplanner.world.World` (or its ``to_dict()``):
            the lift protocol on the table and among the obstacles instead
            of the free-space pushes (the module docstring); with ``scene``,
            the scene's world.
        mass: object mass [kg] (default the object's).
        mu: friction coefficient (default the grasp's).
        bisect: also find the largest force multiple [N/kg] held in all 6
            directions (about 6 more tests).
        ows_samples: also test this many random OWS disturbances.
        task_wrench: also find the largest multiple s of this wrench (6,)
            (force [N], torque [N m] about the centre of mass, object
            frame; e.g. (0, 0, 0, 0, 0, 0.01), an axial torque) held in both
            senses (doubling from 1, then 6 bisections): ``max_task_multiple``.
        seed: seed of the OWS samples and of the pose errors.
        record: keep the trajectory of the closing and of the 6 pushes
            (for :func:`handplanner.viz.replay_html`).
        pose_noise, trials: also run ``trials`` noise trials: the same open
            loop execution (pregrasp -> grasp -> squeeze, the hand's root
            where the plan put it) on the object displaced by
            ``pose_noise[0]`` [m] in a random direction and turned by
            ``pose_noise[1]`` [rad] about a random axis through its centre
            of mass (:mod:`handplanner.noise`; trial k is the same error for
            every grasp of one ``seed``), each with the 6-direction test:
            ``trials`` (each trial's outcome) and ``held_share``.
        friction_scale: the contacts' friction in the simulation, as a
            multiple of ``mu`` (default the grasp's): execution friction
            below the planned one (DexGraspBench's analytic metrics use half).
    """
    _check_grasp(grasp)
    friction_scale = as_number(friction_scale, "simulate: friction_scale", positive=True)
    if friction_scale != 1.0:
        base = float(grasp.contacts.mu) if mu is None else as_number(mu, "simulate: mu", positive=True)
        mu = base * friction_scale
    if int(trials) < 0:
        raise InputError(f"simulate: trials={trials} must be >= 0")
    if int(trials) and pose_noise is None:
        raise InputError("simulate: trials need pose_noise=(distance [m], angle [rad])")
    noise = None if pose_noise is None else check_pose_noise(pose_noise, "simulate: pose_noise")
    if int(ows_samples) < 0:
        raise InputError(f"simulate: ows_samples={ows_samples} must be >= 0")
    if task_wrench is not None:
        task_wrench = np.asarray(task_wrench, dtype=float).reshape(-1)
        if task_wrench.shape != (6,) or not np.all(np.isfinite(task_wrench)) or not np.any(task_wrench):
            raise InputError(f"simulate: task_wrench={task_wrench.tolist()} must be 6 finite numbers, not all zero")
    if scene is not None and (mass is not None or options is not None or world is not None):
        raise InputError("simulate_grasp: mass, options and world belong to the scene; give them to Scene(), "
                         "not with scene=")
    if scene is None:
        world = as_world(world, "simulate_grasp")
        obj, hand = _resolve(grasp, obj, hand, {})
        scene = Scene(hand, obj, mass=mass, options=options, world=world)
    if scene.world is not None and (bisect or int(ows_samples) or task_wrench is not None):
        raise InputError("simulate_grasp: bisect, ows_samples and task_wrench are the free-space pushes; in a world "
                         "the grasp is lifted instead (simulate without world= for them)")
    res = _simulate_once(grasp, scene, mu, bisect, ows_samples, seed, record, task_wrench)
    if int(trials):
        t1 = time.perf_counter()
        R, t = pose_errors(int(trials), noise[0], noise[1], seed=seed)
        outcomes = []
        for T in hand_poses_under_error(grasp.transform_hand_to_object, scene.obj.center_of_mass, R, t):
            displaced = copy.copy(grasp)
            displaced.transform_hand_to_object = T
            r = _simulate_once(displaced, scene, mu, False, 0, seed, False, None)
            outcomes.append({"held": bool(r.held), "held_directions": int(r.held_directions), "reason": r.reason,
                             "closing_displacement": float(r.closing_displacement),
                             "closing_rotation": float(r.closing_rotation),
                             "fingers_in_contact": list(r.fingers_in_contact)})
            if scene.world is not None:
                outcomes[-1]["lifted"] = bool(r.lifted)
        res.trials = outcomes
        res.held_share = float(np.mean([o["held"] for o in outcomes]))
        res.elapsed += time.perf_counter() - t1
    return res


def _simulate_once(grasp, scene: Scene, mu, bisect: bool, ows_samples: int, seed: int, record: bool,
                   task_wrench) -> SimulationResult:
    """The protocol at the grasp's pose (:func:`simulate_grasp`)."""
    opt = scene.options
    t0 = time.perf_counter()
    run = _Runner(scene, grasp, mu, record)
    force = opt.force_multiple * scene.mass
    common = dict(penetration=run.start_penetration,
                  closing_displacement=float(np.linalg.norm(run.p1 - run.p0)),
                  closing_rotation=_rotation_angle(run.q0, run.q1), contacts=run.contacts,
                  fingers_in_contact=run.bodies, mass=scene.mass, force=force)
    if run.unstable:  # MuJoCo reset the state while closing: nothing after it means anything
        res = SimulationResult(False, 0, [], reason="the simulation was unstable while the hand closed", **common)
        res.max_force_multiple = 0.0 if bisect else None
        if task_wrench is not None:
            res.task_wrench, res.max_task_multiple = task_wrench, 0.0
        if scene.world is not None:
            res.lifted, res.world_penetration = False, run.world_penetration
        res.elapsed = time.perf_counter() - t0
        return res
    if run.start_penetration > opt.max_penetration:
        res = SimulationResult(False, 0, [], reason=f"the grasp posture penetrates the object by "
                               f"{1000 * run.start_penetration:.1f} mm (> {1000 * opt.max_penetration:.0f} mm)",
                               **common)
        res.max_force_multiple = 0.0 if bisect else None
        if task_wrench is not None:
            res.task_wrench, res.max_task_multiple = task_wrench, 0.0
        if scene.world is not None:
            res.lifted, res.world_penetration = False, run.world_penetration
        res.elapsed = time.perf_counter() - t0
        return res
    if scene.world is not None:
        return _lift_once(run, scene, common, record, t0)
    dirs = run.six(force)
    held = [r.held for r in dirs]
    reason = "" if all(held) else ("the simulation was unstable; " if run.unstable else "") + "moved under " + ", ".join(
        f"{'+-'[int(u[np.argmax(np.abs(u))] < 0)]}{'xyz'[int(np.argmax(np.abs(u)))]}"
        for u, h in zip(DIRECTIONS, held) if not h)
    res = SimulationResult(all(held), int(sum(held)), dirs, reason=reason, **common)
    res.elapsed = time.perf_counter() - t0
    if record:
        res.trajectory = {"frames": run.frames, "hand": scene.hand.name, "interval": run.record_every * opt.timestep}
    run.frames = None  # the bisection's and the OWS pushes are not recorded
    if bisect:
        res.max_force_multiple = _bisect(run, opt.force_multiple if res.held else 0.0, opt, scene.mass,
                                         known_fail=None if res.held else opt.force_multiple)
    if ows_samples or task_wrench is not None:
        # object-frame pushes are applied in the world with the object as it sits after the squeeze
        R1 = np.zeros(9)
        _mujoco().mju_quat2Mat(R1, run.q1)
        R1 = R1.reshape(3, 3)
    if ows_samples:
        W = disturbance_samples(scene.obj, int(ows_samples), mu=scene.mu, seed=seed) * force
        W = np.hstack([W[:, :3] @ R1.T, W[:, 3:] @ R1.T])
        res.ows_share = float(np.mean([run.push(w).held for w in W]))
    if task_wrench is not None:
        w = np.concatenate([R1 @ task_wrench[:3], R1 @ task_wrench[3:]])
        res.task_wrench = task_wrench
        res.max_task_multiple = _bisect_multiple(run, w)
    return res


def _lift_once(run: _Runner, scene: Scene, common: dict, record: bool, t0: float) -> SimulationResult:
    """The lift protocol in a world, after the closing (:func:`_simulate_once`)."""
    opt = scene.options
    if run.world_penetration > opt.max_penetration:
        res = SimulationResult(False, 0, [], reason=f"the grasp posture penetrates the world by "
                               f"{1000 * run.world_penetration:.1f} mm (> {1000 * opt.max_penetration:.0f} mm; "
                               f"{run.world_where})", **common)
        lifted, res.lift_height = False, None
    else:
        lifted, rise, dx, dr, reason = run.lift()
        res = SimulationResult(lifted, 0, [], reason=reason, **common)
        res.lift_height, res.lift_displacement, res.lift_rotation = rise, dx, dr
    res.lifted, res.world_penetration = lifted, run.world_penetration
    res.elapsed = time.perf_counter() - t0
    if record:
        res.trajectory = {"frames": run.frames, "hand": scene.hand.name, "interval": run.record_every * opt.timestep,
                          "root": run.roots, "world": scene.world.to_dict()}
    return res


def _bisect_multiple(run: _Runner, w: np.ndarray, steps: int = 6) -> float:
    """Largest s with the pushes s w and -s w both held: doubling from 1
    until a failure (halving when 1 fails), then ``steps`` bisections."""
    def holds(s: float) -> bool:
        return run.push(s * w).held and run.push(-s * w).held

    lo, hi = 0.0, None
    s = 1.0
    if holds(s):
        lo = s
        while hi is None:
            s *= 2.0
            if s > 1e4:
                return lo
            if holds(s):
                lo = s
            else:
                hi = s
    else:
        hi = s
        while lo == 0.0:
            s *= 0.5
            if s < 1e-3:
                return 0.0
            if holds(s):
                lo = s
            else:
                hi = s
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        if holds(mid):
            lo = mid
        else:
            hi = mid
    return lo


def _bisect(run: _Runner, held_at: float, opt: SimulationOptions, mass: float, known_fail: float | None,
            steps: int = 5) -> float:
    """Largest force multiple [N/kg] held in all 6 directions: doubling from
    ``held_at`` until a failure, then ``steps`` bisections."""
    lo, hi = held_at, known_fail
    if hi is None:
        hi = lo * 2.0
        while all(r.held for r in run.six(hi * mass, stop_on_failure=True)):
            lo, hi = hi, hi * 2.0
            if hi > 1e4:
                return lo
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        if all(r.held for r in run.six(mid * mass, stop_on_failure=True)):
            lo = mid
        else:
            hi = mid
    return lo


def simulate(grasps: Sequence | Any, obj=None, hand=None, *, mass: float | None = None, mu: float | None = None,
             bisect: bool = False, ows_samples: int = 0, seed: int = 0, record: bool = False,
             options: SimulationOptions | None = None, progress=None, task_wrench=None, pose_noise=None,
             trials: int = 0, friction_scale: float = 1.0, workers: int = 1, world=None) -> list[SimulationResult]:
    """Simulate grasps (a list, or one :class:`Grasp`): one
    :class:`SimulationResult` each, in order. The scene is compiled once per
    hand and object. See :func:`simulate_grasp` for the arguments.

    ``obj``: the object of every grasp, or a list of one object per grasp
    (grasps of many objects in one call), or None (each loaded from its
    grasp's name). ``world``: a :class:`handplanner.world.World` for
    every grasp (the lift protocol; one object then). ``workers``:
    processes to spread the grasps over
    (:mod:`handplanner.simulate_workers`; the results equal a serial run's
    but for ``elapsed``). ``progress(i, grasp, result)`` after each grasp,
    in order."""
    from .grasp import Grasp

    if isinstance(grasps, Grasp):
        grasps = [grasps]
    grasps = list(grasps)
    for g in grasps:
        if not isinstance(g, Grasp):
            raise InputError(f"simulate: expected Grasp objects, got {type(g).__name__}")
        _check_grasp(g)
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
        raise InputError(f"simulate: workers={workers!r} must be an integer >= 1")
    objects = list(obj) if isinstance(obj, (list, tuple)) else [obj] * len(grasps)
    if len(objects) != len(grasps):
        raise InputError(f"simulate: {len(objects)} objects for {len(grasps)} grasps (one object per grasp, "
                         "or one for all)")
    world = as_world(world, "simulate")
    cache: dict = {}
    items = [(g, *_resolve(g, o, hand, cache)) for g, o in zip(grasps, objects)]
    if world is not None and (bisect or int(ows_samples) or task_wrench is not None):
        raise InputError("simulate: bisect, ows_samples and task_wrench are the free-space pushes; in a world the "
                         "grasps are lifted instead (simulate without world= for them)")
    if world is not None and len({id(o) for _, o, _ in items}) > 1:
        raise InputError("simulate: a world places one object; grasps of several objects need one call each")
    scene_kwargs = dict(mass=mass, options=options) if world is None else dict(mass=mass, options=options, world=world)
    grasp_kwargs = dict(bisect=bisect, ows_samples=ows_samples, seed=seed, record=record, task_wrench=task_wrench,
                        pose_noise=pose_noise, trials=trials, friction_scale=friction_scale, mu=mu)
    if workers > 1 and len(items) > 1:
        from . import simulate_workers

        return simulate_workers.run(items, min(int(workers), len(items)), simulate_grasp,
                                    scene_kwargs, grasp_kwargs, progress)
    scenes: dict = {}
    out = []
    for i, (g, o, h) in enumerate(items):
        scene = cached_scene(scenes, (id(o), id(h)), lambda: Scene(h, o, **scene_kwargs))
        out.append(simulate_grasp(g, scene=scene, **grasp_kwargs))
        if progress is not None:
            progress(i, g, out[-1])
    return out


#: :func:`rerank` replays this many times n distinct grasps, and the
#: next as many while fewer than n of those replayed hold, up to
#: SIMULATE_ROUNDS pools (on the lightest generated objects the best by
#: QM_BF held least often).
SIMULATE_POOL = 3
SIMULATE_ROUNDS = 3


#: With noise trials, a replayed grasp counts as holding when it held at
#: the nominal pose and in at least this share of its trials (6 of 8).
TRIAL_SHARE = 0.75


def rerank(result, n: int | None = None, *, pool: int = SIMULATE_POOL, rounds: int = SIMULATE_ROUNDS,
           options: SimulationOptions | None = None, pose_noise=None, trials: int = 0, friction_scale: float = 1.0,
           seed: int = 0, mass: float | None = None):
    """Re-rank a :class:`handplanner.planner.PlanResult` in physics, in place.

    The best ``pool * n`` distinct grasps the search found
    (:meth:`~handplanner.planner.PlanResult.ranked`; ``n`` default the
    grasps the plan wanted, ``result.n``) are replayed in MuJoCo (:func:`simulate_grasp`, about
    0.03-0.05 s each), then the next ``pool * n`` while fewer than n of those
    replayed hold, up to ``rounds`` pools; they are ranked by holding first
    (all 6 directions, then the number held), the planner's measure second,
    and the best n replace the result's grasps. Each grasp carries its
    ``simulation``; ``result.simulated`` counts the grasps replayed and
    ``result.simulation_time`` their seconds. The object, hand and friction
    are the result's (as planned), and so is its world: a plan on a table
    (``plan(scene=world)``) is re-ranked by lifting its grasps off the
    table (``held`` = lifted). Returns ``result``.

    With ``trials`` noise trials (``pose_noise``, ``friction_scale``, ``seed``
    as :func:`simulate_grasp`'s), the grasps are ranked by their share of
    trials held first, and a grasp counts as holding for the rounds when it
    held at the nominal pose and in at least TRIAL_SHARE of its trials.
    """
    n = result.n if n is None else int(n)
    if n < 1 or int(pool) < 1 or int(rounds) < 1:
        raise InputError(f"rerank: n={n}, pool={pool} and rounds={rounds} must be >= 1")
    t1 = time.perf_counter()
    size = int(pool) * n
    ranked = result.ranked(int(rounds) * size)
    scene = Scene(result.hand, result.obj, mass=mass, options=options,
                  world=getattr(result, "world", None)) if ranked else None
    chosen = []

    def holds(s: dict) -> bool:
        return bool(s["held"]) and (not trials or (s.get("held_share") or 0.0) >= TRIAL_SHARE)

    extra = dict(pose_noise=pose_noise, trials=trials, seed=seed) if trials else {}
    if friction_scale != 1.0:
        extra["friction_scale"] = friction_scale
    for i in range(0, len(ranked), size):
        for g in ranked[i:i + size]:
            g.simulation = simulate_grasp(g, scene=scene, mu=result.mu, **extra).to_dict()
            chosen.append(g)
        if sum(holds(g.simulation) for g in chosen) >= n:
            break
    result.simulated = len(chosen)
    measure = result.rank_by
    chosen.sort(key=lambda g: (-(g.simulation.get("held_share") or 0.0), -int(g.simulation["held"]),
                               -g.simulation["held_directions"], -g.qualities[measure]))
    result[:] = chosen[:n]
    result.simulation_time = time.perf_counter() - t1
    return result
