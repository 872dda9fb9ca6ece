"""Benchmark of grasp force optimisation (handplanner.forces): prints markdown tables.

    python benchmarks/bench_forces.py [--grasps 200] [--repeat 3] [--cvxpy 30]
        [--calls FILE] [--baseline OLD_FORCES_PY] [--planner-only]

Part 1, the planner's calls: the calls of :func:`optimise_forces` that
:func:`handplanner.planner.plan` makes (``execution.Execution.synthesise``: 3-5 fingertip
contacts, the 6 disturbances of ``disturbance_wrenches(mass, 1.5)``,
f_min = 1 N, f_max = the hand's max_finger_force, contact Jacobians, the
URDF effort limits as tau_max, joint names), recorded once by planning
each of ``--planner-objects`` with the DLR Hand II and the Allegro hand
(n = 5, seed 0, ``--planner-evaluations`` candidates; once with every
preshape and once with the power preshape alone, whose grasps have more
contacts) and pickled to ``--calls`` (reused when it exists). Each call is timed ``--repeat`` times, the best
kept; with ``--baseline`` (a copy of an earlier ``handplanner/forces.py``,
e.g. ``git show 37d54eb:handplanner/forces.py > /tmp/forces_before.py``) the
earlier implementation is timed on the same calls in the same process, the
two in turn per call, and the table gives the ratios (per-call median of
new / baseline, and the ratio of the medians) and the largest relative
deviation of t*. "Clarabel ms": the median time inside the solver runner
(``ForceResult.elapsed``: data update and solve, every solve of the call),
a reference measured in the same process whatever the machine's load;
"CPU ms": the process's CPU time per call (best of the repeats), which leaves
out the time the process waits for a core on a busy machine.

Part 2, synthetic grasps (skipped with ``--planner-only``):

Times one call of :func:`handplanner.forces.optimise_forces` (validation,
assembly, solve, diagnosis: the whole call) per solver backend on

- (a) random 4-contact force-closure grasps on a sphere (radius 40 mm) and
  on a box (60 x 40 x 80 mm), mu = 0.5, torques about the centre, the six
  disturbances of ``disturbance_wrenches(0.2 kg, margin 2)``, f_min = 0.5 N,
  f_max = 30 N (the DLR Hand II's max_finger_force);
- (b) the sphere grasps with random finger Jacobians (nv = 13: 4 fingers of
  3 joints and one palm joint, entries ~ N(0, (30 mm)^2)) and
  tau_max = 0.5 N m per joint.

Reference rows: ``clarabel-direct``, the problem as posed (variables f^j_i
and t, equilibrium as 6 m equalities, no null-space reduction, a fresh
Clarabel solver per call; assembly in this script, no diagnosis), and
``cvxpy+clarabel``, the same problem written in cvxpy and rebuilt per call
(``--cvxpy`` grasps only; skipped when cvxpy is not installed).

Columns: median and 95th percentile ms per call (each grasp timed
``--repeat`` times, the best kept, to damp the noise of a shared machine),
the medians over feasible and infeasible calls apart (an infeasible call
re-solves to name the limit), the share feasible (all limits, f_max
included), and the largest relative deviation of the optimal finger force
t* from the Clarabel backend's over the grasps feasible for both.
Each grasp is timed with every solver in turn (the drift of a shared
machine then affects all rows alike). Grasps are drawn with a fixed seed (kept when force closure, certified by
handplanner.quality.force_closure).
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import pickle
import sys
import tempfile
import time

import numpy as np
import scipy.sparse as sp

from handplanner import Contacts
from handplanner.forces import SOLVERS, _frames, disturbance_wrenches, optimise_forces
from handplanner.quality import force_closure

MU = 0.5
MASS = 0.2
F_MIN = 0.5
F_MAX = 30.0
NV = 13
TAU_MAX = 0.5


def sphere_contacts(rng, k=4, radius=0.04):
    n = rng.normal(size=(k, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return radius * n, n


def box_contacts(rng, k=4, half=(0.03, 0.02, 0.04)):
    half = np.asarray(half)
    area = 4 * np.array([half[1] * half[2], half[0] * half[2], half[0] * half[1]])
    axis = rng.choice(3, size=k, p=area / area.sum())
    sign = rng.choice([-1.0, 1.0], size=k)
    p = rng.uniform(-1, 1, size=(k, 3)) * half
    p[np.arange(k), axis] = sign * half[axis]
    n = np.zeros((k, 3))
    n[np.arange(k), axis] = sign
    return p, n


def grasps(kind, count, seed):
    rng = np.random.default_rng(seed)
    make = sphere_contacts if kind == "sphere" else box_contacts
    out = []
    while len(out) < count:
        p, n = make(rng)
        if force_closure(Contacts(p, n, MU), np.zeros(3)):
            out.append((p, n))
    return out


def random_jacobians(rng, k=4):
    """(k, 3, NV): contact i moves with the joints of finger i (3 each) and a shared palm joint."""
    J = np.zeros((k, 3, NV))
    for i in range(k):
        J[i, :, 3 * i:3 * i + 3] = rng.normal(scale=0.03, size=(3, 3))
    J[:, :, NV - 1] = rng.normal(scale=0.03, size=(k, 3))
    return J


def direct(p, n, w, jac=None):
    """The problem as posed (f^j_i and t, 6 m equalities), assembled with numpy, fresh Clarabel solver."""
    import clarabel

    k, m = len(p), len(w)
    K = m * k
    R = _frames(n)
    col = (3 * np.arange(K)).reshape(m, k)[:, :, None] + np.arange(3)  # (m, k, 3)
    S = np.zeros((k, 3, 3))
    S[:, 0, 1], S[:, 0, 2], S[:, 1, 2] = -p[:, 2], p[:, 1], -p[:, 0]
    S[:, 1, 0], S[:, 2, 0], S[:, 2, 1] = p[:, 2], -p[:, 1], p[:, 0]
    j6 = 6 * np.arange(m)[:, None, None]
    rows = [np.broadcast_to(j6 + np.arange(3), (m, k, 3)).ravel(),
            np.broadcast_to((j6 + 3 + np.arange(3))[..., None], (m, k, 3, 3)).ravel()]
    cols = [col.ravel(), np.broadcast_to(col[:, :, None, :], (m, k, 3, 3)).ravel()]
    vals = [np.ones(3 * K), np.broadcast_to(S, (m, k, 3, 3)).ravel()]
    r = 6 * m
    rows.append(np.broadcast_to((r + np.arange(K)).reshape(m, k, 1), (m, k, 3)).ravel())
    cols.append(col.ravel())
    vals.append(np.broadcast_to(n, (m, k, 3)).ravel())  # -(f_n) + s = -f_min
    b = [-w.ravel(), np.full(K, -F_MIN)]
    r += K
    nn = K
    if jac is not None:
        JT = jac.transpose(2, 0, 1).reshape(NV, 3 * k)  # tau = JT f
        for sign in (1.0, -1.0):
            for j in range(m):
                rr, cc = np.nonzero(JT)
                rows.append(r + rr)
                cols.append(3 * k * j + cc)
                vals.append(sign * JT[rr, cc])
                b.append(np.full(NV, TAU_MAX))
                r += NV
                nn += NV
    Fr = np.stack([MU * n, -R[:, :, 1], -R[:, :, 2]], axis=1)  # (k, 3 rows, 3)
    rows.append(np.broadcast_to((r + 3 * np.arange(K).reshape(m, k, 1) + np.arange(3))[..., None],
                                (m, k, 3, 3)).ravel())
    cols.append(np.broadcast_to(col[:, :, None, :], (m, k, 3, 3)).ravel())
    vals.append(np.broadcast_to(Fr, (m, k, 3, 3)).ravel())
    r += 3 * K
    rows += [r + 4 * np.arange(K), (r + 4 * np.arange(K).reshape(m, k, 1) + 1 + np.arange(3)).ravel()]
    cols += [np.full(K, 3 * K), col.ravel()]
    vals += [np.full(K, -1.0), np.full(3 * K, -1.0)]
    r += 4 * K
    b += [np.zeros(7 * K)]
    rows, cols, vals = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
    keep = vals != 0
    A = sp.csc_matrix((vals[keep], (rows[keep], cols[keep])), shape=(r, 3 * K + 1))
    q = np.zeros(3 * K + 1)
    q[-1] = 1.0
    cones = [clarabel.ZeroConeT(6 * m), clarabel.NonnegativeConeT(nn)]
    cones += [clarabel.SecondOrderConeT(3)] * K + [clarabel.SecondOrderConeT(4)] * K
    st = clarabel.DefaultSettings()
    st.verbose = False
    sol = clarabel.DefaultSolver(sp.csc_matrix((3 * K + 1, 3 * K + 1)), q, A, np.concatenate(b), cones, st).solve()
    ok = str(sol.status) in ("Solved", "AlmostSolved") and sol.obj_val <= F_MAX
    return ok, sol.obj_val


def with_cvxpy(p, n, w, jac=None):
    """The same problem in cvxpy (rebuilt per call), solved by Clarabel."""
    import cvxpy as cp

    k, m = len(p), len(w)
    R = _frames(n)
    S = np.zeros((k, 3, 3))
    S[:, 0, 1], S[:, 0, 2], S[:, 1, 2] = -p[:, 2], p[:, 1], -p[:, 0]
    S[:, 1, 0], S[:, 2, 0], S[:, 2, 1] = p[:, 2], -p[:, 1], p[:, 0]
    G = np.vstack([np.hstack([np.eye(3)] * k), np.hstack(list(S))])  # (6, 3k)
    f = cp.Variable((m * k, 3))
    t = cp.Variable()
    nr, e1, e2 = (np.tile(a, (m, 1)) for a in (n, R[:, :, 1], R[:, :, 2]))
    fn = -cp.sum(cp.multiply(f, nr), axis=1)
    ft = cp.vstack([cp.sum(cp.multiply(f, e1), axis=1), cp.sum(cp.multiply(f, e2), axis=1)])
    cons = [fn >= F_MIN, cp.SOC(MU * fn, ft, axis=0), cp.SOC(t * np.ones(m * k), f, axis=1)]
    for j in range(m):
        fj = cp.reshape(f[j * k:(j + 1) * k], (3 * k,), order="C")
        cons.append(G @ fj == -w[j])
        if jac is not None:
            JT = jac.transpose(2, 0, 1).reshape(NV, 3 * k)
            cons.append(cp.abs(JT @ fj) <= TAU_MAX)
    prob = cp.Problem(cp.Minimize(t), cons)
    prob.solve(solver=cp.CLARABEL)
    return prob.status == "optimal" and t.value <= F_MAX, (t.value if t.value is not None else np.nan)


def timed(fn, repeat):
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


# ---------------------------------------------------------------------------- the planner's calls


PLANNER_HANDS = ("dlr_hand_ii", "allegro_right")


def record_planner_calls(objects, evaluations: int) -> list:
    """[(hand, args, kwargs)] of every optimise_forces call of plan() for each hand and object
    (every preshape, then the power preshape alone)."""
    from handplanner import Hand, execution, planner

    calls = []
    real = execution.optimise_forces
    try:
        for hand_name in PLANNER_HANDS:
            hand = Hand.load(hand_name)
            for obj in objects:
                for preshapes in (None, ["power"]):
                    def spy(*a, _hand=hand_name, **kw):
                        calls.append((_hand, a, kw))
                        return real(*a, **kw)

                    execution.optimise_forces = spy
                    planner.plan(obj, hand, n=5, time_budget=300, seed=0, evaluations=evaluations,
                                 preshapes=preshapes)
    finally:
        execution.optimise_forces = real
    return calls


def load_module(path: str):
    """An earlier copy of handplanner/forces.py, imported as handplanner._forces_baseline."""
    name = "handplanner._forces_baseline"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def bench_planner_calls(calls: list, impls: dict, repeat: int) -> None:
    """Markdown table: per hand and overall, each implementation's ms per call on the recorded calls."""
    names = list(impls)
    T = {nm: np.full(len(calls), np.inf) for nm in names}
    cpu = {nm: np.full(len(calls), np.inf) for nm in names}
    clar = {nm: np.zeros(len(calls)) for nm in names}
    t_star = {nm: np.zeros(len(calls)) for nm in names}
    ok = {nm: np.zeros(len(calls), bool) for nm in names}
    for _, a, kw in calls[:10]:  # warm-up (solver objects per problem size)
        for fn in impls.values():
            fn(*a, **kw)
    for r in range(repeat):
        for c, (_, a, kw) in enumerate(calls):
            order = names if (c + r) % 2 == 0 else names[::-1]  # alternate who goes first
            for nm in order:
                t0, c0 = time.perf_counter(), time.process_time()
                res = impls[nm](*a, **kw)
                dt, dc = time.perf_counter() - t0, time.process_time() - c0
                if dt < T[nm][c]:
                    T[nm][c], clar[nm][c] = dt, res.elapsed
                cpu[nm][c] = min(cpu[nm][c], dc)
                t_star[nm][c], ok[nm][c] = res.max_force, res.feasible
    hands = np.array([h for h, _, _ in calls])
    k = np.array([len(a[0]) for _, a, _ in calls])
    base = names[-1]
    print(f"\nThe planner's calls ({len(calls)} recorded: k = {k.min()}-{k.max()} contacts, m = 6; best of {repeat} "
          f"per call; ms per call)\n")
    head = ("| hand | implementation | calls | median ms | p95 ms | mean ms | CPU ms (median) | Clarabel ms (median) "
            "| feasible |")
    if len(names) > 1:
        head += f" median ratio to {base} (per call / of medians) | max rel. dev. of t* |"
    print(head)
    print("|" + "|".join([":---", ":---"] + ["---:"] * (head.count("|") - 3)) + "|")
    for hand in list(PLANNER_HANDS) + ["all"]:
        sel = np.ones(len(calls), bool) if hand == "all" else hands == hand
        if not sel.any():
            continue
        for nm in names:
            t = T[nm][sel] * 1e3
            row = (f"| {hand} | {nm} | {sel.sum()} | {np.median(t):.3f} | {np.percentile(t, 95):.3f} | {t.mean():.3f} "
                   f"| {np.median(cpu[nm][sel]) * 1e3:.3f} | {np.median(clar[nm][sel]) * 1e3:.3f} "
                   f"| {ok[nm][sel].mean():.0%} |")
            if len(names) > 1:
                ratio = np.median(T[nm][sel] / T[base][sel])
                of_medians = np.median(T[nm][sel]) / np.median(T[base][sel])
                a, b = t_star[nm][sel], t_star[base][sel]
                fin = np.isfinite(a) & np.isfinite(b)
                dev = np.max(np.abs(a[fin] / b[fin] - 1)) if fin.any() else np.nan
                same = np.array_equal(ok[nm][sel], ok[base][sel])
                row += f" {ratio:.3f} / {of_medians:.3f} | {dev:.1e}{'' if same else ' (feasibility differs)'} |"
            print(row, flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--grasps", type=int, default=200, help="grasps per case")
    ap.add_argument("--repeat", type=int, default=3, help="timings per grasp (the best is kept)")
    ap.add_argument("--cvxpy", type=int, default=30, help="grasps for the cvxpy row (0: none)")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--calls", default=os.path.join(tempfile.gettempdir(), "handplanner_bench_force_calls.pkl"),
                    help="pickle of the planner's recorded calls (recorded when missing)")
    ap.add_argument("--planner-objects", default="mug,box,sphere,bottle", help="objects planned to record calls")
    ap.add_argument("--planner-evaluations", type=int, default=300, help="candidates per plan")
    ap.add_argument("--baseline", help="an earlier handplanner/forces.py to time against in the same process")
    ap.add_argument("--planner-only", action="store_true", help="skip the synthetic grasps")
    args = ap.parse_args()
    if os.path.exists(args.calls):
        with open(args.calls, "rb") as fh:
            calls = pickle.load(fh)
    else:
        calls = record_planner_calls(args.planner_objects.split(","), args.planner_evaluations)
        with open(args.calls, "wb") as fh:
            pickle.dump(calls, fh)
    impls = {"optimise_forces": optimise_forces}
    if args.baseline:
        impls["baseline"] = load_module(args.baseline).optimise_forces
    bench_planner_calls(calls, impls, args.repeat)
    if args.planner_only:
        return
    print()
    try:
        import cvxpy  # noqa: F401
    except ImportError:
        args.cvxpy = 0
    available = []
    for s in SOLVERS:
        try:
            __import__(s)
            available.append(s)
        except ImportError:
            pass
    w = disturbance_wrenches(MASS, 2.0)
    rng = np.random.default_rng(args.seed + 1)
    cases = {
        "sphere": [(p, n, None) for p, n in grasps("sphere", args.grasps, args.seed)],
        "box": [(p, n, None) for p, n in grasps("box", args.grasps, args.seed)],
    }
    cases["sphere + jacobians"] = [(p, n, random_jacobians(rng)) for p, n, _ in cases["sphere"]]
    # warm-up (imports, caches)
    for s in available:
        optimise_forces(*cases["sphere"][0][:2], MU, np.zeros(3), w, solver=s)
    print(f"k = 4 contacts, m = 6 disturbances ({2 * MASS * 9.81:.2f} N along +-x, +-y, +-z), mu = {MU}, "
          f"f_min = {F_MIN} N, f_max = {F_MAX} N; jacobians: nv = {NV}, tau_max = {TAU_MAX} N m\n")
    print("| case | solver | grasps | median ms | p95 ms | median ms feasible / infeasible calls | feasible "
          "| max rel. dev. of t* from clarabel |")
    print("|:---|:---|---:|---:|---:|---:|---:|---:|")
    rows = [(s, None) for s in available] + [("clarabel-direct", direct)]
    rows += [("cvxpy+clarabel", with_cvxpy)] if args.cvxpy else []
    for case, items in cases.items():
        # per grasp, every solver in turn: the machine's drift affects them alike
        rec = {name: ([], [], []) for name, _ in rows}  # times, t*, feasible
        for g, (p, n, jac) in enumerate(items):
            for name, fn in rows:
                if name == "cvxpy+clarabel" and g >= args.cvxpy:
                    continue
                if fn is None:
                    kw = {} if jac is None else {"jacobians": jac, "tau_max": np.full(NV, TAU_MAX)}

                    def call(p=p, n=n, name=name, kw=kw):
                        res = optimise_forces(p, n, MU, np.zeros(3), w, f_min=F_MIN, f_max=F_MAX, solver=name, **kw)
                        return res.feasible, res.max_force
                else:
                    def call(fn=fn, p=p, n=n, jac=jac):
                        return fn(p, n, w, jac)

                dt, (feasible, t) = timed(call, 1 if name.startswith("cvx") else args.repeat)
                rec[name][0].append(dt)
                rec[name][1].append(t if feasible else np.nan)
                rec[name][2].append(feasible)
        ref = np.array(rec[rows[0][0]][1])
        for name, _ in rows:
            times, ts, ok = (np.array(v) for v in rec[name])
            times *= 1e3
            both = ~np.isnan(ts) & ~np.isnan(ref[: len(ts)])
            dev = np.max(np.abs(ts[both] / ref[: len(ts)][both] - 1)) if both.any() else np.nan
            split = " / ".join(f"{np.median(times[sel]):.2f}" if sel.any() else "-" for sel in (ok, ~ok))
            print(f"| {case} | {name} | {len(times)} | {np.median(times):.2f} | {np.percentile(times, 95):.2f} | "
                  f"{split} | {np.mean(ok):.0%} | {dev:.1e} |", flush=True)


if __name__ == "__main__":
    main()
