"""Benchmark: do the planner's grasps hold when the object is not where it was modelled?

    python benchmarks/bench_robust.py [--hand dlr_hand_ii] [--library] [--generated 10] [--seed 5000] [--top 5] [--candidates 300]
        [--trials 8] [--pose-noise 5,5] [--friction-scale 0.6] [--mass 0.1|own] [--reclose] [--rerank]
        [--json out.json]
    python benchmarks/bench_robust.py --from-json out.json      # the tables again
    python benchmarks/bench_robust.py --library --preshapes power   # the power preshape alone
    python benchmarks/bench_robust.py --library --stiffness 10      # the hand's joint_stiffness replaced
    python benchmarks/bench_robust.py --library --squeeze-force 20  # the hand's squeeze_force (preload) replaced
    python benchmarks/bench_robust.py --generated 30 --no-robust    # ranked by QM_BF alone (plan(robust=False))
    python benchmarks/bench_robust.py --generated 10 --cost         # seconds per candidate, robust score on / off

For each object (the bundled library with ``--library``; ``--generated N``
irregular objects of seeds ``--seed``.., never used for tuning), plan the top
``--top`` grasps (``--hand``, default the DLR Hand II; seed 0, ``--candidates`` candidates: the
machine's speed does not matter; ``--rerank``: then simulate.rerank at the
nominal pose; ``--rerank-trials K``: simulate.rerank by the share of K noise
trials held, on errors of another seed than the measured ones), and replay
each in MuJoCo (DexGraspBench's 6-direction test, the object at ``--mass``:
0.1 kg as DexGraspBench, the default, or ``own``, the object's own mass):

- at the nominal pose;
- in ``--trials`` noise trials: the same open-loop execution on the object
  displaced by MM mm and turned by DEG deg (``--pose-noise MM,DEG``) about a
  random axis through its centre of mass (handplanner.noise);
- at the nominal pose with the friction at ``--friction-scale`` x mu.

Then each measure against the share of trials held: QM_BF, the inscribed
ball, the L1 epsilon, the force optimisation's least force (negated) and the
kinematic re-close score (handplanner.robustness) and the rotation under the
push of a linear compliant-grasp model (rotation_under_push): the mean within-object
Spearman rho, and the pooled ROC-AUC for "held in at least 6 of 8 trials";
and why the failed trials failed (trial_failure).
"""

from __future__ import annotations

import argparse
import json
import math
import re
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from handplanner import GraspObject, Hand
from handplanner.candidates import Problem
from handplanner.generated import irregular
from handplanner.objects import library_objects
from handplanner.planner import plan
from handplanner.robustness import _finger_of, robust_score
from handplanner.simulate import rerank, simulate

MEASURES = ("qm_bf", "robust", "contact_spread", "inscribed_ball", "epsilon_l1", "least_force", "reclose", "stiff_rotation",
            "squeeze_depth")

#: Why a noise trial failed (trial_failure), in the report's order: the
#: object turned or moved more than CLOSING_LIMITS while the hand closed (an
#: object pushed out of the hand has lost every finger: the closing is
#: looked at first), a finger that touches at the nominal pose is out of
#: contact after the squeeze, a push moved it, the grasp posture penetrates
#: the object (the simulator's start test, which trial_failure checks first).
FAILURES = ("turned while closing", "finger lost", "a push", "penetrates")
#: ... the closing's limits: 10 mm, 10 deg.
CLOSING_LIMITS = (0.010, math.radians(10.0))

#: Contact compliance [m/N] added to every contact of the compliant-grasp
#: model (the fingertip's own give; MuJoCo's soft contacts are of this order).
CONTACT_COMPLIANCE = 1e-5


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def rotation_under_push(hand, obj, g, mass: float | None = None) -> float:
    """The object's rotation [rad] under the test's push (10 N/kg x mass at
    the centre of mass, worst of the 3 axes) in the linear compliant-grasp
    model: contacts stick, each finger a joint spring (the grasp's
    ``joint_stiffness``; a joint pressed into its stop rigid) seen at its
    contacts through the contact Jacobians, C = J K^-1 J^T + c0 I; the
    object's stiffness K_o = G C^-1 G^T (G the grasp map about the centre of
    mass); the displacement under a push w is K_o^-1 w. An analysis measure
    of this benchmark (negated in the tables: higher is stiffer)."""
    c = g.contacts
    cols = np.array([hand.joint_index(j) for j in hand.joint_names])
    q = hand.configuration(g.joint_values)
    J = hand.contact_jacobians(q, c.positions, c.labels, g.transform_hand_to_object)[:, :, cols].reshape(3 * len(c), -1)
    K = g.joint_stiffness or hand.joint_stiffness
    k_inv = np.array([1.0 / K[j] for j in hand.joint_names])
    tau = np.array([g.joint_torques[j] for j in hand.joint_names])
    qq, lo, hi = q[cols], hand.lower_q[cols], hand.upper_q[cols]
    k_inv[((qq >= hi - 1e-6) & (tau > 0)) | ((qq <= lo + 1e-6) & (tau < 0))] = 0.0
    Kc = np.linalg.inv(J @ np.diag(k_inv) @ J.T + CONTACT_COMPLIANCE * np.eye(3 * len(c)))
    com = np.asarray(obj.center_of_mass, float)
    G = np.zeros((6, 3 * len(c)))
    for i, p in enumerate(c.positions):
        G[:3, 3 * i:3 * i + 3] = np.eye(3)
        G[3:, 3 * i:3 * i + 3] = _skew(p - com)
    compliance = np.linalg.inv(G @ Kc @ G.T)
    return float(10.0 * (obj.mass if mass is None else mass) * max(np.linalg.norm(compliance[3:, d]) for d in range(3)))


def trial_failure(trial: dict, nominal_fingers: set, finger_of: dict) -> str | None:
    """Why a noise trial (a ``SimulationResult.trials`` entry) failed, one
    of FAILURES, or None when it held. ``nominal_fingers``: the fingers
    touching after the squeeze at the nominal pose (``finger_of`` maps a
    hand body to its finger, robustness._finger_of)."""
    if trial["held"]:
        return None
    if "penetrates" in trial["reason"]:
        return "penetrates"
    if trial["closing_displacement"] > CLOSING_LIMITS[0] or trial["closing_rotation"] > CLOSING_LIMITS[1]:
        return "turned while closing"
    if nominal_fingers - {finger_of.get(b, b) for b in trial["fingers_in_contact"]}:
        return "finger lost"
    return "a push"


def _auc(score: np.ndarray, positive: np.ndarray) -> float:
    """ROC-AUC of ``score`` for the ``positive`` labels (ties count half)."""
    pos, neg = score[positive], score[~positive]
    if not len(pos) or not len(neg):
        return float("nan")
    return float(np.mean([(p > neg).mean() + 0.5 * (p == neg).mean() for p in pos]))


def with_values(hand, values: dict, where: str):
    """``hand`` with top-level values of its description replaced (e.g.
    ``{"joint_stiffness": 15.0}`` [N m/rad], ``{"squeeze_force": 20.0}``
    [N]): its description folder copied into ``where`` and the lines
    rewritten (a copy on disk, so that the simulator's worker processes load
    the same hand)."""
    src = Path(hand.description_path)
    dst = Path(where) / src.parent.name
    shutil.copytree(src.parent, dst)
    text = (dst / src.name).read_text()
    for key, value in values.items():
        text, n = re.subn(rf"(?m)^{key}\s*=.*$", f"{key} = {float(value)!r}", text)
        if n != 1:
            raise SystemExit(f"--{key.replace('_', '-')}: {src} has no single '{key} = ...' line to replace")
    (dst / src.name).write_text(text)
    return Hand.load(dst / src.name)


def run_object(hand, obj, args, noise) -> list[dict]:
    r = plan(obj, hand, args.top, time_budget=1e6, seed=0, evaluations=args.candidates, preshapes=args.preshapes,
             robust=not args.no_robust)
    mass = None if args.mass == "own" else float(args.mass)  # re-ranked at the mass it is tested at
    if args.rerank and r:
        rerank(r, mass=mass)
    if args.rerank_trials and r:  # re-ranked by the share of trials held, on errors of another seed
        rerank(r, trials=args.rerank_trials, pose_noise=noise, seed=1, mass=mass)
    if not r:
        return []
    problem = Problem(obj, hand, r.mu, [r[0].preshape])
    t0 = time.perf_counter()
    sims = simulate(list(r), obj, hand, mass=mass, pose_noise=noise, trials=args.trials)
    low = simulate(list(r), obj, hand, mass=mass, friction_scale=args.friction_scale)
    seconds = (time.perf_counter() - t0) / len(r)
    rows = []
    finger_of = _finger_of(hand)
    for g, s, f in zip(r, sims, low):
        nominal = {finger_of.get(b, b) for b in s.fingers_in_contact}
        kinds = [trial_failure(t, nominal, finger_of) for t in s.trials]
        rows.append({"object": obj.name, "qm_bf": g.qualities["qm_bf"], "robust": g.qualities["robust"],
                     "contact_spread": -g.qualities["contact_spread"], "inscribed_ball": g.qualities["inscribed_ball"],
                     "epsilon_l1": g.qualities["epsilon_l1"], "least_force": -g.forces["max_force"],
                     "stiff_rotation": -rotation_under_push(hand, obj, g, mass), "preshape": g.preshape,
                     "squeeze_depth": g.qualities["squeeze_depth"],
                     "held": bool(s.held), "held_share": float(s.held_share), "held_low_friction": bool(f.held),
                     "seconds": seconds, "mass": obj.mass if mass is None else mass,
                     "failures": {k: kinds.count(k) for k in FAILURES}, "trials": len(kinds)})
        if args.reclose:
            rows[-1]["reclose"] = robust_score(problem, g, trials=args.trials, pose_noise=noise).score
    return rows


def cost(hand, objects, candidates: int) -> None:
    """Seconds per candidate of plan() with the robust score and without,
    alternating per object in this process (the machine's load cancels in
    the ratio), after one warm-up plan; and the valid grasps per core-hour."""
    plan(objects[0][1], hand, 1, time_budget=1e6, seed=0, evaluations=5)
    ratios, per = [], {True: [], False: []}
    for _, obj in objects:
        t = {}
        for robust in (False, True):
            r = plan(obj, hand, 5, time_budget=1e6, seed=0, evaluations=candidates, robust=robust)
            t[robust] = r.elapsed / max(r.evaluated, 1)
            per[robust].append((r.valid, r.elapsed))
        ratios.append(t[True] / t[False])
        print(f"{obj.name}: {1e3 * t[False]:.1f} ms per candidate without, {1e3 * t[True]:.1f} ms with", flush=True)
    print(f"\n| robust score | s per candidate (median ratio, {len(objects)} objects) | valid grasps per core-hour |")
    print("|---|---:|---:|")
    for robust in (False, True):
        valid, secs = (sum(v[i] for v in per[robust]) for i in (0, 1))
        print(f"| {'on (default)' if robust else 'off'} | {float(np.median(ratios)) if robust else 1.0:.2f} x "
              f"| {3600.0 * valid / secs:,.0f} |")


def report(rows: list[dict], args) -> None:
    sets = sorted({r["set"] for r in rows})
    masses = {r.get("mass") for r in rows}
    print(f"\ntest mass: {masses.pop():g} kg" if len(masses) == 1 and None not in masses else "\ntest mass: the objects' own")
    print(f"\n| set | objects with grasps | grasps | held at the nominal pose | trials held ({args.pose_noise} mm,deg) "
          f"| grasps held in >= 6/8 | held at friction x {args.friction_scale} |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for s in sets:
        g = [r for r in rows if r["set"] == s]
        objs = {r["object"] for r in g}
        print(f"| {s} | {len(objs)} | {len(g)} | {sum(r['held'] for r in g) / len(g):.0%} | "
              f"{np.mean([r['held_share'] for r in g]):.0%} | {np.mean([r['held_share'] >= 0.75 for r in g]):.0%} | "
              f"{np.mean([r['held_low_friction'] for r in g]):.0%} |")
    if all("failures" in r for r in rows):  # (not in the rows of an older --json)
        print("\n| set | trials | held | failed: the object turned > 10 deg or moved > 10 mm while the hand closed | "
              "a finger of the nominal grasp out of contact after the squeeze | a push | the grasp posture "
              "penetrates > 10 mm |")
        print("|---|---:|---:|---:|---:|---:|---:|")
        for s in sets:
            g = [r for r in rows if r["set"] == s]
            n = sum(r["trials"] for r in g)
            count = {k: sum(r["failures"][k] for r in g) for k in FAILURES}
            held = n - sum(count.values())
            print(f"| {s} | {n} | {held} ({held / n:.0%}) | "
                  + " | ".join(f"{count[k]} ({count[k] / n:.0%})" for k in FAILURES) + " |")
    from scipy.stats import spearmanr

    print("\n| measure | within-object Spearman rho vs trials held (mean) | objects | pooled ROC-AUC (held >= 6/8) |")
    print("|---|---:|---:|---:|")
    share = np.array([r["held_share"] for r in rows])
    for m in MEASURES:
        if not all(m in r for r in rows):  # a measure added after the run
            continue
        rhos = []
        for o in sorted({r["object"] for r in rows}):
            g = [r for r in rows if r["object"] == o]
            hs, v = np.array([r["held_share"] for r in g]), np.array([r[m] for r in g])
            if len(set(hs)) > 1 and len(set(v)) > 1:
                rhos.append(spearmanr(v, hs)[0])
        auc = _auc(np.array([r[m] for r in rows]), share >= 0.75)
        print(f"| {m} | {np.mean(rhos) if rhos else float('nan'):+.2f} | {len(rhos)} | {auc:.2f} |")
    print(f"\nseconds per grasp for the {args.trials} trials, the nominal and the low-friction test: "
          f"median {np.median([r['seconds'] for r in rows]):.1f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--hand", default="dlr_hand_ii")
    ap.add_argument("--library", action="store_true")
    ap.add_argument("--generated", type=int, default=0)
    ap.add_argument("--seed", type=int, default=5000, help="first seed of the generated objects")
    ap.add_argument("--top", type=int, default=5)
    ap.add_argument("--candidates", type=int, default=300)
    ap.add_argument("--trials", type=int, default=8)
    ap.add_argument("--pose-noise", default="5,5", help="MM,DEG")
    ap.add_argument("--friction-scale", type=float, default=0.6)
    ap.add_argument("--rerank", action="store_true", help="simulate.rerank at the nominal pose first")
    ap.add_argument("--rerank-trials", type=int, default=0, metavar="K",
                    help="simulate.rerank with K noise trials of seed 1 first (the measured trials are seed 0's)")
    ap.add_argument("--mass", default="0.1", help="test mass [kg], or 'own' (default 0.1, DexGraspBench's)")
    ap.add_argument("--reclose", action="store_true", help="also the kinematic re-close score (8 closings a grasp)")
    ap.add_argument("--preshapes", default=None, type=lambda v: v.split(","),
                    help="comma-separated preshapes to search (default the planner's)")
    ap.add_argument("--stiffness", type=float, default=None,
                    help="replace the hand's joint_stiffness [N m/rad] (a copy of its description)")
    ap.add_argument("--squeeze-force", type=float, default=None,
                    help="replace the hand's squeeze_force [N] (the squeeze's preload; a copy of its description)")
    ap.add_argument("--no-robust", action="store_true", help="plan(robust=False): rank by QM_BF alone")
    ap.add_argument("--cost", action="store_true", help="only the seconds per candidate with and without the robust score")
    ap.add_argument("--json", default=None)
    ap.add_argument("--from-json", default=None, help="print the tables of an earlier --json")
    args = ap.parse_args()
    if args.from_json:
        with open(args.from_json) as fh:
            report(json.load(fh), args)
        return
    mm, deg = (float(v) for v in args.pose_noise.split(","))
    noise = (mm / 1000.0, math.radians(deg))
    hand = Hand.load(args.hand)
    values = {k: v for k, v in (("joint_stiffness", args.stiffness), ("squeeze_force", args.squeeze_force))
              if v is not None}
    copy = tempfile.TemporaryDirectory() if values else None
    if copy is not None:
        hand = with_values(hand, values, copy.name)
    objects = ([("library", GraspObject.load(n)) for n in library_objects()] if args.library else [])
    objects += [("generated", irregular(args.seed + i)) for i in range(args.generated)]
    if args.cost:
        cost(hand, objects, args.candidates)
        return
    rows = []
    for label, obj in objects:
        got = run_object(hand, obj, args, noise)
        for r in got:
            r["set"] = label
        rows += got
        print(f"{label} {obj.name}: {len(got)} grasps, nominal {sum(r['held'] for r in got)}, trials "
              f"{np.mean([r['held_share'] for r in got]) if got else float('nan'):.2f}", flush=True)
        if args.json:  # after every object: a long run can be read before it ends (--from-json)
            with open(args.json, "w") as fh:
                json.dump(rows, fh, indent=1)
    if rows:
        report(rows, args)


if __name__ == "__main__":
    main()
