"""Benchmark: the fast physics test against the reference protocol, grasp for grasp.

    python benchmarks/bench_protocol.py [--hand dlr_hand_ii] [--library] [--generated 10] [--seed 5000]
        [--mass 0.1] [--pools DIR] [--json out.json]
    python benchmarks/bench_protocol.py --from-json out.json     # the tables again

For each object the pool of bench_robust_pool.py (``--hand``, default the
DLR Hand II: its best 12 grasps of the "precision4" preshape and 6 of
"power", seed 0, 300 candidates each; ``--pools DIR`` keeps the planned
pools for re-runs), each replayed in MuJoCo's 6-direction test
(handplanner.simulate, the object at ``--mass``) with
``SimulationOptions.reference()`` (2 ms, every holding push the full 2 s:
the protocol before it was made fast) and with the default options (4 ms,
a push ends once it has settled): how many outcomes (held / not held)
agree, every disagreement with its held directions and the largest
displacement and rotation of each, and the seconds per grasp (median, p90;
one core, the scene compiled and the decomposition cached outside the
clock).
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_robust_pool import object_arguments, plan_pool, run_objects  # noqa: E402

from handplanner.mujoco_scene import SimulationOptions  # noqa: E402
from handplanner.simulate import Scene, simulate_grasp  # noqa: E402

PROTOCOLS = (("reference", SimulationOptions.reference()), ("default", SimulationOptions()))


def run_object(hand, obj, args) -> list[dict]:
    pool = plan_pool(hand, obj, cache=args.pools)
    if not pool:
        return []
    rows = [{"hand": hand.name, "object": obj.name, "rank": i, "preshape": g.preshape} for i, g in enumerate(pool)]
    for key, opt in PROTOCOLS:
        scene = Scene(hand, obj, mass=args.mass, options=opt)
        for g, row in zip(pool, rows):
            t0 = time.perf_counter()
            r = simulate_grasp(g, scene=scene)
            row[key] = {"held": bool(r.held), "held_directions": int(r.held_directions),
                        "displacement": float(r.max_displacement) if r.directions else None,
                        "rotation": max((d.rotation for d in r.directions), default=None),
                        "seconds": time.perf_counter() - t0}
    return rows


def _margin(r: dict) -> str:
    if r["displacement"] is None:
        return "did not start"
    return f"{r['held_directions']}/6, {1000 * r['displacement']:.1f} mm, {math.degrees(r['rotation']):.1f} deg"


def report(rows: list[dict]) -> None:
    agree = [r for r in rows if r["reference"]["held"] == r["default"]["held"]]
    hands = sorted({r.get("hand", "?") for r in rows})
    print(f"\n{', '.join(hands)}: {len({(r.get('hand'), r['object']) for r in rows})} objects, {len(rows)} grasps: "
          f"the outcomes agree for {len(agree)} ({len(agree) / len(rows):.1%})")
    print("\n| protocol | held | s per grasp, median | p90 |")
    print("|---|---:|---:|---:|")
    for key, label in (("reference", "reference: 2 ms, full pushes"), ("default", "default: 4 ms, settled pushes end")):
        t = np.array([r[key]["seconds"] for r in rows])
        print(f"| {label} | {sum(r[key]['held'] for r in rows)} | {np.median(t):.3f} | {np.percentile(t, 90):.3f} |")
    t_ref = np.array([r["reference"]["seconds"] for r in rows])
    t_new = np.array([r["default"]["seconds"] for r in rows])
    print(f"\nspeed-up, median of per-grasp ratios: {np.median(t_ref / t_new):.1f} x")
    for r in rows:
        if r["reference"]["held"] != r["default"]["held"]:
            print(f"disagreement: {r.get('hand', '?')} {r['object']} grasp {r['rank']} ({r['preshape']}): "
                  f"reference {_margin(r['reference'])}; default {_margin(r['default'])}")


def main() -> None:
    ap = object_arguments(__doc__)
    ap.add_argument("--mass", type=float, default=0.1)
    args = ap.parse_args()
    if args.from_json:
        rows = []
        for path in args.from_json.split(","):
            with open(path) as fh:
                rows += json.load(fh)
        report(rows)
        return
    run_objects(args, run_object, report)


if __name__ == "__main__":
    main()
