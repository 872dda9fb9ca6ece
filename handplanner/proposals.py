"""Contact-first grasp proposals: antipodal chords on an object's surface.

A hand with an opposed thumb holds an object between the thumb and the
fingers: two contact regions on opposite sides, each pushing into the other
along the grasp axis. Such a grasp is force closure with a margin when both
contacts lie in each other's friction cones (the antipodal condition of
Nguyen, used by Dex-Net's and GPD's samplers) and robust when the surface
around each contact is smooth on the scale of a pose error.

:func:`antipodal_chords` finds such pairs on any closed mesh before any hand
is placed: surface points p_1 (area-weighted, outward normal n_1), rays from
p_1 into the object along -n_1 tilted within the friction cone, the ray's
exit p_2 with normal n_2 (the local thickness, so on a non-convex object the
chord spans one part: a knob, a handle, a body; and past a thin wall the
next exit, across the cavity: a bowl's or a glass's far side), kept when

- the chord is antipodal: angle(a, -n_1) <= ``cone`` and angle(a, n_2) <=
  ``cone`` for the axis a = (p_2 - p_1) / |p_2 - p_1|;
- its width w = |p_2 - p_1| fits the hand: ``width_range``;
- both ends are smooth for a fingertip of radius ``tip_radius``: the
  contact spread under a shift of ``shift``
  (:func:`handplanner.closing.contact_spread`) stays within ``max_spread``.

The planner (:mod:`handplanner.planner`) turns a chord into a hand pose
whose thumb-to-fingers axis lies along a, with the grasp centre on the
chord, and closes the fingers from there (contacts are then where the
closing finds them, checked as every other candidate is).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .closing import contact_spread
from .contacts import tangent_basis
from .errors import InputError


@dataclass(frozen=True)
class Chords:
    """Antipodal chords of an object (object frame, SI units).

    Attributes:
        start, end: (n, 3) chord ends on the surface [m].
        start_normals, end_normals: (n, 3) outward unit normals there.
        width: (n,) chord lengths [m].
        cosine: (n,) the worse of the two ends' cos(angle(a, -+n)): 1 is
            exactly antipodal.
        samples: how many surface points were tried.
    """

    start: np.ndarray
    end: np.ndarray
    start_normals: np.ndarray
    end_normals: np.ndarray
    width: np.ndarray
    cosine: np.ndarray
    samples: int

    def __len__(self) -> int:
        return len(self.width)

    @property
    def axes(self) -> np.ndarray:
        """(n, 3) unit chord directions, start to end."""
        return (self.end - self.start) / self.width[:, None]


def antipodal_chords(
    obj,
    n_samples: int = 2048,
    *,
    width_range: tuple[float, float] = (0.01, 0.12),
    cone: float = math.radians(20.0),
    tip_radius: float = 0.0,
    shift: float = 0.004,
    max_spread: float = math.radians(15.0),
    tilts: int = 2,
    layers: int = 2,
    seed: int | np.random.Generator = 0,
) -> Chords:
    """Antipodal, hand-sized, smooth chords of ``obj`` (see the module).

    Args:
        obj: a :class:`handplanner.GraspObject`.
        n_samples: surface points drawn (area-weighted).
        width_range: (least, largest) chord length [m].
        cone: largest angle [rad] between the chord and either end's inward
            (start) or outward (end) normal; below the friction cone's
            half angle atan(mu) so that the squeeze has margin.
        tip_radius: fingertip radius [m] for the smoothness test (the sphere
            centres sit ``tip_radius`` off the surface).
        shift, max_spread: the smoothness test's pose error [m] and largest
            normal change [rad].
        tilts: rays per surface point: the first along -n_1, the others
            tilted by a random angle within ``cone``.
        layers: exits per ray: 1 takes the first (the local thickness);
            2 also the exit after the ray re-enters (across a cavity: a
            bowl's or a glass's far wall, the gap between two knobs).
        seed: seed or numpy Generator (the same seed gives the same chords).

    Returns:
        :class:`Chords`, every chord once per direction (start and end
        swapped give the same chord reversed: both are kept, since which end
        the thumb takes matters to a hand).
    """
    lo, hi = (float(v) for v in width_range)
    if not (0.0 <= lo < hi):
        raise InputError(f"antipodal_chords: width_range={width_range!r} must be (least, largest) with 0 <= least < largest")
    if not (0.0 < cone < math.pi / 2):
        raise InputError(f"antipodal_chords: cone={cone!r} must be an angle in (0, pi/2) rad")
    if int(n_samples) < 1 or int(tilts) < 1:
        raise InputError(f"antipodal_chords: n_samples={n_samples!r} and tilts={tilts!r} must be >= 1")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    p, n = obj.sample_surface(int(n_samples), seed=rng)
    k = int(tilts)
    P = np.repeat(p, k, axis=0)
    N = np.repeat(n, k, axis=0)
    # ray directions: -n, and -n tilted by up to `cone` (uniform on the cap)
    e1, e2 = tangent_basis(-N)
    tilt = np.arccos(1.0 - rng.random(len(P)) * (1.0 - math.cos(cone)))
    tilt[::k] = 0.0
    phi = rng.uniform(0.0, 2.0 * math.pi, len(P))
    d = (np.cos(tilt)[:, None] * -N
         + np.sin(tilt)[:, None] * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2))
    eps = 1e-5
    # the exits: where the ray leaves the object (a surface crossed from
    # inside, facing along the ray); past a thin wall (a bowl's, a glass's)
    # the ray re-enters and leaves again, and each exit up to ``layers`` is a
    # chord (the wall itself, then the whole vessel across)
    start_idx, qs, ms = [], [], []
    origin = P - eps * N
    travelled = np.zeros(len(P))
    alive = np.ones(len(P), dtype=bool)
    for _ in range(int(layers)):
        rows = np.flatnonzero(alive)
        if not len(rows):
            break
        hit, t, q, m = obj.ray_cast(origin[rows], d[rows])
        exit_ = hit & (np.einsum("ij,ij->i", np.nan_to_num(m), d[rows]) > 0.0)
        alive[rows[~exit_]] = False
        rows, t, q, m = rows[exit_], t[exit_], q[exit_], m[exit_]
        travelled[rows] += t
        start_idx.append(rows)
        qs.append(q)
        ms.append(m)
        # on to the next entry: the next surface along the ray, seen from outside
        hit, t2, q2, m2 = obj.ray_cast(q + eps * d[rows], d[rows])
        entry = hit & (np.einsum("ij,ij->i", np.nan_to_num(m2), d[rows]) < 0.0) & (travelled[rows] + t2 <= hi)
        alive[rows[~entry]] = False
        rows, t2, q2 = rows[entry], t2[entry], q2[entry]
        travelled[rows] += eps + t2 + eps
        origin[rows] = q2 + eps * d[rows]
    src = np.concatenate(start_idx) if start_idx else np.zeros(0, dtype=int)
    P, N, d = P[src], N[src], d[src]
    q = np.vstack(qs) if qs else np.zeros((0, 3))
    m = np.vstack(ms) if ms else np.zeros((0, 3))
    width = np.linalg.norm(q - P, axis=1)
    ok = (width >= lo) & (width <= hi)
    c1 = np.einsum("ij,ij->i", d, -N)
    c2 = np.einsum("ij,ij->i", m, d)
    ok &= (c1 >= math.cos(cone) - 1e-12) & (c2 >= math.cos(cone))
    idx = np.flatnonzero(ok)
    if len(idx):
        s1 = contact_spread(obj, P[idx] + tip_radius * N[idx], N[idx], shift)
        s2 = contact_spread(obj, q[idx] + tip_radius * m[idx], m[idx], shift)
        idx = idx[(s1 <= max_spread) & (s2 <= max_spread)]
    start, end = P[idx], q[idx]
    ns, ne = N[idx], m[idx]
    w = np.linalg.norm(end - start, axis=1)
    cos = np.minimum(c1[idx], c2[idx])
    # both directions of every chord
    return Chords(
        start=np.vstack([start, end]), end=np.vstack([end, start]),
        start_normals=np.vstack([ns, ne]), end_normals=np.vstack([ne, ns]),
        width=np.concatenate([w, w]), cosine=np.concatenate([cos, cos]), samples=int(n_samples),
    )
