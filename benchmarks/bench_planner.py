"""Benchmark of the grasp planner (issue 5): prints markdown tables.

    python benchmarks/bench_planner.py [--time 30] [--objects cube mug ...] [--hands dlr_hand_ii ...]
                                       [--compare 10]

For each object of objects/ and each hand: time to the first valid grasp,
distinct valid grasps within the time budget (default 30 s, one core), best
and median QM_BF of those, and valid grasps (before distinctness) per
CPU-core-hour. ``--compare S`` also runs the two search strategies
(multi-start local search and one simulated-annealing chain) for S seconds
on four objects: the reason the default is multi-start.
"""

from __future__ import annotations

import argparse

import numpy as np

from handplanner import GraspObject, Hand
from handplanner.objects import library_objects
from handplanner.planner import PlanOptions, plan


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--time", type=float, default=30.0, help="search seconds per object and hand")
    ap.add_argument("--objects", nargs="*", default=None)
    ap.add_argument("--hands", nargs="*", default=["dlr_hand_ii", "allegro_right"])
    ap.add_argument("--compare", type=float, default=0.0, help="seconds per strategy comparison run (0: skip)")
    args = ap.parse_args()
    objects = args.objects or library_objects()

    print(f"## Planner: {args.time:.0f} s per object and hand, one core, seed 0\n")
    print("| hand | object | first valid (s) | distinct valid | best QM_BF | median QM_BF | candidates | valid / core-hour |")
    print("|---|---|---|---|---|---|---|---|")
    totals = {}
    for hname in args.hands:
        hand = Hand.load(hname)
        valid_total, time_total = 0, 0.0
        for name in objects:
            obj = GraspObject.load(name)
            res = plan(obj, hand, n=1000, time_budget=args.time, seed=0)
            q = [g.quality for g in res]
            first = f"{res.time_to_first:.2f}" if res.time_to_first is not None else "none"
            rate = res.valid / res.elapsed * 3600
            valid_total += res.valid
            time_total += res.elapsed
            print(
                f"| {hname} | {name} | {first} | {len(res)} | {max(q, default=float('nan')):.4f} | "
                f"{np.median(q) if q else float('nan'):.4f} | {res.evaluated} | {rate:,.0f} |"
            )
        totals[hname] = valid_total / time_total * 3600
    print()
    for hname, rate in totals.items():
        print(f"{hname}: {rate:,.0f} valid grasps per CPU-core-hour over the library")

    if args.compare > 0:
        print(f"\n## Search strategies, {args.compare:.0f} s each (DLR Hand II, seed 0)\n")
        print("| object | strategy | first valid (s) | distinct valid | best QM_BF | candidates |")
        print("|---|---|---|---|---|---|")
        hand = Hand.load("dlr_hand_ii")
        for name in ("cube", "mug", "champagne_glass", "screwdriver"):
            obj = GraspObject.load(name)
            for strategy in ("multistart", "anneal"):
                res = plan(obj, hand, n=1000, time_budget=args.compare, seed=0, options=PlanOptions(strategy=strategy))
                first = f"{res.time_to_first:.2f}" if res.time_to_first is not None else "none"
                best = max((g.quality for g in res), default=float("nan"))
                print(f"| {name} | {strategy} | {first} | {len(res)} | {best:.4f} | {res.evaluated} |")


if __name__ == "__main__":
    main()
