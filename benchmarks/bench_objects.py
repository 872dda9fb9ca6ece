#!/usr/bin/env python3
"""Benchmark of GraspObject loading and surface queries (prints a table).

    python benchmarks/bench_objects.py [--quick]

Targets (issue 4, one core): closest point + normal + signed distance for
1,000 points on a 10k-face mesh <= 5 ms; loading and preparing a 100k-face
mesh <= 1 s. Reference rows time trimesh's rtree-based proximity and a
Python loop of coal point distances on the same data. The last rows time
the union of overlapping shells that loading makes (issue 12).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable

import numpy as np
import trimesh

from handplanner.objects import GraspObject


def best_of(fn: Callable[[], object], repeat: int) -> float:
    """Best wall time of ``repeat`` calls, seconds (best = least disturbed by other load)."""
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def torus(faces: int) -> trimesh.Trimesh:
    minor = 32 if faces < 50_000 else 100
    major = max(8, faces // (2 * minor))
    return trimesh.creation.torus(0.05, 0.015, major_sections=major, minor_sections=minor)


def query_points(obj: GraspObject, n: int, near: bool, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    if near:  # contact search: within +-5 mm of the surface
        p, nrm = obj.sample_surface(n, seed=rng)
        return p + nrm * rng.uniform(-0.005, 0.005, size=(n, 1))
    lo, hi = obj.bounds
    pad = 0.2 * (hi - lo)
    return rng.uniform(lo - pad, hi + pad, size=(n, 3))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="fewer repetitions, skip slow references")
    args = ap.parse_args()
    repeat = 3 if args.quick else 10
    rows: list[tuple[str, str, float, str]] = []

    # JIT compile (cached on disk by numba after the first run)
    t = time.perf_counter()
    warm = GraspObject.from_mesh(trimesh.creation.box(extents=[0.05] * 3)).prepare()
    warm.closest_points(np.zeros((2, 3)))
    warm.ray_cast(np.zeros((2, 3)), np.array([1.0, 0.0, 0.0]))
    rows.append(("numba kernels: import/compile (first use in process)", "-", time.perf_counter() - t, ""))

    obj = GraspObject.from_mesh(torus(10_000), name="torus10k").prepare()
    nf = len(obj.mesh.faces)
    for near in (False, True):
        pts = query_points(obj, 1000, near)
        label = "near surface" if near else "uniform in box"
        dt = best_of(lambda: obj.closest_points(pts), repeat)
        rows.append((f"closest_points 1000 pts ({label})", f"{nf}", dt, "<= 5 ms"))
    pts = query_points(obj, 1000, False)
    rows.append(("contains 1000 pts", f"{nf}", best_of(lambda: obj.contains(pts), repeat), ""))
    dirs = np.random.default_rng(1).normal(size=(1000, 3))
    rows.append(("ray_cast 1000 rays", f"{nf}", best_of(lambda: obj.ray_cast(pts, dirs), repeat), ""))
    rows.append(("sample_surface 10000", f"{nf}", best_of(lambda: obj.sample_surface(10_000), repeat), ""))

    if not args.quick:
        pts_r = pts[:200]
        dt = best_of(lambda: trimesh.proximity.closest_point(obj.mesh, pts_r), 1) * 5
        rows.append(("  ref: trimesh.proximity.closest_point (x5 of 200)", f"{nf}", dt, ""))
        import coal

        geom = obj.collision_geometry
        sphere = coal.Sphere(0.0)
        req, res = coal.DistanceRequest(), coal.DistanceResult()
        eye = coal.Transform3s()

        def coal_loop() -> None:
            for p in pts:
                res.clear()
                tf = coal.Transform3s()
                tf.setTranslation(p)
                coal.distance(sphere, tf, geom, eye, req, res)

        rows.append(("  ref: coal.distance point loop, no normal/sign", f"{nf}", best_of(coal_loop, 3), ""))

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "torus100k.stl"
        torus(100_000).export(path)

        def load() -> GraspObject:
            o = GraspObject.load(path).prepare()
            o.mass, o.center_of_mass, o.inertia, o.longest_axis  # noqa: B018
            return o

        big = load()
        nf_big = len(big.mesh.faces)
        rows.append(("load + prepare (BVH, normals) + mass props, STL", f"{nf_big}",
                     best_of(load, 3 if not args.quick else 1), "<= 1 s"))
        rows.append(("  of which trimesh.load (STL parse)", f"{nf_big}",
                     best_of(lambda: trimesh.load(path, process=False), 3), ""))
        rows.append(("  collision_geometry (coal BVHModelOBBRSS)", f"{nf_big}",
                     best_of(lambda: GraspObject.collision_geometry.func(big), 3), ""))
        pts = query_points(big, 1000, True)
        rows.append(("closest_points 1000 pts (near surface)", f"{nf_big}",
                     best_of(lambda: big.closest_points(pts), repeat), ""))

    # a mesh of 8 overlapping closed shells (an asset written shell by shell):
    # loading merges them into their union (manifold3d)
    rng = np.random.default_rng(0)
    shells = [trimesh.creation.icosphere(subdivisions=3, radius=r).apply_translation(c)
              for r, c in zip(rng.uniform(0.015, 0.03, 8), rng.uniform(-0.03, 0.03, (8, 3)))]
    raw = trimesh.util.concatenate(shells)
    rows.append(("from_mesh, 8 overlapping shells (union at load)", f"{len(raw.faces)}",
                 best_of(lambda: GraspObject.from_mesh(raw), 3), ""))
    single = trimesh.util.concatenate(shells[:1])
    rows.append(("  the same for one shell (no union)", f"{len(single.faces)}",
                 best_of(lambda: GraspObject.from_mesh(single), 3), ""))

    print(f"\nGraspObject benchmark  (python {sys.version.split()[0]}, {os.cpu_count()} cpus, "
          f"best of {repeat})\n")
    print(f"| {'operation':56s} | {'faces':>7s} | {'time':>10s} | {'target':8s} |")
    print(f"|{'-' * 58}|{'-' * 9}|{'-' * 12}|{'-' * 10}|")
    for name, faces, dt, target in rows:
        print(f"| {name:56s} | {faces:>7s} | {dt * 1000:8.2f} ms | {target:8s} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
