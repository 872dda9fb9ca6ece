"""Benchmark: do the planner's top grasps hold in physics? (issue 14)

    python benchmarks/bench_simulate.py [--hands dlr_hand_ii allegro_right] [--objects cube mug ...]
        [--irregular 20] [--evaluations 400] [--top 5] [--rerank] [--bisect] [--ows 16]
        [--compare-screwdriver] [--json out.json]
    python benchmarks/bench_simulate.py --from-json out.json     # the tables again
    python benchmarks/bench_simulate.py --speed [--hands dlr_hand_ii allegro_right] [--pools DIR] [--workers 2]

For each hand and object (the bundled library, then ``--irregular N``
generated objects that the search was not tuned on:
:func:`handplanner.generated.irregular_set`): plan the top ``--top``
grasps (seed 0, ``--evaluations`` candidates, so machine speed does not
matter; ``--rerank``: simulate.rerank), replay each in MuJoCo
(:mod:`handplanner.simulate`: DexGraspBench's 6-direction test) and report
the share that holds, the median largest push held in all 6 directions
(``--bisect``) and the seconds per simulated grasp (the pass/fail test,
one core; the convex decomposition, cached, reported apart).

Then the paper's claim: the Spearman rank correlation, over every simulated
grasp, between each analytic measure (QM_BF ellipsoid, QM_BF hull, inscribed
ball, L1 epsilon, and the force optimisation's least force) and the
simulated robustness (the largest push held, and the share of ``--ows``
random OWS disturbances held). ``--compare-screwdriver``: grasps planned for
QM_BF against grasps planned for the inscribed ball on the screwdriver, the
long thin object of the paper's section on the OWS.

``--speed``: the cost of verification. On the pools of bench_robust_pool.py
(per hand, the library and generated objects 5000-5009; ``--pools DIR``
keeps them), the object at 0.1 kg, the default protocol: seconds per grasp
(median, p90; one core, the scene compiled and the decomposition cached
outside the clock) of the 6-direction test and of the test with 8 noise
trials (5 mm, 5 deg), and the wall-clock seconds per grasp of the whole set
in one ``simulate(..., workers=1)`` call against ``workers=--workers``
(process start-up and scene compilation included), with the results
compared grasp for grasp.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from handplanner import GraspObject, Hand
from handplanner.generated import irregular_set
from handplanner.objects import library_objects
from handplanner.planner import PlanOptions, plan
from handplanner.simulate import Scene, rerank, simulate

MEASURES = ("qm_bf", "qm_bf_hull", "inscribed_ball", "epsilon_l1")


def run_object(hand, obj, args, measure: str = "qm_bf") -> dict:
    t0 = time.perf_counter()
    grasps = plan(obj, hand, args.top, time_budget=10_000.0, seed=0, evaluations=args.evaluations,
                  rank_by=measure, options=PlanOptions(exact_hull=True))
    if args.rerank:
        rerank(grasps)
    t_plan = time.perf_counter() - t0
    t0 = time.perf_counter()
    scene = Scene(hand, obj) if grasps else None
    t_build = time.perf_counter() - t0
    rows = []
    if grasps:
        results = simulate(grasps, obj, hand, bisect=args.bisect, ows_samples=args.ows, seed=0)
        for g, r in zip(grasps, results):
            rows.append({"qualities": g.qualities, "max_force": g.forces.get("max_force"),
                         "fingers": len(g.contacts_per_finger()), "held": r.held,
                         "held_directions": r.held_directions, "max_force_multiple": r.max_force_multiple,
                         "max_disturbance": r.max_disturbance, "ows_share": r.ows_share,
                         "elapsed": r.elapsed, "reason": r.reason})
    del scene
    return {"object": obj.name, "mass": obj.mass, "evaluated": grasps.evaluated, "plan_time": t_plan,
            "scene_time": t_build, "grasps": rows, "measure": measure,
            "rerank_time": grasps.simulation_time}


def held_table(data: list[dict]) -> None:
    print("| hand | set | object | grasps | held (all 6) | share | median largest push held (N) | s / grasp |")
    print("|---|---|---|---:|---:|---:|---:|---:|")
    for d in data:
        g = d["grasps"]
        held = sum(r["held"] for r in g)
        md = [r["max_disturbance"] for r in g if r["max_disturbance"] is not None]
        med = f"{np.median(md):.2f}" if md else "-"
        st = f"{np.mean([r['elapsed'] for r in g]):.2f}" if g else "-"
        share = f"{held / len(g):.0%}" if g else "-"
        print(f"| {d['hand']} | {d['set']} | {d['object']} | {len(g)} | {held} | {share} | {med} | {st} |")
    print()
    print("| hand | set | objects | objects with grasps | top grasps | held | share | s / grasp (median) |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    keys = sorted({(d["hand"], d["set"]) for d in data})
    for hand, s in keys + sorted({(d["hand"], "all") for d in data}):
        sel = [d for d in data if d["hand"] == hand and (s == "all" or d["set"] == s)]
        g = [r for d in sel for r in d["grasps"]]
        held = sum(r["held"] for r in g)
        st = np.median([r["elapsed"] for r in g]) if g else float("nan")
        share = f"{held / len(g):.0%}" if g else "-"
        print(f"| {hand} | {s} | {len(sel)} | {sum(1 for d in sel if d['grasps'])} | {len(g)} | {held} | "
              f"{share} | {st:.2f} |")
    print()


def correlation_table(data: list[dict]) -> None:
    from scipy.stats import spearmanr

    g = [r for d in data for r in d["grasps"]]
    targets = [("largest push held", "max_force_multiple"), ("OWS disturbances held", "ows_share"),
               ("directions held", "held_directions")]
    print("Spearman rank correlation with the simulated robustness (every simulated grasp):\n")
    print("| measure | " + " | ".join(t for t, _ in targets) + " |")
    print("|---|" + "---:|" * len(targets))
    cols = [(m, lambda r, m=m: r["qualities"].get(m)) for m in MEASURES]
    cols.append(("least force (-)", lambda r: -r["max_force"] if r["max_force"] is not None else None))
    for name, get in cols:
        cells = []
        for _, key in targets:
            pairs = [(get(r), r[key]) for r in g if get(r) is not None and r[key] is not None]
            if len(pairs) < 5:
                cells.append("-")
                continue
            x, y = np.array(pairs, float).T
            rho, p = spearmanr(x, y)
            cells.append(f"{rho:+.2f} (p {p:.2g}, n {len(pairs)})")
        print(f"| {name} | " + " | ".join(cells) + " |")
    print()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--hands", nargs="*", default=["dlr_hand_ii"])
    ap.add_argument("--objects", nargs="*", default=None, help="bundled objects (default: all)")
    ap.add_argument("--irregular", type=int, default=20, help="generated irregular objects (default 20)")
    ap.add_argument("--evaluations", type=int, default=400, help="candidates per object (default 400)")
    ap.add_argument("--top", type=int, default=5)
    ap.add_argument("--rerank", action="store_true", help="simulate.rerank: re-rank the best 3 x top in MuJoCo")
    ap.add_argument("--bisect", action="store_true", help="also the largest push held (bisection)")
    ap.add_argument("--ows", type=int, default=0, help="random OWS disturbances per grasp")
    ap.add_argument("--compare-screwdriver", action="store_true")
    ap.add_argument("--json", default=None, help="write every measurement to this file")
    ap.add_argument("--from-json", default=None, help="print the tables of an earlier --json")
    ap.add_argument("--speed", action="store_true", help="time verification (see above) instead")
    ap.add_argument("--pools", default=None, help="with --speed: a directory caching the planned pools")
    ap.add_argument("--workers", type=int, default=2, help="with --speed: worker processes (default 2)")
    args = ap.parse_args()
    if args.speed:
        speed(args)
        return
    if args.from_json:
        doc = json.load(open(args.from_json))
        held_table(doc["data"])
        correlation_table(doc["data"])
        if doc.get("screwdriver"):
            screwdriver_table(doc["screwdriver"])
        return
    objects = [("library", GraspObject.load(n)) for n in (args.objects if args.objects is not None else library_objects())]
    objects += [("generated", o) for o in irregular_set(args.irregular, seed=0)] if args.irregular else []
    data = []
    print(f"## Simulation: top {args.top} grasps, {args.evaluations} candidates per object, seed 0"
          f"{', re-ranked in MuJoCo' if args.rerank else ''}\n")
    for hname in args.hands:
        hand = Hand.load(hname)
        for s, obj in objects:
            d = run_object(hand, obj, args)
            d.update(hand=hname, set=s)
            data.append(d)
            print(f"  {hname} {obj.name}: {sum(r['held'] for r in d['grasps'])}/{len(d['grasps'])} held", flush=True)
    print()
    held_table(data)
    correlation_table(data)
    screw = None
    if args.compare_screwdriver:
        screw = []
        hand = Hand.load(args.hands[0])
        obj = GraspObject.load("screwdriver")
        for measure in ("qm_bf", "inscribed_ball"):
            d = run_object(hand, obj, args, measure=measure)
            screw.append(d)
        screwdriver_table(screw)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"args": vars(args), "data": data, "screwdriver": screw}, fh, indent=1, default=float)


def speed(args) -> None:
    import math
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_robust_pool import plan_pool

    from handplanner.generated import irregular

    noise = (0.005, math.radians(5.0))
    print("| hand | grasps | what | s per grasp, median | p90 |")
    print("|---|---:|---|---:|---:|")
    walls = []
    for hname in args.hands:
        hand = Hand.load(hname)
        objs = [GraspObject.load(n) for n in library_objects()] + [irregular(5000 + i) for i in range(10)]
        grasps, objects = [], []
        for obj in objs:
            pool = plan_pool(hand, obj, cache=args.pools)
            grasps += pool
            objects += [obj] * len(pool)
        for label, kw in (("6-direction test", {}), ("with 8 noise trials", dict(pose_noise=noise, trials=8))):
            runs = {}
            for w in (1, args.workers):
                t0 = time.perf_counter()
                results = simulate(grasps, objects, hand, mass=0.1, workers=w, **kw)
                runs[w] = (time.perf_counter() - t0, results)
            t = np.array([r.elapsed for r in runs[1][1]])  # the serial run's own seconds per grasp
            print(f"| {hname} | {len(grasps)} | {label}, one core | {np.median(t):.3f} | {np.percentile(t, 90):.3f} |",
                  flush=True)
            same = sum({**a.to_dict(), "elapsed": 0} == {**b.to_dict(), "elapsed": 0}
                       for a, b in zip(runs[1][1], runs[args.workers][1]))
            walls.append((hname, len(grasps), label, runs[1][0], runs[args.workers][0], same))
    print(f"\n| hand | grasps | what | wall s per grasp, 1 process | {args.workers} processes | speed-up | "
          "results equal to serial |")
    print("|---|---:|---|---:|---:|---:|---:|")
    for hname, n, label, t1, tw, same in walls:
        print(f"| {hname} | {n} | {label} | {t1 / n:.3f} | {tw / n:.3f} | {t1 / tw:.2f} x | {same} of {n} |")


def screwdriver_table(rows: list[dict]) -> None:
    print("Screwdriver: grasps planned for QM_BF vs for the inscribed ball (same search, same budget)\n")
    print("| planned for | grasps | held (all 6) | median largest push held (N) | median OWS share held |")
    print("|---|---:|---:|---:|---:|")
    for d in rows:
        g = d["grasps"]
        md = [r["max_disturbance"] for r in g if r["max_disturbance"] is not None]
        ow = [r["ows_share"] for r in g if r["ows_share"] is not None]
        print(f"| {d['measure']} | {len(g)} | {sum(r['held'] for r in g)} | "
              f"{np.median(md) if md else float('nan'):.2f} | {np.median(ow) if ow else float('nan'):.2f} |")
    print()


if __name__ == "__main__":
    main()
