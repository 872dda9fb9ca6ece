"""The ``handplanner`` command line: a thin layer over the public API."""

from __future__ import annotations

import argparse
import logging
import math
import os
import sys
from pathlib import Path

import numpy as np

from .errors import HandplannerError, InputError


def _fmt(value, width: int) -> str:
    return f"{value:{width}.4f}" if value is not None else f"{'-':>{width}s}"


#: --tws: the task wrench space specs (handplanner.tws.parse).
TWS_HELP = ("task wrench space to rank by: ows, ball, gravity, torque:AXIS:NM (AXIS x|y|z|ax,ay,az), "
            "force:X,Y,Z:N[@PX,PY,PZ] or a .json file (handplanner tws --out)")


def _writable(path: str | None, option: str) -> None:
    """Fail fast: an output file the run could not write is said before the
    run starts (its directory exists and is writable, it is not a directory)."""
    if not path:
        return
    p = Path(path).expanduser()
    parent = p.parent
    if p.is_dir():
        raise InputError(f"{option} {path}: is a directory; give a file name")
    if not parent.is_dir():
        raise InputError(f"{option} {path}: the directory {parent} does not exist")
    if (p.exists() and not os.access(p, os.W_OK)) or not os.access(parent, os.W_OK):
        raise InputError(f"{option} {path}: not writable")


def _cmd_plan(args: argparse.Namespace) -> None:
    import json

    from .hand import Hand
    from .objects import GraspObject
    from .planner import PlanOptions, plan

    _writable(args.out, "--out")
    obj = GraspObject.load(args.object, scale=args.scale)
    hand = Hand.load(args.hand)
    interactive = sys.stderr.isatty()

    def progress(state: dict) -> None:
        line = (
            f"\rsearching {state['elapsed']:5.1f}/{args.time:.0f} s  candidates {state['evaluated']:6d}  "
            f"valid {state['valid']:5d}  distinct {state['distinct']:3d}  best QM_BF {state['best']:.4f}"
        )
        if interactive:
            print(line, end="", file=sys.stderr, flush=True)

    noise = _trial_noise(args, with_simulate=True)
    world = None
    if args.pose is not None and not args.on_table:
        raise InputError("--pose K: give --on-table too (the object's stable pose on the table)")
    if args.approach is not None and not args.on_table:
        raise InputError("--approach: give --on-table too (approach directions are in the table's frame)")
    if args.on_table:
        from .world import World

        world = World.on_table(obj, 0 if args.pose is None else args.pose)
    if args.simulate:
        from . import simulate  # fail fast: a missing sim extra is said before the search
        simulate.check_available()
    grasps = plan(obj, hand, args.n, time_budget=args.time, evaluations=args.evaluations, seed=args.seed,
                  mu=args.mu, preshapes=args.preshape, progress=progress, rank_by=args.rank_by,
                  options=PlanOptions(exact_hull=args.exact), scene=world,
                  approach=args.approach if world is not None else None, robust=not args.no_robust)
    if world is not None:
        print(f"on a table in its stable pose {world.stable_pose} (probability {world.stable_probability:.2f}): "
              "every link 5 mm clear of the table")
    if interactive:
        print(file=sys.stderr)
    if args.simulate:
        simulate.rerank(grasps, trials=args.trials, pose_noise=noise)
    if grasps.warmup > 1.0:  # the first run on this installation: numba compiled the kernels
        print(f"(compiled the planner's kernels first: {grasps.warmup:.0f} s, once per installation)")
    print(
        f"{obj.name} with {hand.name}: {len(grasps)} distinct valid grasps from {grasps.evaluated} candidates "
        f"in {grasps.elapsed:.1f} s (first valid after "
        + (f"{grasps.time_to_first:.2f} s)" if grasps.time_to_first is not None else "-)")
    )
    if args.simulate:
        what = ("'held' = lifted 10 cm off the table and held" if world is not None
                else "'held' = held in all 6 push directions")
        print(f"(re-ranked in MuJoCo: {grasps.simulated} grasps replayed in {grasps.simulation_time:.1f} s; "
              + what + (f"; trials: of {args.trials} noise trials" if args.trials else "") + ")")
    if args.verbose:
        _print_search(grasps)
    if not grasps:
        print(grasps.message)
    else:
        task = grasps[0].tws.get("kind") if grasps[0].tws and "qm" in grasps[0].qualities else None
        if task:
            print(f"ranked by QM of the task wrench space {json.dumps(grasps[0].tws)} (QM task: multiples of it "
                  "exerted with unit finger forces; max f also covers its wrenches when it states magnitudes)")
        print(f"{'rank':>4s}" + (f" {'QM task':>8s}" if task else "") + f" {'QM_BF':>8s} {'QM_BF hull':>10s} {'ball':>8s} "
              f"{'eps L1':>8s} {'max f':>7s} {'turn':>5s}  {'preshape':10s} {'found at':>8s}  contacts per finger")
        print("     (QM_BF: multiples of a unit disturbance resisted with unit finger forces; ball, eps: N per unit finger "
              "force;\n      max f: the largest contact force [N] holding 1.5 x the weight along every axis; turn: the "
              "largest fingertip\n      normal turn [deg] under a 7 mm pose error: the robust ranking puts grasps within "
              "15 deg first)")
        for i, g in enumerate(grasps, 1):
            q = g.qualities
            per = ", ".join(f"{k} {v}" for k, v in g.contacts_per_finger().items())
            print(
                f"{i:4d}" + (f" {q['qm']:8.4f}" if task else "") + f" {q['qm_bf']:8.4f} {_fmt(q.get('qm_bf_hull'), 10)} {q['inscribed_ball']:8.4f} "
                f"{q['epsilon_l1']:8.4f} {g.forces.get('max_force', float('nan')):7.2f} "
                f"{math.degrees(q.get('contact_spread', float('nan'))):5.1f}  "
                f"{g.preshape:10s} {g.stats.get('time', 0.0):7.2f}s  {per}"
                + (f"  {'lifted' if g.simulation['held'] else 'not lifted'}" if g.simulation and
                   g.simulation.get("lifted") is not None else
                   f"  held {g.simulation['held_directions']}/6" if g.simulation else "")
                + (f", trials {sum(t['held'] for t in g.simulation['trials'])}/{len(g.simulation['trials'])}"
                   if g.simulation and g.simulation.get("trials") else "")
            )
    if args.out:
        doc = {"object": {"name": obj.name, "path": str(obj.path) if obj.path else None, "scale": obj.scale},
               "hand": hand.name, "hand_ref": hand.ref.to_dict(), "seed": args.seed, "grasps": [g.to_dict() for g in grasps]}
        if world is not None:
            doc["world"] = world.to_dict()
        with open(args.out, "w") as fh:
            json.dump(doc, fh, indent=1)
        print(f"wrote {len(grasps)} grasps to {args.out}")
    if args.show:
        if not grasps:
            print("--show: no grasps to show")
            return
        _view(grasps, obj, hand, args)


def _print_search(result) -> None:
    """The search's diagnostics (plan --verbose): cost, starts, rejections."""
    n = max(result.evaluated, 1)
    first = f"candidate {result.first_valid}" if result.first_valid is not None else "none"
    print(f"search: {result.evaluated} candidates, {result.valid} valid ({100 * result.valid / n:.1f} %), "
          f"{1e3 * result.elapsed / n:.1f} ms per candidate; first valid: {first}")
    for kind, (count, valid) in result.starts.items():
        rate = f"{100 * valid / count:.1f} % valid" if count else "-"
        print(f"  {kind} starts: {count} ({rate}); the rest are hill-climb steps and slides")
    count, valid = result.slides
    rate = f"{100 * valid / count:.1f} % valid" if count else "-"
    print(f"  slides of fragile contacts off their edges: {count} ({rate})")
    for name, (count, valid) in result.preshape_starts.items():
        rate = f"{100 * valid / count:.1f} % valid" if count else "-"
        print(f"  preshape {name}: {count} starts ({rate})")
    print("  rejected:")
    for reason, count in result.reasons.items():
        print(f"    {count:7d}  {100 * count / n:5.1f} %  {reason}")


def _view(grasps, obj, hand, args: argparse.Namespace, world=None) -> None:
    """Show grasps in meshcat (plan --show, show), on their table when
    planned on one: print the URL, write --html, block until Ctrl-C only
    when interactive (stdin a terminal)."""
    from . import viz

    viewer = viz.show(grasps, obj=obj, hand=hand, open=getattr(args, "open", False),
                      animate=not getattr(args, "no_animation", False), world=world)
    try:
        html = getattr(args, "html", None)
        png = getattr(args, "png", None)
        if html:
            viewer.save_html(html)
            print(f"wrote a static page of {len(grasps)} grasps to {html} (open it in a browser, offline)")
        if png:
            viz.screenshot(viewer.url(), png)
            print(f"wrote a screenshot of the best grasp to {png} (headless Chromium)")
        anim = "" if getattr(args, "no_animation", False) else "; approach animation under Animations"
        print(f"meshcat viewer: {viewer.url()}  ({len(grasps)} grasps; best visible, others under "
              f"Open Controls -> grasps{anim})", flush=True)
        if sys.stdin.isatty() and not html and not png:
            print("press Ctrl-C to stop the viewer", flush=True)
            try:
                import time

                while True:
                    time.sleep(1.0)
            except KeyboardInterrupt:
                print()
    finally:
        viewer.close()


def _cmd_show(args: argparse.Namespace) -> None:
    from . import viz

    obj, hand, grasps = viz.load_grasps_file(args.grasps)
    if args.rank is not None:
        if not 1 <= args.rank <= len(grasps):
            from .errors import InputError

            raise InputError(f"--rank {args.rank}: {args.grasps} has {len(grasps)} grasps")
        grasps = [grasps[args.rank - 1]]
    if not grasps:
        print(f"{args.grasps}: no grasps; showing the object only")
    _view(grasps, obj, hand, args, world=viz.load_world(args.grasps)) if grasps else _show_object(obj, args)


def _show_object(obj, args: argparse.Namespace) -> None:
    from . import viz

    viewer = viz.GraspViewer(open=args.open)
    try:
        viewer.show_object(obj)
        _save_views(viewer, args.html, args.png)
        print(f"meshcat viewer: {viewer.url()}")
    finally:
        viewer.close()


def _save_views(viewer, html: str | None, png: str | None, file=None) -> None:
    """Write a viewer's static page (--html) and screenshot (--png)."""
    from . import viz

    if html:
        viewer.save_html(html)
        print(f"wrote {html}", file=file)
    if png:
        viz.screenshot(viewer.url(), png)
        print(f"wrote {png}", file=file)


def _cmd_fig4(args: argparse.Namespace) -> None:
    from . import paper

    print(paper.table()[1])


def _cmd_ows(args: argparse.Namespace) -> None:
    from .objects import GraspObject
    from .ows import ObjectWrenchSpace

    obj = GraspObject.load(args.object, scale=args.scale)
    mass = obj.mass if args.gravity else None
    ows = ObjectWrenchSpace.from_mesh(obj, mu=args.mu, samples=args.samples, mass=mass, seed=args.seed)
    np.set_printoptions(precision=6, suppress=True)
    print(f"object            {obj.name}  ({len(obj.mesh.vertices)} vertices, mass {obj.mass:.4g} kg)")
    print(f"reference (COM)   {ows.reference} m")
    print(f"samples           {len(ows)} disturbance wrenches (mu {args.mu})")
    print(f"force radius c    {ows.force_radius:.6g} N")
    print(f"torque mean       {ows.torque_mean} N m")
    print(f"torque semi-axes  {ows.torque_semi_axes} N m   (sigma {ows.sigma:.6g})")
    print(f"torque axes (columns)\n{ows.torque_axes}")
    print("ellipsoid Q (w - c)^T Q (w - c) <= 1:")
    print(ows.ellipsoid)
    if args.plot:
        from . import plots

        plots.ows_projections(ows, out=args.plot, title=f"{obj.name}: object wrench space, {len(ows)} samples "
                              f"(mu {args.mu:g}{', gravity' if args.gravity else ''})")
        print(f"wrote {args.plot}")


def _cmd_tws(args: argparse.Namespace) -> None:
    import json

    from . import tws
    from .objects import GraspObject
    from .ows import ObjectWrenchSpace

    obj = GraspObject.load(args.object, scale=args.scale)
    ows = ObjectWrenchSpace.from_mesh(obj, mu=args.mu, mass=obj.mass)
    space = tws.parse(args.tws, obj, ows)
    np.set_printoptions(precision=6, suppress=True)
    print(f"object            {obj.name}  (mass {obj.mass:.4g} kg)")
    print(f"task wrench space {json.dumps(space.description)}")
    print(f"reference         {space.reference} m")
    print(f"parts             {len(space.points)} wrench points, {len(space.centers)} ellipsoids")
    E = np.vstack([np.eye(6), -np.eye(6)])
    h = space.support(E)
    names = ("fx", "fy", "fz", "tx", "ty", "tz")
    print("extent (support along +-axes): " + ", ".join(f"{n} [{-h[k + 6] + 0.0:.4g}, {h[k] + 0.0:.4g}]" for k, n in enumerate(names)))
    if args.out:
        space.save(args.out)
        print(f"wrote {args.out}")
    if args.plot:
        from . import plots

        plots.tws_projections(space, ows=ows, out=args.plot,
                              title=f"{obj.name}: task wrench space {args.tws} beside the OWS")
        print(f"wrote {args.plot}")


def _cmd_objects(args: argparse.Namespace) -> None:
    from .objects import GraspObject, library_objects

    print(f"{'name':18s} {'faces':>7s} {'mass kg':>8s} {'mu':>5s} {'longest axis m':>15s}")
    for name in library_objects():
        obj = GraspObject.load(name)
        print(f"{name:18s} {len(obj.mesh.faces):7d} {obj.mass:8.3f} {obj.mu:5.2f} {obj.longest_axis:15.3f}")


def _cmd_hands(args: argparse.Namespace) -> None:
    from .hand import Hand, known_hands

    for name in known_hands():
        hand = Hand.load(name)
        fingers = ", ".join(f.name for f in hand.fingers)
        print(f"{name:16s} {len(hand.joint_names):3d} joints; fingers: {fingers}; preshapes: {', '.join(hand.preshapes)}")


def _cmd_describe_hand(args: argparse.Namespace) -> None:
    import contextlib

    from .description import description_toml
    from .hand import Hand

    hand = Hand.from_urdf(args.urdf)  # generated once: the TOML and the drawing
    text = description_toml({**hand.description, "urdf": Path(args.urdf).name})
    if args.out:
        Path(args.out).write_text(text, encoding="utf-8")
        print(f"wrote {args.out}", file=sys.stderr)
    else:
        print(text, end="")
    if args.html or args.png:
        from . import viz

        with contextlib.redirect_stdout(sys.stderr):  # (meshcat prints its URL: stdout is the TOML)
            viewer = viz.GraspViewer()
        try:
            viewer.show_hand(hand, args.preshape)
            _save_views(viewer, args.html, args.png, file=sys.stderr)
        finally:
            viewer.close()


def _sim_kwargs(args: argparse.Namespace) -> dict:
    return {"mass": args.mass, "mu": args.mu, "bisect": args.bisect, "ows_samples": args.ows, "seed": args.seed,
            "pose_noise": _trial_noise(args), "trials": args.trials, "friction_scale": args.friction_scale,
            "workers": args.workers}


def _sim_table_header() -> str:
    return (f"{'rank':>4s} {'QM_BF':>8s} {'held':>5s} {'worst mm':>8s} {'worst deg':>9s} {'closing mm':>10s} "
            f"{'contacts':>8s} {'max N':>7s} {'OWS':>5s} {'trials':>6s} {'sim s':>6s}  failed directions")


def _sim_row(rank: int, g, r) -> str:
    """One grasp's row; in a world, the held column says whether it lifted and
    the worst columns are the object's displacement and rotation in the hand."""
    dirs = r.directions
    worst = max((d.displacement for d in dirs), default=float("nan")) * 1000
    rot = math.degrees(max((d.rotation for d in dirs), default=float("nan")))  # printed in degrees
    held = f"{r.held_directions:3d}/6"
    if r.lifted is not None:
        held = " lift" if r.lifted else "   no"
        worst = 1000 * (r.lift_displacement if r.lift_displacement is not None else float("nan"))
        rot = math.degrees(r.lift_rotation) if r.lift_rotation is not None else float("nan")
    md = f"{r.max_disturbance:7.2f}" if r.max_disturbance is not None else f"{'-':>7s}"
    ows = f"{r.ows_share:5.2f}" if r.ows_share is not None else f"{'-':>5s}"
    trials = f"{sum(t['held'] for t in r.trials):>3d}/{len(r.trials):<2d}" if r.trials else f"{'-':>6s}"
    return (f"{rank:4d} {g.quality:8.4f} {held} {min(worst, 99999):8.1f} {min(rot, 999):9.1f} "
            f"{1000 * r.closing_displacement:10.1f} {r.contacts:8d} {md} {ows} {trials} {r.elapsed:6.2f}  {r.reason}")


def _cmd_simulate(args: argparse.Namespace) -> None:
    import json

    from . import simulate as sim
    from .viz import load_grasps_file, load_world

    _writable(args.out, "--out")
    _writable(args.html, "--html")

    obj, hand, grasps = load_grasps_file(args.grasps)
    if args.rank is not None:
        if not 1 <= args.rank <= len(grasps):
            raise sim.InputError(f"--rank {args.rank}: the file has grasps 1..{len(grasps)}")
        picked = [(args.rank, grasps[args.rank - 1])]
    else:
        picked = list(enumerate(grasps, 1))
    if not picked:
        print(f"{args.grasps}: no grasps to simulate")
        return
    kwargs = _sim_kwargs(args)
    world = load_world(args.grasps)
    if world is not None:  # planned with --on-table: the lift off the table
        kwargs["world"] = world
    if args.html:  # only the first is replayed: record it alone, in this process
        results = sim.simulate([g for _, g in picked[:1]], obj, hand, record=True, **{**kwargs, "workers": 1})
        results += sim.simulate([g for _, g in picked[1:]], obj, hand, **kwargs) if len(picked) > 1 else []
    else:
        results = sim.simulate([g for _, g in picked], obj, hand, **kwargs)
    r0 = results[0]
    if "world" in kwargs:
        opt = sim.SimulationOptions()
        print(f"{obj.name} with {hand.name} on the table: {sum(r.held for r in results)} of {len(results)} grasps "
              f"lifted {100 * opt.lift_height:.0f} cm and held {opt.hold_time:.0f} s (mass {r0.mass:.3f} kg, gravity on;"
              f" lifted = rose >= {100 * opt.min_lift:.0f} cm, moved < 5 cm and turned < 15 deg in the hand)")
    else:
        print(f"{obj.name} with {hand.name}: {sum(r.held for r in results)} of {len(results)} grasps held "
              f"(mass {r0.mass:.3f} kg, push {r0.force:.2f} N along +-x, +-y, +-z for "
              f"{sim.SimulationOptions().push_time:.0f} s; held = moved < 5 cm and turned < 15 deg)")
    print(_sim_table_header())
    for (rank, g), r in zip(picked, results):
        print(_sim_row(rank, g, r))
    if args.out:
        with open(args.grasps, encoding="utf-8") as fh:
            doc = json.load(fh)
        for (rank, g), r in zip(picked, results):
            doc["grasps"][rank - 1]["simulation"] = r.to_dict()
        with open(args.out, "w") as fh:
            json.dump(doc, fh, indent=1)
        print(f"wrote the grasps with their simulation to {args.out}")
    if args.html:
        rank, g = picked[0]
        from .viz import replay_html

        replay_html(results[0], g, obj, hand, args.html)
        print(f"wrote the replay of grasp {rank} to {args.html} (Open Controls -> Animations -> play)")


def _sim_progress():
    if not sys.stderr.isatty():
        return None

    def show(done: int, total: int, held: int) -> None:
        print(f"\rsimulated {done}/{total} grasps, {held} held   ", end="", file=sys.stderr, flush=True)

    return show


def _cmd_db_simulate(args: argparse.Namespace) -> None:
    from . import database

    rep = database.simulate_database(args.database, object=args.object, top=args.top, run=args.run,
                                     again=args.again, progress=_sim_progress(), **_sim_kwargs(args))
    if rep["simulated"] and sys.stderr.isatty():
        print(file=sys.stderr)
    print(f"{args.database}: run {rep['run']}: simulated {rep['simulated']} grasps ({rep['skipped']} already "
          f"simulated), {rep['held']} held; {rep['seconds']:.1f} s")


def _cmd_db_build(args: argparse.Namespace) -> None:
    from . import database

    noise = _trial_noise(args, with_simulate=True)
    if args.simulate:
        from . import simulate  # fail fast: a missing sim extra is said before the build

        simulate.check_available()

    rep = database.build(
        args.objects, args.out, hand=args.hand, n=args.grasps, time_budget=args.time, seed=args.seed,
        evaluations=args.evaluations, workers=args.workers, scale=args.scale, mu=args.mu,
        preshapes=args.preshape, new_run=args.new_run, progress=database.progress_printer(),
        scheduler=args.scheduler, rank_by=args.tws, on_table=args.on_table, approach=args.approach,
        max_poses=args.max_poses,
    )
    if rep.planned + rep.failed and sys.stderr.isatty():
        print(file=sys.stderr)
    where = f"{rep.workers} Dask worker thread(s)" if rep.backend == "dask" else f"{rep.workers} worker(s)"
    print(f"{args.out}: run {rep.run_id}: {rep.objects} meshes, {rep.skipped} already done, {rep.planned} planned "
          f"({rep.grasps} grasps), {rep.failed} failed, {rep.elapsed:.1f} s with {where}")
    if args.simulate:
        trials = {"trials": args.trials, "pose_noise": noise} if args.trials else {}
        rs = database.simulate_database(args.out, run=rep.run_id, progress=_sim_progress(),
                                        workers=args.workers or os.cpu_count() or 1, **trials)
        print(f"{args.out}: run {rep.run_id}: simulated {rs['simulated']} grasps, {rs['held']} held; "
              f"{rs['seconds']:.1f} s")
    if rep.lost:
        for path, reason in rep.lost:
            print(f"not planned: {path}: {reason}", file=sys.stderr)
        raise database.DatabaseError(f"{len(rep.lost)} object(s) were not planned (see above); "
                                     "re-run the same command to plan them")


def _cmd_db_query(args: argparse.Namespace) -> None:
    import json

    from .database import GraspDatabase

    with GraspDatabase(args.database) as db:
        rows = db.rows(object=args.object, min_quality=args.min_quality, top=args.top, run=args.run,
                       held=True if args.held else None, min_held_share=args.min_held_share,
                       stable_pose=args.stable_pose)
    if args.json:
        print(json.dumps(rows, indent=1))
        return
    print(f"{len(rows)} grasps")
    table = any(r.get("world") for r in rows)
    if rows:
        print(f"{'object':18s} {'rank':>4s} " + ("pose " if table else "") +
              f"{'QM_BF':>8s} {'ball':>8s} {'eps L1':>8s}  {'preshape':10s} " + ("lifted" if table else "held"))
    for r in rows:
        q = r["qualities"]
        s = r.get("simulation")
        held = "-" if not s else f"{s['held_directions']}/6" + (" yes" if s["held"] else " no")
        if s and s.get("trials"):
            held += f", {sum(t['held'] for t in s['trials'])}/{len(s['trials'])} trials"
        if r.get("world") and s:
            held = "yes" if s["held"] else "no"
        pose = f"{r['stable_pose']:4d} " if r.get("world") else ("   - " if table else "")
        print(f"{r['object']['name']:18s} {r['rank']:4d} {pose}{q['qm_bf']:8.4f} {_fmt(q.get('inscribed_ball'), 8)} "
              f"{_fmt(q.get('epsilon_l1'), 8)}  {r['preshape']:10s} {held}")


def _cmd_db_show(args: argparse.Namespace) -> None:
    from .database import GraspDatabase

    with GraspDatabase(args.database) as db:
        grasps = db.grasps(object=args.object, top=args.top, run=args.run, stable_pose=args.stable_pose)
        obj = db.load_object(args.object, run=args.run)
        hand = db.hand(run=args.run)
        world = None if args.stable_pose is None or not grasps else db.world(args.object, args.stable_pose, args.run)
    if not grasps:
        print(f"{args.database}: no grasps of {args.object} in the database; showing the object only")
        _show_object(obj, args)
        return
    _view(grasps, obj, hand, args, world=world)


def _cmd_db_export(args: argparse.Namespace) -> None:
    from .database import export

    n = export(args.database, args.out, format=args.format, run=args.run)
    print(f"wrote {n} grasps to {args.out} ({args.format})")


def _sim_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mass", type=float, default=None, help="object mass [kg] (default: the object's)")
    p.add_argument("--mu", type=float, default=None, help="friction coefficient (default: each grasp's)")
    p.add_argument("--bisect", action="store_true",
                   help="also the largest push held in all 6 directions (bisection, about 6x the time)")
    p.add_argument("--ows", type=int, default=0, metavar="N",
                   help="also the share of N random OWS disturbances held (default 0: none)")
    p.add_argument("--seed", type=int, default=0, help="seed of the OWS disturbances and pose errors (default 0)")
    p.add_argument("--pose-noise", default=None, metavar="MM,DEG",
                   help="with --trials: each trial runs the grasp open loop on the object displaced by MM millimetres "
                   "in a random direction and turned by DEG degrees about a random axis through its centre of mass "
                   "(e.g. 5,5)")
    p.add_argument("--trials", type=int, default=0, metavar="K",
                   help="noise trials per grasp (with --pose-noise; default 0: the nominal pose only)")
    p.add_argument("--friction-scale", type=float, default=1.0, metavar="S",
                   help="the simulated friction as a multiple of the grasp's mu (default 1; e.g. 0.6)")
    p.add_argument("--workers", type=int, default=1,
                   help="simulation processes (default 1; the results are a serial run's)")


def _trial_noise(args: argparse.Namespace, with_simulate: bool = False):
    """``--pose-noise`` as (metres, radians) or None, checked with
    ``--trials`` (trials need the noise, and ``--simulate`` where the
    command only simulates with it)."""
    if args.trials and ((with_simulate and not args.simulate) or args.pose_noise is None):
        raise InputError(f"--trials {args.trials} needs " + ("--simulate and " if with_simulate else "")
                         + "--pose-noise MM,DEG")
    return _pose_noise(args.pose_noise)


def _pose_noise(text: str | None):
    """--pose-noise MM,DEG as (metres, radians), or None."""
    if text is None:
        return None
    try:
        mm, deg = (float(v) for v in text.split(","))
    except ValueError:
        raise InputError(f"--pose-noise {text!r}: give millimetres and degrees, e.g. 5,5") from None
    return (mm / 1000.0, math.radians(deg))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="handplanner",
        description="Grasp planning with the QM_BF quality measure (Borst, Fischer, Hirzinger).",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("plan", help="plan grasps on an object, ranked by QM_BF")
    p.add_argument("object", help="mesh file (STL, OBJ, PLY, OFF, GLB) or a bundled object's name (handplanner objects)")
    p.add_argument("--hand", default="dlr_hand_ii", help="dlr_hand_ii (default), allegro_right, a hand.toml path, or a bare URDF (handplanner describe-hand)")
    p.add_argument("-n", type=int, default=10, help="number of distinct grasps wanted (default 10)")
    p.add_argument("--time", type=float, default=10.0, help="search time budget in seconds (default 10)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--evaluations", type=int, default=None,
                   help="a budget of candidate closings (with the seed: the same grasps on any machine)")
    p.add_argument("--mu", type=float, default=None, help="contact friction (default: the object's metadata, else 0.5)")
    p.add_argument("--preshape", action="append", default=None,
                   help="preshape to search (repeatable, in order of promise; default precision4, else precision)")
    p.add_argument("--scale", type=float, default=1.0, help="scale the mesh into metres (e.g. 0.001 for mm)")
    p.add_argument("--out", default=None, help="write the grasps as JSON (with the object's path and scale)")
    p.add_argument("--exact", action="store_true", help="also rank-check with QM_BF on the exact OWS hull (slower)")
    p.add_argument("--show", action="store_true",
                   help="show the grasps in meshcat (prints the URL; waits for Ctrl-C on a terminal)")
    p.add_argument("--open", action="store_true", help="with --show: also open the page in a web browser")
    p.add_argument("--simulate", action="store_true",
                   help="re-rank the best grasps in MuJoCo: holding ones first (needs the sim extra)")
    p.add_argument("--trials", type=int, default=0, metavar="K",
                   help="with --simulate: rank by the share of K noise trials held (with --pose-noise)")
    p.add_argument("--pose-noise", default=None, metavar="MM,DEG",
                   help="with --simulate --trials: the object displaced by MM millimetres and turned by DEG degrees "
                   "in each trial (e.g. 5,5)")
    p.add_argument("--on-table", action="store_true",
                   help="the object rests on a table (z = 0) in its most probable stable pose (or --pose K): "
                   "every link keeps 5 mm from the table")
    p.add_argument("--pose", type=int, default=None, metavar="K",
                   help="with --on-table: the object's stable pose, 0 the most probable (handplanner.World.on_table)")
    p.add_argument("--approach", default=None, metavar="top|side|X,Y,Z:DEG",
                   help="with --on-table: where the hand may come from (world frame, z up): top (within 60 deg of "
                   "straight down), side (within 30 deg of the horizontal), top|side (default), or within DEG "
                   "of the direction X,Y,Z")
    p.add_argument("--rank-by", "--tws", "--measure", dest="rank_by", default="qm_bf", metavar="MEASURE_OR_TWS",
                   help="what ranks the grasps: qm_bf (default), inscribed_ball, epsilon_l1, or a task wrench space: "
                   + TWS_HELP + " (--tws and --measure are the same option)")
    p.add_argument("--no-robust", action="store_true",
                   help="rank by the measure alone (default: by the robust score, tolerant contacts first: "
                   "normals turning at most 15 deg under a 7 mm pose error)")
    p.add_argument("-v", "--verbose", action="store_true",
                   help="also print the search's diagnostics: cost per candidate, starts, rejection reasons")
    p.set_defaults(func=_cmd_plan)

    p = sub.add_parser("simulate", help="replay grasps (the JSON of plan --out) in MuJoCo: DexGraspBench's "
                       "force-closure test (needs the sim extra)")
    p.add_argument("grasps", help="grasps JSON written by 'handplanner plan --out'")
    p.add_argument("--rank", type=int, default=None, help="only the grasp of this rank (1 = best)")
    p.add_argument("--out", default=None, help="write the grasps JSON again with each grasp's 'simulation'")
    p.add_argument("--html", default=None, metavar="REPLAY.html",
                   help="write a meshcat replay of the first simulated grasp (closing, squeeze, the 6 pushes)")
    _sim_arguments(p)
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser("show", help="show grasps (the JSON of plan --out) in meshcat, or write a static page")
    p.add_argument("grasps", help="grasps JSON written by 'handplanner plan --out'")
    p.add_argument("--html", default=None, help="write a self-contained static HTML page (opens offline) and exit")
    p.add_argument("--open", action="store_true", help="also open the viewer in a web browser")
    p.add_argument("--png", default=None, help="write a screenshot PNG (headless Chromium) and exit")
    p.add_argument("--rank", type=int, default=None, help="show only the grasp of this rank (1 = best)")
    p.add_argument("--no-animation", action="store_true", help="no approach animation")
    p.set_defaults(func=_cmd_show)

    p = sub.add_parser("fig4", help="reproduce the paper's Fig. 4 (which measures match intuition)")
    p.set_defaults(func=_cmd_fig4)

    p = sub.add_parser("ows", help="object wrench space and its enclosing ellipsoid for a mesh")
    p.add_argument("object", help="mesh file (STL, OBJ, PLY, OFF, GLB) or a bundled object's name")
    p.add_argument("--mu", type=float, default=0.5, help="disturbance friction coefficient (default 0.5)")
    p.add_argument("--samples", type=int, default=None, help="area-weighted surface samples (default: the vertices)")
    p.add_argument("--gravity", action="store_true", help="merge the gravity wrench space (eq. 5) for the object's mass")
    p.add_argument("--scale", type=float, default=1.0, help="scale the mesh into metres (e.g. 0.001 for mm)")
    p.add_argument("--seed", type=int, default=0, help="seed of the surface sampling")
    p.add_argument("--plot", default=None, metavar="OUT.png",
                   help="plot the OWS projections (samples, hull, ellipsoid; the paper's Figs. 8, 10-13) to a PNG")
    p.set_defaults(func=_cmd_ows)

    p = sub.add_parser("tws", help="a task wrench space for an object (what plan --tws ranks by), and its projections")
    p.add_argument("object", help="mesh file (STL, OBJ, PLY, OFF, GLB) or a bundled object's name")
    p.add_argument("--tws", required=True, help=TWS_HELP)
    p.add_argument("--mu", type=float, default=0.5, help="disturbance friction of the OWS drawn beside it (default 0.5)")
    p.add_argument("--scale", type=float, default=1.0, help="scale the mesh into metres (e.g. 0.001 for mm)")
    p.add_argument("--plot", default=None, metavar="OUT.png", help="write its projections beside the OWS's (PNG)")
    p.add_argument("--out", default=None, metavar="TWS.json", help="write the space as JSON (plan --tws TWS.json)")
    p.set_defaults(func=_cmd_tws)

    p = sub.add_parser("objects", help="list the bundled objects")
    p.set_defaults(func=_cmd_objects)

    p = sub.add_parser("hands", help="list the known hands")
    p.set_defaults(func=_cmd_hands)

    p = sub.add_parser("describe-hand", help="generate a hand description from a bare URDF: print it as TOML "
                                             "(save as hand.toml to edit) and draw it in meshcat")
    p.add_argument("urdf", help="the hand's URDF file")
    p.add_argument("--out", default=None, metavar="hand.toml", help="write the TOML there instead of printing it")
    p.add_argument("--html", default=None, metavar="OUT.html",
                   help="draw the description (fingers coloured, tip spheres, approach arrow) as a static page")
    p.add_argument("--png", default=None, metavar="OUT.png", help="... and a screenshot of it (headless chromium)")
    p.add_argument("--preshape", default=None, help="preshape to draw (default the first, open)")
    p.set_defaults(func=_cmd_describe_hand)

    p = sub.add_parser("db", help="offline grasp databases (SQLite): build, query, show, export")
    dbsub = p.add_subparsers(dest="db_command", required=True)
    p = dbsub.add_parser("build", help="plan grasps for every mesh of files/directories into an SQLite database "
                         "(resumable: re-run the same command to continue)")
    p.add_argument("objects", nargs="+", help="mesh files and directories of meshes (stl, obj, ply, off, glb)")
    p.add_argument("--hand", default="dlr_hand_ii", help="hand name, hand.toml path or bare URDF (default dlr_hand_ii)")
    p.add_argument("-n", "--grasps", dest="grasps", type=int, default=50, help="distinct grasps per object (default 50)")
    p.add_argument("--time", type=float, default=30.0, help="search seconds per object (default 30)")
    p.add_argument("--evaluations", type=int, default=None,
                   help="candidate budget per object (deterministic; default: only --time)")
    p.add_argument("--seed", type=int, default=0, help="build seed; each object's seed derives from it and the "
                   "mesh's sha256 (default 0)")
    p.add_argument("--out", default="grasps.sqlite", help="database file (default grasps.sqlite)")
    p.add_argument("--workers", type=int, default=None,
                   help="planning processes, and with --simulate simulation processes (default: the CPU count)")
    p.add_argument("--scale", type=float, default=1.0, help="scale of every mesh into metres (default 1)")
    p.add_argument("--mu", type=float, default=None, help="contact friction (default: the object's, else the hand's)")
    p.add_argument("--preshape", action="append", default=None, help="preshape to search (repeatable)")
    p.add_argument("--rank-by", "--tws", dest="tws", default=None, metavar="TWS",
                   help=TWS_HELP + " (default ows: QM_BF), resolved on each object (--tws is the same option)")
    p.add_argument("--new-run", action="store_true",
                   help="add a new run when the database was built with other parameters (default: refuse)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:8786",
                   help="plan on a running Dask distributed cluster (its workers need handplanner and the "
                   "object files at the same paths); results stream back to this process")
    p.add_argument("--on-table", action="store_true",
                   help="plan each object on a table in each of its most probable stable poses (those covering "
                   "90%% of the probability, at most --max-poses), -n grasps and --time per pose (columns "
                   "stable_pose, stable_probability, world)")
    p.add_argument("--max-poses", type=int, default=5, help="with --on-table: at most this many poses (default 5)")
    p.add_argument("--approach", default=None, metavar="top|side|X,Y,Z:DEG",
                   help="with --on-table: where the hand may come from (default top|side)")
    p.add_argument("--simulate", action="store_true",
                   help="then simulate every stored grasp in MuJoCo (column 'held'; on a table: lifted; needs the "
                   "sim extra)")
    p.add_argument("--trials", type=int, default=0, metavar="K",
                   help="with --simulate: also K noise trials per grasp (column 'held_share'; with --pose-noise)")
    p.add_argument("--pose-noise", default=None, metavar="MM,DEG",
                   help="with --simulate --trials: the object displaced by MM millimetres and turned by DEG degrees")
    p.set_defaults(func=_cmd_db_build)
    p = dbsub.add_parser("simulate", help="simulate a database's grasps in MuJoCo and store the result per grasp")
    p.add_argument("database", help="SQLite file written by 'handplanner db build'")
    p.add_argument("--object", default=None, help="only this object (its name)")
    p.add_argument("--top", type=int, default=None, help="only the best N grasps of each object (by rank)")
    p.add_argument("--run", type=int, default=None, help="run id (default: the latest run)")
    p.add_argument("--again", action="store_true", help="also grasps that were simulated before")
    _sim_arguments(p)
    p.set_defaults(func=_cmd_db_simulate)
    p = dbsub.add_parser("query", help="list grasps of a database, best QM_BF first")
    p.add_argument("database", help="SQLite file written by 'handplanner db build'")
    p.add_argument("--object", default=None, help="only this object (its name)")
    p.add_argument("--min-quality", type=float, default=None, help="only grasps with QM_BF >= this")
    p.add_argument("--top", type=int, default=None, help="only the best N grasps (over the selection)")
    p.add_argument("--run", type=int, default=None, help="run id (default: the latest run)")
    p.add_argument("--json", action="store_true", help="print JSON rows (Grasp.to_dict() plus rank, run, pose)")
    p.add_argument("--held", action="store_true", help="only grasps that held in simulation (db simulate)")
    p.add_argument("--min-held-share", type=float, default=None, metavar="S",
                   help="only grasps that held in at least this share of their noise trials (db simulate --trials)")
    p.add_argument("--stable-pose", type=int, default=None, metavar="K",
                   help="only grasps planned with the object in stable pose K (db build --on-table; 0 the likeliest)")
    p.set_defaults(func=_cmd_db_query)
    p = dbsub.add_parser("show", help="show an object's stored grasps in meshcat, or write a static page")
    p.add_argument("database", help="SQLite file written by 'handplanner db build'")
    p.add_argument("--object", required=True, help="the object (its name, or its path if names repeat)")
    p.add_argument("--top", type=int, default=10, help="show the best N grasps (default 10)")
    p.add_argument("--run", type=int, default=None, help="run id (default: the latest run)")
    p.add_argument("--html", default=None, help="write a self-contained static HTML page (opens offline) and exit")
    p.add_argument("--png", default=None, help="write a screenshot PNG (headless Chromium) and exit")
    p.add_argument("--open", action="store_true", help="also open the viewer in a web browser")
    p.add_argument("--no-animation", action="store_true", help="no approach animation")
    p.add_argument("--stable-pose", type=int, default=None, metavar="K",
                   help="only the grasps of stable pose K, shown on their table (db build --on-table)")
    p.set_defaults(func=_cmd_db_show)
    p = dbsub.add_parser("export", help="export every grasp of a run, one row per grasp")
    p.add_argument("database", help="SQLite file written by 'handplanner db build'")
    p.add_argument("out", help="output file")
    p.add_argument("--format", default="json", choices=["json", "parquet"], help="json (default) or parquet (needs pyarrow)")
    p.add_argument("--run", type=int, default=None, help="run id (default: the latest run)")
    p.set_defaults(func=_cmd_db_export)
    return parser


class _StderrLines(logging.Handler):
    """The library's INFO lines (a convex decomposition starting, its
    progress) on the current stderr, one ``handplanner:`` line each."""

    def emit(self, record: logging.LogRecord) -> None:
        print(f"handplanner: {record.getMessage()}", file=sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``handplanner`` command; returns the exit status."""
    args = build_parser().parse_args(argv)
    log = logging.getLogger("handplanner")
    if not any(isinstance(h, _StderrLines) for h in log.handlers):
        log.addHandler(_StderrLines(logging.INFO))
        log.setLevel(logging.INFO)
    try:
        args.func(args)
    except HandplannerError as exc:
        print(f"handplanner: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
