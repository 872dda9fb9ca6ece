"""Wrench spaces, OWS and QM_BF against independent computations."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import trimesh
from scipy.optimize import minimize_scalar
from scipy.spatial import ConvexHull

from handplanner import Contacts, InputError, MeshError, paper
from handplanner import _kernels as K
from handplanner.ows import ObjectWrenchSpace
from handplanner.quality import epsilon_l1, force_closure, gws_volume, inscribed_ball, qm_bf
from handplanner.wrench import cone_projection, moved_reference_map, support, wrench_matrix

RNG = np.random.default_rng(12345)


def unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def random_sphere_grasp(k, radius=0.05, mu=0.5, seed=0):
    n = unit(np.random.default_rng(seed).normal(size=(k, 3)))
    return Contacts(radius * n, n, mu)


def fc_sphere_grasp(k, seed, mu=0.5):
    """A random force-closure grasp on a sphere (retry seeds until FC)."""
    for s in range(seed, seed + 200):
        c = random_sphere_grasp(k, mu=mu, seed=s)
        if inscribed_ball(c).force_closure:
            return c
    raise AssertionError("no force-closure grasp found")


def cone_edges(normal, mu, m):
    """m unit rays on the boundary of the friction cone around -normal."""
    a = -unit(normal)
    e1 = unit(np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0]))
    e2 = np.cross(a, e1)
    alpha = np.arctan(mu)
    th = 2 * np.pi * np.arange(m) / m
    return np.cos(alpha) * a + np.sin(alpha) * (np.cos(th)[:, None] * e1 + np.sin(th)[:, None] * e2)


def min_facet_offset(points):
    """Distance from the origin to the nearest facet of conv(points) (qhull)."""
    hull = ConvexHull(points)
    return float(np.min(-hull.equations[:, -1]))


def discretised_minkowski_lower_bound(contacts, m, reference=np.zeros(3)):
    """Inscribed ball of sum_i conv(0, unit cone edges): an inner GWS."""
    G = wrench_matrix(contacts.positions, reference)
    per_contact = []
    for i in range(len(contacts)):
        rays = cone_edges(contacts.normals[i], contacts.mu, m)
        per_contact.append(np.vstack([np.zeros(6), rays @ G[i].T]))
    sums = [np.sum(choice, axis=0) for choice in itertools.product(*per_contact)]
    return min_facet_offset(np.array(sums))


# ---------------------------------------------------------------------------
# support functions
# ---------------------------------------------------------------------------


def test_cone_projection_is_the_moreau_decomposition():
    v = RNG.normal(size=(2000, 3))
    n = unit(RNG.normal(size=(2000, 3)))
    mu = RNG.uniform(0, 2, size=2000)
    p = cone_projection(v, n, mu)
    q = v - p
    a = -n
    pn = np.sum(p * a, axis=1)
    qn = np.sum(q * a, axis=1)
    pt = np.linalg.norm(p - pn[:, None] * a, axis=1)
    qt = np.linalg.norm(q - qn[:, None] * a, axis=1)
    assert np.all(pt <= mu * pn + 1e-12)  # p in the cone
    assert np.all(mu * qt <= -qn + 1e-12)  # v - p in the polar cone
    assert np.allclose(np.sum(p * q, axis=1), 0.0, atol=1e-12)  # orthogonal


def test_contact_support_equals_brute_force_maximum():
    """h_i(v) = max over sampled unit forces in the cone of f.v."""
    normal = unit([0.2, -0.3, 1.0])
    mu = 0.7
    alpha = np.arctan(mu)
    # dense unit forces in the cone (polar grid around the axis) and zero
    a = -normal
    e1 = unit(np.cross(a, [1.0, 0, 0]))
    e2 = np.cross(a, e1)
    th, ph = np.meshgrid(np.linspace(0, alpha, 300), np.linspace(0, 2 * np.pi, 600))
    f = (np.cos(th)[..., None] * a + np.sin(th)[..., None] * (np.cos(ph)[..., None] * e1 + np.sin(ph)[..., None] * e2)).reshape(-1, 3)
    f = np.vstack([f, np.zeros(3)])
    contacts = Contacts([[0.0, 0, 0]], [normal], mu)
    for v in RNG.normal(size=(30, 3)):
        h, _ = support(contacts, np.concatenate([v, np.zeros(3)]))
        brute = np.max(f @ v)
        assert brute <= h + 1e-12
        assert h - brute <= 1e-4 * np.linalg.norm(v)


@pytest.mark.parametrize("model", ["minkowski", "l1"])
def test_compiled_and_numpy_support_agree(model):
    c = random_sphere_grasp(5, seed=3)
    r = np.array([0.01, -0.02, 0.005])
    U = RNG.normal(size=(500, 6))
    h_np, w_np = support(c, U, r, model)
    kmodel = K.MODEL_MINKOWSKI if model == "minkowski" else K.MODEL_L1
    h_k, w_k = K.gws_support_batch(U, c.positions - r, -c.normals, np.full(5, c.mu), kmodel)
    assert np.allclose(h_np, h_k, atol=1e-12)
    assert np.allclose(w_np, w_k, atol=1e-12)
    # a support point lies in the GWS's supporting hyperplane: <w*, u> = h(u)
    assert np.allclose(np.sum(w_np * U, axis=1), h_np, atol=1e-12)


def test_support_under_a_linear_map():
    c = random_sphere_grasp(4, seed=4)
    L = RNG.normal(size=(6, 6))
    U = RNG.normal(size=(50, 6))
    h_mapped, w_mapped = support(c, U, linear_map=L)
    h_plain, w_plain = support(c, U @ L)  # rows L^T u
    assert np.allclose(h_mapped, h_plain)
    assert np.allclose(w_mapped, w_plain @ L.T)


# ---------------------------------------------------------------------------
# inscribed ball: analytic and brute-force values
# ---------------------------------------------------------------------------


def frictionless_box_contacts(seed):
    """12 random frictionless contacts, two on each face of a box."""
    rng = np.random.default_rng(seed)
    half = np.array([0.04, 0.03, 0.02])
    pos, nrm = [], []
    faces = [0, 0, 1, 1, 2, 2] * 2
    signs = [1, -1] * 6
    for axis, sign in zip(faces, signs):
        p = rng.uniform(-half, half)
        p[axis] = sign * half[axis]
        n = np.zeros(3)
        n[axis] = sign
        pos.append(p)
        nrm.append(n)
    return Contacts(pos, nrm, 0.0)


def zonotope_inscribed_radius(generators):
    """min over facet normals (orthogonal to 5 generators) of h(n)."""
    best = np.inf
    for subset in itertools.combinations(range(len(generators)), 5):
        M = generators[list(subset)]
        _, s, vt = np.linalg.svd(M)
        if s[-1] < 1e-12:
            continue
        n = vt[-1]
        for sign in (1, -1):
            best = min(best, np.sum(np.maximum(0.0, generators @ (sign * n))))
    return best


def test_frictionless_limit_is_a_zonotope():
    for seed in range(20):
        c = frictionless_box_contacts(seed)
        G = np.array([np.concatenate([-n, np.cross(p, -n)]) for p, n in zip(c.positions, c.normals)])
        exact = zonotope_inscribed_radius(G)
        res = inscribed_ball(c)
        if exact <= 1e-9:
            assert not res.force_closure
            continue
        assert res.force_closure
        assert res.lower <= exact * (1 + 1e-9) and exact <= res.upper * (1 + 1e-9)
        assert res.gap <= 1e-6 * res.upper + 1e-10
        # L1 model: conv(0, w_i); qhull gives its inscribed ball
        l1 = epsilon_l1(c)
        assert l1.value == pytest.approx(min_facet_offset(np.vstack([np.zeros(6), G])), rel=1e-6)
        return
    raise AssertionError("no form-closure sample")


def test_minkowski_value_is_bracketed_by_discretised_hulls_and_sampling():
    c = fc_sphere_grasp(3, seed=10, mu=0.8)
    res = inscribed_ball(c)
    assert res.force_closure and res.status == "converged"
    lower_bounds = [discretised_minkowski_lower_bound(c, m) for m in (4, 8, 12)]
    # inner approximations increase with the edge count and stay below
    assert lower_bounds[0] <= lower_bounds[1] + 1e-12
    assert lower_bounds[1] <= lower_bounds[2] + 1e-12
    assert lower_bounds[2] <= res.upper * (1 + 1e-9)
    assert (res.value - lower_bounds[2]) / res.value < 0.05  # ~1 - cos(pi/12)
    # dense direction sampling is an upper bound
    U = unit(RNG.normal(size=(50000, 6)))
    h, _ = support(c, U)
    assert res.lower <= h.min() + 1e-12
    # the weakest direction attains the upper bound
    h_dir, _ = support(c, res.direction)
    assert h_dir == pytest.approx(res.upper, rel=1e-9)


def test_l1_value_converges_to_discretised_hulls():
    c = fc_sphere_grasp(4, seed=20)
    res = epsilon_l1(c)
    G = wrench_matrix(c.positions)
    for m, rings, rtol in ((12, 3, 0.05), (32, 5, 1e-2)):
        # unit forces on rings of the spherical cap (its dome too, not just the rim)
        caps = [np.vstack([cone_edges(c.normals[i], mu, m) for mu in np.tan(np.arctan(c.mu) * np.linspace(0, 1, rings))]) for i in range(4)]
        pts = np.vstack([np.zeros(6)] + [caps[i] @ G[i].T for i in range(4)])
        lb = min_facet_offset(pts)
        assert lb <= res.upper * (1 + 1e-9)
        assert res.value - lb <= rtol * res.value


def test_single_contact_has_the_analytic_distance_to_force_closure():
    mu = 0.5
    c = Contacts([[0.0, 0, 0]], [[0, 0, 1.0]], mu)
    res = inscribed_ball(c)
    # hull of the unit cap {(f, 0)}: nearest point is the cap's base centre
    assert not res.force_closure
    assert res.value == pytest.approx(-1 / np.sqrt(1 + mu**2), rel=1e-6)
    assert res.lower <= res.value <= res.upper <= 0


def test_antipodal_pair_is_not_force_closure():
    n = np.array([[0, 0, -1.0], [0, 0, 1.0]])
    c = Contacts(0.05 * n, n, 0.5)
    res = inscribed_ball(c)
    assert not res.force_closure
    assert abs(res.value) <= 1e-9 and res.upper <= 1e-9
    assert not force_closure(c)


def test_coincident_contacts_resist_nothing():
    c = Contacts(np.tile([0.05, 0, 0], (4, 1)), np.tile([1.0, 0, 0], (4, 1)), 0.5)
    res = inscribed_ball(c)
    assert not res.force_closure and res.value < 0


def test_tetrahedral_grasp_is_below_the_pure_torque_support():
    v = unit([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]])
    R, mu = 0.05, 0.5
    c = Contacts(R * v, v, mu)
    res = inscribed_ball(c)
    assert res.force_closure
    sin_a = mu / np.sqrt(1 + mu**2)
    for axis in np.eye(3):
        torque_support = R * sin_a * np.sum(np.linalg.norm(np.cross(axis, v), axis=1))
        assert res.value <= torque_support + 1e-12
        h, _ = support(c, np.concatenate([np.zeros(3), axis]))
        assert h == pytest.approx(torque_support, rel=1e-12)


def test_pollard_measure_is_scale_invariant_and_raw_ball_is_not():
    c = fc_sphere_grasp(4, seed=30)
    a = inscribed_ball(c, torque_scale=0.1)
    b = inscribed_ball(c.scaled(2.0), torque_scale=0.2)
    assert a.value == pytest.approx(b.value, rel=1e-6)
    assert inscribed_ball(c.scaled(2.0)).value > inscribed_ball(c).value


def test_marginal_grasp_terminates_with_an_honest_bracket():
    c = fc_sphere_grasp(4, seed=40, mu=0.05)
    exact = inscribed_ball(c)
    capped = inscribed_ball(c, max_iterations=3)
    assert capped.status == "max_iterations"
    assert capped.lower <= exact.lower * (1 + 1e-9) + 1e-12
    assert exact.upper <= capped.upper * (1 + 1e-9) + 1e-12


def test_force_closure_certified_loosely_stays_certified_tightly():
    """Random 3-contact grasps on the champagne glass (benchmarks/
    bench_quality.py's sequence) certified force closure at tol 1e-3 must
    stay certified at 1e-6, with brackets that overlap, and QM_BF's bracket
    must be tight too. Round-off cases: two of these ball values stopped at
    lower = 0 (a pinched visible set) before tilted support points were
    tried, and grasp 15's QM_BF at a 65 % gap (a sliver folded back over a
    ridge) before such insertions were retried with threshold 0."""
    from handplanner import GraspObject

    glass = GraspObject.load("champagne_glass")
    ows = ObjectWrenchSpace.from_mesh(glass, mu=0.5)
    r = ows.reference
    rng = np.random.default_rng(3)
    checked = 0
    while checked < 25:
        pts, nrm = glass.sample_surface(3, seed=rng)
        c = Contacts(pts, nrm, 0.5)
        loose = inscribed_ball(c, r, tol=1e-3)
        if not loose.force_closure:
            continue
        tight = inscribed_ball(c, r)
        assert tight.force_closure and tight.lower > 0, (checked, tight)
        assert max(loose.lower, tight.lower) <= min(loose.upper, tight.upper), (checked, loose, tight)
        assert tight.upper - tight.lower <= 1e-4 * tight.upper, (checked, tight)
        q = qm_bf(c, ows)
        assert q.force_closure and q.upper - q.lower <= 1e-4 * q.upper, (checked, q)
        checked += 1


def test_stabilised_queries_certify_the_plain_iteration_value():
    """The weakest-region kernel's stabilised queries (tilt toward the best
    direction) and the plain iteration (tilt = 0, the facet normal) take
    different support points, so their certified brackets are independent:
    for ball and OWS-ellipsoid TWS, 3-5 contacts, both must converge to the
    tolerance with overlapping brackets, and both lower bounds must stay
    below the least ratio of 20,000 sampled directions."""
    ows = ObjectWrenchSpace.from_mesh(trimesh.creation.icosphere(3, radius=0.05), mu=0.5)
    Mo = np.ascontiguousarray(ows.inverse_map)
    tws = [(np.eye(6), np.zeros(6)), (Mo, Mo @ ows.center)]
    init = np.vstack([np.eye(6), -np.eye(6)])
    U = unit(RNG.normal(size=(20000, 6)))
    for k, seed in itertools.product((3, 4, 5), (1, 2, 3)):
        c = fc_sphere_grasp(k, seed=10 * k + 100 * seed)
        P, AX, MU = np.ascontiguousarray(c.positions), np.ascontiguousarray(-c.normals), np.full(k, c.mu)
        for Minv, center in tws:
            runs = [
                K.weakest_region(P, AX, MU, K.MODEL_MINKOWSKI, Minv, center, np.zeros((0, 6)), np.zeros((0, 6)), init, 1e-6, 1e-12, 2000, tilt)
                for tilt in (0.0, K.TILT)
            ]
            h, _ = support(c, U, linear_map=Minv)
            sampled = np.min(h / (U @ center + 1.0))
            for lower, upper, *_ in runs:
                assert 0 < lower <= sampled * (1 + 1e-12), (k, seed, lower, sampled)
                assert upper - lower <= 1e-6 * upper, (k, seed, lower, upper)
            assert max(r[0] for r in runs) <= min(r[1] for r in runs), (k, seed, runs)


def test_reference_point_moves_raw_ball_but_not_volume():
    c = fc_sphere_grasp(4, seed=50)
    r = np.array([0.1, -0.05, 0.08])
    assert inscribed_ball(c).value != pytest.approx(inscribed_ball(c, r).value, rel=1e-3)
    v0 = gws_volume(c, n_directions=1200)
    v1 = gws_volume(c, r, n_directions=1200)
    assert v1 == pytest.approx(v0, rel=0.15)  # exact volumes are equal (det T = 1)


# ---------------------------------------------------------------------------
# OWS
# ---------------------------------------------------------------------------


def champagne_like_mesh():
    profile = np.array([[0, 0], [0.035, 0], [0.035, 0.004], [0.004, 0.01], [0.004, 0.07], [0.04, 0.11], [0.045, 0.16], [0, 0.16]])
    return trimesh.creation.revolve(profile, sections=48)


def test_ows_ellipsoid_encloses_every_sample_and_touches_the_farthest_torque():
    for mesh, mass in ((trimesh.creation.box([0.1, 0.06, 0.04]), None), (champagne_like_mesh(), 0.2)):
        ows = ObjectWrenchSpace.from_mesh(mesh, mu=0.5, mass=mass)
        d = ows.samples - ows.center
        q = np.einsum("ij,jk,ik->i", d, ows.ellipsoid, d)
        assert q.max() <= 1 + 1e-9
        t = ows.samples[:, 3:] - ows.torque_mean
        qt = np.einsum("ij,jk,ik->i", t, ows.torque_ellipsoid, t)
        assert qt.max() == pytest.approx(1.0, rel=1e-9)  # sigma, not sigma^2
        # Q_T = (sigma Sigma)^-1 up to the eigenvalue floor
        assert np.allclose(np.linalg.inv(ows.torque_ellipsoid), ows.sigma * ows.torque_covariance, rtol=1e-6, atol=1e-12)
        if mass:
            assert ows.force_radius == pytest.approx(max(1.0, mass * 9.81))


def test_ellipsoid_k3_minimises_the_volume():
    ows = ObjectWrenchSpace.from_mesh(champagne_like_mesh(), mu=0.5, mass=0.3)
    c, t = ows.force_radius, ows.torque_semi_axes

    def log_volume(k3):  # family Q_k3 of eqs. 7-11; V ~ 1/sqrt(det Q)
        return -0.5 * (3 * np.log(k3) + np.sum(np.log((1 - c**2 * k3) / t**2)))

    best = minimize_scalar(log_volume, bounds=(1e-9 / c**2, (1 - 1e-9) / c**2), method="bounded", options={"xatol": 1e-12})
    Q = ows.linear_map
    # Q's force entries are 1/(2c^2): the semi-axes of A are sqrt(2) c
    assert best.x == pytest.approx(1 / (2 * c**2), rel=1e-4)
    assert np.allclose(np.diag(Q)[:3], np.sqrt(2) * c)
    assert np.allclose(np.sort(np.linalg.eigvalsh(ows.ellipsoid[3:, 3:])), np.sort(1 / (2 * t**2)))


def test_ows_samples_are_unit_cone_forces_with_their_torques():
    mesh = champagne_like_mesh()
    r = np.array([0.01, -0.02, 0.05])
    mu, edges = 0.4, 6
    ows = ObjectWrenchSpace.from_mesh(mesh, mu=mu, reference=r, cone_edges=edges)
    w = ows.samples.reshape(len(mesh.vertices), 1 + edges, 6)
    f, t = w[..., :3], w[..., 3:]
    assert np.allclose(np.linalg.norm(f, axis=-1), 1.0)
    inward = -np.asarray(mesh.vertex_normals)
    cos = np.einsum("pek,pk->pe", f, inward)
    assert np.allclose(cos[:, 0], 1.0)  # the axis
    assert np.allclose(cos[:, 1:], 1 / np.sqrt(1 + mu**2))  # rays on the cone, angle atan(mu)
    assert np.allclose(t, np.cross(np.asarray(mesh.vertices)[:, None, :] - r, f))


def test_ows_sampling_is_deterministic():
    mesh = champagne_like_mesh()
    a = ObjectWrenchSpace.from_mesh(mesh, samples=300, seed=7)
    b = ObjectWrenchSpace.from_mesh(mesh, samples=300, seed=7)
    c = ObjectWrenchSpace.from_mesh(mesh, samples=300, seed=8)
    assert np.array_equal(a.samples, b.samples)
    assert not np.array_equal(a.samples, c.samples)


def test_ows_of_a_bad_mesh_is_refused():
    with pytest.raises(MeshError, match="empty"):
        ObjectWrenchSpace.from_mesh(trimesh.Trimesh())
    bad = trimesh.creation.box([0.1, 0.1, 0.1])
    bad.vertices[0] = np.nan
    with pytest.raises(MeshError, match="NaN"):
        ObjectWrenchSpace.from_mesh(bad)
    with pytest.raises(InputError, match="mu"):
        ObjectWrenchSpace.from_mesh(trimesh.creation.box([0.1, 0.1, 0.1]), mu=-1)



def test_ows_skips_points_without_a_normal_and_refuses_a_mesh_of_none():
    # an unreferenced vertex has a zero-length vertex normal (it once reached
    # the compiled kernel, which divided by it: ZeroDivisionError): it is no
    # push point, so the OWS is the clean mesh's, sample for sample
    box = trimesh.creation.box([0.04, 0.05, 0.06])
    stray = trimesh.Trimesh(np.vstack([box.vertices, [[0.01, 0.0, 0.0]]]), box.faces, process=False)
    assert np.linalg.norm(stray.vertex_normals[-1]) == 0.0
    a = ObjectWrenchSpace.from_mesh(stray, reference=box.center_mass)
    b = ObjectWrenchSpace.from_mesh(box, reference=box.center_mass)
    assert np.allclose(a.samples, b.samples)
    # a surface of degenerate (zero-area) faces only
    flat = trimesh.Trimesh([[0, 0, 0], [0.01, 0, 0], [0.02, 0, 0], [0.03, 0, 0]], [[0, 1, 2], [1, 2, 3]], process=False)
    with pytest.raises(MeshError, match="mesh"):
        ObjectWrenchSpace.from_mesh(flat)

# ---------------------------------------------------------------------------
# QM_BF
# ---------------------------------------------------------------------------


def box_grasp():
    half = np.array([0.05, 0.03, 0.02])
    pos = np.array([[0.05, 0.01, 0.0], [-0.05, -0.01, 0.005], [0.01, 0.03, -0.01], [-0.02, -0.03, 0.01]])
    nrm = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0]])
    return half, Contacts(pos, nrm, 0.5)


def test_qm_bf_ellipsoid_equals_the_mapped_inscribed_ball():
    half, c = box_grasp()
    ows = ObjectWrenchSpace.from_mesh(trimesh.creation.box(2 * half), mu=0.5, samples="faces")
    assert np.allclose(ows.torque_mean, 0, atol=1e-15)  # symmetric box: centred ellipsoid
    res = qm_bf(c, ows)
    assert res.force_closure
    # independently: inscribed ball of A^-1 GWS bracketed by sampling and discretised hulls
    Ainv = ows.inverse_map
    U = unit(RNG.normal(size=(50000, 6)))
    h, _ = support(c, U, linear_map=Ainv)
    assert res.lower <= h.min() + 1e-12
    G = wrench_matrix(c.positions)
    per = [np.vstack([np.zeros(6), cone_edges(c.normals[i], c.mu, 6) @ G[i].T @ Ainv.T]) for i in range(4)]
    lb = min_facet_offset(np.array([np.sum(x, axis=0) for x in itertools.product(*per)]))
    assert lb <= res.upper * (1 + 1e-9)
    assert (res.value - lb) / res.value < 0.15


def test_qm_bf_hull_is_at_least_the_ellipsoid_value_and_bracketed_by_sampling():
    half, c = box_grasp()
    ows = ObjectWrenchSpace.from_mesh(trimesh.creation.box(2 * half), mu=0.5, samples="faces")
    ell = qm_bf(c, ows, method="ellipsoid")
    hull = qm_bf(c, ows, method="hull")
    assert hull.force_closure and hull.status == "converged"
    assert hull.value >= ell.value  # hull inside the ellipsoid: it scales further
    U = RNG.normal(size=(20000, 6))
    ratio = support(c, U)[0] / ows.hull_support(U)
    assert hull.lower <= ratio.min() + 1e-12
    # the reported direction attains the upper bound
    u = hull.direction
    assert support(c, u)[0] / ows.hull_support(u)[0] == pytest.approx(hull.upper, rel=1e-9)


def test_qm_bf_hull_is_invariant_to_the_reference_point_and_to_scale():
    half, c = box_grasp()
    box = trimesh.creation.box(2 * half)
    ows = ObjectWrenchSpace.from_mesh(box, mu=0.5, samples="faces")
    r = np.array([0.02, -0.01, 0.005])
    moved = ObjectWrenchSpace.from_mesh(box, mu=0.5, samples="faces", reference=r)
    assert np.allclose(moved.samples, ows.samples @ moved_reference_map(np.zeros(3), r).T)
    a = qm_bf(c, ows, method="hull").value
    assert qm_bf(c, moved, method="hull").value == pytest.approx(a, rel=1e-6)
    big = trimesh.creation.box(4 * half)
    scaled = ObjectWrenchSpace.from_mesh(big, mu=0.5, samples="faces")
    assert qm_bf(c.scaled(2.0), scaled, method="hull").value == pytest.approx(a, rel=1e-6)


def test_fig4_qm_bf_gives_the_human_intuition_row():
    values = {name: paper.evaluate(case, volume_directions=1000) for name, case in paper.cases().items()}
    rows, text = paper.table(values)
    assert rows["qm_bf_hull"] == paper.PAPER_ROWS["human_intuition"]
    assert rows["qm_bf_ellipsoid"][1:] == paper.PAPER_ROWS["human_intuition"][1:]
    hull = {k: v["qm_bf_hull"] for k, v in values.items()}
    assert hull["B"] == pytest.approx(hull["A"], rel=1e-6)
    assert hull["E"] == pytest.approx(hull["D"], rel=1e-6)
    # what the other measures must give, mathematically
    ball = {k: v["inscribed_ball"] for k, v in values.items()}
    pollard = {k: v["inscribed_ball_torque_scaled"] for k, v in values.items()}
    volume = {k: v["gws_volume"] for k, v in values.items()}
    assert ball["F"] == pytest.approx(ball["G"], rel=1e-9)  # same GWS
    assert ball["D"] < ball["E"]
    assert pollard["D"] == pytest.approx(pollard["E"], rel=1e-6)
    assert pollard["F"] > pollard["G"]
    assert volume["E"] / volume["D"] == pytest.approx(8.0, rel=0.25)  # torques x2 in 3 dims
    assert "qm_bf_hull" in text


# ---------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "positions, normals, mu, match",
    [
        ([[np.nan, 0, 0]], [[1.0, 0, 0]], 0.5, "positions"),
        ([[0, 0, 0]], [[np.inf, 0, 0]], 0.5, "normals"),
        ([[0, 0, 0]], [[0.0, 0, 0]], 0.5, "length 0"),
        ([[0, 0, 0]], [[2.0, 0, 0]], 0.5, "unit"),
        ([[0, 0, 0]], [[1.0, 0, 0]], -0.1, "mu"),
        ([[0, 0, 0]], [[1.0, 0, 0]], float("nan"), "mu"),
        (np.zeros((0, 3)), np.zeros((0, 3)), 0.5, "empty"),
        ([[0, 0, 0, 0]], [[1.0, 0, 0, 0]], 0.5, "shape"),
        ([[0, 0, 0], [1, 0, 0]], [[1.0, 0, 0]], 0.5, "shape"),
    ],
)
def test_bad_contacts_are_refused(positions, normals, mu, match):
    with pytest.raises(InputError, match=match):
        Contacts(positions, normals, mu)


def test_bad_quality_arguments_are_refused():
    c = random_sphere_grasp(4)
    with pytest.raises(InputError, match="model"):
        inscribed_ball(c, model="l2")
    with pytest.raises(InputError, match="tol"):
        inscribed_ball(c, tol=0)
    with pytest.raises(InputError, match="reference"):
        inscribed_ball(c, reference=[0, np.nan, 0])
    with pytest.raises(InputError, match="contacts"):
        inscribed_ball(np.zeros((4, 3)))
    with pytest.raises(InputError, match="method"):
        qm_bf(c, ObjectWrenchSpace.from_mesh(trimesh.creation.box([0.1, 0.1, 0.1])), method="exact")
