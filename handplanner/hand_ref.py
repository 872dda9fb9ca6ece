"""A hand resolved once: name, description file and the sha256 of its files.

:class:`HandRef` is what crosses process, machine and database boundaries in
place of a loaded :class:`handplanner.hand.Hand` (which holds Pinocchio and
coal state): a planning worker loads the hand from it and the check that the
worker's files are the ones planned with is made in one place,
:meth:`handplanner.hand.Hand.from_ref`. Plain data: this module imports
nothing.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

__all__ = ["HandRef"]


@dataclass(frozen=True)
class HandRef:
    """A hand resolved once, as it is passed to planning workers and stored in
    a grasp database: its ``name``, the absolute path of its ``description``
    file and the ``sha256`` of that file and its URDF (the hand's identity).
    Make one with :attr:`Hand.ref`; :meth:`Hand.from_ref` gives the same
    hand back, on this machine or another one.
    """

    name: str
    description: str
    sha256: str

    def to_dict(self) -> dict[str, str]:
        """``{"name", "description", "sha256"}`` (JSON-ready)."""
        return {"name": self.name, "description": self.description, "sha256": self.sha256}

    @classmethod
    def from_dict(cls, d: Mapping[str, str]) -> "HandRef":
        """Inverse of :meth:`to_dict`."""
        return cls(str(d["name"]), str(d["description"]), str(d["sha256"]))
