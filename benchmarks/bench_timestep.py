"""Benchmark: DexGraspBench's 4 ms time step against the simulator's 2 ms, grasp for grasp.

    python benchmarks/bench_timestep.py [--hand dlr_hand_ii] [--library] [--generated 10] [--seed 5000] [--timestep 0.004]
        [--mass 0.1] [--json out.json]
    python benchmarks/bench_timestep.py --from-json out.json     # the tables again

For each object the pool of bench_robust_pool.py (``--hand``, default the DLR Hand II: its best 12
grasps of the "precision4" preshape and 6 of "power", seed 0, 300
candidates each), each replayed in MuJoCo's 6-direction test
(handplanner.simulate, the object at ``--mass``) with the default options
and with ``SimulationOptions(timestep=--timestep)``: how many outcomes
(held / not held) agree, the disagreements with their held directions, and
the seconds per grasp (median, p90; one core, the scene compiled and the
decomposition cached outside the clock).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_robust_pool import object_arguments, plan_pool, run_objects  # noqa: E402

from handplanner.mujoco_scene import SimulationOptions  # noqa: E402
from handplanner.simulate import Scene, simulate_grasp  # noqa: E402


def run_object(hand, obj, args) -> list[dict]:
    pool = plan_pool(hand, obj)
    if not pool:
        return []
    rows = [{"object": obj.name, "rank": i, "preshape": g.preshape} for i, g in enumerate(pool)]
    for key, opt in (("default", SimulationOptions()), ("fast", SimulationOptions(timestep=args.timestep))):
        scene = Scene(hand, obj, mass=args.mass, options=opt)
        for g, row in zip(pool, rows):
            t0 = time.perf_counter()
            r = simulate_grasp(g, scene=scene)
            row[key] = {"held": bool(r.held), "held_directions": int(r.held_directions),
                        "seconds": time.perf_counter() - t0}
    return rows


def report(rows: list[dict], timestep: float) -> None:
    agree = [r for r in rows if r["default"]["held"] == r["fast"]["held"]]
    print(f"\n{len({r['object'] for r in rows})} objects, {len(rows)} grasps: the outcomes agree for "
          f"{len(agree)} ({len(agree) / len(rows):.1%})")
    print("\n| time step | held | s per grasp, median | p90 |")
    print("|---|---:|---:|---:|")
    for key, label in (("default", "2 ms (default)"), ("fast", f"{1000 * timestep:g} ms")):
        t = np.array([r[key]["seconds"] for r in rows])
        print(f"| {label} | {sum(r[key]['held'] for r in rows)} | {np.median(t):.3f} | {np.percentile(t, 90):.3f} |")
    for r in rows:
        if r["default"]["held"] != r["fast"]["held"]:
            print(f"disagreement: {r['object']} grasp {r['rank']} ({r['preshape']}): held directions "
                  f"{r['default']['held_directions']}/6 at 2 ms, {r['fast']['held_directions']}/6 at "
                  f"{1000 * timestep:g} ms")


def main() -> None:
    ap = object_arguments(__doc__)
    ap.add_argument("--timestep", type=float, default=0.004)
    ap.add_argument("--mass", type=float, default=0.1)
    args = ap.parse_args()
    if args.from_json:
        with open(args.from_json) as fh:
            report(json.load(fh), args.timestep)
        return
    run_objects(args, run_object, lambda rows: report(rows, args.timestep))


if __name__ == "__main__":
    main()
