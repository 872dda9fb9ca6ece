"""Reproduce docs/grasp.png: the DLR Hand II wrapping the bundled bottle (power preshape).

    python docs/grasp_picture.py docs/grasp.png        # the sim extra and Debian's chromium

Plans deterministically (seed 0, power preshape, 2000 candidates, ample time budget),
replays the grasps in MuJoCo (simulate.rerank: holding grasps ranked first), takes rank 1,
checks it held in all 6 push directions, and screenshots the project's meshcat viewer
(handplanner.viz.show + viz.screenshot, headless Chromium) from a chosen camera.
"""
import sys

import numpy as np

from handplanner import plan, simulate, viz
from handplanner.hand import Hand
from handplanner.objects import GraspObject

OUT = sys.argv[1] if len(sys.argv) > 1 else "grasp.png"
OBJECT, SEED, RANK = "bottle", 0, 1
AZ, EL, DIST, FOV = 235.0, 28.0, 1.9, 35.0  # camera: azimuth from +x toward +y, elevation [deg];
# distance in diagonals of the scene's box; vertical field of view [deg] (meshcat's default 75 distorts)

obj, hand = GraspObject.load(OBJECT), Hand.load("dlr_hand_ii")
grasps = simulate.rerank(plan(obj, hand, 10, time_budget=600, seed=SEED, preshapes=["power"], evaluations=2000))
g = grasps[RANK - 1]
assert g.simulation["held"] and g.simulation["held_directions"] == 6, g.simulation

viewer = viz.show([g], obj=obj, hand=hand, animate=False)
try:
    # orbit target: the centre of the box around the object and the hand's links;
    # camera distance from that box's diagonal
    d = viewer._hand(hand)
    T = g.transform_hand_to_object.homogeneous
    links = np.array([(T @ M)[:3, 3] for M in d.placements(hand.configuration(g.joint_values))])
    pts = np.vstack([links, np.asarray(obj.mesh.vertices)])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    S = np.eye(4)
    S[:3, 3] = -0.5 * (lo + hi)
    viewer.vis.set_transform(S)
    diag = float(np.linalg.norm(hi - lo))
    az, el = np.radians(AZ), np.radians(EL)
    w = DIST * diag * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    # meshcat's camera sits in the y-up three.js frame of /Cameras/default/rotated: (x, y, z) -> (x, z, -y)
    viewer.vis["/Cameras/default/rotated/<object>"].set_property("position", [w[0], w[2], -w[1]])
    viewer.vis["/Cameras/default/rotated/<object>"].set_property("fov", FOV)
    viz.screenshot(viewer.url(), OUT, size=(800, 600))
finally:
    viewer.close()
sim = g.simulation
print(f"wrote {OUT}: {OBJECT} seed {SEED} rank {RANK} of {len(grasps)}, QM_BF {g.quality:.4f}, "
      f"held {sim['held']} ({sim['held_directions']}/6 directions); contacts "
      + ", ".join(f"{k} {v}" for k, v in g.contacts_per_finger().items()))
