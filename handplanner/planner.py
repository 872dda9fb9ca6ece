"""The grasp planner: a search over hand poses and preshapes for QM_BF.

Posture space (low-dimensional, as GraspIt!'s eigengrasp planner): the
approach direction d (unit, object frame; sampled on a Fibonacci sphere and
along the object's principal axes), the palm roll about d, a target point x
near the centre of mass, a depth along d, per-finger abduction offsets, and
the preshape. A candidate puts the preshape's grasp centre (where its
fingertips converge, in the hand frame) at x - depth * d with the hand's
approach axis along d, closes the fingers until they touch
(:mod:`handplanner.closing`), checks validity, and scores QM_BF (the
negative distance to force closure steers grasps that are not yet force
closure).

Search: multi-start local search. Random starts (the cheap global phase)
feed a pool; the best pool members are refined by a hill climb with
shrinking steps in the same posture space, so that fingertips slide over the
surface toward higher QM_BF. A candidate that is force closure but rests a
fingertip on an edge ("fragile") is slid: its fragile fingertips are moved
over the surface off the edge and reached by inverse kinematics
(:meth:`_Problem.slide`), up to SLIDES times. Once a preshape has a valid
grasp, walks join the starts (:meth:`_Problem.walk`): one fingertip of a
valid grasp found moves over the surface to a robust spot a step away,
toward higher predicted QM_BF, reached by inverse kinematics with the other
fingertips held (on a small object a posture perturbation loses the
contacts; the walk keeps them). Chosen over simulated annealing because each
candidate costs a full finger closing (~2-4 ms): restarts spread that budget
over the object, where one annealing chain stays in one basin (see
benchmarks/bench_planner.py). Deterministic for a given seed under the
iteration budget; the time budget only truncates the same sequence.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
import pinocchio as pin

from .closing import (close_fingers, closing_range, contact_normals, contact_spread, finger_geometries, hand_pose,
                      link_spheres, slide_off_edges, _rotation_between)
from .contacts import Contacts
from .errors import InputError
from .forces import disturbance_wrenches, optimise_forces
from .grasp import Grasp
from .hand import Hand, Preshape
from .ows import ObjectWrenchSpace, fibonacci_sphere
from .proposals import antipodal_chords
from .reach import last_link_direction, reach
from .quality import epsilon_l1, inscribed_ball, qm, qm_bf
from .tws import from_ows as tws_from_ows
from .tws import parse as parse_tws
from .tws import has_magnitudes as task_has_magnitudes
from .tws import vertices as task_vertices

#: Two grasps are distinct when their palms are this far apart [m] ...
MIN_TRANSLATION = 0.01
#: ... or their orientations differ by this angle [rad] ...
MIN_ROTATION = math.radians(15)
#: ... or their joint values differ by this much (max over joints) [rad].
MIN_JOINT_DISTANCE = 0.25
#: Least QM_BF of a returned grasp: force closure that resists less than 0.1 %
#: of a unit disturbance is numerically marginal and of no practical use.
MIN_QUALITY = 1e-3
#: Depth of the grasp centre before the object centre, in object sizes.
DEPTH_RANGE = (-0.1, 0.3)
#: A precision grasp touches with its fingertips only (a fingertip sphere, or
#: the link carrying it when that touched): every other link, the contacts'
#: proximal and medial links too, keeps this clearance [m].
PRECISION_CLEARANCE = 5e-4
#: The force optimisation balances this many times the object's weight in
#: each of the 6 axis directions: the weight in any axis orientation plus a
#: 50 % margin for disturbances (DexGraspBench's test pushes with 10 N/kg,
#: about 1.02 times the weight).
FORCE_MARGIN = 1.5
#: Least normal force at every contact of a grasp [N]: every contact
#: loaded, by at least MIN_NORMAL_FORCE and MIN_NORMAL_SHARE of the hand's
#: squeeze_force. A lightly loaded contact is the first to let go: the
#: fingers deliver force through their compliance, and a millimetre of
#: contact error costs about a newton at a fingertip (seen in an early MuJoCo
#: replay, before its coupled joints were made rigid: a grasp whose squeeze
#: loaded two of four fingers with 0.3 N while the other two pushed 15 N
#: squirted the object out while closing; not measured on its own since).
MIN_NORMAL_FORCE = 1.0
MIN_NORMAL_SHARE = 0.2
#: A fingertip contact is fragile when a pose error of FRAGILE_SHIFT [m]
#: (the sphere moved along the surface) turns its normal by more than
#: MAX_CONTACT_SPREAD [rad] (:func:`handplanner.closing.contact_spread`): an
#: edge, a vertex, a thin rim. The friction cone (27 deg for mu = 0.5) is
#: what holds; a normal that jumps by more than half of it under a 4 mm error is a
#: contact the search would exploit and a hand would lose.
FRAGILE_SHIFT = 4e-3
MAX_CONTACT_SPREAD = math.radians(15.0)
#: The squeeze (the grasp's internal force) stays within this share of the
#: friction coefficient at every contact (tan of the force's angle from the
#: normal <= SQUEEZE_FRICTION * mu): the margin that execution errors use up.
SQUEEZE_FRICTION = 0.5
#: The pregrasp opens each finger this far back along its closing motion
#: [rad of joint travel], or to the preshape when that is not clear.
PREGRASP_OPENING = 0.3
#: Contact-first proposals (:meth:`_Problem.propose`): surface points drawn
#: for the antipodal chords, the largest angle between a chord and its ends'
#: normals [rad] (at most 3/4 of the friction cone's), roll angles tried,
#: chords tried per proposal, predicted force-closure contact sets compared
#: per proposal, the largest fingertip error of the inverse
#: kinematics [m], and how far short of the contacts the fingers start
#: [rad of joint travel].
PROPOSAL_SAMPLES = 2048
PROPOSAL_CONE = math.radians(20.0)
PROPOSAL_ROLLS = 8
PROPOSAL_TRIES = 12
PROPOSAL_CHOICES = 3
PROPOSAL_TOLERANCE = 2e-3
PROPOSAL_OPENING = 0.3
#: Shares of PROPOSAL_OPENING tried, largest first, until the start is clear.
PROPOSAL_OPENING_SHARES = (1.0, 0.5, 0.25)
PROPOSAL_AIM = math.radians(50.0)
#: How far along the chord (either way, m) a finger beside the partner
#: looks for its own contact.
PROPOSAL_REACH = 0.03
#: ... on a surface facing the chord's direction to within acos of this
#: (75 deg: the side of a ball or a cylinder; the predicted contacts' force
#: closure decides whether it serves).
PROPOSAL_NEIGHBOUR_COSINE = 0.25
#: A link on the object after the reach (all but the fingertips; on the
#: champagne glass 60 % of the reaches, mostly a medial phalanx) is pushed
#: off to this gap [m] by a further reach (its link goals, in the targets'
#: null space), at most PROPOSAL_PUSHES times, each from the last.
PROPOSAL_LINK_MARGIN = 3e-3
PROPOSAL_PUSHES = 3
#: The other fingers' predicted contacts: their tips swept along the closing
#: for PREDICT_TRAVEL rad of joint travel in PREDICT_STEPS steps.
PREDICT_TRAVEL = 0.6
PREDICT_STEPS = 6
#: ... and the first touch refined by this many bisections (0.1 rad / 2^6:
#: about 0.1 mm of fingertip travel).
PREDICT_BISECTIONS = 6
#: The predicted contacts (thumb, partner, the others' swept contacts) must
#: have QM_BF >= this. Below 0.01 the closing turned out force closure
#: with enough margin for a valid grasp in 2 of 130 proposals (1.5 %), above
#: it in 166 of 907 (18 %; 14 generated objects, 80 proposals each).
PROPOSAL_MIN_QUALITY = 0.01
#: The nominal configuration's links may overlap the object by this many
#: fingertip radii at the best roll angle (the inverse kinematics then
#: moves them; the links' clearance is checked after it).
PROPOSAL_OVERLAP = 1.0
#: Sphere-object gaps below this [m] are computed exactly (see _Problem._sphere_gaps).
SPHERE_GAP_EXACT = 0.02
#: Kinds of search start: contact-first proposals and random postures,
#: chosen by Thompson sampling on their success so far (the proposals'
#: prior: PROPOSAL_PRIOR successful trials); a proposal start makes up to
#: PROPOSAL_ATTEMPTS proposals (each of PROPOSAL_TRIES chords) before it
#: falls back to a random posture (which on the bundled and generated
#: objects gave no valid grasp in 600 starts, README); and the first step
#: of a hill climb from a proposal.
#: The slide of fragile contacts (:meth:`_Problem.slide`): shift directions
#: probed around each normal, the steps tried (multiples of FRAGILE_SHIFT),
#: how many slides follow one another from one candidate, and the spread
#: (share of MAX_CONTACT_SPREAD) a slid contact aims for: the first step
#: within it, else the first within MAX_CONTACT_SPREAD. A slide that only
#: just passes leaves the fingertip a millimetre from the edge: on the
#: screwdriver and the box such grasps ranked high and failed in MuJoCo
#: (top 5 at seeds 0-2: 13/30 held, 19/30 with the margin, 24/30 without slides).
SLIDE_DIRECTIONS = 8
SLIDE_STEPS = (1.0, 1.75, 2.5)
SLIDES = 2
SLIDE_TARGET = 0.5
#: A power preshape's closing wraps: the joints beyond a phalanx that
#: touches close on, in up to this many further stages
#: (:func:`handplanner.closing.close_fingers`).
WRAP_STAGES = 2
#: Walks (:meth:`_Problem.walk`): one fingertip of a valid grasp moved over
#: the surface to a robust spot WALK_STEP [m] away (least and largest
#: distance between the sphere centres) whose normal is within WALK_TURN of
#: the contact's; of WALK_CHOICES random such spots, the one of best
#: predicted QM_BF with the other contacts held. The spots
#: (:meth:`_Problem._robust_spots`): WALK_SAMPLES surface samples where a
#: fingertip sphere touches the surface there alone and its normal turns by
#: at most MAX_CONTACT_SPREAD under a FRAGILE_SHIFT error; the spots within
#: SLIDE_TARGET of that are tried first, as a slide's are.
WALK_SAMPLES = 4096
WALK_STEP = (0.008, 0.03)
WALK_CHOICES = 32
WALK_TURN = math.radians(90.0)
ARMS = ("proposal", "random", "walk")
PROPOSAL_PRIOR = 4.0
PROPOSAL_ATTEMPTS = 3
PROPOSAL_STEP = 0.3
#: Measures plan() can search and rank by.
MEASURES = ("qm_bf", "inscribed_ball", "epsilon_l1")
#: plan(simulate=True) replays this many times n distinct grasps, and the
#: next as many while fewer than n of those replayed hold, up to
#: SIMULATE_ROUNDS pools (on the lightest generated objects the best by
#: QM_BF held least often: README).
SIMULATE_POOL = 3
SIMULATE_ROUNDS = 3
#: Default search preshapes: four fingertips against the thumb. A
#: two-finger pinch of point contacts can never be force closure (it cannot
#: resist torque about the line through its contacts); adding "open" (the
#: fingers stretched, side by side) gives more distinct grasps on small
#: objects, but fewer of them hold in MuJoCo (README).
DEFAULT_PRESHAPES = ("precision4", "precision")
#: The preshape of rank r (0: the first) joins the search's bandit after r *
#: PRESHAPE_JOIN candidates: the first alone finds most objects' grasps
#: (median first valid 6 candidates on the generated set, 90th percentile
#: 39); searched from the start, a second preshape costs valid grasps per
#: candidate on the objects the first suits (README). Before that, the
#: search is the first preshape's alone, candidate for candidate.
PRESHAPE_JOIN = 200


@dataclass
class Candidate:
    """One evaluated posture."""

    x: np.ndarray  # posture vector
    preshape: str
    score: float
    valid: bool
    reason: str
    grasp: Grasp | None = None
    closure: object | None = None  # a fragile candidate's Closure (for :meth:`_Problem.slide`)
    pose: pin.SE3 | None = None  # ... and its hand pose


class PlanResult(list):
    """The ranked grasps (a list, best first) with the search's diagnostics.

    Attributes:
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
            grasp found moved over the surface, :meth:`_Problem.walk`),
            [starts, valid grasps among them].
        preshape_starts: the same per preshape searched.
        slides: [candidates from slides (:meth:`_Problem.slide`: a
            fragile candidate's fingertips moved off its edges), valid
            grasps among them].
        message: why the list is empty, when it is.
        simulation_time: with ``simulate``: seconds spent replaying
            grasps in MuJoCo (after the search's clock), else 0.
        simulated: with ``simulate``: how many grasps were replayed.
    """

    def __init__(self) -> None:
        super().__init__()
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


class _Problem:
    """Everything the search needs about one hand and one object."""

    def __init__(self, obj, hand: Hand, mu: float, preshapes: list[str], measure: str = "qm_bf", tws=None):
        self.obj = obj
        self.hand = hand
        self.mu = mu
        self.ows = ObjectWrenchSpace.from_mesh(obj, mu=0.5, mass=obj.mass)
        # the task wrench space that ranks the grasps (None: the measure's own)
        self.tws = None if tws is None else parse_tws(tws, obj, self.ows)
        self.measure = "qm" if self.tws is not None else measure
        if self.tws is not None:
            self.ranking = dict(self.tws.description)
        elif measure == "qm_bf":
            self.ranking = dict(tws_from_ows(self.ows).description)
        else:
            self.ranking = {"kind": measure}
        self.distance = hand.object_distance(obj)
        self.geom_finger, self.geom_tip, self.geom_tip_side = finger_geometries(hand)
        self.preshapes = {n: hand.preshape(n) for n in preshapes}
        self.abduction = [f.abduction for f in hand.fingers]
        self.axes = np.asarray(obj.principal_axes, float)
        self.extents = np.asarray(obj.extents, float)
        self.com = np.asarray(obj.center_of_mass, float)
        vertices = np.asarray(obj.mesh.vertices, float)
        self._bound_centre = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
        self._bound_radius = float(np.max(np.linalg.norm(vertices - self._bound_centre, axis=1)))
        self.centres = {n: self._centre_table(n) for n in self.preshapes}
        self.disturbances = disturbance_wrenches(float(obj.mass), FORCE_MARGIN)
        if self.tws is not None and task_has_magnitudes(self.tws):
            # ... and the task: the grasp exerts each of its wrenches t at the
            # stated magnitude, i.e. balances the disturbance -t (not for the
            # scale-free spaces, a ball and the OWS, whose QM is relative)
            self.disturbances = np.vstack([self.disturbances, -task_vertices(self.tws.moved(self.com))])
        self.disturbance = float(np.linalg.norm(self.disturbances[0, :3]))  # N, each of the 6
        self.stiffness = np.array([hand.joint_stiffness[j] for j in hand.joint_names])
        self.tau_max = np.array([hand.torque_limits[j] for j in hand.joint_names])
        self.f_min = max(MIN_NORMAL_FORCE, MIN_NORMAL_SHARE * hand.squeeze_force)
        # the thumb's joints, and the links with geometry it carries (its link contacts' labels)
        k = self.thumb_index = next((k for k, f in enumerate(hand.fingers) if f.name == hand.thumb), None)
        self.thumb_joints = hand.fingers[k].joints if k is not None else ()
        self.thumb_links = {hand.geometry_links[i] for i in np.flatnonzero(self.geom_finger == k)} if k is not None else set()
        self.q_index = np.array([hand.joint_index(j) for j in hand.joint_names])
        self.chords = None  # contact-first proposals: prepare_proposals()
        self.spots = None  # walks' robust fingertip spots: prepare_proposals()
        self._prepare_bodies()

    # posture vector: [d (3), roll, x offset (3), depth, aperture, abduction offsets (n_fingers),
    #                  start offsets (one per joint, hand.joint_names)]
    def random_posture(self, rng: np.random.Generator, directions: np.ndarray, name: str) -> np.ndarray:
        d = directions[rng.integers(len(directions))] + 0.15 * rng.normal(size=3)
        d /= np.linalg.norm(d)
        roll = rng.uniform(-math.pi, math.pi)
        offset = rng.normal(size=3) * 0.1 * self.extents
        depth = rng.uniform(*DEPTH_RANGE) * float(np.max(self.extents))
        aperture = self.centres[name][2] + 0.15 * rng.normal()
        abd = rng.normal(size=len(self.hand.fingers)) * 0.15
        return np.concatenate([d, [roll], offset, [depth, aperture], abd, np.zeros(len(self.hand.joint_names))])

    def _prepare_bodies(self) -> None:
        """The spheres (:func:`handplanner.closing.link_spheres`) of every
        link that must stay off the object (all but the fingertips and the
        links carrying them), for :meth:`_body_gaps` (the proposals and the
        slides)."""
        gm = self.hand.collision_model
        self._gdata = pin.GeometryData(gm)
        body = self._body = [i for i in range(len(gm.geometryObjects)) if not self.geom_tip[i]
                             and not self.geom_tip_side[i]]
        self._spheres = {i: link_spheres(gm.geometryObjects[i]) for i in body}
        # (a hand whose only geometry is its fingertips has none)
        self._radii = np.concatenate([np.zeros(0)] + [self._spheres[i][1] for i in body])
        # each body geometry's rows among the spheres, and every sphere's
        # centre in its geometry's frame
        ends = np.cumsum([len(self._spheres[i][1]) for i in body])
        self._sphere_rows = {i: slice(e - len(self._spheres[i][1]), e) for i, e in zip(body, ends)}
        self._sphere_local = np.vstack([np.zeros((0, 3))] + [self._spheres[i][0] for i in body])

    def warm_up(self) -> None:
        """Run every compiled kernel of a search once, so that numba compiles
        (or loads from its cache) before the time budget's clock starts: the
        closing of one posture per preshape, drawn from a generator of its
        own (the search's random sequence is untouched), and every quality
        on a fixed force-closure grasp (four contacts in a tetrahedron about
        the centre of mass)."""
        rng = np.random.default_rng(0)
        directions = np.vstack([self.axes.T, -self.axes.T])
        for name in self.preshapes:
            self.evaluate(name, self.random_posture(rng, directions, name))
        v = np.array([[1.0, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]) / math.sqrt(3.0)
        r = 0.25 * float(np.min(self.extents))
        c = Contacts(self.com + r * v, v, 0.5)
        qm_bf(c, self.ows, tol=1e-4)
        if self.tws is not None:
            qm(c, self.tws, tol=1e-4)
        inscribed_ball(c, self.ows.reference, torque_scale=self.obj.longest_axis)
        epsilon_l1(c, self.ows.reference)

    def prepare_proposals(self, seed: int) -> None:
        """The object's antipodal chords (:func:`handplanner.proposals.antipodal_chords`)
        and, per preshape, the tables that turn a chord into a hand pose:
        the thumb's and every finger's tip along the closing motion, and
        the spheres (:func:`handplanner.closing.link_spheres`) of every
        link that must stay off the object (all but the fingertips and the
        links carrying them) at each step."""
        hand = self.hand
        self.chords = None
        r = max(f.tip_radius for f in hand.fingers)
        self.spots = self._robust_spots(r, seed)
        if self.thumb_index is None:
            return
        self.tables = {}
        widest = {}  # per preshape: the widest thumb-partner span, open
        for name, ps in self.preshapes.items():
            if ps.kind == "power":  # a power grasp wraps its links around the object: no tip targets
                continue
            moving = [k for k, f in enumerate(hand.fingers) if any(ps.closing[j] for j in f.joints)]
            partners = [k for k in moving if k != self.thumb_index]
            if self.thumb_index not in moving or not partners:
                continue
            ts = np.linspace(0.0, closing_range(hand, ps), 41)
            tips = np.array([hand.fingertip_positions(ps.q_at(float(t))) for t in ts])
            points = [self._body_centres(ps.q_at(float(t)), pin.SE3.Identity()) for t in ts]
            self.tables[name] = (ts, tips, np.array(points), partners)
            widest[name] = float(np.max(np.linalg.norm(tips[0, partners] - tips[0, self.thumb_index], axis=1)))
        if not self.tables:
            return
        # the inverse kinematics' compiled step (numba compiles it on its
        # first use in a process): one short reach of the thumb, aimed
        thumb = hand.fingers[self.thumb_index]
        q = next(iter(self.preshapes.values())).q()
        tip = hand.fingertip_positions(q)[self.thumb_index]
        reach(hand, {thumb.name: tip + 0.005}, q, pin.SE3.Identity(), list(thumb.joints),
              aims={thumb.name: np.array([1.0, 0.0, 0.0])}, iterations=2)
        cone = min(PROPOSAL_CONE, 0.75 * math.atan(self.mu))
        self.chords = antipodal_chords(self.obj, PROPOSAL_SAMPLES, width_range=(0.005, max(widest.values()) - 2 * r),
                                       cone=cone, tip_radius=r, shift=FRAGILE_SHIFT,
                                       max_spread=MAX_CONTACT_SPREAD, seed=seed)
        # each preshape's chords: those its thumb and partners span (the
        # chords of a narrower width range are the same, in the same order)
        self.chord_rows = {name: np.flatnonzero(self.chords.width <= w - 2 * r) for name, w in widest.items()}

    def propose(self, rng: np.random.Generator, name: str) -> np.ndarray | None:
        """A posture from a contact-first proposal, or None (no chords, or
        no proposal reached in PROPOSAL_TRIES chords).

        1. Contacts: a random chord (thumb contact p_1, opposite contact
           p_2), a partner finger (random among the preshape's closing
           fingers) for p_2, and the closing step t* at which thumb and
           partner tip centres are as far apart as c_1 = p_1 + r n_1 and
           c_2 = p_2 + r n_2 (the spheres touching there; the closest
           approach when the chord is narrower). The hand is turned so
           that the thumb-to-partner segment at t* lies along the chord,
           and rolled about it (PROPOSAL_ROLLS angles). The partner's
           neighbours predict their contacts where their tips project onto
           the surface along the chord (within PROPOSAL_REACH, facing the
           thumb). Of the angles whose links overlap the object by at most
           PROPOSAL_OVERLAP tip radii (link spheres,
           :func:`handplanner.closing.link_spheres`; the overlap is left
           to step 3), the one with the most neighbour contacts is taken,
           then the one with the most clearance: on a small object the
           fingers' row must lie along it, or only thumb and partner touch.
        2. Choice: of the first PROPOSAL_CHOICES predicted contact sets
           that are force closure, the one of best QM_BF; sets of two
           predicted contacts (no neighbour found) come after those (two
           point contacts cannot resist a torque about the line through
           them; the closing may find a third).
        3. Reach: :func:`handplanner.reach.reach` moves the hand pose and
           the fingers' joints until the thumb's and partner's tips are at
           c_1 and c_2 and the neighbours' at their predicted contacts, the
           last links aimed into the surface (PROPOSAL_AIM); when that
           fails, thumb and partner alone, the neighbours curling as the
           partner does. A link (but the fingertips) on the object is
           pushed off by further reaches with link goals
           (:meth:`_link_goals`, up to PROPOSAL_PUSHES, the aims dropped:
           the tips stay on their targets). The configuration must be free
           of self-collision, its links (but the fingertips) clear of the
           object, and the
           contacts it predicts force closure with QM_BF >=
           PROPOSAL_MIN_QUALITY: thumb and partner, and every other finger
           where its tip sphere, swept along the closing, first touches
           (:meth:`_closing_contacts`, with the normals the closing will
           give them). The fingers start up to
           PROPOSAL_OPENING of joint travel short of it (less when the
           opened start would touch the object) and close onto the object
           as any candidate does (contacts are where the closing finds
           them)."""
        chords = self.chords
        if chords is None or name not in self.tables or len(self.chord_rows[name]) == 0:
            return None
        hand = self.hand
        ts, tips, points, partners = self.tables[name]
        th = self.thumb_index
        fingers = hand.fingers
        choices = []
        for _ in range(PROPOSAL_TRIES):
            c = self._contact_set(rng, name, chords, ts, tips, points, partners)
            if c is None:
                continue
            if len(c["points"]) < 3:  # no neighbour contact predicted: the closing may still find one
                choices.append((0.0, len(choices), c))
                continue
            quality = qm_bf(Contacts(c["points"], c["normals"], self.mu), self.ows, tol=1e-2)
            if quality.force_closure and quality.lower >= MIN_QUALITY:
                choices.append((quality.lower, len(choices), c))
                if sum(v[0] > 0 for v in choices) >= PROPOSAL_CHOICES:
                    break
        for _, _, c in sorted(choices, key=lambda v: (-v[0], v[1])):
            k, q0, T0 = c["partner"], c["q0"], c["pose"]
            targets = {fingers[th].name: c["c1"], fingers[k].name: c["c2"]}
            # the abductions stay: moving them splays fingers into their neighbours
            free = list(fingers[th].joints) + [j for j in fingers[k].joints if j not in self.abduction]
            aims = {fingers[th].name: self._aim(q0, T0, fingers[th].name, c["normals"][0]),
                    fingers[k].name: self._aim(q0, T0, fingers[k].name, c["normals"][1])}
            sol, placed = None, []
            if c["neighbours"]:
                # the neighbours' predicted contacts are targets too
                more, more_free, more_aims = dict(targets), list(free), dict(aims)
                for m, p_m, n_m in zip(c["neighbours"], c["points"][2:], c["normals"][2:]):
                    more[fingers[m].name] = p_m + fingers[m].tip_radius * n_m
                    more_free += [j for j in fingers[m].joints if j not in self.abduction]
                    more_aims[fingers[m].name] = self._aim(q0, T0, fingers[m].name, n_m)
                sol = reach(hand, more, q0, T0, more_free, aims=more_aims)
                placed = list(c["neighbours"])
                task = (more, more_free, more_aims)
                if sol.residual > PROPOSAL_TOLERANCE:
                    sol, placed = None, []
            if sol is None:
                sol = reach(hand, targets, q0, T0, free, aims=aims)
                task = (targets, free, aims)
            if sol.residual > PROPOSAL_TOLERANCE:
                continue
            kj = [j for j in fingers[k].joints if j not in self.abduction]
            unplaced = [m for m in partners if m != k and m not in placed]

            def curl(q: np.ndarray) -> np.ndarray:
                """The neighbours not placed curl as the partner does."""
                for m in unplaced:
                    mj = [j for j in fingers[m].joints if j not in self.abduction]
                    for a_j, b_j in zip(kj, mj):
                        ia, ib = hand.joint_index(a_j), hand.joint_index(b_j)
                        q[ib] = min(max(q0[ib] + q[ia] - q0[ia], hand.lower_q[ib]), hand.upper_q[ib])
                return q

            q = curl(sol.q)
            if hand.self_collision(q):
                continue
            T = sol.transform_hand_to_object
            centres, gaps = self._body_gaps(q, T)
            for _ in range(PROPOSAL_PUSHES):
                if np.min(gaps, initial=np.inf) > PRECISION_CLEARANCE:
                    break
                # a link (not a fingertip) on the object: reach again from
                # here, the links pushed off it (PROPOSAL_LINK_MARGIN)
                sol = reach(hand, task[0], q, T, task[1], link_goals=self._link_goals(centres, gaps))
                if sol.residual > PROPOSAL_TOLERANCE:
                    break
                q, T = curl(sol.q), sol.transform_hand_to_object
                centres, gaps = self._body_gaps(q, T)
            if sol.residual > PROPOSAL_TOLERANCE or hand.self_collision(q) or np.min(gaps, initial=np.inf) <= PRECISION_CLEARANCE:
                continue
            # the contacts this configuration predicts: thumb and partner at
            # their targets, and every other closing finger where its tip
            # sphere, swept along the closing, first touches (_closing_contacts);
            # they must be force closure
            pts, nrm = self._closing_contacts(name, q, sol.transform_hand_to_object, [m for m in partners if m != k])
            pts = np.vstack([c["points"][:2], pts])
            nrm = np.vstack([c["normals"][:2], nrm])
            if len(pts) < 3 and len(partners) > 1:
                continue
            predicted = qm_bf(Contacts(pts, nrm, self.mu), self.ows, tol=1e-2)
            if not predicted.force_closure or predicted.lower < PROPOSAL_MIN_QUALITY:
                continue
            x = self._start(name, sol.transform_hand_to_object, q)
            if x is not None:
                return x
        return None

    def _start(self, name: str, T: pin.SE3, q: np.ndarray) -> np.ndarray | None:
        """The posture whose fingers close onto configuration q at pose T:
        open by PROPOSAL_OPENING, less where opening brings a link onto the
        object (a thumb inside a bowl un-curls into its wall) or into
        another finger; None when no opening of PROPOSAL_OPENING_SHARES is
        clear."""
        for share in PROPOSAL_OPENING_SHARES:
            x = self._posture_of(name, T, q, share * PROPOSAL_OPENING)
            start = self.preshape_for(name, x).q()
            if not self.hand.self_collision(start) and np.min(self.distance.compute(start, T, max_distance=0.005)) > 0.0:
                return x
        return None

    def slide(self, c: Candidate) -> np.ndarray | None:
        """A posture whose fragile fingertip contacts are slid off the edge,
        or None: the local refinement of a candidate rejected as fragile
        (force closure, but a fingertip on an edge, vertex or rim).

        The fragile contacts (spread > MAX_CONTACT_SPREAD under a
        FRAGILE_SHIFT error) move away from where their normals turn, to the
        first spot of SLIDE_STEPS within SLIDE_TARGET of the limit, else the
        first that passes (:func:`handplanner.closing.slide_off_edges`); the other touching
        fingertips keep their sphere centres as targets.
        :func:`handplanner.reach.reach` moves the pose and the touching
        fingers' joints (not the abductions) there, the moved fingers' last
        links aimed into the surface (PROPOSAL_AIM); the links must stay
        clear and free of self-collision, and the fingers start open
        (:meth:`_start`) and close as any candidate does: the contacts are
        where that closing finds them."""
        closure, T = c.closure, c.pose
        if closure is None or closure.contacts is None:
            return None
        hand, obj = self.hand, self.obj
        names = [f.name for f in hand.fingers]
        con = closure.contacts
        rows = [i for i, lab in enumerate(con.labels) if lab in names and lab not in closure.tip_links]
        if len(rows) != len(con.labels):  # a link's contact: not a fingertip sphere to slide
            return None
        ks = [names.index(con.labels[i]) for i in rows]
        centres = hand.fingertip_positions(closure.q, T)[ks]
        moved, normals, ok = slide_off_edges(obj, centres, con.normals[rows],
                                             [hand.fingers[k].tip_radius for k in ks], FRAGILE_SHIFT,
                                             MAX_CONTACT_SPREAD, SLIDE_DIRECTIONS, SLIDE_STEPS,
                                             target_spread=SLIDE_TARGET * MAX_CONTACT_SPREAD)
        if not ok.all():
            return None
        targets = {hand.fingers[k].name: moved[j] for j, k in enumerate(ks)}
        aims = {hand.fingers[k].name: self._aim(closure.q, T, hand.fingers[k].name, normals[j])
                for j, k in enumerate(ks) if np.linalg.norm(moved[j] - centres[j]) > 1e-9}
        return self._reach_start(c.preshape, targets, closure.q, T, ks, aims)

    def _robust_spots(self, r: float, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Where a fingertip sphere of radius r can rest robustly: WALK_SAMPLES
        surface points p (outward normal n) whose sphere centre c = p + r n
        is r from the surface (the sphere touches there and nowhere closer:
        not in a concave corner) and whose contact normal turns by at most
        MAX_CONTACT_SPREAD under a FRAGILE_SHIFT error
        (:func:`handplanner.closing.contact_spread`). Returns the centres,
        points and normals, (k, 3) each, object frame, and the spreads
        (k,) [rad]."""
        p, n = self.obj.sample_surface(WALK_SAMPLES, seed=np.random.default_rng(seed))
        c = p + r * n
        _, _, sd = self.obj.closest_points(c)
        keep = sd >= r - 1e-4
        c, p, n = c[keep], p[keep], n[keep]
        spread = contact_spread(self.obj, c, n, FRAGILE_SHIFT)
        keep = spread <= MAX_CONTACT_SPREAD
        return c[keep], p[keep], n[keep], spread[keep]

    def walk(self, g: Grasp, rng: np.random.Generator) -> np.ndarray | None:
        """A posture one fingertip step away from valid grasp g, or None: the
        local refinement that moves fingertips over the surface toward
        higher QM_BF (a posture perturbation of a small object's grasp
        loses its contacts).

        One of g's fingertip contacts (at random) moves to a robust spot
        (:meth:`_robust_spots`) WALK_STEP away, facing within WALK_TURN of
        its normal, clear of the other fingertips: of WALK_CHOICES random
        such spots, the one whose contact set (the others held) has the best
        predicted QM_BF, which must be force closure with QM_BF >=
        MIN_QUALITY; the spots whose spread is within SLIDE_TARGET of
        MAX_CONTACT_SPREAD first, the others when none of those serves (a
        spot that only just passes leaves the fingertip by an edge).
        :func:`handplanner.reach.reach` moves the pose and the touching
        fingers' joints (not the abductions) so that the other tips stay
        and the moved one reaches the spot, its last link aimed into the
        surface; the links must stay clear and free of self-collision, and
        the fingers start open (:meth:`_start`) and close as any candidate
        does."""
        if self.spots is None or not len(self.spots[0]):
            return None
        hand = self.hand
        names = [f.name for f in hand.fingers]
        con = g.contacts
        if any(lab not in names for lab in con.labels):  # a link's contact: no sphere to move
            return None
        ks = [names.index(lab) for lab in con.labels]
        q = hand.configuration(g.joint_values)
        T = g.transform_hand_to_object
        centres = hand.fingertip_positions(q, T)[ks]
        j = int(rng.integers(len(ks)))
        C, P, N, S = self.spots
        r = hand.fingers[ks[j]].tip_radius
        dist = np.linalg.norm(C - centres[j], axis=1)
        ok = (dist >= WALK_STEP[0]) & (dist <= WALK_STEP[1]) & (N @ con.normals[j] >= math.cos(WALK_TURN))
        others = np.delete(centres, j, axis=0)
        if len(others):
            gap = np.min(np.linalg.norm(C[:, None] - others[None], axis=2), axis=1)
            ok &= gap >= 2 * r + 1e-3
        # the smooth spots first, then the others
        best = None
        for smooth in (S <= SLIDE_TARGET * MAX_CONTACT_SPREAD, S > SLIDE_TARGET * MAX_CONTACT_SPREAD):
            rows = np.flatnonzero(ok & smooth)
            if not len(rows):
                continue
            rows = rng.choice(rows, min(WALK_CHOICES, len(rows)), replace=False)
            best_q = MIN_QUALITY
            for i in rows:
                pts, nrm = con.positions.copy(), con.normals.copy()
                pts[j], nrm[j] = P[i], N[i]
                predicted = qm_bf(Contacts(pts, nrm, self.mu), self.ows, tol=1e-2)
                if predicted.force_closure and predicted.lower >= best_q:
                    best, best_q = int(i), predicted.lower
            if best is not None:
                break
        if best is None:
            return None
        targets = {names[k]: centres[m] for m, k in enumerate(ks)}
        targets[names[ks[j]]] = C[best]
        aims = {names[ks[j]]: self._aim(q, T, names[ks[j]], N[best])}
        return self._reach_start(g.preshape, targets, q, T, ks, aims)

    def _reach_start(self, preshape: str, targets: dict, q: np.ndarray, T: pin.SE3, ks: list[int],
                     aims: dict) -> np.ndarray | None:
        """The start of a slide or a walk: :func:`handplanner.reach.reach`
        from configuration q at pose T moves the pose and the joints of
        fingers ks (not the abductions) so that their tip centres reach
        ``targets`` (object frame [m]) with ``aims``; None when it misses by
        more than PROPOSAL_TOLERANCE, collides with itself or brings a link
        within PRECISION_CLEARANCE of the object."""
        hand = self.hand
        free = [jn for k in ks for jn in hand.fingers[k].joints if jn not in self.abduction]
        sol = reach(hand, targets, q, T, free, aims=aims)
        if sol.residual > PROPOSAL_TOLERANCE or hand.self_collision(sol.q):
            return None
        _, gaps = self._body_gaps(sol.q, sol.transform_hand_to_object)
        if np.min(gaps, initial=np.inf) <= PRECISION_CLEARANCE:
            return None
        return self._start(preshape, sol.transform_hand_to_object, sol.q)

    def _contact_set(self, rng, name, chords, ts, tips, points, partners) -> dict | None:
        """Step 1 of :meth:`propose` for one random chord: the predicted
        contacts (thumb, partner, neighbours), the partner, the nominal
        configuration at t* and the rolled hand pose; None when the hand
        does not fit (no roll angle clear of the object, no neighbour
        contact)."""
        hand = self.hand
        th = self.thumb_index
        rows = self.chord_rows[name]
        i = int(rows[rng.integers(len(rows))])
        k = partners[int(rng.integers(len(partners)))]
        r = hand.fingers[th].tip_radius
        c1 = chords.start[i] + r * chords.start_normals[i]
        c2 = chords.end[i] + hand.fingers[k].tip_radius * chords.end_normals[i]
        w = float(np.linalg.norm(c2 - c1))
        dist = np.linalg.norm(tips[:, k] - tips[:, th], axis=1)
        m = int(np.argmin(dist))  # the fingers meet (or pass) there
        wide = np.flatnonzero(dist[:m + 1] >= w)
        if len(wide) == 0:  # wider than this partner opens
            return None
        s = m if w <= dist[m] else int(wide[-1])
        o_h = tips[s, k] - tips[s, th]
        if np.linalg.norm(o_h) < 1e-9 or w < 1e-9:
            return None
        a = (c2 - c1) / w
        R0 = _rotation_between(o_h / np.linalg.norm(o_h), a)
        mid_h = 0.5 * (tips[s, k] + tips[s, th])
        phi0 = rng.uniform(0.0, 2.0 * math.pi)
        rotations = [pin.exp3(phi * a) @ R0 for phi in phi0 + 2.0 * math.pi * np.arange(PROPOSAL_ROLLS) / PROPOSAL_ROLLS]
        shifts = [0.5 * (c1 + c2) - R @ mid_h for R in rotations]
        gaps = self._sphere_gaps(np.vstack([points[s] @ R.T + p for R, p in zip(rotations, shifts)]),
                                 np.tile(self._radii, PROPOSAL_ROLLS))
        clearance = np.min(gaps.reshape(PROPOSAL_ROLLS, -1), axis=1, initial=np.inf)
        fits = clearance > -PROPOSAL_OVERLAP * r  # (the inverse kinematics moves the links: checked after it)
        if not fits.any():
            return None
        # the neighbours' predicted contacts at every roll: each neighbour's
        # tip moved as the partner's is onto c2, projected onto the surface
        # along the chord (within PROPOSAL_REACH, facing the thumb)
        others = [m for m in partners if m != k]
        if others:
            nominal = np.array([R @ (tips[s, others] - tips[s, k]).T for R in rotations]).transpose(0, 2, 1) + c2
            hit, dist_m, h, nh = self.obj.ray_cast((nominal + PROPOSAL_REACH * a).reshape(-1, 3), -a)
            ok = (hit & (dist_m < 2 * PROPOSAL_REACH) & (np.nan_to_num(nh @ a) > PROPOSAL_NEIGHBOUR_COSINE))
            ok = ok.reshape(PROPOSAL_ROLLS, len(others))
        else:
            ok = np.zeros((PROPOSAL_ROLLS, 0), bool)
        # the roll: the most neighbour contacts (a small object's fingers
        # must lie along it), then the most clearance
        best = max(np.flatnonzero(fits), key=lambda b: (int(ok[b].sum()), clearance[b]))
        pose = pin.SE3(rotations[best], shifts[best])
        pts, nrm = [chords.start[i], chords.end[i]], [chords.start_normals[i], chords.end_normals[i]]
        neighbours = []
        for j, m in enumerate(others):
            if ok[best, j]:
                pts.append(h[best * len(others) + j])
                nrm.append(nh[best * len(others) + j])
                neighbours.append(m)
        return {"points": np.array(pts), "normals": np.array(nrm), "partner": k, "neighbours": neighbours,
                "c1": c1, "c2": c2, "q0": self.preshapes[name].q_at(float(ts[s])), "pose": pose}

    def _closing_contacts(self, name: str, q: np.ndarray, T: pin.SE3, fingers: list[int]
                          ) -> tuple[np.ndarray, np.ndarray]:
        """Predicted contacts (points, outward normals; object frame) of
        ``fingers`` closing from q at pose T: each tip sphere is swept along
        the preshape's closing motion, PREDICT_STEPS steps up to
        PREDICT_TRAVEL [rad] of joint travel, the first step where it
        touches (signed distance of the centre <= the tip radius) refined by
        PREDICT_BISECTIONS bisections, and its contact is the surface point
        closest to the sphere's centre there. A finger that does
        not touch within that travel predicts no contact. (Only the tips
        are swept: the closing itself, with every link, decides.)"""
        if not fingers:
            return np.zeros((0, 3)), np.zeros((0, 3))
        hand, ps = self.hand, self.preshapes[name]
        direction = np.zeros(len(q))
        for m in fingers:
            for j in hand.fingers[m].joints:
                if ps.closing.get(j, 0):
                    direction[hand.joint_index(j)] = ps.closing[j]
        steps = np.linspace(0.0, PREDICT_TRAVEL, PREDICT_STEPS + 1)
        centres = np.array([hand.fingertip_positions(np.clip(q + t * direction, hand.lower_q, hand.upper_q), T)[fingers]
                            for t in steps])  # (steps, fingers, 3)
        flat = centres.reshape(-1, 3)
        h, nh, sd = self.obj.closest_points(flat)
        radius = np.array([hand.fingers[m].tip_radius for m in fingers])
        touch = (sd.reshape(len(steps), len(fingers)) <= radius)
        hit = np.flatnonzero(touch.any(axis=0))  # the fingers that touch, each at its first touching step
        first = np.argmax(touch[:, hit], axis=0)
        rows = first * len(fingers) + hit
        h, nh, sd, c = h[rows], nh[rows], sd[rows], flat[rows]
        # where the sphere first touches: bisection between the last free
        # step and the first touching one (a step is up to a centimetre of
        # fingertip travel; the surface point closest to a sphere that far
        # inside is not where it touches)
        bracket = np.flatnonzero(first > 0)
        if len(bracket):
            lo, hi = steps[first[bracket] - 1], steps[first[bracket]]
            which = [fingers[i] for i in hit[bracket]]
            # each finger's rows of q that its closing moves (a finger's tip
            # depends on its own joints only: all fingers bisect at once)
            moved = [[hand.joint_index(j) for j in hand.fingers[m].joints if ps.closing.get(j, 0)] for m in which]
            for _ in range(PREDICT_BISECTIONS):
                mid = 0.5 * (lo + hi)
                qt = np.array(q, float)
                for rows_m, t in zip(moved, mid):
                    qt[rows_m] += t * direction[rows_m]
                ct = hand.fingertip_positions(np.clip(qt, hand.lower_q, hand.upper_q), T)[which]
                ht, nht, sdt = self.obj.closest_points(ct)
                inside = sdt <= radius[hit[bracket]]
                hi, lo = np.where(inside, mid, hi), np.where(inside, lo, mid)
                done = bracket[inside]
                h[done], nh[done], sd[done], c[done] = ht[inside], nht[inside], sdt[inside], ct[inside]
        # the normal the closing will give the contact: from the closest
        # point toward the sphere's centre (an edge's is the sphere's, not
        # a face's: contact_normals)
        return h.reshape(-1, 3), contact_normals(c, h, sd, nh).reshape(-1, 3)

    def _aim(self, q: np.ndarray, T: pin.SE3, finger: str, normal: np.ndarray) -> np.ndarray:
        """Where finger's last link should point (object frame) to touch a
        surface of outward ``normal`` in front of its sphere's equator: its
        current direction turned to PROPOSAL_AIM from -normal (a link
        parallel to the surface grazes it with its side)."""
        u = last_link_direction(self.hand, q, T, finger)
        inward = -np.asarray(normal, float)
        t = u - (u @ inward) * inward
        if np.linalg.norm(t) < 1e-6:
            return u
        t /= np.linalg.norm(t)
        return math.cos(PROPOSAL_AIM) * inward + math.sin(PROPOSAL_AIM) * t

    def _body_centres(self, q: np.ndarray, T: pin.SE3) -> np.ndarray:
        """(m, 3) centres (frame of T: the object's, or the hand's for the
        identity) of the spheres of the links that must stay off the object
        (all but the fingertips and their links) at q; (0, 3) for a hand
        that has none."""
        hand = self.hand
        pin.updateGeometryPlacements(hand.model, hand.data, hand.collision_model, self._gdata, q)
        return np.vstack([np.zeros((0, 3))] + [self._spheres[i][0] @ M.rotation.T + M.translation
                                               for i, M in ((i, T * self._gdata.oMg[i]) for i in self._body)])

    def _body_gaps(self, q: np.ndarray, T: pin.SE3) -> tuple[np.ndarray, np.ndarray]:
        """Centres (object frame, :meth:`_body_centres`) and gaps [m]
        (:meth:`_sphere_gaps`) of the link spheres at q, pose T; their least
        gap is the links' clearance."""
        centres = self._body_centres(q, T)
        return centres, self._sphere_gaps(centres, self._radii)

    def _link_goals(self, centres: np.ndarray, gaps: np.ndarray) -> list[tuple[str, np.ndarray, np.ndarray]]:
        """Link goals (:func:`handplanner.reach.reach`) from the body spheres'
        centres and gaps (:meth:`_body_gaps`) that push every link nearer
        than PROPOSAL_LINK_MARGIN to the object away: its sphere of least
        gap, moved along the outward normal at its closest surface point to
        a gap of PROPOSAL_LINK_MARGIN."""
        hand = self.hand
        gm = hand.collision_model
        near = []  # (geometry, its sphere of least gap) below the margin
        for i in self._body:
            rows = self._sphere_rows[i]
            j = rows.start + int(np.argmin(gaps[rows]))
            if gaps[j] < PROPOSAL_LINK_MARGIN:
                near.append((i, j))
        if not near:
            return []
        js = [j for _, j in near]
        _, normals, _ = self.obj.closest_points(centres[js])
        goals = []
        for (i, j), normal in zip(near, normals):
            go = gm.geometryObjects[i]
            goals.append((hand.model.names[go.parentJoint], go.placement.act(self._sphere_local[j]),
                          centres[j] + (PROPOSAL_LINK_MARGIN - gaps[j]) * normal))
        return goals

    def _sphere_gaps(self, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
        """Gaps [m] between spheres and the object (signed distance of the
        centre minus the radius; negative: overlap), exact where below
        SPHERE_GAP_EXACT; elsewhere a lower bound of the gap, |c - o| - R - r
        with the object's bounding sphere (o, R), itself at least
        SPHERE_GAP_EXACT (no threshold below that changes). Most of a hand's
        link spheres are far from a small object: the bound spares their
        mesh queries."""
        centres = np.asarray(centres, float)
        gaps = np.linalg.norm(centres - self._bound_centre, axis=1) - self._bound_radius - radii
        near = np.flatnonzero(gaps < SPHERE_GAP_EXACT)
        if len(near):
            gaps[near] = self.obj.signed_distance(centres[near]) - radii[near]
        return gaps

    def _posture_of(self, name: str, T: pin.SE3, q: np.ndarray, opening: float = PROPOSAL_OPENING) -> np.ndarray:
        """The posture vector of hand pose T whose fingers start ``opening``
        [rad] of joint travel short of configuration q along the closing motion."""
        hand, ps = self.hand, self.preshapes[name]
        d = T.rotation @ (self.hand.approach / np.linalg.norm(self.hand.approach))
        R0 = hand_pose(d, 0.0, np.zeros(3), self.hand.approach).rotation
        w = pin.log3(T.rotation @ R0.T)  # a rotation about d
        roll = float(w @ d)
        aperture = 0.0
        # pose(): T.p = com + offset - depth d - R centre(aperture)
        offset = T.translation + T.rotation @ self.centre(name, aperture) - self.com
        closing = np.array([ps.closing[j] for j in hand.joint_names], float)
        qj = q[self.q_index]
        lo, hi = hand.lower_q[self.q_index], hand.upper_q[self.q_index]
        # each finger opens by the same travel on all its closing joints (the
        # most its joint limits allow, up to `opening`), so that closing
        # brings it back to q exactly: a joint clipped at its limit would
        # arrive early and carry the finger past its contact
        room = np.where(closing > 0, qj - lo, np.where(closing < 0, hi - qj, np.inf))
        travel = np.full(len(qj), float(opening))
        for f in hand.fingers:
            idx = [hand.joint_names.index(j) for j in f.joints if j in hand.joint_names]
            travel[idx] = min(float(opening), float(np.min(room[idx])))
        start = np.clip(qj - travel * closing, lo, hi)
        dq = start - ps.q()[self.q_index]  # hand.joint_names order
        dq[np.abs(dq) < 1e-12] = 0.0
        if not np.any(dq):
            dq[0] = 1e-12  # marks the posture as a proposal's
        return np.concatenate([d, [roll], offset, [0.0, aperture], np.zeros(len(hand.fingers)), dq])

    def is_proposal(self, x: np.ndarray) -> bool:
        """Whether posture x came from :meth:`propose` (it carries start offsets)."""
        return bool(np.any(x[9 + len(self.hand.fingers):]))

    def perturb(self, x: np.ndarray, rng: np.random.Generator, step: float) -> np.ndarray:
        y = x.copy()
        y[:3] += step * 0.3 * rng.normal(size=3)
        y[:3] /= np.linalg.norm(y[:3])
        y[3] += step * 0.5 * rng.normal()
        y[4:7] += step * 0.1 * self.extents * rng.normal(size=3)
        y[7] += step * 0.1 * float(np.min(self.extents)) * rng.normal()
        y[8] += step * 0.08 * rng.normal()
        nf = len(self.hand.fingers)
        y[9:9 + nf] += step * 0.15 * rng.normal(size=nf)
        return y

    def preshape_for(self, name: str, x: np.ndarray) -> Preshape:
        """The preshape with the posture's abduction offsets, halved until its
        fingers clear each other (neighbouring fingers splayed into each other
        would only give self-collisions)."""
        ps = self.preshapes[name]
        hand = self.hand
        nf = len(hand.fingers)
        base = dict(ps.start)
        dq = x[9 + nf:]
        if np.any(dq):  # a proposal's own start (joint offsets from the preshape's)
            q = ps.q()
            q[self.q_index] += dq
            q = np.clip(q, hand.lower_q, hand.upper_q)
            base = {j: float(q[i]) for j, i in zip(hand.joint_names, self.q_index)}
        scale = 1.0
        for _ in range(5):
            start = dict(base)
            for k, j in enumerate(self.abduction):
                if j is not None:
                    v = float(start.get(j, 0.0)) + scale * float(x[9 + k])
                    start[j] = min(max(v, hand.lower[j]), hand.upper[j])
            shaped = Preshape(name=ps.name, start=start, closing=ps.closing, hand=hand)
            if not hand.self_collision(shaped.q()):
                return shaped
            scale *= 0.5
        return Preshape(name=ps.name, start=base, closing=ps.closing, hand=hand)

    def _centre_table(self, name: str) -> tuple[np.ndarray, np.ndarray, float]:
        """Mean of the moving fingertips (hand frame) along the closing motion,
        and the prior aperture: the fraction of the motion at which they first
        come within the object's half size (plus a tip radius) of their mean,
        i.e. where they would meet its surface."""
        hand, ps = self.hand, self.preshapes[name]
        moving = [i for i, f in enumerate(hand.fingers) if any(ps.closing[j] for j in f.joints)]
        half = 0.5 * float(np.median(self.extents)) + max(f.tip_radius for f in hand.fingers)
        ts = np.linspace(0.0, closing_range(hand, ps), 41)
        means = np.empty((len(ts), 3))
        prior = None
        for k, t in enumerate(ts):
            tips = hand.fingertip_positions(ps.q_at(float(t)))[moving]
            means[k] = tips.mean(axis=0)
            if prior is None and float(np.max(np.linalg.norm(tips - means[k], axis=1))) <= half:
                prior = k / (len(ts) - 1)
        return means, np.linspace(0.0, 1.0, len(ts)), 0.5 if prior is None else prior

    def centre(self, name: str, aperture: float) -> np.ndarray:
        """Hand-frame point put on the target: the fingertips' mean at
        ``aperture`` (0..1) of the closing motion."""
        means, grid, _ = self.centres[name]
        a = min(max(float(aperture), 0.0), 1.0)
        return np.array([np.interp(a, grid, means[:, i]) for i in range(3)])

    def pose(self, name: str, x: np.ndarray) -> pin.SE3:
        d = x[:3] / np.linalg.norm(x[:3])
        target = self.com + x[4:7] - x[7] * d
        T = hand_pose(d, float(x[3]), np.zeros(3), self.hand.approach)
        # the preshape's grasp centre lands on the target point
        return pin.SE3(T.rotation, target - T.rotation @ self.centre(name, x[8]))

    def evaluate(self, name: str, x: np.ndarray) -> Candidate:
        hand, obj = self.hand, self.obj
        ps = self.preshape_for(name, x)
        T = self.pose(name, x)
        # the open preshape must not touch the object anywhere (on a non-convex
        # mesh a negative distance is a witness of contact, not a depth)
        d0 = self.distance.compute(ps.q(), T, max_distance=0.005)
        if np.min(d0) <= 0.0:
            return Candidate(x, name, -10.0 + float(np.min(d0)), False, "preshape collides")
        power = self.preshapes[name].kind == "power"
        closure = close_fingers(hand, obj, ps, T, self.mu, distance=self.distance, use_links=power,
                                wrap=WRAP_STAGES if power else 0)
        if closure.link_contacts:
            # precision preshapes hold with fingertips only; power ones reject too-deep links
            return Candidate(x, name, -4.5 - 0.1 * len(closure.link_contacts), False, "phalanx or palm contact")
        if closure.contacts is None or len(closure.touching) < 2:
            # steer toward touching: minus the summed gaps
            return Candidate(x, name, -5.0 - sum(closure.gaps.values()), False, "fewer than two contacts")
        # every link but the contacts (the touching fingertip spheres, whose
        # depth the closing measured exactly, and a power grasp's link
        # contacts) stays off the object: in a precision grasp by
        # PRECISION_CLEARANCE (a distal link's side must not carry load)
        d = self.distance.compute(closure.q, T, max_distance=0.005)
        touching = {k for k, f in enumerate(hand.fingers) if f.name in closure.touching}
        in_contact = np.isin(self.geom_finger, list(touching)) & self.geom_tip
        # a fingertip touching with the link that carries its sphere: that link is a contact too
        in_contact |= np.isin(np.asarray(self.distance.geometry_links), list(closure.tip_links.values()))
        if power:  # links that are contacts were depth-checked by the closing
            in_contact |= np.isin(np.asarray(self.distance.geometry_links), list(closure.touching))
        free = ~in_contact
        clearance = 0.0 if power else PRECISION_CLEARANCE
        if np.any(d[free] <= clearance):
            what = "penetrates the object" if power else f"is within {PRECISION_CLEARANCE * 1e3:.1f} mm of the object"
            return Candidate(x, name, -4.0 + float(np.min(d[free])) - clearance, False, f"a link {what}")
        if hand.self_collision(closure.q):
            return Candidate(x, name, -4.0, False, "self-collision")
        q_bf = qm_bf(closure.contacts, self.ows, tol=1e-4)
        if not q_bf.force_closure:
            return Candidate(x, name, -3.0 + q_bf.value, False, "not force closure")
        if q_bf.lower < MIN_QUALITY:
            return Candidate(x, name, q_bf.lower - MIN_QUALITY, False, "marginal force closure")
        opposed = self.opposition(closure, ps)
        if opposed is not None:  # steer toward the thumb opposing the fingers
            return Candidate(x, name, -3.5 - 0.25 * opposed, False, "thumb does not oppose the fingers")
        spread = self.spread(closure, T)
        if spread > MAX_CONTACT_SPREAD:  # steer toward robust contacts
            return Candidate(x, name, -1.5 + 0.5 * MAX_CONTACT_SPREAD / spread, False, "fragile contact (edge or rim)",
                             closure=closure, pose=T)
        execution = self.execution(closure, ps, T)
        if isinstance(execution, tuple):  # force closure the hand cannot realise
            # steer toward grasps that need less: the share of the needed
            # force (or torque) that the hand's limit covers, in (0, 1]
            reason, covered = execution
            return Candidate(x, name, -2.0 + 0.5 * covered + 0.5 * min(q_bf.lower, 1.0), False, reason)
        grasp = Grasp(
            object_name=obj.name,
            hand_name=hand.name,
            transform_hand_to_object=T,
            joint_values=hand.joint_values(closure.q),
            contacts=closure.contacts,
            qualities={"qm_bf": q_bf.lower},
            force_closure=True,
            preshape=name,
            object_path=str(obj.path) if getattr(obj, "path", None) else None,
            object_scale=float(getattr(obj, "scale", 1.0)),
            **execution,
        )
        score = q_bf.lower
        if self.tws is not None:
            score = qm(closure.contacts, self.tws, tol=1e-4).lower
            grasp.qualities["qm"] = score
        elif self.measure != "qm_bf":
            fn = inscribed_ball if self.measure == "inscribed_ball" else epsilon_l1
            score = fn(closure.contacts, self.ows.reference, tol=1e-4).lower
            grasp.qualities[self.measure] = score
        return Candidate(x, name, score, True, "valid", grasp)

    def opposition(self, closure, ps: Preshape) -> float | None:
        """None when the grasp has thumb opposition, else how far it is from
        it (in [0, 2]). When the preshape closes the hand's thumb, the thumb
        must touch and push against the other fingers: its contact normal
        n_t and the mean normal m of the other contacts face each other,
        n_t . m < 0. A grasp without it holds the object on curled
        fingertips or in a scissor pinch between two fingers, where the
        balance of the squeeze rests on friction alone."""
        thumb = self.hand.thumb
        if thumb is None or not any(j in ps.closing and ps.closing[j] for j in self.thumb_joints):
            return None
        c = closure.contacts
        is_thumb = np.array([lab == thumb or lab in self.thumb_links for lab in c.labels])
        if not is_thumb.any():
            return 2.0
        if is_thumb.all():
            return 1.0
        d = float(np.mean(c.normals[is_thumb], axis=0) @ np.mean(c.normals[~is_thumb], axis=0))
        return None if d < 0.0 else 1.0 + d

    def spread(self, closure, T: pin.SE3) -> float:
        """Largest normal spread [rad] of the closure's fingertip-sphere
        contacts under a FRAGILE_SHIFT pose error (0 without any)."""
        names = [f.name for f in self.hand.fingers]
        c = closure.contacts
        rows = [i for i, lab in enumerate(c.labels) if lab in names and lab not in closure.tip_links]
        if not rows:
            return 0.0
        centres = self.hand.fingertip_positions(closure.q, T)[[names.index(c.labels[i]) for i in rows]]
        return float(np.max(contact_spread(self.obj, centres, c.normals[rows], FRAGILE_SHIFT)))

    def execution(self, closure, ps: Preshape, T: pin.SE3) -> dict | tuple[str, float]:
        """What a hand controller needs to execute a grasp, or why it cannot
        (the reason, and the share of the needed force the hand covers).

        The contact forces: the grasp force optimisation
        (:func:`handplanner.forces.optimise_forces`) over the exact friction
        cones, balancing FORCE_MARGIN times the object's weight along each
        of the 6 axis directions, every contact loaded with at least
        ``f_min`` (MIN_NORMAL_FORCE, MIN_NORMAL_SHARE), within the hand's
        ``max_finger_force`` and joint torque limits, least maximum contact
        force. The squeeze forces: a balanced internal force (G f = 0, the
        same force optimisation with no disturbance) within SQUEEZE_FRICTION
        of the friction coefficient, every contact loaded with ``f_min``,
        scaled up to the hand's ``squeeze_force`` (the preload, within the
        torque and joint limits). The joint torques tau = sum_i J_i^T f_i
        (contact-point Jacobians, mimics folded in); the squeeze targets
        q + K^-1 tau, within the joint limits except for a joint at a limit
        whose torque pushes into its stop (its target lies beyond it); the
        pregrasp opened by PREGRASP_OPENING along the closing
        motion (the preshape itself when that is not clear of the object).
        """
        hand, c = self.hand, closure.contacts
        J = hand.contact_jacobians(closure.q, c.positions, c.labels, T)
        res = optimise_forces(c.positions, c.normals, c.mu, self.com, self.disturbances,
                              f_min=self.f_min, f_max=hand.max_finger_force, jacobians=J, tau_max=self.tau_max,
                              joint_names=hand.joint_names)
        if not res.feasible:
            covered = 0.0
            if math.isfinite(res.max_force) and res.max_force > 0:
                covered = min(1.0, hand.max_finger_force / res.max_force)
                if res.max_torques is not None:
                    need = np.asarray(res.max_torques, float)
                    ok = np.isfinite(self.tau_max) & (need > 0)
                    if ok.any():
                        covered = min(covered, float(np.min(self.tau_max[ok] / need[ok])))
            return f"forces not realisable: {res.reason}", covered
        # the squeeze preloads the grasp: the balanced forces scaled up until the
        # largest is the hand's squeeze_force (never down; within every
        # torque limit). Open-loop joint impedance delivers a contact force
        # through a deflection of the fingers, f ~ K d / L^2; errors of a
        # millimetre in contact position (the object settling, soft contacts)
        # cost a fixed force, so a squeeze near the minimum loses most of it
        # (measured in MuJoCo on 25 top grasps: 1 held with the forces scaled
        # to 4 N, 24 at a 15 N preload). Scaling keeps balance and cone
        # membership exactly.
        # the squeeze: a balanced internal force (G f = 0) deep inside the
        # friction cones, the least maximal force with every contact loaded
        # and SQUEEZE_FRICTION of the friction coefficient at most. A squeeze
        # that leans on the edge of its cones slips under the millimetre
        # errors of execution and turns the object while the fingers close
        # (MuJoCo, DexGraspBench's test: 30-50 deg on the first generated
        # objects when the squeeze was the mean of the disturbance solutions,
        # whose forces used 20-26 deg of the 27 deg cones)
        sq = optimise_forces(c.positions, c.normals, SQUEEZE_FRICTION * np.asarray(c.mu, float), self.com,
                             np.zeros((1, 6)), f_min=self.f_min, f_max=hand.max_finger_force, jacobians=J,
                             tau_max=self.tau_max, joint_names=hand.joint_names)
        if not sq.feasible:
            return f"squeeze needs more than {SQUEEZE_FRICTION:.0%} of the friction: {sq.reason}", 0.5
        forces = np.asarray(sq.forces, float)
        tau = np.asarray(sq.torques, float)
        largest = float(np.max(np.linalg.norm(forces, axis=1)))
        scale = max(1.0, hand.squeeze_force / largest) if largest > 0 else 1.0
        limited = np.isfinite(self.tau_max) & (np.abs(tau) > 1e-12)
        if limited.any():
            scale = max(1.0, min(scale, float(np.min(self.tau_max[limited] / np.abs(tau[limited])))))
        q = closure.q[self.q_index]
        lo, hi = hand.lower_q[self.q_index], hand.upper_q[self.q_index]
        # ... and within the joint limits for the joints that are not at one
        room = np.where(tau > 0, (hi - q) * self.stiffness, (q - lo) * self.stiffness)
        free = (np.abs(tau) > 1e-12) & (q < hi - 1e-6) & (q > lo + 1e-6)
        if free.any():
            scale = max(1.0, min(scale, float(np.min(room[free] / np.abs(tau[free])))))
        forces, tau = scale * forces, scale * tau
        target = q + tau / self.stiffness
        # a joint at a limit whose torque pushes into its stop (the opposed
        # thumb's palm joint, a finger splayed to its abduction limit): its
        # target lies beyond the limit by tau / K, so that the actuator
        # still gives tau while the joint rests on the stop (a target AT the
        # limit gives no torque there, and the object pushes the joint off
        # the stop: measured in MuJoCo, the thumb lost a third of its force)
        into_stop = ((q >= hi - 1e-6) & (tau > 0)) | ((q <= lo + 1e-6) & (tau < 0))
        q_squeeze = closure.q.copy()
        q_squeeze[self.q_index] = target
        out = ((target < lo - 1e-9) | (target > hi + 1e-9)) & ~into_stop
        if np.any(out):
            k = int(np.flatnonzero(out)[0])
            j = hand.joint_names[k]
            return (f"squeeze beyond joint limits: {j} target {target[k]:.3f} rad outside "
                    f"[{hand.lower[j]:.3f}, {hand.upper[j]:.3f}]"), 1.0
        q_pre = ps.q_at({n: max(0.0, t - PREGRASP_OPENING) for n, t in closure.t.items()})
        if np.min(self.distance.compute(q_pre, T, max_distance=0.005)) <= 0.0 or hand.self_collision(q_pre):
            q_pre = ps.q()  # clear of the object: checked before closing
        return {
            "pregrasp": hand.joint_values(q_pre),
            "squeeze": hand.joint_values(q_squeeze),
            "contact_forces": forces,
            "joint_torques": {j: float(v) for j, v in zip(hand.joint_names, tau)},
            "forces": {"max_force": float(res.max_force), "squeeze_force": scale * largest,
                       "disturbance": self.disturbance,
                       "min_normal_force": self.f_min, "solve_time": float(res.solve_time)},
        }

    def finalise(self, grasp: Grasp, hull: bool) -> Grasp:
        """Every quality at full precision for a returned grasp."""
        c, r, ows = grasp.contacts, self.ows.reference, self.ows
        exact = qm_bf(c, ows)
        grasp.qualities = {
            "qm_bf": exact.lower,
            "inscribed_ball": inscribed_ball(c, r).lower,
            "inscribed_ball_torque_scaled": inscribed_ball(c, r, torque_scale=self.obj.longest_axis).lower,
            "epsilon_l1": epsilon_l1(c, r).lower,
        }
        if hull:  # the exact measure (Fig. 7 level 2): ~0.1 s a grasp
            grasp.qualities["qm_bf_hull"] = qm_bf(c, ows, method="hull").lower
        if self.tws is not None:
            grasp.qualities["qm"] = qm(c, self.tws).lower
        grasp.tws = dict(self.ranking)
        grasp.force_closure = exact.force_closure
        return grasp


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


def plan(
    obj,
    hand: Hand | str = "dlr_hand_ii",
    n: int = 10,
    time_budget: float = 10.0,
    seed: int | np.random.Generator = 0,
    measure: str = "qm_bf",
    mu: float | None = None,
    preshapes: list[str] | None = None,
    progress: Callable[[dict], None] | None = None,
    max_evaluations: int | None = None,
    exact_hull: bool = False,
    strategy: str = "multistart",
    simulate: bool = False,
    proposals: bool = True,
    tws=None,
) -> PlanResult:
    """Plan up to ``n`` distinct valid grasps, ranked by QM_BF.

    Args:
        obj: a :class:`handplanner.GraspObject` or a mesh path / library name.
        hand: a :class:`handplanner.Hand` or a known hand's name.
        n: number of grasps wanted.
        time_budget: seconds of search (> 0).
        seed: seed or numpy Generator; with ``max_evaluations`` and an ample
            time budget the result is fully deterministic.
        measure: the measure the search maximises and ranks by: "qm_bf"
            (the paper's, default), "inscribed_ball" (Ferrari-Canny, unit
            ball, raw units) or "epsilon_l1" (GraspIt!'s); every grasp
            carries all of them.
        mu: contact friction; default the object's (its metadata) else the hand's.
        preshapes: names to search, in order of promise; default
            the first of DEFAULT_PRESHAPES ("precision4", else the
            generated descriptions' "precision") the hand has. The
            preshape of rank r joins the search after r * PRESHAPE_JOIN
            (200) candidates; then the starts are shared between preshapes
            and kinds of start by Thompson sampling over their yield (the
            first preshape's proposals carry the largest prior); walks
            from a preshape's valid grasps join once it has one, and earn
            a valid grasp's reward only for a distinct one.
        progress: called after every batch with a dict (evaluated, valid, best, elapsed).
        simulate: re-rank in physics: the best ``SIMULATE_POOL * n``
            distinct grasps are replayed in MuJoCo
            (:func:`handplanner.simulate.simulate`, about 0.5 s each, after
            the search's time budget), then the next ``SIMULATE_POOL * n``
            while fewer than n of those replayed hold, up to
            SIMULATE_ROUNDS pools; they are ranked by holding first (all 6
            directions, then the number held), QM_BF second; each grasp
            carries its ``simulation``. Needs the ``sim`` extra.
        max_evaluations: iteration budget (candidate closings).
        exact_hull: also compute QM_BF on the exact OWS hull for the returned
            grasps ("qm_bf_hull", about 0.1 s each, after the search).
        proposals: draw search starts from contact-first proposals
            (:meth:`_Problem.propose`: antipodal contacts reached by
            inverse kinematics) as well as random postures (default); False
            gives the random-posture search alone (for comparison).
        tws: the task wrench space the search maximises and ranks by, QM
            = the largest k with k TWS inside the GWS (:func:`handplanner.quality.qm`):
            a :class:`handplanner.tws.TaskWrenchSpace` (its torques about
            the object's centre of mass, the OWS's reference) or a spec
            (:func:`handplanner.tws.parse`: "ows", "ball", "gravity",
            "torque:AXIS:NM", "force:X,Y,Z:N", a .json file). None or "ows"
            is the OWS (``measure``). Validity is as for the OWS (force
            closure with QM_BF >= MIN_QUALITY, every check), and for a space
            of stated magnitudes (gravity, a torque, a force, wrenches, an
            ellipsoid; not a ball) the force test also balances its
            wrenches (:func:`handplanner.tws.vertices`) within the hand's
            limits; each grasp carries "qm" among its qualities and the
            space's description in ``tws``.
        strategy: "multistart" (default: random starts + hill climbs) or
            "anneal" (one simulated-annealing chain, GraspIt!-style), kept for
            the comparison in benchmarks/bench_planner.py.

    Returns:
        :class:`PlanResult`, a list of :class:`Grasp` (best first) that also
        carries ``evaluated``, ``valid``, ``elapsed``, ``time_to_first`` and
        ``message`` (why it is empty, when it is).
    """
    from .objects import GraspObject

    if strategy not in ("multistart", "anneal"):
        raise InputError(f"plan: strategy={strategy!r} must be 'multistart' or 'anneal'")
    if measure not in MEASURES:
        raise InputError(f"plan: measure={measure!r} is not supported; use one of {', '.join(MEASURES)}")
    if isinstance(tws, str) and tws.strip() == "ows":
        tws = None
    if tws is not None and measure != "qm_bf":
        raise InputError(f"plan: give either measure={measure!r} or tws, not both (tws ranks by QM of that space)")
    try:
        time_budget = float(time_budget)
    except (TypeError, ValueError):
        raise InputError(f"plan: time_budget={time_budget!r} is not a number") from None
    if not (time_budget > 0 and math.isfinite(time_budget)):
        raise InputError(f"plan: time_budget={time_budget} must be a finite number of seconds > 0")
    if int(n) < 1:
        raise InputError(f"plan: n={n} must be >= 1")
    if not isinstance(obj, GraspObject):
        obj = GraspObject.load(obj)
    if not isinstance(hand, Hand):
        hand = Hand.load(hand)
    if preshapes is None:
        preshapes = [p for p in DEFAULT_PRESHAPES if p in hand.preshapes][:1] or list(hand.preshapes)
    for p in preshapes:
        hand.preshape(p)  # raises a clear InputError for an unknown preshape
    if mu is None:
        mu = float(getattr(obj, "mu", None) or hand.mu)
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    t0 = time.perf_counter()
    result = PlanResult()

    # objects the hand cannot span, or cannot hold at all
    # how far the open fingertips are from the palm's origin: the hand's span
    reach = max(float(np.max(np.linalg.norm(hand.fingertip_positions(hand.preshape(p).q()), axis=1))) for p in preshapes)
    smallest = float(np.min(obj.extents))
    if smallest > 2.0 * reach:
        result.message = (
            f"object {obj.name!r} is too large for hand {hand.name!r}: its smallest extent is "
            f"{smallest * 100:.1f} cm, the fingers reach about {reach * 100:.1f} cm from the palm"
        )
        return result
    tip = min(f.tip_radius for f in hand.fingers)
    largest = float(np.max(obj.extents))
    if largest < 3.0 * tip:
        result.message = (
            f"object {obj.name!r} is too small for hand {hand.name!r}: its largest extent is "
            f"{largest * 1000:.1f} mm, less than three fingertip radii ({3 * tip * 1000:.1f} mm)"
        )
        return result
    problem = _Problem(obj, hand, mu, preshapes, measure, tws)
    measure = problem.measure
    problem.warm_up()
    if proposals:  # the object's chords (and the kernels they compile): preparation, like the OWS
        problem.prepare_proposals(seed=int(rng.integers(2**31)))
    result.warmup = time.perf_counter() - t0
    t0 = time.perf_counter()  # the time budget is for the search
    directions = np.vstack([fibonacci_sphere(64), problem.axes.T, -problem.axes.T])

    pool: list[Candidate] = []
    found: list[Grasp] = []
    kinds = _DistinctSet(hand)  # the valid grasps distinct from all before them ...
    sources: dict[str, list[Grasp]] = {}  # ... per preshape: where walks start
    evaluated = 0
    budget = max_evaluations if max_evaluations is not None else 10**9

    def out_of_time() -> bool:
        return evaluated >= budget or time.perf_counter() - t0 > time_budget

    def record(c: Candidate) -> None:
        nonlocal evaluated
        evaluated += 1
        if not c.valid:
            key = c.reason.split(":")[0]
            result.reasons[key] = result.reasons.get(key, 0) + 1
        else:
            result.valid += 1
            if result.time_to_first is None:
                result.time_to_first = time.perf_counter() - t0
                result.first_valid = evaluated
            c.grasp.stats = {"evaluation": evaluated, "time": time.perf_counter() - t0}
            found.append(c.grasp)
            if kinds.add(c.grasp):
                sources.setdefault(c.preshape, []).append(c.grasp)

    def select(k: int = int(n)) -> list[Grasp]:
        """The best ``k`` distinct grasps, greedily by quality."""
        chosen: list[Grasp] = []
        kept = _DistinctSet(hand)
        for g in sorted(found, key=lambda g: -g.qualities[measure]):
            if kept.add(g):
                chosen.append(g)
                if len(chosen) >= k:
                    break
        return chosen

    def slid(c: Candidate) -> Candidate:
        """c recorded, then slid off its edges while it is fragile (up to
        SLIDES times, each slide a candidate): the best of them."""
        record(c)
        best = c
        for _ in range(SLIDES):
            if c.closure is None or out_of_time():
                break
            x = problem.slide(c)
            if x is None:
                break
            c = problem.evaluate(c.preshape, x)
            record(c)
            if c.valid:
                c.grasp.stats["slid"] = True
            result.slides[0] += 1
            result.slides[1] += int(c.valid)
            if c.score > best.score:
                best = c
        best.closure = best.pose = None
        return best

    names = list(preshapes)

    if strategy == "anneal":
        _anneal(problem, names, rng, directions, record, out_of_time, progress, lambda: len(select()), t0)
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
    rank = {name: r for r, name in enumerate(names)}
    while strategy == "multistart" and not out_of_time():
        # global phase: starts
        batch = []
        for _ in range(starts_per_round):
            if out_of_time():
                break
            # which preshape and kind of start: Thompson sampling over their
            # rewards so far, among the preshapes that have joined
            # (walks once the preshape has a valid grasp to walk from)
            live = [k for k in keys if rank[k[0]] * PRESHAPE_JOIN <= evaluated and (k[1] != "walk" or k[0] in sources)]
            draws = [rng.beta(1.0 + arms[k][0], 1.0 + arms[k][1] - arms[k][0]) for k in live]
            name, arm = live[int(np.argmax(draws))]
            x = None
            for _ in range(PROPOSAL_ATTEMPTS if arm != "random" else 0):
                if arm == "proposal":
                    x = problem.propose(rng, name)
                else:
                    x = problem.walk(sources[name][int(rng.integers(len(sources[name])))], rng)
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
            before = len(kinds)
            c = slid(start)
            if arm == "walk" and start.valid:
                start.grasp.stats["walked"] = True
            reward = _reward(c)
            if arm == "walk" and c.valid and len(kinds) == before:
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
            while step > 0.05 and not out_of_time():
                trial = problem.evaluate(current.preshape, problem.perturb(current.x, rng, step))
                if trial.score > current.score:
                    current = slid(trial)
                else:
                    record(trial)
                    step *= 0.7
        if progress is not None:
            progress(
                {
                    "evaluated": evaluated,
                    "valid": result.valid,
                    "distinct": len(select()),
                    "best": max((g.qualities[measure] for g in found), default=float("nan")),
                    "elapsed": time.perf_counter() - t0,
                }
            )

    result.evaluated = evaluated
    result.elapsed = time.perf_counter() - t0
    if simulate:
        from .simulate import Scene, simulate_grasp

        t1 = time.perf_counter()
        size = SIMULATE_POOL * int(n)
        ranked = select(SIMULATE_ROUNDS * size)
        scene = Scene(hand, obj) if ranked else None
        chosen: list[Grasp] = []
        for i in range(0, len(ranked), size):
            for g in ranked[i:i + size]:
                g = problem.finalise(g, exact_hull)
                g.simulation = simulate_grasp(g, scene=scene, mu=mu).to_dict()
                chosen.append(g)
            if sum(g.simulation["held"] for g in chosen) >= int(n):
                break
        result.simulated = len(chosen)
        chosen.sort(key=lambda g: (-int(g.simulation["held"]), -g.simulation["held_directions"], -g.qualities[measure]))
        result.extend(chosen[:int(n)])
        result.simulation_time = time.perf_counter() - t1
    else:
        for g in select():
            result.append(problem.finalise(g, exact_hull))
        result.sort(key=lambda g: -g.qualities[measure])
    result.reasons = dict(sorted(result.reasons.items(), key=lambda kv: -kv[1]))
    if not result:
        why = ", ".join(f"{k} {v}" for k, v in list(result.reasons.items())[:4])
        result.message = (
            f"no valid grasp in {evaluated} candidates ({result.elapsed:.1f} s; rejected: {why}): try a longer "
            f"time budget, other preshapes ({', '.join(hand.preshapes)}) or another hand"
        )
    return result
