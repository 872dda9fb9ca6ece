"""The conic solvers of the grasp force optimisation, one backend each.

Every backend solves the same problem of :mod:`handplanner.forces`:
minimise the last variable t subject to ``b - A x`` in the product of a
nonnegative cone of dimension ``nn`` and second-order cones of sizes
``socs`` (A in CSC arrays ``data, indices, indptr`` of ``shape``), with one
signature, ``run(key, data, indices, indptr, shape, b, nn, socs) -> (x,
status, outcome, iterations)``, outcome "solved", "infeasible" or
"failed". Clarabel (the default) keeps one solver per problem size and
thread (``key``), updated in place; ECOS and SCS are optional.
"""

from __future__ import annotations

import threading

import numpy as np
import scipy.sparse as sp

__all__ = ["RUNNERS", "SOLVERS", "CLARABEL_FAST", "forget"]

_LOCAL = threading.local()  # per thread: Clarabel solvers per problem size, reused through data updates


def _clarabel_cache() -> dict:
    cache = getattr(_LOCAL, "solvers", None)
    if cache is None:
        cache = _LOCAL.solvers = {}
    return cache


def forget(key) -> None:
    """Drop the cached Clarabel solver of ``key`` (after a failure)."""
    _clarabel_cache().pop(key, None)


#: Clarabel settings of the first attempt; a failure is retried from scratch with Clarabel's defaults.
#: Presolve off keeps data updates allowed (there is nothing to presolve: no infinite bounds).
#: Equilibration and iterative refinement off save about a quarter of the time: the data are well scaled
#: (N has orthonormal columns, b is in units of sigma, torque rows are divided by tau_max / sigma).
#: Tolerance 1e-7: t* to about 1e-7 relative (the equilibrium holds exactly by construction).
CLARABEL_FAST = {"presolve_enable": False, "iterative_refinement_enable": False, "equilibrate_enable": False,
                 "tol_gap_abs": 1e-7, "tol_gap_rel": 1e-7, "tol_feas": 1e-7}


def _clarabel_settings(fast: bool):
    import clarabel

    st = clarabel.DefaultSettings()
    st.verbose = False
    st.presolve_enable = False
    if fast:
        for name, value in CLARABEL_FAST.items():
            setattr(st, name, value)
    return st


def _run_clarabel(key, data, indices, indptr, shape, b, nn, socs):
    import clarabel

    S = clarabel.SolverStatus

    def build(fast: bool):
        n = shape[1]
        q = np.zeros(n)
        q[-1] = 1.0
        cones = [clarabel.NonnegativeConeT(nn)] + [clarabel.SecondOrderConeT(s) for s in socs]
        A = sp.csc_matrix((data, indices, indptr), shape=shape)
        return clarabel.DefaultSolver(sp.csc_matrix((n, n)), q, A, b, cones, _clarabel_settings(fast))

    def outcome(status):
        if status in (S.Solved, S.AlmostSolved):
            return "solved"
        return "infeasible" if status in (S.PrimalInfeasible, S.AlmostPrimalInfeasible) else "failed"

    cache = _clarabel_cache()
    solver = cache.pop(key, None)
    if solver is not None:
        # lists: the binding converts them element by element several times faster than numpy arrays
        solver.update(A=data.tolist(), b=b.tolist())
    else:
        solver = build(fast=True)
    sol = solver.solve()
    result = outcome(sol.status)
    if result == "failed":  # once more from scratch with Clarabel's defaults (equilibration, refinement)
        sol2 = build(fast=False).solve()
        return np.asarray(sol2.x), str(sol2.status), outcome(sol2.status), int(sol.iterations) + int(sol2.iterations)
    if len(cache) >= 64:
        cache.clear()
    cache[key] = solver
    return np.asarray(sol.x), str(sol.status), result, int(sol.iterations)


def _run_ecos(key, data, indices, indptr, shape, b, nn, socs):
    import ecos

    q = np.zeros(shape[1])
    q[-1] = 1.0
    G = sp.csc_matrix((data, indices, indptr), shape=shape)
    sol = ecos.solve(q, G, b, {"l": nn, "q": socs}, verbose=False)
    info = sol["info"]
    flag = info["exitFlag"]
    outcome = "solved" if flag in (0, 10) else "infeasible" if flag in (1, 11) else "failed"
    return np.asarray(sol["x"]), str(info["infostring"]), outcome, int(info["iter"])


def _run_scs(key, data, indices, indptr, shape, b, nn, socs):
    import scs

    q = np.zeros(shape[1])
    q[-1] = 1.0
    A = sp.csc_matrix((data, indices, indptr), shape=shape)
    sol = scs.SCS({"A": A, "b": b, "c": q}, {"l": nn, "q": socs}, verbose=False,
                  eps_abs=1e-7, eps_rel=1e-7, max_iters=20000).solve()
    info = sol["info"]
    val = info["status_val"]
    outcome = "solved" if val in (1, 2) else "infeasible" if val in (-2, -7) else "failed"
    return np.asarray(sol["x"]), str(info["status"]), outcome, int(info["iter"])


#: The backends by name.
RUNNERS = {"clarabel": _run_clarabel, "ecos": _run_ecos, "scs": _run_scs}
SOLVERS = tuple(RUNNERS)
