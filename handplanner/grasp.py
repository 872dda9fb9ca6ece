"""A planned grasp: hand pose, joint values by name, contacts and qualities."""

from __future__ import annotations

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
        joint_values: independent joint values by joint name [rad].
        contacts: fingertip contacts (object frame, outward normals), each
            labelled with its finger.
        qualities: "qm_bf" (OWS ellipsoid, eq. 6), "qm_bf_hull" (exact),
            "inscribed_ball" (raw units), "inscribed_ball_torque_scaled"
            (Pollard), "epsilon_l1" (GraspIt!/Dex-Net), all for unit finger
            forces about the object's centre of mass.
        force_closure: certified by the quality module.
        preshape: the preshape that was closed.
        stats: search statistics (candidates evaluated, time to this grasp...).
        object_path, object_scale: how to reload the object.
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
        T = self.transform_hand_to_object
        return {
            "object": {"name": self.object_name, "path": self.object_path, "scale": self.object_scale},
            "hand": self.hand_name,
            "preshape": self.preshape,
            "transform_hand_to_object": {
                "translation": T.translation.tolist(),
                "rotation": T.rotation.tolist(),
            },
            "joint_values": {k: float(v) for k, v in self.joint_values.items()},
            "contacts": self.contacts.to_dict(),
            "qualities": {k: float(v) for k, v in self.qualities.items()},
            "force_closure": bool(self.force_closure),
            "stats": {k: (float(v) if isinstance(v, (float, np.floating)) else v) for k, v in self.stats.items()},
        }

    @classmethod
    def from_dict(cls, data: dict) -> "Grasp":
        """Inverse of :meth:`to_dict`."""
        try:
            T = data["transform_hand_to_object"]
            R = np.array(T["rotation"], dtype=float)
            t = np.array(T["translation"], dtype=float)
            if R.shape != (3, 3) or t.shape != (3,) or not np.allclose(R @ R.T, np.eye(3), atol=1e-6):
                raise InputError("Grasp.from_dict: transform_hand_to_object is not a rigid transform")
            obj = data["object"]
            return cls(
                object_name=str(obj["name"]),
                hand_name=str(data["hand"]),
                transform_hand_to_object=pin.SE3(R, t),
                joint_values={str(k): float(v) for k, v in data["joint_values"].items()},
                contacts=Contacts.from_dict(data["contacts"]),
                qualities={str(k): float(v) for k, v in data["qualities"].items()},
                force_closure=bool(data["force_closure"]),
                preshape=str(data["preshape"]),
                stats=dict(data.get("stats", {})),
                object_path=obj.get("path"),
                object_scale=float(obj.get("scale", 1.0)),
            )
        except KeyError as exc:
            raise InputError(f"Grasp.from_dict: missing key {exc.args[0]!r}") from None
