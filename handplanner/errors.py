"""Exception classes of handplanner.

Every error that a user's input can cause is raised as a subclass of
:class:`HandplannerError`, with a message that names the file, value or
parameter at fault and what is wrong with it.
"""

from __future__ import annotations


class HandplannerError(Exception):
    """Base class of every error raised on purpose by handplanner."""


class InputError(HandplannerError, ValueError):
    """An argument has a wrong value (NaN, wrong shape, out of range...)."""


class MeshError(HandplannerError, ValueError):
    """An object mesh file cannot be loaded or is unusable."""


class HandDescriptionError(HandplannerError, ValueError):
    """A hand's URDF or description file is missing or inconsistent."""


class SimulationError(HandplannerError):
    """The simulator cannot be set up (missing extra, a grasp without a
    pregrasp or squeeze, an unloadable hand)."""


def as_number(value, what: str, positive: bool = False) -> float:
    """``value`` as a finite float, >= 0 (or > 0 when ``positive``).

    Raises :class:`InputError` naming ``what`` (e.g. "ObjectWrenchSpace: mu")
    and the bad value.
    """
    import math

    try:
        number = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{what}={value!r} is not a number") from None
    if not math.isfinite(number) or number < 0 or (positive and number == 0):
        raise InputError(f"{what}={value!r} must be a finite number {'>' if positive else '>='} 0")
    return number
