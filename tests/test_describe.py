"""Hand descriptions generated from a bare URDF (handplanner.describe, Hand.from_urdf)."""

from __future__ import annotations

import math
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
import trimesh

from handplanner import GraspObject, Hand
from handplanner.describe import describe_urdf
from handplanner.description import description_toml, merge_description
from handplanner.errors import HandDescriptionError
from handplanner.planner import plan
from helpers import urdf_file, urdf_finger, urdf_joint, urdf_link

DLR_URDF = Hand.load("dlr_hand_ii").urdf_path
ALLEGRO_URDF = Hand.load("allegro_right").urdf_path


# ------------------------------------------------------------------ URDF builder
def three_finger_hand(tmp_path, tip=("sphere", 0.009)) -> str:
    """Two fingers side by side (y = +-0.025) on the palm's top, and a
    thumb on its front (+x) face pointing up, flexing toward -x (toward the
    fingers' pads, which flex toward +x)."""
    body = (urdf_finger("a", (0.0, 0.025, 0.03), (0, 0, 0), tip)
            + urdf_finger("b", (0.0, -0.025, 0.03), (0, 0, 0), tip)
            # the thumb: rotated pi about z, so that its +y flexion curls toward -x
            + urdf_finger("t", (0.06, 0.0, 0.0), (0, 0, math.pi), tip))
    return urdf_file(tmp_path, body, "three")


def parallel_gripper(tmp_path) -> str:
    """Two box fingers on prismatic joints along y, closing toward each other."""
    body = [
        urdf_link("left", ("box", 0.012, 0.01, 0.05), (0, 0, 0.025)),
        urdf_joint("left_slide", "prismatic", "palm", "left", (0, 0.05, 0.03), axis=(0, -1, 0), limits=(0.0, 0.045)),
        urdf_link("right", ("box", 0.012, 0.01, 0.05), (0, 0, 0.025)),
        urdf_joint("right_slide", "prismatic", "palm", "right", (0, -0.05, 0.03), axis=(0, 1, 0), limits=(0.0, 0.045)),
    ]
    return urdf_file(tmp_path, body, "gripper", palm=("box", 0.03, 0.12, 0.06))


# ----------------------------------------------------------- the two known hands
def _closing_signs(hand: Hand) -> dict[str, int]:
    """Every joint's closing sign over the hand's preshapes (0: never closes)."""
    out = {}
    for p in hand.preshapes:
        for j, d in hand.preshape(p).closing.items():
            if d:
                assert out.get(j, d) == d, f"{hand.name}: joint {j} closes both ways"
                out[j] = d
    return out


@pytest.mark.parametrize("name, urdf", [("dlr_hand_ii", DLR_URDF), ("allegro_right", ALLEGRO_URDF)])
def test_generated_description_matches_the_written_one(name, urdf):
    written, generated = Hand.load(name), Hand.from_urdf(urdf)
    assert [f.name for f in generated.fingers] == [f.name for f in written.fingers]
    assert generated.thumb == written.thumb == "thumb"
    for fw, fg in zip(written.fingers, generated.fingers):
        assert fg.joints == fw.joints, fw.name
        assert fg.tip_frame == fw.tip_frame, fw.name
        assert abs(fg.tip_radius - fw.tip_radius) <= 1e-3, fw.name
    # the same fingertip centres at the written precision preshape's joint values
    q = written.preshape("precision4").q()
    np.testing.assert_allclose(generated.fingertip_positions(q), written.fingertip_positions(q), atol=1e-9)
    # every joint the written precision preshape closes, the generated one
    # closes the same way; a joint both close anywhere, the same way (the
    # Allegro's written open and power also turn the thumb's rotation
    # joint_13.0, which the generated preshapes hold)
    precision_w = {j: d for j, d in written.preshape("precision4").closing.items() if d}
    assert precision_w, name
    for j, d in precision_w.items():
        got = generated.preshape("precision").closing[j]
        assert got == d, f"{name}: joint {j} closes {got} in the generated precision, {d} in the written precision4"
    signs_w, signs_g = _closing_signs(written), _closing_signs(generated)
    for j in set(signs_w) & set(signs_g):
        assert signs_g[j] == signs_w[j], j
    assert generated.coupled == written.coupled
    # the approach: the palm normal within 15 degrees of the written one
    assert math.degrees(math.acos(float(generated.approach @ written.approach))) < 15.0
    assert {p: generated.preshape(p).kind for p in generated.preshapes} == {
        "open": "precision", "precision": "precision", "pinch": "precision", "power": "power"}


def test_dlr_thumb_base_rotation_is_a_palm_joint():
    """The DLR Hand II's thumb_palm (the thumb's fourth joint, the others have
    three) is set by every preshape and closes in none."""
    hand = Hand.from_urdf(DLR_URDF)
    assert all("thumb_palm" not in f.joints for f in hand.fingers)
    for p in hand.preshapes:
        assert hand.preshape(p).closing["thumb_palm"] == 0
        assert hand.preshape(p).start["thumb_palm"] > 0.5  # turned toward opposition (its range is [0, pi/2])


@pytest.mark.parametrize("urdf, objects", [(DLR_URDF, ("mug", "cylinder")), (ALLEGRO_URDF, ("cube", "cylinder"))])
def test_planning_with_generated_descriptions_finds_valid_grasps(urdf, objects):
    hand = Hand.from_urdf(urdf)
    for name in objects:
        r = plan(GraspObject.load(name), hand, n=3, time_budget=1000.0, seed=0, evaluations=40)
        assert r.valid >= 1, (hand.name, name, r.reasons)
        assert r[0].preshape == "precision"


def test_toml_round_trip_and_a_partial_hand_toml(tmp_path):
    desc = describe_urdf(ALLEGRO_URDF)
    text = description_toml(desc)
    assert tomllib.loads(text) == {k: v for k, v in desc.items() if k != "derived"}
    # a hand.toml of a few values beside the URDF: the rest is generated
    urdf = tmp_path / "allegro.urdf"
    urdf.write_text(ALLEGRO_URDF.read_text())
    (tmp_path / "hand.toml").write_text('urdf = "allegro.urdf"\nmu = 0.8\n[[fingers]]\nname = "index"\ntip_radius = 0.011\n')
    for hand in (Hand.load(tmp_path / "hand.toml"), Hand.load(urdf)):
        assert hand.mu == 0.8
        assert [f.tip_radius for f in hand.fingers] == [0.012, 0.011, 0.012, 0.012]
        assert hand.preshapes == ("open", "precision", "pinch", "power")
    # the hand reloads from its reference (a planning worker, a database)
    hand = Hand.load(urdf)
    again = Hand.from_ref(hand.ref)
    assert again.description_sha256() == hand.description_sha256()
    merged = merge_description(desc, {"fingers": [{"name": "left", "joints": ["joint_0.0"]}]})
    assert [f["name"] for f in merged["fingers"]] == ["left"]  # other names: the written list replaces


def test_unseen_left_allegro_loads_mirrored_and_plans():
    """example-robot-data's left Allegro (no description written for it):
    the right hand's fingers, thumb and closing signs, its fingertips the
    right hand's mirrored in the palm's x-z plane at the same joint values,
    and valid grasps."""
    right = Hand.from_urdf(ALLEGRO_URDF)
    left = Hand.from_urdf(ALLEGRO_URDF.with_name("allegro_left_hand.urdf"))
    assert [(f.name, f.joints, f.tip_radius) for f in left.fingers] == [(f.name, f.joints, f.tip_radius) for f in right.fingers]
    assert left.preshape("precision").closing == right.preshape("precision").closing
    q = right.preshape("precision").q()
    np.testing.assert_allclose(left.fingertip_positions(q) * [1.0, -1.0, 1.0], right.fingertip_positions(q), atol=2e-3)
    r = plan(GraspObject.load("cube"), left, n=3, time_budget=1000.0, seed=0, evaluations=40)
    assert r.valid >= 1, r.reasons


def test_generated_joint_stiffness_and_finger_force():
    """joint_stiffness: the squeeze (half of max_finger_force) at the median
    finger length (knuckle to tip centre) deflects a joint by
    SQUEEZE_DEFLECTION; max_finger_force: the least effort / lever, at most
    MAX_FINGER_FORCE (the DLR Hand II's 10 N m joints on a 0.155 m finger: 64 N)."""
    from handplanner.describe import MAX_FINGER_FORCE, SQUEEZE_DEFLECTION

    hand = Hand.from_urdf(DLR_URDF)
    assert hand.max_finger_force == MAX_FINGER_FORCE
    q = hand.preshape("precision").q()
    tips = hand.fingertip_positions(q)
    lengths = [np.linalg.norm(tips[k] - _joint_origin(hand, q, f.length_from)) for k, f in enumerate(hand.fingers)]
    expected = 0.5 * hand.max_finger_force * float(np.median(lengths)) / SQUEEZE_DEFLECTION
    assert all(abs(v - expected) < 1e-2 for v in hand.joint_stiffness.values())


def _joint_origin(hand: Hand, q, joint: str) -> np.ndarray:
    import pinocchio as pin

    data = hand.model.createData()
    pin.forwardKinematics(hand.model, data, q)
    return np.array(data.oMi[hand.model.getJointId(joint)].translation)


# ------------------------------------------------------------ hands written here
def test_three_finger_hand_loads_and_plans(tmp_path):
    hand = Hand.from_urdf(three_finger_hand(tmp_path))
    by_joints = {f.joints[0]: f for f in hand.fingers}
    assert by_joints["t_abduction"].name == "thumb"  # the finger that closes against the others
    assert {by_joints["a_abduction"].name, by_joints["b_abduction"].name} == {"index", "middle"}
    # the fingers flex toward +x (positive rotation about y of a finger along z),
    # the thumb (turned by pi about z) toward -x: positive too
    signs = _closing_signs(hand)
    for f in "abt":
        assert signs[f"{f}_flex0"] == signs[f"{f}_flex1"] == 1
        assert f"{f}_abduction" not in signs
    assert hand.approach @ np.array([1.0, 0.0, 0.0]) > 0.9  # the fingers' pads face +x
    assert all(abs(f.tip_radius - 0.009) < 1e-9 for f in hand.fingers)
    r = plan(GraspObject.load("cylinder", scale=0.6), hand, n=3, time_budget=1000.0, seed=0, evaluations=60)
    assert r.evaluated == 60 and r.valid >= 1, r.reasons


def test_parallel_gripper_loads_and_closes(tmp_path):
    hand = Hand.from_urdf(parallel_gripper(tmp_path))
    assert len(hand.fingers) == 2 and hand.thumb in [f.name for f in hand.fingers]
    signs = _closing_signs(hand)
    assert signs == {"left_slide": 1, "right_slide": 1}  # each slides toward the other (its axis points inward)
    ps = hand.preshape("precision")
    gap = lambda q: float(np.linalg.norm(np.subtract(*hand.fingertip_positions(q))))  # noqa: E731
    assert gap(ps.q_at(0.02)) == pytest.approx(gap(ps.q()) - 0.04, abs=1e-9)
    # the approach: along the fingers (+z), not across them
    assert hand.approach @ np.array([0.0, 0.0, 1.0]) > 0.95
    # box fingers: the tip sphere is the widest that fits the box's end
    assert all(abs(f.tip_radius - 0.005) < 1e-3 for f in hand.fingers)
    r = plan(GraspObject.load("cube", scale=0.5), hand, n=3, time_budget=1000.0, seed=0, evaluations=30)
    assert r.evaluated == 30
    # the fingers reach the object (two point contacts cannot be force closure)
    assert r.reasons.get("not force closure", 0) > 0, r.reasons


@pytest.mark.parametrize("tip", ["cylinder", "mesh"])
def test_tip_sphere_of_a_cylinder_or_a_mesh(tmp_path, tip):
    """A cylinder's far end inset by its radius; a capsule mesh's cap: the
    sphere of its radius at its end, within 1 mm."""
    r, length = 0.01, 0.03
    if tip == "cylinder":
        geometry, expected = ("cylinder", r, length), np.array([0.0, 0.0, length - r])
    else:
        capsule = trimesh.creation.capsule(height=length - 2 * r, radius=r)  # along z, centred
        capsule.apply_translation([0.0, 0.0, length / 2])
        capsule.export(tmp_path / "tip.stl")
        geometry, expected = ("mesh", str(tmp_path / "tip.stl")), np.array([0.0, 0.0, length - r])
    body = (urdf_finger("a", (0.0, 0.025, 0.03), (0, 0, 0), ("sphere", 0.009))
            + urdf_finger("b", (0.0, -0.025, 0.03), (0, 0, 0), ("sphere", 0.009))
            + urdf_finger("t", (0.06, 0.0, 0.0), (0, 0, math.pi), None))
    # the thumb's tip link carries the shape (its origin at the finger's end)
    body = [b.replace('<link name="t_tip"/>', urdf_link("t_tip", geometry, (0, 0, length / 2) if tip == "cylinder" else (0, 0, 0)))
            for b in body]
    hand = Hand.from_urdf(urdf_file(tmp_path, body, "tips"))
    thumb = next(f for f in hand.fingers if f.joints[0] == "t_abduction")
    assert abs(thumb.tip_radius - r) <= 1e-3
    centre = hand.frame_placement(hand.neutral(), "t_tip").act(expected)
    got = hand.fingertip_positions(hand.neutral())[hand.fingers.index(thumb)]
    assert np.linalg.norm(got - centre) <= 1e-3


# ------------------------------------------------------------------- bad input
def test_bad_urdfs_name_the_link_or_joint(tmp_path):
    arm = urdf_file(tmp_path, urdf_finger("only", (0, 0, 0.03), (0, 0, 0)), "arm")
    with pytest.raises(HandDescriptionError, match="no branching chain"):
        Hand.from_urdf(arm)
    bare = urdf_file(tmp_path, urdf_finger("a", (0.0, 0.025, 0.03), (0, 0, 0))
                 + urdf_finger("b", (0.0, -0.025, 0.03), (0, 0, 0), tip=None, links=False), "bare")
    with pytest.raises(HandDescriptionError, match=r"link 'b_tip' has no collision geometry at its tip"):
        Hand.from_urdf(bare)
    spinning = tmp_path / "spin.urdf"
    spinning.write_text(open(three_finger_hand(tmp_path)).read().replace(
        '<joint name="b_flex1" type="revolute">', '<joint name="b_flex1" type="continuous">'))
    with pytest.raises(HandDescriptionError, match=r"'b_flex1' is continuous"):
        Hand.from_urdf(spinning)
    with pytest.raises(HandDescriptionError, match="does not exist"):
        Hand.load(tmp_path / "missing.urdf")


def test_cli_describe_hand_prints_toml_and_draws(tmp_path):
    import subprocess

    out = subprocess.run([sys.executable, "-m", "handplanner.cli", "describe-hand", str(three_finger_hand(tmp_path)),
                          "--html", str(tmp_path / "hand.html")], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    desc = tomllib.loads(out.stdout)
    assert [f["name"] for f in desc["fingers"]] == ["thumb", "index", "middle"]
    page = (tmp_path / "hand.html").read_text()
    assert "hand three" in page and "thumb" in page


def test_cli_plans_with_a_bare_urdf_and_the_grasps_file_reloads_the_hand(tmp_path, capsys):
    import json

    from handplanner import viz
    from handplanner.cli import main

    out = tmp_path / "grasps.json"
    assert main(["plan", "cube", "--hand", str(ALLEGRO_URDF), "-n", "1", "--time", "4", "--out", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["grasps"], capsys.readouterr().out
    _, hand, grasps = viz.load_grasps_file(out)
    generated = Hand.from_urdf(ALLEGRO_URDF)
    assert [f.joints for f in hand.fingers] == [f.joints for f in generated.fingers]
    assert hand.description_sha256() == generated.description_sha256()
    assert grasps[0].preshape == "precision"


def test_review_cases_wrist_limits_box_tips_and_bad_trees(tmp_path):
    """A wrist above the palm is a palm joint held at 0; +-pi flexion limits
    keep the thumb and its sign (the open pose at most OPEN_BACK back); a box
    tip's sphere is its least half side wide and touches its end; a loop, a
    link with two parents and inverted limits are errors naming them."""
    from handplanner.describe import OPEN_BACK

    fingers = (urdf_finger("a", (0.0, 0.025, 0.03), (0, 0, 0)) + urdf_finger("b", (0.0, -0.025, 0.03), (0, 0, 0))
               + urdf_finger("t", (0.06, 0.0, 0.0), (0, 0, math.pi), ("box", 0.016, 0.012, 0.03)))
    body = [urdf_link("mount", ("box", 0.02, 0.02, 0.02)),
            urdf_joint("wrist", "revolute", "mount", "palm", axis=(1, 0, 0), limits=(-1.0, 1.0))] + fingers
    path = tmp_path / "wrist.urdf"
    path.write_text('<robot name="wrist">' + urdf_link("palm", ("box", 0.03, 0.08, 0.06)) + "".join(body) + "</robot>")
    desc = describe_urdf(path)
    assert desc["derived"]["palm"] == "palm" and desc["derived"]["palm_joints"] == ["wrist"]
    assert all(p["start"].get("wrist", 0.0) == 0.0 for p in desc["preshapes"].values())
    hand = Hand.from_urdf(path)
    thumb = next(f for f in hand.fingers if f.joints[0] == "t_abduction")
    assert thumb.name == "thumb" and abs(thumb.tip_radius - 0.006) < 1e-4  # half of the 12 mm side
    far = hand.frame_placement(hand.neutral(), "t_tip").act(np.array([0.0, 0.0, 0.015]))  # the box's end
    tip = hand.fingertip_positions(hand.neutral())[hand.fingers.index(thumb)]
    assert abs(np.linalg.norm(far - tip) - thumb.tip_radius) < 1e-4
    # +-pi flexion limits: the same thumb and signs, the open pose OPEN_BACK back
    wide = tmp_path / "wide.urdf"
    wide.write_text(open(three_finger_hand(tmp_path)).read().replace('lower="-0.2" upper="1.5"',
                                                                    'lower="-3.14159" upper="3.14159"'))
    h = Hand.from_urdf(wide)
    assert next(f for f in h.fingers if f.name == "thumb").joints[0] == "t_abduction"
    assert all(d == 1 for j, d in _closing_signs(h).items())
    assert h.preshape("open").start["a_flex0"] == pytest.approx(-OPEN_BACK)
    # bad trees
    good = open(three_finger_hand(tmp_path)).read()
    cases = {
        "two parents": (good.replace('<child link="b_tip"/>', '<child link="a_tip"/>'), r"'a_tip' is the child of joints"),
        "inverted": (good.replace('<limit lower="-0.2" upper="1.5"', '<limit lower="1.5" upper="-0.2"', 1),
                     r"joint 'a_flex0': limits lower=1.5 > upper=-0.2"),
        "mimic": (good.replace('<joint name="b_flex1" type="revolute">', '<joint name="b_flex1" type="revolute">'
                               '<mimic joint="nope"/>'), r"mimic joint 'b_flex1' follows 'nope'"),
    }
    for name, (text, message) in cases.items():
        bad = tmp_path / f"{name.replace(' ', '_')}.urdf"
        bad.write_text(text)
        with pytest.raises(HandDescriptionError, match=message):
            Hand.from_urdf(bad)


def test_partial_and_complete_hand_toml_and_odd_names(tmp_path):
    """A partial hand.toml under another name reloads from its reference; a
    complete one with a misspelt key is an error (not completed); a patched
    tip frame drops the generated tip offset; names with dots, quotes and
    emoji survive the TOML."""
    urdf = three_finger_hand(tmp_path)
    (tmp_path / "sub").mkdir()
    mine = tmp_path / "sub" / "mine.toml"
    mine.write_text(f'urdf = "{urdf}"\nmu = 0.7\n')
    hand = Hand.load(mine)
    assert hand.mu == 0.7 and Hand.from_ref(hand.ref).description_sha256() == hand.description_sha256()
    text = description_toml(describe_urdf(urdf)).replace("max_finger_force", "max_finger_forc")
    typo = tmp_path / "typo.toml"
    typo.write_text(text.replace(f'urdf = "{Path(urdf).name}"', f'urdf = "{urdf}"'))
    with pytest.raises(HandDescriptionError, match="max_finger_force must be a positive number"):
        Hand.load(typo)
    desc = describe_urdf(urdf)
    desc["fingers"][0]["tip_offset"] = [0.0, 0.0, 0.01]
    merged = merge_description(desc, {"fingers": [{"name": desc["fingers"][0]["name"], "tip_frame": "t_link1"}]})
    assert "tip_offset" not in merged["fingers"][0] and "pad_direction" not in merged["fingers"][0]
    odd = {"name": 'a "quoted" hand.v2 \U0001F91A', "preshapes": {"p.1": {"start": {"joint 1.0": 0.5}}}}
    assert tomllib.loads(description_toml(odd)) == odd
