"""Hand descriptions generated from a URDF alone.

A :class:`handplanner.Hand` needs to know what a URDF does not say: which
joints make which finger, where each fingertip's contact sphere is, which
finger is the thumb, how the hand approaches, which way each joint closes,
and named preshapes. :func:`describe_urdf` derives all of it from the URDF's
kinematic tree and collision geometry, as a description dict of the
``hand.toml`` schema (:mod:`handplanner.hand`);
:func:`handplanner.description.description_toml` writes it as TOML to save
and edit, and :func:`handplanner.description.merge_description` lays a
written ``hand.toml`` over it (the written values win).

How each value is found (q_ref: every joint at 0, clipped into its limits):

- **Palm and fingers.** The fingers are the kinematic chains to the leaf
  links that have an actuated (revolute or prismatic, not mimic) joint on
  the way; a leaf whose actuated joints are a prefix of another leaf's is
  part of that finger. The palm is the deepest link that every finger's
  chain passes through. *Palm joints* move no finger alone: the actuated
  joints above the palm, those shared by several fingers, and a finger's
  leading joints beyond the common number of joints per finger (the DLR
  Hand II's ``thumb_palm``, which turns the thumb's base into opposition:
  three joints per finger, four on the thumb's chain). A palm joint is set
  by each preshape and does not close.
- **Fingertips.** The tip link is the chain's leaf, or the nearest link
  above it (up to the finger's last actuated joint) that has collision
  geometry; its contact sphere is the geometry's sphere, a capsule's (or a
  cylinder's, inset by its radius) end farther from the finger's last
  joint, or, for a mesh or a box, a sphere fitted to the surface cap at its
  farthest point along the last link, kept when it reaches that point
  (0.5 mm) with a radius of at most half the link's width (its least width
  over 36 directions across it) and half its length; else the widest such
  sphere touching the far end. A sphere whose centre is not the link's origin gives the finger a
  ``tip_offset`` (the centre in the tip link's frame).
- **Flexion joints** of a finger are its revolute joints whose axis is
  parallel (within FLEXION_ANGLE) to its last revolute joint's, and its
  prismatic joints; they close. The others (abduction, rotation) hold
  their preshape value; the last of them is the finger's ``abduction``.
- **Closing signs.** All flexion joints of a finger close the same way
  (a joint whose axis points the other way gets the other sign). The
  fingers' senses, with the palm joints' values (a grid of GRID values each),
  are the ones for which closing (from q_ref by CLOSING_SHARE of each
  joint's range, at most CLOSING_STEP, within its limits) brings the
  fingertips together the most: the largest decrease of the summed
  pairwise tip distances. Ties (a hand
  whose fingers curl in parallel either way) go to the sense with more
  joint travel (fingers flex further than they extend).
- **Thumb**: the finger whose tip closes against the others' (the most
  negative summed cosine between its closing direction and theirs). Its
  rotation joints and the palm joints are then set (GRID values each) for
  the best opposition in the precision preshape's start (within
  OPPOSITION_TIE of the best, the values nearest q_ref): the mean over
  the fingers k of u_k . v_thumb - u_k . v_k, u_k the unit vector from the
  thumb's tip to finger k's and v the tips' closing directions (2: thumb
  and finger close straight at each other).
  The other fingers are named index, middle, ring, little from the thumb's
  side of the line through their bases.
- **Approach** (the palm normal): the sum of the fingertips' closing
  directions but the thumb's, the fingers straight (q_ref); for a hand whose
  fingers close against each other in balance (their sum with the thumb's
  below 0.5: a parallel gripper), the direction from the root frame's
  origin to the fingertips.
- **Preshapes**: ``open`` (every flexion joint open: at its limit against
  the closing, a revolute one at most OPEN_BACK back from q_ref),
  ``precision`` (every finger; the fingers pre-curled, the knuckle by
  PRECURL of its range and the others by PRECURL_DISTAL, and with three or
  more fingers beside the thumb the outer ones drawn toward the middle by
  SPREAD (else SPREAD / 2, else not) of their abduction's half range, as
  far as the fingers keep FINGER_CLEARANCE apart while they close; an
  abduction joint that twists its finger rather than moving its tip
  sideways, SIDEWAYS, is not turned), ``pinch`` (thumb and index; the others stretched, not closing),
  ``power`` (kind power: every flexion joint closes, links are contacts).
- **Also**: coupled joints from the URDF's mimics; link pairs at most
  TREE_NEIGHBOURS links apart in the tree that overlap in at least
  BUILT_IN_SHARE of random configurations are ignored for self-collision
  (built-in overlaps, :func:`_built_in_overlaps`);
  ``max_finger_force`` from the URDF's effort limits (the least, over the
  fingers' flexion joints, of effort / lever arm to the fingertip, at most
  MAX_FINGER_FORCE; DEFAULT_FINGER_FORCE without effort limits); the
  ``joint_stiffness`` for which the squeeze (half that force) at the
  fingers' length deflects a joint SQUEEZE_DEFLECTION; ``mu`` DEFAULT_MU.

Errors (:class:`handplanner.errors.HandDescriptionError`) name the URDF and
the link or joint: a URDF without two branching chains, a finger whose tip
has no collision geometry, a continuous or floating joint.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np

from .contacts import DEFAULT_MU
from .errors import HandDescriptionError
from .fingertips import tip_sphere
from .urdf import read_urdf_tree

#: Joints within this angle [rad] of a finger's last revolute axis flex it.
FLEXION_ANGLE = math.radians(25.0)
#: The closing tested for the signs: this share of each flexion joint's
#: range, a revolute joint's at most CLOSING_STEP [rad] (a small step: a
#: larger one lets opposed tips pass each other).
CLOSING_SHARE = 0.1
CLOSING_STEP = 0.1
#: A revolute flexion joint opens at most this far back from q_ref [rad]
#: (its limit when nearer: the DLR Hand II's -0.349): a +-pi joint's open
#: limit would fold the finger back behind the palm.
OPEN_BACK = 0.35
#: Values tried per palm or thumb rotation joint (evenly over its range).
GRID = 5
#: Oppositions within this share of the best are a tie, broken toward q_ref
#: (the DLR Hand II's thumb_abduction: -0.26 rad scored 1.6888, 0 scored
#: 1.6885; at -0.26 the generated hand's top 5 grasps held in MuJoCo on 43
#: of 50 on 10 unseen generated objects, 47 of 50 written, where 0 is set).
OPPOSITION_TIE = 0.01
#: Share of its range a finger's flexion joints start closed in ``precision``:
#: the first (the knuckle) PRECURL, the others PRECURL_DISTAL (the DLR Hand
#: II's written precision4: 0.2 rad of the base joint's 1.85, the medial 0).
PRECURL = 0.3
PRECURL_DISTAL = 0.1
#: ... and the outer fingers drawn toward the middle by this share of their
#: abduction joint's half range (the written precision4: 0.2 rad of 0.52,
#: the fingertips 2.5 cm apart instead of 5).
SPREAD = 0.4
#: ... if the fingers (but the thumb) keep this far apart [m] in the start
#: and closing by 0.2, 0.4, 0.6 rad; else by half of it; else not at all
#: (the Allegro's 27.5 mm wide phalanges touch each other drawn together).
FINGER_CLEARANCE = 2e-3
#: ... and only abduction joints that move the tip sideways, by at least this
#: share of its distance from the joint per radian (the DLR Hand II's:
#: 0.98; the Allegro URDF's joint_0.0 turns its finger about its own length:
#: 0, the pad faces sideways).
SIDEWAYS = 0.5
#: ... and the index's in ``pinch`` (the written pinch: 0.5 rad).
PINCH_PRECURL = 0.3
#: Link pairs at most this many links (with geometry) apart in the
#: kinematic tree may overlap by construction (:func:`_built_in_overlaps`).
TREE_NEIGHBOURS = 2
#: ... when they overlap in this share of OVERLAP_SAMPLES random configurations.
BUILT_IN_SHARE = 0.5
OVERLAP_SAMPLES = 200
DEFAULT_FINGER_FORCE = 10.0
MAX_FINGER_FORCE = 30.0
#: The joint stiffness [N m / rad] of a generated description: the squeeze
#: (half of max_finger_force) at the fingers' length deflects a joint by this
#: [rad] (the DLR Hand II: 15 N x 0.155 m / 0.2 = 11.6 N m/rad; its written
#: description chooses 20, see robots/dlr_hand_ii/hand.toml). With the
#: Hand's default of 5 N m/rad, the generated DLR Hand II's top 5 grasps
#: held in MuJoCo on 11 of 30 (6 bundled objects), with 10 on 26 of 30 (the
#: written description, then at 10: 24 of 30).
SQUEEZE_DEFLECTION = 0.2
NAMES = ("index", "middle", "ring", "little")


def _err(urdf: Path, msg: str) -> HandDescriptionError:
    return HandDescriptionError(f"{urdf}: {msg}")


class _Kinematics:
    """Fingertip positions of a Pinocchio model at q (the tip spheres'
    centres: link frames plus offsets)."""

    def __init__(self, model, tip_frames: list[int], offsets: list[np.ndarray]):
        import pinocchio as pin

        self.pin, self.model, self.data = pin, model, model.createData()
        self.frames, self.offsets = tip_frames, offsets

    def tips(self, q: np.ndarray) -> np.ndarray:
        pin = self.pin
        pin.forwardKinematics(self.model, self.data, q)
        return np.array([pin.updateFramePlacement(self.model, self.data, f).act(o)
                         for f, o in zip(self.frames, self.offsets)])


def describe_urdf(urdf_path, package_dirs=None) -> dict:
    """A hand description (the ``hand.toml`` schema) of the URDF at
    ``urdf_path``, derived as the module says. The dict's ``urdf`` is the
    file's name (the description lives beside it); ``derived`` says, per
    finger, where its tip sphere came from (for the TOML's comments)."""
    import pinocchio as pin

    urdf = Path(urdf_path).expanduser().resolve()
    if not urdf.is_file():
        raise HandDescriptionError(f"URDF file {urdf} does not exist")
    joints, children, links = read_urdf_tree(urdf)
    child_of = {v["child"]: j for j, v in joints.items()}
    roots = sorted(links - set(child_of))
    if len(roots) != 1:
        raise _err(urdf, f"the URDF has {len(roots)} root links {roots}; a hand is one tree")
    actuated = {j for j, v in joints.items() if v["type"] != "fixed" and v["mimic"] is None}

    def path_to(link: str) -> list[str]:  # joints from the root down to link
        out = []
        while link in child_of:
            j = child_of[link]
            out.append(j)
            link = joints[j]["parent"]
        return out[::-1]

    leaves = sorted(l for l in links if not children[l])
    chains = {l: [j for j in path_to(l) if j in actuated] for l in leaves}
    chains = {l: c for l, c in chains.items() if c}
    # a leaf whose actuated joints are a prefix of another's is part of that finger
    finger_leaves = [l for l, c in chains.items()
                     if not any(len(c2) > len(c) and c2[:len(c)] == c for l2, c2 in chains.items() if l2 != l)]
    # leaves with the same actuated joints (a tip and a sensor pad): keep the deepest
    by_chain = {}
    for l in finger_leaves:
        key = tuple(chains[l])
        if key not in by_chain or len(path_to(l)) > len(path_to(by_chain[key])):
            by_chain[key] = l
    finger_leaves = sorted(by_chain.values(), key=lambda l: chains[l])
    if len(finger_leaves) < 2:
        mimic_only = sorted(l for l in leaves if l not in finger_leaves and any(
            joints[j]["mimic"] is not None for j in path_to(l)))
        extra = (f"; the chains to {mimic_only} move by mimic joints only (a finger needs a joint of its own)"
                 if mimic_only else "")
        raise _err(urdf, f"no branching chain: the URDF's actuated joints form {len(finger_leaves)} chain(s) "
                         f"from the root link {roots[0]!r} (to {finger_leaves}); a hand needs two or more fingers{extra}")
    # the palm: the deepest link on every finger's path
    link_paths = []
    for l in finger_leaves:
        p = [joints[j]["child"] for j in path_to(l)]
        link_paths.append([roots[0]] + p)
    palm = roots[0]
    for level in zip(*link_paths):
        if len(set(level)) != 1:
            break
        palm = level[0]
    below = {l: [j for j in chains[l] if j not in path_to(palm)] for l in finger_leaves}
    count = {}
    for c in below.values():
        for j in c:
            count[j] = count.get(j, 0) + 1
    palm_joints = sorted({j for j in actuated if j in path_to(palm)} | {j for j, n in count.items() if n > 1})
    fingers = {l: [j for j in below[l] if count[j] == 1] for l in finger_leaves}
    sizes = [len(c) for c in fingers.values()]
    mode = max(set(sizes), key=lambda n: (sizes.count(n), -n))
    for l, c in fingers.items():
        if len(c) > mode:
            palm_joints += c[: len(c) - mode]
            fingers[l] = c[len(c) - mode:]
    palm_joints = [j for j in joints if j in set(palm_joints)]  # URDF (XML) order
    # Pinocchio's model and collision geometry
    dirs = [str(p) for p in [urdf.parent, *urdf.parents]] + [str(d) for d in (package_dirs or [])]
    try:
        model = pin.buildModelFromUrdf(str(urdf), mimic=True)
        gm = pin.buildGeomFromUrdf(model, str(urdf), pin.GeometryType.COLLISION, None, dirs)
    except Exception as exc:
        raise _err(urdf, f"Pinocchio cannot load this URDF: {exc}") from exc
    qi = {model.names[j]: model.joints[j].idx_q for j in range(1, model.njoints)
          if model.joints[j].shortname() != "JointModelMimic"}
    lo, hi = np.array(model.lowerPositionLimit, float), np.array(model.upperPositionLimit, float)
    q_ref = np.clip(np.zeros(model.nq), lo, hi)
    shapes_of = {}
    for go in gm.geometryObjects:
        fr = model.frames[go.parentFrame]
        shapes_of.setdefault(fr.name, []).append((go.geometry, fr.placement.inverse() * go.placement))
    # fingertips
    tips, derived = {}, {}
    for l in finger_leaves:
        last = fingers[l][-1]
        link = l
        stop = joints[last]["child"]
        while link not in shapes_of and link != stop:
            link = joints[child_of[link]]["parent"]
        if link not in shapes_of:
            raise _err(urdf, f"the finger ending at link {l!r} has no collision geometry at its tip (none on "
                             f"{l!r} or the links up to joint {last!r}); give its last link a <collision>")
        fid = model.getFrameId(link)
        # the origin of the joint that carries the tip link, in the link's frame
        origin = model.frames[fid].placement.inverse().act(np.zeros(3))
        centre, radius, source = tip_sphere(urdf, link, shapes_of[link], origin)
        if not (0.0 < radius < 0.1):
            raise _err(urdf, f"the fingertip link {link!r} gives a contact sphere of radius {radius:.4g} m "
                             "(outside (0, 0.1) m); give the link a sphere of the fingertip's size, or describe "
                             "the hand in a complete hand.toml (handplanner describe-hand of a similar URDF "
                             "writes one to start from)")
        tips[l] = (link, fid, centre, radius)
        derived[l] = source
    kin = _Kinematics(model, [tips[l][1] for l in finger_leaves], [tips[l][2] for l in finger_leaves])
    # world axes at q_ref, flexion joints
    data = model.createData()
    pin.forwardKinematics(model, data, q_ref)

    def axis_of(j: str) -> np.ndarray:
        return _axis(model, data, model.getJointId(j))

    flexion, sign_in_finger, rotation = {}, {}, {}
    for l, c in fingers.items():
        revolute = [j for j in c if joints[j]["type"] == "revolute"]
        ref = axis_of(revolute[-1]) if revolute else None
        flex, signs = [], {}
        for j in c:
            if joints[j]["type"] == "prismatic":
                flex.append(j)
                signs[j] = 1
                continue
            a = axis_of(j)
            cos = float(a @ ref) / (np.linalg.norm(a) * np.linalg.norm(ref))
            if abs(cos) >= math.cos(FLEXION_ANGLE):
                flex.append(j)
                signs[j] = 1 if cos > 0 else -1
        flexion[l], sign_in_finger[l] = flex, signs
        rotation[l] = [j for j in c if j not in flex]
    F = len(finger_leaves)

    def with_values(values: dict) -> np.ndarray:
        """q_ref with ``values`` (by joint name)."""
        q = q_ref.copy()
        for j, v in values.items():
            q[qi[j]] = v
        return q

    def open_of(j: str, d: int) -> float:
        """Joint j's open value for closing sense d: its limit against the
        closing, a revolute joint at most OPEN_BACK [rad] back from q_ref."""
        i = qi[j]
        limit = lo[i] if d > 0 else hi[i]
        if joints[j]["type"] != "revolute":
            return float(limit)
        return float(np.clip(q_ref[i] - d * OPEN_BACK, lo[i], hi[i]))

    def curled(j: str, d: int, share: float) -> float:
        """Joint j closed ``share`` of its travel from open_of to the limit."""
        i = qi[j]
        start_value = open_of(j, d)
        travel = (hi[i] - start_value) if d > 0 else (start_value - lo[i])
        return float(np.clip(start_value + d * share * travel, lo[i], hi[i]))

    def configuration(senses, fixed: dict, share: float, from_open: bool = True) -> np.ndarray:
        """q with ``fixed`` values and every flexion joint in the sense
        senses[finger] * sign ``share`` of its travel from open (:func:`curled`;
        or, ``from_open`` False, ``share`` of its range from q_ref, within
        the limits)."""
        q = with_values(fixed)
        for s, l in zip(senses, finger_leaves):
            for j in flexion[l]:
                i = qi[j]
                d = s * sign_in_finger[l][j]
                if from_open:
                    q[i] = curled(j, d, share)
                else:  # a small step: share of the range, a revolute joint at most CLOSING_STEP
                    step = share * (hi[i] - lo[i])
                    if joints[j]["type"] == "revolute":
                        step = min(step, CLOSING_STEP)
                    q[i] = np.clip(q[i] + d * step, lo[i], hi[i])
        return q

    def grid(js: list[str]) -> list[dict]:
        axes = [np.linspace(lo[qi[j]], hi[qi[j]], GRID) for j in js]
        return [dict(zip(js, vals)) for vals in itertools.product(*axes)] if js else [{}]

    def pair_sum(P: np.ndarray) -> float:
        return float(sum(np.linalg.norm(P[i] - P[k]) for i, k in itertools.combinations(range(len(P)), 2)))

    def travel(l: str) -> float:  # the sense with more travel from q_ref (fingers flex further than they extend)
        return sum(sign_in_finger[l][j] * ((hi[qi[j]] - q_ref[qi[j]]) - (q_ref[qi[j]] - lo[qi[j]])) for j in flexion[l])

    # joints above the palm move the whole hand rigidly: held at q_ref, not searched
    wrist = [j for j in palm_joints if j in path_to(palm)]
    searched = [j for j in palm_joints if j not in wrist]
    best = None
    for fixed in grid(searched):
        before = pair_sum(kin.tips(with_values(fixed)))
        for senses in itertools.product((1, -1), repeat=F):
            gain = before - pair_sum(kin.tips(configuration(senses, fixed, CLOSING_SHARE, from_open=False)))
            tie = sum(s * travel(l) for s, l in zip(senses, finger_leaves))
            key = (round(gain, 6), tie)
            if best is None or key > best[0]:
                best = (key, senses, fixed)
    _, senses, palm_values = best
    closing = {j: s * sign_in_finger[l][j] for s, l in zip(senses, finger_leaves) for j in flexion[l]}

    def closed(q: np.ndarray, t: float) -> np.ndarray:
        """q with every flexion joint closed by t [rad] more, within its limits."""
        q = q.copy()
        for j, d in closing.items():
            q[qi[j]] = np.clip(q[qi[j]] + t * d, lo[qi[j]], hi[qi[j]])
        return q

    def posture(fixed: dict, share_of: dict, more: float = 0.0) -> np.ndarray:
        """``fixed`` values, every flexion joint open (:func:`open_of`) but
        those of the fingers in ``share_of``: each finger's knuckle closed that
        share of its travel, its other joints at most PRECURL_DISTAL, all
        ``more`` further."""
        q = configuration(senses, fixed, 0.0)
        for l, share in share_of.items():
            for n, j in enumerate(flexion[l]):
                q[qi[j]] = curled(j, closing[j], (share if n == 0 else min(share, PRECURL_DISTAL)) + more)
        return q

    def directions(q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
        d = kin.tips(q1) - kin.tips(q0)
        n = np.linalg.norm(d, axis=1, keepdims=True)
        return d / np.maximum(n, 1e-12)

    q_open = configuration(senses, palm_values, 0.0)
    v = directions(q_open, configuration(senses, palm_values, 0.1))
    cos = v @ v.T
    score = [-(cos[k].sum() - 1.0) for k in range(F)]
    th = int(np.argmax(score))
    thumb_leaf = finger_leaves[th]
    # the thumb's rotation joints and the palm joints: where the thumb and
    # the fingers close toward each other (the precision start)
    others = [k for k in range(F) if k != th]
    precurl = {l: (0.0 if l == thumb_leaf else PRECURL) for l in finger_leaves}  # the precision start
    scored = []
    for fixed in grid(searched + rotation[thumb_leaf]):
        q0 = posture(fixed, precurl)
        P = kin.tips(q0)
        v = directions(q0, posture(fixed, precurl, 0.05))
        u = P[others] - P[th]
        u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-12)
        scored.append((float(np.mean(u @ v[th] - np.einsum("ij,ij->i", u, v[others]))), fixed))
    # within OPPOSITION_TIE of the best is a tie, broken toward q_ref (the
    # joints' neutral: a thumb abduction is not turned for nothing)
    top = max(o for o, _ in scored)
    ties = [fixed for o, fixed in scored if o >= top - OPPOSITION_TIE * abs(top)]
    rotation_values = dict(min(ties, key=lambda f: sum(abs(v - q_ref[qi[j]]) / max(hi[qi[j]] - lo[qi[j]], 1e-12)
                                                       for j, v in f.items())))
    # the fingers' rotation (abduction) joints: 0, clipped into their limits
    for l in finger_leaves:
        if l != thumb_leaf:
            for j in rotation[l]:
                rotation_values.setdefault(j, float(np.clip(0.0, lo[qi[j]], hi[qi[j]])))
    for j in palm_joints:
        rotation_values.setdefault(j, float(palm_values.get(j, q_ref[qi[j]])))
    # names: thumb, then index... from the thumb's side of the line through the bases
    base = {}
    pin.forwardKinematics(model, data, configuration(senses, rotation_values, 0.0))
    for l in finger_leaves:
        base[l] = np.array(data.oMi[model.getJointId(fingers[l][0])].translation)
    rest = [l for l in finger_leaves if l != thumb_leaf]
    B = np.array([base[l] for l in rest])
    if len(rest) > 1:
        _, _, Vt = np.linalg.svd(B - B.mean(axis=0))
        line = Vt[0]
        if (base[thumb_leaf] - B.mean(axis=0)) @ line < 0:
            line = -line
        rest.sort(key=lambda l: -(base[l] @ line))
    names = {thumb_leaf: "thumb"}
    for k, l in enumerate(rest):
        names[l] = NAMES[k] if k < len(NAMES) else f"finger_{k + 1}"
    ordered = [thumb_leaf] + rest
    # preshapes
    def start(share_of: dict, spread: dict | None = None) -> dict:
        """A preshape's start values: :func:`posture`, the ``spread`` values set."""
        q = posture({**rotation_values, **(spread or {})}, share_of)
        return {j: float(np.clip(round(q[qi[j]], 6), lo[qi[j]], hi[qi[j]])) for j in sorted(qi, key=qi.get)}

    # the outer fingers drawn together: each abduction joint turned the way
    # that moves its tip toward the fingers' mean, by the largest of SPREAD,
    # SPREAD / 2 of its half range that keeps the fingers FINGER_CLEARANCE
    # apart while they close (_finger_clearance)
    q0 = configuration(senses, rotation_values, 0.0)
    P0 = kin.tips(q0)
    side = [k for k in range(F) if k != th]
    mean = P0[side].mean(axis=0)
    inward = {}
    pin.forwardKinematics(model, data, q0)
    for k in side:
        l = finger_leaves[k]
        away = P0[k] - mean
        if not rotation[l] or len(side) < 3 or np.linalg.norm(away) < 0.25 * np.max(np.linalg.norm(P0[side] - mean, axis=1)):
            continue  # a middle finger stays straight
        j, i = rotation[l][-1], qi[rotation[l][-1]]
        q1 = q0.copy()
        q1[i] = np.clip(q0[i] + 1e-3, lo[i], hi[i])
        v = (kin.tips(q1)[k] - P0[k]) / max(q1[i] - q0[i], 1e-12)
        lever = float(np.linalg.norm(P0[k] - data.oMi[model.getJointId(j)].translation))
        if np.linalg.norm(v) < SIDEWAYS * lever:
            continue  # it twists the finger about its length (the Allegro URDF's joint_0.0): not turned
        inward[j] = -float(np.sign(v @ away))
    spread = {}
    for share in (SPREAD, 0.5 * SPREAD):
        trial = {j: float(np.clip(q0[qi[j]] + d * share * 0.5 * (hi[qi[j]] - lo[qi[j]]), lo[qi[j]], hi[qi[j]]))
                 for j, d in inward.items()}
        q = with_values(start(precurl, trial))
        path = [q] + [closed(q, t) for t in (0.2, 0.4, 0.6)]
        if inward and _finger_clearance(model, gm, path, [fingers[finger_leaves[k]] for k in side]) >= FINGER_CLEARANCE:
            spread = trial
            break

    def compact(values: dict) -> dict:
        return {j: v for j, v in values.items() if abs(v) > 1e-9}

    index = rest[0]
    all_closing = {j: int(closing[j]) for l in ordered for j in flexion[l]}
    precision_start = start(precurl, spread)
    preshapes = {
        "open": {"kind": "precision", "start": compact(start({})), "closing": dict(all_closing)},
        "precision": {"kind": "precision", "start": compact(precision_start), "closing": dict(all_closing)},
        "pinch": {"kind": "precision", "start": compact(start({index: PINCH_PRECURL})),
                  "closing": {j: int(closing[j]) for l in (thumb_leaf, index) for j in flexion[l]}},
        "power": {"kind": "power", "start": compact(start({})), "closing": dict(all_closing)},
    }
    def closing_directions(values: dict) -> tuple[np.ndarray, np.ndarray]:
        """q_ref with ``values``, and its fingertips' unit closing directions."""
        q = with_values(values)
        return q, directions(q, closed(q, 0.05))

    # approach: the fingertips' closing directions, the fingers straight
    # (q_ref, the palm and rotation joints as set); the pads: in the precision preshape
    qp, v = closing_directions(precision_start)
    _, va = closing_directions(rotation_values)
    total = va[[k for k in range(F) if k != th]].sum(axis=0)
    if np.linalg.norm(va.sum(axis=0)) >= 0.5:  # the thumb does not balance the others: they close toward the palm
        approach = total / np.linalg.norm(total)
    else:  # the fingers close against each other in balance: along them, from the root
        c = kin.tips(qp).mean(axis=0)
        approach = c / max(np.linalg.norm(c), 1e-12)
    # fingers
    out_fingers = []
    pin.forwardKinematics(model, data, qp)
    for k, l in enumerate(finger_leaves):
        link, fid, centre, radius = tips[l]
        M = pin.updateFramePlacement(model, data, fid)
        pad = M.rotation.T @ v[k]
        flex = flexion[l]
        pts = [np.array(data.oMi[model.getJointId(j)].translation) for j in flex] + [M.act(centre)]
        lengths = [float(np.linalg.norm(b - a)) for a, b in zip(pts[:-1], pts[1:])]
        if lengths:
            lengths[-1] += radius
        f = {"name": names[l], "joints": list(fingers[l]), "tip_frame": link, "tip_radius": round(radius, 6),
             "pad_direction": [round(float(x), 6) for x in pad / max(np.linalg.norm(pad), 1e-12)]}
        if np.linalg.norm(centre) > 1e-6:
            f["tip_offset"] = [round(float(x), 6) for x in centre]
        if rotation[l]:
            f["abduction"] = rotation[l][-1]
        if flex:
            f["link_lengths"] = [round(x, 6) for x in lengths]
            f["length_from"] = flex[0]
        out_fingers.append(f)
    out_fingers = [out_fingers[finger_leaves.index(l)] for l in ordered]
    # forces: effort / lever arm to the fingertip, the least over flexion joints
    effort = np.asarray(model.effortLimit, float)
    forces = []
    tip_pos = kin.tips(qp)
    for k, l in enumerate(finger_leaves):
        for j in flexion[l]:
            i, jid = qi[j], model.getJointId(j)
            if not (i < len(effort) and effort[i] > 0 and np.isfinite(effort[i])):
                continue
            if joints[j]["type"] == "prismatic":
                forces.append(effort[i])
                continue
            lever = np.linalg.norm(np.cross(_axis(model, data, jid), tip_pos[k] - data.oMi[jid].translation))
            if lever > 1e-3:
                forces.append(effort[i] / lever)
    max_force = float(min(min(forces), MAX_FINGER_FORCE)) if forces else DEFAULT_FINGER_FORCE
    # joint stiffness: the squeeze (half the finger force) at the finger's
    # length deflects a joint by SQUEEZE_DEFLECTION
    finger_lengths = [float(np.linalg.norm(tip_pos[k] - data.oMi[model.getJointId(flexion[l][0])].translation))
                      for k, l in enumerate(finger_leaves) if flexion[l]]  # (data: at qp)
    length = float(np.median(finger_lengths)) if finger_lengths else 0.1
    stiffness = 0.5 * max_force * length / SQUEEZE_DEFLECTION
    # built-in overlaps: link pairs near in the tree that overlap in most random configurations
    ignore = _built_in_overlaps(model, gm, lo, hi, joints, child_of)
    coupled = {j: {"joint": v["mimic"][0], "multiplier": v["mimic"][1], "offset": v["mimic"][2]}
               for j, v in joints.items() if v["mimic"] is not None}
    return {
        "name": urdf.stem,
        "urdf": urdf.name,
        "root_frame": roots[0],
        "approach": [round(float(x), 6) for x in approach],
        "mu": DEFAULT_MU,
        "max_finger_force": round(max_force, 3),
        "joint_stiffness": round(stiffness, 3),
        "thumb": "thumb",
        "fingers": out_fingers,
        "coupled": coupled,
        "self_collision": {"ignore": ignore},
        "preshapes": preshapes,
        "derived": {"palm": palm, "palm_joints": palm_joints,
                    "tips": {names[l]: derived[l] for l in finger_leaves}},
    }


def _axis(model, data, jid: int) -> np.ndarray:
    """A revolute joint's unit axis in the root frame at data's configuration."""
    sn = model.joints[jid].shortname()
    local = {"JointModelRX": [1.0, 0, 0], "JointModelRY": [0, 1.0, 0], "JointModelRZ": [0, 0, 1.0]}.get(sn)
    if local is None:
        local = np.asarray(model.joints[jid].extract().axis, float)
    a = data.oMi[jid].rotation @ np.asarray(local, float)
    return a / np.linalg.norm(a)


def _finger_clearance(model, gm, path: list[np.ndarray], fingers: list[list[str]]) -> float:
    """The least distance [m] between collision geometries of different
    fingers (each given by its joints; a geometry belongs to the finger of
    the nearest of its joints' ancestors) over the configurations ``path``."""
    import pinocchio as pin

    owner = {model.getJointId(j): k for k, js in enumerate(fingers) for j in js}

    def finger_of(joint: int) -> int:
        while joint > 0 and joint not in owner:
            joint = model.parents[joint]
        return owner.get(joint, -1)

    which = [finger_of(g.parentJoint) for g in gm.geometryObjects]
    gm = gm.copy()
    gm.removeAllCollisionPairs()
    for a, b in itertools.combinations(range(len(which)), 2):
        if which[a] >= 0 and which[b] >= 0 and which[a] != which[b]:
            gm.addCollisionPair(pin.CollisionPair(a, b))
    if not gm.collisionPairs:
        return math.inf
    gd = pin.GeometryData(gm)
    data = model.createData()
    least = math.inf
    for q in path:
        pin.computeDistances(model, data, gm, gd, q)
        least = min(least, min(r.min_distance for r in gd.distanceResults))
    return float(least)


def _built_in_overlaps(model, gm, lower: np.ndarray, upper: np.ndarray, joints: dict, child_of: dict
                       ) -> list[list[str]]:
    """Link pairs whose collision geometries overlap by construction: at
    most TREE_NEIGHBOURS links with geometry apart in the tree (an
    ancestor and a descendant, or siblings), overlapping in at least
    BUILT_IN_SHARE of OVERLAP_SAMPLES random configurations (seeded). Such
    links clear each other through housings the collision geometry does not
    model (the DLR Hand II's palm and thumb_proximal: 70 %); links that meet
    only in part of their range (the thumb's medial link curled into the
    palm: 3 links apart) keep their collision check."""
    import pinocchio as pin

    names = [model.frames[g.parentFrame].name for g in gm.geometryObjects]
    with_geometry = set(names)

    def up(link: str) -> list[str]:
        out = [link]
        while link in child_of:
            link = joints[child_of[link]]["parent"]
            out.append(link)
        return out

    def apart(a: str, b: str) -> int:
        ua, ub = up(a), up(b)
        common = next(x for x in ua if x in ub)
        between = ua[1:ua.index(common) + 1] + ub[1:ub.index(common)]
        return 1 + sum(1 for x in between if x in with_geometry and x not in (a, b))

    gm = gm.copy()
    gm.removeAllCollisionPairs()
    for i, k in itertools.combinations(range(len(names)), 2):
        if names[i] != names[k] and apart(names[i], names[k]) <= TREE_NEIGHBOURS:
            gm.addCollisionPair(pin.CollisionPair(i, k))
    gd = pin.GeometryData(gm)
    data = model.createData()
    rng = np.random.default_rng(0)
    count = {}
    for _ in range(OVERLAP_SAMPLES):
        pin.computeCollisions(model, data, gm, gd, rng.uniform(lower, upper), False)
        for p, r in zip(gm.collisionPairs, gd.collisionResults):
            if r.isCollision():
                key = tuple(sorted((names[p.first], names[p.second])))
                count[key] = count.get(key, 0) + 1
    return [list(k) for k in sorted(count) if count[k] >= BUILT_IN_SHARE * OVERLAP_SAMPLES]
