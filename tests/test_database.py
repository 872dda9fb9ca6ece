"""The grasp database (issue 7): checked against plain sqlite3 reads and plan()."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import sqlite3
import subprocess
import sys
import time

import numpy as np
import pytest

from handplanner import Grasp, Hand
from handplanner.cli import main
from handplanner.database import DatabaseError, GraspDatabase, build, object_seed
from handplanner.errors import HandplannerError
from handplanner.objects import objects_dir
from handplanner.planner import plan

OBJECTS = [str(objects_dir() / f"{n}.stl") for n in ("cylinder", "sphere", "bar")]
BUDGET = dict(n=2, time_budget=120.0, seed=0, evaluations=40)
CLI_BUDGET = ["--grasps", "2", "--time", "120", "--seed", "0", "--evaluations", "40"]


def _broken(tmp_path):
    p = tmp_path / "broken.stl"
    p.write_text("this is not a mesh\n")
    return str(p)


def _content(path) -> dict:
    """Everything deterministic in a database, read with plain sqlite3."""
    con = sqlite3.connect(path)
    try:
        grasps = con.execute(
            "SELECT o.path, o.sha256, g.rank, g.pose, g.joint_values, g.contacts, g.qualities, g.qm_bf, "
            "g.force_closure, g.preshape FROM grasps g JOIN objects o ON o.id = g.object_id "
            "ORDER BY o.path, g.rank").fetchall()
        tasks = con.execute("SELECT path, sha256, status, seed, n_grasps, evaluated FROM tasks ORDER BY path").fetchall()
        failures = con.execute("SELECT path, message FROM failures ORDER BY path").fetchall()
        objects = con.execute("SELECT path, sha256, name, mass FROM objects ORDER BY path").fetchall()
        return {"grasps": grasps, "tasks": tasks, "failures": failures, "objects": objects}
    finally:
        con.close()


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted one-worker build of three objects and a broken mesh."""
    d = tmp_path_factory.mktemp("ref")
    broken = _broken(d)
    out = d / "ref.sqlite"
    rep = build(OBJECTS + [broken], out, workers=1, **BUDGET)
    return out, broken, rep


def test_build_stores_what_plan_returns(reference):
    out, broken, rep = reference
    assert (rep.objects, rep.planned, rep.failed, rep.skipped) == (4, 3, 1, 0)
    con = sqlite3.connect(out)
    assert con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    hand = Hand.load("dlr_hand_ii")
    for path in OBJECTS:
        sha = hashlib.sha256(open(path, "rb").read()).hexdigest()
        expected = plan(path, hand, n=2, time_budget=120.0, seed=object_seed(0, sha), evaluations=BUDGET["evaluations"])
        rows = con.execute(
            "SELECT g.rank, g.qm_bf, g.pose, g.joint_values, g.qualities, g.execution FROM grasps g JOIN objects o "
            "ON o.id = g.object_id WHERE o.path = ? AND o.sha256 = ? ORDER BY g.rank", (path, sha)).fetchall()
        assert len(rows) == len(expected) >= 1
        for (rank, qm, pose, jv, q, ex), g in zip(rows, expected):
            ex = json.loads(ex)
            assert ex["squeeze"] == pytest.approx(g.squeeze, abs=1e-12)
            assert ex["pregrasp"] == pytest.approx(g.pregrasp, abs=1e-12)
            assert ex["joint_torques"] == pytest.approx(g.joint_torques, abs=1e-12)
            assert np.allclose(ex["contact_forces"], g.contact_forces, atol=1e-12)
            assert qm == pytest.approx(g.quality, rel=1e-12)
            assert json.loads(q) == pytest.approx(g.qualities, rel=1e-12)
            M = np.array(json.loads(pose))
            assert np.allclose(M, g.transform_hand_to_object.homogeneous, atol=1e-12)
            assert json.loads(jv) == pytest.approx(g.joint_values, abs=1e-12)
        (status, n, seed), = con.execute("SELECT status, n_grasps, seed FROM tasks WHERE path=?", (path,))
        assert (status, n, seed) == ("done", len(expected), object_seed(0, sha))
    # the broken mesh went to failures, with the file named in the message
    (fpath, msg), = con.execute("SELECT path, message FROM failures").fetchall()
    assert fpath == broken and "broken.stl" in msg
    # run parameters and the hand description hash
    (params, seed), = con.execute("SELECT parameters, seed FROM runs").fetchall()
    params = json.loads(params)
    assert seed == 0 and params["grasps"] == 2 and params["evaluations"] == BUDGET["evaluations"]
    assert params["hand"] == {"name": "dlr_hand_ii", "description": str(hand.description_path),
                              "sha256": params["hand"]["sha256"]}
    (hsha,), = con.execute("SELECT description_sha256 FROM hands").fetchall()
    h = hashlib.sha256(hand.description_path.read_bytes() + hand.urdf_path.read_bytes()).hexdigest()
    assert hsha == h == params["hand"]["sha256"]
    con.close()


def test_api_returns_grasps_like_the_table(reference):
    out, _, _ = reference
    con = sqlite3.connect(out)
    all_q = sorted((r[0] for r in con.execute("SELECT qm_bf FROM grasps")), reverse=True)
    cylinder_q = sorted((r[0] for r in con.execute(
        "SELECT g.qm_bf FROM grasps g JOIN objects o ON o.id=g.object_id WHERE o.name='cylinder'")), reverse=True)
    con.close()
    with GraspDatabase(out) as db:
        gs = db.grasps()
        assert all(isinstance(g, Grasp) for g in gs)
        assert [g.quality for g in gs] == all_q
        assert [g.quality for g in db.grasps(object="cylinder")] == cylinder_q
        assert [g.quality for g in db.grasps(top=2)] == all_q[:2]
        thr = all_q[len(all_q) // 2]
        assert [g.quality for g in db.grasps(min_quality=thr)] == [q for q in all_q if q >= thr]
        g = db.grasps(object="sphere")[0]
        assert g.object_name == "sphere" and g.hand_name == "dlr_hand_ii"
        assert set(g.joint_values) == set(Hand.load("dlr_hand_ii").joint_names)
        with pytest.raises(DatabaseError, match="no_such_thing"):
            db.grasps(object="no_such_thing")


def test_a_database_from_before_the_execution_column_reads_and_grows_it(reference, tmp_path):
    """An older database (no ``execution`` column): its grasps load with a
    warning that names the missing fields; building into it adds the column."""
    import shutil

    out, _, _ = reference
    old = tmp_path / "old.sqlite"
    shutil.copy(out, old)
    con = sqlite3.connect(old)
    con.execute("ALTER TABLE grasps DROP COLUMN execution")
    con.commit()
    con.close()
    with GraspDatabase(old) as db, pytest.warns(UserWarning, match="no pregrasp, squeeze"):
        gs = db.grasps(object="cylinder")
    assert gs and all(g.squeeze is None and g.contact_forces is None for g in gs)
    build(OBJECTS[:1], old, workers=1, new_run=True, **{**BUDGET, "n": 1})
    with GraspDatabase(old) as db:
        (g,) = db.grasps(object="cylinder")  # the new run's grasp carries them
    assert g.squeeze is not None and g.contact_forces.shape == (len(g.contacts), 3)


def test_rerun_skips_and_other_parameters_are_refused(reference, tmp_path):
    out, broken, _ = reference
    copy = tmp_path / "copy.sqlite"
    src = sqlite3.connect(out)
    dst = sqlite3.connect(copy)
    src.backup(dst)
    src.close()
    dst.close()
    before = _content(copy)
    rep = build(OBJECTS + [broken], copy, workers=1, **BUDGET)
    assert (rep.skipped, rep.planned, rep.failed) == (4, 0, 0)
    assert _content(copy) == before
    with pytest.raises(DatabaseError, match=r"grasps 2 \(this build: 3\)"):
        build(OBJECTS, copy, workers=1, **{**BUDGET, "n": 3})
    assert main(["db", "build", OBJECTS[0], "--out", str(copy), *CLI_BUDGET[:-2], "--evaluations", "99"]) == 2
    assert _content(copy) == before
    rep = build(OBJECTS[1:2], copy, workers=1, new_run=True, **{**BUDGET, "n": 1})
    assert rep.run_id == 2 and rep.planned == 1
    with GraspDatabase(copy) as db:
        assert [g.object_name for g in db.grasps()] == ["sphere"]  # the latest run
        assert len(db.grasps(run=1)) == len(before["grasps"])


def test_sigkill_then_resume_equals_an_uninterrupted_run(reference, tmp_path):
    out, broken, _ = reference
    db = tmp_path / "killed.sqlite"
    cmd = [sys.executable, "-m", "handplanner.cli", "db", "build", *OBJECTS, broken, "--out", str(db),
           "--workers", "1", *CLI_BUDGET]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    done = 0
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        if db.exists():
            try:
                con = sqlite3.connect(db, timeout=0.1)
                done = con.execute("SELECT count(*) FROM tasks WHERE status='done'").fetchone()[0]
                con.close()
            except sqlite3.OperationalError:
                done = 0
            if done >= 1:
                break
        time.sleep(0.02)
    assert proc.poll() is None, "the build finished before it could be killed: " + proc.stderr.read().decode()
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    partial = _content(db)
    assert 1 <= len(partial["tasks"]) < 4
    # every committed object has all its grasps, and nothing else is there
    ref = _content(out)
    assert set(partial["grasps"]) <= set(ref["grasps"])
    done_paths = {t[0] for t in partial["tasks"] if t[2] == "done"}
    assert {g[0] for g in partial["grasps"]} == done_paths
    assert [g for g in ref["grasps"] if g[0] in done_paths] == partial["grasps"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert f"{len(partial['tasks'])} already done" in r.stdout
    assert _content(db) == ref


def test_two_workers_give_the_same_grasps(reference, tmp_path):
    out, broken, _ = reference
    db = tmp_path / "two.sqlite"
    rep = build(list(reversed(OBJECTS)) + [broken], db, workers=2, **BUDGET)
    assert rep.workers == 2 and rep.planned == 3 and rep.failed == 1
    assert _content(db) == _content(out)


def test_cli_query_and_export(reference, tmp_path, capsys):
    out, _, _ = reference
    con = sqlite3.connect(out)
    best = con.execute("SELECT max(qm_bf) FROM grasps").fetchone()[0]
    n_cylinder = con.execute("SELECT count(*) FROM grasps g JOIN objects o ON o.id=g.object_id "
                         "WHERE o.name='cylinder'").fetchone()[0]
    n_all = con.execute("SELECT count(*) FROM grasps").fetchone()[0]
    con.close()
    assert main(["db", "query", str(out), "--top", "1", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert len(rows) == 1 and rows[0]["qualities"]["qm_bf"] == best
    assert main(["db", "query", str(out), "--object", "cylinder"]) == 0
    text = capsys.readouterr().out
    assert text.startswith(f"{n_cylinder} grasps") and "cylinder" in text and "sphere" not in text
    assert main(["db", "query", str(out), "--min-quality", str(best), "--json"]) == 0
    assert [r["qualities"]["qm_bf"] for r in json.loads(capsys.readouterr().out)] == [best]
    exported = tmp_path / "grasps.json"
    assert main(["db", "export", str(out), "--format", "json", str(exported)]) == 0
    rows = json.load(open(exported))
    assert len(rows) == n_all
    g = Grasp.from_dict(rows[0])
    assert g.joint_stiffness and set(g.joint_stiffness) == set(g.squeeze)  # the squeeze's impedance kept
    assert g.quality == best and all(isinstance(v, float) for v in rows[0]["joint_values"].values())


def test_bad_input_is_a_clear_error(reference, tmp_path, capsys):
    out, _, _ = reference
    missing = tmp_path / "missing.sqlite"
    assert main(["db", "query", str(missing)]) == 2
    assert "missing.sqlite" in capsys.readouterr().err and not missing.exists()
    text = tmp_path / "notes.sqlite"
    text.write_text("hello, not a database " * 100)
    assert main(["db", "query", str(text)]) == 2
    assert "notes.sqlite" in capsys.readouterr().err
    other = tmp_path / "other.sqlite"
    sqlite3.connect(other).execute("CREATE TABLE t (x)").connection.commit()
    for argv in (["db", "query", str(other)], ["db", "build", OBJECTS[0], "--out", str(other), *CLI_BUDGET]):
        assert main(argv) == 2
        assert "other.sqlite" in capsys.readouterr().err
    assert main(["db", "query", str(out), "--object", "teapot"]) == 2
    assert "teapot" in capsys.readouterr().err
    assert main(["db", "build", str(tmp_path / "nothing_here"), "--out", str(tmp_path / "x.sqlite")]) == 2
    assert "nothing_here" in capsys.readouterr().err
    with pytest.raises(HandplannerError, match="missing.sqlite"):
        GraspDatabase(missing)


# ------------------------------------------------------------------ Dask
def test_dask_local_cluster_gives_the_same_grasps(reference, tmp_path, capsys):
    distributed = pytest.importorskip("distributed")
    out, broken, _ = reference
    db = tmp_path / "dask.sqlite"
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        argv = ["db", "build", *reversed(OBJECTS), broken, "--out", str(db), "--scheduler",
                cluster.scheduler_address, *CLI_BUDGET]
        assert main(argv) == 0
        assert "3 planned" in capsys.readouterr().out
        assert _content(db) == _content(out)
        # the Python API with a Client: a resumed build has nothing left to do
        with distributed.Client(cluster, set_as_default=False) as client:
            rep = build(OBJECTS + [broken], db, scheduler=client, **BUDGET)
        assert (rep.backend, rep.skipped, rep.planned) == ("dask", 4, 0)
    assert _content(db) == _content(out)


def test_unreachable_scheduler_is_a_clear_error_and_writes_nothing(tmp_path, capsys):
    db = tmp_path / "none.sqlite"
    for address, problem in (("tcp://127.0.0.1:1", "cannot connect"), ("127.0.0.1", "not a Dask scheduler address")):
        assert main(["db", "build", OBJECTS[0], "--out", str(db), "--scheduler", address, *CLI_BUDGET]) == 2
        err = capsys.readouterr().err
        assert address in err and problem in err
    assert not db.exists()


def test_results_the_writer_cannot_trust_are_not_stored(reference, tmp_path, monkeypatch):
    """A worker with another handplanner version, or another copy of a mesh:
    nothing is stored, the build says so, and a re-run plans the object."""
    from handplanner import batch

    out, _, _ = reference
    real = batch.plan_object

    def other_version(path, sha, params):
        return {**real(path, sha, params), "version": "0.0.0", "host": "worker-7"}

    monkeypatch.setattr(batch, "plan_object", other_version)
    db = tmp_path / "lost.sqlite"
    rep = build(OBJECTS[:1], db, workers=1, **BUDGET)
    assert rep.planned == 0 and len(rep.lost) == 1
    assert rep.lost[0][0] == OBJECTS[0] and "worker-7 runs handplanner 0.0.0" in rep.lost[0][1]
    assert _content(db)["tasks"] == [] and _content(db)["grasps"] == []
    monkeypatch.setattr(batch, "plan_object", real)
    rep = build(OBJECTS[:1], db, workers=1, **BUDGET)
    assert rep.planned == 1 and not rep.lost
    ref = _content(out)
    assert _content(db)["grasps"] == [g for g in ref["grasps"] if g[0] == OBJECTS[0]]
    # a worker whose copy of the file differs reports it instead of planning it
    params = json.loads(sqlite3.connect(db).execute("SELECT parameters FROM runs").fetchone()[0])
    r = batch.plan_object(OBJECTS[0], "0" * 64, params)
    assert r["lost"] and "differs from the writer's" in batch.check_result(r, params)


def test_a_worker_with_another_hand_description_is_lost(tmp_path):
    """The hand is resolved once, into a HandRef (name, description path,
    sha256): a worker whose copy of the hand's files differs from the hashed
    one reports the task lost, naming the hand, and the database refuses to
    show grasps with the changed hand."""
    import shutil

    from handplanner import batch
    from handplanner.database import _run_parameters

    copy = tmp_path / "my_hand"
    shutil.copytree(Hand.load("dlr_hand_ii").description_path.parent, copy)
    db = tmp_path / "hand.sqlite"
    assert build(OBJECTS[:1], db, hand=str(copy), workers=1, n=1, time_budget=60.0,
                 evaluations=60).planned == 1
    ref = Hand.load(copy).ref
    assert ref.description == str((copy / "hand.toml").resolve()) and ref.name == "dlr_hand_ii"
    with GraspDatabase(db) as gdb:
        assert gdb.hand().description_path == copy / "hand.toml"
    params = _run_parameters(ref, 1, 60.0, 60, 0, 1.0, None, None)
    with open(copy / "hand.toml", "a") as fh:
        fh.write("# edited after the build\n")
    r = batch.plan_object(OBJECTS[0], batch.file_sha256(OBJECTS[0]), params)
    reason = batch.check_result(r, params)
    assert r["lost"] and "another description" in reason and "dlr_hand_ii" in reason
    with GraspDatabase(db) as gdb, pytest.raises(DatabaseError, match="another description"):
        gdb.hand()


# ------------------------------------------------------------------ show, parquet
def test_db_show_writes_a_page_of_the_stored_grasps(reference, tmp_path, capsys):
    out, _, _ = reference
    with GraspDatabase(out) as db:
        cylinder = db.grasps(object="cylinder")
        assert str(db.load_object("cylinder").path) == OBJECTS[0]
    page = tmp_path / "cylinder.html"
    assert main(["db", "show", str(out), "--object", "cylinder", "--html", str(page), "--no-animation"]) == 0
    text = page.read_text()
    assert "handplanner: cylinder with dlr_hand_ii" in text and f"{len(cylinder)} grasps" in text
    assert f"QM_BF {cylinder[0].quality:.4f}" in text
    assert str(page) in capsys.readouterr().out
    assert main(["db", "show", str(out), "--object", "teapot", "--html", str(page)]) == 2
    assert "teapot" in capsys.readouterr().err
    assert main(["db", "show", str(out), "--object", "broken", "--html", str(page)]) == 2
    assert "broken.stl failed in run 1" in capsys.readouterr().err


def test_objects_sharing_a_name_are_told_apart_by_path(tmp_path, monkeypatch):
    paths = []
    for sub in ("a", "b"):
        (tmp_path / sub).mkdir()
        paths.append(tmp_path / sub / "cylinder.stl")
        paths[-1].write_bytes(open(OBJECTS[0], "rb").read())
    db = tmp_path / "twins.sqlite"
    build([tmp_path], db, workers=1, **BUDGET)
    with GraspDatabase(db) as gdb:
        with pytest.raises(DatabaseError, match="2 objects are named 'cylinder'.*a/cylinder.stl.*b/cylinder.stl"):
            gdb.grasps(object="cylinder")
        a, b = (gdb.grasps(object=str(p)) for p in paths)
        assert len(a) == len(b) >= 1 and {g.object_path for g in a} == {str(paths[0])}
        # the same content gives the same grasps (the seed follows the content)
        assert [g.quality for g in a] == [g.quality for g in b]
        monkeypatch.chdir(tmp_path)
        assert [g.object_path for g in gdb.grasps(object="b/cylinder.stl")] == [g.object_path for g in b]


def test_db_show_refuses_a_mesh_that_changed(reference, tmp_path, capsys):
    out, _, _ = reference
    mesh = tmp_path / "tri.stl"
    import trimesh

    trimesh.creation.box(extents=(0.05, 0.05, 0.05)).export(mesh)
    db = tmp_path / "changed.sqlite"
    build([str(mesh)], db, workers=1, **BUDGET)
    trimesh.creation.box(extents=(0.06, 0.05, 0.05)).export(mesh)
    assert main(["db", "show", str(db), "--object", "tri", "--html", str(tmp_path / "x.html")]) == 2
    err = capsys.readouterr().err
    assert "tri.stl changed since its grasps were planned" in err


def test_parquet_export_matches_the_json_export(reference, tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    out, _, _ = reference
    assert main(["db", "export", str(out), "--format", "json", str(tmp_path / "g.json")]) == 0
    assert main(["db", "export", str(out), "--format", "parquet", str(tmp_path / "g.parquet")]) == 0
    rows = json.load(open(tmp_path / "g.json"))
    table = pq.read_table(tmp_path / "g.parquet").to_pylist()
    assert len(table) == len(rows) >= 3
    joints = set(Hand.load("dlr_hand_ii").joint_names)
    for t, r in zip(table, rows):
        assert (t["object"], t["rank"], t["object_sha256"]) == (r["object"]["name"], r["rank"], r["object_sha256"])
        assert t["qm_bf"] == r["qualities"]["qm_bf"] and t["epsilon_l1"] == r["qualities"]["epsilon_l1"]
        assert set(t["joint_values"]) == joints and t["joint_values"] == r["joint_values"]
        assert t["pose"] == r["pose"]
        assert json.loads(t["contacts"]) == r["contacts"]


def test_a_task_lost_on_the_cluster_is_reported_and_planned_by_a_re_run(reference, tmp_path, monkeypatch):
    distributed = pytest.importorskip("distributed")
    from handplanner import batch

    out, _, _ = reference
    real = batch.plan_object

    def dies_on_the_sphere(path, sha, params):
        if path.endswith("sphere.stl"):
            raise MemoryError("worker out of memory")  # what a dying worker looks like to the client
        return real(path, sha, params)

    monkeypatch.setattr(batch, "plan_object", dies_on_the_sphere)
    db = tmp_path / "lost.sqlite"
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        rep = build(OBJECTS, db, scheduler=cluster.scheduler_address, **BUDGET)
        assert rep.planned == 2 and [p for p, _ in rep.lost] == [OBJECTS[1]]
        assert "Dask task lost: MemoryError: worker out of memory" in rep.lost[0][1]
        assert OBJECTS[1] not in {t[0] for t in _content(db)["tasks"]}
        monkeypatch.setattr(batch, "plan_object", real)
        rep = build(OBJECTS, db, scheduler=cluster.scheduler_address, **BUDGET)
        assert (rep.skipped, rep.planned, rep.lost) == (2, 1, [])
    ref = _content(out)
    assert _content(db)["grasps"] == [g for g in ref["grasps"] if g[0] in OBJECTS]


def test_out_of_memory_while_planning_is_not_the_objects_failure(reference, tmp_path, monkeypatch):
    import handplanner.planner

    out, _, _ = reference
    real = handplanner.planner.plan

    def no_memory(*args, **kwargs):
        raise MemoryError

    monkeypatch.setattr(handplanner.planner, "plan", no_memory)
    db = tmp_path / "oom.sqlite"
    rep = build(OBJECTS[:1], db, workers=1, **BUDGET)
    assert rep.failed == 0 and [p for p, _ in rep.lost] == [OBJECTS[0]] and "out of memory" in rep.lost[0][1]
    assert _content(db)["failures"] == [] and _content(db)["tasks"] == []
    monkeypatch.setattr(handplanner.planner, "plan", real)
    assert build(OBJECTS[:1], db, workers=1, **BUDGET).planned == 1
    assert _content(db)["grasps"] == [g for g in _content(out)["grasps"] if g[0] == OBJECTS[0]]


def test_parquet_without_pyarrow_is_a_clear_error(reference, tmp_path, monkeypatch, capsys):
    out, _, _ = reference
    monkeypatch.setitem(sys.modules, "pyarrow", None)  # import pyarrow now raises ImportError
    monkeypatch.setitem(sys.modules, "pyarrow.parquet", None)
    target = tmp_path / "g.parquet"
    assert main(["db", "export", str(out), "--format", "parquet", str(target)]) == 2
    assert "pyarrow" in capsys.readouterr().err and not target.exists()


def test_a_build_for_a_task_wrench_space_stores_it_per_grasp(tmp_path, capsys):
    """db build --tws torque:z:0.05 on one object: its grasps are plan()'s
    with tws (the same qualities, "qm" among them), each row carries the
    space's description, the run its spec; a bad spec is refused before
    anything is written."""
    db = tmp_path / "task.sqlite"
    assert main(["db", "build", OBJECTS[0], "--out", str(db), "--workers", "1", "--tws", "torque:z:0.05",
                 *CLI_BUDGET]) == 0
    rows = GraspDatabase(db).rows()
    assert rows and all(r["tws"] == {"kind": "torque", "axis": [0.0, 0.0, 1.0], "magnitude": 0.05,
                                     "both_senses": True} for r in rows)
    sha = hashlib.sha256(open(OBJECTS[0], "rb").read()).hexdigest()
    expected = plan(OBJECTS[0], Hand.load("dlr_hand_ii"), n=2, time_budget=120.0, seed=object_seed(0, sha),
                    evaluations=BUDGET["evaluations"], rank_by="torque:z:0.05")
    ranked = sorted(rows, key=lambda r: r["rank"])  # rank: the task's order (the listing is by QM_BF)
    assert [r["qualities"]["qm"] for r in ranked] == pytest.approx([g.qualities["qm"] for g in expected], rel=1e-12)
    assert GraspDatabase(db).runs()[-1]["parameters"]["tws"] == "torque:z:0.05"
    bad = tmp_path / "bad.sqlite"
    assert main(["db", "build", OBJECTS[0], "--out", str(bad), "--tws", "torque:z", *CLI_BUDGET]) == 2
    assert "torque:z" in capsys.readouterr().err and not bad.exists()


def test_a_build_on_a_table_stores_each_stable_pose_and_queries_by_it(reference, tmp_path, capsys):
    """db build --on-table on the cylinder (its likeliest pose, --max-poses 1):
    the pose's grasps are plan(scene=World.on_table)'s; the stable pose, its
    probability and the world in columns; rows by stable pose;
    transform_hand_to_world the product of the two transforms; db simulate
    lifts them off their table. A free-space run has no stable pose. The
    poses a build plans: the likeliest covering 90 %, at most max_poses."""
    from handplanner import World
    from handplanner.database import simulate_database
    from handplanner.objects import GraspObject
    from handplanner.stable_poses import likeliest

    obj = GraspObject.load(OBJECTS[0])
    poses = obj.stable_poses()
    probs = [p.probability for p in poses]
    k_last = next(k for k in range(len(probs)) if sum(probs[:k + 1]) >= 0.9)  # independent of likeliest()
    assert likeliest(poses) == list(range(min(k_last + 1, 5)))
    assert likeliest(poses, 0.9, 1) == [0] and likeliest(poses, 1.0) == list(range(min(len(poses), 5)))
    db = tmp_path / "table.sqlite"
    assert main(["db", "build", OBJECTS[0], "--out", str(db), "--workers", "1", "--on-table", "--max-poses", "1",
                 *CLI_BUDGET]) == 0
    sha = hashlib.sha256(open(OBJECTS[0], "rb").read()).hexdigest()
    hand = Hand.load("dlr_hand_ii")
    with GraspDatabase(db) as d:
        rows = d.rows()
        assert rows and {r["stable_pose"] for r in rows} == {0}
        world = World.on_table(obj, 0)
        expected = plan(obj, hand, n=2, time_budget=120.0, seed=object_seed(0, sha),
                        evaluations=BUDGET["evaluations"], scene=world)
        mine = sorted(d.rows(stable_pose=0), key=lambda r: r["rank"])
        assert [r["qualities"]["qm_bf"] for r in mine] == pytest.approx([g.quality for g in expected], rel=1e-12)
        assert all(r["stable_probability"] == pytest.approx(probs[0]) for r in mine)
        assert all(np.allclose(r["world"]["transform_object_to_world"], world.transform_object_to_world)
                   for r in mine)
        for g in d.grasps(stable_pose=0):
            M = np.asarray(world.transform_object_to_world) @ g.transform_hand_to_object.homogeneous
            assert np.allclose(g.transform_hand_to_world.homogeneous, M, atol=1e-12)
        assert d.rows(stable_pose=1) == []
        assert d.runs()[-1]["parameters"]["on_table"] == {"coverage": 0.9, "max_poses": 1, "approach": None}
    assert main(["db", "query", str(db), "--stable-pose", "0"]) == 0
    out = capsys.readouterr().out
    assert f"{len(rows)} grasps" in out and "lifted" in out
    rep = simulate_database(db, top=1)
    (r,) = [x for x in GraspDatabase(db).rows() if x["rank"] == 1]
    assert rep["simulated"] == 1 and r["simulation"]["lift_height"] is not None  # lifted off its table
    free, _, _ = reference
    with GraspDatabase(free) as d, pytest.raises(DatabaseError, match="not planned on a table"):
        d.rows(stable_pose=0)
    assert main(["db", "build", OBJECTS[0], "--out", str(tmp_path / "x.sqlite"), "--approach", "top",
                 *CLI_BUDGET]) == 2
    assert "on_table" in capsys.readouterr().err and not (tmp_path / "x.sqlite").exists()
