"""One hand and one object: a candidate posture closed, checked and scored.

:class:`Problem` holds what the search needs about a hand and an object
(the OWS, the distance structures, the preshapes' grasp centres) and
evaluates a *posture*: the approach direction d (unit, object frame), the
palm roll about d, a target point near the centre of mass, a depth along d,
the aperture, per-finger abduction offsets and (for a start of
:mod:`handplanner.starts`) per-joint start offsets. A candidate puts the
preshape's grasp centre (where its fingertips converge, in the hand frame)
at the target with the hand's approach axis along d, closes the fingers
until they touch (:func:`handplanner.closing.close_fingers`), checks
validity (no phalanx or palm contact, links clear, no self-collision, force
closure with QM_BF >= MIN_QUALITY, the thumb opposing, no fragile contact,
forces and squeeze realisable: :mod:`handplanner.execution`) and scores
the ranking measure; a rejected candidate scores how far it is from valid
(the search climbs that).
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from .closing import Closure, close_fingers, contact_spread, hand_pose
from .contacts import Contacts
from .distance import HandObjectDistance
from .execution import Execution
from .grasp import Grasp
from .hand import Hand, Preshape
from .ows import ObjectWrenchSpace
from .quality import epsilon_l1, inscribed_ball, qm, qm_bf
from .tws import from_ows as tws_from_ows

log = logging.getLogger("handplanner")


@functools.lru_cache(maxsize=None)
def _announce_compilation(cache: str) -> None:
    """Say on the ``handplanner`` logger (INFO) that numba is about to
    compile the kernels when its cache ``cache`` has none of them yet;
    looked at once per process and cache folder, not at every plan()."""
    if not any(Path(cache).rglob("*_kernels*.nbi")):
        log.info("compiling the planner's kernels with numba, once per installation (a minute or two): "
                 "cached in %s", cache)

if TYPE_CHECKING:
    from .tws import TaskWrenchSpace

__all__ = ["Problem", "Candidate", "MEASURES"]

#: Least QM_BF of a returned grasp: force closure that resists less than 0.1 %
#: of a unit disturbance is numerically marginal and of no practical use.
MIN_QUALITY = 1e-3
#: Depth of the grasp centre before the object centre, in object sizes.
DEPTH_RANGE = (-0.1, 0.3)
#: A precision grasp touches with its fingertips only (a fingertip sphere, or
#: the link carrying it when that touched): every other link, the contacts'
#: proximal and medial links too, keeps this clearance [m].
PRECISION_CLEARANCE = 5e-4
#: A fingertip contact is fragile when a pose error of FRAGILE_SHIFT [m]
#: (the sphere moved along the surface) turns its normal by more than
#: MAX_CONTACT_SPREAD [rad] (:func:`handplanner.closing.contact_spread`): an
#: edge, a vertex, a thin rim. The friction cone (27 deg for mu = 0.5) is
#: what holds; a normal that jumps by more than half of it under a 4 mm error is a
#: contact the search would exploit and a hand would lose.
FRAGILE_SHIFT = 4e-3
MAX_CONTACT_SPREAD = math.radians(15.0)
#: The robust score: a robot executes a grasp on an object a few millimetres
#: and degrees from where the camera put it, and the fingertips land where
#: the error takes them. A valid grasp is tolerant when every fingertip
#: contact keeps its normal within MAX_CONTACT_SPREAD under ROBUST_SHIFT [m]
#: (the contact displacement of a 5 mm / 5 deg object pose error: 5 mm plus
#: 5 deg at about 25 mm from the centre of rotation). Its robust score
#: ("robust" among its qualities) is its measure, times ROBUST_PENALTY when
#: it is not tolerant: the search climbs toward tolerant contacts and ranks
#: them first, and where an object has none (a thin rod, a small torus,
#: whose curvature turns every normal by more under 7 mm) it still returns
#: its best grasps. As a hard filter instead, 4 of 30 generated objects got
#: no grasp (docs/benchmarks.md, bench_robust.py).
ROBUST_SHIFT = 7e-3
ROBUST_PENALTY = 0.25
#: ... and times ROBUST_PENALTY again when a contact's squeeze target lies
#: less than MIN_SQUEEZE_DEPTH [m] past it at the grasp's joint stiffness
#: ("squeeze_depth" among its qualities; :mod:`handplanner.execution`
#: softens a lightly loaded finger to SQUEEZE_DEPTH, so what is left are
#: heavily loaded fingers pushing along their length, stiff as struts):
#: under a few millimetres of pose error such a finger's force changes by
#: tens of newtons and it pushes the object out of the hand while the
#: fingers close (irregular-5105 in MuJoCo: top grasps with a 15 N contact
#: at 1.4-1.7 mm held 1-2 of 8 noise trials, one whose least depth is 3.8 mm
#: held 8 of 8). Over 50 generated objects the share of noise trials held
#: is the same with and without it (82.0 / 82.4 %); it gains at 0.6 x the
#: friction (91.0 / 89.6 %) and moves single objects (the bar 68 -> 95 %,
#: the torus 80 -> 62 %): docs/benchmarks.md, bench_robust.py.
MIN_SQUEEZE_DEPTH = 2.5e-3
#: A power preshape's closing wraps: the joints beyond a phalanx that
#: touches close on, in up to this many further stages
#: (:func:`handplanner.closing.close_fingers`).
WRAP_STAGES = 2
#: Measures the search can maximise and rank by (besides a task wrench space).
MEASURES = ("qm_bf", "inscribed_ball", "epsilon_l1")

#: In a scene (``plan(scene=world)``) every link keeps this distance from
#: the table and the obstacles [m] at every checked posture.
SCENE_CLEARANCE = 0.005

#: Postures checked between the pregrasp and the grasp, besides both (a
#: finger's gap to the table is not monotonic along the way: with 3, one
#: grasp of 450 came 4.88 mm from it between two of them).
SWEEP = 7

#: In a scene, a random posture is drawn again up to this many times while
#: its open preshape comes within SCENE_CLEARANCE of the world (draws, not
#: evaluations: proposals that put the hand through the table are not made).
SCENE_TRIES = 16

SCENE_REASON = f"a link within {SCENE_CLEARANCE * 1e3:g} mm of the scene (table or obstacle)"


@dataclass
class Candidate:
    """One evaluated posture."""

    x: np.ndarray  # posture vector
    preshape: str
    score: float
    valid: bool
    reason: str
    grasp: Grasp | None = None
    closure: object | None = None  # a fragile candidate's Closure (for :meth:`handplanner.starts.Starts.slide`)
    pose: pin.SE3 | None = None  # ... and its hand pose


class Problem:
    """Everything the search needs about one hand and one object."""

    def __init__(self, obj, hand: Hand, mu: float, preshapes: list[str], rank_by: "str | TaskWrenchSpace" = "qm_bf",
                 world=None, approach=None, robust: bool = True):
        """``obj`` (:class:`handplanner.GraspObject`), ``hand``, the contact
        friction ``mu`` (resolved by the caller), the preshapes searched and
        what ranks the grasps: a measure of MEASURES or a resolved
        :class:`handplanner.tws.TaskWrenchSpace` (about the object's centre
        of mass; :func:`resolve_rank_by`). ``world``: a
        :class:`handplanner.world.World` every link keeps SCENE_CLEARANCE
        from (at the open preshape, the pregrasp, the sweep to the grasp,
        the grasp and the squeeze); ``approach``: with a world, the
        :class:`handplanner.approach.Approach` the hand's approach axis
        (world frame) must lie in. ``robust``: the search maximises and
        ranks by the robust score (ROBUST_SHIFT), else by the measure alone."""
        self.approach = approach
        self.robust = bool(robust)
        # the hand's approach axis in the object frame is R @ approach_axis;
        # in the world frame R_ow @ R @ approach_axis
        self.rotation_object_to_world = None if world is None else np.asarray(world.transform_object_to_world)[:3, :3]
        self.transform_object_to_world = None if world is None else pin.SE3(np.asarray(world.transform_object_to_world))
        # the table as (n, d) in the object frame (free: n . x >= d), for the
        # proposals' cheap checks; None without one
        self.plane = None if world is None else world.plane_in_object_frame()
        # the world's parts: a distance query each, and the transform that
        # puts the hand in the part's frame (the query's geometry at identity)
        self.world_parts = [] if world is None else [
            (HandObjectDistance(hand, geom), pin.SE3(np.linalg.inv(T_po))) for _, geom, T_po in world.collision_geometries()]
        self.obj = obj
        self.hand = hand
        self.mu = mu
        self.ows = ObjectWrenchSpace.from_mesh(obj, mu=0.5, mass=obj.mass)
        # the task wrench space that ranks the grasps (None: the measure's own)
        self.tws = None if isinstance(rank_by, str) else rank_by
        self.measure = "qm" if self.tws is not None else rank_by
        if self.tws is not None:
            self.ranking = dict(self.tws.description)
        elif rank_by == "qm_bf":
            self.ranking = dict(tws_from_ows(self.ows).description)
        else:
            self.ranking = {"kind": rank_by}
        self.distance = HandObjectDistance(hand, obj)
        self.geom_finger, self.geom_tip, self.geom_tip_side = hand.finger_geometries
        self.preshapes = {n: hand.preshape(n) for n in preshapes}
        self.abduction = [f.abduction for f in hand.fingers]
        self.axes = np.asarray(obj.principal_axes, float)
        self.extents = np.asarray(obj.extents, float)
        self.com = np.asarray(obj.center_of_mass, float)
        self.centres = {n: self._centre_table(n) for n in self.preshapes}
        self.q_index = np.array([hand.joint_index(j) for j in hand.joint_names])
        self.approach_axis = np.asarray(hand.approach, float) / np.linalg.norm(hand.approach)
        self.execution = Execution(obj, hand, self.distance, self.q_index, self.tws,
                                   up=None if world is None else world.up_in_object_frame)
        # the thumb's joints, and the links with geometry it carries (its link contacts' labels)
        k = self.thumb_index = next((k for k, f in enumerate(hand.fingers) if f.name == hand.thumb), None)
        self.thumb_joints = hand.fingers[k].joints if k is not None else ()
        self.thumb_links = {hand.geometry_links[i] for i in np.flatnonzero(self.geom_finger == k)} if k is not None else set()

    # posture vector: [d (3), roll, x offset (3), depth, aperture, abduction offsets (n_fingers),
    #                  start offsets (one per joint, hand.joint_names)]
    def random_posture(self, rng: np.random.Generator, directions: np.ndarray, name: str) -> np.ndarray:
        """A random posture about one of ``directions``; in a scene, the first
        of up to SCENE_TRIES draws whose open preshape keeps SCENE_CLEARANCE
        from the world (the last one drawn when none does)."""
        x = self._draw(rng, directions, name)
        for _ in range(SCENE_TRIES - 1 if self.world_parts else 0):
            if self.approach_allowed(x[:3] / np.linalg.norm(x[:3])) and \
                    self.world_gap(self.preshape_for(name, x).q(), self.pose(name, x)) >= SCENE_CLEARANCE:
                break
            x = self._draw(rng, directions, name)
        return x

    def approach_allowed(self, d: np.ndarray) -> bool | np.ndarray:
        """Whether approach direction ``d`` (object frame; (3,), or (n, 3)
        for an (n,) array) is one the approach allows (always without one)."""
        d = np.asarray(d, float)
        if self.approach is None:
            return True if d.ndim == 1 else np.ones(len(d), bool)
        allowed = self.approach.contains(d @ self.rotation_object_to_world.T)
        return bool(allowed) if d.ndim == 1 else allowed

    def _draw(self, rng: np.random.Generator, directions: np.ndarray, name: str) -> np.ndarray:
        d = directions[rng.integers(len(directions))] + 0.15 * rng.normal(size=3)
        d /= np.linalg.norm(d)
        roll = rng.uniform(-math.pi, math.pi)
        offset = rng.normal(size=3) * 0.1 * self.extents
        depth = rng.uniform(*DEPTH_RANGE) * float(np.max(self.extents))
        aperture = self.centres[name][2] + 0.15 * rng.normal()
        abd = rng.normal(size=len(self.hand.fingers)) * 0.15
        return np.concatenate([d, [roll], offset, [depth, aperture], abd, np.zeros(len(self.hand.joint_names))])

    def warm_up(self) -> None:
        """Run every compiled kernel of a search once, so that numba compiles
        (or loads from its cache) before the time budget's clock starts: the
        closing of one posture per preshape, drawn from a generator of its
        own (the search's random sequence is untouched), and every quality
        on a fixed force-closure grasp (four contacts in a tetrahedron about
        the centre of mass). Before numba's first compilation (no cache
        yet) this says so on the ``handplanner`` logger (INFO)."""
        _announce_compilation(os.environ.get("NUMBA_CACHE_DIR")
                              or str(Path(__file__).resolve().parent / "__pycache__"))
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

    def posture_of(self, name: str, T: pin.SE3, q: np.ndarray, opening: float) -> np.ndarray:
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
        """Whether posture x came from a start of :mod:`handplanner.starts`
        (it carries start offsets, :meth:`posture_of`)."""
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
        ts = np.linspace(0.0, ps.closing_range, 41)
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

    def world_distances(self, q: np.ndarray, T: pin.SE3) -> np.ndarray:
        """Each hand geometry's distance [m] (at ``q``, placed by ``T`` =
        transform_hand_to_object) to the nearest of the world's table and
        obstacles (inf without a world; negative: penetration)."""
        d = np.full(len(self.geom_finger), math.inf)
        for dist, T_po_inv in self.world_parts:
            np.minimum(d, dist.compute(q, T_po_inv * T), out=d)
        return d

    def world_gap(self, q: np.ndarray, T: pin.SE3) -> float:
        """The smallest distance [m] from any hand geometry to the world
        (:meth:`world_distances`)."""
        return float(np.min(self.world_distances(q, T), initial=math.inf))

    def close(self, ps: Preshape, T: pin.SE3, power: bool) -> tuple[Preshape, Closure]:
        """The closing of preshape ``ps`` at pose T (:func:`close_fingers`);
        in a scene, a finger that closes to within SCENE_CLEARANCE of the
        table or an obstacle is held back at its start (as a finger that
        meets nothing is left open) and the others close again, up to one
        finger fewer each time: the preshape that closed, and its closure."""
        fingers = self.hand.fingers
        for attempt in range(len(fingers)):
            closure = close_fingers(self.hand, self.obj, ps, T, self.mu, distance=self.distance, use_links=power,
                                    wrap=WRAP_STAGES if power else 0)
            if not self.world_parts or attempt == len(fingers) - 1:
                break
            near = self.fingers_near_world(ps, closure.q, T)
            if not near:  # all clear, or a part that holding a finger back cannot clear (the palm)
                break
            held = {j for k in near for j in fingers[k].joints}
            ps = dataclasses.replace(ps, closing={j: 0 if j in held else c for j, c in ps.closing.items()})
        return ps, closure

    def fingers_near_world(self, ps: Preshape, q: np.ndarray, T: pin.SE3) -> set[int] | None:
        """The closing fingers (indices in hand.fingers) with a link within
        SCENE_CLEARANCE of the world at configuration q; None when a part
        that does not close (the palm, a finger held at its start) is."""
        near = {int(k) for k in self.geom_finger[self.world_distances(q, T) < SCENE_CLEARANCE]}
        closing = {k for k, f in enumerate(self.hand.fingers) if any(ps.closing.get(j) for j in f.joints)}
        return near if near <= closing else None

    def scene_penalty(self, postures: list, T: pin.SE3) -> float | None:
        """None when every posture keeps SCENE_CLEARANCE from the world (or
        there is none), else how far the worst one falls short [m] (> 0)."""
        if not self.world_parts:
            return None
        gap = min(self.world_gap(q, T) for q in postures)
        return None if gap >= SCENE_CLEARANCE else SCENE_CLEARANCE - min(gap, 0.0)

    def _clipped(self, values: dict) -> np.ndarray:
        """q of joint values clipped to the joint limits (a squeeze's targets lie past them)."""
        hand = self.hand
        return hand.configuration({j: float(np.clip(x, hand.lower_q[hand.joint_index(j)], hand.upper_q[hand.joint_index(j)]))
                                   for j, x in values.items()})

    def evaluate(self, name: str, x: np.ndarray) -> Candidate:
        hand, obj = self.hand, self.obj
        ps = self.preshape_for(name, x)
        T = self.pose(name, x)
        if self.approach is not None and not self.approach_allowed(T.rotation @ self.approach_axis):
            return Candidate(x, name, -11.0, False, "approach outside the allowed directions")
        # the open preshape must not touch the object anywhere (on a non-convex
        # mesh a negative distance is a witness of contact, not a depth)
        d0 = self.distance.compute(ps.q(), T, max_distance=0.005)
        if np.min(d0) <= 0.0:
            return Candidate(x, name, -10.0 + float(np.min(d0)), False, "preshape collides")
        short = self.scene_penalty([ps.q()], T)
        if short is not None:
            return Candidate(x, name, -10.0 - short, False, SCENE_REASON)
        power = self.preshapes[name].kind == "power"
        ps, closure = self.close(ps, T, power)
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
        short = self.scene_penalty([closure.q], T)
        if short is not None:
            return Candidate(x, name, -4.0 - short, False, SCENE_REASON)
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
        execution = self.execution.synthesise(closure, ps, T)
        if isinstance(execution, tuple):  # force closure the hand cannot realise
            # steer toward grasps that need less: the share of the needed
            # force (or torque) that the hand's limit covers, in (0, 1]
            reason, covered = execution
            return Candidate(x, name, -2.0 + 0.5 * covered + 0.5 * min(q_bf.lower, 1.0), False, reason)
        if self.world_parts:
            # the pregrasp, SWEEP postures on the way from it to the grasp, the squeeze
            q_pre, q_sq = self._clipped(execution["pregrasp"]), self._clipped(execution["squeeze"])
            short = self.scene_penalty(
                [q_pre, q_sq] + [q_pre + (closure.q - q_pre) * (k + 1) / (SWEEP + 1) for k in range(SWEEP)], T)
            if short is not None:
                return Candidate(x, name, -2.0 - short, False, SCENE_REASON)
        depth = execution.pop("squeeze_depth")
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
            transform_object_to_world=self.transform_object_to_world,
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
        grasp.qualities["contact_spread"] = self.spread(closure, T, ROBUST_SHIFT)
        grasp.qualities["squeeze_depth"] = depth
        grasp.qualities["robust"] = robust = self.robust_quality(grasp.qualities)
        return Candidate(x, name, robust if self.robust else score, True, "valid", grasp)

    def robust_quality(self, qualities: dict) -> float:
        """The robust score of a grasp's ``qualities``: its measure, times
        ROBUST_PENALTY when its ``contact_spread`` (the largest normal turn
        [rad] of a fingertip contact under ROBUST_SHIFT) passes
        MAX_CONTACT_SPREAD, and times ROBUST_PENALTY when its
        ``squeeze_depth`` (the least depth [m] of a squeeze target past
        its contact) is below MIN_SQUEEZE_DEPTH."""
        value = qualities[self.measure]
        if qualities["contact_spread"] > MAX_CONTACT_SPREAD:
            value *= ROBUST_PENALTY
        if qualities["squeeze_depth"] < MIN_SQUEEZE_DEPTH:
            value *= ROBUST_PENALTY
        return value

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

    def spread(self, closure, T: pin.SE3, shift: float = FRAGILE_SHIFT) -> float:
        """Largest normal spread [rad] of the closure's fingertip-sphere
        contacts under a pose error of ``shift`` [m] (0 without any)."""
        names = [f.name for f in self.hand.fingers]
        c = closure.contacts
        rows = [i for i, lab in enumerate(c.labels) if lab in names and lab not in closure.tip_links]
        if not rows:
            return 0.0
        centres = self.hand.fingertip_positions(closure.q, T)[[names.index(c.labels[i]) for i in rows]]
        return float(np.max(contact_spread(self.obj, centres, c.normals[rows], shift)))

    def finalise(self, grasp: Grasp, hull: bool) -> Grasp:
        """Every quality at full precision for a returned grasp."""
        c, r, ows = grasp.contacts, self.ows.reference, self.ows
        exact = qm_bf(c, ows)
        grasp.qualities = {
            "contact_spread": grasp.qualities["contact_spread"],
            "squeeze_depth": grasp.qualities["squeeze_depth"],
            "qm_bf": exact.lower,
            "inscribed_ball": inscribed_ball(c, r).lower,
            "inscribed_ball_torque_scaled": inscribed_ball(c, r, torque_scale=self.obj.longest_axis).lower,
            "epsilon_l1": epsilon_l1(c, r).lower,
        }
        if hull:  # the exact measure (Fig. 7 level 2): ~0.1 s a grasp
            grasp.qualities["qm_bf_hull"] = qm_bf(c, ows, method="hull").lower
        if self.tws is not None:
            grasp.qualities["qm"] = qm(c, self.tws).lower
        grasp.qualities["robust"] = self.robust_quality(grasp.qualities)
        grasp.tws = dict(self.ranking)
        grasp.force_closure = exact.force_closure
        return grasp
