"""The grasp planner: a search over hand poses and preshapes for QM_BF.

Posture space (low-dimensional, as GraspIt!'s eigengrasp planner): the
approach direction, the palm roll, a target point near the centre of mass,
a depth, per-finger abduction offsets and the preshape; each candidate is
closed, checked and scored by :class:`handplanner.candidates.Problem`.

Search: multi-start local search. Starts (random postures, and the
contact-first proposals and walks of :mod:`handplanner.starts`, chosen by
Thompson sampling on their yield) feed a pool; the best pool members are
refined by a hill climb with shrinking steps in the same posture space, so
that fingertips slide over the surface toward higher QM_BF. A candidate that
is force closure but rests a fingertip on an edge ("fragile") is slid off
it (:meth:`handplanner.starts.Starts.slide`), up to SLIDES times. Chosen
over simulated annealing because each candidate costs a full finger closing
(~2-4 ms): restarts spread that budget over the object, where one annealing
chain stays in one basin (see benchmarks/bench_planner.py). Deterministic
for a given seed under the evaluation budget; the time budget only
truncates the same sequence.

The planner does not simulate: :func:`handplanner.simulate.rerank` replays
a :class:`PlanResult`'s best grasps in MuJoCo and re-ranks them.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .candidates import MEASURES, Candidate, Problem
from .errors import InputError
from .grasp import Grasp
from .hand import Hand
from .ows import fibonacci_sphere
from .starts import Starts
from .tws import TaskWrenchSpace
from .tws import parse as parse_tws

__all__ = ["plan", "PlanResult", "PlanOptions", "DEFAULT_PRESHAPES"]

#: Two grasps are distinct when their palms are this far apart [m] ...
MIN_TRANSLATION = 0.01
#: ... or their orientations differ by this angle [rad] ...
MIN_ROTATION = math.radians(15)
#: ... or their joint values differ by this much (max over joints) [rad].
MIN_JOINT_DISTANCE = 0.25
#: How many slides (:meth:`handplanner.starts.Starts.slide`) follow one
#: another from one fragile candidate.
SLIDES = 2
#: Kinds of search start: contact-first proposals, random postures and
#: walks, chosen by Thompson sampling on their success so far (the
#: proposals' prior: PROPOSAL_PRIOR successful trials); a proposal start
#: makes up to PROPOSAL_ATTEMPTS proposals (each of
#: handplanner.starts.PROPOSAL_TRIES chords) before it falls back to a random
#: posture (which on the bundled and generated objects gave no valid grasp
#: in 600 starts); and the first step of a hill climb from a proposal.
ARMS = ("proposal", "random", "walk")
PROPOSAL_PRIOR = 4.0
PROPOSAL_ATTEMPTS = 3
#: ... and in a scene this many (a proposal or a walk start): there most
#: proposals end at the table, and each costs its reaches. On 11 object-poses
#: on a table (8 generated, the bar, the screwdriver, the mug), 200
#: candidates: 325 valid grasps and a median 1.36 x free space's time per
#: candidate, against 284 and 1.96 x with 3 attempts and 187 and 1.18 x
#: with 1.
SCENE_PROPOSAL_ATTEMPTS = 2
PROPOSAL_STEP = 0.3
#: Default search preshapes: four fingertips against the thumb. A
#: two-finger pinch of point contacts can never be force closure (it cannot
#: resist torque about the line through its contacts); adding "open" (the
#: fingers stretched, side by side) gives more distinct grasps on small
#: objects, but fewer of them hold in MuJoCo.
DEFAULT_PRESHAPES = ("precision4", "precision")
#: The preshape of rank r (0: the first) joins the search's bandit after r *
#: PRESHAPE_JOIN candidates: the first alone finds most objects' grasps
#: (median first valid 6 candidates on the generated set, 90th percentile
#: 39); searched from the start, a second preshape costs valid grasps per
#: candidate on the objects the first suits. Before that, the search is the
#: first preshape's alone, candidate for candidate.
PRESHAPE_JOIN = 200
#: Search strategies (PlanOptions.strategy).
STRATEGIES = ("multistart", "anneal")


@dataclass(frozen=True)
class PlanOptions:
    """The search's internals, for benchmarks and comparisons (the user's
    choices are :func:`plan`'s own parameters).

    Attributes:
        strategy: "multistart" (default: starts + hill climbs) or "anneal"
            (one simulated-annealing chain, GraspIt!-style), kept for the
            comparison in benchmarks/bench_planner.py.
        proposals: draw search starts from contact-first proposals and walks
            (:mod:`handplanner.starts`) as well as random postures
            (default); False gives the random-posture search alone.
        exact_hull: also compute QM_BF on the exact OWS hull for the
            returned grasps ("qm_bf_hull", about 0.1 s each, after the search).
    """

    strategy: str = "multistart"
    proposals: bool = True
    exact_hull: bool = False

    def __post_init__(self) -> None:
        if self.strategy not in STRATEGIES:
            raise InputError(f"PlanOptions: strategy={self.strategy!r} must be 'multistart' or 'anneal'")


class PlanResult(list):
    """The ranked grasps (a list, best first) with the search's diagnostics.

    Attributes:
        obj, hand, mu: the object, hand and contact friction planned with
            (resolved once by :func:`plan`, passed along to
            :func:`handplanner.simulate.rerank`); n: the grasps wanted;
            world: the :class:`handplanner.World` planned in (None: free
            space), and approach its resolved approach directions.
        rank_by: the measure the grasps are ranked by ("qm_bf",
            "inscribed_ball", "epsilon_l1", or "qm" for a task wrench space).
        evaluated: candidates closed and scored.
        valid: how many of them were valid grasps (before distinctness).
        elapsed: search time [s] (the time budget's clock).
        time_to_first: time to the first valid grasp [s], or None.
        warmup: time spent before the clock started [s]: preparing the
            search (the object's OWS, the distance structures, the antipodal chords) and one run
            of every compiled kernel (numba compiles them on their first use
            in a process, one to two minutes on a fresh installation; then
            milliseconds).
        reasons: how many candidates were rejected for each reason
            ("phalanx or palm contact", "not force closure", "forces not
            realisable", ...), most common first (with ``valid``, they sum
            to ``evaluated``).
        first_valid: the candidate (1-based count) that gave the first
            valid grasp, or None.
        starts: per kind of search start ("proposal": contact-first,
            "random": a random posture, "walk": a fingertip of a valid
            grasp found moved over the surface), [starts, valid grasps among them].
        preshape_starts: the same per preshape searched.
        slides: [candidates from slides (a fragile candidate's fingertips
            moved off its edges), valid grasps among them].
        message: why the list is empty, when it is.
        simulation_time: after :func:`handplanner.simulate.rerank`: seconds
            spent replaying grasps in MuJoCo, else 0.
        simulated: after re-ranking: how many grasps were replayed.
    """

    def __init__(self) -> None:
        super().__init__()
        self.obj = None
        self.hand = None
        self.n = 0
        self.world = None
        self.approach = None
        self.mu: float | None = None
        self.rank_by = "qm_bf"
        self.evaluated = 0
        self.valid = 0
        self.elapsed = 0.0
        self.warmup = 0.0
        self.time_to_first: float | None = None
        self.reasons: dict[str, int] = {}
        self.first_valid: int | None = None
        self.starts: dict[str, list[int]] = {a: [0, 0] for a in ARMS}
        self.preshape_starts: dict[str, list[int]] = {}
        self.slides = [0, 0]
        self.message = ""
        self.simulation_time = 0.0
        self.simulated = 0
        self._search: _Search | None = None

    def ranked(self, k: int) -> list[Grasp]:
        """The best ``k`` distinct valid grasps the search found, in its
        order (greedily by the search's score), every quality at full
        precision: the candidates a re-ranking draws from (the result's own
        grasps are the first of them)."""
        return [] if self._search is None else self._search.ranked(int(k))


def _anneal(problem, names, rng, directions, record, out_of_time, progress, distinct, t0) -> None:
    """One simulated-annealing chain over the posture space (GraspIt!'s planner).

    Temperature falls geometrically from 1 to 0.01 over every 2,000 steps and
    restarts; a move is accepted with probability min(1, exp(dscore / T)).
    """
    name = names[rng.integers(len(names))]
    current = problem.evaluate(name, problem.random_posture(rng, directions, name))
    record(current)
    step_count = 0
    while not out_of_time():
        T = 0.01 ** ((step_count % 2000) / 2000)
        trial = problem.evaluate(current.preshape, problem.perturb(current.x, rng, max(T, 0.05)))
        record(trial)
        if trial.score >= current.score or rng.random() < math.exp((trial.score - current.score) / T):
            current = trial
        step_count += 1
        if progress is not None and step_count % 100 == 0:
            progress({"evaluated": step_count + 1, "valid": -1, "distinct": distinct(), "best": current.score,
                      "elapsed": time.perf_counter() - t0})


def _reward(c: Candidate) -> float:
    """A candidate's worth to the search's bandits: 1 valid, 1/2 force
    closure that failed a later check (fragile, squeeze, forces), else 0."""
    return 1.0 if c.valid else (0.5 if c.score >= -2.0 else 0.0)


class _DistinctSet:
    """Grasps distinct from one another: two grasps are alike when their
    palms are within MIN_TRANSLATION [m] and MIN_ROTATION [rad] and every
    joint within MIN_JOINT_DISTANCE [rad]. A new grasp is tested against
    all kept at once (palm positions, orientations and joint values as
    arrays)."""

    def __init__(self, hand: Hand) -> None:
        self.joints = list(hand.joint_values(hand.neutral()))
        self.t = np.zeros((0, 3))
        self.R = np.zeros((0, 3, 3))
        self.q = np.zeros((0, len(self.joints)))

    def __len__(self) -> int:
        return len(self.t)

    def add(self, g: Grasp) -> bool:
        """Add g if it is distinct from every grasp in the set; whether it was."""
        T = g.transform_hand_to_object
        q = np.array([g.joint_values.get(j, 0.0) for j in self.joints])
        if len(self.t):
            near = np.linalg.norm(self.t - T.translation, axis=1) < MIN_TRANSLATION
            # angle(Ra^T Rb) < MIN_ROTATION  <=>  trace(Ra^T Rb) > 1 + 2 cos(MIN_ROTATION)
            near &= np.einsum("ij,kij->k", T.rotation, self.R) > 1.0 + 2.0 * math.cos(MIN_ROTATION)
            near &= np.max(np.abs(self.q - q), axis=1, initial=0.0) < MIN_JOINT_DISTANCE
            if near.any():
                return False
        self.t = np.vstack([self.t, T.translation[None]])
        self.R = np.concatenate([self.R, T.rotation[None]])
        self.q = np.vstack([self.q, q[None]])
        return True


class _Search:
    """The search's state: the valid grasps found (with the scores the
    search ranked them by), the distinct ones per preshape (where walks
    start), the candidate count and the result's counters."""

    def __init__(self, problem: Problem, starts: Starts, result: PlanResult, n: int, evaluations: int | None,
                 time_budget: float, exact_hull: bool) -> None:
        self.problem, self.starts, self.result = problem, starts, result
        self.n, self.time_budget, self.exact_hull = int(n), time_budget, exact_hull
        self.budget = evaluations if evaluations is not None else 10**9
        self.found: list[Grasp] = []
        self.scores: list[float] = []  # the search's score of each grasp found (finalising refines qualities)
        self.kinds = _DistinctSet(problem.hand)  # the valid grasps distinct from all before them ...
        self.sources: dict[str, list[Grasp]] = {}  # ... per preshape: where walks start
        self.evaluated = 0
        self.t0 = time.perf_counter()
        self._final: dict[int, Grasp] = {}

    def out_of_time(self) -> bool:
        return self.evaluated >= self.budget or time.perf_counter() - self.t0 > self.time_budget

    def record(self, c: Candidate) -> None:
        result = self.result
        self.evaluated += 1
        if not c.valid:
            key = c.reason.split(":")[0]
            result.reasons[key] = result.reasons.get(key, 0) + 1
        else:
            result.valid += 1
            if result.time_to_first is None:
                result.time_to_first = time.perf_counter() - self.t0
                result.first_valid = self.evaluated
            c.grasp.stats = {"evaluation": self.evaluated, "time": time.perf_counter() - self.t0}
            self.found.append(c.grasp)
            self.scores.append(c.score)  # the measure, or the robust score
            if self.kinds.add(c.grasp):
                self.sources.setdefault(c.preshape, []).append(c.grasp)

    def select(self, k: int | None = None) -> list[Grasp]:
        """The best ``k`` (default n) distinct grasps, greedily by the search's score."""
        k = self.n if k is None else k
        chosen: list[Grasp] = []
        kept = _DistinctSet(self.problem.hand)
        for i in sorted(range(len(self.found)), key=lambda i: -self.scores[i]):
            g = self.found[i]
            if kept.add(g):
                chosen.append(g)
                if len(chosen) >= k:
                    break
        return chosen

    def ranked(self, k: int) -> list[Grasp]:
        """:meth:`select` of k, each grasp finalised once."""
        out = []
        for g in self.select(k):
            if id(g) not in self._final:
                self._final[id(g)] = self.problem.finalise(g, self.exact_hull)
            out.append(self._final[id(g)])
        return out

    def slid(self, c: Candidate) -> Candidate:
        """c recorded, then slid off its edges while it is fragile (up to
        SLIDES times, each slide a candidate): the best of them."""
        self.record(c)
        best = c
        for _ in range(SLIDES):
            if c.closure is None or self.out_of_time():
                break
            x = self.starts.slide(c)
            if x is None:
                break
            c = self.problem.evaluate(c.preshape, x)
            self.record(c)
            if c.valid:
                c.grasp.stats["slid"] = True
            self.result.slides[0] += 1
            self.result.slides[1] += int(c.valid)
            if c.score > best.score:
                best = c
        best.closure = best.pose = None
        return best

    def progress_state(self) -> dict:
        return {"evaluated": self.evaluated, "valid": self.result.valid, "distinct": len(self.select()),
                "best": max((g.qualities[self.problem.measure] for g in self.found), default=float("nan")),
                "elapsed": time.perf_counter() - self.t0}

    def multistart(self, names: list[str], rng: np.random.Generator, directions: np.ndarray, proposals: bool,
                   progress: Callable[[dict], None] | None) -> None:
        """Rounds of starts (a bandit over preshapes and kinds of start),
        then hill climbs from the best of the pool, until the budget ends."""
        problem, starts, result = self.problem, self.starts, self.result
        starts_per_round = 24
        # the search's bandit: [reward, trials] of each (preshape, kind of
        # start); reward 1 for a valid grasp, 1/2 for force closure that failed
        # a later check. Proposals carry a prior of PROPOSAL_PRIOR trials' worth
        # of successes, halved for each later preshape (the order of promise);
        # random starts none. The preshape of rank r joins after r * PRESHAPE_JOIN
        # candidates
        arms = {}
        for r, name in enumerate(names):
            if proposals:
                arms[(name, "proposal")] = [PROPOSAL_PRIOR / 2**r] * 2
            arms[(name, "random")] = [0.0, 0.0]
            if proposals:
                arms[(name, "walk")] = [0.0, 0.0]
            result.preshape_starts[name] = [0, 0]
        keys = list(arms)
        attempts = SCENE_PROPOSAL_ATTEMPTS if problem.world_parts else PROPOSAL_ATTEMPTS
        rank = {name: r for r, name in enumerate(names)}
        pool: list[Candidate] = []
        while not self.out_of_time():
            # global phase: starts
            batch = []
            for _ in range(starts_per_round):
                if self.out_of_time():
                    break
                # which preshape and kind of start: Thompson sampling over their
                # rewards so far, among the preshapes that have joined
                # (walks once the preshape has a valid grasp to walk from)
                live = [k for k in keys if rank[k[0]] * PRESHAPE_JOIN <= self.evaluated
                        and (k[1] != "walk" or k[0] in self.sources)]
                draws = [rng.beta(1.0 + arms[k][0], 1.0 + arms[k][1] - arms[k][0]) for k in live]
                name, arm = live[int(np.argmax(draws))]
                x = None
                for _ in range(0 if arm == "random" else attempts):
                    if arm == "proposal":
                        # (lifting the links off a table is costly: until the first valid grasp)
                        x = starts.propose(rng, name, lift=result.valid == 0)
                    else:
                        x = starts.walk(self.sources[name][int(rng.integers(len(self.sources[name])))], rng)
                    if x is not None:
                        break
                if x is None:
                    if arm != "random":
                        arms[(name, arm)][1] += 1  # no proposal or walk reached: a failure of the arm
                    arm = "random"
                    x = problem.random_posture(rng, directions, name)
                start = problem.evaluate(name, x)
                result.starts[arm][0] += 1
                result.starts[arm][1] += int(start.valid)
                result.preshape_starts[name][0] += 1
                result.preshape_starts[name][1] += int(start.valid)
                # the arm earns what the start gives with its slides; a walk
                # (near a grasp found) earns a valid grasp's share only for a
                # distinct one
                before = len(self.kinds)
                c = self.slid(start)
                if arm == "walk" and start.valid:
                    start.grasp.stats["walked"] = True
                reward = _reward(c)
                if arm == "walk" and c.valid and len(self.kinds) == before:
                    reward = 0.5
                arms[(name, arm)][0] += reward
                arms[(name, arm)][1] += 1
                batch.append(c)
            pool.extend(batch)
            pool.sort(key=lambda c: -c.score)
            pool = pool[:12]
            # local phase: hill climb from the best starts with shrinking steps;
            # each start is climbed once (a climbed one climbed again stays in
            # its basin: more valid grasps, none of them distinct)
            climb, pool = pool[:4], pool[4:]
            for c in climb:
                # a proposal's posture is refined from a smaller step: it is near its contacts already
                step = PROPOSAL_STEP if problem.is_proposal(c.x) else 1.0
                current = c
                while step > 0.05 and not self.out_of_time():
                    trial = problem.evaluate(current.preshape, problem.perturb(current.x, rng, step))
                    if trial.score > current.score:
                        current = self.slid(trial)
                    else:
                        self.record(trial)
                        step *= 0.7
            if progress is not None:
                progress(self.progress_state())


_DEPRECATED = {"measure": "rank_by", "tws": "rank_by", "max_evaluations": "evaluations",
               "exact_hull": "options=PlanOptions(exact_hull=...)", "strategy": "options=PlanOptions(strategy=...)",
               "proposals": "options=PlanOptions(proposals=...)",
               "simulate": "handplanner.simulate.rerank(plan(...))"}


def plan(
    obj,
    hand: Hand | str = "dlr_hand_ii",
    n: int = 10,
    *,
    time_budget: float = 10.0,
    evaluations: int | None = None,
    seed: int | np.random.Generator = 0,
    mu: float | None = None,
    preshapes: list[str] | None = None,
    rank_by: str | TaskWrenchSpace | dict | None = "qm_bf",
    progress: Callable[[dict], None] | None = None,
    options: PlanOptions = PlanOptions(),
    scene=None,
    approach=None,
    robust: bool = True,
    **deprecated,
) -> PlanResult:
    """Plan up to ``n`` distinct valid grasps, best first.

    Args:
        obj: a :class:`handplanner.GraspObject` or a mesh path / library name.
        hand: a :class:`handplanner.Hand` or a known hand's name.
        n: number of grasps wanted.
        time_budget: seconds of search (> 0).
        evaluations: a budget of candidate closings: with an ample time
            budget, the same seed and evaluations give the same grasps.
        seed: seed or numpy Generator.
        mu: contact friction (> 0); default the object's (its metadata, else
            :data:`handplanner.contacts.DEFAULT_MU`). Resolved here once and
            carried by the result and its grasps' contacts.
        preshapes: names to search, in order of promise; default the first
            of DEFAULT_PRESHAPES ("precision4", else the generated
            descriptions' "precision") the hand has. The preshape of rank r
            joins the search after r * PRESHAPE_JOIN (200) candidates; then
            the starts are shared between preshapes and kinds of start by
            Thompson sampling over their yield.
        rank_by: what the search maximises and ranks by (every grasp carries
            all measures): "qm_bf" (the paper's QM_BF, default),
            "inscribed_ball" (Ferrari-Canny, unit ball, raw units),
            "epsilon_l1" (GraspIt!'s), or a task wrench space, QM = the
            largest k with k TWS inside the GWS (:func:`handplanner.quality.qm`):
            a :class:`handplanner.tws.TaskWrenchSpace` (its torques about
            the object's centre of mass), its dict, or a spec
            (:func:`handplanner.tws.parse`: "gravity", "torque:AXIS:NM",
            "force:X,Y,Z:N", "ball", a .json file; "ows" and None are "qm_bf").
            Validity is as for QM_BF (force closure with QM_BF >=
            MIN_QUALITY, every check); for a space of stated magnitudes
            (gravity, a torque, a force, wrenches, an ellipsoid; not a ball)
            the force test also balances its wrenches within the hand's
            limits; each grasp then carries "qm" among its qualities and the
            space's description in ``tws``.
        progress: called after every round with a dict (evaluated, valid,
            distinct, best, elapsed).
        options: :class:`PlanOptions`, the search's internals.
        scene: a :class:`handplanner.World` (the object on a table, among
            obstacles): every link keeps 5 mm from it
            (``candidates.SCENE_CLEARANCE``) at the open preshape, the
            pregrasp, SWEEP (7) postures on the way to the grasp, the grasp and
            the squeeze. Grasps stay in the object frame.
        approach: with a scene, the directions the hand may come from, in
            the world frame (:mod:`handplanner.approach`): "top", "side",
            "top|side" (default: not rising more than 30 deg above the
            horizontal) or "X,Y,Z:DEG"; the search starts inside them and
            every grasp's approach axis lies in them.
        robust: maximise and rank by the robust score (default): the
            measure, times ``candidates.ROBUST_PENALTY`` (0.25) for a grasp
            with a fingertip contact whose normal turns by more than 15 deg
            when the contact moves 7 mm (``candidates.ROBUST_SHIFT``, a 5 mm
            / 5 deg pose error), so that grasps that survive a camera's
            error come first. Every grasp carries "robust" and
            "contact_spread" [rad] among its qualities. False: the measure
            alone.

    Returns:
        :class:`PlanResult`, a list of :class:`Grasp` (best first) that also
        carries the search's diagnostics and ``message`` (why it is empty,
        when it is). :func:`handplanner.simulate.rerank` re-ranks it in physics.

    The keywords of earlier releases (measure, tws, max_evaluations,
    exact_hull, strategy, proposals, simulate) still work and warn
    (DeprecationWarning).
    """
    from .objects import GraspObject

    simulate = False
    if deprecated:
        unknown = sorted(set(deprecated) - set(_DEPRECATED))
        if unknown:
            raise TypeError(f"plan() got an unexpected keyword argument {unknown[0]!r}")
        for k in deprecated:
            warnings.warn(f"plan({k}=...) is deprecated: use {_DEPRECATED[k]}", DeprecationWarning, stacklevel=2)
        measure, task = deprecated.get("measure", "qm_bf"), deprecated.get("tws")
        if isinstance(task, str) and task.strip() == "ows":
            task = None
        if task is not None and measure != "qm_bf":
            raise InputError(f"plan: give either measure={measure!r} or tws, not both (tws ranks by QM of that space)")
        if "measure" in deprecated or "tws" in deprecated:
            rank_by = task if task is not None else measure
        if "max_evaluations" in deprecated:
            evaluations = deprecated["max_evaluations"]
        options = PlanOptions(strategy=deprecated.get("strategy", options.strategy),
                              proposals=deprecated.get("proposals", options.proposals),
                              exact_hull=deprecated.get("exact_hull", options.exact_hull))
        simulate = bool(deprecated.get("simulate", False))
    if not isinstance(options, PlanOptions):
        raise InputError(f"plan: options={options!r} must be a PlanOptions")
    time_budget = _positive_seconds(time_budget)
    if int(n) < 1:
        raise InputError(f"plan: n={n} must be >= 1")
    if scene is not None and not hasattr(scene, "collision_geometries"):
        raise InputError(f"plan: scene={scene!r} is not a handplanner.World")
    if approach is not None and scene is None:
        raise InputError(f"plan: approach={approach!r} is in a scene's world frame: give scene= too")
    if scene is not None:
        from .approach import parse as parse_approach

        approach = parse_approach(approach)
    if evaluations is not None and int(evaluations) < 1:
        raise InputError(f"plan: evaluations={evaluations} must be >= 1 (or None: the time budget alone)")
    if not isinstance(obj, GraspObject):
        obj = GraspObject.load(obj)
    if not isinstance(hand, Hand):
        hand = Hand.load(hand)
    if preshapes is None:
        preshapes = [p for p in DEFAULT_PRESHAPES if p in hand.preshapes][:1] or list(hand.preshapes)
    for p in preshapes:
        hand.preshape(p)  # raises a clear InputError for an unknown preshape
    mu = _friction(obj, mu)
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    t0 = time.perf_counter()
    result = PlanResult()
    result.obj, result.hand, result.mu, result.n = obj, hand, mu, int(n)
    result.world, result.approach = scene, approach

    result.message = _unfit(obj, hand, preshapes)
    if result.message:
        return result
    problem = Problem(obj, hand, mu, preshapes, _rank_by(rank_by, obj), world=scene, approach=approach, robust=robust)
    result.rank_by = measure = problem.measure
    starts = Starts(problem)
    problem.warm_up()
    if options.proposals:  # the object's chords (and the kernels they compile): preparation, like the OWS
        starts.prepare(seed=int(rng.integers(2**31)))
    result.warmup = time.perf_counter() - t0
    directions = np.vstack([fibonacci_sphere(64), problem.axes.T, -problem.axes.T])
    if scene is not None:  # the search starts inside the approach directions
        directions = directions[approach.contains(directions @ problem.rotation_object_to_world.T)]
        if len(directions) == 0:
            raise InputError(f"plan: approach={approach.spec!r} leaves no start direction")
    search = _Search(problem, starts, result, n, evaluations, time_budget, options.exact_hull)  # the clock starts
    names = list(preshapes)
    if options.strategy == "anneal":
        _anneal(problem, names, rng, directions, search.record, search.out_of_time, progress,
                lambda: len(search.select()), search.t0)
    else:
        search.multistart(names, rng, directions, options.proposals, progress)
    result.evaluated = search.evaluated
    result.elapsed = time.perf_counter() - search.t0
    result._search = search
    result.extend(search.ranked(int(n)))
    result.sort(key=lambda g: -g.qualities["robust" if problem.robust else measure])
    result.reasons = dict(sorted(result.reasons.items(), key=lambda kv: -kv[1]))
    if not result:
        why = ", ".join(f"{k} {v}" for k, v in list(result.reasons.items())[:4])
        result.message = (
            f"{obj.name}: no valid grasp in {result.evaluated} candidates ({result.elapsed:.1f} s; rejected: {why}): "
            "try a longer "
            f"time budget, other preshapes ({', '.join(hand.preshapes)}) or another hand"
        )
    if simulate:  # the deprecated plan(simulate=True): the simulator's re-rank, loaded here only
        import importlib

        importlib.import_module("handplanner.simulate").rerank(result)
    return result


def _positive_seconds(time_budget) -> float:
    try:
        time_budget = float(time_budget)
    except (TypeError, ValueError):
        raise InputError(f"plan: time_budget={time_budget!r} is not a number") from None
    if not (time_budget > 0 and math.isfinite(time_budget)):
        raise InputError(f"plan: time_budget={time_budget} must be a finite number of seconds > 0")
    return time_budget


def _friction(obj, mu) -> float:
    """The contact friction, resolved once: ``mu`` when given, else the
    object's (its metadata, else DEFAULT_MU). Frictionless point contacts
    (mu = 0) can never be force closure: refused, never replaced."""
    source = "plan: mu" if mu is not None else f"object {obj.name!r}: mu"
    value = obj.mu if mu is None else mu
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{source}={value!r} is not a number") from None
    if not (math.isfinite(value) and value > 0):
        raise InputError(f"{source}={value!r}: the contact friction must be a finite number > 0 (frictionless "
                         "point contacts cannot hold an object)")
    return value


def _rank_by(rank_by, obj) -> str | TaskWrenchSpace:
    """``rank_by`` resolved once: a measure of MEASURES, or the task wrench
    space (:func:`handplanner.tws.parse`, about the object's centre of mass)."""
    if rank_by is None:
        return "qm_bf"
    if isinstance(rank_by, str) and rank_by.strip() in MEASURES + ("ows",):
        return "qm_bf" if rank_by.strip() == "ows" else rank_by.strip()
    if isinstance(rank_by, str) and rank_by.strip() in ("qm", "inscribed_ball_torque_scaled", "qm_bf_hull"):
        raise InputError(f"plan: rank_by={rank_by!r} is not a search measure; use one of {', '.join(MEASURES)} "
                         "or a task wrench space")
    try:
        return parse_tws(rank_by, obj)
    except InputError as exc:
        if isinstance(rank_by, str) and ":" not in rank_by and not rank_by.endswith(".json"):
            raise InputError(f"plan: rank_by={rank_by!r} is neither a measure ({', '.join(MEASURES)}) nor a task "
                             f"wrench space spec ({exc})") from None
        raise


def _unfit(obj, hand: Hand, preshapes: list[str]) -> str:
    """Why the hand cannot span or hold the object at all, or ""."""
    # how far the open fingertips are from the palm's origin: the hand's span
    reach = max(float(np.max(np.linalg.norm(hand.fingertip_positions(hand.preshape(p).q()), axis=1))) for p in preshapes)
    smallest = float(np.min(obj.extents))
    if smallest > 2.0 * reach:
        return (f"object {obj.name!r} is too large for hand {hand.name!r}: its smallest extent is "
                f"{smallest * 100:.1f} cm, the fingers reach about {reach * 100:.1f} cm from the palm")
    tip = min(f.tip_radius for f in hand.fingers)
    largest = float(np.max(obj.extents))
    if largest < 3.0 * tip:
        return (f"object {obj.name!r} is too small for hand {hand.name!r}: its largest extent is "
                f"{largest * 1000:.1f} mm, less than three fingertip radii ({3 * tip * 1000:.1f} mm)")
    return ""
