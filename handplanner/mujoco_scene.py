"""The MuJoCo scene of a hand and an object, compiled once for many grasps.

:class:`Scene` builds the MuJoCo model of :mod:`handplanner.simulate`'s
protocol (see there): the hand's URDF through ``mujoco.MjSpec`` with its
root placed per grasp, position actuators at the hand's joint stiffness,
coupled joints as equalities, the object a free body whose collision
geometry is its convex decomposition (:mod:`handplanner.decomposition`).
With a :class:`handplanner.world.World` the model is in the world frame
instead: gravity on, the table and the obstacles static geoms, the object
resting at its pose, and the hand's root on three slide joints along the
world axes (position actuated, the hand's weight compensated) so that it can
lift. :class:`SimulationOptions` holds the protocol's figures. MuJoCo is the
optional ``sim`` extra.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .decomposition import convex_parts
from .errors import InputError, SimulationError, as_number

__all__ = ["Scene", "SimulationOptions"]


@dataclass(frozen=True)
class SimulationOptions:
    """The protocol's figures (DexGraspBench's force-closure test).

    Attributes:
        timestep: simulation step [s] (DexGraspBench's 4 ms).
        stage_time: duration of each of the stages pregrasp -> grasp and
            grasp -> squeeze [s].
        push_time: duration of each external force [s].
        settle: when a push that has settled ends early: stages (from
            [s], safety s, margin m). From a stage's time on, a push ends
            once over the last two windows of ``settle_window`` [s] the
            object's speed v (the later window's) and its growth a (window
            to window) project its displacement at the end of the push,
            x + s (v r + a r^2 / 2) (r the time left, a counted only when
            positive), below m times ``max_displacement``, and the same for
            its rotation. The first stage ends a push at rest early (from
            0.4 s, a quarter of each threshold); the second, from 0.6 s,
            also one that came to rest further from its start (3/4 of each
            threshold, the motion still to come counted twice). An object
            that still moves, at a steady rate or faster and faster, runs
            on. Empty: every push lasts ``push_time``. The outcome agrees
            with :meth:`reference`'s (``benchmarks/bench_protocol.py``).
        settle_window: see ``settle``.
        force_multiple: external force per kg of object mass [N/kg].
        max_displacement: a direction holds below this displacement [m].
        max_rotation: ... and below this rotation [rad] (15 deg).
        max_penetration: a grasp posture penetrating deeper fails [m].
        impratio, noslip_iterations: MuJoCo's friction settings.
        damping_time: actuator damping kv = damping_time * kp [s].
        armature: rotor inertia added to every hand joint [kg m^2] (a
            geared drive's reflected inertia). A URDF's light links (the DLR
            Hand II's 1e-5 kg m^2) make MuJoCo's soft constraints soft in
            proportion: without it a coupled distal joint strayed 0.2 rad
            from its medial joint under a squeeze.
        coacd_threshold: CoACD's concavity threshold (its default 0.05).
        gravity: gravity's magnitude in a world [m/s^2] (along -z; free
            space has none).
        lift_height, lift_time, hold_time: in a world, the hand's root rises
            ``lift_height`` [m] over ``lift_time`` [s] (a smooth step, at
            rest at both ends) and holds ``hold_time`` [s].
        min_lift: the lift succeeds when the object rose at least this [m]
            (and stayed within ``max_displacement`` and ``max_rotation`` of
            its pose relative to the hand at the end of the squeeze).
        root_stiffness, root_damping: the root's slide actuators in a world
            [N/m], [N s/m] (damping ratio 1.3 on the DLR Hand II's 1.1 kg).
    """

    timestep: float = 0.004
    stage_time: float = 0.4
    push_time: float = 2.0
    settle: tuple[tuple[float, float, float], ...] = ((0.4, 1.0, 0.25), (0.6, 2.0, 0.75))
    settle_window: float = 0.1
    force_multiple: float = 10.0
    max_displacement: float = 0.05
    max_rotation: float = math.radians(15.0)
    max_penetration: float = 0.01
    impratio: float = 10.0
    noslip_iterations: int = 2
    damping_time: float = 0.01
    armature: float = 1e-3
    coacd_threshold: float = 0.05
    gravity: float = 9.81
    lift_height: float = 0.10
    lift_time: float = 1.0
    hold_time: float = 2.0
    min_lift: float = 0.08
    root_stiffness: float = 2e4
    root_damping: float = 400.0

    @classmethod
    def reference(cls) -> "SimulationOptions":
        """The protocol before it was made fast: a 2 ms step and every push
        the full ``push_time`` (what ``benchmarks/bench_protocol.py``
        compares the default with)."""
        return cls(timestep=0.002, settle=())


def _mujoco():
    try:
        import mujoco
    except ImportError:  # pragma: no cover - depends on the installation
        raise SimulationError(
            'handplanner.simulate needs MuJoCo: install the sim extra, pip install -e ".[sim]" '
            '(or pip install "handplanner[sim]")') from None
    return mujoco


def _quat(R: np.ndarray) -> np.ndarray:
    mujoco = _mujoco()
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).ravel())
    return q


def object_parts(obj, options: SimulationOptions) -> list[tuple[np.ndarray, np.ndarray]]:
    """The object's collision geometry in the scene: the convex pieces of
    its mesh (:func:`handplanner.decomposition.convex_parts`, cached)."""
    return convex_parts(obj.mesh, options.coacd_threshold, name=str(getattr(obj, "path", None) or obj.name))


def as_world(world, what: str = "simulate"):
    """``world`` as a :class:`handplanner.world.World` (a World, or its
    :meth:`~handplanner.world.World.to_dict`), None for None."""
    from .world import World

    if world is None or isinstance(world, World):
        return world
    if isinstance(world, dict):
        return World.from_dict(world)
    raise InputError(f"{what}: world={world!r} is not a handplanner.World (nor its to_dict())")


def _urdf_text(hand) -> str:
    """The hand's URDF with package:// and relative mesh paths made absolute."""
    text = Path(hand.urdf_path).read_text()
    base = Path(hand.urdf_path).parent

    def resolve(m: re.Match) -> str:
        ref = m.group(1)
        if ref.startswith("package://"):
            rel = ref[len("package://"):]
            for d in hand._package_dirs:
                cand = Path(d) / rel
                if cand.exists():
                    return f'filename="{cand}"'
            return m.group(0)
        p = Path(ref)
        return f'filename="{p if p.is_absolute() else (base / p).resolve()}"'

    return re.sub(r'filename="([^"]+)"', resolve, text)


class Scene:
    """A compiled MuJoCo model of one hand and one object; grasps are set on
    it (root pose, friction) without recompiling.

    Args:
        hand: a :class:`handplanner.Hand`.
        obj: a :class:`handplanner.GraspObject` (without a world: object
            frame = MuJoCo's world, no gravity, the hand's root fixed).
        mass: object mass [kg]; default the object's.
        options: :class:`SimulationOptions`.
        world: a :class:`handplanner.world.World` (or its ``to_dict()``):
            MuJoCo's world is its frame; gravity (0, 0, -``options.gravity``);
            the table a plane at ``table_height`` (none when None); each
            obstacle a static geom (box, sphere, or a mesh's convex pieces)
            at its pose; the object's free body at
            ``transform_object_to_world``; the hand's root at
            ``transform_object_to_world * transform_hand_to_object`` (per
            grasp) on three slide joints along the world's x, y, z (its
            orientation fixed), driven by position actuators
            (``root_stiffness``, ``root_damping``), every hand body
            gravity-compensated.
    """

    def __init__(self, hand, obj, mass: float | None = None, options: SimulationOptions | None = None,
                 world=None) -> None:
        mujoco = _mujoco()
        self.world = world = as_world(world, "Scene")
        self.hand, self.obj = hand, obj
        self.options = opt = options or SimulationOptions()
        self.mass = float(obj.mass) if mass is None else as_number(mass, "simulate: mass", positive=True)
        try:
            spec = mujoco.MjSpec.from_string(_urdf_text(hand))
        except Exception as exc:
            raise SimulationError(f"{hand.urdf_path}: MuJoCo cannot load this URDF: {exc}") from exc
        # URDF inertias that violate the triangle inequality (the Allegro's)
        # are made physical, as MuJoCo's compiler offers
        spec.compiler.balanceinertia = True
        spec.option.timestep = opt.timestep
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
        spec.option.impratio = opt.impratio
        spec.option.noslip_iterations = int(opt.noslip_iterations)
        spec.option.gravity = [0.0, 0.0, 0.0] if world is None else [0.0, 0.0, -float(opt.gravity)]
        root = spec.body(hand.root_frame)
        if root is None:
            raise SimulationError(f"{hand.urdf_path}: MuJoCo's model has no body {hand.root_frame!r} (the root link)")
        if world is not None:  # the hand's bodies, before the object's and the world's are added
            for b in spec.bodies:
                if b.name != "world":
                    b.gravcomp = 1.0
            for k, axis in enumerate(np.eye(3)):  # axes set per grasp: the world's, in the root's frame
                root.add_joint(name=f"root_slide{k}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=list(axis))
        for j in spec.joints:  # URDF joint friction and damping ignored; the drives' inertia
            j.damping = np.zeros_like(np.asarray(j.damping)) if np.ndim(j.damping) else 0.0
            j.frictionloss = 0.0
            j.armature = opt.armature
        # coupled joints: q_mimic = multiplier * q_source + offset
        for eq in list(spec.equalities):
            spec.delete(eq)
        for mimic, (src, mult, off) in hand.coupled.items():
            coef = np.zeros(mujoco.mjNEQDATA)
            coef[:2] = off, mult
            eq = spec.add_equality(type=mujoco.mjtEq.mjEQ_JOINT, name1=mimic, name2=src, data=coef)
            eq.solref = [2.0 * opt.timestep, 1.0]  # as stiff as the time step allows: a rigid coupling
        for g in spec.geoms:
            g.contype, g.conaffinity, g.condim = 1, 1, 3
        # self-collision off between a body and its ancestors up to two
        # moving joints up the tree (fixed joints, e.g. to a fingertip body,
        # do not count), and for the description's pairs
        names = {b.name for b in spec.bodies}
        moving = set(hand.joint_names) | set(hand.coupled)
        up = {child: (parent, joint in moving) for joint, (parent, child) in hand._links.items()}
        pairs = set()
        for body in names:
            link, hops = body, 0
            while link in up and hops <= 2:
                parent, counts = up[link]
                hops += int(counts)
                if hops <= 2 and parent in names:
                    pairs.add(frozenset((body, parent)))
                link = parent
        for pair in (hand._desc.get("self_collision", {}) or {}).get("ignore", []):
            if all(l in names for l in pair):
                pairs.add(frozenset(pair))
        for pair in sorted(tuple(sorted(p)) for p in pairs if len(p) == 2):
            spec.add_exclude(bodyname1=pair[0], bodyname2=pair[1])
        # the object: a free body, convex pieces, mass properties from the mesh
        body = spec.worldbody.add_body(name="object")
        body.add_freejoint(name="object_free")
        com = np.asarray(obj.center_of_mass, float)
        inertia = np.asarray(obj.inertia, float) * (self.mass / float(obj.mass))
        w, V = np.linalg.eigh(0.5 * (inertia + inertia.T))
        if np.linalg.det(V) < 0:
            V[:, 0] *= -1
        body.explicitinertial = True
        body.mass = self.mass
        body.ipos = com
        body.iquat = _quat(V)
        body.inertia = np.maximum(w, 1e-12)
        self.parts = object_parts(obj, opt)
        for i, (pv, pf) in enumerate(self.parts):
            spec.add_mesh(name=f"object_part{i}", uservert=pv.ravel(), userface=pf.astype(np.int32).ravel())
            body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"object_part{i}", density=0.0,
                          contype=1, conaffinity=1, condim=3)
        self.joint_names = tuple(hand.joint_names)
        for jn in self.joint_names:
            kp = float(hand.joint_stiffness[jn])
            a = spec.add_actuator(name=jn, target=jn, trntype=mujoco.mjtTrn.mjTRN_JOINT)
            a.set_to_position(kp=kp, kv=opt.damping_time * kp)
            tl = hand.torque_limits.get(jn, math.inf)
            if math.isfinite(tl):
                a.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
                a.forcerange = [-tl, tl]
            a.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
        if world is not None:
            for k in range(3):
                a = spec.add_actuator(name=f"root_slide{k}", target=f"root_slide{k}", trntype=mujoco.mjtTrn.mjTRN_JOINT)
                a.set_to_position(kp=float(opt.root_stiffness), kv=float(opt.root_damping))
                a.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
            self._add_world(spec, world)
        try:
            self.model = spec.compile()
        except Exception as exc:
            raise SimulationError(f"MuJoCo cannot compile the scene of {hand.name} ({hand.urdf_path}) and {obj.name} "
                                  f"({getattr(obj, 'path', None) or 'no file'}): {exc}") from exc
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.root_id = m.body(hand.root_frame).id
        self.object_id = m.body("object").id
        self.hand_qadr = {jn: int(m.jnt_qposadr[m.joint(jn).id]) for jn in self.joint_names}
        self.mimic_qadr = {mj: int(m.jnt_qposadr[m.joint(mj).id]) for mj in hand.coupled}
        self.object_qadr = int(m.jnt_qposadr[m.joint("object_free").id])
        self.hand_ctrl = slice(0, len(self.joint_names))  # the hand's actuators (the root's follow in a world)
        self.hand_bodies = np.array([b != 0 and b != self.object_id for b in range(m.nbody)])
        if world is not None:
            self.slide_jnt = np.array([m.joint(f"root_slide{k}").id for k in range(3)])
            self.slide_qadr = m.jnt_qposadr[self.slide_jnt].copy()
            self.slide_ctrl = np.array([m.actuator(f"root_slide{k}").id for k in range(3)])
            self.transform_object_to_world = np.asarray(world.transform_object_to_world, float)
            self.object_qpos0 = np.concatenate([self.transform_object_to_world[:3, 3],
                                                _quat(self.transform_object_to_world[:3, :3])])
        else:
            self.object_qpos0 = np.array([0, 0, 0, 1, 0, 0, 0], float)

    def _add_world(self, spec, world) -> None:
        """The table and the obstacles: static geoms of MuJoCo's world body."""
        mujoco = _mujoco()
        contact = dict(contype=1, conaffinity=1, condim=3)
        if world.table_height is not None:
            spec.worldbody.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0.0, 0.0, 0.01],
                                    pos=[0.0, 0.0, float(world.table_height)], **contact)
        used = {"table"}
        for i, o in enumerate(world.obstacles):
            T = np.asarray(o.transform_obstacle_to_world, float)
            pose = dict(pos=T[:3, 3].tolist(), quat=_quat(T[:3, :3]).tolist())
            name = o.name or f"obstacle{i}"
            name = name if name not in used else f"{name}_{i}"  # geom names are unique in MuJoCo
            used.add(name)
            if o.kind == "box":
                spec.worldbody.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX,
                                        size=(0.5 * np.asarray(o.size, float)).tolist(), **pose, **contact)
            elif o.kind == "sphere":
                spec.worldbody.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[float(o.radius), 0, 0],
                                        **pose, **contact)
            elif o.kind == "mesh":  # MuJoCo collides convex hulls: a concave mesh as its convex pieces
                import trimesh

                mesh = trimesh.Trimesh(np.asarray(o.vertices, float), np.asarray(o.faces, np.int64), process=False)
                for k, (pv, pf) in enumerate(convex_parts(mesh, self.options.coacd_threshold, name=o.name or name)):
                    spec.add_mesh(name=f"world_{name}_part{k}", uservert=pv.ravel(),
                                  userface=pf.astype(np.int32).ravel())
                    spec.worldbody.add_geom(name=f"{name}_part{k}", type=mujoco.mjtGeom.mjGEOM_MESH,
                                            meshname=f"world_{name}_part{k}", **pose, **contact)
            else:
                raise InputError(f"Scene: obstacle {o.name!r} has kind {o.kind!r}, not box, sphere or mesh")

    # -- grasp set-up
    def set_grasp(self, grasp, mu: float | None = None) -> None:
        """Place the hand's root at ``transform_hand_to_object`` (in a world:
        at ``transform_object_to_world * transform_hand_to_object``, the
        root's slide axes the world's) and set every geometry's sliding
        friction to the grasp's mu."""
        T = grasp.transform_hand_to_object
        R, p = np.asarray(T.rotation, float), np.asarray(T.translation, float)
        if self.world is not None:
            Tow = self.transform_object_to_world
            R, p = Tow[:3, :3] @ R, Tow[:3, :3] @ p + Tow[:3, 3]
            self.model.jnt_axis[self.slide_jnt] = R  # row k of R: the world's axis k in the root's frame
        self.model.body_pos[self.root_id] = p
        self.model.body_quat[self.root_id] = _quat(R)
        # the joint impedance the squeeze's targets are for (the grasp's, else the hand's)
        K = getattr(grasp, "joint_stiffness", None) or self.hand.joint_stiffness
        kp = np.array([float(K.get(j, self.hand.joint_stiffness[j])) for j in self.joint_names])
        m = self.model
        m.actuator_gainprm[self.hand_ctrl, 0] = kp
        m.actuator_biasprm[self.hand_ctrl, 1] = -kp
        m.actuator_biasprm[self.hand_ctrl, 2] = -self.options.damping_time * kp
        mu = float(grasp.contacts.mu) if mu is None else as_number(mu, "simulate: mu", positive=True)
        self.model.geom_friction[:, 0] = mu
        self.mu = mu

    def targets(self, values: dict[str, float], what: str = "joint values") -> np.ndarray:
        missing = [j for j in self.joint_names if j not in values]
        if missing:
            raise SimulationError(f"the grasp's {what} lack joints {missing} of {self.hand.name}")
        return np.array([float(values[j]) for j in self.joint_names])

    def set_posture(self, values: dict[str, float]) -> None:
        """Reset to the hand at ``values`` (rad), the object at rest at its
        pose (in a world: ``transform_object_to_world``; the root's slides
        at 0)."""
        mujoco = _mujoco()
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        for jn, v in values.items():
            d.qpos[self.hand_qadr[jn]] = v
        for mj, v in self.hand.mimic_values(self.hand.configuration(values)).items():
            d.qpos[self.mimic_qadr[mj]] = v
        d.qpos[self.object_qadr:self.object_qadr + 7] = self.object_qpos0
        d.ctrl[self.hand_ctrl] = self.targets(values)
        mujoco.mj_forward(m, d)

    # -- measurements
    def object_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Centre of mass [m] and orientation quaternion of the object."""
        return self.data.xipos[self.object_id].copy(), self.data.xquat[self.object_id].copy()

    def hand_object_contacts(self) -> list[tuple[int, float, np.ndarray, np.ndarray]]:
        """(hand body id, distance [m], position, force on the object
        [N, world]) of every hand-object contact."""
        mujoco = _mujoco()
        m, d = self.model, self.data
        out = []
        f6 = np.zeros(6)
        for i in range(d.ncon):
            c = d.contact[i]
            b1, b2 = m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]
            if (b1 == self.object_id) == (b2 == self.object_id):
                continue
            mujoco.mj_contactForce(m, d, i, f6)
            frame = np.asarray(c.frame, float).reshape(3, 3)
            f_world = frame.T @ f6[:3]   # force on geom2 along the contact frame (normal from geom1 to geom2)
            if b1 == self.object_id:     # the force on the object (geom1) is the opposite
                f_world, hb = -f_world, b2
            else:
                hb = b1
            out.append((int(hb), float(c.dist), np.asarray(c.pos, float).copy(), f_world))
        return out

    def penetration(self) -> float:
        """Deepest hand-object penetration [m] at the current state."""
        return max((-dist for _, dist, _, _ in self.hand_object_contacts()), default=0.0)

    def hand_world_contacts(self) -> list[tuple[int, int, float]]:
        """(hand body id, world geom id, distance [m]) of every contact of
        the hand with the table or an obstacle (none without a world)."""
        m, d = self.model, self.data
        out = []
        for i in range(d.ncon):
            c = d.contact[i]
            b1, b2 = m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]
            if b1 == 0 and self.hand_bodies[b2]:
                out.append((int(b2), int(c.geom1), float(c.dist)))
            elif b2 == 0 and self.hand_bodies[b1]:
                out.append((int(b1), int(c.geom2), float(c.dist)))
        return out

    def world_penetration(self) -> tuple[float, str]:
        """Deepest penetration of the hand into the table or an obstacle [m]
        at the current state, and the hand body and world geom of it ("" when
        none)."""
        deepest, where = 0.0, ""
        for b, g, dist in self.hand_world_contacts():
            if -dist > deepest:
                deepest = -dist
                where = f"{self.model.body(b).name} into the {self.model.geom(g).name}"
        return deepest, where

    def root_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Position [m] and rotation matrix of the hand's root (MuJoCo's world frame)."""
        return self.data.xpos[self.root_id].copy(), self.data.xmat[self.root_id].reshape(3, 3).copy()
