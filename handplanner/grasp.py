"""A planned grasp: hand pose, joint values by name, contacts and qualities."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pinocchio as pin

from .contacts import Contacts
from .errors import InputError


@dataclass
class Grasp:
    """One grasp of a hand on an object.

    Attributes:
        object_name, hand_name: what was grasped with what.
        transform_hand_to_object: pose of the hand's root frame in the object
            frame (maps hand coordinates into object coordinates), metres.
        joint_values: the grasp posture, fingers touching the object:
            independent joint values by joint name [rad].
        contacts: contacts (object frame, outward normals), each labelled
            with its finger (a fingertip) or link (a phalanx or the palm).
        pregrasp: joint values [rad] opened along the preshape's closing
            motion, clear of the object: where a controller starts closing.
        squeeze: joint targets [rad] of the hand's joint impedance
            controller that realise ``contact_forces``:
            q_squeeze = q_grasp + K^-1 tau (K the grasp's ``joint_stiffness``).
        joint_stiffness: the impedance K [N m/rad] by joint name that the
            squeeze's targets are for: the hand's ``joint_stiffness``, lowered
            on the joints of a finger whose target would lie less than
            :data:`handplanner.execution.SQUEEZE_DEPTH` past its contact
            (a controller sets it with the targets); None: the hand's.
        contact_forces: (k, 3) forces the hand applies on the object at the
            contacts [N, object frame]: the balanced squeeze of the grasp
            force optimisation (:mod:`handplanner.forces`), preloaded to the
            hand's ``squeeze_force`` (its largest contact force); planned in
            a scene, plus the forces that carry the object's weight (their
            sum is m g along the world's up).
        joint_torques: the joint torques that produce them, tau = sum_i
            J_i^T f_i, by joint name [N m], given by the actuators (a joint
            at a limit that tau pushes into has its squeeze target beyond
            the limit).
        forces: the force optimisation's figures: ``max_force`` (largest
            contact force over the disturbances it resists [N]),
            ``squeeze_force`` (the squeeze's largest contact force [N]),
            ``disturbance`` (force at the centre of mass it balances in each
            of the 6 axis directions [N]), ``min_normal_force`` [N],
            ``elapsed`` [s], the force optimisation's.
        qualities: "qm_bf" (OWS ellipsoid, eq. 6), "qm_bf_hull" (exact),
            "inscribed_ball" (raw units), "inscribed_ball_torque_scaled"
            (Pollard), "epsilon_l1" (GraspIt!/Dex-Net), all for unit finger
            forces about the object's centre of mass; "contact_spread" [rad]
            (the largest fingertip normal turn under a 7 mm pose error),
            "squeeze_depth" [m] (the least distance of a squeeze target past
            its contact along the normal, at ``joint_stiffness``) and
            "robust" (the ranking measure, x 0.25 when the spread passes 15
            deg and x 0.25 when the depth is under 2.5 mm: the default
            ranking, :data:`handplanner.candidates.ROBUST_SHIFT`).
        force_closure: certified by the quality module.
        preshape: the preshape that was closed.
        stats: search statistics (candidates evaluated, time to this grasp...).
        simulation: the physics check's summary when the grasp was simulated
            (:meth:`handplanner.simulate.SimulationResult.to_dict`: ``held``,
            ``held_directions``, displacements...), else None.
        object_path, object_scale: how to reload the object.
        transform_object_to_world: planned in a scene (a
            :class:`handplanner.World`), the object's pose in its world;
            None in free space. Then :attr:`transform_hand_to_world` is the
            hand's pose there (the pose an arm moves the hand to).
        tws: the task wrench space that ranked the grasp, as its description
            (:attr:`handplanner.tws.TaskWrenchSpace.description`, e.g.
            {"kind": "ows", "method": "ellipsoid", ...} or {"kind":
            "torque", "axis": [0, 0, 1], "magnitude": 0.5, ...}); with a
            task space its quality is ``qualities["qm"]``.
    """

    object_name: str
    hand_name: str
    transform_hand_to_object: pin.SE3
    joint_values: dict[str, float]
    contacts: Contacts
    qualities: dict[str, float]
    force_closure: bool
    preshape: str
    stats: dict[str, Any] = field(default_factory=dict)
    object_path: str | None = None
    object_scale: float = 1.0
    pregrasp: dict[str, float] | None = None
    squeeze: dict[str, float] | None = None
    contact_forces: np.ndarray | None = None
    joint_torques: dict[str, float] | None = None
    joint_stiffness: dict[str, float] | None = None
    forces: dict[str, float] = field(default_factory=dict)
    simulation: dict | None = None
    tws: dict | None = None
    transform_object_to_world: pin.SE3 | None = None

    #: Keys of :meth:`to_dict` that files written before grasps were
    #: executable (pregrasp, squeeze, forces) lack.
    EXECUTION_KEYS = ("pregrasp", "squeeze", "contact_forces", "joint_torques")

    @property
    def transform_hand_to_world(self) -> pin.SE3 | None:
        """The hand's root frame in the world of a scene's grasp,
        transform_object_to_world * transform_hand_to_object; None in free space."""
        if self.transform_object_to_world is None:
            return None
        return self.transform_object_to_world * self.transform_hand_to_object

    @property
    def quality(self) -> float:
        """QM_BF, the ranking measure."""
        return float(self.qualities.get("qm_bf", float("nan")))

    def contacts_per_finger(self) -> dict[str, int]:
        """Number of contacts of each finger."""
        out: dict[str, int] = {}
        for label in self.contacts.labels or ():
            out[label] = out.get(label, 0) + 1
        return out

    def to_dict(self) -> dict:
        """JSON-ready dict; joint values keyed by name."""
        return {
            "object": {"name": self.object_name, "path": self.object_path, "scale": self.object_scale},
            "hand": self.hand_name,
            "preshape": self.preshape,
            "transform_hand_to_object": _se3_dict(self.transform_hand_to_object),
            "joint_values": {k: float(v) for k, v in self.joint_values.items()},
            "contacts": self.contacts.to_dict(),
            "qualities": {k: float(v) for k, v in self.qualities.items()},
            "force_closure": bool(self.force_closure),
            "stats": {k: (float(v) if isinstance(v, (float, np.floating)) else v) for k, v in self.stats.items()},
            "pregrasp": _joint_dict(self.pregrasp),
            "squeeze": _joint_dict(self.squeeze),
            "contact_forces": None if self.contact_forces is None else np.asarray(self.contact_forces, float).tolist(),
            "joint_torques": _joint_dict(self.joint_torques),
            "joint_stiffness": _joint_dict(self.joint_stiffness),
            "forces": {k: float(v) for k, v in self.forces.items()},
            "simulation": self.simulation,
            "tws": self.tws,
            **({} if self.transform_object_to_world is None else {
                "transform_object_to_world": _se3_dict(self.transform_object_to_world),
                "transform_hand_to_world": _se3_dict(self.transform_hand_to_world)}),
        }

    @classmethod
    def from_dict(cls, data: dict) -> "Grasp":
        """Inverse of :meth:`to_dict`. A dict from an older file without the
        execution fields (pregrasp, squeeze, contact forces, joint torques)
        loads with them None and a warning that names them."""
        missing = [k for k in cls.EXECUTION_KEYS if data.get(k) is None]
        if missing:
            warnings.warn(
                f"Grasp.from_dict: the grasp ({data.get('object', {}).get('name', '?')}, {data.get('hand', '?')}) has "
                f"no {', '.join(missing)} (a file from before grasps carried them, or a grasp whose forces were "
                "not optimised): they are None; re-plan it for an executable grasp",
                UserWarning, stacklevel=2)
        try:
            T_ow = data.get("transform_object_to_world")
            obj = data["object"]
            return cls(
                object_name=str(obj["name"]),
                hand_name=str(data["hand"]),
                transform_hand_to_object=_read_se3(data["transform_hand_to_object"], "transform_hand_to_object"),
                joint_values={str(k): float(v) for k, v in data["joint_values"].items()},
                contacts=Contacts.from_dict(data["contacts"]),
                qualities={str(k): float(v) for k, v in data["qualities"].items()},
                force_closure=bool(data["force_closure"]),
                preshape=str(data["preshape"]),
                stats=dict(data.get("stats", {})),
                object_path=obj.get("path"),
                object_scale=float(obj.get("scale", 1.0)),
                pregrasp=_read_joint_dict(data.get("pregrasp"), "pregrasp"),
                squeeze=_read_joint_dict(data.get("squeeze"), "squeeze"),
                contact_forces=_read_forces(data.get("contact_forces"), len(data["contacts"].get("positions", []))),
                joint_torques=_read_joint_dict(data.get("joint_torques"), "joint_torques"),
                joint_stiffness=_read_stiffness(data.get("joint_stiffness")),
                forces={str(k): float(v) for k, v in (data.get("forces") or {}).items()},
                simulation=_read_simulation(data.get("simulation")),
                tws=_read_tws(data.get("tws")),
                transform_object_to_world=None if T_ow is None else _read_se3(T_ow, "transform_object_to_world"),
            )
        except KeyError as exc:
            raise InputError(f"Grasp.from_dict: missing key {exc.args[0]!r}") from None


def _se3_dict(T: pin.SE3) -> dict:
    return {"translation": T.translation.tolist(), "rotation": T.rotation.tolist()}


def _read_se3(T, key: str) -> pin.SE3:
    try:
        R = np.array(T["rotation"], dtype=float)
        t = np.array(T["translation"], dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"Grasp.from_dict: {key} must be {{'rotation': 3 x 3, 'translation': 3}}") from None
    if R.shape != (3, 3) or t.shape != (3,) or not np.allclose(R @ R.T, np.eye(3), atol=1e-6):
        raise InputError(f"Grasp.from_dict: {key} is not a rigid transform")
    return pin.SE3(R, t)


def _read_tws(values) -> dict | None:
    if values is not None and not isinstance(values, dict):
        raise InputError(f"Grasp.from_dict: tws must be a dict (a task wrench space's description), got {values!r:.80}")
    return values


def _joint_dict(values: dict | None) -> dict | None:
    return None if values is None else {str(k): float(v) for k, v in values.items()}


def _read_joint_dict(values, key: str) -> dict[str, float] | None:
    if values is None:
        return None
    if not isinstance(values, dict):
        raise InputError(f"Grasp.from_dict: {key} must be a dict of joint values by joint name, got {type(values).__name__}")
    return {str(k): float(v) for k, v in values.items()}


def _read_stiffness(values) -> dict[str, float] | None:
    out = _read_joint_dict(values, "joint_stiffness")
    bad = {k: v for k, v in (out or {}).items() if not (np.isfinite(v) and v > 0)}
    if bad:
        raise InputError(f"Grasp.from_dict: joint_stiffness must be positive [N m/rad], got {bad}")
    return out


def _read_forces(values, k: int) -> np.ndarray | None:
    if values is None:
        return None
    f = np.asarray(values, dtype=float)
    if f.shape != (k, 3) or not np.all(np.isfinite(f)):
        raise InputError(f"Grasp.from_dict: contact_forces must be {k} finite 3-vectors (one per contact), got shape {f.shape}")
    return f


def _read_simulation(values) -> dict | None:
    if values is None:
        return None
    if not isinstance(values, dict) or "held" not in values:
        raise InputError(f"Grasp.from_dict: simulation must be a dict with 'held', got {values!r:.80}")
    return dict(values)
