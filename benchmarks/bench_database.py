"""Benchmark of the grasp database build (issue 7): prints a markdown table.

    python benchmarks/bench_database.py [--objects cube sphere ...] [--evaluations 1200]
                                        [--grasps 10] [--workers 1 2] [--dask 2]

Builds a fresh database of the bundled objects (default: all of objects/)
once per worker count, and once on a Dask LocalCluster (``--dask N`` worker
processes of one thread; 0 skips it), and reports: wall time, CPU-core
seconds (wall x workers: the cores the build occupies, worker and cluster
start-up included), valid grasps (before distinctness, as in
bench_planner.py) and distinct stored grasps per CPU-core-hour, and the
overhead of the single writer: time in its SQLite transactions against the
summed planning time. The default run takes about 4 minutes on 2 cores.

    python benchmarks/bench_database.py --verify --generated 10 --grasps 5000 --time 20 --workers 2

``--verify``: what a database of verified grasps costs, as a user builds it:
``handplanner db build --simulate`` on ``--generated`` irregular objects
(seeds 5000-, never tuned on; written as STL files) with ``--grasps`` and
``--time`` per object and ``--workers`` processes for the planning and then
the simulation (the decompositions made first and not counted: they are
cached per mesh): planned and verified grasps, the share that holds, and
verified and holding grasps per CPU-core-hour (wall time x workers, both
phases), next to BODex's published throughput.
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
    ap.add_argument("--objects", nargs="*", default=None, help="bundled object names (default: all of objects/)")
    ap.add_argument("--evaluations", type=int, default=1200, help="candidate budget per object (deterministic)")
    ap.add_argument("--grasps", type=int, default=10, help="distinct grasps per object")
    ap.add_argument("--time", type=float, default=60.0, help="time cap per object [s]")
    ap.add_argument("--workers", type=int, nargs="*", default=[1, 2])
    ap.add_argument("--dask", type=int, default=2, help="Dask LocalCluster workers (0: no Dask row)")
    ap.add_argument("--verify", action="store_true", help="db build --simulate on generated objects (see above)")
    ap.add_argument("--generated", type=int, default=10, help="with --verify: generated objects (default 10)")
    args = ap.parse_args()
    if args.verify:
        verify(args)
        return
    args.objects = args.objects or sorted(p.stem for p in objects_dir().glob("*.stl"))
    paths = [str(objects_dir() / f"{n}.stl") for n in args.objects]
    print(f"{len(paths)} objects ({', '.join(args.objects)}), {args.evaluations} candidates and up to "
          f"{args.grasps} grasps each, dlr_hand_ii\n")
    print("| backend | workers | wall s | CPU-core s | valid grasps | stored grasps | valid / core-hour | stored / core-hour "
          "| planning s (sum) | writer s | writer / planning | same grasps as 1 worker |")
    print("|:---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|:---:|")
    reference = None
    with tempfile.TemporaryDirectory() as tmp:
        runs = [("processes" if w > 1 else "serial", w) for w in args.workers]
        runs += [("dask", args.dask)] if args.dask > 0 else []
        for backend, w in runs:
            out = Path(tmp) / f"{backend}{w}.sqlite"
            t0 = time.perf_counter()
            if backend == "dask":
                from distributed import LocalCluster

                with LocalCluster(n_workers=w, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
                    rep = build(paths, out, n=args.grasps, time_budget=args.time,
                                evaluations=args.evaluations, scheduler=cluster.scheduler_address)
            else:
                rep = build(paths, out, n=args.grasps, time_budget=args.time, evaluations=args.evaluations,
                            workers=w)
            wall = time.perf_counter() - t0
            con = sqlite3.connect(out)
            valid = con.execute("SELECT coalesce(sum(valid), 0) FROM tasks").fetchone()[0]
            rows = con.execute("SELECT o.path, g.rank, g.pose, g.qualities FROM grasps g JOIN objects o "
                               "ON o.id = g.object_id ORDER BY o.path, g.rank").fetchall()
            con.close()
            reference = rows if reference is None else reference
            core_h = wall * rep.workers / 3600
            print(f"| {rep.backend} | {rep.workers} | {wall:.1f} | {wall * rep.workers:.1f} | {valid} | {len(rows)} | "
                  f"{valid / core_h:,.0f} | {len(rows) / core_h:,.0f} | {rep.plan_seconds:.1f} | "
                  f"{rep.write_seconds:.4f} | {rep.write_seconds / rep.plan_seconds:.2e} | "
                  f"{'yes' if rows == reference else 'NO'} |", flush=True)


def verify(args) -> None:
    from handplanner.database import simulate_database
    from handplanner.decomposition import convex_parts
    from handplanner.generated import irregular

    workers = max(args.workers)
    with tempfile.TemporaryDirectory() as tmp:
        paths = []
        for i in range(args.generated):
            obj = irregular(5000 + i)
            path = Path(tmp) / f"{obj.name}.stl"
            obj.mesh.export(path)
            paths.append(str(path))
            convex_parts(obj.mesh, name=obj.name)  # cached: a database's meshes are decomposed once
        out = Path(tmp) / "verified.sqlite"
        t0 = time.perf_counter()
        rep = build(paths, out, n=args.grasps, time_budget=args.time, workers=workers)
        t1 = time.perf_counter()
        rs = simulate_database(out, run=rep.run_id, workers=workers)
        t2 = time.perf_counter()
        con = sqlite3.connect(out)
        per_object = con.execute("SELECT plan_seconds FROM tasks ORDER BY path").fetchall()
        con.close()
    plan_core, sim_core = (t1 - t0) * rep.workers, (t2 - t1) * workers
    core_h = (plan_core + sim_core) / 3600
    print(f"db build --simulate: {args.generated} generated objects (5000-{5000 + args.generated - 1}), "
          f"--grasps {args.grasps} --time {args.time:g}, {workers} workers, DLR Hand II\n")
    print("| stored grasps | planning wall s | planning core-s (the workers' own) | verification wall s | "
          "verified / core-hour | held | holding / core-hour | planned / core-hour (no verification) |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|")
    print(f"| {rep.grasps} | {t1 - t0:.0f} | {plan_core:.0f} ({rep.plan_seconds:.0f}) | {t2 - t1:.0f} | "
          f"{rs['simulated'] / core_h:,.0f} | {rs['held'] / max(rs['simulated'], 1):.0%} | {rs['held'] / core_h:,.0f} | "
          f"{rep.grasps / (plan_core / 3600):,.0f} |")
    print(f"\nseconds per object's planning task: {', '.join(f'{s:.0f}' for (s,) in per_object)}")
    print("\nBODex (DexGraspBench, one RTX 3090): 49.8-61.5 grasps/s at 76-80 % success, "
          "about 180,000-220,000 grasps per GPU-hour")


if __name__ == "__main__":
    main()
