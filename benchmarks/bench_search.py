"""Benchmark of the search on meshes nobody here made (issue 15): prints markdown tables.

    python benchmarks/bench_search.py [--generated 50] [--seed 0] [--library] [--scan]
        [--candidates 200] [--time 60] [--simulate 5] [--baseline] [--part K/N] [--json out.json]
    python benchmarks/bench_search.py --from-json a.json [b.json ...]     # the tables again (parts merged)

Object sets: ``--generated N`` irregular unions of primitives
(:func:`handplanner.generated.irregular_set`, seeds ``seed * 1000 + i``;
the search was developed on other seeds, see the README), ``--library``
the bundled objects, ``--scan`` scan-like copies of them
(:func:`handplanner.generated.scan_like`: normal noise, re-meshed).

- ``--candidates C``: plan with a budget of C candidates (seed 0; counted in
  candidates so that machine speed does not matter): whether a valid grasp
  is found, at which candidate, valid grasps, ms per candidate (one core).
  ``--baseline`` also runs the random-posture search alone
  (``PlanOptions(proposals=False)``, the search before issue 15).
- ``--time T``: plan for T seconds (one core): distinct valid grasps,
  valid grasps per core-hour; with ``--simulate K`` the best 3 K distinct
  grasps are replayed in MuJoCo (:func:`handplanner.simulate.simulate`),
  and the next 3 K while fewer than K of those replayed hold (up to
  SIMULATE_ROUNDS pools, as ``simulate.rerank`` does), and the share of
  the top K that hold is reported by QM_BF rank ("analytic"), after
  ``simulate.rerank``'s re-ranking ("re-ranked") and from the first
  pool alone ("re-ranked, one pool": the re-ranking before
  SIMULATE_ROUNDS).
- ``--part K/N``: only every N-th object starting at K (to run parts on
  several cores; merge with ``--from-json``).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from handplanner import GraspObject, Hand
from handplanner.generated import irregular_set, scan_like
from handplanner.objects import library_objects
from handplanner.planner import PlanOptions, plan
from handplanner.simulate import SIMULATE_POOL, SIMULATE_ROUNDS


def objects(args) -> list[tuple[str, GraspObject]]:
    out = []
    if args.generated:
        out += [("generated", o) for o in irregular_set(args.generated, seed=args.seed)]
    if args.library:
        out += [("library", GraspObject.load(n)) for n in library_objects()]
    if args.scan:
        out += [("scan-like", scan_like(GraspObject.load(n), seed=0)) for n in library_objects()]
    if args.part:
        k, n = (int(v) for v in args.part.split("/"))
        out = out[k::n]
    return out


def run_candidates(hand, obj, budget: int, proposals: bool) -> dict:
    r = plan(obj, hand, n=1000, time_budget=10_000.0, seed=0, evaluations=budget,
             options=PlanOptions(proposals=proposals))
    return {"first_valid": r.first_valid, "valid": r.valid, "distinct": len(r), "evaluated": r.evaluated,
            "elapsed": r.elapsed, "reasons": r.reasons, "starts": r.starts, "slides": r.slides}


def run_time(hand, obj, seconds: float, top: int) -> dict:
    r = plan(obj, hand, n=1000, time_budget=seconds, seed=0)
    out = {"distinct": len(r), "valid": r.valid, "evaluated": r.evaluated, "elapsed": r.elapsed,
           "first_valid": r.first_valid, "time_to_first": r.time_to_first, "slides": r.slides}
    if top and len(r):
        from handplanner.simulate import simulate

        size = SIMULATE_POOL * top
        t0 = time.perf_counter()
        pool, res = [], []
        # rerank's rounds: the next pool while fewer than top of those replayed hold
        for i in range(0, min(len(r), SIMULATE_ROUNDS * size), size):
            batch = list(r[i:i + size])
            pool += batch
            res += simulate(batch, obj, hand)
            if sum(x.held for x in res) >= top:
                break
        held = [bool(x.held) for x in res]
        dirs = [int(x.held_directions) for x in res]
        # rerank's order: holding first, then directions held, then QM_BF (the pool's order)
        order = sorted(range(len(pool)), key=lambda i: (-int(held[i]), -dirs[i], i))
        first = held[:size]
        out.update({"analytic_held": sum(held[:top]), "analytic_n": min(top, len(pool)),
                    "reranked_held": sum(held[i] for i in order[:top]), "reranked_n": min(top, len(pool)),
                    # one pool only (before SIMULATE_ROUNDS): the best of the first size
                    "reranked1_held": sum(sorted(first, reverse=True)[:top]),
                    "pool_held": sum(first), "pool_n": len(first), "simulated": len(pool),
                    "sim_time": time.perf_counter() - t0})
    return out


def tables(rows: list[dict]) -> None:
    sets = list(dict.fromkeys(r["set"] for r in rows))
    cand = [r for r in rows if "candidates" in r]
    if cand:
        budget = cand[0]["budget"]
        print(f"## Within {budget} candidates (DLR Hand II, seed 0)\n")
        print("| set | search | objects | valid grasp found | median first valid | 90th pct | worst | "
              "valid / candidate | ms / candidate | valid / core-hour |")
        print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|")
        for s in sets:
            for kind in ("candidates", "baseline"):
                rs = [r[kind] for r in cand if r["set"] == s and kind in r]
                if not rs:
                    continue
                f = np.array([x["first_valid"] if x["first_valid"] is not None else np.inf for x in rs], float)
                found = int(np.isfinite(f).sum())
                ev = sum(x["evaluated"] for x in rs)
                valid = sum(x["valid"] for x in rs)
                el = sum(x["elapsed"] for x in rs)
                med = np.median(f)
                p90 = np.percentile(f, 90)
                fmt = lambda v: f"{v:.0f}" if np.isfinite(v) else "none"
                name = "contact-first + walks + random" if kind == "candidates" else "random postures (before)"
                print(f"| {s} | {name} | {len(rs)} | {found} ({found / len(rs):.0%}) | {fmt(med)} | {fmt(p90)} | "
                      f"{fmt(np.max(f))} | {valid / ev:.3f} | {1e3 * el / ev:.1f} | {valid / el * 3600:,.0f} |")
        print()
        reasons = {}
        for r in cand:
            for k, v in r["candidates"]["reasons"].items():
                reasons.setdefault(r["set"], {}).setdefault(k, 0)
                reasons[r["set"]][k] += v
        print("Rejections (contact-first search, share of all candidates):\n")
        for s, d in reasons.items():
            ev = sum(r["candidates"]["evaluated"] for r in cand if r["set"] == s)
            top = sorted(d.items(), key=lambda kv: -kv[1])[:6]
            print(f"- {s}: " + ", ".join(f"{k} {v / ev:.0%}" for k, v in top))
        print()
    timed = [r for r in rows if "timed" in r]
    if timed:
        secs = timed[0]["seconds"]
        print(f"## {secs:.0f} s of search per object (one core, seed 0)\n")
        print("| set | objects | distinct valid: min | median | objects with >= 20 | candidates / object | "
              "valid / core-hour | top 5 held (analytic) | top 5 held (re-ranked) | re-ranked, one pool | "
              "first pool held | replayed / object |")
        print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
        for s in sets:
            rs = [r["timed"] for r in timed if r["set"] == s]
            if not rs:
                continue
            d = np.array([x["distinct"] for x in rs])
            valid = sum(x["valid"] for x in rs)
            el = sum(x["elapsed"] for x in rs)
            sims = [x for x in rs if "analytic_held" in x]

            def share(key, n_key=None):
                h = sum(x[key + "_held"] for x in sims)
                n = sum(x[(n_key or key) + "_n"] for x in sims)
                return f"{h}/{n} ({h / n:.0%})" if n else "-"

            # older records (before SIMULATE_ROUNDS) replayed one pool: their re-ranked is the one-pool figure
            for x in sims:
                x.setdefault("reranked1_held", x["reranked_held"])
                x.setdefault("simulated", x["pool_n"])
            replayed = np.mean([x["simulated"] for x in sims]) if sims else float("nan")

            print(f"| {s} | {len(rs)} | {d.min()} | {np.median(d):.0f} | {(d >= 20).sum()} | "
                  f"{np.mean([x['evaluated'] for x in rs]):,.0f} | {valid / el * 3600:,.0f} | {share('analytic')} | "
                  f"{share('reranked')} | {share('reranked1', 'reranked')} | {share('pool')} | {replayed:.1f} |")
        print()
        print("| set | object | distinct valid | first valid (candidate) | top 5 held (analytic) | re-ranked | replayed |")
        print("|---|---|---:|---:|---:|---:|---:|")
        for r in timed:
            x = r["timed"]
            a = f"{x['analytic_held']}/{x['analytic_n']}" if "analytic_held" in x else "-"
            b = f"{x['reranked_held']}/{x['reranked_n']}" if "reranked_held" in x else "-"
            print(f"| {r['set']} | {r['object']} | {x['distinct']} | {x['first_valid']} | {a} | {b} | "
                  f"{x.get('simulated', x.get('pool_n', '-'))} |")
        print()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--hand", default="dlr_hand_ii")
    ap.add_argument("--generated", type=int, default=50, help="generated irregular objects (default 50; 0: none)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the generated set (default 0)")
    ap.add_argument("--library", action="store_true", help="also the bundled objects")
    ap.add_argument("--scan", action="store_true", help="also scan-like copies of the bundled objects")
    ap.add_argument("--candidates", type=int, default=200, help="candidate budget (0: skip; default 200)")
    ap.add_argument("--baseline", action="store_true", help="also the random-posture search (proposals=False)")
    ap.add_argument("--time", type=float, default=0.0, help="seconds of search per object (0: skip)")
    ap.add_argument("--simulate", type=int, default=0, help="with --time: replay the top K (and 3 K) in MuJoCo")
    ap.add_argument("--part", default=None, help="K/N: every N-th object from K")
    ap.add_argument("--json", default=None)
    ap.add_argument("--from-json", nargs="*", default=None)
    args = ap.parse_args()
    if args.from_json:
        rows = []
        for f in args.from_json:
            with open(f) as fh:
                rows += json.load(fh)
        tables(rows)
        return
    hand = Hand.load(args.hand)
    rows = []
    for kind, obj in objects(args):
        row = {"set": kind, "object": obj.name, "extents": [float(v) for v in obj.extents]}
        if args.candidates:
            row["budget"] = args.candidates
            row["candidates"] = run_candidates(hand, obj, args.candidates, True)
            if args.baseline:
                row["baseline"] = run_candidates(hand, obj, args.candidates, False)
        if args.time:
            row["seconds"] = args.time
            row["timed"] = run_time(hand, obj, args.time, args.simulate)
        rows.append(row)
        print(json.dumps({k: row[k] for k in row if k not in ("extents",)}, default=str)[:300], flush=True)
        if args.json:
            with open(args.json, "w") as fh:
                json.dump(rows, fh, indent=1, default=str)
    tables(rows)


if __name__ == "__main__":
    main()
