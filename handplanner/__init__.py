"""handplanner: grasp planning for multi-fingered hands with QM_BF.

The public API is small; everything else lives in its own module:

- :class:`Contacts`: contact points, outward normals and friction (``handplanner.contacts``).
- ``handplanner.wrench``: support functions of grasp wrench spaces (pure, vectorised).
- ``handplanner.quality``: inscribed ball, QM_BF, L1 epsilon, GWS volume, force closure.
- ``handplanner.ows``: :class:`ObjectWrenchSpace`, the paper's task wrench space.
- ``handplanner.tws``: :class:`TaskWrenchSpace`, any task wrench space (ball, OWS,
  gravity, tool forces, torques, unions) for ``quality.qm``.
- :class:`Hand` (``handplanner.hand``): a URDF hand loaded with Pinocchio;
  its distances to an object in ``handplanner.distance``.
- :class:`GraspObject` (``handplanner.objects``): an object mesh with mass properties
  and its stable poses.
- :class:`World` (``handplanner.world``): a table, obstacles and the object's pose in
  them (``World.on_table(obj, pose_index)``); ``handplanner.clearance`` measures
  a hand's distance to them.
- :func:`plan` (``handplanner.planner``): ranked, distinct, valid grasps -> :class:`Grasp`
  (a :class:`PlanResult`; the search's internals in :class:`PlanOptions`).
- :func:`optimise_forces` (``handplanner.forces``): contact forces over the
  exact friction cones (an SOCP) -> :class:`ForceResult`.
- ``handplanner.simulate``: grasps replayed in MuJoCo (DexGraspBench's
  force-closure test) -> :class:`SimulationResult`, and :func:`rerank` of a
  plan by holding (the ``sim`` extra).
- ``handplanner.generated``: seeded irregular benchmark objects
  (:func:`irregular`, :func:`irregular_set`, ``scan_like``).

Names are imported lazily so that ``import handplanner`` stays cheap.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_LAZY = {
    "Contacts": "handplanner.contacts",
    "QualityResult": "handplanner.quality",
    "ObjectWrenchSpace": "handplanner.ows",
    "TaskWrenchSpace": "handplanner.tws",
    "Hand": "handplanner.hand",
    "HandRef": "handplanner.hand_ref",
    "Grasp": "handplanner.grasp",
    "plan": "handplanner.planner",
    "PlanResult": "handplanner.planner",
    "PlanOptions": "handplanner.planner",
    "rerank": "handplanner.simulate",
    "GraspObject": "handplanner.objects",
    "World": "handplanner.world",
    "optimise_forces": "handplanner.forces",
    "ForceResult": "handplanner.forces",
    "SimulationResult": "handplanner.simulate",
    "irregular": "handplanner.generated",
    "irregular_set": "handplanner.generated",
    "HandplannerError": "handplanner.errors",
    "InputError": "handplanner.errors",
    "MeshError": "handplanner.errors",
    "HandDescriptionError": "handplanner.errors",
    "SimulationError": "handplanner.errors",
}
_SUBMODULES = {"world", "clearance", "stable_poses", "contacts", "wrench", "quality", "ows", "tws", "forces", "errors", "objects", "generated",
               "urdf", "description", "describe", "hand", "hand_ref", "distance", "closing", "reach", "proposals",
               "grasp", "candidates", "starts", "execution", "planner", "decomposition", "simulate", "viz", "plots",
               "paper", "batch", "database"}

__all__ = sorted(_LAZY) + sorted(_SUBMODULES)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    if name in _SUBMODULES:
        return importlib.import_module(f"handplanner.{name}")
    raise AttributeError(f"module 'handplanner' has no attribute {name!r}")
