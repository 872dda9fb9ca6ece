"""Pose errors of an execution (handplanner.noise), against direct
computations: the error's size, its determinism, and the hand's pose
relative to the displaced object."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from handplanner.errors import InputError
from handplanner.noise import check_pose_noise, hand_poses_under_error, pose_errors


def test_pose_errors_have_the_stated_size_and_are_seeded():
    R, t = pose_errors(50, 0.005, math.radians(5.0), seed=3)
    assert R.shape == (50, 3, 3) and t.shape == (50, 3)
    np.testing.assert_allclose(np.linalg.norm(t, axis=1), 0.005, rtol=1e-12)
    angles = [np.linalg.norm(pin.log3(r)) for r in R]
    np.testing.assert_allclose(angles, math.radians(5.0), rtol=1e-9)
    np.testing.assert_allclose(np.einsum("kij,kil->kjl", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    # directions and axes spread over the sphere (not one fixed direction)
    assert np.linalg.norm(t.mean(axis=0)) < 0.5 * 0.005
    R2, t2 = pose_errors(20, 0.005, math.radians(5.0), seed=3)  # trial k does not depend on the count
    np.testing.assert_array_equal(R2, R[:20])
    np.testing.assert_array_equal(t2, t[:20])
    assert not np.allclose(pose_errors(5, 0.005, 0.1, seed=4)[1], t[:5])


def test_the_hand_sees_the_displaced_object_where_the_error_put_it():
    """X(p) = R (p - c) + c + t is the object's true pose; the hand at
    X^-1 T relative to it sees every object point p where the planned hand
    T sees the displaced point X(p)."""
    rng = np.random.default_rng(0)
    T = pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(size=3) * 0.1)
    c = np.array([0.01, -0.02, 0.03])
    R, t = pose_errors(6, 0.004, math.radians(7.0), seed=1)
    points = rng.normal(size=(20, 3)) * 0.05
    for Tk, Rk, tk in zip(hand_poses_under_error(T, c, R, t), R, t):
        X = (points - c) @ Rk.T + c + tk
        seen_planned = (X - T.translation) @ T.rotation           # T^-1 X(p), hand frame
        seen_actual = (points - Tk.translation) @ Tk.rotation     # T_k^-1 p
        np.testing.assert_allclose(seen_actual, seen_planned, atol=1e-12)
    # no error: the planned pose
    same = hand_poses_under_error(T, c, np.eye(3)[None], np.zeros((1, 3)))[0]
    assert same.isApprox(T, 1e-14)


def test_bad_pose_noise_is_a_clear_error():
    assert check_pose_noise((0.005, 0.1)) == (0.005, 0.1)
    for bad in ((0.005,), (-0.001, 0.1), (0.005, 4.0), "5,5", (0.005, float("nan"))):
        with pytest.raises(InputError, match="pose_noise"):
            check_pose_noise(bad)
    with pytest.raises(InputError, match="trials"):
        pose_errors(-1, 0.005, 0.1)


def test_the_reclose_score_without_error_is_the_grasps_qm_bf(dlr, cylinder):
    """robustness.robust_score re-closes the grasp's own motion: without a
    pose error every trial gives back the planned contacts (QM_BF to the
    score's tolerance of 1e-3); 4 cm off, the fingers miss or lose force
    closure in most trials; the same seed gives the same score."""
    from handplanner.candidates import Problem
    from handplanner.planner import plan
    from handplanner.robustness import robust_score

    result = plan(cylinder, dlr, 2, time_budget=1e9, seed=0, evaluations=60)
    problem = Problem(cylinder, dlr, result.mu, [result[0].preshape])
    for g in result:
        exact = robust_score(problem, g, trials=2, pose_noise=(0.0, 0.0))
        assert exact.share == 1.0 and exact.reasons == ["", ""]
        assert exact.score == pytest.approx(g.qualities["qm_bf"], rel=2e-3)
        far = robust_score(problem, g, trials=3, pose_noise=(0.04, 0.0))
        assert far.share < 0.5 and far.score < 0.5 * exact.score
    a = robust_score(problem, result[0], trials=3, seed=5)
    b = robust_score(problem, result[0], trials=3, seed=5)
    assert a.qualities == b.qualities and a.reasons == b.reasons
