"""Speed of the weakest-region kernel.  Run: python benchmarks/bench_kernel.py [n_grasps]

Random force-closure grasps (3/4/5 contacts on a 5 cm sphere, mu 0.5), the
unit-ball TWS (inscribed ball) and a sphere's OWS ellipsoid (QM_BF), tol 1e-6
and 1e-3, with the stabilised queries (tilt = K.TILT, the default) and the
plain iteration (tilt = 0); plus the symmetric tetrahedral grasp. Per call:
the best of 3 runs. Target (issue): median <= 1 ms for 4 contacts at a
relative gap of 1e-6.
"""

from __future__ import annotations

import sys
import time

import numpy as np
import trimesh

from handplanner import _kernels as K
from handplanner.ows import ObjectWrenchSpace

INIT = np.vstack([np.eye(6), -np.eye(6)])
NONE = np.zeros((0, 6))


def grasps(k, n, rng):
    out = []
    while len(out) < n:
        nrm = rng.normal(size=(k, 3))
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
        P, AX, MU = np.ascontiguousarray(0.05 * nrm), np.ascontiguousarray(-nrm), np.full(k, 0.5)
        lo, _, _, interior, _ = K.min_norm_point(P, AX, MU, np.eye(6), 1e-13, 500)
        if lo <= 1e-10 or interior:
            out.append((P, AX, MU))
    return out


def call(P, AX, MU, Minv, c, tol, tilt=K.TILT, repeat=3):
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        out = K.weakest_region(P, AX, MU, K.MODEL_MINKOWSKI, Minv, c, NONE, NONE, INIT, tol, 1e-10, 2000, tilt)
        best = min(best, time.perf_counter() - t)
    return best * 1e3, out


def main(n: int = 30) -> None:
    rng = np.random.default_rng(1)
    ows = ObjectWrenchSpace.from_mesh(trimesh.creation.icosphere(3, radius=0.05), mu=0.5)
    Mo = np.ascontiguousarray(ows.inverse_map)
    tws = {"ball": (np.eye(6), np.zeros(6)), "ows": (Mo, Mo @ ows.center)}
    sets = {k: grasps(k, n, rng) for k in (3, 4, 5)}
    for tilt in (K.TILT, 0.0):
        call(*sets[4][0], np.eye(6), np.zeros(6), 1e-6, tilt)  # compile
    print("| TWS | contacts | tol | median ms | p90 ms | iterations | created facets | plain (tilt 0): median ms | p90 ms | iterations | created facets |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name, (Minv, c) in tws.items():
        for k, cases in sets.items():
            for tol in (1e-6, 1e-3):
                cells = []
                for tilt in (K.TILT, 0.0):
                    rows = [call(P, AX, MU, Minv, c, tol, tilt) for P, AX, MU in cases]
                    t = np.array([r[0] for r in rows])
                    it = np.median([r[1][3] for r in rows])
                    cr = np.median([r[1][7] for r in rows])
                    cells.append(f"{np.median(t):.3f} | {np.percentile(t, 90):.3f} | {it:.0f} | {cr:.0f}")
                print(f"| {name} | {k} | {tol:.0e} | {cells[0]} | {cells[1]} |")
    v = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float) / np.sqrt(3)
    print()
    for name, (Minv, c) in tws.items():
        for tol in (1e-6, 1e-3):
            ms, out = call(np.ascontiguousarray(0.05 * v), np.ascontiguousarray(-v), np.full(4, 0.5), Minv, c, tol)
            print(f"tetrahedral {name:4s} tol {tol:.0e}: {ms:8.2f} ms, {out[3]} iterations, {out[7]} facets, "
                  f"[{out[0]:.10g}, {out[1]:.10g}]")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 30)
