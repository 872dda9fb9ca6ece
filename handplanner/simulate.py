r"""Physics validation of grasps in MuJoCo: DexGraspBench's force-closure test.

A grasp is good when it holds. :func:`simulate` replays planned grasps open
loop in MuJoCo under the protocol of DexGraspBench (the benchmark of BODex,
ICRA 2025):

- **Scene.** The object frame is the world frame. The object is a free body
  at its pose (mass :attr:`GraspObject.mass` or ``mass``, its centre of mass
  and inertia from the mesh), its collision geometry the convex decomposition
  of the mesh (CoACD, cached by mesh hash in :func:`cache_dir`; a convex mesh
  is used as it is). Gravity is off.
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
  integrator, time step 2 ms.
- **Execution.** The joints start at the grasp's ``pregrasp``; the actuator
  targets move linearly pregrasp -> grasp -> squeeze, 0.4 s per stage.
  A grasp whose hand penetrates the object by more than 1 cm at the grasp
  posture fails before it starts.
- **Test.** From the state after the squeeze, for each of the 6 directions
  +-x, +-y, +-z (object = world frame): an external force of
  ``force_multiple * mass`` [N] (default 10 m/s^2 x mass) at the centre of
  mass for 2 s. A direction holds when the object moved less than 5 cm and
  turned less than 15 deg from its pose before the force; the grasp holds
  when all 6 do.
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

import hashlib
import math
import os
import re
import tempfile
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .errors import HandplannerError, InputError, as_number

#: A recorded trajectory keeps every RECORD_EVERY-th step (every 20 ms).
RECORD_EVERY = 10
#: The six test directions (object = world frame).
DIRECTIONS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)


@dataclass(frozen=True)
class SimulationOptions:
    """The protocol's figures (DexGraspBench's force-closure test).

    Attributes:
        timestep: simulation step [s].
        stage_time: duration of each of the stages pregrasp -> grasp and
            grasp -> squeeze [s].
        push_time: duration of each external force [s].
        force_multiple: external force per kg of object mass [N/kg].
        max_displacement: a direction holds below this displacement [m].
        max_rotation: ... and below this rotation [deg].
        max_penetration: a grasp posture penetrating deeper fails [m].
        impratio, noslip_iterations: MuJoCo's friction settings.
        damping_time: actuator damping kv = damping_time * kp [s].
        armature: rotor inertia added to every hand joint [kg m^2] (a
            geared drive's reflected inertia). A URDF's light links (the DLR
            Hand II's 1e-5 kg m^2) make MuJoCo's soft constraints soft in
            proportion: without it a coupled distal joint strayed 0.2 rad
            from its medial joint under a squeeze.
        coacd_threshold: CoACD's concavity threshold (its default 0.05).
    """

    timestep: float = 0.002
    stage_time: float = 0.4
    push_time: float = 2.0
    force_multiple: float = 10.0
    max_displacement: float = 0.05
    max_rotation: float = 15.0
    max_penetration: float = 0.01
    impratio: float = 10.0
    noslip_iterations: int = 2
    damping_time: float = 0.01
    armature: float = 1e-3
    coacd_threshold: float = 0.05


class SimulationError(HandplannerError):
    """The simulator cannot be set up (missing extra, a grasp without a
    pregrasp or squeeze, an unloadable hand)."""


@dataclass
class DirectionResult:
    """One external disturbance: ``wrench`` (force [N], torque [N m] about the
    centre of mass, object frame), whether it ``held``, and the object's
    ``displacement`` [m] and ``rotation`` [deg] at the end (or when it
    first left the thresholds)."""

    wrench: np.ndarray
    held: bool
    displacement: float
    rotation: float

    def to_dict(self) -> dict:
        return {"wrench": [float(x) for x in self.wrench], "held": bool(self.held),
                "displacement": float(self.displacement), "rotation": float(self.rotation)}


@dataclass
class SimulationResult:
    """The outcome of one simulated grasp (like qpsolvers' ``Solution``).

    Attributes:
        held: all 6 directions held (and the start was not penetrating).
        held_directions: how many of the 6 held.
        directions: the 6 :class:`DirectionResult` (empty when the start failed).
        penetration: deepest hand-object penetration at the grasp posture [m].
        closing_displacement, closing_rotation: how far the object moved
            [m] / turned [deg] while the hand closed and squeezed.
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
        reason: why it failed ("" when it held).
        sim_time: wall-clock seconds of the pass/fail test (build excluded).
        trajectory: with ``record``: ``frames``, a list of (time [s], hand
            joint values by name, object position, object rotation, [(contact
            position, force on the object [N])]) every 20 ms of the closing
            and of the 6 pushes in turn (see :func:`replay_html`).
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
    sim_time: float = 0.0
    trajectory: dict | None = field(default=None, repr=False)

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
            "sim_time": float(self.sim_time),
        }


def _mujoco():
    try:
        import mujoco
    except ImportError:  # pragma: no cover - depends on the installation
        raise SimulationError(
            'handplanner.simulate needs MuJoCo: install the sim extra, pip install -e ".[sim]" '
            '(or pip install "handplanner[sim]")') from None
    return mujoco


# ------------------------------------------------------------ decomposition
def cache_dir() -> Path:
    """Where convex decompositions are cached: $HANDPLANNER_CACHE or
    ~/.cache/handplanner, subfolder ``coacd``."""
    base = os.environ.get("HANDPLANNER_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "handplanner")
    return Path(base) / "coacd"


def mesh_hash(vertices: np.ndarray, faces: np.ndarray) -> str:
    """sha256 of a mesh's float64 vertices [m] (scale included) and int64 faces."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(faces, dtype=np.int64).tobytes())
    return h.hexdigest()


def convex_parts(mesh, threshold: float = 0.05, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """Convex pieces (vertices [m], faces) of a watertight mesh for collision.

    A convex mesh is returned as it is; otherwise CoACD's decomposition
    (concavity ``threshold``, ``seed``), cached on disk by mesh hash,
    threshold and seed. Deterministic for a given seed.
    """
    v = np.asarray(mesh.vertices, float)
    f = np.asarray(mesh.faces, np.int64)
    if getattr(mesh, "is_convex", False):
        return [(v, f)]
    # pinocchio before coacd: the first to load wins the symbols they share,
    # and with coacd's, Pinocchio's URDF parser reads "0.05" as "not a float"
    import pinocchio  # noqa: F401

    try:
        import coacd
    except ImportError:
        raise SimulationError(
            'the object is not convex and its convex decomposition needs CoACD: install the sim extra, '
            'pip install -e ".[sim]"') from None
    version = getattr(coacd, "__version__", None) or _dist_version("coacd")
    key = f"{mesh_hash(v, f)}-t{threshold:g}-s{seed}-coacd{version}"
    path = cache_dir() / f"{key}.npz"
    if path.is_file():
        try:
            with np.load(path) as z:
                n = int(z["n"])
                return [(z[f"v{i}"], z[f"f{i}"]) for i in range(n)]
        except (OSError, ValueError, KeyError, zipfile.BadZipFile):
            pass  # a damaged cache file: decompose again and replace it
    coacd.set_log_level("error")
    parts = coacd.run_coacd(coacd.Mesh(v, f), threshold=float(threshold), seed=int(seed))
    out = [(np.asarray(pv, float), np.asarray(pf, np.int64)) for pv, pf in parts]
    path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile(dir=path.parent, suffix=".tmp.npz", delete=False) as fh:
        np.savez(fh, n=len(out), **{f"v{i}": pv for i, (pv, _) in enumerate(out)},
                 **{f"f{i}": pf for i, (_, pf) in enumerate(out)})
    os.replace(fh.name, path)  # atomic: readers see the old file or the whole new one
    return out


def _dist_version(name: str) -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(name)
    except PackageNotFoundError:
        return "unknown"


# ------------------------------------------------------------------ scene
def _quat(R: np.ndarray) -> np.ndarray:
    mujoco = _mujoco()
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).ravel())
    return q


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
        obj: a :class:`handplanner.GraspObject` (object frame = world).
        mass: object mass [kg]; default the object's.
        options: :class:`SimulationOptions`.
    """

    def __init__(self, hand, obj, mass: float | None = None, options: SimulationOptions | None = None) -> None:
        mujoco = _mujoco()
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
        spec.option.gravity = [0.0, 0.0, 0.0]
        root = spec.body(hand.root_frame)
        if root is None:
            raise SimulationError(f"{hand.urdf_path}: MuJoCo's model has no body {hand.root_frame!r} (the root link)")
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
        self.parts = convex_parts(obj.mesh, opt.coacd_threshold)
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

    # -- grasp set-up
    def set_grasp(self, grasp, mu: float | None = None) -> None:
        """Place the hand's root at ``transform_hand_to_object`` and set every
        geometry's sliding friction to the grasp's mu."""
        T = grasp.transform_hand_to_object
        self.model.body_pos[self.root_id] = np.asarray(T.translation, float)
        self.model.body_quat[self.root_id] = _quat(np.asarray(T.rotation, float))
        mu = float(grasp.contacts.mu) if mu is None else as_number(mu, "simulate: mu", positive=True)
        self.model.geom_friction[:, 0] = mu
        self.mu = mu

    def targets(self, values: dict[str, float], what: str = "joint values") -> np.ndarray:
        missing = [j for j in self.joint_names if j not in values]
        if missing:
            raise SimulationError(f"the grasp's {what} lack joints {missing} of {self.hand.name}")
        return np.array([float(values[j]) for j in self.joint_names])

    def set_posture(self, values: dict[str, float]) -> None:
        """Reset to the hand at ``values`` (rad), the object at rest at its pose."""
        mujoco = _mujoco()
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        for jn, v in values.items():
            d.qpos[self.hand_qadr[jn]] = v
        for mj, v in self.hand.mimic_values(self.hand.configuration(values)).items():
            d.qpos[self.mimic_qadr[mj]] = v
        d.qpos[self.object_qadr:self.object_qadr + 7] = [0, 0, 0, 1, 0, 0, 0]
        d.ctrl[:] = self.targets(values)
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


def _rotation_deg(q0: np.ndarray, q1: np.ndarray) -> float:
    """Angle [deg] of the rotation from unit quaternion q0 to q1."""
    dot = abs(float(np.dot(q0, q1)))
    return math.degrees(2.0 * math.acos(min(1.0, dot)))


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
        m, d = scene.model, scene.data
        # the start: penetration at the grasp posture
        scene.set_posture(grasp.joint_values)
        self.start_penetration = scene.penetration()
        scene.set_posture(grasp.pregrasp)
        c_pre, c_gr, c_sq = (scene.targets(x, w) for x, w in ((grasp.pregrasp, "pregrasp"),
                                                                (grasp.joint_values, "joint_values"),
                                                                (grasp.squeeze, "squeeze")))
        self.p0, self.q0 = scene.object_pose()
        n = max(1, int(round(opt.stage_time / opt.timestep)))
        self._record(0.0)
        for a, b in ((c_pre, c_gr), (c_gr, c_sq)):
            for k in range(n):
                d.ctrl[:] = a + (b - a) * (k + 1) / n
                mujoco.mj_step(m, d)
                if record and k % RECORD_EVERY == RECORD_EVERY - 1:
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
        self.frames.append((float(t), q, p, R, forces))

    def push(self, wrench: np.ndarray, stop_early: bool = True) -> DirectionResult:
        """Apply ``wrench`` (force, torque about the centre of mass) for the
        push time from the state after the squeeze."""
        mujoco = _mujoco()
        s, opt = self.scene, self.scene.options
        m, d = s.model, s.data
        mujoco.mj_setState(m, d, self.state, self.kind)
        mujoco.mj_forward(m, d)
        d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number = 0
        d.xfrc_applied[:] = 0.0
        d.xfrc_applied[s.object_id] = wrench
        n = int(round(opt.push_time / opt.timestep))
        t0 = d.time
        dx = dr = 0.0
        for k in range(n):
            mujoco.mj_step(m, d)
            if self.frames is not None and k % RECORD_EVERY == RECORD_EVERY - 1:
                self._record(self.clock + d.time - t0)
            if k % 25 == 24 or k == n - 1:
                p, q = s.object_pose()
                dx, dr = float(np.linalg.norm(p - self.p1)), _rotation_deg(self.q1, q)
                if stop_early and (dx >= opt.max_displacement or dr >= opt.max_rotation):
                    break
        d.xfrc_applied[:] = 0.0
        self.clock += opt.push_time
        if d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number:  # MuJoCo reset an unstable state
            self.unstable = True
            return DirectionResult(np.asarray(wrench, float).copy(), False, math.inf, math.inf)
        held = dx < opt.max_displacement and dr < opt.max_rotation
        return DirectionResult(np.asarray(wrench, float).copy(), bool(held), dx, dr)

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
                   task_wrench=None) -> SimulationResult:
    """Simulate one grasp (see the module docstring for the protocol).

    Args:
        grasp: a :class:`handplanner.Grasp` with ``pregrasp`` and ``squeeze``.
        obj, hand: its object and hand (default: loaded from the grasp's
            names); or ``scene``, a :class:`Scene` built for them (reused
            across grasps of the same hand and object).
        mass: object mass [kg] (default the object's).
        mu: friction coefficient (default the grasp's).
        bisect: also find the largest force multiple [N/kg] held in all 6
            directions (about 6 more tests).
        ows_samples: also test this many random OWS disturbances.
        task_wrench: also find the largest multiple s of this wrench (6,)
            (force [N], torque [N m] about the centre of mass, object
            frame; e.g. (0, 0, 0, 0, 0, 0.01), an axial torque) held in both
            senses (doubling from 1, then 6 bisections): ``max_task_multiple``.
        seed: seed of the OWS samples.
        record: keep the trajectory of the closing and of the 6 pushes
            (for :func:`replay_html`).
    """
    _check_grasp(grasp)
    if int(ows_samples) < 0:
        raise InputError(f"simulate: ows_samples={ows_samples} must be >= 0")
    if task_wrench is not None:
        task_wrench = np.asarray(task_wrench, dtype=float).reshape(-1)
        if task_wrench.shape != (6,) or not np.all(np.isfinite(task_wrench)) or not np.any(task_wrench):
            raise InputError(f"simulate: task_wrench={task_wrench.tolist()} must be 6 finite numbers, not all zero")
    if scene is not None and (mass is not None or options is not None):
        raise InputError("simulate_grasp: mass and options belong to the scene; give them to Scene(), not with scene=")
    if scene is None:
        obj, hand = _resolve(grasp, obj, hand, {})
        scene = Scene(hand, obj, mass=mass, options=options)
    opt = scene.options
    t0 = time.perf_counter()
    run = _Runner(scene, grasp, mu, record)
    force = opt.force_multiple * scene.mass
    common = dict(penetration=run.start_penetration,
                  closing_displacement=float(np.linalg.norm(run.p1 - run.p0)),
                  closing_rotation=_rotation_deg(run.q0, run.q1), contacts=run.contacts,
                  fingers_in_contact=run.bodies, mass=scene.mass, force=force)
    if run.unstable:  # MuJoCo reset the state while closing: nothing after it means anything
        res = SimulationResult(False, 0, [], reason="the simulation was unstable while the hand closed", **common)
        res.max_force_multiple = 0.0 if bisect else None
        if task_wrench is not None:
            res.task_wrench, res.max_task_multiple = task_wrench, 0.0
        res.sim_time = time.perf_counter() - t0
        return res
    if run.start_penetration > opt.max_penetration:
        res = SimulationResult(False, 0, [], reason=f"the grasp posture penetrates the object by "
                               f"{1000 * run.start_penetration:.1f} mm (> {1000 * opt.max_penetration:.0f} mm)",
                               **common)
        res.max_force_multiple = 0.0 if bisect else None
        if task_wrench is not None:
            res.task_wrench, res.max_task_multiple = task_wrench, 0.0
        res.sim_time = time.perf_counter() - t0
        return res
    dirs = run.six(force)
    held = [r.held for r in dirs]
    reason = "" if all(held) else ("the simulation was unstable; " if run.unstable else "") + "moved under " + ", ".join(
        f"{'+-'[int(u[np.argmax(np.abs(u))] < 0)]}{'xyz'[int(np.argmax(np.abs(u)))]}"
        for u, h in zip(DIRECTIONS, held) if not h)
    res = SimulationResult(all(held), int(sum(held)), dirs, reason=reason, **common)
    res.sim_time = time.perf_counter() - t0
    if record:
        res.trajectory = {"frames": run.frames, "hand": scene.hand.name}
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
        W = ows_disturbances(scene.obj, int(ows_samples), mu=scene.mu, seed=seed) * force
        W = np.hstack([W[:, :3] @ R1.T, W[:, 3:] @ R1.T])
        res.ows_share = float(np.mean([run.push(w).held for w in W]))
    if task_wrench is not None:
        w = np.concatenate([R1 @ task_wrench[:3], R1 @ task_wrench[3:]])
        res.task_wrench = task_wrench
        res.max_task_multiple = _bisect_multiple(run, w)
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


def ows_disturbances(obj, n: int, mu: float = 0.5, seed: int = 0) -> np.ndarray:
    """(n, 6) random unit OWS disturbances: a unit force at a random surface
    point (area-weighted), its direction uniform in the cone of half-angle
    atan(mu) around the inward normal, with its torque about the centre of
    mass [N m per N]."""
    rng = np.random.default_rng(seed)
    pts, normals = obj.sample_surface(int(n), seed=rng)
    half = math.atan(float(mu))
    cos_t = 1.0 - rng.random(n) * (1.0 - math.cos(half))
    sin_t = np.sqrt(1.0 - cos_t**2)
    phi = rng.random(n) * 2 * math.pi
    from .closing import tangent_basis

    axis = -np.asarray(normals, float)
    e1, e2 = tangent_basis(axis)
    f = cos_t[:, None] * axis + sin_t[:, None] * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)
    tau = np.cross(np.asarray(pts, float) - np.asarray(obj.center_of_mass, float), f)
    return np.hstack([f, tau])


def simulate(grasps: Sequence | Any, obj=None, hand=None, *, mass: float | None = None, mu: float | None = None,
             bisect: bool = False, ows_samples: int = 0, seed: int = 0, record: bool = False,
             options: SimulationOptions | None = None, progress=None, task_wrench=None) -> list[SimulationResult]:
    """Simulate grasps (a list, or one :class:`Grasp`): one
    :class:`SimulationResult` each, in order. The scene is compiled once per
    hand and object. See :func:`simulate_grasp` for the arguments."""
    from .grasp import Grasp

    if isinstance(grasps, Grasp):
        grasps = [grasps]
    grasps = list(grasps)
    for g in grasps:
        if not isinstance(g, Grasp):
            raise InputError(f"simulate: expected Grasp objects, got {type(g).__name__}")
        _check_grasp(g)
    cache: dict = {}
    scenes: dict = {}
    out = []
    for i, g in enumerate(grasps):
        o, h = _resolve(g, obj, hand, cache)
        key = (id(o), id(h))
        if key not in scenes:
            scenes[key] = Scene(h, o, mass=mass, options=options)
        out.append(simulate_grasp(g, scene=scenes[key], mu=mu, bisect=bisect, ows_samples=ows_samples,
                                  seed=seed, record=record, task_wrench=task_wrench))
        if progress is not None:
            progress(i, g, out[-1])
    return out


def replay_html(result: SimulationResult, grasp, obj, hand, path) -> str:
    """Write a self-contained meshcat page of a recorded simulation
    (``simulate(..., record=True)``): the object (light blue) moving, the
    hand (orange) closing and squeezing, the hand-object contact forces as
    yellow bars (pointing along the force on the object, the largest 0.4
    object sizes long), then each of the 6 pushes in turn (+x, -x, +y, -y,
    +z, -z, 2 s each, from the state after the squeeze). Play it under Open
    Controls -> Animations."""
    from meshcat.animation import Animation

    from . import viz

    if not result.trajectory or not result.trajectory.get("frames"):
        raise InputError("replay_html: the result has no trajectory: simulate with record=True")
    frames = result.trajectory["frames"]
    _, g = viz._meshcat()
    viewer = viz.GraspViewer()
    try:
        viewer.show_object(obj)
        viewer.add_grasp(grasp, hand, 0)
        drawing = viewer._hand(hand)
        size = float(np.max(obj.mesh.extents))
        fmax = max((float(np.linalg.norm(f)) for fr in frames for _, f in fr[4]), default=1.0) or 1.0
        slots = max((len(fr[4]) for fr in frames), default=0)
        bar = g.Cylinder(height=1.0, radius=0.006 * size)
        for i in range(slots):
            viewer.vis["simforces"][str(i)].set_object(bar, g.MeshLambertMaterial(color=viz.COLORS["force"]))
            viewer.vis["simforces"][str(i)].set_transform(_bar(np.zeros(3), np.zeros(3))[0])
        fps = int(round(1.0 / (RECORD_EVERY * SimulationOptions().timestep)))  # one key frame per record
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
