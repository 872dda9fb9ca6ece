"""Point contacts with Coulomb friction."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .errors import InputError, as_number

#: Coulomb friction coefficient of a contact when none is given: an object's
#: (:class:`handplanner.GraspObject`) without one in its metadata, and a hand's
#: generated description (:mod:`handplanner.describe`).
DEFAULT_MU = 0.5

#: Largest deviation from unit length accepted for a contact normal.
NORMAL_TOLERANCE = 1e-6


@dataclass(frozen=True)
class Contacts:
    r"""A set of k point contacts with friction on an object.

    Attributes:
        positions: (k, 3) contact points c_i in the object frame [m].
        normals: (k, 3) OUTWARD unit surface normals n_i of the object at c_i.
        mu: Coulomb friction coefficient (>= 0), the same for every contact;
            a contact force f_i pushes into the object inside the cone of
            half-angle atan(mu) around -n_i (the paper's eq. 1):
            :math:`\|f_i - (f_i\cdot n_i) n_i\| \le -\mu (f_i \cdot n_i)`.
        labels: optional name of the finger or link that makes each contact.

    Each finger can press with at most unit force, |f_i| <= 1 (eq. 2);
    multiply a quality by the hand's maximum finger force for newtons.
    """

    positions: np.ndarray
    normals: np.ndarray
    mu: float
    labels: tuple[str, ...] | None = field(default=None)

    def __init__(
        self,
        positions: np.ndarray | Sequence,
        normals: np.ndarray | Sequence,
        mu: float,
        labels: Sequence[str] | None = None,
    ) -> None:
        positions = _as_points(positions, "positions")
        normals = _as_points(normals, "normals")
        if normals.shape != positions.shape:
            raise InputError(
                f"Contacts: normals have shape {normals.shape} but positions have "
                f"shape {positions.shape}; give one normal per contact"
            )
        lengths = np.linalg.norm(normals, axis=1)
        bad = np.flatnonzero(np.abs(lengths - 1.0) > NORMAL_TOLERANCE)
        if bad.size:
            i = int(bad[0])
            raise InputError(
                f"Contacts: normal {i} has length {lengths[i]:.6g}; contact normals "
                f"must be unit vectors (outward surface normals, tolerance {NORMAL_TOLERANCE:g})"
            )
        mu = as_number(mu, "Contacts: friction coefficient mu")
        if labels is not None:
            labels = tuple(str(s) for s in labels)
            if len(labels) != len(positions):
                raise InputError(
                    f"Contacts: {len(labels)} labels given for {len(positions)} contacts"
                )
        # Renormalise within the tolerance so that kernels see exact unit vectors.
        normals = normals / lengths[:, None]
        positions.setflags(write=False)
        normals.setflags(write=False)
        object.__setattr__(self, "positions", positions)
        object.__setattr__(self, "normals", normals)
        object.__setattr__(self, "mu", mu)
        object.__setattr__(self, "labels", labels)

    def __len__(self) -> int:
        return len(self.positions)

    @property
    def k(self) -> int:
        """Number of contacts."""
        return len(self.positions)

    def transformed(self, rotation: np.ndarray, translation: np.ndarray) -> "Contacts":
        """The same contacts in another frame: x' = R x + t (normals rotate only)."""
        rotation = np.asarray(rotation, dtype=float)
        translation = np.asarray(translation, dtype=float)
        return Contacts(
            self.positions @ rotation.T + translation,
            self.normals @ rotation.T,
            self.mu,
            self.labels,
        )

    def subset(self, rows) -> "Contacts":
        """The contacts of ``rows`` (indices), with their friction and labels."""
        rows = [int(i) for i in rows]
        mu = self.mu if np.ndim(self.mu) == 0 else np.asarray(self.mu)[rows]
        labels = None if self.labels is None else [self.labels[i] for i in rows]
        return Contacts(self.positions[rows], self.normals[rows], mu, labels)

    def scaled(self, factor: float) -> "Contacts":
        """The same contacts with positions scaled about the frame origin."""
        return Contacts(self.positions * float(factor), self.normals, self.mu, self.labels)

    def to_dict(self) -> dict:
        """JSON-ready dict (lists of floats)."""
        out = {
            "positions": self.positions.tolist(),
            "normals": self.normals.tolist(),
            "mu": self.mu,
        }
        if self.labels is not None:
            out["labels"] = list(self.labels)
        return out

    @classmethod
    def from_dict(cls, data: dict) -> "Contacts":
        """Inverse of :meth:`to_dict`."""
        try:
            return cls(data["positions"], data["normals"], data["mu"], data.get("labels"))
        except KeyError as exc:
            raise InputError(f"Contacts.from_dict: missing key {exc.args[0]!r}") from None


def _as_points(values, name: str) -> np.ndarray:
    try:
        array = np.array(values, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"Contacts: {name} cannot be read as an array of numbers") from None
    if array.ndim == 1 and array.shape[0] == 3:
        array = array[None, :]
    if array.ndim != 2 or array.shape[1] != 3:
        raise InputError(f"Contacts: {name} must have shape (k, 3), got {array.shape}")
    if array.shape[0] < 1:
        raise InputError(f"Contacts: {name} is empty; a grasp needs at least one contact")
    if not np.all(np.isfinite(array)):
        i = int(np.flatnonzero(~np.all(np.isfinite(array), axis=1))[0])
        raise InputError(f"Contacts: {name}[{i}] = {array[i].tolist()} is not finite (NaN or inf)")
    return array


def tangent_basis(axes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit tangents (e1, e2), each (n, 3), of unit ``axes`` (n, 3):
    e1 = axis x a / |axis x a| with a the x axis (the y axis when the axis
    is within 26 deg of x), e2 = axis x e1, so (e1, e2, axis) is a
    right-handed orthonormal frame."""
    a = np.where(np.abs(axes[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
    e1 = np.cross(axes, a)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    return e1, np.cross(axes, e1)
