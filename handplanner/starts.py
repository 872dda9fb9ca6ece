"""Where the search starts: contact-first proposals, walks and slides.

A random posture rarely closes onto a force-closure grasp on an irregular
mesh. :class:`Starts` makes postures that do, for one
:class:`handplanner.candidates.Problem`:

- **proposals** (:meth:`Starts.propose`): antipodal chords of the surface
  (:func:`handplanner.proposals.antipodal_chords`) for the thumb and a
  partner finger, the other fingers' contacts predicted, reached by
  fingertip inverse kinematics (:func:`handplanner.reach.reach`);
- **walks** (:meth:`Starts.walk`): one fingertip of a valid grasp found moved
  over the surface to a robust spot a step away, toward higher predicted
  QM_BF, the other fingertips held;
- **slides** (:meth:`Starts.slide`): a fragile candidate's fingertips moved
  off its edges.

Each gives a posture whose fingers start open and close onto the object as
any candidate's do (:meth:`handplanner.candidates.Problem.evaluate`).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pinocchio as pin

from .candidates import FRAGILE_SHIFT, MAX_CONTACT_SPREAD, MIN_QUALITY, PRECISION_CLEARANCE, SCENE_CLEARANCE, Candidate
from .closing import _rotation_between, contact_normals, contact_spread, link_spheres, slide_off_edges
from .contacts import Contacts
from .grasp import Grasp
from .proposals import antipodal_chords
from .quality import qm_bf
from .reach import last_link_direction, reach

__all__ = ["Starts"]

#: Contact-first proposals (:meth:`Starts.propose`): surface points drawn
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
#: Shares of PROPOSAL_OPENING tried, largest first, until the start is
#: clear (of the object, the other fingers and, in a scene, of the table
#: and obstacles by SCENE_CLEARANCE); in a scene SCENE_OPENING_SHARES after
#: them: near a table the fingers of a low object's grasp can open only a
#: little without reaching below it.
PROPOSAL_OPENING_SHARES = (1.0, 0.5, 0.25)
SCENE_OPENING_SHARES = (0.1,)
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

#: On a table, a proposal's rolls about its chord lie within this angle of
#: the roll that turns the palm's approach most downward [rad], and only
#: those the plan's approach allows. 120 deg reaches the default approach's
#: highest side directions (30 deg above the horizontal) for a horizontal
#: chord, so a standing bottle is grasped from its side. bench_scene.py
#: (200 candidates): a valid grasp on 30 of 35 library object-poses and 84
#: of 90 generated ones at 1.23 x and 1.41 x free space's time per
#: candidate; at 60 deg 28 and 82 at 1.25 x and 1.33 x (at 90 deg: 29 of
#: the library's).
SCENE_ROLL = math.radians(120.0)
#: A proposal's reach that ends with a link at the table (its pose moved
#: from the roll's) is followed by at most this many reaches that lift the
#: links off it (Starts._table_goals), each from the last: a lift tilts the
#: hand about its targets and can lower another link, which the next lifts.
#: They found grasps on 12 more of 90 generated object-poses (bench_scene.py)
#: and cost time per candidate (1.75 x free space's, against 1.49 x, when
#: every contact set was reached for), so the search uses them only until
#: its first valid grasp (propose's ``lift``). A walk's or a slide's reach
#: that ends at the table is lifted too (Starts._reach_start): with 3
#: attempts a start, 1.41 x and 1.55 x free space's time per candidate on
#: the library's and the generated object-poses, against 1.47 x and 1.65 x
#: without (bench_scene.py), as walks gave starts again.
SCENE_PUSHES = 5
#: On a table, a proposal reaches for at most this many of its contact sets
#: (in free space for every one: most succeed at the first), taking the
#: force-closure sets and the two-contact sets in turn, the best of each
#: first: there most sets end at the table or predict fewer than three
#: contacts, at a reach and its lifts each, and on a box lying (the bar)
#: only two-contact sets reach clear of it. On 35 library and 90 generated
#: object-poses (bench_scene.py; measured with walks not lifted, 3
#: attempts a start (planner.SCENE_PROPOSAL_ATTEMPTS) and rolls within 60
#: deg): a valid grasp on 29 and 82 (reaching for every set: 28 and 82; for
#: the first 3 by rank alone: 26 and 85), at 1.47 x and 1.65 x free space's
#: time per candidate (1.47 x and 1.76 x; 1.33 x and 1.58 x).
SCENE_REACHES = 3
#: Sphere-object gaps below this [m] are computed exactly (see Starts._sphere_gaps).
SPHERE_GAP_EXACT = 0.02
#: The slide of fragile contacts (:meth:`Starts.slide`): shift directions
#: probed around each normal, the steps tried (multiples of FRAGILE_SHIFT),
#: and the spread
#: (share of MAX_CONTACT_SPREAD) a slid contact aims for: the first step
#: within it, else the first within MAX_CONTACT_SPREAD. A slide that only
#: just passes leaves the fingertip a millimetre from the edge: on the
#: screwdriver and the box such grasps ranked high and failed in MuJoCo
#: (top 5 at seeds 0-2: 13/30 held, 19/30 with the margin, 24/30 without slides).
SLIDE_DIRECTIONS = 8
SLIDE_STEPS = (1.0, 1.75, 2.5)
SLIDE_TARGET = 0.5
#: Walks (:meth:`Starts.walk`): one fingertip of a valid grasp moved over
#: the surface to a robust spot WALK_STEP [m] away (least and largest
#: distance between the sphere centres) whose normal is within WALK_TURN of
#: the contact's; of WALK_CHOICES random such spots, the one of best
#: predicted QM_BF with the other contacts held. The spots
#: (:meth:`Starts._robust_spots`): WALK_SAMPLES surface samples where a
#: fingertip sphere touches the surface there alone and its normal turns by
#: at most MAX_CONTACT_SPREAD under a FRAGILE_SHIFT error; the spots within
#: SLIDE_TARGET of that are tried first, as a slide's are.
WALK_SAMPLES = 4096
WALK_STEP = (0.008, 0.03)
WALK_CHOICES = 32
WALK_TURN = math.radians(90.0)


class Starts:
    """The search starts of one :class:`handplanner.candidates.Problem`
    (its hand, object, friction, OWS, preshapes and distance structures are
    the problem's). :meth:`prepare` makes the proposals' chords and the
    walks' robust spots (preparation, before the search's clock)."""

    def __init__(self, problem) -> None:
        self.problem = problem
        self.hand, self.obj, self.mu, self.ows = problem.hand, problem.obj, problem.mu, problem.ows
        self.preshapes, self.distance = problem.preshapes, problem.distance
        self.abduction, self.thumb_index = problem.abduction, problem.thumb_index
        vertices = np.asarray(self.obj.mesh.vertices, float)
        self._bound_centre = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
        self._bound_radius = float(np.max(np.linalg.norm(vertices - self._bound_centre, axis=1)))
        self.chords = None  # contact-first proposals: prepare()
        # (preshape, chord, partner) whose reach put the hand at the table
        self.failed_pairs: set[tuple[str, int, int]] = set()
        self.spots = None  # walks' robust fingertip spots: prepare()
        # the spheres (:func:`handplanner.closing.link_spheres`) of every
        # link that must stay off the object (all but the fingertips and the
        # links carrying them), for _body_gaps (the proposals and the slides)
        _, geom_tip, geom_tip_side = self.hand.finger_geometries
        gm = self.hand.collision_model
        self._gdata = pin.GeometryData(gm)
        body = self._body = [i for i in range(len(gm.geometryObjects)) if not geom_tip[i] and not geom_tip_side[i]]
        self._spheres = {i: link_spheres(gm.geometryObjects[i]) for i in body}
        # (a hand whose only geometry is its fingertips has none)
        self._radii = np.concatenate([np.zeros(0)] + [self._spheres[i][1] for i in body])
        # each body geometry's rows among the spheres, and every sphere's
        # centre in its geometry's frame
        ends = np.cumsum([len(self._spheres[i][1]) for i in body])
        self._sphere_rows = {i: slice(e - len(self._spheres[i][1]), e) for i, e in zip(body, ends)}
        self._sphere_local = np.vstack([np.zeros((0, 3))] + [self._spheres[i][0] for i in body])
        # on a table, every geometry's spheres (the fingertips' links too,
        # the body's reused): kept off it by _table_goals
        self._all_spheres = [] if problem.plane is None else [
            self._spheres[i] if i in self._spheres else link_spheres(go) for i, go in enumerate(gm.geometryObjects)]

    def prepare(self, seed: int) -> None:
        """The object's antipodal chords (:func:`handplanner.proposals.antipodal_chords`)
        and, per preshape, the tables that turn a chord into a hand pose:
        the thumb's and every finger's tip along the closing motion, and
        the spheres (:func:`handplanner.closing.link_spheres`) of every
        link that must stay off the object (all but the fingertips and the
        links carrying them) at each step."""
        hand = self.hand
        self.chords = None
        self.failed_pairs = set()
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
            ts = np.linspace(0.0, ps.closing_range, 41)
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
        plane = self.problem.plane
        if plane is not None:  # on a table: both fingertip spheres keep SCENE_CLEARANCE above it
            n, d = plane
            c1 = self.chords.start + r * self.chords.start_normals
            c2 = self.chords.end + r * self.chords.end_normals
            clear = np.minimum(c1 @ n, c2 @ n) - d >= r + SCENE_CLEARANCE
            self.chord_rows = {name: rows[clear[rows]] for name, rows in self.chord_rows.items()}

    def propose(self, rng: np.random.Generator, name: str, lift: bool = True) -> np.ndarray | None:
        """A posture from a contact-first proposal, or None (no chords, or
        no proposal reached in PROPOSAL_TRIES chords). ``lift``: on a table,
        a reach that ends at it is followed by up to SCENE_PUSHES reaches
        that lift the links off it (:meth:`_table_goals`).

        1. Contacts: a random chord (thumb contact p_1, opposite contact
           p_2), a partner finger (random among the preshape's closing
           fingers) for p_2, and the closing step t* at which thumb and
           partner tip centres are as far apart as c_1 = p_1 + r n_1 and
           c_2 = p_2 + r n_2 (the spheres touching there; the closest
           approach when the chord is narrower). The hand is turned so
           that the thumb-to-partner segment at t* lies along the chord,
           and rolled about it (PROPOSAL_ROLLS angles; on a table within
           SCENE_ROLL of the most downward approach, and those the plan's
           approach allows). The partner's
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
           them; the closing may find a third). They are reached for in
           that order; on a table SCENE_REACHES of them, the two kinds
           in turn.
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
        ranked = sorted(choices, key=lambda v: (-v[0], v[1]))
        if self.problem.plane is not None:  # force-closure and two-contact sets in turn, SCENE_REACHES of them
            closure, two = [v for v in ranked if v[0] > 0], [v for v in ranked if v[0] <= 0]
            ranked = [v for pair in itertools.zip_longest(closure, two) for v in pair if v is not None][:SCENE_REACHES]
        for _, _, c in ranked:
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
            gap = self.problem.world_gap(q, T) if self.problem.world_parts else math.inf
            if gap < SCENE_CLEARANCE:
                # on a table: the reach put the hand at it (the reach moves
                # the pose the roll was chosen at); links lifted off it by
                # further reaches (_table_goals), as links are pushed off
                # the object below
                for _ in range(SCENE_PUSHES if self.problem.plane is not None and lift else 0):
                    lifted = reach(hand, task[0], q, T, task[1], aims=task[2], link_goals=self._table_goals(q, T))
                    if lifted.residual > PROPOSAL_TOLERANCE:
                        break
                    sol, q, T = lifted, curl(lifted.q), lifted.transform_hand_to_object
                    gap = self.problem.world_gap(q, T)
                    if gap >= SCENE_CLEARANCE:
                        break
                if gap < SCENE_CLEARANCE:
                    # the chord is not tried again with this partner (with another it may clear)
                    self.failed_pairs.add((name, c["chord"], c["partner"]))
                    continue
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
        another finger, or (in a scene) within SCENE_CLEARANCE of the table or
        an obstacle; None when no opening of PROPOSAL_OPENING_SHARES (and
        SCENE_OPENING_SHARES) is clear, or when the plan's approach does not
        allow pose T's (the reach that found q moves the pose)."""
        problem = self.problem
        if not problem.approach_allowed(T.rotation @ problem.approach_axis):
            return None
        for share in PROPOSAL_OPENING_SHARES + (SCENE_OPENING_SHARES if problem.world_parts else ()):
            x = problem.posture_of(name, T, q, share * PROPOSAL_OPENING)
            start = problem.preshape_for(name, x).q()
            if self.hand.self_collision(start) or np.min(self.distance.compute(start, T, max_distance=0.005)) <= 0.0:
                continue
            if problem.world_parts and problem.world_gap(start, T) < SCENE_CLEARANCE:
                continue  # on a table: the fingers open less, or they sweep through it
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
        within PRECISION_CLEARANCE of the object. On a table, a reach that
        ends with a link at it is followed by up to SCENE_PUSHES reaches that
        lift the links off it (:meth:`_table_goals`), as a proposal's is."""
        hand = self.hand
        free = [jn for k in ks for jn in hand.fingers[k].joints if jn not in self.abduction]
        sol = reach(hand, targets, q, T, free, aims=aims)
        for _ in range(SCENE_PUSHES if self.problem.plane is not None else 0):
            if sol.residual > PROPOSAL_TOLERANCE or self.problem.world_gap(sol.q, sol.transform_hand_to_object) >= SCENE_CLEARANCE:
                break
            sol = reach(hand, targets, sol.q, sol.transform_hand_to_object, free, aims=aims,
                        link_goals=self._table_goals(sol.q, sol.transform_hand_to_object))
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
        if (name, i, k) in self.failed_pairs:  # its reach ended at the table before
            return None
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
        plane = self.problem.plane
        if plane is None:  # rolls all round the chord
            phis = rng.uniform(0.0, 2.0 * math.pi) + 2.0 * math.pi * np.arange(PROPOSAL_ROLLS) / PROPOSAL_ROLLS
        else:  # on a table: rolls within SCENE_ROLL of the one whose approach points most downward
            v = R0 @ (hand.approach / np.linalg.norm(hand.approach))
            v_perp = v - (v @ a) * a
            phi_star = math.atan2(float(np.cross(a, v_perp) @ -plane[0]), float(v_perp @ -plane[0]))
            spread = SCENE_ROLL * np.linspace(-1.0, 1.0, PROPOSAL_ROLLS)
            phis = phi_star + spread + rng.uniform(-0.5, 0.5) * 2.0 * SCENE_ROLL / PROPOSAL_ROLLS
        rotations = [pin.exp3(phi * a) @ R0 for phi in phis]
        shifts = [0.5 * (c1 + c2) - R @ mid_h for R in rotations]
        gaps = self._sphere_gaps(np.vstack([points[s] @ R.T + p for R, p in zip(rotations, shifts)]),
                                 np.tile(self._radii, PROPOSAL_ROLLS))
        clearance = np.min(gaps.reshape(PROPOSAL_ROLLS, -1), axis=1, initial=np.inf)
        fits = clearance > -PROPOSAL_OVERLAP * r  # (the inverse kinematics moves the links: checked after it)
        if plane is not None:  # on a table: every link sphere keeps SCENE_CLEARANCE above it
            n, d = plane
            centres = np.array([points[s] @ R.T + p for R, p in zip(rotations, shifts)])  # (rolls, spheres, 3)
            fits &= np.min(centres @ n - self._radii, axis=1, initial=np.inf) - d >= SCENE_CLEARANCE
        # the approach's directions only (evaluate() rejects the others)
        fits &= self.problem.approach_allowed(np.array(rotations) @ self.problem.approach_axis)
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
                "c1": c1, "c2": c2, "q0": self.preshapes[name].q_at(float(ts[s])), "pose": pose, "chord": i}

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

    def _table_goals(self, q: np.ndarray, T: pin.SE3) -> list[tuple[str, np.ndarray, np.ndarray]]:
        """Link goals (:func:`handplanner.reach.reach`) that lift every hand
        geometry nearer than SCENE_CLEARANCE + PROPOSAL_LINK_MARGIN to the
        table plane (n . x = d, object frame) off it: its lowest sphere
        (:func:`handplanner.closing.link_spheres`) moved along n to that
        height; [] off a table."""
        plane = self.problem.plane
        if plane is None:
            return []
        n, d = plane
        hand = self.hand
        gm = hand.collision_model
        pin.updateGeometryPlacements(hand.model, hand.data, gm, self._gdata, q)
        goals = []
        for i, (local, radii) in enumerate(self._all_spheres):
            M = T * self._gdata.oMg[i]
            centres = local @ M.rotation.T + M.translation
            height = centres @ n - d - radii
            j = int(np.argmin(height))
            if height[j] < SCENE_CLEARANCE + PROPOSAL_LINK_MARGIN:
                go = gm.geometryObjects[i]
                goals.append((hand.model.names[go.parentJoint], go.placement.act(local[j]),
                              centres[j] + (SCENE_CLEARANCE + PROPOSAL_LINK_MARGIN - height[j]) * n))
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
