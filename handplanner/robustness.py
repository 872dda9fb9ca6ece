"""A grasp's quality under the pose errors of a real execution.

QM_BF scores one pose. A robot executes a grasp open loop on an object that
is a few millimetres and degrees off (:mod:`handplanner.noise`). The robust
score re-closes the grasp's own motion on ``trials`` displaced object poses
with the planner's closing code: the fingers start at the grasp's pregrasp
and close along the preshape's motion (:func:`handplanner.closing.close_fingers`,
every touching link a contact, as in physics) with the hand's root where
the plan put it. A finger loads the object only where it touches before its
squeeze target (the servo stops there); the contacts of the fingers that
do are scored by QM_BF, 0 when they are not force closure with QM_BF >=
MIN_QUALITY.

The score is the expected QM_BF under the error (a failed trial counts 0,
as Dex-Net's robust quality), and the share of force-closure trials.
Deterministic: the errors are :func:`handplanner.noise.pose_errors` of ``seed``.

Status: measured against MuJoCo's noise trials (benchmarks/bench_robust.py,
docs/benchmarks.md), this kinematic model does not yet rank a grasp's
holding under pose error better than QM_BF, so the planner does not rank
by it; the benchmark reports it beside the other measures.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .candidates import MIN_QUALITY, WRAP_STAGES
from .closing import close_fingers
from .fingers import Preshape
from .noise import hand_poses_under_error, pose_errors
from .quality import qm_bf

__all__ = ["RobustScore", "robust_score", "ROBUST_TRIALS", "ROBUST_NOISE"]


def _finger_of(hand) -> dict[str, str]:
    """Each contact label's finger: a fingertip's label is its finger, a
    link's the finger whose chain carries it (the palm: none)."""
    out = {f.name: f.name for f in hand.fingers}
    geom_finger = hand.finger_geometries[0]
    for i, link in enumerate(hand.geometry_links):
        if geom_finger[i] >= 0:
            out.setdefault(link, hand.fingers[geom_finger[i]].name)
    return out

#: Trials of the robust score, and the pose error they draw (5 mm, 5 deg).
ROBUST_TRIALS = 8
ROBUST_NOISE = (0.005, math.radians(5.0))
#: Slack [rad of joint travel] on a finger's travel to its squeeze target.
TRAVEL_SLACK = 1e-3


@dataclass
class RobustScore:
    """``score``: mean QM_BF over the trials (0 for a failed one);
    ``share``: the share of trials kept; ``qualities``: each trial's QM_BF
    (0 when it failed); ``reasons``: why each failed ("" when kept)."""

    score: float
    share: float
    qualities: list[float]
    reasons: list[str]


def robust_score(problem, grasp, trials: int = ROBUST_TRIALS, pose_noise=ROBUST_NOISE, seed: int = 0) -> RobustScore:
    """The robust score of ``grasp`` (planned by ``problem``, a
    :class:`handplanner.candidates.Problem`) under ``trials`` pose errors of
    ``pose_noise`` = (distance [m], angle [rad])."""
    hand, obj = problem.hand, problem.obj
    base = problem.preshapes.get(grasp.preshape) or hand.preshape(grasp.preshape)
    start = Preshape(name=base.name, start=dict(grasp.pregrasp), closing=base.closing, hand=hand, kind=base.kind)
    power = base.kind == "power"
    q_pre = start.q()
    # each finger's travel from the pregrasp to its squeeze target along the
    # closing [rad] (a target may lie beyond a joint's stop: its torque presses into it)
    reach = {}
    for f in hand.fingers:
        travel = [(float(grasp.squeeze[j]) - q_pre[hand.joint_index(j)]) * base.closing[j]
                  for j in f.joints if base.closing.get(j, 0)]
        reach[f.name] = max(travel, default=0.0)
    R, t = pose_errors(int(trials), float(pose_noise[0]), float(pose_noise[1]), seed=seed)
    finger_of = _finger_of(hand)
    values, reasons = [], []
    for T in hand_poses_under_error(grasp.transform_hand_to_object, obj.center_of_mass, R, t):
        closure = close_fingers(hand, obj, start, T, problem.mu, distance=problem.distance, use_links=True,
                                wrap=WRAP_STAGES if power else 0)
        why, value = "", 0.0
        if closure.contacts is None:
            why = "no finger touches"
        else:
            # the fingers that load the object: those touching before their squeeze target
            loading = {f for f in closure.touching if closure.t.get(f, 0.0) <= reach.get(f, 0.0) + TRAVEL_SLACK}
            rows = [i for i, lab in enumerate(closure.contacts.labels) if finger_of.get(lab) in loading]
            if len(rows) < 2:
                why = "fewer than two fingers load the object"
            else:
                q = qm_bf(closure.contacts.subset(rows) if len(rows) < len(closure.contacts) else closure.contacts,
                          problem.ows, tol=1e-3)
                if q.force_closure and q.lower >= MIN_QUALITY:
                    value = float(q.lower)
                else:
                    why = "not force closure"
        values.append(value)
        reasons.append(why)
    kept = [not r for r in reasons]
    return RobustScore(float(np.mean(values)) if values else 0.0, float(np.mean(kept)) if kept else 0.0,
                       values, reasons)
