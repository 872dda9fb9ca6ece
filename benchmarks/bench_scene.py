"""Benchmark: planning on a table (issue 35): prints markdown tables.

    python benchmarks/bench_scene.py [--library] [--generated 30] [--seed 5000] [--poses 3]
        [--evaluations 200] [--hand dlr_hand_ii] [--simulate [--rerank]] [--json out.json]

For each object (the bundled library and/or ``--generated`` irregular
objects from ``--seed``, never tuned on) in each of its ``--poses`` most
probable stable poses (``GraspObject.stable_poses``), ``plan(obj, hand, 5,
evaluations=200, seed=0, scene=World.on_table(obj, k))``, and once in free
space with the same budget: whether a valid grasp was found, how many, the
seconds per candidate in the scene against free space, and an independent
check of every returned grasp (``handplanner.clearance``: coal distances
from every collision geometry to the table at the grasp, the pregrasp, the
squeeze with its targets clipped to the joint limits, and 11 postures
between pregrasp and grasp) against the 5 mm clearance. With
``--simulate``, each returned grasp replayed in MuJoCo in the same world
(``simulate(..., world=)``: gravity, the table, the object at its own mass;
the hand lifts 10 cm and holds 2 s): the share that lifts and holds; with
``--rerank`` the plans are re-ranked by lifting first (``rerank``: the best
15 distinct grasps replayed, more while fewer than 5 lift). Then the
cluttered case: the cylinder standing between two 6 x 6 x 12 cm boxes 3 cm
from it on either side.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from handplanner import World, plan
from handplanner.candidates import SCENE_CLEARANCE
from handplanner.clearance import clearance
from handplanner.generated import irregular
from handplanner.hand import Hand
from handplanner.objects import GraspObject, library_objects
from handplanner.world import translation


def clipped(hand, values: dict) -> dict:
    return {j: float(np.clip(v, hand.lower_q[hand.joint_index(j)], hand.upper_q[hand.joint_index(j)]))
            for j, v in values.items()}


def worst_gap(hand, world, g) -> float:
    """The smallest distance [m] to any part of the world over the checked postures."""
    q_pre, q_gr = hand.configuration(clipped(hand, g.pregrasp)), hand.configuration(g.joint_values)
    postures = [q_gr, q_pre, hand.configuration(clipped(hand, g.squeeze))]
    postures += [q_pre + (q_gr - q_pre) * t for t in np.linspace(0.0, 1.0, 13)[1:-1]]  # finer than the planner's 7
    return min(min(clearance(hand, world, q, g.transform_hand_to_object).values()) for q in postures)


def run(hand, obj, args) -> list[dict]:
    t = time.perf_counter()
    free = plan(obj, hand, 5, evaluations=args.evaluations, time_budget=1e6, seed=0)
    free_s = free.elapsed / max(free.evaluated, 1)
    rows = []
    for k, pose in enumerate(obj.stable_poses()[:args.poses]):
        world = World.on_table(obj, k)
        res = plan(obj, hand, 5, evaluations=args.evaluations, time_budget=1e6, seed=0, scene=world)
        gaps = [worst_gap(hand, world, g) for g in res]
        lifted = None
        if args.simulate and len(res):
            from handplanner.simulate import rerank, simulate

            if args.rerank:
                rerank(res)
                lifted = [bool(g.simulation["held"]) for g in res]
            else:
                lifted = [bool(r.held) for r in simulate(list(res), obj, hand, world=world)]
        rows.append({"object": obj.name, "pose": k, "probability": pose.probability, "grasps": len(res), "lifted": lifted,
                     "free_grasps": len(free), "s_per_candidate": res.elapsed / max(res.evaluated, 1),
                     "free_s_per_candidate": free_s, "worst_gap": min(gaps, default=None),
                     "violations": sum(g < SCENE_CLEARANCE - 1e-6 for g in gaps)})
    print(f"{obj.name}: {[r['grasps'] for r in rows]} grasps in its poses ({time.perf_counter() - t:.0f} s)",
          flush=True)
    return rows


def cluttered(hand, args) -> dict:
    cyl = GraspObject.load("cylinder")
    poses = cyl.stable_poses()
    k = max(range(len(poses)), key=lambda i: abs(poses[i].up @ np.eye(3)[int(np.argmax(cyl.extents))]))  # standing
    world = World.on_table(cyl, k)
    half = 0.5 * float(np.min(cyl.extents[np.argsort(cyl.extents)[:2]]))  # the radius
    for side in (-1.0, 1.0):
        world.add_box((0.06, 0.06, 0.12), translation(side * (half + 0.03 + 0.03), 0.0, 0.06))
    res = plan(cyl, hand, 5, evaluations=args.evaluations, time_budget=1e6, seed=0, scene=world)
    gaps = [worst_gap(hand, world, g) for g in res]
    return {"grasps": len(res), "worst_gap": min(gaps, default=None),
            "violations": sum(g < SCENE_CLEARANCE - 1e-6 for g in gaps)}


def report(rows: list[dict], clutter: dict | None) -> None:
    def line(name, rs):
        if not rs:
            return
        found = sum(r["grasps"] > 0 for r in rs)
        ratio = np.median([r["s_per_candidate"] / r["free_s_per_candidate"] for r in rs])
        worst = min((r["worst_gap"] for r in rs if r["worst_gap"] is not None), default=float("nan"))
        lifts = [x for r in rs for x in (r.get("lifted") or [])]
        lifted = f"{sum(lifts)}/{len(lifts)} ({sum(lifts) / len(lifts):.0%})" if lifts else "-"
        print(f"| {name} | {len({r['object'] for r in rs})} | {len(rs)} | {found} ({found / len(rs):.0%}) | "
              f"{sum(r['grasps'] for r in rs) / len(rs):.1f} | {ratio:.2f} x | {1000 * worst:.1f} | "
              f"{sum(r['violations'] for r in rs)} | {lifted} |")

    print("\n| set | objects | object-poses | with a valid grasp | grasps per pose (of 5) | s per candidate, "
          "scene / free (median) | smallest clearance found [mm] | violations of 5 mm | top 5 lift and hold |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    lib = [r for r in rows if not r["object"].startswith("irregular-")]
    gen = [r for r in rows if r["object"].startswith("irregular-")]
    line("library", lib)
    line("generated", gen)
    for k in sorted({r["pose"] for r in rows}):
        line(f"pose {k} (all)", [r for r in rows if r["pose"] == k])
    missing = [f"{r['object']}#{r['pose']}" for r in rows if r["grasps"] == 0]
    print(f"\nno grasp: {', '.join(missing) or 'none'}")
    if clutter:
        print(f"\ncluttered (cylinder standing between two boxes 3 cm away): {clutter['grasps']} grasps, "
              f"smallest clearance {1000 * (clutter['worst_gap'] or float('nan')):.1f} mm, "
              f"{clutter['violations']} violations")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--hand", default="dlr_hand_ii")
    ap.add_argument("--library", action="store_true")
    ap.add_argument("--generated", type=int, default=0)
    ap.add_argument("--seed", type=int, default=5000)
    ap.add_argument("--poses", type=int, default=3)
    ap.add_argument("--evaluations", type=int, default=200)
    ap.add_argument("--simulate", action="store_true", help="replay the grasps: lift 10 cm in MuJoCo")
    ap.add_argument("--rerank", action="store_true", help="with --simulate: re-rank the plans by lifting first")
    ap.add_argument("--json", default=None)
    ap.add_argument("--from-json", default=None)
    args = ap.parse_args()
    if args.from_json:
        d = json.load(open(args.from_json))
        report(d["rows"], d.get("cluttered"))
        return
    hand = Hand.load(args.hand)
    objects = [GraspObject.load(n) for n in library_objects()] if args.library else []
    objects += [irregular(args.seed + i) for i in range(args.generated)]
    rows: list[dict] = []
    for obj in objects:
        rows += run(hand, obj, args)
        if args.json:
            json.dump({"rows": rows}, open(args.json, "w"), indent=1)
    clutter = cluttered(hand, args) if args.library else None
    if args.json:
        json.dump({"rows": rows, "cluttered": clutter}, open(args.json, "w"), indent=1)
    report(rows, clutter)


if __name__ == "__main__":
    main()
