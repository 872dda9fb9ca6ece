"""Tests of handplanner.generated: seeded irregular objects and scan-like meshes.

Independent checks: topology with trimesh (watertight, one body by face
connectivity), the primitives recorded in the metadata against the mesh by
analytic signed distances written here, and the scan noise by trimesh's
closest-point distances to the original surface.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from handplanner.errors import InputError
from handplanner.generated import MIN_FEATURE, irregular, irregular_set, scan_like
from handplanner.objects import DEFAULT_DENSITY, GraspObject

SEEDS = range(10)
_cache: dict[int, GraspObject] = {}


def obj(seed: int) -> GraspObject:
    if seed not in _cache:
        _cache[seed] = irregular(seed)
    return _cache[seed]


def primitive_sdf(p: dict, points: np.ndarray) -> np.ndarray:
    """Analytic signed distance (m, negative inside) of one recorded primitive."""
    rot, centre, dims = np.asarray(p["rotation"]), np.asarray(p["centre"]), np.asarray(p["dims"])
    q = (points - centre) @ rot  # primitive frame
    kind = p["kind"]
    if kind == "sphere":
        return np.linalg.norm(q, axis=1) - dims[0] / 2
    if kind == "box":
        d = np.abs(q) - dims / 2
        return np.linalg.norm(np.maximum(d, 0), axis=1) + np.minimum(d.max(axis=1), 0)
    if kind == "cylinder":
        d = np.column_stack([np.linalg.norm(q[:, :2], axis=1) - dims[0] / 2, np.abs(q[:, 2]) - dims[1] / 2])
        return np.linalg.norm(np.maximum(d, 0), axis=1) + np.minimum(d.max(axis=1), 0)
    assert kind == "capsule"
    half = (dims[1] - dims[0]) / 2
    z = np.clip(q[:, 2], -half, half)
    return np.linalg.norm(q - np.column_stack([0 * z, 0 * z, z]), axis=1) - dims[0] / 2


# ---------------------------------------------------------------------------
# irregular
# ---------------------------------------------------------------------------
def test_same_seed_same_mesh_and_different_seeds_differ():
    a, b = irregular(7), irregular(7)
    assert a.name == "irregular-0007"
    np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
    np.testing.assert_array_equal(a.mesh.faces, b.mesh.faces)
    c = irregular(8)
    assert a.mesh.vertices.shape != c.mesh.vertices.shape or not np.array_equal(a.mesh.vertices, c.mesh.vertices)
    assert a.metadata["generator"]["size"] != c.metadata["generator"]["size"]


@pytest.mark.parametrize("seed", SEEDS)
def test_watertight_single_solid_body(seed):
    o = obj(seed)
    m = o.mesh
    assert m.is_watertight and m.is_winding_consistent and m.is_volume
    assert len(m.split(only_watertight=False)) == 1  # one body, no enclosed voids
    assert o.volume > 0 and not o.approximate and o.repairs == []
    assert len(m.faces) <= 5000
    assert m.euler_number % 2 == 0 and m.euler_number <= 2  # closed orientable surface, genus >= 0


@pytest.mark.parametrize("seed", SEEDS)
def test_size_and_primitive_bounds(seed):
    o = obj(seed)
    g = o.metadata["generator"]
    assert 0.05 <= g["size"] <= 0.12
    assert abs(o.extents.max() - g["size"]) <= 1e-9
    assert 2 <= g["n_primitives"] <= 8 and len(g["primitives"]) == g["n_primitives"]
    smallest = min(min(p["dims"]) for p in g["primitives"])
    assert smallest >= MIN_FEATURE
    assert np.allclose(o.bounds.sum(axis=0), 0.0, atol=1e-12)  # centred on the bounding box


@pytest.mark.parametrize("seed", SEEDS[:5])
def test_metadata_describes_the_mesh(seed):
    """Surface points lie on the union of the recorded primitives (analytic SDF
    min ~ 0, within facet and clean-up errors), so the recorded dimensions,
    hence the min-feature bound, are those of the mesh."""
    o = obj(seed)
    pts, _ = o.sample_surface(2000, seed=1)
    sdf = np.min([primitive_sdf(p, pts) for p in o.metadata["generator"]["primitives"]], axis=0)
    assert np.abs(sdf).max() < 1.5e-3  # 24-segment facets of radii <= 6 cm: < 0.6 mm sagitta
    assert np.median(np.abs(sdf)) < 3e-4
    # blobs hold their centre inside the body (spikes may stick out from theirs)
    assert o.contains(np.array([p["centre"] for p in o.metadata["generator"]["primitives"]
                                if p["role"] != "spike"])).all()


def test_number_of_primitives_is_uniform_in_the_range():
    seen = {irregular(s, n_primitives=(1, 3)).metadata["generator"]["n_primitives"] for s in range(30)}
    assert seen == {1, 2, 3}
    assert irregular(3, n_primitives=(4, 4)).metadata["generator"]["n_primitives"] == 4


def test_custom_size_range_and_min_feature():
    for s in range(4):
        o = irregular(s, size=(0.03, 0.035), n_primitives=(5, 6))
        g = o.metadata["generator"]
        assert 0.03 <= o.extents.max() <= 0.035 and abs(o.extents.max() - g["size"]) <= 1e-9
        assert min(min(p["dims"]) for p in g["primitives"]) >= MIN_FEATURE
        assert len(o.mesh.split(only_watertight=False)) == 1
    o = irregular(1, min_feature=0.015, size=(0.1, 0.1))
    assert min(min(p["dims"]) for p in o.metadata["generator"]["primitives"]) >= 0.015


def test_mass_density_mu_name():
    o = obj(1)
    assert o.mass == pytest.approx(DEFAULT_DENSITY * o.volume)
    heavy = irregular(1, mass=0.3, mu=0.8, name="thing")
    assert heavy.mass == 0.3 and heavy.mu == 0.8 and heavy.name == "thing"
    assert irregular(1, density=1000.0).mass == pytest.approx(1000.0 * o.volume)


@pytest.mark.parametrize("kw, match", [
    ({"size": (0.1, 0.05)}, "size.*larger than max"),
    ({"size": (-0.05, 0.1)}, "size min"),
    ({"size": (0.05, float("nan"))}, "size max"),
    ({"size": (0.01, 0.02)}, "size.*min_feature"),
    ({"size": (0.05, 2.0)}, "size.*above"),
    ({"size": 0.05}, "size must be a pair"),
    ({"n_primitives": (0, 3)}, "n_primitives"),
    ({"n_primitives": (4, 3)}, "n_primitives"),
    ({"n_primitives": (2, 100)}, "n_primitives"),
    ({"n_primitives": (2.5, 3)}, "n_primitives.*ints"),
    ({"min_feature": 0.0}, "min_feature"),
])
def test_bad_parameters_raise_clear_errors(kw, match):
    with pytest.raises(InputError, match=match):
        irregular(0, **kw)


@pytest.mark.parametrize("seed", [-1, 1.5, True, "3"])
def test_bad_seed(seed):
    with pytest.raises(InputError, match="seed"):
        irregular(seed)


# ---------------------------------------------------------------------------
# irregular_set
# ---------------------------------------------------------------------------
def test_irregular_set_seeds_and_names():
    objs = irregular_set(4, seed=3, n_primitives=(2, 3))
    assert [o.name for o in objs] == ["irregular-3000", "irregular-3001", "irregular-3002", "irregular-3003"]
    assert [o.metadata["generator"]["seed"] for o in objs] == [3000, 3001, 3002, 3003]
    np.testing.assert_array_equal(objs[2].mesh.vertices, irregular(3002, n_primitives=(2, 3)).mesh.vertices)
    assert irregular_set(0) == []
    with pytest.raises(InputError, match="name"):
        irregular_set(2, name="x")
    with pytest.raises(InputError, match="n must be"):
        irregular_set(-1)


# ---------------------------------------------------------------------------
# scan_like
# ---------------------------------------------------------------------------
def _check_scan(src: GraspObject, scan: GraspObject, faces: int) -> None:
    assert scan.name == f"{src.name}-scan"
    assert scan.is_watertight and scan.mesh.is_winding_consistent and scan.repairs == []
    assert len(scan.mesh.split(only_watertight=False)) == 1
    assert faces // 2 <= len(scan.mesh.faces) <= faces
    assert scan.mass == src.mass and scan.mu == src.mu
    assert scan.volume == pytest.approx(src.volume, rel=0.05)


def test_scan_like_sphere_noise_level():
    src = GraspObject.load("sphere")  # 5120 faces: decimated
    sigma = 0.0005
    scan = scan_like(src, 3, noise=sigma, faces=2000)
    _check_scan(src, scan, 2000)
    _, dist, _ = trimesh.proximity.closest_point(src.mesh, scan.mesh.vertices)
    expected = sigma * math.sqrt(2.0 / math.pi)
    assert 0.85 * expected < dist.mean() < 1.15 * expected
    # without noise, only the decimation error (its tolerance, well below sigma)
    clean = scan_like(src, 3, noise=0.0, faces=2000)
    _, d0, _ = trimesh.proximity.closest_point(src.mesh, clean.mesh.vertices)
    assert d0.max() <= 2 * clean.metadata["scan"]["remesh"]["simplify_tolerance"] < sigma
    # same connectivity; the noise folds no triangle over
    np.testing.assert_array_equal(clean.mesh.faces, scan.mesh.faces)
    assert (np.einsum("ij,ij->i", clean.mesh.face_normals, scan.mesh.face_normals) > 0).all()


@pytest.mark.parametrize("seed", [0, 3])
def test_scan_like_irregular(seed):
    src = obj(seed)
    scan = scan_like(src, 11)
    _check_scan(src, scan, 2000)
    _, dist, _ = trimesh.proximity.closest_point(src.mesh, scan.mesh.vertices)
    expected = 0.0005 * math.sqrt(2.0 / math.pi)
    # edges and seams (distance < offset there) and damped sliver corners: generous
    assert 0.5 * expected < dist.mean() < 1.2 * expected
    assert scan.metadata["scan"]["damped_vertices"] < 0.3 * len(scan.mesh.vertices)
    clean = scan_like(src, 11, noise=0.0)
    np.testing.assert_array_equal(clean.mesh.faces, scan.mesh.faces)
    assert (np.einsum("ij,ij->i", clean.mesh.face_normals, scan.mesh.face_normals) > 0).all()


def test_scan_like_is_seeded_and_refines_coarse_meshes():
    src = GraspObject.load("cylinder")  # 256 faces: refined up to ~2000
    a, b, c = scan_like(src, 1), scan_like(src, 1), scan_like(src, 2)
    np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
    assert not np.array_equal(a.mesh.vertices, c.mesh.vertices)
    _check_scan(src, a, 2000)
    assert "refine_length" in a.metadata["scan"]["remesh"]
    kept = scan_like(src, 1, faces=None)
    assert len(kept.mesh.faces) == len(src.mesh.faces)


@pytest.mark.parametrize("kw, match", [
    ({"noise": -1e-3}, "noise"),
    ({"noise": 0.05}, "noise.*2 %"),
    ({"faces": 10}, "faces"),
    ({"faces": 2.5}, "faces"),
    ({"seed": -2}, "seed"),
])
def test_scan_like_bad_parameters(kw, match):
    args = {"seed": 0, **kw}
    with pytest.raises(InputError, match=match):
        scan_like(obj(0), args.pop("seed"), **args)
    with pytest.raises(InputError, match="GraspObject"):
        scan_like(obj(0).mesh, 0)
