"""Speed of the hand's hot paths (one core).  Run: python benchmarks/bench_hand.py

Targets (issue 3): fingertip forward kinematics <= 20 us per configuration;
full hand-object distance check (every hand collision geometry vs one object,
a ~10k-triangle mesh) <= 200 us per configuration.
"""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin
import trimesh

from handplanner import GraspObject
from handplanner.hand import Hand
from handplanner.distance import HandObjectDistance


def per_call_us(fn, args_list, repeat: int = 3) -> float:
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        for a in args_list:
            fn(*a)
        best = min(best, (time.perf_counter() - t) / len(args_list))
    return best * 1e6


def main() -> None:
    rng = np.random.default_rng(0)
    rows = []
    meshes = {
        "uv-sphere r=5cm": trimesh.creation.uv_sphere(radius=0.05, count=[72, 72]),
        "cylinder r=4cm": trimesh.creation.cylinder(radius=0.04, height=0.15, sections=2500),
        "non-convex (2 boxes)": trimesh.util.concatenate(
            [trimesh.creation.box([0.08, 0.08, 0.08]).subdivide().subdivide().subdivide(),
             trimesh.creation.box([0.03, 0.03, 0.16]).subdivide().subdivide().subdivide()]),
        "torus R=5cm r=2cm": trimesh.creation.torus(0.05, 0.02, major_sections=100, minor_sections=50),
        "mug (library, subdivided)": GraspObject.load("mug").mesh.subdivide(),
    }
    for name in ["dlr_hand_ii", "allegro_right"]:
        hand = Hand.load(name)
        T = pin.SE3(pin.rpy.rpyToMatrix(0.1, 0.2, 0.3), np.array([0.1, 0.0, 0.2]))
        qs = [(rng.uniform(hand.lower_q, hand.upper_q), T) for _ in range(2000)]
        rows.append((name, "fingertip_positions (FK, all tips)", per_call_us(hand.fingertip_positions, qs), 20))
        rows.append((name, "fingertip_jacobians", per_call_us(hand.fingertip_jacobians, qs[:500]), None))
        rows.append((name, "self_collision", per_call_us(hand.self_collision, [(q,) for q, _ in qs[:300]]), None))
        # hand-object: the object in front of the palm, fingers closing on it
        ps = hand.preshape("power")
        for mname, mesh in meshes.items():
            query = HandObjectDistance(hand, mesh)
            query.compute(ps.q(), pin.SE3.Identity(), 0.01)  # compile the kernels outside the timing
            centre = np.array([0.06, 0.0, 0.12])
            pose = pin.SE3(np.eye(3), centre).inverse()  # transform_hand_to_object
            cases = [(ps.q_at(t), pose, 0.01) for t in np.linspace(0, 1.2, 200)]
            us = per_call_us(query.compute, cases)
            d = np.array([query.compute(*c) for c in cases])
            near, inter = np.mean(np.sum(d < 0.01, axis=1)), np.mean(np.sum(d <= 0.0, axis=1))
            rows.append((name, f"object distances, {mname} ({len(mesh.faces)} tris, convex={query.convex}, "
                               f"{near:.1f} < max_distance, {inter:.1f} intersecting)", us, 200))
            if query.convex:  # without EPA for intersecting boxes/cylinders
                fast = HandObjectDistance(hand, mesh, penetration=False)
                fast.compute(ps.q(), pin.SE3.Identity(), 0.01)
                rows.append((name, "  same, penetration=False", per_call_us(fast.compute, cases), 200))
    print(f"{'hand':<14} {'operation':<96} {'us/config':>10} {'target':>7}")
    for hand_name, op, us, target in rows:
        tgt = f"<= {target}" if target else ""
        print(f"{hand_name:<14} {op:<96} {us:>10.1f} {tgt:>7}")


if __name__ == "__main__":
    main()
