"""What a hand controller needs to execute a grasp: pregrasp, squeeze, forces.

For a valid closure (force closure, every check of
:mod:`handplanner.candidates` passed) :class:`Execution` synthesises the
contact forces (the grasp force optimisation over the exact friction cones,
:func:`handplanner.forces.optimise_forces`), the squeeze (a balanced
internal force deep inside the cones, scaled to the hand's preload), the
joint torques tau = sum_i J_i^T f_i, the squeeze's joint stiffness K and
targets q + K^-1 tau and the pregrasp, or says why the hand cannot realise
the grasp.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from .forces import disturbance_wrenches, optimise_forces
from .hand import Hand, Preshape
from .tws import has_magnitudes as task_has_magnitudes
from .tws import vertices as task_vertices

__all__ = ["Execution"]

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
#: The squeeze (the grasp's internal force) stays within this share of the
#: friction coefficient at every contact (tan of the force's angle from the
#: normal <= SQUEEZE_FRICTION * mu): the margin that execution errors use up.
SQUEEZE_FRICTION = 0.5
#: ... and within this share where the grasp allows it (else within
#: SQUEEZE_FRICTION): a squeeze deeper in its cones keeps more margin for a
#: friction lower than modelled (bench_robust.py, friction x 0.6).
SQUEEZE_FRICTION_PREFERRED = 0.35
#: The pregrasp opens each finger this far back along its closing motion
#: [rad of joint travel], or to the preshape when that is not clear.
PREGRASP_OPENING = 0.3
#: Gravity [m/s^2].
GRAVITY = 9.81
#: In a scene (the object's weight known, the task to lift it), the preload
#: is at most this many times the object's weight m g (the hand's
#: ``squeeze_force`` caps it; 15 m g is the DLR Hand II's 15 N at 0.1 kg,
#: DexGraspBench's test mass). A preload of 15 N turns a light object in
#: the fingers while they close (irregular-5015, 17 g, lying on a table:
#: 16-39 deg, none of its 4 grasps lifts it; at a quarter of the preload
#: 5-10 deg, all 4 lift).
PRELOAD_PER_WEIGHT = 15.0
#: Each contact's squeeze target lies at least this far [m] past the
#: contact, along the object's inward normal: the joints of a finger whose
#: contact would lie closer at the hand's ``joint_stiffness`` are softened
#: (the same torques, a deeper target), so that a pose error of the
#: object's size does not lift the finger off (the execution errors of
#: bench_robust: 5 mm and 5 deg move a contact about 7 mm).
SQUEEZE_DEPTH = 0.007
#: ... but a joint keeps at least this share of its ``joint_stiffness``.
MIN_STIFFNESS_SHARE = 0.25


class Execution:
    """The execution synthesis for one hand and one object.

    Args:
        obj: the :class:`handplanner.GraspObject` (its mass and centre of mass).
        hand: the :class:`handplanner.Hand` (its limits, stiffness, squeeze force).
        distance: the hand-object :class:`handplanner.distance.HandObjectDistance`
            (the pregrasp must be clear of the object).
        q_index: rows of q of ``hand.joint_names``.
        tws: the ranking task wrench space, or None; one of stated
            magnitudes (:func:`handplanner.tws.has_magnitudes`) adds its
            wrenches to the disturbances the forces balance.
        up: in a world with gravity (a scene), the world's upward unit
            vector in the object frame (:attr:`handplanner.World.up_in_object_frame`);
            None in free space. With it the object's weight w_g = (-m g up,
            0) (about the centre of mass) is known, and the squeeze
            carries it (the hand lifts the object with it); the preload is
            then at most PRELOAD_PER_WEIGHT m g.
    """

    def __init__(self, obj, hand: Hand, distance, q_index: np.ndarray, tws=None, up=None) -> None:
        self.hand = hand
        self.distance = distance
        self.q_index = q_index
        self.com = np.asarray(obj.center_of_mass, float)
        self.disturbances = disturbance_wrenches(float(obj.mass), FORCE_MARGIN)
        self.weight = None  # the weight wrench on the object (6,), when gravity's direction is known
        if up is not None:
            up = np.asarray(up, float) / np.linalg.norm(up)
            self.weight = np.concatenate([-float(obj.mass) * GRAVITY * up, np.zeros(3)])
        if tws is not None and task_has_magnitudes(tws):
            # ... and the task: the grasp exerts each of its wrenches t at the
            # stated magnitude, i.e. balances the disturbance -t (not for the
            # scale-free spaces, a ball and the OWS, whose QM is relative)
            self.disturbances = np.vstack([self.disturbances, -task_vertices(tws.moved(self.com))])
        self.disturbance = float(np.linalg.norm(self.disturbances[0, :3]))  # N, each of the 6
        self.stiffness = np.array([hand.joint_stiffness[j] for j in hand.joint_names])
        self.tau_max = np.array([hand.torque_limits[j] for j in hand.joint_names])
        # the preload: the squeeze's largest contact force (in a scene, scaled to the weight)
        self.preload = hand.squeeze_force
        if up is not None:
            self.preload = min(hand.squeeze_force, PRELOAD_PER_WEIGHT * float(obj.mass) * GRAVITY)
        self.f_min = max(MIN_NORMAL_FORCE, MIN_NORMAL_SHARE * self.preload)

    def synthesise(self, closure, ps: Preshape, T: pin.SE3) -> dict | tuple[str, float]:
        """What a hand controller needs to execute a grasp, or why it cannot
        (the reason, and the share of the needed force the hand covers).

        The contact forces: the grasp force optimisation
        (:func:`handplanner.forces.optimise_forces`) over the exact friction
        cones, balancing FORCE_MARGIN times the object's weight along each
        of the 6 axis directions, every contact loaded with at least
        ``f_min`` (MIN_NORMAL_FORCE, MIN_NORMAL_SHARE), within the hand's
        ``max_finger_force`` and joint torque limits, least maximum contact
        force. The squeeze forces: a balanced internal force (G f = 0, the
        same force optimisation with no disturbance) within
        SQUEEZE_FRICTION_PREFERRED of the friction coefficient where the
        grasp allows it, else within SQUEEZE_FRICTION, every contact loaded
        with ``f_min``,
        scaled up to the preload (the hand's ``squeeze_force``; in a scene
        at most PRELOAD_PER_WEIGHT m g), within the torque and joint limits; in a scene (``up`` given) plus the forces
        that carry the weight (G f_w = -w_g inside the friction cones, least
        maximal force), the sum within the hand's force and torque limits.
        The joint torques tau = sum_i J_i^T f_i
        (contact-point Jacobians, mimics folded in); the squeeze's joint
        stiffness K (:meth:`squeeze_stiffness`: the hand's, softened on a
        finger whose target would lie less than SQUEEZE_DEPTH past its
        contact) and targets q + K^-1 tau, within the joint limits except for a joint at a limit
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
        # and SQUEEZE_FRICTION_PREFERRED of the friction coefficient at most
        # where the grasp allows it, else SQUEEZE_FRICTION. A squeeze
        # that leans on the edge of its cones slips under the millimetre
        # errors of execution and turns the object while the fingers close
        # (MuJoCo, DexGraspBench's test: 30-50 deg on the first generated
        # objects when the squeeze was the mean of the disturbance solutions,
        # whose forces used 20-26 deg of the 27 deg cones)
        for share in (SQUEEZE_FRICTION_PREFERRED, SQUEEZE_FRICTION):
            squeeze = self._squeeze(closure, J, share)
            if not isinstance(squeeze[0], str):
                break
        else:
            return squeeze  # why the squeeze within SQUEEZE_FRICTION fails
        forces, tau, stiffness, depth, q_squeeze = squeeze
        q_pre = ps.q_at({n: max(0.0, t - PREGRASP_OPENING) for n, t in closure.t.items()})
        if np.min(self.distance.compute(q_pre, T, max_distance=0.005)) <= 0.0 or hand.self_collision(q_pre):
            q_pre = ps.q()  # clear of the object: checked before closing
        return {
            "pregrasp": hand.joint_values(q_pre),
            "squeeze": hand.joint_values(q_squeeze),
            "contact_forces": forces,
            "joint_torques": {j: float(v) for j, v in zip(hand.joint_names, tau)},
            "joint_stiffness": {j: float(v) for j, v in zip(hand.joint_names, stiffness)},
            "squeeze_depth": float(np.min(depth)),
            "forces": {"max_force": float(res.max_force),
                       "squeeze_force": float(np.max(np.linalg.norm(forces, axis=1))),
                       "disturbance": self.disturbance,
                       "min_normal_force": self.f_min, "elapsed": float(res.elapsed)},
        }

    def _squeeze(self, closure, J: np.ndarray, share: float) -> tuple:
        """The squeeze within ``share`` of the friction coefficient
        (:meth:`synthesise`): (forces, torques, stiffness, depths, q), or
        (why not, the share of the needed force the hand covers)."""
        hand, c = self.hand, closure.contacts
        sq = optimise_forces(c.positions, c.normals, share * np.asarray(c.mu, float), self.com,
                             np.zeros((1, 6)), f_min=self.f_min, f_max=hand.max_finger_force, jacobians=J,
                             tau_max=self.tau_max, joint_names=hand.joint_names)
        if not sq.feasible:
            return f"squeeze needs more than {share:.0%} of the friction: {sq.reason}", 0.5
        forces = np.asarray(sq.forces, float)
        tau = np.asarray(sq.torques, float)
        largest = float(np.max(np.linalg.norm(forces, axis=1)))
        scale = max(1.0, self.preload / largest) if largest > 0 else 1.0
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
        if self.weight is not None:
            # in a scene: the squeeze also carries the weight, f = s f_int + f_w
            # with G f_w = -w_g (the hand lifts with it; the table takes the
            # weight until then), f_w inside the friction cones (the sum
            # stays inside: the cones are convex), the preload s lowered
            # (not below the balanced minimum, s = 1) where the sum would
            # pass the hand's force or torque limits. Within half the
            # friction (as the internal force) no fingertip grasp of the DLR
            # Hand II carries the lying bottle (0.75 kg) within its 30 N; at
            # the full friction 3 do, and all 3 lift it in MuJoCo, where the
            # 5 grasps of a squeeze without the weight all slipped.
            lift = optimise_forces(c.positions, c.normals, c.mu, self.com,
                                   self.weight[None], f_min=0.0, f_max=hand.max_finger_force, jacobians=J,
                                   tau_max=self.tau_max, joint_names=hand.joint_names)
            if not lift.feasible:
                return f"cannot carry the weight: {lift.reason}", 0.5
            f_w, tau_w = np.asarray(lift.forces, float), np.asarray(lift.torques, float)

            def within(k: float) -> bool:
                over = np.isfinite(self.tau_max) & (np.abs(k * tau + tau_w) > self.tau_max + 1e-9)
                return not over.any() and float(np.max(np.linalg.norm(k * forces + f_w, axis=1))) \
                    <= hand.max_finger_force + 1e-9

            if not within(scale):
                if not within(1.0):
                    return "squeeze and weight beyond the hand's force or torque limits", 0.5
                a, b = 1.0, scale  # the limits hold on an interval of s (norms of affine maps are convex)
                for _ in range(30):
                    a, b = ((a + b) / 2, b) if within((a + b) / 2) else (a, (a + b) / 2)
                scale = a
            forces, tau = scale * forces + f_w, scale * tau + tau_w
        else:
            forces, tau = scale * forces, scale * tau
        stiffness = self.squeeze_stiffness(J, c.normals, forces, tau, q, lo, hi)
        target = q + tau / stiffness
        # how far each contact's target lies past it, at that stiffness [m]
        depth = _target_depths(c.normals, J, tau, stiffness)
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
        return forces, tau, stiffness, depth, q_squeeze

    def squeeze_stiffness(self, J: np.ndarray, normals: np.ndarray, forces: np.ndarray, tau: np.ndarray,
                          q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """The joint stiffness [N m/rad] of the squeeze, by joint.

        At the hand's stiffness K the squeeze's targets move contact i by
        d_i = -n_i . J_i K^-1 tau into the object (J_i its (3, nv) contact
        Jacobian, n_i its outward normal): a lightly loaded finger, or one
        pushing along its length, by a millimetre or less, and it lets go
        when the object sits that much further from it. Each contact asks
        for the share s_i = clip(max(d_i / SQUEEZE_DEPTH, |f_i| / max_k
        |f_k|), MIN_STIFFNESS_SHARE, 1) of K: a contact carrying the
        squeeze's largest force keeps its finger's stiffness (softening a
        heavily loaded finger lets a thin object turn in the hand: the
        torus in MuJoCo, 85 % of noise trials held at K, 57 % by the depth
        alone). A joint takes the largest share its contacts ask for (a
        joint that moves no contact keeps K), and no less than keeps its
        target within the joint's limits. The torques are unchanged, so the
        forces at the nominal pose are too; the targets lie deeper by (1/s
        - 1) K^-1 tau.
        """
        K = self.stiffness
        depth = _target_depths(normals, J, tau, K)
        f = np.linalg.norm(forces, axis=1)
        share = np.clip(np.maximum(depth / SQUEEZE_DEPTH, f / max(float(f.max()), 1e-12)), MIN_STIFFNESS_SHARE, 1.0)
        moves = np.linalg.norm(J, axis=1) > 1e-9  # (k, nv): contact i moves with joint j
        s = np.where(moves, share[:, None], 0.0).max(axis=0)
        s[~moves.any(axis=0)] = 1.0
        # within the joint limits (a joint at a limit pushing into its stop keeps K)
        room = np.where(tau > 0, hi - q, q - lo)
        free = (np.abs(tau) > 1e-12) & (room > 1e-6)
        need = np.zeros_like(s)
        need[free] = np.abs(tau[free]) / (K[free] * room[free])
        s = np.where(free, np.maximum(s, np.minimum(need, 1.0)), 1.0)
        return K * s


def _target_depths(normals: np.ndarray, J: np.ndarray, tau: np.ndarray, stiffness: np.ndarray) -> np.ndarray:
    """How far [m] each contact's squeeze target lies past it into the
    object at the joint ``stiffness``: d_i = -n_i . J_i K^-1 tau (n_i the
    outward normal, J_i the contact's (3, nv) Jacobian)."""
    return -np.einsum("ij,ijk,k->i", np.asarray(normals, float), J, tau / stiffness)
