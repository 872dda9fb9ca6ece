"""A hand's fingers and preshapes: what a hand description names.

:class:`Finger` is one finger (its joints, its fingertip sphere);
:class:`Preshape` a named start configuration with the direction each
joint closes in. Both are read from a description by
:class:`handplanner.hand.Hand`, which a preshape evaluates its
configurations with.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Mapping

import numpy as np

__all__ = ["Finger", "Preshape"]


@dataclass(frozen=True)
class Finger:
    """One finger: its independent joints (base to tip) and its fingertip.

    The fingertip is a sphere of radius ``tip_radius`` (m) centred at ``c``,
    the point ``tip_offset`` (m, default the origin) of frame ``tip_frame``;
    touching an object whose outward normal at the contact is ``n``, the
    contact point is ``c - tip_radius * n``. ``abduction`` is the finger's
    sideways joint, which the planner's inverse kinematics leaves as the
    preshape set it (default: the joint with "abduction" in its name).
    ``link_lengths`` (m, from the data sheet) run from joint ``length_from`` to
    the far end of the stretched fingertip.
    ``pad_direction`` is the unit vector, in the tip frame, from the sphere's
    centre to the finger's pad (the side that closes onto objects).
    """

    name: str
    joints: tuple[str, ...]
    tip_frame: str
    tip_radius: float
    pad_direction: tuple[float, float, float] = (1.0, 0.0, 0.0)
    link_lengths: tuple[float, ...] = ()
    length_from: str | None = None
    tip_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    abduction: str | None = None


@dataclass(frozen=True)
class Preshape:
    """A named start configuration and the direction each joint closes in.

    ``kind`` is "precision" (the grasp holds with the fingertips: every other
    link keeps clear of the object) or "power" (links touch and are
    contacts); the description's ``kind``, default "power" for a preshape
    whose name contains "power", else "precision".

    Closing motion: ``q_j(t) = clip(start_j + t * closing_j, lower_j, upper_j)``
    with ``t >= 0`` in radians of joint travel and ``closing_j`` in {-1, 0, +1}.
    One ``t`` per finger lets each finger stop at its own contact.
    """

    name: str
    start: Mapping[str, float]
    closing: Mapping[str, int]
    hand: "handplanner.hand.Hand" = field(repr=False, compare=False)  # noqa: F821 (the hand it belongs to)
    kind: str = "precision"

    def q(self) -> np.ndarray:
        """Start configuration vector (Pinocchio order)."""
        return self.hand.configuration(self.start)

    def q_at(self, t: float | Mapping[str, float]) -> np.ndarray:
        """Configuration after closing by ``t`` (rad) for every finger, or by
        ``t[finger]`` per finger name (missing fingers stay at the start)."""
        return self.hand.close(self, t)

    @cached_property
    def closing_range(self) -> float:
        """Largest useful t [rad of joint travel]: where every closing joint
        has reached its limit (computed once per preshape)."""
        hand, q0 = self.hand, self.q()
        t_max = 0.0
        for j in hand.joint_names:
            d = self.closing[j]
            if d:
                i = hand.joint_index(j)
                room = (hand.upper_q[i] - q0[i]) if d > 0 else (q0[i] - hand.lower_q[i])
                t_max = max(t_max, float(room))
        return t_max

    @cached_property
    def _closing_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The start q (validated once), closing_j per entry of q, and the
        finger (index in hand.fingers, -1 for none) of each entry."""
        hand = self.hand
        d = np.zeros(hand.model.nq)
        finger_of = np.full(hand.model.nq, -1)
        for k, f in enumerate(hand.fingers):
            for j in f.joints:
                finger_of[hand.joint_index(j)] = k
        for j in hand.joint_names:
            d[hand.joint_index(j)] = self.closing[j]
        return hand.configuration(self.start), d, finger_of
