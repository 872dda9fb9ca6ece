"""Benchmark: how far can ranking the search's grasps go toward holding under pose error?

    python benchmarks/bench_robust_pool.py [--hand dlr_hand_ii] [--library] [--generated 10] [--seed 5000] [--mass 0.1|own]
        [--precision 12] [--power 6] [--json pool.json]
    python benchmarks/bench_robust_pool.py --from-json pool.json     # the tables again

For each object, a pool of distinct grasps: the search's best ``--precision``
of the "precision4" preshape and ``--power`` of "power" (``--hand``, default
the DLR Hand II; seed 0, 300 candidates each). Every grasp of the pool is replayed in MuJoCo in 8
noise trials at 5 mm / 5 deg (handplanner.noise, seed 0; DexGraspBench's
6-direction test, the object at ``--mass``). Then, per object, the mean share
of trials held by the 5 grasps a rule picks from the pool:

- ``search``: the precision4 search's own first 5 (what plan() returns);
- ``power``: the power search's first 5;
- each measure's top 5 over the whole pool (and ``|precision``: over the
  precision4 grasps only): QM_BF, the inscribed ball, the L1 epsilon, the
  force optimisation's least force, the number of contacts, the rotation
  under the push of the linear compliant-grasp model
  (bench_robust.rotation_under_push), and the object's rotation while the
  hand closed in MuJoCo at the nominal pose (a simulated measure);
- ``the better search``: per object, whichever of the two searches' first 5
  held more trials (the ceiling of choosing a preshape per object);
- ``best 5``: the 5 with the most trials held, chosen on the same trials
  (an optimistic ceiling of any ranking of this pool).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_robust import rotation_under_push  # noqa: E402

from handplanner import Grasp, GraspObject, Hand  # noqa: E402
from handplanner.generated import irregular  # noqa: E402
from handplanner.objects import library_objects  # noqa: E402
from handplanner.planner import plan  # noqa: E402
from handplanner.simulate import simulate  # noqa: E402

MEASURES = ("qm_bf", "inscribed_ball", "epsilon_l1", "least_force", "contacts", "stiff_rotation",
            "squeeze_depth", "closing_rotation")
NOISE = (0.005, math.radians(5.0))


def plan_pool(hand, obj, precision: int = 12, power: int = 6, cache: str | None = None) -> list:
    """The pool: the search's best ``precision`` grasps of "precision4" and
    ``power`` of "power" (seed 0, 300 candidates each). With ``cache`` (a
    directory, ``--pools``) the pool is read from there when it was planned
    before and written there otherwise (delete it when the planner changes)."""
    path = None if cache is None else Path(cache) / f"{hand.name}-{obj.name}-{precision}-{power}.json"
    if path is not None and path.is_file():
        return [Grasp.from_dict(d) for d in json.loads(path.read_text())]
    pool = []
    for preshape, n in (("precision4", precision), ("power", power)):
        if n and preshape in hand.preshapes:
            pool += list(plan(obj, hand, n, time_budget=1e6, seed=0, evaluations=300, preshapes=[preshape]))
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps([g.to_dict() for g in pool]))
    return pool


def run_objects(args, run_object, report_rows) -> None:
    """Plan and measure every object of ``args`` (``--library``,
    ``--generated N`` from ``--seed``) with ``run_object(hand, obj, args)``,
    saving the rows after each object (``--json``), then ``report_rows``."""
    hand = Hand.load(args.hand)
    objects = [GraspObject.load(n) for n in library_objects()] if args.library else []
    objects += [irregular(args.seed + i) for i in range(args.generated)]
    rows: list[dict] = []
    for obj in objects:
        rows += run_object(hand, obj, args)
        print(f"{obj.name}: {sum(r['object'] == obj.name for r in rows)} grasps", flush=True)
        if args.json:
            with open(args.json, "w") as fh:
                json.dump(rows, fh, indent=1)
    if rows:
        report_rows(rows)


def run_object(hand, obj, args) -> list[dict]:
    mass = None if args.mass == "own" else float(args.mass)
    pool = plan_pool(hand, obj, args.precision, args.power, cache=args.pools)
    if not pool:
        return []
    sims = simulate(pool, obj, hand, mass=mass, pose_noise=NOISE, trials=8)
    rows = []
    for i, (g, s) in enumerate(zip(pool, sims)):
        rows.append({"object": obj.name, "rank": i, "preshape": g.preshape, "held": bool(s.held),
                     "held_share": float(s.held_share), "qm_bf": g.qualities["qm_bf"],
                     "inscribed_ball": g.qualities["inscribed_ball"], "epsilon_l1": g.qualities["epsilon_l1"],
                     "least_force": -g.forces["max_force"], "contacts": len(g.contacts),
                     "stiff_rotation": -rotation_under_push(hand, obj, g, mass),
                     "squeeze_depth": g.qualities["squeeze_depth"],
                     "closing_rotation": -float(s.closing_rotation)})
    return rows


def _top(rows: list[dict], key: str, k: int = 5) -> float:
    if not rows:
        return float("nan")
    best = sorted(rows, key=lambda r: -r[key])[:k]
    return float(np.mean([r["held_share"] for r in best]))


def report(rows: list[dict]) -> None:
    objects = list(dict.fromkeys(r["object"] for r in rows))
    rules: dict[str, list[float]] = {}
    for o in objects:
        g = [r for r in rows if r["object"] == o]
        prec = [r for r in g if r["preshape"] == "precision4"]
        power = [r for r in g if r["preshape"] == "power"]
        got = {"search (precision4, plan's order)": float(np.mean([r["held_share"] for r in prec[:5]])) if prec
               else float("nan"),
               "power search's order": float(np.mean([r["held_share"] for r in power[:5]])) if power
               else float("nan")}
        got["the better search per object (chosen on the same trials)"] = float(np.nanmax(
            [got["search (precision4, plan's order)"], got["power search's order"]]))
        for m in MEASURES:
            got[f"{m}, whole pool"] = _top(g, m)
            got[f"{m}, precision4 only"] = _top(prec, m)
        got["best 5 (chosen on the same trials)"] = _top(g, "held_share")
        for k, v in got.items():
            rules.setdefault(k, []).append(v)
    print(f"\n{len(objects)} objects, {len(rows)} grasps; mean share of the 8 trials held by the 5 grasps a rule picks")
    print("\n| rule | trials held (mean over objects) | objects |")
    print("|---|---:|---:|")
    for k, v in rules.items():
        v = np.asarray(v, float)
        print(f"| {k} | {np.nanmean(v):.0%} | {int(np.sum(np.isfinite(v)))} |")


def object_arguments(doc: str) -> argparse.ArgumentParser:
    """The options of run_objects: --hand, --library, --generated, --seed,
    --json, --from-json."""
    ap = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    ap.add_argument("--hand", default="dlr_hand_ii")
    ap.add_argument("--library", action="store_true")
    ap.add_argument("--generated", type=int, default=0)
    ap.add_argument("--seed", type=int, default=5000, help="first seed of the generated objects")
    ap.add_argument("--json", default=None, help="write the rows to this file (after every object)")
    ap.add_argument("--from-json", default=None, help="print the tables of an earlier --json")
    ap.add_argument("--pools", default=None, help="a directory caching the planned pools (re-runs only simulate)")
    return ap


def main() -> None:
    ap = object_arguments(__doc__)
    ap.add_argument("--mass", default="0.1")
    ap.add_argument("--precision", type=int, default=12)
    ap.add_argument("--power", type=int, default=6)
    args = ap.parse_args()
    if args.from_json:
        with open(args.from_json) as fh:
            report(json.load(fh))
        return
    run_objects(args, run_object, report)


if __name__ == "__main__":
    main()
