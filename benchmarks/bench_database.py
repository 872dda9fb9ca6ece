"""Benchmark of the grasp database build (issue 7): prints a markdown table.

    python benchmarks/bench_database.py [--objects cube sphere ...] [--evaluations 400]
                                        [--grasps 10] [--workers 1 2]

Builds a fresh database of a few bundled objects once per worker count and
reports: wall time, CPU-core seconds (wall x workers: the cores the build
occupies, including worker start-up), valid grasps (before distinctness,
as in bench_planner.py) and distinct stored grasps per CPU-core-hour, and
the overhead of the single writer: time in its SQLite transactions against
the summed planning time. The default run takes about 1.5 minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import sqlite3
import tempfile
import time
from pathlib import Path

from handplanner.database import build
from handplanner.objects import objects_dir


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--objects", nargs="*", default=["cube", "sphere", "box", "cylinder", "bottle", "mug"])
    ap.add_argument("--evaluations", type=int, default=1200, help="candidate budget per object (deterministic)")
    ap.add_argument("--grasps", type=int, default=10, help="distinct grasps per object")
    ap.add_argument("--time", type=float, default=60.0, help="time cap per object [s]")
    ap.add_argument("--workers", type=int, nargs="*", default=[1, 2])
    args = ap.parse_args()
    paths = [str(objects_dir() / f"{n}.stl") for n in args.objects]
    print(f"{len(paths)} objects ({', '.join(args.objects)}), {args.evaluations} candidates and up to "
          f"{args.grasps} grasps each, dlr_hand_ii\n")
    print("| workers | wall s | CPU-core s | valid grasps | stored grasps | valid / core-hour | stored / core-hour "
          "| planning s (sum) | writer s | writer / planning | same grasps as 1 worker |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|:---:|")
    reference = None
    with tempfile.TemporaryDirectory() as tmp:
        for w in args.workers:
            out = Path(tmp) / f"w{w}.sqlite"
            t0 = time.perf_counter()
            rep = build(paths, out, grasps=args.grasps, time_budget=args.time, evaluations=args.evaluations,
                        workers=w)
            wall = time.perf_counter() - t0
            con = sqlite3.connect(out)
            valid = con.execute("SELECT coalesce(sum(valid), 0) FROM tasks").fetchone()[0]
            rows = con.execute("SELECT o.path, g.rank, g.pose, g.qualities FROM grasps g JOIN objects o "
                               "ON o.id = g.object_id ORDER BY o.path, g.rank").fetchall()
            con.close()
            reference = rows if reference is None else reference
            core_h = wall * rep.workers / 3600
            print(f"| {rep.workers} | {wall:.1f} | {wall * rep.workers:.1f} | {valid} | {len(rows)} | "
                  f"{valid / core_h:,.0f} | {len(rows) / core_h:,.0f} | {rep.plan_seconds:.1f} | "
                  f"{rep.write_seconds:.4f} | {rep.write_seconds / rep.plan_seconds:.2e} | "
                  f"{'yes' if rows == reference else 'NO'} |", flush=True)


if __name__ == "__main__":
    main()
