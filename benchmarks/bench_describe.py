"""Benchmark of hand descriptions generated from a bare URDF (issue 17): prints markdown tables.

    python benchmarks/bench_describe.py [--candidates 100] [--objects mug cube ...]
        [--hands dlr_hand_ii allegro_right allegro_left] [--simulate 5] [--sim-objects ...]

For each hand, the description generated from its URDF
(:meth:`handplanner.Hand.from_urdf`, default preshape "precision") and,
where the project has one, the written hand.toml (default preshape
"precision4"):

- planning every bundled object with the same candidate budget (seed 0):
  whether a valid grasp is found, at which candidate, how many valid grasps;
- with ``--simulate K``: the top K grasps of 200 candidates on each of
  ``--sim-objects``, replayed in MuJoCo (DexGraspBench's test,
  :func:`handplanner.simulate.simulate`): how many hold.

``allegro_left`` (example-robot-data's left Allegro) has no written
description here: it is a hand the generator was not developed on.
"""

from __future__ import annotations

import argparse
import time

from handplanner import GraspObject, Hand
from handplanner.objects import library_objects
from handplanner.planner import plan

HANDS = {"dlr_hand_ii": "DLR Hand II", "allegro_right": "Allegro (right)", "allegro_left": "Allegro (left, unseen)"}
SIM_OBJECTS = ("mug", "cylinder", "box", "torus", "wine_glass", "sphere", "cube")


def descriptions(key: str) -> list[tuple[str, Hand, float | None]]:
    if key == "allegro_left":
        urdf = Hand.load("allegro_right").urdf_path.with_name("allegro_left_hand.urdf")
        written = None
    else:
        written = Hand.load(key)
        urdf = written.urdf_path
    t0 = time.perf_counter()
    generated = Hand.from_urdf(urdf)
    seconds = time.perf_counter() - t0
    out = [] if written is None else [("written hand.toml", written, None)]
    return out + [("generated from the URDF", generated, seconds)]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--candidates", type=int, default=100)
    ap.add_argument("--objects", nargs="*", default=None)
    ap.add_argument("--hands", nargs="*", default=list(HANDS))
    ap.add_argument("--simulate", type=int, default=0, help="replay the top K of 200 candidates in MuJoCo")
    ap.add_argument("--sim-objects", nargs="*", default=list(SIM_OBJECTS))
    args = ap.parse_args()
    names = args.objects or library_objects()
    head = "| hand | description | generated in [s] | objects with a valid grasp | median first valid | valid grasps |"
    if args.simulate:
        head += f" top {args.simulate} held in MuJoCo |"
    print(head)
    print("|---|---|---:|---:|---:|---:|" + ("---:|" if args.simulate else ""))
    rows = []
    for key in args.hands:
        for label, hand, seconds in descriptions(key):
            found, firsts, valid, per = 0, [], 0, []
            for name in names:
                r = plan(GraspObject.load(name), hand, n=1000, time_budget=10_000.0, seed=0,
                         evaluations=args.candidates)
                found += r.valid > 0
                valid += r.valid
                if r.first_valid is not None:
                    firsts.append(r.first_valid)
                per.append((name, r.first_valid, r.valid))
            firsts.sort()
            median = firsts[len(firsts) // 2] if firsts else None
            gen = "-" if seconds is None else f"{seconds:.2f}"
            line = f"| {HANDS.get(key, key)} | {label} | {gen} | {found}/{len(names)} | {median} | {valid} |"
            if args.simulate:
                from handplanner.simulate import simulate

                held = total = 0
                for name in args.sim_objects:
                    obj = GraspObject.load(name)
                    r = plan(obj, hand, n=args.simulate, time_budget=10_000.0, seed=0, evaluations=200)
                    results = simulate(list(r), obj, hand)
                    held += sum(x.held for x in results)
                    total += len(results)
                line += f" {held}/{total} |"
            print(line, flush=True)
            rows.append((key, label, per))
    print()
    print("| hand | description | " + " | ".join(names) + " |")
    print("|---|---|" + "---:|" * len(names))
    for key, label, per in rows:
        cells = " | ".join("-" if f is None else f"{f} ({v})" for _, f, v in per)
        print(f"| {HANDS.get(key, key)} | {label} | {cells} |")
    print(f"\n(first valid candidate (valid grasps) within {args.candidates} candidates, seed 0)")
    if args.simulate:
        print(f"(MuJoCo: the top {args.simulate} distinct grasps of 200 candidates on {', '.join(args.sim_objects)})")


if __name__ == "__main__":
    main()
