"""Fixtures shared by the test modules: the bundled hands and objects.

Module-scoped (each test module loads its own, as before): a test may
change a hand's or an object's state without reaching another module.
Independent checks of grasps and synthetic URDFs are in ``helpers.py``.
"""

from __future__ import annotations

import pytest

from handplanner import GraspObject, Hand


@pytest.fixture(scope="module")
def dlr() -> Hand:
    """The DLR Hand II."""
    return Hand.load("dlr_hand_ii")


@pytest.fixture(scope="module")
def allegro() -> Hand:
    """The right Allegro hand."""
    return Hand.load("allegro_right")


@pytest.fixture(scope="module")
def hands(dlr, allegro) -> dict[str, Hand]:
    """Both bundled hands by name."""
    return {"dlr_hand_ii": dlr, "allegro_right": allegro}


@pytest.fixture(scope="module")
def cylinder() -> GraspObject:
    return GraspObject.load("cylinder")


@pytest.fixture(scope="module")
def mug() -> GraspObject:
    return GraspObject.load("mug")


@pytest.fixture(scope="module")
def glass() -> GraspObject:
    """The paper's champagne glass."""
    return GraspObject.load("champagne_glass")
