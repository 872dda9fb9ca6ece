"""Task wrench spaces (handplanner.tws) and QM of any of them (quality.qm)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.optimize import linprog

from handplanner import Contacts, InputError, tws
from handplanner.ows import ObjectWrenchSpace
from handplanner.quality import inscribed_ball, qm, qm_bf
from handplanner.wrench import support, wrench_matrix

RNG = np.random.default_rng(11)


def unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def ring_grasp(k=3, R=0.05, mu=0.5, z=None):
    """k contacts evenly around a circle of radius R in the z = 0 plane (or
    at heights z), normals radial: symmetric about the z axis."""
    th = 2 * np.pi * np.arange(k) / k
    n = np.stack([np.cos(th), np.sin(th), np.zeros(k)], axis=1)
    p = R * n
    if z is not None:
        p[:, 2] = z
    return Contacts(p, n, mu)


def tetra_grasp(R=0.05, mu=0.6):
    v = unit([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]])
    return Contacts(R * v, v, mu)


def lift(u, p_minus_r):
    """v = u_f + u_t x (p - r): w . u = f . v for the wrench of a force f at p."""
    return u[:, :3] + np.cross(u[:, 3:], p_minus_r)


# ---------------------------------------------------------------------------
# support functions, against their analytic forms
# ---------------------------------------------------------------------------


def test_each_constructor_has_its_analytic_support():
    U = unit(RNG.normal(size=(500, 6)))
    c, r = np.array([0.01, -0.02, 0.05]), np.array([0.0, 0.01, 0.0])
    # ball with Pollard's torque scale L: sqrt(|u_f|^2 + L^2 |u_t|^2)
    L = 0.2
    expect = 2.0 * np.sqrt(np.sum(U[:, :3] ** 2, 1) + L**2 * np.sum(U[:, 3:] ** 2, 1))
    assert np.allclose(tws.ball(2.0, torque_scale=L, reference=r).support(U), expect, rtol=1e-12)
    # gravity: m g |u_f + u_t x (c - r)|
    g = tws.gravity(0.3, c, reference=r)
    assert np.allclose(g.support(U), 0.3 * 9.81 * np.linalg.norm(lift(U, c - r), axis=1), rtol=1e-12)
    # a torque about an axis, both senses and one
    a = unit([1.0, 2.0, -2.0])
    assert np.allclose(tws.torque_about(a, 0.4).support(U), 0.4 * np.abs(U[:, 3:] @ a), rtol=1e-12)
    assert np.allclose(tws.torque_about(a, 0.4, both_senses=False).support(U), np.maximum(0.4 * U[:, 3:] @ a, 0.0))
    # forces at a point along directions: max_j M d_j . v
    p = np.array([0.0, 0.0, 0.12])
    D = unit(RNG.normal(size=(5, 3)))
    f = tws.force_at(p, 3.0, directions=D, reference=r)
    assert np.allclose(f.support(U), np.max(3.0 * lift(U, p - r) @ D.T, axis=1), rtol=1e-12)
    # a friction cone of pushes at a point: max(0, M (v.a + mu |v - (v.a) a|))
    axis, mu = unit([0.0, 0.3, -1.0]), 0.4
    cone = tws.force_at(p, 3.0, axis=axis, mu=mu, reference=r)
    v = lift(U, p - r)
    va = v @ axis
    expect = np.maximum(0.0, 3.0 * (va + mu * np.linalg.norm(v - va[:, None] * axis, axis=1)))
    assert np.allclose(cone.support(U), expect, rtol=1e-12, atol=1e-15)
    # union, scaling, a moved reference
    both = tws.union(g, tws.force_at(p, 3.0, directions=D, reference=r))
    assert np.allclose(both.support(U), np.maximum(g.support(U), f.support(U)))
    assert np.allclose((2.5 * g).support(U), 2.5 * g.support(U))
    r2 = np.array([0.03, 0.0, -0.01])
    moved = g.moved(r2)
    assert np.allclose(moved.support(U), 0.3 * 9.81 * np.linalg.norm(lift(U, c - r2), axis=1), rtol=1e-12)


def test_spaces_round_trip_through_json(tmp_path):
    U = unit(RNG.normal(size=(200, 6)))
    space = tws.union(tws.gravity(0.2, [0, 0, 0.03], reference=[0, 0, 0]), tws.torque_about([0, 0, 1], 0.1))
    back = tws.TaskWrenchSpace.from_dict(json.loads(json.dumps(space.to_dict())))
    assert np.allclose(back.support(U), space.support(U), rtol=0, atol=0)
    assert back.description == space.description
    W = RNG.normal(size=(7, 6))
    path = tmp_path / "task.json"
    path.write_text(json.dumps({"wrenches": W.tolist(), "reference": [0, 0, 0]}))
    assert np.allclose(tws.TaskWrenchSpace.load(path).support(U), np.max(U @ W.T, axis=1))


# ---------------------------------------------------------------------------
# QM: analytic values
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("k", [3, 4, 6])
def test_pure_torque_about_the_symmetry_axis_of_a_ring_grasp(k):
    """k contacts around a circle of radius R (3 of them are force closure
    with friction): the largest pure torque about the axis with unit finger
    forces is k R sin(atan mu) (every finger's tangential force at its
    largest, the normal and tangential forces cancelling by symmetry), so
    QM of the torque segment of magnitude M is k R sin(atan mu) / M."""
    R, mu, M = 0.05, 0.5, 0.2
    c = ring_grasp(k, R, mu)
    expect = k * R * mu / np.sqrt(1 + mu**2) / M
    for space in (tws.torque_about([0, 0, 1], M), tws.torque_about([0, 0, -1], M, both_senses=False)):
        res = qm(c, space)
        assert res.force_closure and res.status == "converged"
        assert res.lower <= expect * (1 + 1e-12) and res.upper >= expect * (1 - 1e-12)
        assert res.upper - res.lower <= 1e-6 * res.upper


def test_ball_spaces_give_the_inscribed_ball_scaled():
    c = tetra_grasp()
    ref = inscribed_ball(c)
    res = qm(c, tws.ball(2.0))
    assert res.value == pytest.approx(ref.value / 2.0, rel=2e-6)
    assert qm(c, tws.ball(torque_scale=0.1)).value == pytest.approx(inscribed_ball(c, torque_scale=0.1).value, rel=1e-12)
    assert qm(c, 4.0 * tws.gravity(0.1, [0, 0, 0.01])).value == pytest.approx(
        qm(c, tws.gravity(0.1, [0, 0, 0.01], reference=[0, 0, 0])).value / 4.0, rel=2e-6)


def test_the_ows_ellipsoid_as_a_plain_ellipsoid_is_qm_bf():
    import trimesh

    mesh = trimesh.creation.box(extents=(0.06, 0.04, 0.1))
    ows = ObjectWrenchSpace.from_mesh(mesh, mu=0.5)
    c = tetra_grasp(R=0.03)
    space = tws.ellipsoid(ows.center, ows.linear_map, reference=ows.reference)  # no given metric: inverted here
    assert qm(c, space).value == pytest.approx(qm_bf(c, ows).value, rel=2e-6)
    assert qm(c, tws.from_ows(ows, "hull")).value == qm_bf(c, ows, method="hull").value


# ---------------------------------------------------------------------------
# QM: certified against an independent computation
# ---------------------------------------------------------------------------


def cone_rays(normal, mu, m=16):
    """The axis and two rings (at the cone's half angle and half of it) of
    unit rays of the friction cone around -normal."""
    a = -unit(normal)
    e1 = unit(np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0]))
    e2 = np.cross(a, e1)
    th = 2 * np.pi * np.arange(m) / m
    rays = [a[None]]
    for alpha in (np.arctan(mu), 0.5 * np.arctan(mu)):
        rays.append(np.cos(alpha) * a + np.sin(alpha) * (np.cos(th)[:, None] * e1 + np.sin(th)[:, None] * e2))
    return np.vstack(rays)


def in_discretised_gws(contacts, w, reference):
    """Whether w is in sum_i conv(0, unit rays of cone i) (inside the GWS):
    an LP over the rays' weights."""
    G = wrench_matrix(contacts.positions, reference)
    cols, rows = [], []
    for i in range(len(contacts)):
        rays = cone_rays(contacts.normals[i], contacts.mu)
        cols.append(rays @ G[i].T)
        rows.append(len(rays))
    A_eq = np.hstack([c.T for c in cols])
    A_ub = np.zeros((len(rows), A_eq.shape[1]))
    start = 0
    for i, n in enumerate(rows):
        A_ub[i, start:start + n] = 1.0
        start += n
    res = linprog(np.zeros(A_eq.shape[1]), A_ub=A_ub, b_ub=np.ones(len(rows)), A_eq=A_eq, b_eq=w,
                  bounds=(0, None), method="highs")
    return res.status == 0


def _cases():
    p, r = np.array([0.0, 0.0, 0.08]), np.zeros(3)
    th = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    sphere = unit(np.random.default_rng(3).normal(size=(60, 3)))
    grav_c = np.array([0.0, 0.005, 0.01])
    return {
        # space, analytic support h(U), wrench points of the space (its extreme points or a sample of them)
        "gravity": (tws.gravity(0.2, grav_c, reference=r),
                    lambda U: 0.2 * 9.81 * np.linalg.norm(lift(U, grav_c - r), axis=1),
                    np.hstack([sphere, np.cross(grav_c - r, sphere)]) * 0.2 * 9.81),
        "torque": (tws.torque_about(unit([0.2, 0.0, 1.0]), 0.05),
                   lambda U: 0.05 * np.abs(U[:, 3:] @ unit([0.2, 0.0, 1.0])),
                   np.array([[0, 0, 0, *(0.05 * unit([0.2, 0.0, 1.0]))], [0, 0, 0, *(-0.05 * unit([0.2, 0.0, 1.0]))]])),
        "force cone": (tws.force_at(p, 1.5, axis=[0, 0, -1], mu=0.3, reference=r),
                       lambda U: np.maximum(0.0, 1.5 * (-lift(U, p - r)[:, 2]
                                                        + 0.3 * np.linalg.norm(lift(U, p - r)[:, :2], axis=1))),
                       np.array([np.concatenate([f, np.cross(p - r, f)]) for f in
                                 1.5 * np.stack([0.3 * np.cos(th), 0.3 * np.sin(th), -np.ones_like(th)], 1)])),
        "union": (tws.union(tws.gravity(0.2, grav_c, reference=r), tws.torque_about([0, 0, 1], 0.05)),
                  lambda U: np.maximum(0.2 * 9.81 * np.linalg.norm(lift(U, grav_c - r), axis=1), 0.05 * np.abs(U[:, 5])),
                  np.vstack([np.hstack([sphere, np.cross(grav_c - r, sphere)]) * 0.2 * 9.81,
                             [[0, 0, 0, 0, 0, 0.05], [0, 0, 0, 0, 0, -0.05]]])),
    }


@pytest.mark.parametrize("name", list(_cases()))
def test_qm_is_certified_against_the_exact_support_and_a_discretised_gws(name):
    """For a force-closure grasp (contacts on a sphere and the tetrahedron):
    the bracket is tighter than 1e-6; its upper end is attained, the exact
    GWS support over the space's analytic support in the returned direction;
    and its lower end is sound: 0.97 lower times every extreme point of the
    space lies in an inner polytope of the GWS (cones of 33 rays: an LP),
    and no sampled direction has a smaller ratio."""
    space, h_T, points = _cases()[name]
    for c in (tetra_grasp(), ring_grasp(4, z=np.array([0.01, -0.01, 0.01, -0.01]))):
        res = qm(c, space)
        assert res.force_closure and res.status == "converged"
        assert res.upper - res.lower <= 1e-6 * res.upper
        h_G, _ = support(c, res.direction)
        assert h_G / h_T(res.direction[None])[0] == pytest.approx(res.upper, rel=1e-9)
        assert all(in_discretised_gws(c, 0.97 * res.lower * w, np.zeros(3)) for w in points)
        U = unit(RNG.normal(size=(20000, 6)))
        hG, _ = support(c, U)
        hT = h_T(U)
        pos = hT > 1e-12
        assert res.lower <= np.min(hG[pos] / hT[pos]) * (1 + 1e-9)


# ---------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------


def test_bad_spaces_are_refused_with_what_is_wrong(tmp_path):
    with pytest.raises(InputError, match="references differ"):
        tws.union(tws.ball(), tws.gravity(1.0, [0, 0, 0.1]))
    with pytest.raises(InputError, match="non-zero direction"):
        tws.torque_about([0, 0, 0], 1.0)
    with pytest.raises(InputError, match="magnitude"):
        tws.torque_about([0, 0, 1], -1.0)
    with pytest.raises(InputError, match="either directions"):
        tws.force_at([0, 0, 0], 1.0)
    with pytest.raises(InputError, match="origin alone"):
        tws.from_wrenches(np.zeros((3, 6)))
    with pytest.raises(InputError, match="must be a handplanner.tws.TaskWrenchSpace"):
        qm(tetra_grasp(), "ball")
    missing = tmp_path / "nope.json"
    with pytest.raises(InputError, match="nope.json"):
        tws.TaskWrenchSpace.load(missing)
    bad = tmp_path / "bad.json"
    bad.write_text('{"wrenches": [[1, 2, 3]], "reference": [0, 0, 0]}')
    with pytest.raises(InputError, match="rows of 6"):
        tws.TaskWrenchSpace.load(bad)


def test_command_line_specs_resolve_on_the_object():
    import trimesh

    from handplanner import GraspObject

    obj = GraspObject.from_mesh(trimesh.creation.cylinder(radius=0.015, height=0.12), name="rod")
    ows = ObjectWrenchSpace.from_mesh(obj, mu=0.5, mass=obj.mass)
    U = unit(RNG.normal(size=(100, 6)))
    t = tws.parse("torque:z:0.3", obj, ows)
    assert np.allclose(t.support(U), 0.3 * np.abs(U[:, 5]))
    g = tws.parse("gravity", obj, ows)
    assert np.allclose(g.support(U), obj.mass * 9.81 * np.linalg.norm(U[:, :3], axis=1))  # reference = centre of mass
    f = tws.parse("force:0,0,-1:2@0,0,0.06", obj, ows)
    p = np.array([0, 0, 0.06]) - ows.reference
    assert np.allclose(f.support(U), 2.0 * -lift(U, p)[:, 2])
    assert np.allclose(tws.parse("ows", obj, ows).support(U), ows.ellipsoid_support(U))
    for spec, what in (("torque:w:1", "AXIS"), ("force:1,0:2", "X,Y,Z"), ("twist", "is not one of")):
        with pytest.raises(InputError, match=what):
            tws.parse(spec, obj, ows)


# ---------------------------------------------------------------------------
# planning for a task
# ---------------------------------------------------------------------------


def test_plan_ranks_by_the_task_space_and_records_it():
    """plan(tws="torque:z:0.1") on the screwdriver: every grasp's "qm" is
    QM of a torque of 0.1 N m about the object's z axis (built here on its
    own), the grasps are ranked by it, each records the space, and the
    record survives JSON."""
    from handplanner import GraspObject, Hand, plan
    from handplanner.grasp import Grasp

    obj = GraspObject.load("screwdriver")
    hand = Hand.load("dlr_hand_ii")
    result = plan(obj, hand, n=4, time_budget=1e4, seed=0, evaluations=60, rank_by="torque:z:0.1")
    assert len(result) >= 2
    space = tws.torque_about([0, 0, 1], 0.1, reference=obj.center_of_mass)
    values = [g.qualities["robust"] for g in result]  # the robust score of "qm" (the default ranking)
    assert values == sorted(values, reverse=True)
    for g in result:
        assert g.qualities["qm"] == pytest.approx(qm(g.contacts, space).lower, rel=2e-6)
        assert g.qualities["robust"] in (g.qualities["qm"], pytest.approx(0.25 * g.qualities["qm"], rel=1e-12))
        assert g.tws == {"kind": "torque", "axis": [0.0, 0.0, 1.0], "magnitude": 0.1, "both_senses": True}
        assert Grasp.from_dict(json.loads(json.dumps(g.to_dict()))).tws == g.tws
    with pytest.raises(InputError, match="either measure"), pytest.warns(DeprecationWarning):
        plan(obj, hand, n=1, evaluations=1, measure="inscribed_ball", tws="gravity")


def test_projection_outline_has_the_spaces_support(tmp_path):
    """plots.tws_outline: in every in-plane direction the outline's support
    is the space's (to the 1 deg sampling of its directions)."""
    from handplanner import plots

    space = tws.union(tws.gravity(0.3, [0, 0.01, 0.02], reference=[0, 0, 0]),
                      tws.force_at([0, 0, 0.1], 2.0, axis=[0, 0, -1], mu=0.4))
    for plane in ((0, 1), (0, 4), (3, 4), (2, 5)):
        outline = plots.tws_outline(space, plane)
        t = np.linspace(0, 2 * np.pi, 97)
        d2 = np.stack([np.cos(t), np.sin(t)], 1)
        U = np.zeros((len(t), 6))
        U[:, plane[0]], U[:, plane[1]] = d2[:, 0], d2[:, 1]
        h = space.support(U)
        h_outline = np.max(d2 @ outline.T, axis=1)
        assert np.all(h_outline <= h + 1e-12)
        assert np.all(h_outline >= h * np.cos(np.radians(1.0)) - 1e-12)
    fig = plots.tws_projections(space, out=tmp_path / "tws.png")
    assert (tmp_path / "tws.png").stat().st_size > 10_000 and fig is not None


def test_vertices_span_the_space_for_the_force_optimisation():
    """tws.vertices: a segment's two ends, a flat ellipsoid's axis ends, a
    cone's disc ends; every vertex lies in the space (its support in the
    vertex's own direction is at least the vertex's norm)."""
    a = unit([0.0, 1.0, 1.0])
    V = tws.vertices(tws.torque_about(a, 0.3))
    assert np.allclose(sorted(V[:, 4]), [-0.3 * a[1], 0.3 * a[1]]) and np.allclose(V[:, :3], 0)
    g = tws.gravity(0.5, [0, 0, 0.02], reference=[0, 0, 0])
    V = tws.vertices(g)
    assert len(V) == 6 and np.allclose(np.sort(np.linalg.norm(V[:, :3], axis=1)), 0.5 * 9.81)
    cone = tws.force_at([0, 0, 0.1], 2.0, axis=[0, 0, -1], mu=0.5)
    V = tws.vertices(cone)
    assert len(V) == 4 and np.allclose(V[:, 2], -2.0)
    for space in (g, cone, tws.union(g, cone)):
        V = tws.vertices(space)
        U = V / np.linalg.norm(V, axis=1, keepdims=True)
        assert np.all(space.support(U) >= np.linalg.norm(V, axis=1) - 1e-12)


def test_a_task_space_without_force_closure_gets_an_honest_bracket():
    """Three fingers under a sphere (20 deg from its bottom, normals through
    its centre) are not force closure, yet they push it up with 3 cos(20
    deg) N (every finger along its inward normal: no torque about the
    centre). QM of a one-way upward force of 1 N is then at least that:
    the bracket must contain it (a not-force-closure certificate below 0
    would be false), and force_closure stays False."""
    th = np.radians(20)
    a = np.array([0.0, 2.1, 4.2])
    P = 0.04 * np.stack([np.sin(th) * np.cos(a), np.sin(th) * np.sin(a), -np.cos(th) * np.ones(3)], axis=1)
    c = Contacts(P, P / 0.04, 0.5)
    assert not inscribed_ball(c).force_closure
    res = qm(c, tws.force_at([0, 0, 0], 1.0, directions=[[0, 0, 1]]))
    assert not res.force_closure
    assert res.lower <= 3 * np.cos(th) <= res.upper
    h_G, _ = support(c, np.array([0, 0, 1.0, 0, 0, 0]))
    assert res.upper <= h_G + 1e-9  # the pure upward direction's ratio bounds it


def test_bad_space_files_are_refused_with_what_is_wrong(tmp_path):
    bad = tmp_path / "map.json"
    bad.write_text(json.dumps({"reference": [0, 0, 0], "ellipsoids": [{"center": [0] * 6, "map": [[0] * 6] * 3}]}))
    with pytest.raises(InputError, match="6 x 6"):
        tws.TaskWrenchSpace.load(bad)
    bad.write_text(json.dumps({"reference": [0, 0, 0], "points": [[1, 0, 0, 0, 0, 0]], "description": "x"}))
    with pytest.raises(InputError, match="description"):
        tws.TaskWrenchSpace.load(bad)
    with pytest.raises(InputError, match="rows of 6"):
        tws.TaskWrenchSpace([0, 0, 0], points=[1, 2, 3, 4, 5])
    assert not tws.has_magnitudes(tws.ball()) and tws.has_magnitudes(tws.torque_about([0, 0, 1], 0.1))
    assert not tws.has_magnitudes(tws.union(tws.ball(), 2.0 * tws.ball()))
