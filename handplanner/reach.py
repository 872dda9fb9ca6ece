"""Reaching contact targets: inverse kinematics of fingertips and hand pose.

Given target positions c_f (object frame) for some fingertip sphere centres,
find the hand pose ``transform_hand_to_object`` T and joint values q with

    T * tip_f(q) = c_f  for every targeted finger f,

by damped least squares (Levenberg-Marquardt) over a pose twist and the free
joints. A point c = T * tip_f(q) moves, under a left twist (v, w) of T (object
frame) and a joint step dq, by

    dc = v + w x c + R J_f(q) dq,

with J_f the fingertip's positional Jacobian in the hand frame
(:meth:`handplanner.Hand.fingertip_jacobians`, mimic joints folded in). Each
step solves (J^T W J + lambda^2 D) dx = J^T W e for the stacked residuals e,
with D weighting pose and joint steps to make them comparable (a rotation of
1 rad moves a point ~0.1 m: the hand's size); joints are clipped to their
limits after every step. Orientation goals (``aims``) and goals for points
of other links (``link_goals``: a phalanx pushed off the object) are a
second task in the targets' null space, dx += N_1 (J_2 N_1)^+ (e_2 - J_2
dx_1) with N_1 = I - J_1^+ J_1: they never pull a tip off its target. The
kinematics is Pinocchio's; an iteration's arithmetic is a compiled kernel
(:func:`handplanner._reach_kernels.iterate`: a reach of 27 iterations takes
3.5 ms, 13.6 ms in numpy). Deterministic; no randomness.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from . import _reach_kernels as _rk
from .errors import InputError


@dataclass
class Reach:
    """The result of :func:`reach`.

    Attributes:
        q: joint configuration (Pinocchio order), within the limits.
        transform_hand_to_object: the hand pose.
        residual: largest target error [m] at the end.
        iterations: steps taken.
    """

    q: np.ndarray
    transform_hand_to_object: pin.SE3
    residual: float
    iterations: int


#: Damping of the aims' task [m]: heavier than the targets', so that a
#: direction the targets leave nearly free is not taken in one leap.
AIM_DAMPING = 0.02
#: Iterations given to the aims at least (once the targets are met).
MIN_AIM_ITERATIONS = 15
#: Largest step per iteration, in metres of tip motion (rotations scaled by
#: the hand's length).
MAX_STEP = 0.03


def _last_link_axis(hand, finger: str) -> tuple[int, np.ndarray]:
    """The tip frame of ``finger`` and its last link's axis (from the link's
    joint toward the tip centre), in the tip frame."""
    names = [f.name for f in hand.fingers]
    if finger not in names:
        raise InputError(f"reach: {finger!r} is not a finger of hand {hand.name!r} ({', '.join(names)})")
    fid = hand.tip_frame_ids[names.index(finger)]
    fr = hand.model.frames[fid]
    p_f = np.asarray(fr.placement.translation, float)  # tip centre in its joint's frame
    return fid, fr.placement.rotation.T @ (p_f / np.linalg.norm(p_f))


def last_link_direction(hand, q: np.ndarray, transform_hand_to_object: pin.SE3, finger: str) -> np.ndarray:
    """Unit direction (object frame) of ``finger``'s last link at q, from the
    link's joint toward the tip centre: what ``aims`` of :func:`reach` steer."""
    fid, _ = _last_link_axis(hand, finger)
    model, data = hand.model, hand.data
    pin.forwardKinematics(model, data, np.asarray(q, float))
    tip = (transform_hand_to_object * pin.updateFramePlacement(model, data, fid)).translation
    joint = transform_hand_to_object.act(data.oMi[model.frames[fid].parentJoint].translation)
    return (tip - joint) / np.linalg.norm(tip - joint)


def reach(
    hand,
    targets: dict[str, np.ndarray],
    q0: np.ndarray,
    transform_hand_to_object: pin.SE3,
    free_joints: list[str],
    *,
    aims: dict[str, np.ndarray] | None = None,
    link_goals: list[tuple[str, np.ndarray, np.ndarray]] | None = None,
    aim_weight: float = 0.5,
    aim_length: float = 0.02,
    move_pose: bool = True,
    iterations: int = 30,
    tolerance: float = 2e-4,
    damping: float = 1e-3,
    length: float = 0.1,
) -> Reach:
    """Move the hand pose and ``free_joints`` so that the fingertip sphere
    centres of ``targets`` (finger name -> (3,) point in the object frame [m])
    reach them.

    Args:
        hand: a :class:`handplanner.Hand`.
        targets: finger name -> target position of its tip sphere centre.
        q0: start configuration (Pinocchio order: the independent joints,
            mimic joints follow theirs); joints not in ``free_joints`` keep
            their values.
        transform_hand_to_object: start pose.
        free_joints: independent joints the solver may move.
        aims: finger name -> (3,) unit direction u* (object frame) that the
            finger's last link should point along at its target (from the
            link's joint toward the tip): a point ``aim_length`` behind the
            tip centre on the link's axis is pulled toward c_f - aim_length
            u*, a step ``aim_weight`` of the way in the targets' null
            space per iteration (a soft orientation goal; the tip targets
            come first).
        link_goals: (joint name, point in that joint's frame [m], goal in
            the object frame [m]) triples: points of other links pulled
            toward their goals with the aims, in the targets' null space
            (e.g. a phalanx pushed off the object).
        move_pose: also move the hand pose (else joints only).
        iterations: at most this many steps.
        tolerance: stop when every target is within this [m].
        damping: Levenberg-Marquardt damping lambda [m].
        length: the hand's length scale [m]: rotations are weighted by it.
    """
    names = [f.name for f in hand.fingers]
    unknown = [f for f in targets if f not in names]
    if unknown:
        raise InputError(f"reach: {unknown} are not fingers of hand {hand.name!r} ({', '.join(names)})")
    model, data = hand.model, hand.data
    fids = [hand.tip_frame_ids[names.index(f)] for f in targets]
    goal = np.array([np.asarray(targets[f], float) for f in targets])
    aims = dict(aims or {})
    behind, aim_goal = [], []  # (row of the frame, the point in that frame), goal
    for f, u in aims.items():
        if f not in targets:
            raise InputError(f"reach: aim for {f!r}, which has no target")
        _, axis = _last_link_axis(hand, f)  # joint -> tip, in the tip frame
        behind.append((list(targets).index(f), -aim_length * axis))
        aim_goal.append(np.asarray(targets[f], float) - aim_length * np.asarray(u, float) / np.linalg.norm(u))
    joints = []  # the joints that carry link goals
    for name, point, target in link_goals or ():
        if not model.existJointName(name):
            raise InputError(f"reach: link goal on {name!r}, which is not a joint of hand {hand.name!r}")
        joints.append(model.getJointId(name))
        behind.append((len(targets) + len(joints) - 1, np.asarray(point, float)))
        aim_goal.append(np.asarray(target, float))
    aim_goal = np.array(aim_goal).reshape(-1, 3)
    qi = np.array([hand.joint_index(j) for j in free_joints], dtype=int)
    lo, hi = hand.lower_q[qi], hand.upper_q[qi]
    q = np.array(q0, float)
    T = pin.SE3(transform_hand_to_object)
    n_pose = 6 if move_pose else 0
    scale = np.concatenate([np.ones(3), np.full(3, length), np.ones(len(qi))])[6 - n_pose:]
    err = np.inf
    it = 0
    aim_rows = np.array([row for row, _ in behind], dtype=np.int64)
    aim_offsets = np.array([offset for _, offset in behind], float).reshape(-1, 3)
    qi64 = qi.astype(np.int64)
    for it in range(1, iterations + 1):
        # one kinematics pass: tip frames and their Jacobians (hand frame)
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        frames = np.array([data.oMf[fid].homogeneous for fid in fids] + [data.oMi[j].homogeneous for j in joints])
        J6 = np.array([pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED) for fid in fids]
                      + [pin.getJointJacobian(model, data, j, pin.LOCAL_WORLD_ALIGNED) for j in joints])
        # the damped least-squares step, the aims in the targets' null
        # space; a joint at its limit that the step would push further is
        # held (else the aims, blind to the limits, push it there every
        # step, the clipping undoes the targets' share of the step and the
        # tips never arrive)
        q_free = q[qi]
        err, dx = _rk.iterate(frames, J6, qi64, T.rotation, T.translation, goal, aim_rows, aim_offsets, aim_goal,
                              q_free <= lo + 1e-9, q_free >= hi - 1e-9, scale, move_pose, damping, AIM_DAMPING,
                              aim_weight, MAX_STEP)
        if err <= tolerance and (not behind or it > MIN_AIM_ITERATIONS):
            it -= 1
            break
        if move_pose:
            T = pin.SE3(pin.exp3(dx[3:6]), dx[:3]) * T
        q[qi] = np.clip(q_free + dx[n_pose:], lo, hi)
    else:  # out of iterations: the error after the last step
        pin.framesForwardKinematics(model, data, q)
        err = float(np.max(np.linalg.norm(goal - np.array([T.act(data.oMf[fid].translation) for fid in fids]), axis=1)))
    return Reach(q=q, transform_hand_to_object=T, residual=err, iterations=it)
