"""Benchmark of QM for every kind of task wrench space (issue 16): prints a markdown table.

    python benchmarks/bench_tws.py [--grasps 60] [--object mug]

For random force-closure fingertip grasps (3-5 contacts on a bundled
object, torques about its centre of mass), the time of
``quality.qm(contacts, space)`` per grasp for each constructor of
``handplanner.tws``, as a ratio to ``qm_bf`` (the OWS ellipsoid, today's
fast path) timed on the same grasps in the same process, interleaved grasp
by grasp (the machine's speed varies; the ratio does not). Also the
weakest-region iterations and the largest relative bracket
(upper - lower) / upper over the grasps (certified to tol = 1e-6).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from handplanner import Contacts, GraspObject, tws
from handplanner.ows import ObjectWrenchSpace
from handplanner.quality import inscribed_ball, qm, qm_bf


def random_grasps(obj, ows, count, seed):
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < count:
        k = int(rng.integers(3, 6))
        pts, nrm = obj.sample_surface(k, seed=rng)
        c = Contacts(pts, nrm, 0.5)
        if inscribed_ball(c, ows.reference, tol=1e-3).force_closure:
            out.append(c)
    return out


def spaces(obj, ows) -> dict:
    r = ows.reference
    top = np.array([0.0, 0.0, float(obj.mesh.bounds[1, 2])])
    # a generic ellipsoid: the OWS's, turned and stretched (no given metric: inverted at construction)
    Q, _ = np.linalg.qr(np.random.default_rng(1).normal(size=(6, 6)))
    A = ows.linear_map @ Q @ np.diag([1.0, 1.5, 0.7, 1.2, 0.9, 1.1]) @ Q.T
    grav = tws.gravity(obj.mass, obj.center_of_mass, reference=r)
    torque = tws.torque_about([0, 0, 1], 0.05, reference=r)
    return {
        "ellipsoid (the OWS's, via tws.ellipsoid)": tws.ellipsoid(ows.center, ows.linear_map, reference=r),
        "ellipsoid (generic)": tws.ellipsoid(ows.center, A, reference=r),
        "ball": tws.ball(reference=r),
        "gravity (flat ellipsoid)": grav,
        "torque about z": torque,
        "force cone at the top": tws.force_at(top, 2.0, axis=[0, 0, -1], mu=0.3, reference=r),
        "gravity + torque (union)": tws.union(grav, torque),
        "OWS hull": tws.from_ows(ows, "hull"),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--grasps", type=int, default=60)
    ap.add_argument("--object", default="mug")
    ap.add_argument("--repeat", type=int, default=3, help="calls per grasp and space (the least is kept)")
    args = ap.parse_args()
    obj = GraspObject.load(args.object)
    ows = ObjectWrenchSpace.from_mesh(obj, mu=0.5, mass=obj.mass)
    grasps = random_grasps(obj, ows, args.grasps, seed=0)
    table = spaces(obj, ows)
    for s in table.values():  # compile every path first
        qm(grasps[0], s)
    qm_bf(grasps[0], ows)
    rows = {name: {"t": [], "t0": [], "it": [], "gap": 0.0} for name in table}
    for c in grasps:
        for name, s in table.items():
            t0 = min(_time(lambda: qm_bf(c, ows)) for _ in range(args.repeat))
            t = min(_time(lambda: qm(c, s)) for _ in range(args.repeat))
            res = qm(c, s)
            rows[name]["t"].append(t)
            rows[name]["t0"].append(t0)
            rows[name]["it"].append(res.iterations)
            if res.force_closure:
                rows[name]["gap"] = max(rows[name]["gap"], (res.upper - res.lower) / res.upper)
    print(f"{len(grasps)} force-closure grasps of 3-5 contacts on the {obj.name}; time per call, ratio to qm_bf "
          "(OWS ellipsoid) on the same grasps\n")
    print("| task wrench space | ms / grasp (median) | qm_bf ms (median) | time ratio (sum) | iterations (median) "
          "| largest (upper - lower) / upper |")
    print("|---|---:|---:|---:|---:|---:|")
    for name, r in rows.items():
        print(f"| {name} | {1e3 * np.median(r['t']):.2f} | {1e3 * np.median(r['t0']):.2f} | "
              f"{sum(r['t']) / sum(r['t0']):.2f} | {np.median(r['it']):.0f} | {r['gap']:.1e} |")


def _time(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


if __name__ == "__main__":
    main()
