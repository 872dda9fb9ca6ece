"""The command line is a thin layer: its output matches the API's values."""

from __future__ import annotations

import numpy as np
import pytest

from handplanner import GraspObject
from handplanner.cli import main
from handplanner.ows import ObjectWrenchSpace


def test_ows_command_prints_the_api_ellipsoid(capsys):
    assert main(["ows", "cube", "--mu", "0.3"]) == 0
    out = capsys.readouterr().out
    ows = ObjectWrenchSpace.from_mesh(GraspObject.load("cube"), mu=0.3)
    assert f"{len(ows)} disturbance wrenches" in out
    assert f"{ows.sigma:.6g}" in out
    for t in ows.torque_semi_axes:
        assert f"{t:.6f}"[:6] in out


def test_unknown_object_is_a_clear_error_not_a_trace(capsys):
    assert main(["ows", "no_such_object.stl"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("handplanner: error:") and "no_such_object" in err


def _subcommands(parser, prefix=()):
    """(words, help text, subparser) of every subcommand, nested ones too (db build, ...)."""
    import argparse

    out = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help for a in action._choices_actions}
            for name, sub in action.choices.items():
                out.append((prefix + (name,), helps.get(name), sub))
                out += _subcommands(sub, prefix + (name,))
    return out


def _words(text: str) -> str:
    return " ".join(text.split())


def test_help_explains_every_subcommand(capsys):
    """Every subcommand has help text of its own, shown in its parent's
    --help; its own --help exits 0 and shows the help of each of its options."""
    from handplanner.cli import build_parser

    commands = _subcommands(build_parser())
    assert {"plan", "simulate", "show", "ows", "tws", "fig4", "objects", "hands", "describe-hand", "db"} <= {
        words[0] for words, _, _ in commands}
    for words, text, sub in commands:
        assert text and len(text) > 10, f"{' '.join(words)} has no help text"
        with pytest.raises(SystemExit) as exc:
            main([*words[:-1], "--help"])
        assert exc.value.code == 0
        assert _words(text)[:40] in _words(capsys.readouterr().out), f"{' '.join(words)}'s help is not in its parent's"
        with pytest.raises(SystemExit) as exc:
            main([*words, "--help"])
        assert exc.value.code == 0
        page = _words(capsys.readouterr().out)
        for action in sub._actions:
            if action.help and action.help != "==SUPPRESS==" and action.dest != "help":
                first = _words(action.help % vars(action) if "%(" in action.help else action.help)[:30]
                assert first in page, f"{' '.join(words)} --help lacks {action.dest!r}: {first!r}"


def test_plan_verbose_accounts_for_every_candidate(capsys):
    """plan --verbose: the candidates are the valid ones plus every rejection
    counted by reason, and the starts are split by kind and by preshape."""
    import re

    assert main(["plan", "cube", "-n", "1", "--time", "2", "--verbose", "--preshape", "precision4",
                 "--preshape", "open"]) == 0
    out = capsys.readouterr().out
    m = re.search(r"search: (\d+) candidates, (\d+) valid", out)
    assert m, out
    evaluated, valid = int(m.group(1)), int(m.group(2))
    rejected = [int(v) for v in re.findall(r"^\s+(\d+)\s+[\d.]+ %\s+\S", out, flags=re.M)]
    assert evaluated > 0 and valid + sum(rejected) == evaluated
    starts = {k: int(v) for k, v in re.findall(r"(proposal|random|walk) starts: (\d+)", out)}
    assert set(starts) == {"proposal", "random", "walk"} and 0 < sum(starts.values()) <= evaluated
    # the same starts, split by preshape (the two asked for)
    by_preshape = {k: int(v) for k, v in re.findall(r"preshape (\w+): (\d+) starts", out)}
    assert set(by_preshape) == {"precision4", "open"} and sum(by_preshape.values()) == sum(starts.values())
    slides = re.search(r"slides of fragile contacts off their edges: (\d+)", out)
    assert slides and sum(starts.values()) + int(slides.group(1)) <= evaluated


def test_tws_command_prints_the_spaces_extent_and_writes_it(tmp_path, capsys):
    import json

    import numpy as np

    from handplanner import tws

    out_json, out_png = tmp_path / "t.json", tmp_path / "t.png"
    assert main(["tws", "screwdriver", "--tws", "torque:z:0.1", "--out", str(out_json), "--plot", str(out_png)]) == 0
    out = capsys.readouterr().out
    assert "tz [-0.1, 0.1]" in out and "fx [0, 0]" in out
    assert json.loads(out_json.read_text())["description"]["kind"] == "torque"
    U = np.random.default_rng(0).normal(size=(50, 6))
    assert np.allclose(tws.TaskWrenchSpace.load(out_json).support(U), 0.1 * np.abs(U[:, 5]))
    assert out_png.stat().st_size > 10_000
    assert main(["tws", "mug", "--tws", "torque:z"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("handplanner: error:") and "torque:z" in err


def test_plan_simulate_without_mujoco_fails_before_the_search(monkeypatch, capsys):
    """plan --simulate without the sim extra: one line naming the extra,
    exit 2, and no search run first (plan() is never called)."""
    import sys

    import handplanner.planner as planner

    def no_search(*args, **kwargs):
        raise AssertionError("the search ran before MuJoCo was found missing")

    monkeypatch.setitem(sys.modules, "mujoco", None)  # import mujoco now raises ImportError
    monkeypatch.setattr(planner, "plan", no_search)
    assert main(["plan", "cube", "--simulate", "--time", "1"]) == 2
    err = capsys.readouterr().err
    assert "MuJoCo" in err and "sim" in err and "Traceback" not in err


def test_plan_on_a_table_and_simulate_its_lift(tmp_path, capsys):
    """plan --on-table writes the world with the grasps; simulate reads it and
    lifts the grasps off the table (each row says whether it lifted)."""
    import json

    out = tmp_path / "cyl.json"
    assert main(["plan", "cylinder", "--on-table", "--pose", "0", "-n", "2", "--evaluations", "40", "--time", "100",
                 "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["world"]["stable_pose"] == 0 and len(doc["grasps"]) >= 1
    capsys.readouterr()
    assert main(["simulate", str(out)]) == 0
    text = capsys.readouterr().out
    assert "on the table" in text and "lifted 10 cm" in text
    rows = [line for line in text.splitlines() if line.strip()[:1].isdigit() and ("lift" in line or " no " in line)]
    assert len(rows) == len(doc["grasps"])
    assert all("transform_hand_to_world" in g for g in doc["grasps"])
    from handplanner import viz

    world = viz.load_world(out)  # what `show` draws the grasps on
    assert world.stable_pose == 0 and np.allclose(world.transform_object_to_world,
                                                  doc["world"]["transform_object_to_world"])
    assert main(["show", str(out), "--html", str(tmp_path / "cyl.html")]) == 0
    assert (tmp_path / "cyl.html").stat().st_size > 0
    assert main(["plan", "cylinder", "--pose", "1", "--evaluations", "5"]) == 2
    assert "--on-table" in capsys.readouterr().err


def test_plan_no_robust_ranks_by_qm_bf(tmp_path):
    """plan --no-robust is plan(robust=False): the same grasps as the API's,
    in QM_BF order (the default's robust order: test_planner)."""
    import json

    from handplanner import plan

    out = tmp_path / "g.json"
    assert main(["plan", "cube", "-n", "3", "--evaluations", "40", "--time", "1000", "--out", str(out), "--no-robust"]) == 0
    got = [g["qualities"] for g in json.loads(out.read_text())["grasps"]]
    api = plan("cube", n=3, evaluations=40, time_budget=1e6, seed=0, robust=False)
    assert [q["qm_bf"] for q in got] == pytest.approx([g.qualities["qm_bf"] for g in api], rel=1e-12)
    assert [q["qm_bf"] for q in got] == sorted((q["qm_bf"] for q in got), reverse=True)
