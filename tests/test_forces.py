"""Grasp force optimisation (handplanner.forces) against analytic values and independent checks.

Wrenches, cones and joint torques are recomputed here with plain numpy
(np.cross, projections, einsum); optimal forces are compared with values
derived by hand (or from a 1-D minimisation written out in the test).
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from handplanner import forces
from handplanner.errors import InputError
from handplanner.forces import ForceResult, disturbance_wrenches, optimise_forces

X, Y, Z = np.eye(3)
TOL = 1e-6  # N: the solver's accuracy on the cone constraints (relative 1e-7 of a few N)


def wrench_sum(points, center, f):
    """(..., 6) sum_i (f_i, (p_i - c) x f_i) for f (..., k, 3)."""
    r = np.asarray(points) - center
    return np.concatenate([f.sum(axis=-2), np.cross(r, f).sum(axis=-2)], axis=-1)


def assert_in_cones(f, normals, mu, f_min):
    """Every f[..., i, :] in the cone around -n_i of half-angle atan(mu), normal part >= f_min."""
    fn = -np.einsum("...ic,ic->...i", f, normals)
    ft = f + fn[..., None] * normals
    assert np.all(fn >= f_min - TOL), fn.min()
    assert np.all(np.linalg.norm(ft, axis=-1) <= mu * fn + TOL)


def pinch(radius=0.03):
    n = np.array([X, -X, Y, -Y])
    return radius * n, n


def antipodal(radius=0.03):
    n = np.array([X, -X])
    return radius * n, n


def wrenches(*forces_):
    return np.array([np.r_[f, 0.0, 0.0, 0.0] for f in forces_], dtype=float)


# ---------------------------------------------------------------------------- disturbances


def test_disturbance_wrenches_are_the_weight_along_the_six_axes():
    w = disturbance_wrenches(0.3, margin=1.5, g=9.8)
    W = 1.5 * 0.3 * 9.8
    expected = [W * s * e for e in (X, Y, Z) for s in (1.0, -1.0)]
    assert w.shape == (6, 6)
    np.testing.assert_allclose(w[:, :3], expected, rtol=0, atol=1e-15)
    assert np.all(w[:, 3:] == 0)


# ---------------------------------------------------------------------------- analytic cases


def t_pinch(W, mu, f_min):
    """t* of the 4-contact pinch (+-x, +-y) against +-W along x, y, z, by hand.

    By the pinch's symmetries (convexity: a symmetric optimum exists):
    - +-z: each contact carries W/4 tangentially, f_n = max(f_min, W / (4 mu)).
    - +x (the +x contact pushes W + a - 2 s, the -x contact a = f_min, the +-y
      contacts carry s along x each with f_n = max(f_min, s / mu)); +-y alike.
    """
    fn = max(f_min, W / (4 * mu))
    t_z = np.hypot(fn, W / 4)

    def worst(s):
        return max(W + f_min - 2 * s, np.hypot(max(f_min, s / mu), s), f_min)

    t_x = minimize_scalar(worst, bounds=(0.0, W / 2), method="bounded", options={"xatol": 1e-12}).fun
    return max(t_x, t_z)


@pytest.mark.parametrize("mu, f_min", [(0.6, 0.5), (0.3, 0.2), (1.0, 2.0)])
def test_symmetric_pinch(mu, f_min):
    p, n = pinch()
    w = disturbance_wrenches(0.15)
    res = optimise_forces(p, n, mu, np.zeros(3), w, f_min=f_min)
    assert isinstance(res, ForceResult)
    assert res.feasible and res.reason == ""
    assert res.directional.shape == (6, 4, 3) and res.forces.shape == (4, 3)
    np.testing.assert_array_equal(res.disturbances, w)
    # every directional solution balances its disturbance and lies in the cones
    np.testing.assert_allclose(wrench_sum(p, np.zeros(3), res.directional), -w, atol=1e-9)
    assert_in_cones(res.directional, n, mu, f_min)
    norms = np.linalg.norm(res.directional, axis=-1)
    assert res.max_force == pytest.approx(norms.max(), rel=1e-12)
    assert res.max_force == pytest.approx(t_pinch(np.abs(w).max(), mu, f_min), rel=1e-4)
    # the squeeze: balanced, in the cones, within t
    np.testing.assert_allclose(res.forces, res.directional.mean(axis=0), atol=1e-12)
    np.testing.assert_allclose(wrench_sum(p, np.zeros(3), res.forces), 0.0, atol=1e-9)
    assert_in_cones(res.forces, n, mu, f_min)
    assert np.linalg.norm(res.forces, axis=1).max() <= res.max_force + TOL
    assert res.torques is None and res.max_torques is None
    assert res.iterations > 0 and res.elapsed > 0 and res.status == "Solved"


@pytest.mark.parametrize("f_min", [0.0, 0.7])
def test_two_antipodal_contacts_push_the_disturbance_directly(f_min):
    """+-W along the contacts' axis: one contact pushes W + f_min, the other f_min."""
    p, n = antipodal()
    W = 3.0
    res = optimise_forces(p, n, 0.5, np.zeros(3), wrenches(W * X, -W * X), f_min=f_min)
    assert res.feasible
    assert res.max_force == pytest.approx(W + f_min, rel=1e-4, abs=1e-6)
    # disturbance +W x: the hand's forces sum to -W x, so the +x contact (pushing -x) carries it
    np.testing.assert_allclose(res.directional[0], [-(W + f_min) * X, f_min * X], atol=1e-5)
    np.testing.assert_allclose(res.forces, [-(W / 2 + f_min) * X, (W / 2 + f_min) * X], atol=1e-5)


@pytest.mark.parametrize("mu", [0.4, 0.8])
def test_friction_carries_a_tangential_disturbance(mu):
    """+-W along z, tangential to 2 antipodal contacts on x: torque balance about y makes each
    carry W/2 along z, so f_n >= W / (2 mu) and |f| = sqrt(f_n^2 + W^2/4) = W/(2 mu) sqrt(1 + mu^2)."""
    p, n = antipodal(0.05)
    W = 4.0
    res = optimise_forces(p, n, mu, np.zeros(3), wrenches(W * Z, -W * Z), f_min=0.5)
    assert res.feasible
    assert res.max_force == pytest.approx(W / (2 * mu) * np.sqrt(1 + mu * mu), rel=1e-4)
    assert_in_cones(res.directional, n, mu, 0.5)
    np.testing.assert_allclose(res.directional[0, :, 2], [-W / 2, -W / 2], rtol=1e-5)


def test_per_contact_friction_and_torques_about_the_centre():
    """mu per contact and an off-centre reference: the checks hold with torques about `center`."""
    rng = np.random.default_rng(3)
    n = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]], float) + 0.1 * rng.normal(size=(5, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    center = np.array([0.01, -0.02, 0.005])
    p = center + 0.04 * n
    mu = np.array([0.5, 0.6, 0.7, 0.4, 0.5])
    w = disturbance_wrenches(0.2)
    w = np.vstack([w, [[0, 0, 0, 0.05, 0, 0], [0, 0, 0, -0.05, 0, 0]]])  # and torques about x
    res = optimise_forces(p, n, mu, center, w)
    assert res.feasible
    np.testing.assert_allclose(wrench_sum(p, center, res.directional), -w, atol=1e-9)
    assert_in_cones(res.directional, n, mu, 0.5)
    np.testing.assert_allclose(wrench_sum(p, center, res.forces), 0.0, atol=1e-9)


# ---------------------------------------------------------------------------- limits


def test_finger_force_limit():
    p, n = pinch()
    w = disturbance_wrenches(0.15)
    t = t_pinch(np.abs(w).max(), 0.6, 0.5)
    res = optimise_forces(p, n, 0.6, np.zeros(3), w, f_max=0.5 * t)
    assert not res.feasible
    assert "max_finger_force" in res.reason and "f_max" in res.reason
    assert f"needs {t:.3g} N" in res.reason and f"{0.5 * t:g} N" in res.reason
    assert res.max_force == pytest.approx(t, rel=1e-4)  # the forces found without the limit
    ok = optimise_forces(p, n, 0.6, np.zeros(3), w, f_max=1.01 * t)
    assert ok.feasible and ok.max_force == pytest.approx(t, rel=1e-4)


def simple_jacobians(p, n, lever=0.05):
    """Joint 0 moves contact 0 along -n_0 with lever arm `lever` (tau_0 = lever * f_n0);
    joint 1 moves contact 2 along y; joint 2 is idle (column all zero)."""
    J = np.zeros((len(p), 3, 3))
    J[0, :, 0] = -lever * n[0]
    J[2, :, 1] = lever * Y
    return J


def test_torque_limit_names_the_joint():
    p, n = pinch()
    w = disturbance_wrenches(0.15)
    f_min, lever = 0.5, 0.05
    J = simple_jacobians(p, n, lever)
    names = ["thumb_flex", "index_abd", "idle"]
    # any distribution presses contact 0 with f_n >= f_min: tau_0 >= lever * f_min
    tau_max = np.array([0.5 * lever * f_min, np.inf, 0.0])
    res = optimise_forces(p, n, 0.6, np.zeros(3), w, f_min=f_min, jacobians=J, tau_max=tau_max, joint_names=names)
    assert not res.feasible
    found = re.search(r"joint 0 \('thumb_flex'\) needs ([0-9.e+-]+) N m, tau_max is ([0-9.e+-]+) N m", res.reason)
    assert found, res.reason
    # friction at the +-y contacts can take every load off contact 0 (no force bound in this
    # question), so the least torque any distribution needs at joint 0 is lever * f_min
    assert float(found.group(1)) == pytest.approx(lever * f_min, rel=1e-3)
    assert float(found.group(2)) == pytest.approx(tau_max[0], rel=1e-3)
    assert "index_abd" not in res.reason and "idle" not in res.reason
    # the forces returned are the solution without torque limits; the torques are theirs
    np.testing.assert_allclose(res.torques, np.einsum("icq,ic->q", J, res.forces), atol=1e-12)
    # without joint names the index is named
    res2 = optimise_forces(p, n, 0.6, np.zeros(3), w, f_min=f_min, jacobians=J, tau_max=tau_max)
    assert not res2.feasible and "joint 0 needs" in res2.reason


def test_torque_limits_that_hold():
    p, n = pinch()
    w = disturbance_wrenches(0.15)
    J = simple_jacobians(p, n)
    free = optimise_forces(p, n, 0.6, np.zeros(3), w, jacobians=J)
    assert free.feasible
    # the limits of the solution without limits, loosened a little: feasible, and respected
    tau_max = 1.02 * free.max_torques
    tau_max[2] = 0.0  # idle joint (all-zero column): skipped
    res = optimise_forces(p, n, 0.6, np.zeros(3), w, jacobians=J, tau_max=tau_max)
    assert res.feasible, res.reason
    tau_j = np.abs(np.einsum("icq,jic->jq", J, res.directional))
    assert np.all(tau_j <= tau_max + 1e-6)
    # tightening joint 1 below what is needed makes it infeasible, naming joint 1 only
    tight = optimise_forces(p, n, 0.6, np.zeros(3), w, jacobians=J, tau_max=[np.inf, 1e-4, 0.0])
    assert not tight.feasible and "joint 1" in tight.reason and "joint 0" not in tight.reason


def record_solves(monkeypatch) -> list:
    """The torque mode of every SOCP the following optimise_forces calls solve (None: no torque rows)."""
    modes = []
    real = forces._solve

    def spy(prob, up, torque):
        modes.append(torque)
        return real(prob, up, torque)

    monkeypatch.setattr(forces, "_solve", spy)
    return modes


def test_inactive_torque_limits_are_left_out_of_the_solve(monkeypatch):
    """Limits that the optimum without them meets: one solve without torque rows, and the t* of the
    problem solved with them (its feasible set is smaller and contains that optimum)."""
    rng = np.random.default_rng(11)
    n = np.array([[0.9, 0.1, 0.2], [-0.8, 0.3, -0.1], [0.1, 0.9, -0.3], [-0.2, -0.9, 0.4]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    p = 0.04 * n
    J = rng.normal(scale=0.03, size=(4, 3, 13))
    w = disturbance_wrenches(0.2)
    free = optimise_forces(p, n, 0.7, np.zeros(3), w, jacobians=J)
    tau_max = 1.5 * free.max_torques
    tau_max[::4] = np.inf
    modes = record_solves(monkeypatch)
    res = optimise_forces(p, n, 0.7, np.zeros(3), w, jacobians=J, tau_max=tau_max)
    assert res.feasible and res.status == "Solved" and modes == [None]
    assert np.all(res.max_torques <= tau_max)
    assert_in_cones(res.directional, n, 0.7, 0.5)
    np.testing.assert_allclose(wrench_sum(p, np.zeros(3), res.directional), -w, atol=1e-9)
    # the full problem, torque rows included
    prob, w_, _ = forces._validate(p, n, 0.7, np.zeros(3), w, 0.5, None, J, tau_max, None, "clarabel")
    up, _ = forces._particular(prob, w_)
    assert forces._torque_rows(prob) and prob.active.size == 9
    full = forces._solve(prob, up, "limit")
    assert full.outcome == "solved"
    assert res.max_force == pytest.approx(full.value, rel=1e-6)


def test_an_active_torque_limit_is_respected(monkeypatch):
    """The pinch with joint 1 pressing contact 2 (+y): tau_max[1] = lever * c caps its normal force at
    c. Against +W y the -y contact then presses f_min, contact 2 c and the +-x contacts carry
    s = (W + f_min - c) / 2 each along y by friction (normal s / mu): t* = hypot(s / mu, s) for
    c = 1.4 N (the +-x and +-z disturbances need less with the cap)."""
    p, n = pinch()
    w = disturbance_wrenches(0.15)
    W, mu, f_min, lever, c = np.abs(w).max(), 0.6, 0.5, 0.05, 1.4
    J = simple_jacobians(p, n, lever)
    free = optimise_forces(p, n, mu, np.zeros(3), w, f_min=f_min, jacobians=J)
    tau_max = np.array([np.inf, lever * c, np.inf])
    assert free.max_torques[1] > 1.1 * tau_max[1]  # the optimum without the limit exceeds it
    modes = record_solves(monkeypatch)
    res = optimise_forces(p, n, mu, np.zeros(3), w, f_min=f_min, jacobians=J, tau_max=tau_max)
    assert res.feasible and modes == [None, "ratio", "limit"] and res.status == "Solved"
    s = (W + f_min - c) / 2
    assert res.max_force == pytest.approx(np.hypot(s / mu, s), rel=1e-6)
    tau_j = np.abs(np.einsum("icq,jic->jq", J, res.directional))
    assert np.all(tau_j <= tau_max * (1 + 1e-6))
    np.testing.assert_allclose(res.max_torques, tau_j.max(axis=0), rtol=1e-12)
    assert_in_cones(res.directional, n, mu, f_min)
    np.testing.assert_allclose(wrench_sum(p, np.zeros(3), res.directional), -w, atol=1e-9)
    # below lever * f_min no distribution meets it: the least factor r > 1 proves it, the problem
    # with the limit is not solved, and the forces reported are those without it
    modes.clear()
    bad = optimise_forces(p, n, mu, np.zeros(3), w, f_min=f_min, jacobians=J,
                          tau_max=[np.inf, 0.5 * lever * f_min, np.inf])
    assert not bad.feasible and modes == [None, "ratio"] and bad.status == "PrimalInfeasible"
    assert "joint 1 needs" in bad.reason and "factor 2" in bad.reason
    assert bad.max_force == pytest.approx(free.max_force, rel=1e-12)


def test_joint_torques_are_the_transposed_jacobians_times_the_forces():
    rng = np.random.default_rng(11)
    n = np.array([[0.9, 0.1, 0.2], [-0.8, 0.3, -0.1], [0.1, 0.9, -0.3], [-0.2, -0.9, 0.4]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    p = 0.04 * n
    J = rng.normal(scale=0.03, size=(4, 3, 13))
    res = optimise_forces(p, n, 0.7, np.zeros(3), disturbance_wrenches(0.2), jacobians=J)
    assert res.feasible
    tau = np.einsum("icq,ic->q", J, res.forces)
    np.testing.assert_allclose(res.torques, tau, rtol=1e-12, atol=1e-15)
    tau_j = np.stack([sum(J[i].T @ res.directional[j, i] for i in range(4)) for j in range(6)])
    np.testing.assert_allclose(res.max_torques, np.abs(tau_j).max(axis=0), rtol=1e-12)
    np.testing.assert_allclose(wrench_sum(p, np.zeros(3), res.forces), 0.0, atol=1e-9)


# ---------------------------------------------------------------------------- infeasible grasps


def test_disturbance_outside_the_contacts_span():
    """Two antipodal contacts cannot resist a torque about their axis."""
    p, n = antipodal()
    res = optimise_forces(p, n, 0.5, np.zeros(3), np.array([[0, 0, 0, 0.1, 0, 0], [1.0, 0, 0, 0, 0, 0]]))
    assert not res.feasible
    assert "disturbance 0 " in res.reason and "span" in res.reason and "disturbance 1" not in res.reason
    assert np.isnan(res.forces).all() and np.isnan(res.max_force)


def test_contacts_that_cannot_be_loaded_or_pushed():
    """One contact: in equilibrium it presses with exactly the disturbance (0.1 N < f_min);
    it pushes but cannot pull."""
    p, n = 0.03 * X[None], X[None]
    assert optimise_forces(p, n, 0.5, np.zeros(3), wrenches(X), f_min=0.5).feasible  # presses 1 N
    res = optimise_forces(p, n, 0.5, np.zeros(3), wrenches(0.1 * X), f_min=0.5)
    assert not res.feasible and "cannot all be loaded" in res.reason and "f_min" in res.reason
    # without f_min, pushing works and pulling does not: disturbance 1 is named
    res = optimise_forces(p, n, 0.5, np.zeros(3), wrenches(X, -X), f_min=0.0)
    assert not res.feasible
    assert "disturbance 1 " in res.reason and "disturbance 0" not in res.reason and "friction cones" in res.reason


def test_solver_failure_is_reported_not_raised(monkeypatch):
    def broken(*args):
        raise RuntimeError("simulated crash")

    monkeypatch.setitem(forces.RUNNERS, "clarabel", broken)
    p, n = pinch()
    res = optimise_forces(p, n, 0.6, np.zeros(3), disturbance_wrenches(0.1))
    assert not res.feasible and "solver clarabel" in res.reason and "simulated crash" in res.status


@pytest.mark.parametrize("solver, rel", [("ecos", 1e-6), ("scs", 1e-4)])
def test_alternative_solvers_agree(solver, rel):
    pytest.importorskip(solver)
    p, n = pinch()
    w = disturbance_wrenches(0.15)
    res = optimise_forces(p, n, 0.6, np.zeros(3), w, solver=solver)
    assert res.feasible
    assert res.max_force == pytest.approx(t_pinch(np.abs(w).max(), 0.6, 0.5), rel=rel)
    np.testing.assert_allclose(wrench_sum(p, np.zeros(3), res.directional), -w, atol=1e-9)


# ---------------------------------------------------------------------------- bad input


GOOD = {"points": 0.03 * np.array([X, -X, Y, -Y]), "normals": np.array([X, -X, Y, -Y]), "mu": 0.5,
        "center": np.zeros(3), "disturbances": disturbance_wrenches(0.1)}


@pytest.mark.parametrize("change, name", [
    ({"points": np.zeros((4, 2))}, "points"),
    ({"points": np.zeros((0, 3)), "normals": np.zeros((0, 3))}, "points"),
    ({"points": [[0, 0, 0]] * 3 + [[np.nan, 0, 0]]}, "points"),
    ({"normals": np.array([X, -X, Y, -2 * Y])}, "normals"),
    ({"normals": np.array([X, -X, Y])}, "normals"),
    ({"mu": 0.0}, "mu"),
    ({"mu": -1.0}, "mu"),
    ({"mu": [0.5, 0.5, 0.5]}, "mu"),
    ({"mu": [0.5, 0.5, 0.0, 0.5]}, "mu"),
    ({"mu": "high"}, "mu"),
    ({"center": [0, 0, np.inf]}, "center"),
    ({"center": [0, 0]}, "center"),
    ({"disturbances": np.zeros((6, 5))}, "disturbances"),
    ({"disturbances": np.zeros((0, 6))}, "disturbances"),
    ({"f_min": -0.1}, "f_min"),
    ({"f_min": np.nan}, "f_min"),
    ({"f_max": 0.0}, "f_max"),
    ({"solver": "gurobi"}, "solver"),
    ({"tau_max": np.ones(3)}, "tau_max"),
    ({"jacobians": np.zeros((4, 2, 3))}, "jacobians"),
    ({"jacobians": np.ones((4, 3, 3)), "tau_max": [1.0, -1.0, 1.0]}, "tau_max"),
    ({"jacobians": np.ones((4, 3, 3)), "tau_max": [1.0, 1.0]}, "tau_max"),
    ({"jacobians": np.ones((4, 3, 3)), "tau_max": [1.0, np.nan, 1.0]}, "tau_max"),
    ({"jacobians": np.ones((4, 3, 3)), "joint_names": ["a", "b"]}, "joint_names"),
])
def test_bad_input_names_the_parameter(change, name):
    with pytest.raises(InputError, match=name):
        optimise_forces(**{**GOOD, **change})


@pytest.mark.parametrize("kw", [{"mass": 0.0}, {"mass": 1.0, "margin": -1.0}, {"mass": 1.0, "g": np.nan}])
def test_bad_disturbance_input(kw):
    with pytest.raises(InputError, match=list(kw)[-1]):
        disturbance_wrenches(**kw)
