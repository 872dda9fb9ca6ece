"""Tests of handplanner.objects: the object library, loading, repair and queries.

Reference values are computed here independently of the implementation:
analytic volumes from the generation parameters in the metadata, inside
tests from generalised winding numbers, exact distances by brute force.
"""

from __future__ import annotations

import math
import shutil
import struct
import warnings

import numpy as np
import pytest
import trimesh

import handplanner
from handplanner.errors import InputError, MeshError
from handplanner.objects import GraspObject, MeshRepairWarning, library_objects, objects_dir

EXPECTED = {"cube", "champagne_glass", "screwdriver", "box", "bar", "sphere", "cylinder", "bottle",
            "mug", "bowl", "torus", "wine_glass"}
CONVEX = {"cube", "box", "bar", "sphere", "cylinder"}
LIBRARY = library_objects()

_cache: dict[str, GraspObject] = {}


def lib(name: str) -> GraspObject:
    if name not in _cache:
        _cache[name] = GraspObject.load(name)
    return _cache[name]


def winding_number(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Generalised winding number (Jacobson et al. 2013): ~1 inside, ~0 outside."""
    tri = mesh.triangles
    out = np.empty(len(points))
    for i, p in enumerate(points):
        a, b, c = (tri[:, k] - p for k in range(3))
        la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
        num = np.einsum("ij,ij->i", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("ij,ij->i", a, b) * lc + np.einsum("ij,ij->i", a, c) * lb
               + np.einsum("ij,ij->i", b, c) * la)
        out[i] = np.arctan2(num, den).sum() / (2.0 * np.pi)
    return out


def analytic_volume(shape: dict) -> float | None:
    kind = shape["kind"]
    if kind == "box":
        return float(np.prod(shape["extents"]))
    if kind == "sphere":
        return 4.0 / 3.0 * math.pi * shape["radius"] ** 3
    if kind == "cylinder":
        return math.pi * shape["radius"] ** 2 * shape["height"]
    if kind == "torus":
        return 2.0 * math.pi**2 * shape["major_radius"] * shape["minor_radius"] ** 2
    if kind == "revolve":
        # Pappus-Guldinus, integrated by the shoelace-like sum over the profile
        p = np.asarray(shape["profile"])
        total = 0.0
        for (r0, z0), (r1, z1) in zip(p, np.roll(p, -1, axis=0)):
            total += (z1 - z0) * (r0 * r0 + r0 * r1 + r1 * r1)
        return abs(total) * math.pi / 3.0
    return None


# ---------------------------------------------------------------------------
# library
# ---------------------------------------------------------------------------
def test_library_lists_all_objects():
    assert EXPECTED <= set(LIBRARY)
    assert len(LIBRARY) >= 12
    assert GraspObject.library() == LIBRARY
    total = sum(p.stat().st_size for p in objects_dir().iterdir() if p.is_file())
    assert total < 10e6


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_library_object_is_clean_solid(name):
    obj = lib(name)
    m = obj.mesh
    assert m.is_watertight and m.is_winding_consistent
    assert m.volume > 0
    assert m.body_count == 1
    assert obj.repairs == [] and not obj.approximate
    assert 0.04 <= obj.extents.max() <= 0.25
    assert len(m.faces) <= 6000
    meta = obj.metadata
    assert meta["name"] == name == obj.name
    assert "source" in meta and "mu" in meta and ("mass" in meta or "density" in meta)
    assert obj.mu == meta["mu"]
    if "mass" in meta:
        assert obj.mass == pytest.approx(meta["mass"])
    else:
        assert obj.mass == pytest.approx(meta["density"] * obj.volume)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_library_volume_matches_analytic(name):
    obj = lib(name)
    shape = obj.metadata["shape"]
    expected = analytic_volume(shape)
    if expected is None:  # the mug: cup (Pappus) plus a handle
        cup = analytic_volume({"kind": "revolve", "profile": shape["cup_profile"]})
        assert cup < obj.volume < cup * 1.5
        return
    assert obj.volume == pytest.approx(expected, rel=0.02)
    assert obj.metadata["volume"] == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_normals_point_outward(name):
    obj = lib(name)
    pts, nrm = obj.sample_surface(150, seed=3)
    np.testing.assert_allclose(np.linalg.norm(nrm, axis=1), 1.0, atol=1e-9)
    eps = 1e-4  # well below the thinnest wall (2 mm glass)
    assert np.all(winding_number(obj.mesh, pts + eps * nrm) < 0.5)
    assert np.all(winding_number(obj.mesh, pts - eps * nrm) > 0.5)
    if name in CONVEX:
        assert np.all(np.einsum("ij,ij->i", pts - obj.center_of_mass, nrm) > 0)
    # signed distances just off the surface have the right sign
    _, _, sd_out = obj.closest_points(pts + eps * nrm)
    _, _, sd_in = obj.closest_points(pts - eps * nrm)
    assert np.all(sd_out > 0) and np.all(sd_in < 0)
    assert np.all(np.abs(sd_out) <= eps * (1 + 1e-6))


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_signed_distance_and_contains_match_winding(name):
    obj = lib(name)
    rng = np.random.default_rng(7)
    lo, hi = obj.bounds
    pts = rng.uniform(lo - 0.01, hi + 0.01, size=(300, 3))
    inside = winding_number(obj.mesh, pts) > 0.5
    closest, normals, sd = obj.closest_points(pts)
    np.testing.assert_array_equal(sd < 0, inside)
    np.testing.assert_array_equal(obj.contains(pts), inside)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(pts - closest, axis=1), np.abs(sd), atol=1e-12)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_closest_points_agree_with_trimesh(name):
    obj = lib(name)
    rng = np.random.default_rng(11)
    lo, hi = obj.bounds
    pts = rng.uniform(lo - 0.02, hi + 0.02, size=(60, 3))
    closest, _, sd = obj.closest_points(pts)
    _, d_ref, _ = trimesh.proximity.closest_point(obj.mesh, pts)
    # trimesh's candidate search is approximate at the 1e-5 m level; ours is
    # exact, so it can only be closer
    np.testing.assert_allclose(np.abs(sd), d_ref, atol=2e-5)
    assert np.all(np.abs(sd) <= d_ref + 1e-12)
    # exact brute force over every triangle for a few points
    tri = obj.mesh.triangles
    for p, d in zip(pts[:8], np.abs(sd[:8])):
        q = trimesh.triangles.closest_point(tri, np.repeat(p[None], len(tri), axis=0))
        assert d == pytest.approx(np.linalg.norm(q - p, axis=1).min(), abs=1e-12)
    # closest points lie on the surface
    _, _, sd_c = obj.closest_points(closest)
    assert np.abs(sd_c).max() < 1e-12


# ---------------------------------------------------------------------------
# mass properties
# ---------------------------------------------------------------------------
def test_cube_mass_properties():
    cube = lib("cube")
    a = cube.metadata["shape"]["extents"][0]
    # binary STL stores float32 corners: relative errors ~1e-7
    assert cube.volume == pytest.approx(a**3, rel=1e-6)
    assert cube.mass == pytest.approx(cube.metadata["density"] * a**3, rel=1e-6)
    np.testing.assert_allclose(cube.center_of_mass, 0.0, atol=1e-9)
    np.testing.assert_allclose(cube.inertia, np.eye(3) * cube.mass * a * a / 6.0, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(cube.principal_axes, np.eye(3))
    assert cube.longest_axis == pytest.approx(a)
    center, radius = cube.bounding_sphere
    np.testing.assert_allclose(center, 0.0, atol=1e-9)
    assert radius == pytest.approx(a * math.sqrt(3) / 2, rel=1e-6)


def test_principal_axes_and_longest_axis():
    bar = lib("bar")
    ex, ey, ez = bar.metadata["shape"]["extents"]
    m = bar.mass
    moments = sorted([m / 12 * (ey**2 + ez**2), m / 12 * (ex**2 + ez**2), m / 12 * (ex**2 + ey**2)])
    np.testing.assert_allclose(bar.principal_moments, moments, rtol=1e-6)
    axes = bar.principal_axes
    np.testing.assert_allclose(axes.T @ axes, np.eye(3), atol=1e-12)
    assert np.linalg.det(axes) == pytest.approx(1.0)
    assert abs(axes[2, 0]) == pytest.approx(1.0)  # smallest moment about the long z axis
    np.testing.assert_allclose(axes.T @ bar.inertia @ axes, np.diag(bar.principal_moments), atol=1e-12)
    assert bar.longest_axis == pytest.approx(ez)
    assert lib("box").longest_axis == pytest.approx(0.06)
    assert lib("screwdriver").longest_axis == pytest.approx(0.20, rel=1e-6)
    assert lib("sphere").longest_axis == pytest.approx(0.07, rel=1e-3)


def test_mass_density_mu_overrides():
    cube = GraspObject.load("cube", mass=0.5, mu=0.9)
    assert cube.mass == 0.5 and cube.mu == 0.9
    cube = GraspObject.load("cube", density=1000.0)
    assert cube.mass == pytest.approx(1000.0 * 0.06**3)
    plain = GraspObject.from_mesh(trimesh.creation.box(extents=[0.1, 0.1, 0.1]))
    assert plain.mass == pytest.approx(0.5) and plain.mu == 0.5 and plain.name == "object"
    with pytest.raises(InputError):
        GraspObject.load("cube", mass=1.0, density=1.0)
    with pytest.raises(InputError):
        GraspObject.load("cube", mass=-1.0)
    with pytest.raises(InputError):
        GraspObject.load("cube", mu=float("nan"))


# ---------------------------------------------------------------------------
# loading
# ---------------------------------------------------------------------------
def test_public_api_and_constructors():
    assert handplanner.GraspObject is GraspObject
    mug = handplanner.GraspObject.load("mug")
    assert isinstance(mug.mesh, trimesh.Trimesh) and mug.path.name == "mug.stl" and mug.scale == 1.0
    same = GraspObject(mug.mesh, name="m2", mass=0.3, mu=0.4)
    assert same.name == "m2" and same.mass == 0.3 and same.volume == pytest.approx(mug.volume)
    by_path = GraspObject.load(objects_dir() / "mug.stl")
    assert by_path.mass == mug.mass and by_path.name == "mug"
    assert "mug" in repr(mug)


@pytest.mark.parametrize("fmt", ["obj", "ply", "off", "glb", "stl"])
def test_formats_roundtrip(tmp_path, fmt):
    mug = lib("mug")
    path = tmp_path / f"my_mug.{fmt}"
    mug.mesh.export(path)
    obj = GraspObject.load(path, mu=0.3)
    assert obj.name == "my_mug" and obj.mu == 0.3 and obj.metadata == {}
    assert obj.is_watertight
    assert obj.volume == pytest.approx(mug.volume, rel=1e-6)
    assert obj.mass == pytest.approx(500.0 * mug.volume, rel=1e-6)  # default density


def test_ascii_stl(tmp_path):
    box = trimesh.creation.box(extents=[0.05, 0.04, 0.03])
    path = tmp_path / "ascii.stl"
    path.write_text(trimesh.exchange.stl.export_stl_ascii(box))
    assert GraspObject.load(path).volume == pytest.approx(box.volume, rel=1e-9)


def test_scene_is_merged(tmp_path):
    a = trimesh.creation.box(extents=[0.05, 0.05, 0.05])
    b = trimesh.creation.icosphere(radius=0.02)
    b.apply_translation([0.1, 0, 0])
    path = tmp_path / "scene.glb"
    trimesh.Scene([a, b]).export(path)
    obj = GraspObject.load(path)
    assert len(obj.mesh.faces) == len(a.faces) + len(b.faces)
    assert obj.volume == pytest.approx(a.volume + b.volume, rel=1e-6)  # GLB stores float32


def test_env_var_overrides_library(tmp_path, monkeypatch):
    shutil.copy(objects_dir() / "cube.stl", tmp_path / "brick.stl")
    (tmp_path / "brick.toml").write_text('name = "brick"\nmass = 2.0\nmu = 0.8\n')
    monkeypatch.setenv("HANDPLANNER_OBJECTS", str(tmp_path))
    assert library_objects() == ["brick"]
    brick = GraspObject.load("brick")
    assert brick.mass == 2.0 and brick.mu == 0.8
    with pytest.raises(MeshError, match="no library object"):
        GraspObject.load("mug")


def test_millimetres_refused_with_hint_and_scale_works(tmp_path):
    mm = lib("mug").mesh.copy()
    mm.apply_scale(1000.0)
    path = tmp_path / "mug_mm.stl"
    mm.export(path)
    with pytest.raises(MeshError, match=r"mug_mm\.stl.*scale=0\.001"):
        GraspObject.load(path)
    obj = GraspObject.load(path, scale=0.001)
    assert obj.scale == 0.001
    assert obj.volume == pytest.approx(lib("mug").volume, rel=1e-6)


def test_tiny_mesh_refused(tmp_path):
    path = tmp_path / "grain.stl"
    trimesh.creation.box(extents=[0.002] * 3).export(path)
    with pytest.raises(MeshError, match=r"grain\.stl.*smaller than 5 mm"):
        GraspObject.load(path)


# ---------------------------------------------------------------------------
# bad files: clear MeshError or a documented repair, never a crash
# ---------------------------------------------------------------------------
def test_missing_file_and_unknown_format(tmp_path):
    with pytest.raises(MeshError, match="not found"):
        GraspObject.load(tmp_path / "nothing.stl")
    with pytest.raises(MeshError, match="no such file and no library object"):
        GraspObject.load("no_such_object")
    bad = tmp_path / "mesh.xyz"
    bad.write_text("1 2 3\n")
    with pytest.raises(MeshError, match=r"mesh\.xyz.*unknown mesh format"):
        GraspObject.load(bad)


def test_truncated_stl(tmp_path):
    data = (objects_dir() / "cube.stl").read_bytes()
    path = tmp_path / "truncated.stl"
    path.write_bytes(data[: len(data) // 2 + 7])
    with pytest.raises(MeshError, match=r"truncated\.stl: truncated binary STL"):
        GraspObject.load(path)
    # a binary STL whose 80-byte header starts with "solid" (some CAD exporters)
    ok = tmp_path / "cad.stl"
    ok.write_bytes(b"solid part exported by CAD".ljust(80, b" ") + data[80:])
    assert GraspObject.load(ok).volume == pytest.approx(lib("cube").volume)


def test_empty_and_comment_only_obj(tmp_path):
    empty = tmp_path / "empty.obj"
    empty.write_text("")
    with pytest.raises(MeshError, match=r"empty\.obj.*empty"):
        GraspObject.load(empty)
    comments = tmp_path / "comments.obj"
    comments.write_text("# exported by nothing\n# no vertices\n")
    with pytest.raises(MeshError, match=r"comments\.obj: no triangles could be read"):
        GraspObject.load(comments)


def test_text_file_named_stl(tmp_path):
    path = tmp_path / "notes.stl"
    path.write_text("These are my notes, not a mesh.\nLine two.\n" * 10)
    with pytest.raises(MeshError, match=r"notes\.stl: not an STL file"):
        GraspObject.load(path)
    binary_garbage = tmp_path / "garbage.stl"
    binary_garbage.write_bytes(b"\x00" * 80 + struct.pack("<I", 1000) + b"\x01" * 100)
    with pytest.raises(MeshError, match=r"garbage\.stl: truncated binary STL"):
        GraspObject.load(binary_garbage)


def test_nan_vertices(tmp_path):
    path = tmp_path / "nan.obj"
    path.write_text("v 0 0 0\nv 0.05 0 0\nv 0 nan 0\nv 0 0 0.05\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    with pytest.raises(MeshError, match=r"nan\.obj.*NaN"):
        GraspObject.load(path)
    mesh = trimesh.creation.box(extents=[0.05] * 3)
    v = mesh.vertices.copy()
    v[0, 0] = np.inf
    with pytest.raises(MeshError, match="NaN or infinite"):
        GraspObject.from_mesh(trimesh.Trimesh(v, mesh.faces, process=False))


def test_box_with_missing_face_is_repaired(tmp_path):
    box = trimesh.creation.box(extents=[0.05, 0.04, 0.03])
    scan = trimesh.Trimesh(box.vertices, box.faces[2:], process=False)  # one side removed
    path = tmp_path / "scan.ply"
    scan.export(path)
    obj = GraspObject.load(path)
    assert obj.is_watertight and not obj.approximate
    assert any("filled holes" in r for r in obj.repairs)
    assert obj.volume == pytest.approx(box.volume, rel=1e-6)  # PLY stores float32


def test_unfillable_hole_uses_convex_hull(tmp_path):
    cyl = trimesh.creation.cylinder(radius=0.03, height=0.1, sections=32)
    # drop the top cap: a 32-gon hole that fill_holes cannot close
    top = cyl.triangles_center[:, 2] > 0.05 - 1e-9
    open_cyl = trimesh.Trimesh(cyl.vertices, cyl.faces[~top], process=False)
    path = tmp_path / "open_scan.stl"
    open_cyl.export(path)
    with pytest.warns(MeshRepairWarning, match=r"open_scan\.stl.*not watertight"):
        obj = GraspObject.load(path)
    assert obj.approximate and any("convex hull" in r for r in obj.repairs)
    assert obj.volume == pytest.approx(cyl.volume, rel=1e-6)
    np.testing.assert_allclose(obj.center_of_mass, cyl.center_mass, atol=1e-9)
    inside = obj.contains(np.array([[0, 0, 0], [0, 0, 0.049], [0, 0, 0.06], [0.04, 0, 0]]))
    np.testing.assert_array_equal(inside, [True, True, False, False])
    _, _, sd = obj.closest_points(np.array([[0, 0, 0.0], [0, 0, 0.06]]))
    # distances to the open surface itself (32-gon: apothem 3 cm cos(pi/32)),
    # the sign from the hull
    apothem = 0.03 * math.cos(math.pi / 32)
    np.testing.assert_allclose(sd, [-apothem, math.hypot(apothem, 0.01)], rtol=1e-6)


def test_flat_mesh_refused(tmp_path):
    plane = trimesh.Trimesh([[0, 0, 0], [0.05, 0, 0], [0.05, 0.05, 0], [0, 0.05, 0]],
                            [[0, 1, 2], [0, 2, 3]], process=False)
    path = tmp_path / "flat.obj"
    plane.export(path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # refused before any repair warning
        with pytest.raises(MeshError, match=r"flat\.obj.*zero volume"):
            GraspObject.load(path)


def test_inverted_normals_repaired(tmp_path):
    box = trimesh.creation.box(extents=[0.05, 0.04, 0.03])
    inverted = trimesh.Trimesh(box.vertices, box.faces[:, ::-1], process=False)
    assert inverted.volume < 0
    path = tmp_path / "inside_out.off"
    inverted.export(path)
    obj = GraspObject.load(path)
    assert any("inverted" in r for r in obj.repairs)
    assert obj.volume == pytest.approx(box.volume)
    assert obj.contains(np.zeros((1, 3)))[0]
    _, n, _ = obj.closest_points(np.array([[0.0, 0.0, 0.1]]))
    np.testing.assert_allclose(n[0], [0, 0, 1], atol=1e-12)


def test_inconsistent_winding_repaired():
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.04)
    faces = sphere.faces.copy()
    faces[::3] = faces[::3, ::-1]
    obj = GraspObject.from_mesh(trimesh.Trimesh(sphere.vertices, faces, process=False), name="bad")
    assert obj.mesh.is_winding_consistent and obj.volume > 0
    assert any("winding" in r for r in obj.repairs)
    assert obj.volume == pytest.approx(sphere.volume)


def test_duplicate_and_degenerate_faces_removed():
    box = trimesh.creation.box(extents=[0.05] * 3)
    faces = np.vstack([box.faces, box.faces[:2], [[0, 0, 1]]])
    obj = GraspObject.from_mesh(trimesh.Trimesh(box.vertices, faces, process=False))
    assert len(obj.mesh.faces) == 12 and obj.is_watertight
    assert any("duplicate" in r for r in obj.repairs) and any("degenerate" in r for r in obj.repairs)


def test_non_mesh_input():
    with pytest.raises(MeshError, match="empty"):
        GraspObject.from_mesh(trimesh.Trimesh())
    with pytest.raises(MeshError, match="expected a trimesh.Trimesh"):
        GraspObject(np.zeros((3, 3)))  # type: ignore[arg-type]


# ---------------------------------------------------------------------------
# queries
# ---------------------------------------------------------------------------
def test_closest_points_on_cube_exact():
    cube = lib("cube")
    h = 0.03
    pts = np.array([[0.0, 0.0, 0.1], [0.0, 0.0, 0.01], [0.05, 0.05, 0.0], [0.05, 0.05, 0.05],
                    [0.0, -0.02, 0.0]])
    closest, normals, sd, faces = cube.closest_points(pts, return_faces=True)
    np.testing.assert_allclose(closest, [[0, 0, h], [0, 0, h], [h, h, 0], [h, h, h], [0, -h, 0]],
                               atol=1e-15)
    np.testing.assert_allclose(sd, [0.1 - h, -(h - 0.01), math.sqrt(2) * 0.02, math.sqrt(3) * 0.02,
                                    -(h - 0.02)], atol=1e-15)
    np.testing.assert_allclose(normals[0], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(normals[2], [1 / math.sqrt(2), 1 / math.sqrt(2), 0], atol=1e-12)
    np.testing.assert_allclose(normals[3], np.ones(3) / math.sqrt(3), atol=1e-12)
    assert faces.dtype.kind == "i" and faces.shape == (5,)
    np.testing.assert_allclose(cube.signed_distance(pts), sd)
    # a single point is accepted as (3,)
    assert cube.closest_points([0.0, 0.0, 0.1])[2].shape == (1,)


def test_ray_cast():
    cube = lib("cube")
    origins = np.array([[0.0, 0.0, 0.2], [0.1, 0.0, 0.0], [0.0, 0.0, 0.0], [0.2, 0.2, 0.2]])
    dirs = np.array([[0.0, 0.0, -1.0], [-2.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    hit, dist, pts, nrm = cube.ray_cast(origins, dirs)
    np.testing.assert_array_equal(hit, [True, True, True, False])
    np.testing.assert_allclose(dist[:3], [0.17, 0.07, 0.03], atol=1e-12)
    np.testing.assert_allclose(pts[:3], [[0, 0, 0.03], [0.03, 0, 0], [0, 0.03, 0]], atol=1e-12)
    np.testing.assert_allclose(nrm[:3], [[0, 0, 1], [1, 0, 0], [0, 1, 0]], atol=1e-12)
    assert np.isinf(dist[3]) and np.isnan(pts[3]).all() and np.isnan(nrm[3]).all()
    # one direction for all rays; agreement with trimesh on a non-convex object
    mug = lib("mug")
    rng = np.random.default_rng(5)
    o = rng.uniform(-0.15, 0.15, size=(200, 3)) + mug.center_of_mass
    d = rng.normal(size=(200, 3))
    hit, dist, pts, _ = mug.ray_cast(o, d)
    d_unit = d / np.linalg.norm(d, axis=1, keepdims=True)
    locs, ray_idx, _ = mug.mesh.ray.intersects_location(o, d_unit, multiple_hits=True)
    ref = np.full(200, np.inf)
    np.minimum.at(ref, ray_idx, np.einsum("ij,ij->i", locs - o[ray_idx], d_unit[ray_idx]))
    agree = np.isclose(dist, ref, atol=1e-9) | (np.isinf(dist) & np.isinf(ref))
    assert agree.mean() > 0.98  # allows a ray grazing an edge
    hit1, *_ = cube.ray_cast(np.array([[0.0, 0, 0.1], [0.2, 0, 0.1]]), [0.0, 0.0, -1.0])
    np.testing.assert_array_equal(hit1, [True, False])


def test_sample_surface_deterministic_and_area_weighted():
    bar = lib("bar")
    p1, n1 = bar.sample_surface(4000, seed=42)
    p2, n2 = bar.sample_surface(4000, seed=42)
    np.testing.assert_array_equal(p1, p2)
    np.testing.assert_array_equal(n1, n2)
    p3, _ = bar.sample_surface(4000, seed=np.random.default_rng(42))
    np.testing.assert_array_equal(p1, p3)
    assert not np.array_equal(p1, bar.sample_surface(4000, seed=1)[0])
    assert p1.shape == n1.shape == (4000, 3)
    # on the surface, and area weighted: the two 4x3 ends hold 24/792 of the area
    assert np.abs(bar.signed_distance(p1)).max() < 1e-12
    ends = np.mean(np.abs(n1[:, 2]) > 0.5)
    ex, ey, ez = bar.metadata["shape"]["extents"]
    frac = 2 * ex * ey / (2 * (ex * ey + ex * ez + ey * ez))
    assert ends == pytest.approx(frac, abs=0.015)
    assert bar.sample_surface(0)[0].shape == (0, 3)


def test_query_input_validation():
    cube = lib("cube")
    with pytest.raises(InputError):
        cube.closest_points(np.zeros((4, 2)))
    with pytest.raises(InputError):
        cube.contains(np.array([[np.nan, 0, 0]]))
    with pytest.raises(InputError):
        cube.ray_cast(np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(InputError):
        cube.ray_cast(np.zeros((2, 3)), np.ones((3, 3)))
    with pytest.raises(InputError):
        cube.sample_surface(-1)


def test_coal_geometry():
    import coal

    cube = lib("cube")
    bvh = cube.collision_geometry
    assert isinstance(bvh, coal.BVHModelOBBRSS)
    assert bvh.num_tris == len(cube.mesh.faces)
    hull = cube.convex_hull_geometry
    assert isinstance(hull, coal.ConvexBase)
    sphere = coal.Sphere(0.01)
    for geom in (bvh, hull):
        tf = coal.Transform3s()
        tf.setTranslation(np.array([0.0, 0.0, 0.1]))
        res = coal.DistanceResult()
        d = coal.distance(sphere, tf, geom, coal.Transform3s(), coal.DistanceRequest(), res)
        assert d == pytest.approx(0.1 - 0.03 - 0.01, abs=1e-9)
    # documented pitfall: a point deep inside reads as apart from the BVH
    tf = coal.Transform3s()
    res = coal.DistanceResult()
    d = coal.distance(coal.Sphere(0.001), tf, bvh, coal.Transform3s(), coal.DistanceRequest(), res)
    assert d > 0 and cube.contains(np.zeros((1, 3)))[0]


# ------------------------------------------------------------ overlapping shells
def _shells(kind: str) -> list[trimesh.Trimesh]:
    """Closed convex shells that overlap: two boxes (one sticking out of the
    other) or three spheres in a triangle, 7-15 cm across overall."""
    if kind == "boxes":
        a = trimesh.creation.box(extents=[0.12, 0.08, 0.08])
        b = trimesh.creation.box(extents=[0.05, 0.05, 0.05])
        b.apply_translation([0.06, 0.0, 0.0])  # x in [0.035, 0.085]: half inside a
        return [a, b]
    out = []
    for c in ([0.0, 0.0, 0.0], [0.03, 0.0, 0.0], [0.015, 0.026, 0.0]):
        s = trimesh.creation.icosphere(subdivisions=3, radius=0.022)
        s.apply_translation(c)
        out.append(s)
    return out


def _shell_counts(shells, pts):
    """How many of the (convex) shells hold each point strictly: inside every
    face plane."""
    return np.sum([np.all(pts @ s.face_normals.T < np.einsum("ij,ij->i", s.face_normals, s.triangles[:, 0]) - 1e-12,
                          axis=1) for s in shells], axis=0)


@pytest.mark.parametrize("kind", ["boxes", "spheres"])
def test_overlapping_shells_inside_test_matches_winding(kind):
    """A mesh of overlapping closed shells: the sign of the signed distance and
    contains() match the generalised winding number of the file's mesh for
    points in the overlap, in one shell only and outside; the closest point
    is on the outer surface (inside no shell, on one of them) and no farther
    than any sample of that surface."""
    from scipy.spatial import cKDTree

    shells = _shells(kind)
    raw = trimesh.util.concatenate(shells)
    obj = GraspObject.from_mesh(raw, name=kind)
    assert any(f"merged {len(shells)} overlapping shells" in r for r in obj.repairs)
    assert obj.is_watertight and not obj.approximate
    rng = np.random.default_rng(3)
    lo, hi = raw.bounds
    pts = rng.uniform(lo - 0.01, hi + 0.01, size=(10000, 3))
    count = _shell_counts(shells, pts)
    # up to 150 points of each class: in two or more shells, in one, outside
    pick = np.concatenate([np.flatnonzero(count >= 2)[:150], np.flatnonzero(count == 1)[:150],
                           np.flatnonzero(count == 0)[:150]])
    pts, count = pts[pick], count[pick]
    assert (count >= 2).sum() >= 100 and (count == 1).sum() >= 100 and (count == 0).sum() >= 100
    w = winding_number(raw, pts)
    np.testing.assert_allclose(w, count, atol=1e-6)  # winding number = number of shells around
    closest, normals, sd = obj.closest_points(pts)
    np.testing.assert_array_equal(sd < 0, w > 0.5)
    np.testing.assert_array_equal(obj.contains(pts), w > 0.5)
    # the closest point lies on the outer surface: on some shell, inside none
    per_shell = np.array([trimesh.proximity.signed_distance(s, closest) for s in shells])  # > 0 inside
    assert np.all(per_shell.max(axis=0) <= 1e-9)
    assert np.all(np.abs(per_shell).min(axis=0) <= 1e-9)
    # and it is the nearest: no sample of the outer surface is nearer
    outer = []
    for i, s in enumerate(shells):
        sample = s.sample(20000, seed=i)
        others = [t for j, t in enumerate(shells) if j != i]
        outer.append(sample[_shell_counts(others, sample) == 0])
    outer = np.concatenate(outer)
    d_ref, _ = cKDTree(outer).query(pts)
    assert np.all(np.abs(sd) <= d_ref + 1e-12)


def test_overlapping_boxes_mass_properties():
    """Volume and centre of mass of two overlapping boxes are those of their
    union (analytic), not of the shells counted twice in the overlap."""
    a, b = _shells("boxes")
    obj = GraspObject.from_mesh(trimesh.util.concatenate([a, b]), density=1000.0)
    overlap = 0.025 * 0.05 * 0.05  # x in [0.035, 0.06]
    volume = a.volume + b.volume - overlap
    assert obj.volume == pytest.approx(volume, rel=1e-9)
    assert obj.mass == pytest.approx(1000.0 * volume, rel=1e-9)
    com_x = (b.volume * 0.06 - overlap * 0.0475) / volume  # a at x = 0, minus the overlap once
    np.testing.assert_allclose(obj.center_of_mass, [com_x, 0.0, 0.0], atol=1e-12)


def test_disjoint_shells_kept_as_they_are():
    """Shells that do not overlap are not rewritten; a cavity shell (wound
    inward) stays a cavity."""
    a = trimesh.creation.box(extents=[0.04] * 3)
    b = trimesh.creation.icosphere(subdivisions=2, radius=0.02)
    b.apply_translation([0.08, 0, 0])
    obj = GraspObject.from_mesh(trimesh.util.concatenate([a, b]))
    assert not any("shells" in r for r in obj.repairs)
    assert len(obj.mesh.faces) == len(a.faces) + len(b.faces)
    outer = trimesh.creation.box(extents=[0.06] * 3)
    inner = trimesh.creation.box(extents=[0.03] * 3)
    hollow = trimesh.Trimesh(np.vstack([outer.vertices, inner.vertices]),
                             np.vstack([outer.faces, inner.faces[:, ::-1] + len(outer.vertices)]), process=False)
    obj = GraspObject.from_mesh(hollow)
    assert not any("shells" in r for r in obj.repairs)
    assert obj.volume == pytest.approx(0.06 ** 3 - 0.03 ** 3, rel=1e-12)
    np.testing.assert_array_equal(obj.contains(np.array([[0.0, 0, 0], [0.022, 0, 0], [0.04, 0, 0]])),
                                  [False, True, False])
