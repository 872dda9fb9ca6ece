"""Reproduction of the paper's Fig. 4: which measures agree with intuition.

Cases (all on boxes, grasps of four fingertip contacts, mu = 0.5):

- A / B: the same grasp on the same bar, torques about the centre of mass
  (A) and about another point inside the bar (B).
- A / C: the same grasp configuration centred on the centre of mass (A) and
  moved toward one end of the bar (C).
- D / E: a grasp on a cube and the same grasp and cube scaled by 2.
- F / G: the same grasp on a compact box (F) and on a long bar (G).

Run ``python -m handplanner.paper`` (or ``handplanner fig4``) for the table.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .contacts import Contacts
from .ows import ObjectWrenchSpace
from .quality import gws_volume, inscribed_ball, qm_bf

MU = 0.5

#: The paper's rows (Fig. 4), for the printed comparison.
PAPER_ROWS = {
    "inscribed_ball": ("A >= B", "A >= C", "D <= E", "F = G"),
    "inscribed_ball_torque_scaled": ("A >= B", "A >= C", "D = E", "F >= G"),
    "gws_volume": ("A = B", "A = C", "D < E", "F = G"),
    "human_intuition": ("A = B", "A > C", "D = E", "F > G"),
}

#: The GWS volume is a sampled inner-polytope estimate (see gws_volume): its
#: noise between bodies of equal volume is several per cent.
VOLUME_RTOL = 0.15

MEASURES = ("inscribed_ball", "inscribed_ball_torque_scaled", "gws_volume", "qm_bf_ellipsoid", "qm_bf_hull")


@dataclass
class Case:
    """One grasp situation: contacts, its object's box and torque reference."""

    name: str
    extents: np.ndarray  # box size [m], centred at the origin (its centre of mass)
    contacts: Contacts
    reference: np.ndarray


def _box_grasp(extents, offset_x: float = 0.0, spread: float = 0.4) -> Contacts:
    """Two fingertips on the +y face, two on the -y face, spread along x."""
    ex, ey, _ = np.asarray(extents, dtype=float) / 2
    dx = spread * min(ex, ey * 2.0)
    dz = 0.3 * ey
    pos = np.array(
        [
            [offset_x - dx, ey, dz],
            [offset_x + dx, ey, -dz],
            [offset_x - dx, -ey, -dz],
            [offset_x + dx, -ey, dz],
        ]
    )
    nrm = np.array([[0, 1.0, 0], [0, 1.0, 0], [0, -1.0, 0], [0, -1.0, 0]])
    return Contacts(pos, nrm, MU)


def cases() -> dict[str, Case]:
    """The seven situations of the paper's Figs. 2 and 3."""
    bar = np.array([0.20, 0.05, 0.05])
    cube = np.array([0.05, 0.05, 0.05])
    compact = np.array([0.06, 0.05, 0.05])
    long_bar = np.array([0.24, 0.05, 0.05])
    grasp_a = _box_grasp(bar)
    ref_b = np.array([0.07, 0.015, -0.01])
    grasp_d = _box_grasp(cube)
    grasp_f = _box_grasp(compact)
    return {
        "A": Case("A", bar, grasp_a, np.zeros(3)),
        "B": Case("B", bar, grasp_a, ref_b),
        "C": Case("C", bar, _box_grasp(bar, offset_x=0.065), np.zeros(3)),
        "D": Case("D", cube, grasp_d, np.zeros(3)),
        "E": Case("E", 2 * cube, grasp_d.scaled(2.0), np.zeros(3)),
        "F": Case("F", compact, grasp_f, np.zeros(3)),
        "G": Case("G", long_bar, grasp_f, np.zeros(3)),
    }


def evaluate(case: Case, volume_directions: int = 1500) -> dict[str, float]:
    """Every measure of Fig. 4 (and QM_BF) for one case."""
    import trimesh

    box = trimesh.creation.box(case.extents)
    ows = ObjectWrenchSpace.from_mesh(box, mu=MU, samples="faces", reference=case.reference)
    longest = float(np.max(case.extents))  # Pollard: the longest object axis
    return {
        "inscribed_ball": inscribed_ball(case.contacts, case.reference).value,
        "inscribed_ball_torque_scaled": inscribed_ball(case.contacts, case.reference, torque_scale=longest).value,
        "gws_volume": gws_volume(case.contacts, case.reference, n_directions=volume_directions, seed=0),
        "qm_bf_ellipsoid": qm_bf(case.contacts, ows, method="ellipsoid").value,
        "qm_bf_hull": qm_bf(case.contacts, ows, method="hull").value,
    }


def relation(a: float, b: float, rtol: float) -> str:
    """'=', '>' or '<' between two values, '=' within relative rtol."""
    if abs(a - b) <= rtol * max(abs(a), abs(b), 1e-300):
        return "="
    return ">" if a > b else "<"


PAIRS = (("A", "B"), ("A", "C"), ("D", "E"), ("F", "G"))


def table(values: dict[str, dict[str, float]] | None = None) -> tuple[dict, str]:
    """Relations per measure and a printable table."""
    if values is None:
        values = {name: evaluate(case) for name, case in cases().items()}
    rtol = {"gws_volume": VOLUME_RTOL}
    rows = {}
    for m in MEASURES:
        rows[m] = tuple(f"{x} {relation(values[x][m], values[y][m], rtol.get(m, 1e-4))} {y}" for x, y in PAIRS)
    lines = [
        f"Fig. 4 of the paper, reproduced (relations; '=' within 1e-4 relative, "
        f"volume within {VOLUME_RTOL:.0%}: a sampled estimate)",
        "",
    ]
    head = f"{'measure':32s}" + "".join(f"{'fig.' + str(2 if i < 2 else 3):>12s}" for i in range(4))
    lines.append(head + "   paper")
    for m in MEASURES:
        paper = PAPER_ROWS.get(m, PAPER_ROWS["human_intuition"] if m.startswith("qm_bf") else ())
        lines.append(f"{m:32s}" + "".join(f"{r:>12s}" for r in rows[m]) + "   " + ", ".join(paper))
    lines.append(f"{'human intuition (paper)':32s}" + "".join(f"{r:>12s}" for r in PAPER_ROWS["human_intuition"]))
    lines.append("")
    lines.append("values:")
    lines.append(f"{'case':6s}" + "".join(f"{m:>30s}" for m in MEASURES))
    for name, vals in values.items():
        lines.append(f"{name:6s}" + "".join(f"{vals[m]:30.9g}" for m in MEASURES))
    ab = abs(values["A"]["qm_bf_ellipsoid"] - values["B"]["qm_bf_ellipsoid"]) / values["A"]["qm_bf_ellipsoid"]
    de = abs(values["D"]["qm_bf_ellipsoid"] - values["E"]["qm_bf_ellipsoid"]) / values["D"]["qm_bf_ellipsoid"]
    lines.append("")
    lines.append(
        f"QM_BF (ellipsoid) moves by {ab:.2%} when the reference point moves (A/B) "
        f"and by {de:.1e} (relative) under scaling (D/E); QM_BF (hull) is exact."
    )
    return rows, "\n".join(lines)


def main() -> None:
    """Print the Fig. 4 table."""
    print(table()[1])


if __name__ == "__main__":
    main()
