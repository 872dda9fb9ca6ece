"""Numba kernels behind :func:`handplanner.reach.reach`: one iteration
from the kinematics (:func:`iterate`: the targeted tips and aim points and
their Jacobians in the object frame) and its damped least-squares step
with the aims in the targets' null space (:func:`step`), in plain arrays
(``cache=True``). The kinematics (frame placements and Jacobians) stay
with Pinocchio; in numpy this arithmetic was some sixty small calls (about
0.35 ms) an iteration, compiled it is about 10 us.

Unknowns x = (v, w, dq) scaled by ``scale`` (rotations in units of the
hand's length). A point c moved by a left twist (v, w) of the hand pose and
a joint step dq moves by dc = v + w x c + J_q dq: its rows are
[I, -[c]x, J_q] (without the pose: J_q alone).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def stack_rows(points: np.ndarray, J_q: np.ndarray, move_pose: bool) -> np.ndarray:
    """Rows d c / d (v, w, q), (3 k, 6 + n) (or (3 k, n) without the pose),
    of points c (k, 3) with joint Jacobians J_q (k, 3, n)."""
    k, _, n = J_q.shape
    n_pose = 6 if move_pose else 0
    out = np.zeros((3 * k, n_pose + n))
    for i in range(k):
        r = 3 * i
        if move_pose:
            x, y, z = points[i, 0], points[i, 1], points[i, 2]
            out[r, 0] = 1.0
            out[r + 1, 1] = 1.0
            out[r + 2, 2] = 1.0
            # -[c]x = [[0, z, -y], [-z, 0, x], [y, -x, 0]]
            out[r, 4] = z
            out[r, 5] = -y
            out[r + 1, 3] = -z
            out[r + 1, 5] = x
            out[r + 2, 3] = y
            out[r + 2, 4] = -x
        for a in range(3):
            for j in range(n):
                out[r + a, n_pose + j] = J_q[i, a, j]
    return out


@njit(cache=True)
def _mm(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A @ B in loops (small matrices: no BLAS call, and a fast compile)."""
    m, k = A.shape
    n = B.shape[1]
    out = np.zeros((m, n))
    for i in range(m):
        for l in range(k):
            a = A[i, l]
            if a != 0.0:
                for j in range(n):
                    out[i, j] += a * B[l, j]
    return out


@njit(cache=True)
def _mv(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """A @ x in loops."""
    m, k = A.shape
    out = np.zeros(m)
    for i in range(m):
        s = 0.0
        for l in range(k):
            s += A[i, l] * x[l]
        out[i] = s
    return out


@njit(cache=True)
def damped_pinv(J: np.ndarray, damping: float) -> np.ndarray:
    """J^T (J J^T + lambda^2 I)^-1, by a Cholesky factorisation of the
    symmetric positive definite J J^T + lambda^2 I (m x m, m = 3 k rows:
    a few fingers)."""
    m, n = J.shape
    A = _mm(J, J.T.copy())
    for i in range(m):
        A[i, i] += damping * damping
    L = np.zeros((m, m))
    for j in range(m):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        L[j, j] = np.sqrt(s)
        for i in range(j + 1, m):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / L[j, j]
    # X = A^-1 J column by column: L y = J[:, c], L^T x = y
    X = J.copy()
    for c in range(n):
        for i in range(m):
            s = X[i, c]
            for k in range(i):
                s -= L[i, k] * X[k, c]
            X[i, c] = s / L[i, i]
        for i in range(m - 1, -1, -1):
            s = X[i, c]
            for k in range(i + 1, m):
                s -= L[k, i] * X[k, c]
            X[i, c] = s / L[i, i]
    return X.T  # A symmetric: (A^-1 J)^T = J^T A^-1


@njit(cache=True)
def step(tips: np.ndarray, J_tip: np.ndarray, e: np.ndarray, aim_points: np.ndarray, J_aim: np.ndarray,
         e_aim: np.ndarray, at_lo: np.ndarray, at_hi: np.ndarray, scale: np.ndarray, move_pose: bool,
         damping: float, aim_damping: float, aim_weight: float, max_step: float) -> np.ndarray:
    """The step dx (unscaled: metres, radians) of :func:`handplanner.reach.reach`.

    Targets: dx_1 = J_1^+ e (damped). Aims (when ``aim_points`` has rows):
    dx = dx_1 + aim_weight N_1 (J_2 N_1)^+ (e_2 - J_2 dx_1), N_1 = I - J_1^+ J_1.
    A joint at its limit (``at_lo`` / ``at_hi``) that the step would push
    further is held (its column dropped) and the step solved again, at most
    three times. The step is then shortened to ``max_step`` (scaled units).
    """
    n_pose = 6 if move_pose else 0
    J1 = stack_rows(tips, J_tip, move_pose)
    nx = J1.shape[1]
    for j in range(nx):
        J1[:, j] /= scale[j]
    aims = aim_points.shape[0] > 0
    if aims:
        J2 = stack_rows(aim_points, J_aim, move_pose)
        for j in range(nx):
            J2[:, j] /= scale[j]
    else:
        J2 = np.zeros((0, nx))
    e1 = e.ravel().copy()
    e2_0 = e_aim.ravel().copy()
    nq = nx - n_pose
    held = np.zeros(nq, dtype=np.bool_)
    dx = np.zeros(nx)
    for _ in range(3):
        A1 = J1.copy()
        A2 = J2.copy()
        for j in range(nq):
            if held[j]:
                A1[:, n_pose + j] = 0.0
                A2[:, n_pose + j] = 0.0
        P1 = damped_pinv(A1, damping)
        dx = _mv(P1, e1)
        if aims:  # the aims in the targets' null space
            N1 = -_mm(P1, A1)
            for i in range(nx):
                N1[i, i] += 1.0
            for j in range(nq):
                if held[j]:
                    N1[:, n_pose + j] = 0.0
            e2 = e2_0 - _mv(A2, dx)
            B = _mm(A2, N1)
            dx = dx + aim_weight * _mv(N1, _mv(damped_pinv(B, aim_damping), e2))
        push = False
        for j in range(nq):
            s = dx[n_pose + j]
            if not held[j] and ((at_lo[j] and s < 0) or (at_hi[j] and s > 0)):
                held[j] = True
                push = True
        if not push:
            break
    size = np.sqrt(np.sum(dx * dx))
    if size > max_step:  # a trust region: linearisation holds over a few cm
        dx *= max_step / size
    return dx / scale


@njit(cache=True)
def iterate(frames: np.ndarray, J6: np.ndarray, qi: np.ndarray, R: np.ndarray, p: np.ndarray, goal: np.ndarray,
            aim_rows: np.ndarray, aim_offsets: np.ndarray, aim_goal: np.ndarray, at_lo: np.ndarray,
            at_hi: np.ndarray, scale: np.ndarray, move_pose: bool, damping: float, aim_damping: float,
            aim_weight: float, max_step: float) -> tuple[float, np.ndarray]:
    """One iteration of :func:`handplanner.reach.reach` from the kinematics.

    Args:
        frames: (k + m, 4, 4) placements (hand frame) of the k targeted tip
            frames, then of the frames that carry the other aim points.
        J6: (k + m, 6, nv) their Jacobians (LOCAL_WORLD_ALIGNED: linear, angular).
        qi: the free joints' columns.
        R, p: the hand pose (object frame).
        goal: (k, 3) the tip centres' targets (object frame).
        aim_rows, aim_offsets, aim_goal: per aim point, the row of its frame,
            its position in that frame and its goal (object frame).

    Returns:
        the largest target error [m] before the step, and the step
        (:func:`step`).
    """
    k = goal.shape[0]
    n = qi.shape[0]
    tips = np.empty((k, 3))
    J_tip = np.empty((k, 3, n))
    err = 0.0
    e = np.empty((k, 3))
    for i in range(k):
        s = 0.0
        for a in range(3):
            v = p[a]
            for b in range(3):
                v += R[a, b] * frames[i, b, 3]
            tips[i, a] = v
            e[i, a] = goal[i, a] - v
            s += e[i, a] * e[i, a]
        err = max(err, np.sqrt(s))
        for a in range(3):
            for j in range(n):
                v = 0.0
                for b in range(3):
                    v += R[a, b] * J6[i, b, qi[j]]
                J_tip[i, a, j] = v
    m = aim_rows.shape[0]
    bp = np.empty((m, 3))
    Jb = np.empty((m, 3, n))
    e_aim = np.empty((m, 3))
    for t in range(m):
        r = aim_rows[t]
        arm = np.zeros(3)  # frame origin -> aim point, hand frame
        for a in range(3):
            for b in range(3):
                arm[a] += frames[r, a, b] * aim_offsets[t, b]
        local = np.empty(3)
        for a in range(3):
            local[a] = frames[r, a, 3] + arm[a]
        for a in range(3):
            v = p[a]
            for b in range(3):
                v += R[a, b] * local[b]
            bp[t, a] = v
            e_aim[t, a] = aim_goal[t, a] - v
        # d(aim point) = J_lin - [arm]x J_ang (hand frame), then rotated by R
        for j in range(n):
            c = qi[j]
            wx, wy, wz = J6[r, 3, c], J6[r, 4, c], J6[r, 5, c]
            h0 = J6[r, 0, c] - (arm[1] * wz - arm[2] * wy)
            h1 = J6[r, 1, c] - (arm[2] * wx - arm[0] * wz)
            h2 = J6[r, 2, c] - (arm[0] * wy - arm[1] * wx)
            for a in range(3):
                Jb[t, a, j] = R[a, 0] * h0 + R[a, 1] * h1 + R[a, 2] * h2
    dx = step(tips, J_tip, e, bp, Jb, e_aim, at_lo, at_hi, scale, move_pose, damping, aim_damping, aim_weight,
              max_step)
    return err, dx
