"""Benchmark of the wrench-space core (issue 2): prints markdown tables.

    python benchmarks/bench_quality.py [--grasps 40] [--quick]

- per-grasp time of QM_BF (ellipsoid and hull) and of the inscribed ball for
  3, 4 and 5 contacts, single calls and batches;
- the classic baseline: each cone discretised with 4 and 8 edges, the
  Minkowski sum of the polytopes, qhull, the smallest facet offset: its time
  and its error against the exact value;
- OWS preprocessing time for meshes of 1k, 10k and 100k vertices.

Grasps are random fingertip contacts on the bundled champagne glass (kept
when force closure), torques about its centre of mass. Timings are wall
clock on one core, after a warm-up call that compiles the kernels.
"""

from __future__ import annotations

import argparse
import itertools
import time

import numpy as np
import trimesh
from scipy.spatial import ConvexHull

from handplanner import Contacts, GraspObject
from handplanner.ows import ObjectWrenchSpace
from handplanner.quality import inscribed_ball, inscribed_ball_batch, qm_bf, qm_bf_batch
from handplanner.wrench import wrench_matrix


def random_grasps(obj, ows, k, count, seed):
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < count:
        pts, nrm = obj.sample_surface(k, seed=rng)
        c = Contacts(pts, nrm, 0.5)
        if inscribed_ball(c, ows.reference, tol=1e-3).force_closure:
            out.append(c)
    return out


def timed(fn, items, repeat=1):
    times = []
    results = []
    for item in items:
        best = np.inf
        for _ in range(repeat):
            t = time.perf_counter()
            r = fn(item)
            best = min(best, time.perf_counter() - t)
        times.append(best)
        results.append(r)
    return np.array(times), results


def baseline(contacts, reference, edges):
    """Discretised cones, Minkowski sum of polytopes, qhull, nearest facet."""
    G = wrench_matrix(contacts.positions, reference)
    per = []
    for i in range(len(contacts)):
        a = -contacts.normals[i]
        e1 = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(a, e1)
        al = np.arctan(contacts.mu)
        th = 2 * np.pi * np.arange(edges) / edges
        rays = np.cos(al) * a + np.sin(al) * (np.cos(th)[:, None] * e1 + np.sin(th)[:, None] * e2)
        per.append(np.vstack([np.zeros(6), rays @ G[i].T]))
    pts = np.array([np.sum(c, axis=0) for c in itertools.product(*per)])
    hull = ConvexHull(pts)
    return float(np.min(-hull.equations[:, -1]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--grasps", type=int, default=40, help="grasps per contact count")
    ap.add_argument("--quick", action="store_true", help="fewer grasps and no 8-edge 4-contact baseline")
    args = ap.parse_args()
    n = 10 if args.quick else args.grasps

    obj = GraspObject.load("champagne_glass")
    ows = ObjectWrenchSpace.from_mesh(obj, mu=0.5)
    r = ows.reference
    warm = random_grasps(obj, ows, 4, 1, 0)[0]
    qm_bf(warm, ows), qm_bf(warm, ows, method="hull"), inscribed_ball(warm, r)

    print("## QM_BF and inscribed ball, ms per grasp (tol 1e-6)\n")
    print("| contacts | measure | median | p90 | iterations (median) | facets (median) | rel. gap (max) |")
    print("|---|---|---|---|---|---|---|")
    for k in (3, 4, 5):
        grasps = random_grasps(obj, ows, k, n, seed=k)
        rows = {
            "inscribed ball": lambda c: inscribed_ball(c, r),
            "QM_BF ellipsoid": lambda c: qm_bf(c, ows),
            "QM_BF hull": lambda c: qm_bf(c, ows, method="hull"),
        }
        for name, fn in rows.items():
            t, res = timed(fn, grasps)
            gaps = [x.gap / x.upper for x in res if x.force_closure]
            print(
                f"| {k} | {name} | {np.median(t) * 1e3:.2f} | {np.percentile(t, 90) * 1e3:.2f} | "
                f"{np.median([x.iterations for x in res]):.0f} | {np.median([x.n_facets for x in res]):.0f} | "
                f"{max(gaps):.1e} |"
            )
        t0 = time.perf_counter()
        qm_bf_batch(grasps, ows)
        tb = (time.perf_counter() - t0) / len(grasps)
        t0 = time.perf_counter()
        inscribed_ball_batch(grasps, r)
        tb2 = (time.perf_counter() - t0) / len(grasps)
        print(f"| {k} | batched ({len(grasps)}): QM_BF / ball | {tb * 1e3:.2f} / {tb2 * 1e3:.2f} | | | | |")

    print("\n## Classic baseline: discretised cones, Minkowski sum, qhull\n")
    print("| contacts | edges | points | median ms | error vs exact (median) | error (max) |")
    print("|---|---|---|---|---|---|")
    for k, edges, count in ((3, 4, n), (3, 8, n), (4, 4, n), (4, 8, 0 if args.quick else 3)):
        if count == 0:
            continue
        grasps = random_grasps(obj, ows, k, count, seed=100 + k)
        exact = [inscribed_ball(c, r).value for c in grasps]
        t, approx = timed(lambda c: baseline(c, r, edges), grasps)
        err = np.array([(e - a) / e for e, a in zip(exact, approx)])
        print(f"| {k} | {edges} | {(edges + 1) ** k} | {np.median(t) * 1e3:.0f} | {np.median(err):.1%} | {err.max():.1%} |")

    print("\n## OWS preprocessing (vertices, 8-edge disturbance cones)\n")
    print("| vertices | samples | ms (best of 3) |")
    print("|---|---|---|")
    for count in (22, 71, 224):  # about 1k, 10k and 100k vertices
        mesh = trimesh.creation.uv_sphere(radius=0.05, count=[count, count])
        mesh.vertex_normals  # noqa: B018 - trimesh caches; measure the OWS, not the normals
        t, res = timed(lambda m: ObjectWrenchSpace.from_mesh(m, mu=0.5, reference=np.zeros(3)), [mesh], repeat=3)
        print(f"| {len(mesh.vertices)} | {len(res[0])} | {t[0] * 1e3:.1f} |")


if __name__ == "__main__":
    main()
