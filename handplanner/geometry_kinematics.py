"""Forward kinematics of a hand's collision geometries, as arrays for numba.

:func:`geometry_kinematics` turns a Pinocchio model into the arrays that
:func:`handplanner._distance_kernels.fk_geometries` needs (joint tree,
types, axes, placements, mimic couplings, geometry placements): the model
side of that compiled kernel.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from handplanner._distance_kernels import fk_geometries

__all__ = ["geometry_kinematics"]


def geometry_kinematics(model: pin.Model, collision_model: pin.GeometryModel, mimics: dict,
                        lower_q: np.ndarray, upper_q: np.ndarray):
    """Arrays for :func:`fk_geometries` (forward kinematics of the collision
    geometries in numba, without reading poses out of Pinocchio one by one),
    or None when the model has a joint this cannot reproduce.

    Every joint is a 1-DOF revolute or prismatic joint (mimics included:
    value ``mult * q[src] + offset``, ``mimics[name] = (src, mult, offset)``);
    its axis is probed from Pinocchio's own kinematics and the result checked
    against Pinocchio's geometry placements at random configurations in
    [lower_q, upper_q] (1e-10).
    """
    m, d = model, model.createData()
    nj = m.njoints
    jparent = np.zeros(nj, np.int64)
    jtype = np.zeros(nj, np.int64)  # 0 universe, 1 revolute, 2 prismatic
    jaxis = np.zeros((nj, 3))
    jR = np.tile(np.eye(3), (nj, 1, 1))
    jp = np.zeros((nj, 3))
    jq = np.zeros(nj, np.int64)
    jmult = np.ones(nj)
    joff = np.zeros(nj)
    name_q = {m.names[j]: m.joints[j].idx_q for j in range(1, nj)}
    q0 = np.zeros(m.nq)
    pin.forwardKinematics(m, d, q0)
    M0 = [pin.SE3(x) for x in d.oMi]
    for j in range(1, nj):
        jm = m.joints[j]
        jparent[j] = m.parents[j]
        jR[j] = m.jointPlacements[j].rotation
        jp[j] = m.jointPlacements[j].translation
        if jm.shortname() == "JointModelMimic":
            src, mult, off = mimics.get(m.names[j], (None, 1.0, 0.0))
            if src not in name_q or mult == 0.0:
                return None
            jq[j], jmult[j], joff[j] = name_q[src], mult, off
        elif jm.nq == 1 and jm.nv == 1:
            jq[j] = jm.idx_q
        else:
            return None
        q1 = q0.copy()
        q1[jq[j]] = 1.0
        pin.forwardKinematics(m, d, q1)
        # joint motion at q0 and q1: jointPlacement^-1 * oMi[parent]^-1 * oMi[j]
        L0 = m.jointPlacements[j].inverse() * M0[m.parents[j]].inverse() * M0[j]
        L1 = m.jointPlacements[j].inverse() * d.oMi[m.parents[j]].inverse() * d.oMi[j]
        w = pin.log3(L0.rotation.T @ L1.rotation)
        dp = L1.translation - L0.translation
        if np.linalg.norm(w) > 1e-9:
            jtype[j], jaxis[j] = 1, w / jmult[j]
        elif np.linalg.norm(dp) > 1e-12:
            jtype[j], jaxis[j] = 2, dp / jmult[j]
        else:
            return None
    gos = collision_model.geometryObjects
    gjoint = np.array([g.parentJoint for g in gos], np.int64)
    gR = np.array([g.placement.rotation for g in gos]).reshape(-1, 3, 3)
    gp = np.array([g.placement.translation for g in gos]).reshape(-1, 3)
    kin = (jparent, jtype, jaxis, jR, jp, jq, jmult, joff, gjoint, gR, gp)
    # check against Pinocchio
    rng = np.random.default_rng(12345)
    gd = pin.GeometryData(collision_model)
    n = len(gos)
    for _ in range(5):
        q = rng.uniform(lower_q, upper_q)
        pin.updateGeometryPlacements(m, d, collision_model, gd, q)
        Rs, cs = np.empty((n, 3, 3)), np.empty((n, 3))
        fk_geometries(q, *kin, np.eye(3), np.zeros(3), Rs, cs)
        for i in range(n):
            if not (np.allclose(Rs[i], gd.oMg[i].rotation, rtol=0, atol=1e-10)
                    and np.allclose(cs[i], gd.oMg[i].translation, rtol=0, atol=1e-10)):
                return None
    return kin
