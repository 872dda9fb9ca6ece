"""A hand resolved once: name, description file and the sha256 of its files.

:class:`HandRef` is what crosses process, machine and database boundaries in
place of a loaded :class:`handplanner.hand.Hand` (which holds Pinocchio and
coal state): a planning worker loads the hand from it and the check that the
worker's files are the ones planned with is made in one place,
:meth:`HandRef.load`. This module imports nothing heavy.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Mapping

from handplanner.errors import HandDescriptionError

if TYPE_CHECKING:
    from handplanner.hand import Hand

__all__ = ["HandRef"]


@dataclass(frozen=True)
class HandRef:
    """A hand resolved once, as it is passed to planning workers and stored in
    a grasp database: its ``name``, the absolute path of its ``description``
    file and the ``sha256`` of that file and its URDF (the hand's identity).
    Make one with :attr:`Hand.ref`; :meth:`load` gives the same hand back,
    on this machine or another one.
    """

    name: str
    description: str
    sha256: str

    def load(self) -> "Hand":
        """The hand: from :attr:`description` where that file exists here,
        else the known hand :attr:`name` (a worker's own installation).

        Raises :class:`HandDescriptionError` when its files are not the ones
        hashed (another description, a changed URDF or hand.toml).
        """
        from handplanner.hand import Hand

        found = Path(self.description)
        hand = Hand.load(found if found.exists() else self.name)
        sha = hand.description_sha256()
        if sha != self.sha256:
            raise HandDescriptionError(
                f"hand {self.name!r} at {hand.description_path} has another description (sha256 {sha[:12]}... "
                f"!= {self.sha256[:12]}...): its URDF or hand.toml is not the one planned with")
        return hand

    def to_dict(self) -> dict[str, str]:
        """``{"name", "description", "sha256"}`` (JSON-ready)."""
        return {"name": self.name, "description": self.description, "sha256": self.sha256}

    @classmethod
    def from_dict(cls, d: Mapping[str, str]) -> "HandRef":
        """Inverse of :meth:`to_dict`."""
        return cls(str(d["name"]), str(d["description"]), str(d["sha256"]))
