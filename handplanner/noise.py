"""Pose errors of an execution: the object is not exactly where it was modelled.

A robot's camera puts the object a few millimetres and degrees off. A trial
of an execution under pose error draws one rigid error of the object's
pose: a translation of length ``distance`` [m] in a uniformly random
direction, and a rotation by ``angle`` [rad] about a uniformly random axis
through the object's centre of mass. With ``X(p) = R (p - c) + c + t`` the
object's true pose in the frame it was planned in, a hand that executes the
planned motion open loop (its root where the plan put it) sits at
``X^-1 * transform_hand_to_object`` relative to the true object:
:func:`hand_poses_under_error`.

Every trial of one ``seed`` is the same error for every grasp (common
random numbers: grasps are compared on the same errors).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from .errors import InputError, as_number

__all__ = ["pose_errors", "hand_poses_under_error", "check_pose_noise"]


def check_pose_noise(pose_noise, what: str = "pose_noise") -> tuple[float, float]:
    """``(distance [m], angle [rad])``, both finite and >= 0, or an InputError naming ``what``."""
    try:
        distance, angle = pose_noise
    except (TypeError, ValueError):
        raise InputError(f"{what}={pose_noise!r} must be (distance [m], angle [rad])") from None
    distance = as_number(distance, f"{what}: distance")
    angle = as_number(angle, f"{what}: angle")
    if distance < 0 or angle < 0 or angle > math.pi:
        raise InputError(f"{what}=({distance}, {angle}): the distance must be >= 0 m and the angle in [0, pi] rad")
    return distance, angle


def pose_errors(trials: int, distance: float, angle: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``trials`` object pose errors from ``np.random.default_rng(seed)``:
    rotations (trials, 3, 3) by ``angle`` [rad] about uniformly random axes
    and translations (trials, 3) of length ``distance`` [m] in uniformly
    random directions (trial k is the same for any ``trials`` > k)."""
    if int(trials) < 0:
        raise InputError(f"trials={trials} must be >= 0")
    rng = np.random.default_rng(seed)
    R = np.empty((int(trials), 3, 3))
    t = np.empty((int(trials), 3))
    for k in range(int(trials)):
        u, w = rng.normal(size=3), rng.normal(size=3)
        t[k] = distance * u / np.linalg.norm(u)
        R[k] = pin.exp3(angle * w / np.linalg.norm(w))
    return R, t


def hand_poses_under_error(transform_hand_to_object: pin.SE3, center_of_mass, rotations: np.ndarray,
                           translations: np.ndarray) -> list[pin.SE3]:
    """The hand's pose relative to the true object for each pose error
    (R_k, t_k): ``X_k^-1 * transform_hand_to_object`` with
    ``X_k(p) = R_k (p - c) + c + t_k`` (c the centre of mass, object frame)."""
    c = np.asarray(center_of_mass, float)
    T = transform_hand_to_object
    out = []
    for R, t in zip(rotations, translations):
        out.append(pin.SE3(R.T @ T.rotation, R.T @ (T.translation - c - t) + c))
    return out
