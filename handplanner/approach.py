"""From where the hand may come: approach directions in the world frame.

A grasp's approach direction is the hand's ``approach`` axis (out of the
palm's inner face, the way the hand moves onto the object) in the world
frame. An :class:`Approach` says which directions a robot can use:

- ``"top"``: from above, the direction within 60 deg of straight down;
- ``"side"``: from the side, within 30 deg of the horizontal;
- ``"top|side"``: either (every direction but those rising more than 30
  deg above the horizontal), the default on a table;
- ``"X,Y,Z:DEG"``: within DEG degrees of the direction (X, Y, Z) (world
  frame, normalised), e.g. ``"1,0,-1:30"``.

``Approach.contains(d)`` is vectorised over directions (n, 3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import InputError

DOWN = np.array([0.0, 0.0, -1.0])


@dataclass(frozen=True)
class Approach:
    """A set of approach directions (world frame).

    Attributes:
        spec: the string it was parsed from.
        cones: (axis (3,), half-angle [rad]) pairs: a direction is allowed
            when it lies within one of them.
        side: the largest elevation above or below the horizontal [rad] of
            the "side" directions (None: none).
    """

    spec: str
    cones: tuple = ()
    side: float | None = None

    def contains(self, directions) -> np.ndarray:
        """Whether each unit direction (n, 3) or (3,) is allowed."""
        d = np.asarray(directions, float)
        one = d.ndim == 1
        d = np.atleast_2d(d)
        ok = np.zeros(len(d), bool)
        for axis, angle in self.cones:
            ok |= d @ axis >= math.cos(angle) - 1e-12
        if self.side is not None:
            ok |= np.abs(d[:, 2]) <= math.sin(self.side) + 1e-12
        return ok[0] if one else ok


def parse(spec: "str | Approach | None") -> Approach:
    """An :class:`Approach` from "top", "side", "top|side" or "X,Y,Z:DEG"
    (parts joined by "|" are alternatives)."""
    if isinstance(spec, Approach):
        return spec
    if spec is None:
        spec = "top|side"
    if not isinstance(spec, str) or not spec.strip():
        raise InputError(f"approach={spec!r}: give 'top', 'side', 'top|side' or 'X,Y,Z:DEG'")
    cones, side = [], None
    for part in (p.strip() for p in spec.split("|")):
        if part == "top":
            cones.append((DOWN, math.radians(60.0)))
        elif part == "side":
            side = math.radians(30.0)
        else:
            try:
                vec, deg = part.split(":")
                v = np.array([float(x) for x in vec.split(",")])
                angle = math.radians(float(deg))
            except ValueError:
                raise InputError(f"approach={spec!r}: {part!r} is not 'top', 'side' or 'X,Y,Z:DEG'") from None
            if v.shape != (3,) or not np.all(np.isfinite(v)) or np.linalg.norm(v) == 0:
                raise InputError(f"approach={spec!r}: {vec!r} is not a direction X,Y,Z")
            if not 0.0 < angle <= math.pi:
                raise InputError(f"approach={spec!r}: the angle {deg} must be in (0, 180] degrees")
            cones.append((v / np.linalg.norm(v), angle))
    return Approach(spec, tuple(cones), side)
