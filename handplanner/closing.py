"""Contact generation: close each finger along its preshape until it touches.

From a hand pose relative to the object and a preshape, every finger moves
along the preshape's closing motion q(t) = clip(start + t * closing) until
its fingertip sphere touches the object surface (the signed distance from
the sphere's centre to the surface equals the tip radius, found on a grid of
t, between grid steps by conservative advancement where the sphere may
graze a corner (:func:`_first_touch`), and refined by bisection to
``resolution`` of fingertip travel) or a joint limit stops it (such a
finger is left at its preshape, out of the way). A
touching fingertip's contact is the closest surface point
to its sphere's centre; its normal is the direction from that point to the
centre (:func:`contact_normals`): the face normal on a face, the touching
sphere's normal on an edge or a vertex. When the link that carries the
sphere touches first (a distal link wider than its fingertip), the contact
is that link's closest-point pair with the object, labelled with the link.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from .contacts import Contacts, tangent_basis
from .errors import InputError
from .hand import Hand, Preshape

#: Grid steps along the closing motion before bisection.
GRID_STEPS = 24
#: A fingertip that passes a corner between two grid steps is found by
#: halving the interval up to GRAZE_DEPTH times (1/32 of a step: a few
#: tenths of a millimetre of travel), the path taken GRAZE_ARC times as
#: long as its chord (:func:`_first_touch`).
GRAZE_DEPTH = 5
GRAZE_ARC = 1.1
#: Contact tolerance: a fingertip touches when its gap is at most this [m].
TOUCH_TOLERANCE = 2e-4
#: A fingertip more than this deep inside the object is a failed closing
#: (it started inside, or crossed a thin wall between grid steps) [m].
MAX_TIP_GAP = 1e-3


def geometry_surface_points(geometry_object, placement: pin.SE3, n: int = 128) -> np.ndarray:
    """Deterministic points on a collision geometry's surface (in the frame of
    ``placement``): spheres, cylinders, capsules and boxes analytically, a mesh
    by its vertices."""
    import coal

    g = geometry_object.geometry
    k = np.arange(n) + 0.5
    u, v = (k / n), (k * 0.6180339887498949) % 1.0  # a low-discrepancy pair
    if isinstance(g, coal.Sphere):
        z = 1 - 2 * u
        rho = np.sqrt(1 - z * z)
        pts = g.radius * np.stack([rho * np.cos(2 * np.pi * v), rho * np.sin(2 * np.pi * v), z], axis=1)
    elif isinstance(g, (coal.Cylinder, coal.Capsule)):
        th = 2 * np.pi * v
        pts = np.stack([g.radius * np.cos(th), g.radius * np.sin(th), g.halfLength * (2 * u - 1)], axis=1)
    elif isinstance(g, coal.Box):
        h = np.asarray(g.halfSide, float)
        face = (np.arange(n) % 6)
        axis, sign = face // 2, np.where(face % 2 == 0, 1.0, -1.0)
        pts = np.stack([(2 * u - 1) * h[0], (2 * v - 1) * h[1], (2 * ((u + v) % 1.0) - 1) * h[2]], axis=1)
        pts[np.arange(n), axis] = sign * h[axis]
    elif hasattr(g, "num_points") and g.num_points > 0 and hasattr(g, "points"):
        pts = np.asarray(g.points(), float)
    elif hasattr(g, "vertices"):
        pts = np.asarray(g.vertices(), float) * np.asarray(geometry_object.meshScale)
    else:
        pts = np.zeros((0, 3))
    return pts @ placement.rotation.T + placement.translation


def contact_normals(query: np.ndarray, closest: np.ndarray, signed_distance: np.ndarray,
                    surface_normals: np.ndarray) -> np.ndarray:
    """Physical contact normals (n, 3), outward unit vectors.

    A convex body touching the surface at ``closest`` (its nearest point on
    the object to ``query``: a fingertip sphere's centre, or a link's point
    nearest to the object) pushes along the line between them, so the
    contact normal is n = s (q - c) / |q - c| with s = -1 when q is inside
    the object. On a face's interior that is the face normal; on an edge or
    a vertex it is the normal of the sphere that touches there, not the
    mean of the adjacent faces' normals (which would make an edge look like
    a wide, well-placed contact). Where q lies on the surface (|q - c| <=
    1e-9 m) the surface's ``surface_normals`` (pseudo-normals) are kept.
    """
    d = np.asarray(query, float) - np.asarray(closest, float)
    dist = np.linalg.norm(d, axis=1)
    out = np.array(surface_normals, dtype=float, copy=True)
    off = dist > 1e-9
    sign = np.where(np.asarray(signed_distance)[off] < 0.0, -1.0, 1.0)
    out[off] = d[off] / dist[off, None] * sign[:, None]
    return out


def contact_spread(obj, centres: np.ndarray, normals: np.ndarray, shift: float, directions: int = 4) -> np.ndarray:
    """How fragile fingertip contacts are: the largest angle [rad] between
    each contact normal and the normal the same sphere would have after a
    small pose error.

    Each sphere centre c_i (n, 3) is shifted by ``shift`` [m] along
    ``directions`` tangent directions t_k (evenly spaced around the contact
    normal n_i); the shifted sphere's contact normal is the direction from
    its closest surface point to its centre (:func:`contact_normals`), and
    the spread is max_k angle(n_i, n_ik). On a smooth surface of radius rho
    it is about shift / (rho + tip radius); on an edge or a vertex, or on a
    rim thinner than the shift, it is large: such a contact's force
    direction changes abruptly with a millimetre of error, where the
    friction cone (atan(mu), 27 deg for mu = 0.5) is what holds the object.
    """
    angles, _ = spread_directions(obj, centres, normals, shift, directions)
    return angles.max(axis=1) if len(angles) else np.zeros(0)


def spread_directions(obj, centres: np.ndarray, normals: np.ndarray, shift: float,
                      directions: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """The angles of :func:`contact_spread` per shift direction: (n, k)
    angles [rad] between each normal n_i and the shifted sphere's n_ik, and
    the (n, k, 3) unit tangent directions t_k of the shifts (evenly spaced
    around n_i)."""
    c = np.asarray(centres, float).reshape(-1, 3)
    n = np.asarray(normals, float).reshape(-1, 3)
    if len(c) == 0:
        return np.zeros((0, directions)), np.zeros((0, directions, 3))
    e1, e2 = tangent_basis(n)
    ang = 2.0 * np.pi * np.arange(directions) / directions
    t = np.cos(ang)[None, :, None] * e1[:, None, :] + np.sin(ang)[None, :, None] * e2[:, None, :]
    q = (c[:, None, :] + shift * t).reshape(-1, 3)
    closest, surface_normals, sd = obj.closest_points(q)
    m = contact_normals(q, closest, sd, surface_normals).reshape(len(c), directions, 3)
    cosines = np.clip(np.einsum("ikj,ij->ik", m, n), -1.0, 1.0)
    return np.arccos(cosines), t


def slide_off_edges(obj, centres: np.ndarray, normals: np.ndarray, radii: np.ndarray, shift: float,
                    max_spread: float, directions: int = 8, steps: tuple[float, ...] = (1.0, 1.75, 2.5),
                    test_directions: int = 4, target_spread: float | None = None
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fingertip spheres moved off the edges they rest on.

    A contact is fragile when its spread (:func:`contact_spread`, over
    ``test_directions`` tangents, each shift ``shift`` [m]: the planner's
    test) exceeds ``max_spread`` [rad]. A fragile sphere moves away from
    where its normal turns: along u = -sum_k a_k t_k over ``directions``
    tangents t_k, a_k the angle the shift t_k turns the
    normal by, projected onto the tangent plane; it is tried ``steps`` x
    ``shift`` along u and put back onto the surface (centre p + r n', p the
    closest surface point, n' the contact normal there), and the first
    trial whose own spread is within ``target_spread`` (default
    ``max_spread``; less keeps a margin from the edge) is kept, else the
    first within ``max_spread``. Contacts that are not fragile stay.

    Args:
        obj: a :class:`handplanner.GraspObject` (closest points, object frame).
        centres: (n, 3) sphere centres [m], touching the surface.
        normals: (n, 3) their contact normals (outward, unit).
        radii: (n,) sphere radii [m].

    Returns:
        (n, 3) centres, (n, 3) normals, and (n,) bool: True where the
        contact is robust (it was, or its slide found a spot that is);
        False where no step did (that sphere is returned unmoved).
    """
    c = np.asarray(centres, float).reshape(-1, 3).copy()
    n = np.asarray(normals, float).reshape(-1, 3).copy()
    if int(directions) < 1 or int(test_directions) < 1:
        raise InputError(f"slide_off_edges: directions ({directions}) and test_directions "
                         f"({test_directions}) must be at least 1")
    r = np.broadcast_to(np.asarray(radii, float).reshape(-1) if np.ndim(radii) else float(radii), (len(c),))
    ok = contact_spread(obj, c, n, shift, test_directions) <= max_spread
    target = max_spread if target_spread is None else float(target_spread)
    fragile = np.flatnonzero(~ok)
    angles, t = spread_directions(obj, c[fragile], n[fragile], shift, directions)
    for row, i in enumerate(fragile):
        u = -(angles[row] @ t[row])
        u -= (u @ n[i]) * n[i]
        if np.linalg.norm(u) < 1e-9:
            continue
        trial = c[i] + np.outer(np.asarray(steps, float) * shift, u / np.linalg.norm(u))
        p, pn, sd = obj.closest_points(trial)
        n_new = contact_normals(trial, p, sd, pn)
        moved = p + r[i] * n_new
        spread = contact_spread(obj, moved, n_new, shift, test_directions)
        good = spread <= max_spread
        if good.any():
            # the first step within the target (a margin from the edge), else the first that passes
            k = int(np.argmax(spread <= target)) if np.any(spread <= target) else int(np.argmax(good))
            c[i], n[i], ok[i] = moved[k], n_new[k], True
    return c, n, ok


def _link_contact(distance, obj, q: np.ndarray, transform_hand_to_object: pin.SE3,
                  i: int) -> tuple[np.ndarray, np.ndarray, float]:
    """Contact of collision geometry ``i`` from its closest-point pair with
    the object (:meth:`HandObjectDistance.nearest_points`): the point on the
    object, the normal from it toward the link (:func:`contact_normals`) and
    the gap [m]."""
    on_link, c, gap = distance.nearest_points(q, transform_hand_to_object, i)
    _, pseudo, _ = obj.closest_points(c[None])
    return c, contact_normals(on_link[None], c[None], np.array([gap]), pseudo)[0], gap


def link_spheres(geometry_object, spacing: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """Spheres for fast approximate clearances of a collision geometry (in
    its own frame): centres (m, 3) [m] and radii (m,) [m]; the clearance of
    the geometry from an object is about min(signed distance of the centres
    - radii). A sphere is itself; a capsule or cylinder is spheres of its
    radius along its axis at most s = ``spacing`` apart (its side is
    outside them by at most r - sqrt(r^2 - s^2 / 4), 0.9 mm for r = 13.5
    mm and s = 1 cm); a box is a grid of points on its faces
    at most ``spacing`` apart, radius 0 (a sample: a surface point is within
    ``spacing`` / sqrt(2) of one); a mesh is its vertices, radius 0.
    """
    import coal

    g = geometry_object.geometry
    if isinstance(g, coal.Sphere):
        return np.zeros((1, 3)), np.array([g.radius])
    if isinstance(g, (coal.Cylinder, coal.Capsule)):
        n = max(2, int(math.ceil(2 * g.halfLength / spacing)) + 1)
        z = np.linspace(-g.halfLength, g.halfLength, n)
        return np.stack([np.zeros(n), np.zeros(n), z], axis=1), np.full(n, g.radius)
    if isinstance(g, coal.Box):  # a grid on each face, radius 0
        h = np.asarray(g.halfSide, float)
        pts = []
        for k in range(3):
            i, j = [a for a in range(3) if a != k]
            u = np.linspace(-h[i], h[i], int(math.ceil(2 * h[i] / spacing)) + 1)
            v = np.linspace(-h[j], h[j], int(math.ceil(2 * h[j] / spacing)) + 1)
            uu, vv = np.meshgrid(u, v, indexing="ij")
            for sign in (-1.0, 1.0):
                face = np.zeros((uu.size, 3))
                face[:, i], face[:, j], face[:, k] = uu.ravel(), vv.ravel(), sign * h[k]
                pts.append(face)
        pts = np.vstack(pts)
        return pts, np.zeros(len(pts))
    pts = geometry_surface_points(geometry_object, pin.SE3.Identity())
    return pts, np.zeros(len(pts))


@dataclass
class Closure:
    """The result of closing a preshape at one hand pose.

    Attributes:
        q: final configuration (Pinocchio order).
        t: closing parameter reached by each finger [rad of joint travel].
        touching: finger names whose tip touches the object.
        contacts: their contacts (object frame), or None when none touches.
        gaps: per finger, sphere-to-surface gap at the end [m] (<= tolerance
            for touching fingers).
        link_contacts: per finger whose first touch was another of its links
            (a phalanx), that link's name; "palm" when the palm touches; and
            fingers whose tip ends more than 1 mm inside the object.
        tip_links: per touching finger whose fingertip touches with the link
            that carries its sphere (not the sphere), that link's name: the
            contact is labelled with it.
    """

    q: np.ndarray
    t: dict[str, float]
    touching: tuple[str, ...]
    contacts: Contacts | None
    gaps: dict[str, float]
    link_contacts: dict[str, str] = None
    tip_links: dict[str, str] = field(default_factory=dict)


def _first_touch(tip, resolution: float, a: float, b: float, g_a: float, g_b: float,
                 c_a: np.ndarray, c_b: np.ndarray, depth: int = 0) -> tuple[float, float] | None:
    """Where a fingertip first touches between two closing steps a < b that
    are both clear (gaps g_a, g_b > resolution, tip centres c_a, c_b), as a
    bracket (clear, touching) of t, or None when it stays clear.

    Conservative advancement: the signed distance is 1-Lipschitz in the
    centre, so over a path of length s the gap stays above (g_a + g_b - s) / 2;
    an interval where that bound can fall to the resolution is halved
    (left half first), up to GRAZE_DEPTH times. The path length is the
    chord |c_b - c_a| times GRAZE_ARC (a step turns the joints by a few
    hundredths of a radian: the arc is within a fraction of a percent of its
    chord). ``tip(t)`` gives the fingertip's gap and centre with this
    finger at t (the tip only: its links are checked on the grid and at the
    end, as before)."""
    s = GRAZE_ARC * float(np.linalg.norm(c_b - c_a))
    if 0.5 * (g_a + g_b - s) > resolution or depth >= GRAZE_DEPTH:
        return None
    m = 0.5 * (a + b)
    g, c = tip(m)
    if g <= resolution:
        return a, m
    left = _first_touch(tip, resolution, a, m, g_a, g, c_a, c, depth + 1)
    if left is not None:
        return left
    return _first_touch(tip, resolution, m, b, g, g_b, c, c_b, depth + 1)


def close_fingers(
    hand: Hand,
    obj,
    preshape: Preshape,
    transform_hand_to_object: pin.SE3,
    mu: float,
    resolution: float = TOUCH_TOLERANCE,
    distance=None,
    use_links: bool = False,
    wrap: int = 0,
    resting: frozenset = frozenset(),
) -> Closure:
    """Close every finger of ``preshape`` until its tip touches ``obj``.

    Args:
        hand: the hand.
        obj: a :class:`handplanner.GraspObject` (its surface queries are used).
        preshape: start configuration and closing directions.
        transform_hand_to_object: pose of the hand's root frame in the object frame.
        mu: friction coefficient of the contacts.
        resolution: bisection stops when a tip's gap is within this [m].
        distance: optional :class:`handplanner.distance.HandObjectDistance` of this
            hand and object; with it a finger also stops when another of its
            links (a phalanx) touches first, reported in ``link_contacts``.
        use_links: a power grasp's closing: links that touch are contacts.
        wrap: with ``use_links``, up to this many further stages in which
            the joints beyond a touching phalanx keep closing (the finger
            wraps around the object, as GraspIt!'s auto-grasp): the joints
            proximal to the link that touched hold, the finger's closing
            joints distal to it close on from there (:func:`_wrap_stage`).
        resting: link names already resting on the object (a wrap's earlier
            stage), which do not stop their finger.
    """
    fingers = [f for f in hand.fingers if any(preshape.closing[j] for j in f.joints)]
    names = [f.name for f in hand.fingers]
    radii = np.array([f.tip_radius for f in hand.fingers])
    t_max = preshape.closing_range
    R, p = transform_hand_to_object.rotation, transform_hand_to_object.translation

    if distance is not None:
        geom_finger, geom_tip, geom_tip_side = hand.finger_geometries
        links = distance.geometry_links
        resting_geometry = np.isin(np.asarray(links), list(resting))
    nf = len(names)

    def events_at(t_by_finger: dict[str, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Tip gaps, per finger the least distance of its other links, q and
        the tip centres (object frame)."""
        q = preshape.q_at(t_by_finger)
        tips = hand.fingertip_positions(q) @ R.T + p
        _, _, sd = obj.closest_points(tips)
        link = np.full(nf, np.inf)
        if distance is not None:
            d = distance.compute(q, transform_hand_to_object, max_distance=0.004)
            for i in np.flatnonzero(~geom_tip & (geom_finger >= 0) & ~resting_geometry):
                link[geom_finger[i]] = min(link[geom_finger[i]], d[i])
        return sd - radii, link, q, tips

    def stops(g: np.ndarray, link: np.ndarray) -> np.ndarray:
        """The gaps that stop the fingers: a finger whose phalanx touches
        stops as if its tip had."""
        return np.where(link <= 0.0, np.minimum(g, resolution), g)

    def gaps_at(t_by_finger: dict[str, float]) -> tuple[np.ndarray, np.ndarray]:
        g, link, q, _ = events_at(t_by_finger)
        return stops(g, link), q

    # grid: all fingers advance together (one FK per step)
    ts = np.linspace(0.0, t_max, GRID_STEPS + 1)
    grid = np.empty((len(ts), len(names)))
    tip_grid = np.empty((len(ts), len(names)))
    centres = np.empty((len(ts), len(names), 3))
    for k, t in enumerate(ts):
        g, link, _, centres[k] = events_at({n: t for n in names})
        tip_grid[k], grid[k] = g, stops(g, link)
    t_final = {n: 0.0 for n in names}
    lo = {n: 0.0 for n in names}
    hi = {n: None for n in names}
    moving = {f.name for f in fingers}
    for col, n in enumerate(names):
        if n not in moving:
            continue
        hit = np.flatnonzero(grid[:, col] <= resolution)
        if hit.size and hit[0] == 0:
            t_final[n] = 0.0  # already touching (or inside) at the preshape
            continue
        # a tip that grazes a corner between two grid steps (up to a
        # centimetre of travel apart) touches there first (the interval
        # that ends touching is the bisection's)
        last = hit[0] - 1 if hit.size else len(ts) - 1
        def tip(t: float, n: str = n, col: int = col) -> tuple[float, np.ndarray]:
            c = hand.fingertip_positions(preshape.q_at({n: t}))[col] @ R.T + p
            return float(obj.closest_points(c[None])[2][0]) - radii[col], c

        for k in range(last):
            graze = _first_touch(tip, resolution, float(ts[k]), float(ts[k + 1]),
                                 tip_grid[k, col], tip_grid[k + 1, col], centres[k, col], centres[k + 1, col])
            if graze is not None:
                lo[n], hi[n] = graze
                break
        else:
            if hit.size == 0:
                # it closed to its joint limits without touching: leave it open, out
                # of the way of the others, as a planner would lift a free finger
                t_final[n] = 0.0
            else:
                lo[n], hi[n] = float(ts[hit[0] - 1]), float(ts[hit[0]])
    # bisection, all bracketed fingers at once: lo has a gap, hi touches
    active = [n for n in names if hi[n] is not None]
    for _ in range(30):
        if not active:
            break
        trial = dict(t_final)
        trial.update({n: 0.5 * (lo[n] + hi[n]) for n in active})
        g, _ = gaps_at(trial)
        for n in active:
            if g[names.index(n)] > resolution:
                lo[n] = trial[n]
            else:
                hi[n] = trial[n]
        # a fingertip is at most ~0.2 m from its base joint: 1e-3 rad is 0.2 mm of travel
        active = [n for n in active if hi[n] - lo[n] > resolution / 0.2]
    for n in names:
        if hi[n] is not None:
            t_final[n] = hi[n]
    gaps, link_d, q, _ = events_at(t_final)
    link_contacts: dict[str, str] = {}
    tip_link: dict[str, int] = {}
    d = None
    if distance is not None:
        d = distance.compute(q, transform_hand_to_object, max_distance=0.004)
        for i in np.flatnonzero(d <= resolution):
            k = geom_finger[i]
            if k < 0:
                link_contacts["palm"] = links[i]
            elif geom_tip_side[i] and gaps[k] <= MAX_TIP_GAP:
                # the link that carries the fingertip (a distal link wider
                # than its sphere, as the Allegro's box) touches first, the
                # sphere within 1 mm: the finger touches there, and its
                # contact is that link's closest-point pair (below)
                if gaps[k] > resolution:
                    tip_link[names[k]] = int(i)
                gaps[k] = min(gaps[k], resolution)
            elif not geom_tip[i] and not resting_geometry[i]:
                link_contacts[names[k]] = links[i]  # a phalanx touched first
    for col, n in enumerate(names):
        if n in moving and gaps[col] < -MAX_TIP_GAP:
            # started inside, or crossed a thin wall between grid steps
            link_contacts[n] = f"{n} fingertip {-gaps[col] * 1e3:.1f} mm deep"
    touching = tuple(
        n for col, n in enumerate(names) if n in moving and gaps[col] <= resolution and n not in link_contacts
    )
    contacts = None
    points, normals_list, labels = [], [], []
    if touching:
        tips = hand.fingertip_positions(q) @ R.T + p
        idx = [names.index(n) for n in touching]
        closest, normals, sd = obj.closest_points(tips[idx])
        normals = contact_normals(tips[idx], closest, sd, normals)
        for n, c, nr in zip(touching, closest, normals):
            if n in tip_link:  # the fingertip's link touches: its closest-point pair
                c, nr, _ = _link_contact(distance, obj, q, transform_hand_to_object, tip_link[n])
                labels.append(links[tip_link[n]])
            else:
                labels.append(n)
            points.append(c)
            normals_list.append(nr)
    if use_links and distance is not None and (link_contacts or resting):
        gm = hand.collision_model
        gdata = pin.GeometryData(gm)
        pin.updateGeometryPlacements(hand.model, hand.data, gm, gdata, q)
        deep = {}
        for i in np.flatnonzero(d <= resolution):
            if geom_tip[i] or int(i) in tip_link.values():
                continue
            sample = geometry_surface_points(gm.geometryObjects[int(i)], transform_hand_to_object * gdata.oMg[int(i)])
            if len(sample) == 0:
                continue
            cl, nr, sd = obj.closest_points(sample)
            j = int(np.argmin(sd))
            if sd[j] < -MAX_TIP_GAP:
                deep[links[i]] = f"{links[i]} {-sd[j] * 1e3:.1f} mm deep"
                continue
            # the link's closest-point pair with the object (coal); where
            # they intersect (within the tolerance), the deepest sample's
            c, nr_link, gap = _link_contact(distance, obj, q, transform_hand_to_object, int(i))
            if gap > 1e-7:
                normals_list.append(nr_link)
                points.append(c)
            else:
                normals_list.append(contact_normals(sample[j:j + 1], cl[j:j + 1], sd[j:j + 1], nr[j:j + 1])[0])
                points.append(cl[j])
            labels.append(links[i])
        # phalanx contacts are used; only too deep links remain a reason to reject
        link_contacts = {k: v for k, v in link_contacts.items() if "deep" in v}
        link_contacts.update(deep)
        touching = tuple(dict.fromkeys(labels))
    if points:
        normals = np.asarray(normals_list)
        normals = normals / np.linalg.norm(normals, axis=1, keepdims=True)
        contacts = Contacts(np.asarray(points), normals, mu, labels=labels)
    closure = Closure(
        q=q,
        t=t_final,
        touching=touching,
        contacts=contacts,
        gaps={n: float(gaps[col]) for col, n in enumerate(names)},
        link_contacts=link_contacts,
        tip_links={n: links[i] for n, i in tip_link.items()},
    )
    if wrap > 0 and use_links and distance is not None and contacts is not None and not link_contacts:
        return _wrap_stage(hand, obj, preshape, transform_hand_to_object, mu, resolution, distance, closure, wrap,
                           geom_finger)
    return closure


def _wrap_stage(hand: Hand, obj, preshape: Preshape, transform_hand_to_object: pin.SE3, mu: float,
                resolution: float, distance, closure: Closure, wrap: int, geom_finger: np.ndarray) -> Closure:
    """One more stage of a wrapping (power) closing: every finger whose
    phalanx (not its fingertip) touches holds the joints from its root to
    that link; its closing joints beyond the link close on (a preshape
    started at ``closure.q`` that closes only those), recursively up to
    ``wrap`` stages. The contacts are those of the last stage: each link
    that touches there (it re-finds those of the stages before) and the
    fingertips that touch, the earlier stages' fingertip contacts kept.
    ``geom_finger``: each collision geometry's finger (:attr:`handplanner.hand.Hand.finger_geometries`)."""
    model = hand.model
    names = [f.name for f in hand.fingers]
    gm = hand.collision_model
    by_link = {hand.geometry_links[i]: (gm.geometryObjects[i].parentJoint, int(geom_finger[i]))
               for i in range(len(gm.geometryObjects))}
    on_object = set(closure.contacts.labels)
    # a finger whose fingertip (its sphere, or the link carrying it) touches is done
    done = {k for k, n in enumerate(names) if n in on_object or closure.tip_links.get(n) in on_object}
    held: set[str] = set()
    wrapped: set[int] = set()  # fingers with a phalanx on the object
    for label in closure.contacts.labels:
        if label in names or label not in by_link or by_link[label][1] < 0:  # a fingertip's or the palm's
            continue
        j, k = by_link[label]
        if k in done:
            continue
        while j > 0:  # the joints that move this link hold
            held.add(model.names[j])
            j = model.parents[j]
        wrapped.add(k)
    closing = {j: 0 for j in hand.joint_names}
    for k in wrapped:
        for j in hand.fingers[k].joints:
            if j not in held:
                closing[j] = preshape.closing[j]
    if not any(closing.values()):
        return closure
    start = hand.joint_values(closure.q)
    ps = Preshape(name=preshape.name, start=start, closing=closing, hand=hand, kind=preshape.kind)
    # the links on the object that stay put (not a fingertip's link: its finger does not move)
    resting = frozenset(lab for lab in closure.contacts.labels
                        if lab in by_link and lab not in closure.tip_links.values())
    nxt = close_fingers(hand, obj, ps, transform_hand_to_object, mu, resolution, distance, use_links=True,
                        wrap=wrap - 1, resting=resting)
    if nxt.link_contacts:  # a link too deep: the wrap stops before it
        return closure
    c0, c1 = closure.contacts, nxt.contacts
    if c1 is None:
        return closure
    moving = {f.name for f in hand.fingers if any(closing[j] for j in f.joints)}
    # the earlier fingertip contacts (a sphere's, or its link's) of fingers that did not move
    tip_finger = {**{n: n for n in names}, **{v: n for n, v in closure.tip_links.items()}}
    have = set(c1.labels)
    keep = [i for i, lab in enumerate(c0.labels)
            if lab in tip_finger and tip_finger[lab] not in moving and lab not in have]
    points = np.vstack([c1.positions, c0.positions[keep]])
    normals = np.vstack([c1.normals, c0.normals[keep]])
    labels = list(c1.labels) + [c0.labels[i] for i in keep]
    return Closure(
        q=nxt.q,
        t=closure.t,
        touching=tuple(dict.fromkeys(list(nxt.touching) + [c0.labels[i] for i in keep])),
        contacts=Contacts(points, normals, mu, labels=labels),
        gaps={n: nxt.gaps[n] if n in moving else closure.gaps[n] for n in names},
        link_contacts={},
        tip_links={**{n: v for n, v in closure.tip_links.items() if n not in moving}, **nxt.tip_links},
    )


def hand_pose(
    approach_object: np.ndarray, roll: float, palm_position: np.ndarray, approach_hand: np.ndarray
) -> pin.SE3:
    """transform_hand_to_object that maps the hand's approach axis onto
    ``approach_object`` (unit, object frame), rolled by ``roll`` [rad] about
    it, with the root frame's origin at ``palm_position`` [m]."""
    a_h = np.asarray(approach_hand, float) / np.linalg.norm(approach_hand)
    a_o = np.asarray(approach_object, float) / np.linalg.norm(approach_object)
    R_align = _rotation_between(a_h, a_o)
    c, s = math.cos(roll), math.sin(roll)
    K = np.array([[0, -a_o[2], a_o[1]], [a_o[2], 0, -a_o[0]], [-a_o[1], a_o[0], 0]])
    R_roll = np.eye(3) + s * K + (1 - c) * K @ K
    return pin.SE3(R_roll @ R_align, np.asarray(palm_position, float))


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector a onto unit vector b."""
    v = np.cross(a, b)
    c = float(a @ b)
    if c < -1 + 1e-12:  # opposite: rotate by pi about any axis orthogonal to a
        axis = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
        axis /= np.linalg.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K / (1 + c)
