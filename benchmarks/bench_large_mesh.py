"""Benchmark: a million-face scan against a 10k-face copy of the same shape.

    python benchmarks/bench_large_mesh.py [--faces 1310720] [--candidates 40]

A noisy sphere scan (icosphere, radius 3.5 cm, vertices moved by a normal
error of 0.1 x the edge length), loaded (simplified above
handplanner.objects.MAX_FACES), and planned with the DLR Hand II for a fixed
number of candidates (seed 0), against the same shape at about 10k faces:
load time, peak memory of each step (a fresh process per mesh), seconds per
candidate and their ratio.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import warnings


def one(subdivisions: int, candidates: int) -> dict:
    import resource
    import time

    import numpy as np
    import trimesh

    from handplanner import GraspObject, Hand, plan

    scan = trimesh.creation.icosphere(subdivisions=subdivisions, radius=0.035)
    edge = float(np.mean(scan.edges_unique_length))
    scan.vertices += np.random.default_rng(0).normal(0.0, 0.1 * edge, scan.vertices.shape)
    faces = len(scan.faces)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        obj = GraspObject.from_mesh(scan, name=f"scan{faces}")
    load = time.perf_counter() - t0
    rss_load = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    hand = Hand.load("dlr_hand_ii")
    t0 = time.perf_counter()
    result = plan(obj, hand, 5, evaluations=candidates, time_budget=1e6, seed=0)
    seconds = time.perf_counter() - t0
    return {"faces": faces, "faces_planned": len(obj.mesh.faces), "load_s": load, "peak_mb_after_load": rss_load,
            "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "s_per_candidate": seconds / candidates, "grasps": len(result)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--faces", type=int, default=1310720, help="faces of the large scan (20 x 4^k)")
    ap.add_argument("--candidates", type=int, default=40)
    ap.add_argument("--one", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one is not None:
        print(json.dumps(one(args.one, args.candidates)))
        return
    big = round(math.log(args.faces / 20, 4))
    rows = []
    for sub in (big, 5):  # 5: 20,480 faces; 10,242 vertices
        out = subprocess.run([sys.executable, __file__, "--one", str(sub), "--candidates", str(args.candidates)],
                             check=True, capture_output=True, text=True).stdout
        rows.append(json.loads(out.strip().splitlines()[-1]))
    print("| mesh | faces planned | load [s] | peak memory [MB] | s per candidate | grasps |")
    print("|---|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['faces']:,} faces | {r['faces_planned']:,} | {r['load_s']:.1f} | {r['peak_mb']:.0f} | "
              f"{r['s_per_candidate']:.3f} | {r['grasps']} |")
    print(f"\nratio of seconds per candidate: {rows[0]['s_per_candidate'] / rows[1]['s_per_candidate']:.1f}")


if __name__ == "__main__":
    main()
