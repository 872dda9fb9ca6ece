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

OBJECTS = [str(objects_dir() / f"{n}.stl") for n in ("cube", "sphere", "box")]
BUDGET = dict(grasps=2, time_budget=120.0, seed=0, evaluations=200)
CLI_BUDGET = ["--grasps", "2", "--time", "120", "--seed", "0", "--evaluations", "200"]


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
        expected = plan(path, hand, n=2, time_budget=120.0, seed=object_seed(0, sha), max_evaluations=200)
        rows = con.execute(
            "SELECT g.rank, g.qm_bf, g.pose, g.joint_values, g.qualities FROM grasps g JOIN objects o "
            "ON o.id = g.object_id WHERE o.path = ? AND o.sha256 = ? ORDER BY g.rank", (path, sha)).fetchall()
        assert len(rows) == len(expected) >= 1
        for (rank, qm, pose, jv, q), g in zip(rows, expected):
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
    assert seed == 0 and params["grasps"] == 2 and params["evaluations"] == 200 and params["hand"] == "dlr_hand_ii"
    (hsha,), = con.execute("SELECT description_sha256 FROM hands").fetchall()
    h = hashlib.sha256(hand.description_path.read_bytes() + hand.urdf_path.read_bytes()).hexdigest()
    assert hsha == h == params["hand_description_sha256"]
    con.close()


def test_api_returns_grasps_like_the_table(reference):
    out, _, _ = reference
    con = sqlite3.connect(out)
    all_q = sorted((r[0] for r in con.execute("SELECT qm_bf FROM grasps")), reverse=True)
    cube_q = sorted((r[0] for r in con.execute(
        "SELECT g.qm_bf FROM grasps g JOIN objects o ON o.id=g.object_id WHERE o.name='cube'")), reverse=True)
    con.close()
    with GraspDatabase(out) as db:
        gs = db.grasps()
        assert all(isinstance(g, Grasp) for g in gs)
        assert [g.quality for g in gs] == all_q
        assert [g.quality for g in db.grasps(object="cube")] == cube_q
        assert [g.quality for g in db.grasps(top=2)] == all_q[:2]
        thr = all_q[len(all_q) // 2]
        assert [g.quality for g in db.grasps(min_quality=thr)] == [q for q in all_q if q >= thr]
        g = db.grasps(object="sphere")[0]
        assert g.object_name == "sphere" and g.hand_name == "dlr_hand_ii"
        assert set(g.joint_values) == set(Hand.load("dlr_hand_ii").joint_names)
        with pytest.raises(DatabaseError, match="no_such_thing"):
            db.grasps(object="no_such_thing")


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
        build(OBJECTS, copy, workers=1, **{**BUDGET, "grasps": 3})
    assert main(["db", "build", OBJECTS[0], "--out", str(copy), *CLI_BUDGET[:-2], "--evaluations", "99"]) == 2
    assert _content(copy) == before
    rep = build(OBJECTS[1:2], copy, workers=1, new_run=True, **{**BUDGET, "grasps": 1})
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
    n_cube = con.execute("SELECT count(*) FROM grasps g JOIN objects o ON o.id=g.object_id "
                         "WHERE o.name='cube'").fetchone()[0]
    n_all = con.execute("SELECT count(*) FROM grasps").fetchone()[0]
    con.close()
    assert main(["db", "query", str(out), "--top", "1", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert len(rows) == 1 and rows[0]["qualities"]["qm_bf"] == best
    assert main(["db", "query", str(out), "--object", "cube"]) == 0
    text = capsys.readouterr().out
    assert text.startswith(f"{n_cube} grasps") and "cube" in text and "sphere" not in text
    assert main(["db", "query", str(out), "--min-quality", str(best), "--json"]) == 0
    assert [r["qualities"]["qm_bf"] for r in json.loads(capsys.readouterr().out)] == [best]
    exported = tmp_path / "grasps.json"
    assert main(["db", "export", str(out), "--format", "json", str(exported)]) == 0
    rows = json.load(open(exported))
    assert len(rows) == n_all
    g = Grasp.from_dict(rows[0])
    assert g.quality == best and all(isinstance(v, float) for v in rows[0]["joint_values"].values())
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        capsys.readouterr()
        assert main(["db", "export", str(out), "--format", "parquet", str(tmp_path / "g.parquet")]) == 2
        assert "pyarrow" in capsys.readouterr().err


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
