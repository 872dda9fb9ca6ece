r"""Support functions of grasp wrench spaces, with exact friction cones.

A contact i at c_i with outward normal n_i and friction mu can push with a
force f_i in the cone K_i of half-angle atan(mu) around a_i = -n_i (eq. 1),
of magnitude |f_i| <= 1 (eq. 2). It produces the wrench
w_i = (f_i, (c_i - r) x f_i) about the torque reference r. For a wrench
direction u = (u_f, u_t),

    <w_i, u> = f_i . v_i,   v_i = u_f + u_t x (c_i - r),

so the support function of the cone wrench space CWS_i is

    h_i(u) = max_{f in K_i, |f| <= 1} f . v_i = |P_{K_i}(v_i)|,

the norm of v_i's projection onto the cone (Moreau), attained by
f_i* = P_{K_i}(v_i) / |P_{K_i}(v_i)|. With v_n = v.a, s = |v - v_n a|:
inside (s <= mu v_n): P(v) = v; polar (mu s <= -v_n): P(v) = 0; otherwise
P(v) = (v_n + mu s)/(1 + mu^2) (a + mu t), t the unit tangential part of v.

Models:

- ``"minkowski"`` (eq. 3): GWS = sum_i CWS_i, h(u) = sum_i h_i(u): every
  finger can press with unit force at once.
- ``"l1"``: GWS = conv(union_i CWS_i), h(u) = max_i h_i(u): the forces sum
  to at most one (the "epsilon" quality of GraspIt! and Dex-Net).

Under a linear map L of wrench space, h_{LG}(u) = h_G(L^T u) and the support
point is L w*(L^T u). All functions broadcast over many directions and, with
stacked contact arrays, over many grasps.
"""

from __future__ import annotations

import numpy as np

from .contacts import Contacts
from .errors import InputError

MODELS = ("minkowski", "l1")


def cone_projection(v: np.ndarray, normals: np.ndarray, mu: float | np.ndarray) -> np.ndarray:
    """Projection of force-space vectors onto friction cones.

    Args:
        v: (..., 3) vectors.
        normals: (..., 3) outward unit normals (the cone axis is -normal).
        mu: friction coefficient(s), broadcast against v[..., 0].

    Returns:
        (..., 3) P_K(v), the nearest point of the cone to v.
    """
    v = np.asarray(v, dtype=float)
    a = -np.asarray(normals, dtype=float)
    mu = np.asarray(mu, dtype=float)
    vn = np.sum(v * a, axis=-1)
    vt = v - vn[..., None] * a
    s = np.linalg.norm(vt, axis=-1)
    mu = np.broadcast_to(mu, vn.shape)
    inside = (vn >= 0) & (s <= mu * vn)  # vn >= 0 matters for mu = 0
    polar = mu * s <= -vn
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(s[..., None] > 0, vt / np.where(s > 0, s, 1.0)[..., None], 0.0)
    coef = (vn + mu * s) / (1.0 + mu * mu)
    boundary = coef[..., None] * (a + mu[..., None] * t)
    out = np.where(inside[..., None], v, boundary)
    return np.where(polar[..., None] & ~inside[..., None], 0.0, out)


def contact_forces(
    positions: np.ndarray,
    normals: np.ndarray,
    mu: float,
    directions: np.ndarray,
    reference: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Per-contact support values and maximising unit forces.

    Args:
        positions: (..., k, 3) contact points [m].
        normals: (..., k, 3) outward unit normals.
        mu: friction coefficient.
        directions: (..., m, 6) wrench directions u = (u_f, u_t).
        reference: (..., 3) torque reference r (default: the origin).

    Returns:
        h_i: (..., m, k) support values |P_{K_i}(v_i)| [N per unit force].
        f_i: (..., m, k, 3) maximising forces (unit, or zero in the polar case).
    """
    positions = np.asarray(positions, dtype=float)
    normals = np.asarray(normals, dtype=float)
    directions = np.asarray(directions, dtype=float)
    if reference is not None:
        positions = positions - np.asarray(reference, dtype=float)[..., None, :]
    uf = directions[..., :, None, :3]
    ut = directions[..., :, None, 3:]
    v = uf + np.cross(ut, positions[..., None, :, :])
    proj = cone_projection(v, normals[..., None, :, :], mu)
    h = np.linalg.norm(proj, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        forces = np.where(h[..., None] > 0, proj / np.where(h > 0, h, 1.0)[..., None], 0.0)
    return h, forces


def support(
    contacts: Contacts,
    directions: np.ndarray,
    reference: np.ndarray | None = None,
    model: str = "minkowski",
    linear_map: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Support function and support points of a grasp wrench space.

    Args:
        contacts: the grasp's contacts.
        directions: (m, 6) or (6,) wrench directions u (any length; h is
            positively homogeneous).
        reference: torque reference r (3,) [m]; default the origin of the
            contacts' frame.
        model: ``"minkowski"`` (eq. 3) or ``"l1"``.
        linear_map: optional (6, 6) L; then the support of L * GWS is
            returned: h(u) = h_GWS(L^T u), points L w*.

    Returns:
        values (m,) and support points (m, 6) (squeezed for a single direction).
    """
    if model not in MODELS:
        raise InputError(f"support: model={model!r} is not one of {MODELS}")
    u = np.asarray(directions, dtype=float)
    single = u.ndim == 1
    u = np.atleast_2d(u)
    if u.shape[-1] != 6:
        raise InputError(f"support: directions must have shape (m, 6), got {u.shape}")
    if linear_map is not None:
        L = np.asarray(linear_map, dtype=float)
        if L.shape != (6, 6):
            raise InputError(f"support: linear_map must be (6, 6), got {L.shape}")
        u = u @ L  # rows: L^T u
    r = np.zeros(3) if reference is None else np.asarray(reference, dtype=float)
    h_i, f_i = contact_forces(contacts.positions, contacts.normals, contacts.mu, u, r)
    torques = np.cross((contacts.positions - r)[None, :, :], f_i)
    w_i = np.concatenate([f_i, torques], axis=-1)  # (m, k, 6)
    if model == "minkowski":
        values = h_i.sum(axis=-1)
        points = w_i.sum(axis=-2)
    else:
        best = np.argmax(h_i, axis=-1)
        values = np.take_along_axis(h_i, best[:, None], axis=-1)[:, 0]
        points = np.take_along_axis(w_i, best[:, None, None], axis=-2)[:, 0]
        points = np.where(values[:, None] > 0, points, 0.0)
    if linear_map is not None:
        points = points @ L.T
    if single:
        return values[0], points[0]
    return values, points


def wrench_matrix(positions: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
    """The maps G_i (6x3) from contact force to wrench, w_i = G_i f_i.

    G_i = [I; [c_i - r]x]; returns (k, 6, 3).
    """
    p = np.asarray(positions, dtype=float)
    if reference is not None:
        p = p - np.asarray(reference, dtype=float)
    k = p.shape[0]
    G = np.zeros((k, 6, 3))
    G[:, :3, :] = np.eye(3)
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    G[:, 3, 1], G[:, 3, 2] = -z, y
    G[:, 4, 0], G[:, 4, 2] = z, -x
    G[:, 5, 0], G[:, 5, 1] = -y, x
    return G


def moved_reference_map(old_reference: np.ndarray, new_reference: np.ndarray) -> np.ndarray:
    """Linear map T that re-expresses wrenches about a new torque reference.

    t' = t + (r_old - r_new) x f, so T = [[I, 0], [[r_old - r_new]x, I]] (det 1).
    """
    d = np.asarray(old_reference, dtype=float) - np.asarray(new_reference, dtype=float)
    T = np.eye(6)
    T[3:, :3] = np.array([[0, -d[2], d[1]], [d[2], 0, -d[0]], [-d[1], d[0], 0]])
    return T
