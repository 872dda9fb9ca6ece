"""Benchmark of hand descriptions generated from a bare URDF (issue 17): prints markdown tables.

    python benchmarks/bench_describe.py [--candidates 100] [--objects mug cube ...]

For the DLR Hand II and the Allegro (example-robot-data's URDF), the
generated description (:meth:`handplanner.Hand.from_urdf`, default preshape
"precision") against the written hand.toml (default preshape "precision4"),
each planning every bundled object with the same candidate budget (seed 0):
whether a valid grasp is found, at which candidate, and how many valid
grasps; and the time to generate each description.
"""

from __future__ import annotations

import argparse
import time

from handplanner import GraspObject, Hand
from handplanner.objects import library_objects
from handplanner.planner import plan

HANDS = {"dlr_hand_ii": "DLR Hand II", "allegro_right": "Allegro (right)"}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--candidates", type=int, default=100)
    ap.add_argument("--objects", nargs="*", default=None)
    ap.add_argument("--hands", nargs="*", default=list(HANDS))
    args = ap.parse_args()
    names = args.objects or library_objects()
    print("| hand | description | generated in [s] | objects with a valid grasp | median first valid | valid grasps |")
    print("|---|---|---:|---:|---:|---:|")
    rows = []
    for key in args.hands:
        written = Hand.load(key)
        t0 = time.perf_counter()
        generated = Hand.from_urdf(written.urdf_path)
        seconds = time.perf_counter() - t0
        for label, hand in (("written hand.toml", written), ("generated from the URDF", generated)):
            found, firsts, valid = 0, [], 0
            per = []
            for name in names:
                r = plan(GraspObject.load(name), hand, n=1000, time_budget=10_000.0, seed=0,
                         max_evaluations=args.candidates)
                found += r.valid > 0
                valid += r.valid
                if r.first_valid is not None:
                    firsts.append(r.first_valid)
                per.append((name, r.first_valid, r.valid))
            firsts.sort()
            median = firsts[len(firsts) // 2] if firsts else None
            gen = f"{seconds:.2f}" if label.startswith("generated") else "-"
            print(f"| {HANDS.get(key, key)} | {label} | {gen} | {found}/{len(names)} | {median} | {valid} |", flush=True)
            rows.append((key, label, per))
    print()
    print("| hand | description | " + " | ".join(names) + " |")
    print("|---|---|" + "---:|" * len(names))
    for key, label, per in rows:
        cells = " | ".join("-" if f is None else f"{f} ({v})" for _, f, v in per)
        print(f"| {HANDS.get(key, key)} | {label} | {cells} |")
    print(f"\n(first valid candidate (valid grasps) within {args.candidates} candidates, seed 0)")


if __name__ == "__main__":
    main()
