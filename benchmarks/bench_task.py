"""Planning for a task (issue 16): the README's screwdriver and mug examples, as markdown tables.

    python benchmarks/bench_task.py [--candidates 400] [--n 5] [--seed 0] [--rerank] [--torques 0.1 0.02] [--no-mug]

- **Screwdriver, driving a screw**: planned for the OWS (QM_BF) and for a
  torque about its axis (``rank_by="torque:z:0.1"``). For the top grasps of
  each: QM_BF, QM of the torque space (analytic, about the axis), and in
  MuJoCo (DexGraspBench's test, :func:`handplanner.simulate.simulate`)
  whether they hold the 6 pushes and the largest axial torque they hold in
  both senses (``task_wrench``: the multiple of 0.01 N m found by doubling
  and bisection).
- **Mug against gravity**: planned for the OWS and for ``rank_by="gravity"``
  (its weight in any direction). QM of gravity is how many times its
  weight the grasp resists in every direction with unit finger forces; in
  MuJoCo the largest force multiple [N/kg] held in all 6 axis directions
  (``bisect``).
"""

from __future__ import annotations

import argparse

import numpy as np

from handplanner import GraspObject, Hand, plan, tws
from handplanner.ows import ObjectWrenchSpace
from handplanner.quality import qm
from handplanner.simulate import rerank, simulate


def compare(obj_name: str, spec: str, hand, args, task_wrench=None, bisect=False) -> None:
    obj = GraspObject.load(obj_name)
    ows = ObjectWrenchSpace.from_mesh(obj, mu=0.5, mass=obj.mass)
    space = tws.parse(spec, obj, ows)
    print(f"\n### {obj.name}: ranked by QM_BF (OWS) vs by QM of {spec}\n")
    print(f"| ranked by | rank | QM_BF | QM {spec} | held (6 pushes) | "
          + ("largest axial torque held [N m] |" if task_wrench is not None else "largest force held [N/kg] |"))
    print("|---|---:|---:|---:|---|---:|")
    summary = {}
    for label, t in (("OWS", None), (spec, spec)):
        # a budget of candidates, not seconds: the same grasps on any machine
        result = plan(obj, hand, args.n, time_budget=1e4, seed=args.seed, evaluations=args.candidates, rank_by=t)
        if args.rerank:
            rerank(result)
        sims = simulate(list(result), obj, hand, bisect=bisect, task_wrench=task_wrench)
        values = []
        for rank, (g, s) in enumerate(zip(result, sims), 1):
            q_task = qm(g.contacts, space).lower
            held = "yes" if s.held else f"{s.held_directions}/6"
            v = s.max_task_multiple * float(np.linalg.norm(task_wrench)) if task_wrench is not None else s.max_force_multiple
            values.append((q_task, v))
            print(f"| {label} | {rank} | {g.qualities['qm_bf']:.4f} | {q_task:.4f} | {held} | {v:.3g} |")
        summary[label] = values
    print()
    for label, values in summary.items():
        q, v = np.array(values).T
        print(f"- ranked by {label}: median QM {spec} {np.median(q):.4f}, median held in MuJoCo {np.median(v):.3g}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--candidates", type=int, default=400, help="candidates per plan (default 400)")
    ap.add_argument("--n", type=int, default=5, help="grasps per plan (default 5)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--torques", type=float, nargs="*", default=[0.1],
                    help="axial torques [N m] the screwdriver is planned for (default 0.1)")
    ap.add_argument("--no-mug", action="store_true", help="only the screwdriver")
    ap.add_argument("--rerank", action="store_true", help="simulate.rerank: the top n re-ranked in MuJoCo "
                    "(holding first) from the best 3 n")
    args = ap.parse_args()
    hand = Hand.load("dlr_hand_ii")
    for nm in args.torques:
        compare("screwdriver", f"torque:z:{nm:g}", hand, args, task_wrench=np.array([0, 0, 0, 0, 0, 0.01]))
    if not args.no_mug:
        compare("mug", "gravity", hand, args, bisect=True)


if __name__ == "__main__":
    main()
