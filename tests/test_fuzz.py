"""The fuzzed input battery: every mesh a user has either plans or is refused in one line.

Each case of :mod:`fuzz_meshes` (a seeded generator of broken, odd and huge
meshes) is written to a file and run through load -> OWS -> plan (a small
budget) -> the independent grasp checks, and a database build: either grasps
that pass the checks, with no NaN anywhere in their record, or one line of
MeshError naming the file and the problem, and in a database its recorded
failure and nothing else. The default run has the named cases (one each); the
slow suite (``python -m pytest -m slow tests/test_fuzz.py``) runs hundreds of
random compositions of defects.
"""

from __future__ import annotations

import importlib.util
import json
import math
import warnings

import numpy as np
import pytest

from fuzz_meshes import cases, random_cases, write
from handplanner import GraspObject
from handplanner.cli import main
from handplanner.database import GraspDatabase, build
from handplanner.errors import InputError, MeshError
from handplanner.ows import ObjectWrenchSpace
from handplanner.planner import plan
from helpers import recheck

#: The named cases a planner must refuse, and what the one line says.
REFUSED = {
    "nan_vertex": "NaN or infinite",
    "inf_vertex": "NaN or infinite",
    "single_triangle": "zero volume",
    "flat_square": "zero volume",
    "millimetres": "scale=0.001",
    "tiny": "smaller than 5 mm",
}
CASES = cases(0)


def _finite(value) -> bool:
    """No NaN or inf anywhere in a JSON-like value."""
    if isinstance(value, dict):
        return all(_finite(v) for v in value.values())
    if isinstance(value, (list, tuple)):
        return all(_finite(v) for v in value)
    if isinstance(value, float):
        return math.isfinite(value)
    return True


def _plans_or_refuses(path, name: str, hand, expect_refusal: bool | None, simulate: bool = False,
                      reason: str | None = None) -> str:
    """Run one file through the pipeline; 'planned', 'refused' or (a random
    case, ``expect_refusal`` None) 'no grasp', asserting the contract of
    each: a refusal is a MeshError saying ``reason`` when one is given.
    ``simulate``: the planned grasps also in MuJoCo (when the sim extra is
    installed)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # repairs are reported as warnings; they are allowed
            obj = GraspObject.load(path)
    except (MeshError, InputError) as exc:
        msg = str(exc)
        assert "\n" not in msg and str(path) in msg, msg
        assert expect_refusal in (None, True), f"{name} was refused: {msg}"
        assert reason is None or (isinstance(exc, MeshError) and reason in msg), msg
        return "refused"
    assert expect_refusal in (None, False), f"{name} loaded but should have been refused"
    ows = ObjectWrenchSpace.from_mesh(obj, mu=0.5)
    assert np.all(np.isfinite(ows.samples)) and np.all(np.isfinite(ows.torque_semi_axes))
    result = plan(obj, hand, 2, evaluations=20, time_budget=120, seed=0)
    if not result and expect_refusal is None:
        # a random case may be too small for the hand or need more than 20
        # candidates: the planner says so in one line naming the object
        assert result.message and "\n" not in result.message and obj.name in result.message, result.message
        return "no grasp"
    assert len(result) >= 1, f"{name}: no grasp in 20 candidates ({result.message})"
    for g in result:
        recheck(g, hand, obj)
        assert _finite(json.loads(json.dumps(g.to_dict()))), name
    if simulate and importlib.util.find_spec("mujoco") and importlib.util.find_spec("coacd"):
        from handplanner.simulate import simulate as run

        for r in run(list(result), obj, hand):
            assert _finite(r.to_dict()), name
    return "planned"


#: Named cases simulated in the default suite: one per kind of collision
#: geometry (convex as it is, decomposed, several shells); the others, among
#: them two whose convex decomposition takes 10-60 s (the can-like mesh, the
#: fin), in the slow suite.
SIMULATED = {"clean_box", "degenerate_faces", "disjoint_shells", "overlapping_shells"}


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_a_users_mesh_plans_or_is_refused_in_one_line(case, tmp_path, dlr, monkeypatch):
    name, v, f = case
    path = write(tmp_path, name, v, f)
    monkeypatch.setenv("HANDPLANNER_CACHE", str(tmp_path))  # decomposed afresh, not read from a cache
    _plans_or_refuses(path, name, dlr, name in REFUSED, simulate=name in SIMULATED, reason=REFUSED.get(name))


def test_the_can_like_mesh_plans_with_its_defects_repaired(tmp_path, dlr):
    # the can: two open shells and degenerate faces; the mesh's own
    # vertex normals include zero-length ones (vertices of slivers only)
    name, v, f = next(c for c in CASES if c[0] == "can_like_two_open_shells")
    path = write(tmp_path, name, v, f)
    with pytest.warns(UserWarning, match="not watertight"):
        obj = GraspObject.load(path)
    assert obj.approximate and any("degenerate" in r for r in obj.repairs)
    assert _plans_or_refuses(path, name, dlr, False) == "planned"


def test_a_refused_mesh_is_one_line_on_the_command_line(tmp_path, capsys):
    name, v, f = next(c for c in CASES if c[0] == "nan_vertex")
    path = write(tmp_path, name, v, f)
    assert main(["plan", str(path), "-n", "1", "--evaluations", "5"]) == 2
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and err.count("\n") == 0 and str(path) in err and "NaN" in err


def test_a_database_records_a_refused_mesh_as_a_failure_and_nothing_else(tmp_path, dlr):
    chosen = ("clean_box", "can_like_two_open_shells", "nan_vertex", "flat_square")
    paths = {n: write(tmp_path, n, v, f) for n, v, f in CASES if n in chosen}
    out = tmp_path / "fuzz.sqlite"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        report = build(list(paths.values()), out, n=2, evaluations=20, time_budget=120, workers=1)
    assert report.failed == 2
    with GraspDatabase(out) as db:
        failed = dict(db.failures())
        assert set(failed) == {str(paths["nan_vertex"]), str(paths["flat_square"])}
        assert all("\n" not in m and m for m in failed.values())
        stored = {r["object"]["name"] for r in db.rows()}
        assert stored == {"clean_box", "can_like_two_open_shells"}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted({c[0] for c in CASES} - set(REFUSED) - SIMULATED))
def test_the_other_named_cases_simulate(name, tmp_path, dlr, monkeypatch):
    monkeypatch.setenv("HANDPLANNER_CACHE", str(tmp_path))
    _, v, f = next(c for c in CASES if c[0] == name)
    assert _plans_or_refuses(write(tmp_path, name, v, f), name, dlr, False, simulate=True) == "planned"


@pytest.mark.slow
@pytest.mark.parametrize("block", range(10))
def test_random_defects_plan_or_are_refused(block, tmp_path, dlr):
    for name, v, f in random_cases(1000 + block, 30):
        _plans_or_refuses(write(tmp_path, name, v, f), name, dlr, None)


def test_a_scan_above_the_face_limit_is_simplified_keeping_its_shape(monkeypatch):
    import trimesh

    from handplanner import objects
    from handplanner.objects import MeshRepairWarning

    # the limits scaled down 5 x (100k -> 20k faces, simplified to 4k): the same code, a second faster
    monkeypatch.setattr(objects, "MAX_FACES", 20_000)
    monkeypatch.setattr(objects, "SIMPLIFIED_FACES", 4_000)
    scan = trimesh.creation.icosphere(subdivisions=6, radius=0.035)  # 81,920 faces
    with pytest.warns(MeshRepairWarning, match="simplified from 81920"):
        obj = GraspObject.from_mesh(scan, name="scan")
    assert abs(len(obj.mesh.faces) - 4_000) <= 0.01 * 4_000
    assert obj.mesh.is_watertight
    # the shape kept: the volume within 0.2 % of the sphere's, every vertex on it within 0.2 mm
    assert obj.volume == pytest.approx(4.0 / 3.0 * math.pi * 0.035**3, rel=2e-3)
    assert np.max(np.abs(np.linalg.norm(obj.mesh.vertices, axis=1) - 0.035)) < 2e-4


@pytest.mark.slow
def test_a_million_face_scan_plans_after_simplification(dlr):
    import trimesh

    scan = trimesh.creation.icosphere(subdivisions=8, radius=0.035)  # 1,310,720 faces
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        obj = GraspObject.from_mesh(scan, name="scan1m")
    result = plan(obj, dlr, 2, evaluations=20, time_budget=300, seed=0)
    assert len(result) >= 1
    for g in result:
        recheck(g, dlr, obj)


def test_an_unwritable_output_is_said_before_the_search(tmp_path, capsys):
    # the search would take its whole time budget, then fail to write: refused first
    missing = tmp_path / "no" / "such" / "dir" / "grasps.json"
    assert main(["plan", "box", "-n", "1", "--time", "600", "--out", str(missing)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "does not exist" in err and str(missing) in err
    assert main(["plan", "box", "-n", "1", "--time", "600", "--out", str(tmp_path)]) == 2
    assert "is a directory" in capsys.readouterr().err


def test_db_build_says_a_missing_simulator_before_it_builds(tmp_path, monkeypatch, capsys):
    from handplanner import database, simulate
    from handplanner.errors import SimulationError

    def missing():
        raise SimulationError("MuJoCo is not installed (test)")

    def never(*a, **k):
        raise AssertionError("the build ran before the simulator was checked")

    monkeypatch.setattr(simulate, "check_available", missing)
    monkeypatch.setattr(database, "build", never)
    assert main(["db", "build", "box", "--out", str(tmp_path / "db.sqlite"), "--simulate"]) == 2
    assert "MuJoCo is not installed (test)" in capsys.readouterr().err


def test_the_first_compilation_is_announced_with_its_cache(tmp_path, monkeypatch, caplog, dlr, cylinder):
    import logging

    from handplanner.candidates import Problem, _announce_compilation

    problem = Problem(cylinder, dlr, 0.5, ["precision4"])
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))  # as numba sees an empty cache
    with caplog.at_level(logging.INFO, logger="handplanner"):
        problem.warm_up()
    said = [r.getMessage() for r in caplog.records if r.name == "handplanner"]
    assert len(said) == 1 and said[0].startswith("compiling the planner's kernels") and str(tmp_path) in said[0]
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="handplanner"):
        problem.warm_up()  # once per process: the next plan() does not look (nor say it) again
    assert not [r for r in caplog.records if r.name == "handplanner"]
    (tmp_path / "handplanner").mkdir()
    (tmp_path / "handplanner" / "_kernels.qm-1.py312.nbi").write_bytes(b"")
    _announce_compilation.cache_clear()  # a new process, now with the cache filled
    with caplog.at_level(logging.INFO, logger="handplanner"):
        problem.warm_up()
    assert not [r for r in caplog.records if r.name == "handplanner"]
