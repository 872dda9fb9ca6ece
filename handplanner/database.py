"""Offline grasp databases: plan grasps for many meshes into one SQLite file.

:func:`build` plans grasps for every mesh of a set of files and directories
and stores them in SQLite (stdlib ``sqlite3``, WAL journal);
:class:`GraspDatabase` reads them back as :class:`handplanner.Grasp`.

Guarantees:

- **Deterministic.** Each object is planned with its own seed,
  :func:`object_seed` ``(seed, sha256 of the mesh file)``, so that its grasps
  depend neither on the order of the objects nor on the worker that planned
  it. With ``max_evaluations`` (``--evaluations``) and an ample time budget
  the grasps are fully reproducible (the time budget only truncates).
- **Resumable, crash safe.** Each object's grasps, its ``objects`` row and its
  ``tasks`` "done" mark (or its ``failures`` row) are written in ONE
  transaction by the single writer (the main process). A re-run of the same
  build skips every object already marked; a run killed at any moment (even
  SIGKILL) and re-run gives the same grasps as an uninterrupted run.
- **Not silently mixed.** A build into an existing database must have the
  same parameters (hand and its description hash, grasps, time,
  evaluations, seed, scale, mu, preshapes, package version) as its latest
  run; otherwise :class:`DatabaseError` names the differing parameter.
  ``new_run=True`` (``--new-run``) adds a new run instead; queries read the
  latest run unless told another.
- **Any executor.** Worker processes on this machine (``workers``), or a
  Dask distributed cluster (``scheduler``): see :mod:`handplanner.batch`.
  Results stream back to the single writer; a result from a worker with
  another handplanner version, another hand description or another copy of
  the mesh file is not stored (``report.lost``; a re-run retries it).
- **Failures are data.** A mesh that cannot be loaded, or a planner error on
  one object, goes to ``failures`` (path, hash, message) and the build goes
  on; failed objects are not retried on re-runs of the same run.

Schema (``sqlite3 grasps.sqlite .schema``): ``meta`` (schema version),
``hands`` (name, description sha256), ``runs`` (parameters JSON, version,
seed), ``objects`` (path, sha256, scale, name, mass properties), ``tasks``
(the done marks: run, path, sha256, status, counts, planning time),
``grasps`` (object, run, rank, pose as a 4x4 JSON, joint values JSON by
name, contacts JSON, qualities JSON plus one column per quality, ``qm_bf``
indexed, preshape, ``execution`` JSON: pregrasp and squeeze joint values by
name, contact forces [N, object frame], joint torques [N m] and the force
optimisation's figures; NULL in grasps stored before they existed;
``simulation`` JSON and ``held`` 0/1: the MuJoCo check of
:func:`simulate_database`, NULL until simulated) and ``failures`` (run, path, sha256, message).
"""

from __future__ import annotations

import json
import math
import os
import sqlite3
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np

from . import batch
from .batch import ClusterError, file_sha256, object_seed  # noqa: F401 (public)
from .db_schema import QUALITY_COLUMNS, DatabaseError, columns, connect_existing, connect_for_build
from .errors import HandDescriptionError, InputError
from .mesh_io import FORMATS
from .grasp import Grasp
from .hand_ref import HandRef

#: Mesh suffixes collected from directories: the formats an object loads from.
MESH_SUFFIXES = tuple(FORMATS)
# ---------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------
def collect_meshes(paths: Iterable[str | os.PathLike]) -> list[Path]:
    """Mesh files of the given files and directories (recursively, by suffix),
    resolved, sorted, without duplicates. An explicitly named file is always
    taken (a broken one becomes a failure); a missing path is an error."""
    out: dict[str, Path] = {}
    for raw in paths:
        p = Path(raw).expanduser()
        if p.is_dir():
            for f in sorted(p.rglob("*")):
                if f.is_file() and f.suffix.lower() in MESH_SUFFIXES:
                    out.setdefault(str(f.resolve()), f.resolve())
        elif p.is_file():
            out.setdefault(str(p.resolve()), p.resolve())
        else:
            raise DatabaseError(f"{raw}: no such file or directory (give mesh files or directories of meshes)")
    return [out[k] for k in sorted(out)]


def _pose_matrix(g: dict) -> list[list[float]]:
    T = g["transform_hand_to_object"]
    R, t = T["rotation"], T["translation"]
    return [[*R[0], t[0]], [*R[1], t[1]], [*R[2], t[2]], [0.0, 0.0, 0.0, 1.0]]


#: Grasp fields stored in the ``execution`` column.
EXECUTION_FIELDS = Grasp.EXECUTION_KEYS + ("joint_stiffness", "forces")


# ---------------------------------------------------------------------------
# building
# ---------------------------------------------------------------------------
@dataclass
class BuildReport:
    """What :func:`build` did."""

    run_id: int
    objects: int  # meshes found
    skipped: int  # already done (or failed) in this run
    planned: int  # planned now, with grasps stored
    failed: int  # planned now, went to failures
    grasps: int  # grasps stored now
    elapsed: float  # wall time [s]
    plan_seconds: float  # sum of the workers' planning times [s]
    write_seconds: float  # time in the writer's transactions [s]
    workers: int  # worker processes, or Dask worker threads
    backend: str = "serial"  # "serial", "processes" or "dask"
    lost: list = None  # [(path, reason)]: not run (a lost worker); a re-run retries them

    def __post_init__(self) -> None:
        self.lost = [] if self.lost is None else self.lost


def _run_parameters(hand, grasps, time_budget, evaluations, seed, scale, mu, preshapes, tws=None,
                    on_table=None) -> dict:
    """The run's parameters (stored as JSON; equal parameters resume a run).
    ``hand`` is the :class:`~handplanner.hand_ref.HandRef` the workers load;
    ``tws`` a task wrench space spec or a space's dict (absent for the OWS,
    so that runs from before task spaces resume); ``on_table`` the table
    planning's dict (coverage, max_poses, approach; absent in free space)."""
    params = {
        "hand": hand.to_dict(),
        "grasps": int(grasps), "time": float(time_budget),
        "evaluations": None if evaluations is None else int(evaluations), "seed": int(seed),
        "scale": float(scale), "mu": None if mu is None else float(mu),
        "preshapes": None if preshapes is None else list(preshapes), "version": batch._version(),
    }
    if tws is not None:
        params["tws"] = tws
    if on_table is not None:
        params["on_table"] = on_table
    return params


def _hand_ref(params: dict) -> HandRef:
    """The run's hand. Databases written before :class:`HandRef` stored its
    name (or description path) and the sha256 as two parameters."""
    hand = params["hand"]
    if isinstance(hand, dict):
        return HandRef.from_dict(hand)
    return HandRef(str(hand), str(hand), str(params["hand_description_sha256"]))


def _select_run(con: sqlite3.Connection, params: dict, new_run: bool, db_path) -> int:
    runs = con.execute("SELECT id, parameters FROM runs ORDER BY id").fetchall()
    for run_id, text in reversed(runs):
        if json.loads(text) == params:
            return run_id
    if runs and not new_run:
        last_id, text = runs[-1]
        last = json.loads(text)
        diffs = [f"{k} {last.get(k)!r} (this build: {params.get(k)!r})"
                 for k in params if last.get(k) != params.get(k)]
        raise DatabaseError(
            f"{db_path}: built with other parameters (run {last_id}): {'; '.join(diffs)}. "
            "Use the same parameters to resume, new_run=True (db build --new-run) to add a run with these, or another "
            "output file")
    con.execute("BEGIN IMMEDIATE")
    hand = (params["hand"]["name"], params["hand"]["sha256"])
    con.execute("INSERT OR IGNORE INTO hands (name, description_sha256) VALUES (?, ?)", hand)
    hand_id = con.execute("SELECT id FROM hands WHERE name=? AND description_sha256=?", hand).fetchone()[0]
    cur = con.execute("INSERT INTO runs (hand_id, parameters, version, seed, created) VALUES (?, ?, ?, ?, ?)",
                      (hand_id, json.dumps(params, sort_keys=True), params["version"], params["seed"], time.time()))
    con.execute("COMMIT")
    return int(cur.lastrowid)


def _write_result(con: sqlite3.Connection, run_id: int, scale: float, r: dict) -> None:
    """One object's grasps and its done mark (or its failure), in one transaction."""
    con.execute("BEGIN IMMEDIATE")
    try:
        if con.execute("SELECT 1 FROM tasks WHERE run_id=? AND path=? AND sha256=?",
                       (run_id, r["path"], r["sha256"])).fetchone():
            con.execute("ROLLBACK")  # another build of the same run got there first
            return
        if r["ok"]:
            o = r["object"]
            con.execute(
                "INSERT OR IGNORE INTO objects (path, sha256, scale, name, mass, volume, center_of_mass, inertia, "
                "extents, mu) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (r["path"], r["sha256"], scale, o["name"], o["mass"], o["volume"], json.dumps(o["center_of_mass"]),
                 json.dumps(o["inertia"]), json.dumps(o["extents"]), o["mu"]))
            object_id = con.execute("SELECT id FROM objects WHERE path=? AND sha256=? AND scale=?",
                                    (r["path"], r["sha256"], scale)).fetchone()[0]
            rows = []
            for rank, g in enumerate(r["grasps"], 1):
                q = g["qualities"]
                rows.append((object_id, run_id, rank, json.dumps(_pose_matrix(g)), json.dumps(g["joint_values"]),
                             json.dumps(g["contacts"]), json.dumps(q), *[q.get(c) for c in QUALITY_COLUMNS],
                             int(g["force_closure"]), g["preshape"], json.dumps(g["stats"]),
                             json.dumps({k: g.get(k) for k in EXECUTION_FIELDS}),
                             None if g.get("tws") is None else json.dumps(g["tws"]),
                             g.get("stable_pose"), g.get("stable_probability"),
                             None if g.get("world") is None else json.dumps(g["world"])))
            con.executemany(
                f"INSERT INTO grasps (object_id, run_id, rank, pose, joint_values, contacts, qualities, "
                f"{', '.join(QUALITY_COLUMNS)}, force_closure, preshape, stats, execution, tws, stable_pose, "
                f"stable_probability, world) VALUES ({', '.join('?' * (15 + len(QUALITY_COLUMNS)))})", rows)
            con.execute("INSERT INTO tasks VALUES (?, ?, ?, 'done', ?, ?, ?, ?, ?, ?, ?)",
                        (run_id, r["path"], r["sha256"], object_id, r["seed"], len(rows), r["evaluated"],
                         r["valid"], r["seconds"], r["message"] or None))
        else:
            con.execute("INSERT INTO failures (run_id, path, sha256, message) VALUES (?, ?, ?, ?)",
                        (run_id, r["path"], r["sha256"], r["error"]))
            con.execute("INSERT INTO tasks VALUES (?, ?, ?, 'failed', NULL, ?, 0, NULL, NULL, ?, ?)",
                        (run_id, r["path"], r["sha256"], r["seed"], r["seconds"], r["error"]))
        con.execute("COMMIT")
    except BaseException:
        con.execute("ROLLBACK")
        raise


def build(
    objects: Iterable[str | os.PathLike],
    out: str | os.PathLike,
    hand: str = "dlr_hand_ii",
    n: int = 50,
    *,
    time_budget: float = 30.0,
    seed: int = 0,
    evaluations: int | None = None,
    workers: int | None = None,
    scale: float = 1.0,
    mu: float | None = None,
    preshapes: list[str] | None = None,
    new_run: bool = False,
    progress: Callable[[dict], None] | None = None,
    scheduler: Any = None,
    rank_by=None,
    on_table: bool = False,
    approach: str | None = None,
    table_coverage: float = 0.9,
    max_poses: int = 5,
    **deprecated,
) -> BuildReport:
    """Plan ``n`` grasps for every mesh of ``objects`` (files and
    directories) into the SQLite file ``out``; see the module docstring.

    ``workers``: planning processes (default ``os.cpu_count()``); 1 plans in
    this process. ``scheduler``: a Dask scheduler address
    (``tcp://HOST:8786``) or a ``distributed.Client``; its workers plan
    instead (``workers`` is then ignored) and the results stream back to this
    process, the one writer. Tasks a lost worker took with it are listed in
    ``report.lost`` and planned by a re-run. ``evaluations``: the planner's ``max_evaluations`` (a
    deterministic budget); ``time_budget`` still caps each object.
    ``progress`` is called after each object with a dict (done, total,
    grasps, failed, elapsed, rate [objects/s], eta [s]). ``rank_by``: plan
    for a task wrench space (a spec as :func:`handplanner.plan`'s, e.g.
    "gravity" or "torque:z:0.1", resolved on each object; a .json file's
    space is stored with the run; default None, the OWS: QM_BF); the grasps
    then carry ``qualities["qm"]`` and ``tws``. ``on_table``: plan each
    object on a table (:meth:`handplanner.World.on_table`) in each of its
    most probable stable poses whose probabilities sum to
    ``table_coverage``, at most ``max_poses`` of them
    (:func:`handplanner.stable_poses.likeliest`), ``n`` grasps and
    ``time_budget`` per pose, ``approach`` as :func:`handplanner.plan`'s;
    each grasp stores its stable pose, the pose's probability and the world
    (columns ``stable_pose``, ``stable_probability``, ``world``), ranks
    running over the poses, the likeliest pose first. The keywords ``grasps``
    (for ``n``) and ``tws`` (for ``rank_by``) still work and warn.
    """
    import warnings

    from . import tws as _tws
    from .hand import Hand

    for old, new in (("grasps", "n"), ("tws", "rank_by")):
        if old in deprecated:
            warnings.warn(f"build({old}=...) is deprecated: use {new}", DeprecationWarning, stacklevel=2)
            if old == "grasps":
                n = deprecated.pop(old)
            else:
                rank_by = deprecated.pop(old)
    if deprecated:
        raise TypeError(f"build() got an unexpected keyword argument {sorted(deprecated)[0]!r}")
    t_start = time.perf_counter()
    if int(n) < 1:
        raise InputError(f"build: n={n} must be >= 1")
    if not (float(time_budget) > 0 and math.isfinite(float(time_budget))):
        raise InputError(f"build: time_budget={time_budget} must be a finite number of seconds > 0")
    if evaluations is not None and int(evaluations) < 1:
        raise InputError(f"build: evaluations={evaluations} must be >= 1")
    workers = (os.cpu_count() or 1) if workers is None else int(workers)
    if workers < 1:
        raise InputError(f"build: workers={workers} must be >= 1")
    table = None
    if on_table:
        from .approach import parse as parse_approach
        from .stable_poses import likeliest

        likeliest([], table_coverage, max_poses)  # checks both
        if approach is not None:
            parse_approach(approach)  # a bad approach is said before any planning
        table = {"coverage": float(table_coverage), "max_poses": int(max_poses), "approach": approach}
    elif approach is not None:
        raise InputError(f"build: approach={approach!r} is in a table's world frame: give on_table=True too")
    hand_obj = Hand.load(hand)
    for p in preshapes or ():
        hand_obj.preshape(p)
    meshes = collect_meshes(objects)
    params = _run_parameters(hand_obj.ref, n, time_budget, evaluations, seed, scale, mu, preshapes,
                             _tws.portable(rank_by), table)
    # connect before the database file is made: a wrong address changes nothing
    client = batch.connect_dask(scheduler) if scheduler is not None else None
    try:
        con = connect_for_build(out)
    except BaseException:
        if client is not None and client is not scheduler:
            client.close()
        raise
    try:
        run_id = _select_run(con, params, new_run, out)
        done = {(p, h) for p, h in con.execute("SELECT path, sha256 FROM tasks WHERE run_id=?", (run_id,))}
        todo: list[tuple[str, str]] = []
        failed_now: list[dict] = []
        for m in meshes:
            try:
                sha = file_sha256(m)
            except OSError as exc:
                sha = "unreadable"
                if (str(m), sha) not in done:
                    failed_now.append({"ok": False, "path": str(m), "sha256": sha, "seed": 0,
                                       "error": f"cannot read the file: {exc}", "seconds": 0.0})
                continue
            if (str(m), sha) not in done:
                todo.append((str(m), sha))
        report = BuildReport(run_id, len(meshes), len(meshes) - len(todo) - len(failed_now), 0, 0, 0,
                             0.0, 0.0, 0.0, min(workers, max(len(todo), 1)))
        total = len(todo) + len(failed_now)
        t0 = time.perf_counter()

        def write(r: dict) -> None:
            tw = time.perf_counter()
            _write_result(con, run_id, float(scale), r)
            report.write_seconds += time.perf_counter() - tw
            report.plan_seconds += r["seconds"]
            if r["ok"]:
                report.planned += 1
                report.grasps += len(r["grasps"])
            else:
                report.failed += 1
            if progress is not None:
                k = report.planned + report.failed
                el = time.perf_counter() - t0
                rate = k / el if el > 0 else 0.0
                progress({"done": k, "total": total, "grasps": report.grasps, "failed": report.failed,
                          "elapsed": el, "rate": rate, "eta": (total - k) / rate if rate > 0 else float("nan")})

        def store(r: dict) -> None:
            """A worker's result: written unless the writer cannot trust it."""
            reason = batch.check_result(r, params)
            if reason is not None:
                report.lost.append((r["path"], reason))
            else:
                write(r)

        for r in failed_now:
            write(r)
        if client is not None:
            report.backend = "dask"
            lost = batch.run_dask(todo, params, store, client)
            try:
                report.workers = sum(client.nthreads().values())
            except Exception:  # noqa: BLE001 - only a report figure; the scheduler may be gone
                report.workers = 0
        elif report.workers == 1 or len(todo) <= 1:
            report.workers = 1
            lost = batch.run_serial(todo, params, store, hand=hand_obj)
        else:
            report.backend = "processes"
            lost = batch.run_processes(todo, params, store, report.workers)
        report.lost.extend(lost)
        report.elapsed = time.perf_counter() - t_start
        return report
    finally:
        con.close()
        if client is not None and client is not scheduler:
            client.close()


# ---------------------------------------------------------------------------
# reading
# ---------------------------------------------------------------------------
class GraspDatabase:
    """Read access to a grasp database built by :func:`build`.

    ``GraspDatabase(path).grasps(object="cube", min_quality=0.05, top=10)``
    returns :class:`handplanner.Grasp` objects, best QM_BF first.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self._con = connect_existing(self.path, readonly=True)

    def close(self) -> None:
        self._con.close()

    def __enter__(self) -> "GraspDatabase":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def runs(self) -> list[dict]:
        """Every run: id, parameters, version, seed."""
        return [{"id": i, "parameters": json.loads(p), "version": v, "seed": s}
                for i, p, v, s in self._con.execute("SELECT id, parameters, version, seed FROM runs ORDER BY id")]

    def _run_id(self, run: int | None) -> int:
        ids = [r[0] for r in self._con.execute("SELECT id FROM runs ORDER BY id")]
        if not ids:
            raise DatabaseError(f"{self.path}: the database has no runs yet")
        if run is None:
            return ids[-1]
        if int(run) not in ids:
            raise DatabaseError(f"{self.path}: no run {run} (runs: {', '.join(map(str, ids))})")
        return int(run)

    def object_names(self, run: int | None = None) -> list[str]:
        rid = self._run_id(run)
        return [r[0] for r in self._con.execute(
            "SELECT DISTINCT o.name FROM tasks t JOIN objects o ON o.id = t.object_id WHERE t.run_id=? "
            "ORDER BY o.name", (rid,))]

    def _object_id(self, object: str, run: int) -> int:
        """The object of the run named ``object`` (its name, or its path when
        two files share a name)."""
        found = self._con.execute(
            "SELECT o.id, o.path FROM tasks t JOIN objects o ON o.id = t.object_id WHERE t.run_id=? "
            "AND (o.name=? OR o.path=?) ORDER BY o.path",
            (run, str(object), str(Path(str(object)).expanduser().resolve()))).fetchall()
        if len(found) == 1:
            return int(found[0][0])
        if not found:
            for path, message in self.failures(run):
                if str(object) in (path, Path(path).stem):
                    raise DatabaseError(f"{self.path}: {path} failed in run {run}: {message}")
            names = self.object_names(run)
            raise DatabaseError(f"{self.path}: no object named {object!r} in run {run} "
                                f"(objects: {', '.join(names) or 'none'})")
        raise DatabaseError(f"{self.path}: {len(found)} objects are named {object!r} in run {run}; "
                            f"give the path: {', '.join(p for _, p in found)}")

    def load_object(self, object: str, run: int | None = None):
        """The :class:`handplanner.GraspObject` of a stored object (name or
        path), loaded from its file with the build's scale; the file must
        still have the content that was planned."""
        from .objects import GraspObject

        rid = self._run_id(run)
        path, sha, scale = self._con.execute("SELECT path, sha256, scale FROM objects WHERE id=?",
                                             (self._object_id(object, rid),)).fetchone()
        try:
            now = file_sha256(path)
        except OSError as exc:
            raise DatabaseError(f"{self.path}: the mesh of {object!r}, {path}, is not readable ({exc.strerror})") from None
        if now != sha:
            raise DatabaseError(f"{self.path}: {path} changed since its grasps were planned (sha256 {now[:12]}... "
                                f"!= {sha[:12]}...)")
        return GraspObject.load(path, scale=scale)

    def hand(self, run: int | None = None):
        """The :class:`handplanner.Hand` the run planned with (checked
        against the stored description hash)."""
        from .hand import Hand

        rid = self._run_id(run)
        params = json.loads(self._con.execute("SELECT parameters FROM runs WHERE id=?", (rid,)).fetchone()[0])
        try:
            return Hand.from_ref(_hand_ref(params))
        except HandDescriptionError as exc:
            raise DatabaseError(f"{self.path}: run {rid}: {exc}") from None

    def failures(self, run: int | None = None) -> list[tuple[str, str]]:
        """(path, message) of every object that failed in the run."""
        rid = self._run_id(run)
        return [tuple(r) for r in self._con.execute(
            "SELECT path, message FROM failures WHERE run_id=? ORDER BY path", (rid,))]

    def rows(self, object: str | None = None, min_quality: float | None = None, top: int | None = None,
             run: int | None = None, held: bool | None = None, min_held_share: float | None = None,
             stable_pose: int | None = None) -> list[dict]:
        """Grasps as dicts: ``Grasp.to_dict()`` plus run, rank, object sha256,
        pose (4x4), and for a run planned on a table (``db build
        --on-table``) ``stable_pose``, ``stable_probability`` and ``world``
        (:meth:`handplanner.World.to_dict`). ``held=True``: only grasps that
        held in simulation (:func:`simulate_database`; on a table: lifted);
        ``held=False``: simulated ones that did not. ``min_held_share``:
        only grasps simulated with noise trials that held in at least this
        share of them. ``stable_pose``: only grasps planned with the object
        in that stable pose (0 the most probable)."""
        rid = self._run_id(run)
        where, args = ["g.run_id = ?"], [rid]
        cols = columns(self._con, "grasps")
        has_sim = "simulation" in cols
        if held is not None:
            if not has_sim:
                raise DatabaseError(f"{self.path}: no grasp has been simulated (run 'handplanner db simulate')")
            where.append("g.held = ?")
            args.append(int(bool(held)))
        if min_held_share is not None:
            if "held_share" not in cols:
                raise DatabaseError(f"{self.path}: no grasp has been simulated with noise trials "
                                    "(handplanner db simulate --trials K --pose-noise MM,DEG)")
            where.append("g.held_share >= ?")
            args.append(float(min_held_share))
        if object is not None:
            where.append("o.id = ?")
            args.append(self._object_id(object, rid))
        if min_quality is not None:
            where.append("g.qm_bf >= ?")
            args.append(float(min_quality))
        has_world = "world" in cols
        if stable_pose is not None:
            if not isinstance(stable_pose, (int, np.integer)) or isinstance(stable_pose, bool) or stable_pose < 0:
                raise InputError(f"rows: stable_pose={stable_pose!r} must be an integer >= 0 (0 the most probable)")
            if not has_world or not self._con.execute(
                    "SELECT 1 FROM grasps WHERE run_id=? AND world IS NOT NULL LIMIT 1", (rid,)).fetchone():
                raise DatabaseError(f"{self.path}: run {rid} was not planned on a table "
                                    "(handplanner db build --on-table): its grasps have no stable pose")
            where.append("g.stable_pose = ?")
            args.append(int(stable_pose))
        sql = ("SELECT g.rank, o.name, o.path, o.scale, o.sha256, r.parameters, g.pose, g.joint_values, g.contacts, "
               "g.qualities, g.force_closure, g.preshape, g.stats, " +
               ("g.execution" if "execution" in cols else "NULL") + ", " +
               ("g.simulation" if has_sim else "NULL") + ", " + ("g.tws" if "tws" in cols else "NULL") + ", " +
               ("g.stable_pose, g.stable_probability, g.world" if has_world else "NULL, NULL, NULL") +
               " FROM grasps g JOIN objects o ON o.id = g.object_id "
               "JOIN runs r ON r.id = g.run_id WHERE " + " AND ".join(where) +
               " ORDER BY g.qm_bf DESC, o.name, o.path, g.rank")
        if top is not None:
            if int(top) < 1:
                raise InputError(f"simulate_database: top={top} must be >= 1")
            sql += f" LIMIT {int(top)}"
        out = []
        for (rank, name, path, scale, sha, params, pose, jv, contacts, q, fc, preshape, stats,
             execution, simulation, task, pose_k, pose_p, world) in self._con.execute(sql, args):
            M = json.loads(pose)
            table = {}
            if world:
                w = json.loads(world)
                T_ow = np.asarray(w["transform_object_to_world"], float)
                table = {"stable_pose": pose_k, "stable_probability": pose_p, "world": w,
                         "transform_object_to_world": {"translation": T_ow[:3, 3].tolist(),
                                                       "rotation": T_ow[:3, :3].tolist()}}
            out.append({
                "run": rid, "rank": rank, "object_sha256": sha,
                "object": {"name": name, "path": path, "scale": scale},
                "hand": _hand_ref(json.loads(params)).name, "preshape": preshape,
                "transform_hand_to_object": {"translation": [row[3] for row in M[:3]],
                                             "rotation": [row[:3] for row in M[:3]]},
                "pose": M, "joint_values": json.loads(jv), "contacts": json.loads(contacts),
                "qualities": json.loads(q), "force_closure": bool(fc), "stats": json.loads(stats),
                **(json.loads(execution) if execution else {}),
                "simulation": json.loads(simulation) if simulation else None,
                "tws": json.loads(task) if task else None,
                **table,
            })
        return out

    def grasps(self, object: str | None = None, min_quality: float | None = None, top: int | None = None,
               run: int | None = None, stable_pose: int | None = None) -> list:
        """:class:`handplanner.Grasp` objects of the run (default the latest),
        best QM_BF first (on a table, with their ``transform_object_to_world``)."""
        from .grasp import Grasp

        return [Grasp.from_dict(r) for r in self.rows(object, min_quality, top, run, stable_pose=stable_pose)]

    def world(self, object: str, stable_pose: int, run: int | None = None):
        """The :class:`handplanner.World` an object's grasps in a stable pose
        were planned in (a run built with ``on_table``)."""
        from .world import World

        rows = self.rows(object=object, run=run, stable_pose=stable_pose, top=1)
        if not rows:
            raise DatabaseError(f"{self.path}: no grasp of {object!r} in stable pose {stable_pose}")
        return World.from_dict(rows[0]["world"])


def export(db_path: str | os.PathLike, out: str | os.PathLike, format: str = "json", run: int | None = None) -> int:
    """Write every grasp of the run as one row each (joint values by name):
    ``json`` (a list of :meth:`GraspDatabase.rows` dicts, readable by
    ``Grasp.from_dict``) or ``parquet`` (needs pyarrow: one column per
    quality, ``joint_values`` a struct with one field per joint name,
    ``pose`` the 4x4 hand-to-object transform as nested lists, ``contacts``
    a JSON string, ``held`` and ``simulation`` (JSON) when simulated, ``tws``
    (JSON) when ranked by a task wrench space).
    Returns the number of rows."""
    if format not in ("json", "parquet"):
        raise InputError(f"export: format={format!r} must be 'json' or 'parquet'")
    if format == "parquet":
        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError:
            raise InputError("export: format='parquet' needs pyarrow (pip install 'handplanner[parquet]'); "
                             "format='json' works without it") from None
    with GraspDatabase(db_path) as db:
        rows = db.rows(run=run)
    if format == "json":
        with open(out, "w") as fh:
            json.dump(rows, fh, indent=1)
    else:
        flat = [{"run": r["run"], "object": r["object"]["name"], "object_path": r["object"]["path"],
                 "object_sha256": r["object_sha256"], "rank": r["rank"], "hand": r["hand"],
                 "preshape": r["preshape"], "force_closure": r["force_closure"],
                 **{c: r["qualities"].get(c) for c in QUALITY_COLUMNS},
                 "pose": r["pose"], "joint_values": r["joint_values"],
                 "contacts": json.dumps(r["contacts"]),
                 "execution": json.dumps({k: r.get(k) for k in EXECUTION_FIELDS}),
                 "held": None if not r.get("simulation") else bool(r["simulation"]["held"]),
                 "held_share": None if not r.get("simulation") else r["simulation"].get("held_share"),
                 "simulation": None if not r.get("simulation") else json.dumps(r["simulation"]),
                 "tws": None if not r.get("tws") else json.dumps(r["tws"]),
                 "stable_pose": r.get("stable_pose"), "stable_probability": r.get("stable_probability"),
                 "world": None if not r.get("world") else json.dumps(r["world"])} for r in rows]
        pq.write_table(pa.Table.from_pylist(flat), str(out))
    return len(rows)


def progress_printer(stream=None) -> Callable[[dict], None] | None:
    """A progress line on a terminal (``stream``, default stderr), else None."""
    stream = stream or sys.stderr
    if not stream.isatty():
        return None

    def show(s: dict) -> None:
        eta = f"{s['eta']:.0f} s" if math.isfinite(s["eta"]) else "-"
        print(f"\r{s['done']}/{s['total']} objects  {s['grasps']} grasps  {s['failed']} failed  "
              f"{s['rate'] * 60:.1f} objects/min  ETA {eta}   ", end="", file=stream, flush=True)

    return show


def simulate_database(db_path: str | os.PathLike, object: str | None = None, top: int | None = None,
                      run: int | None = None, again: bool = False, progress: Callable[[int, int, int], None] | None = None,
                      workers: int = 1, **simulate_kwargs: Any) -> dict:
    """Simulate a run's grasps in MuJoCo (:func:`handplanner.simulate.simulate`)
    and store each result in the ``simulation`` (JSON) and ``held`` (0/1)
    columns, one transaction per object, so that ``rows(held=True)`` (``db
    query --held``) selects the grasps that hold. Grasps already simulated
    are skipped unless ``again``; ``top`` limits each object to its best N
    ranks; ``simulate_kwargs`` go to :func:`~handplanner.simulate.simulate`
    (mass, mu, bisect, ows_samples, seed, pose_noise, trials,
    friction_scale: with noise trials the ``held_share`` column holds the
    share of trials held). ``workers``: simulation processes (the results
    are a serial run's). Grasps planned on a table (``db build
    --on-table``) are lifted off it in their world (``held`` = lifted).
    ``progress(done, total, held)`` after each grasp.
    Returns the run, the counts and the seconds."""
    from .grasp import Grasp
    from .simulate import simulate

    t0 = time.perf_counter()
    if not Path(db_path).is_file():
        raise DatabaseError(f"{db_path}: no such database (build one with 'handplanner db build')")
    if top is not None and int(top) < 1:
        raise InputError(f"simulate_database: top={top} must be >= 1")
    con = connect_for_build(db_path)  # adds the columns to an older database
    con.close()
    with GraspDatabase(db_path) as db:
        rid = db._run_id(run)
        hand = db.hand(rid)
        where, args = ["g.run_id = ?"], [rid]
        if object is not None:
            where.append("g.object_id = ?")
            args.append(db._object_id(object, rid))
        if top is not None:
            where.append("g.rank <= ?")
            args.append(int(top))
        todo = db._con.execute(
            "SELECT o.id, o.path, g.rank, g.simulation IS NOT NULL FROM grasps g JOIN objects o ON o.id = g.object_id "
            "WHERE " + " AND ".join(where) + " ORDER BY o.path, g.rank", args).fetchall()
        skipped = 0 if again else sum(1 for *_, done in todo if done)
        todo = [(oid, path, rank) for oid, path, rank, done in todo if again or not done]
        by_object: dict[int, list[int]] = {}
        paths = {}
        for oid, path, rank in todo:
            by_object.setdefault(oid, []).append(rank)
            paths[oid] = path
        work = []
        worlds = {}  # a grasp planned on a table: its world (lifted off the table)
        for oid, ranks in by_object.items():
            obj = db.load_object(paths[oid], rid)
            rows = {r["rank"]: r for r in db.rows(object=paths[oid], run=rid)}
            work.append((oid, obj, [Grasp.from_dict(rows[k]) for k in ranks], ranks))
            worlds.update({(oid, k): rows[k]["world"] for k in ranks if rows[k].get("world")})
    done = held = 0
    total = len(todo)
    grasps = [g for _, _, gs, _ in work for g in gs]
    objects = [obj for _, obj, gs, _ in work for _ in gs]
    keys = [(oid, k) for oid, _, _, ranks in work for k in ranks]
    left = {oid: len(ranks) for oid, _, _, ranks in work}  # results still due per object
    # the grasps in free space in one call; those on a table, one call per world
    batches: dict[str | None, list[int]] = {}
    for i, key in enumerate(keys):
        w = worlds.get(key)
        batches.setdefault(None if w is None else json.dumps(w, sort_keys=True), []).append(i)
    results: dict[int, list] = {}
    wcon = connect_for_build(db_path)

    def step(i, g, r):  # one transaction per object, as soon as its last grasp is simulated
        nonlocal done, held
        done += 1
        held += int(r.held)
        oid, k = keys[i]
        results.setdefault(oid, []).append((k, r))
        left[oid] -= 1
        if not left[oid]:
            wcon.execute("BEGIN IMMEDIATE")
            try:
                wcon.executemany("UPDATE grasps SET simulation=?, held=?, held_share=? "
                                 "WHERE run_id=? AND object_id=? AND rank=?",
                                 [(json.dumps(r.to_dict()), int(r.held), r.held_share, rid, oid, k)
                                  for k, r in results.pop(oid)])
                wcon.execute("COMMIT")
            except BaseException:
                wcon.execute("ROLLBACK")
                raise
        if progress is not None:
            progress(done, total, held)

    try:
        for w, idx in batches.items():
            # progress(i, ...) of a batch is grasp idx[i]
            simulate([grasps[i] for i in idx], [objects[i] for i in idx] if w is None else objects[idx[0]], hand,
                     progress=lambda i, g, r, idx=idx: step(idx[i], g, r), workers=workers,
                     world=None if w is None else json.loads(w), **simulate_kwargs)
    finally:
        wcon.close()
    return {"run": rid, "simulated": done, "skipped": skipped, "held": held, "seconds": time.perf_counter() - t0}
