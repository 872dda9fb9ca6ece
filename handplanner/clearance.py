"""How far the hand is from the world: every link's distance to the table and the obstacles.

``clearance(hand, world, q, transform_hand_to_object)`` places the hand's
collision geometries (Pinocchio's placements at ``q``) in the object frame
and asks coal for the signed distance of each to each part of a
:class:`~handplanner.world.World` (the table as a coal ``Halfspace``, the
obstacles as their coal geometries), returning the smallest per part.
It is the exact check a plan in a scene is verified with.
"""

from __future__ import annotations

import math

import numpy as np


def clearance(hand, world, q, transform_hand_to_object) -> dict[str, float]:
    """The smallest distance [m] from any of the hand's collision geometries
    (at configuration ``q``, the hand placed by ``transform_hand_to_object``)
    to each of the world's parts ("table" and the obstacles' names), by
    coal; negative: the penetration depth."""
    import coal
    import pinocchio as pin

    q = hand.as_q(q)
    T_ho = np.asarray(getattr(transform_hand_to_object, "homogeneous", transform_hand_to_object), float)
    pin.forwardKinematics(hand.model, hand.data, q)
    pin.updateGeometryPlacements(hand.model, hand.data, hand.collision_model, hand.collision_data)
    req, out = coal.DistanceRequest(), {}
    req.enable_signed_distance = True
    for name, geom, T_po in world.collision_geometries():
        tf_part = coal.Transform3s(T_po[:3, :3], T_po[:3, 3])
        best = math.inf
        for g, M in zip(hand.collision_model.geometryObjects, hand.collision_data.oMg):
            T_go = T_ho @ M.homogeneous
            res = coal.DistanceResult()
            d = coal.distance(g.geometry, coal.Transform3s(T_go[:3, :3], T_go[:3, 3]), geom, tf_part, req, res)
            best = min(best, float(d))
        out[name] = best
    return out
