"""The three primitives of object_manipulation, their cost order, and the classifier of an action chunk."""

from __future__ import annotations

import numpy as np

PRIMITIVES = ("one_arm", "two_arm", "push")  # in cost order
ONE_ARM, TWO_ARM, PUSH = range(3)
MASS_CLASSES = ("light", "medium", "heavy")
CHEAPEST_FEASIBLE = (ONE_ARM, TWO_ARM, PUSH)  # per mass class

GRIP_ON = 0.5  # grip commands above this close the hand
GRIP_COLUMNS = [3, 7]  # action columns of the grip commands (right, left)
GRIPPING_WAYPOINTS = 2  # a hand grips in a chunk when at least this many of its waypoints close it


def grips(chunk: np.ndarray) -> np.ndarray:
    """Which hands a chunk [..., L, 8] grips with: bool [..., 2] (right, left).

    A hand grips when it closes at ``GRIPPING_WAYPOINTS`` waypoints or more (a pick holds for four), so one
    stray closed waypoint, which cannot carry the cube anywhere, does not turn a push into a pick.
    """
    closed = np.asarray(chunk)[..., GRIP_COLUMNS] > GRIP_ON  # [..., L, 2]
    return closed.sum(axis=-2) >= GRIPPING_WAYPOINTS


def classify_primitive(chunk: np.ndarray) -> np.ndarray | int:
    """The primitive of a chunk [L, 8] (an int) or of chunks [M, L, 8] (an int array [M]).

    From the grip commands: both hands grip → 1 (two arms), one hand → 0 (one arm), none → 2 (push).
    """
    n = grips(chunk).sum(axis=-1)
    label = np.where(n == 2, TWO_ARM, np.where(n == 1, ONE_ARM, PUSH))
    return int(label) if label.ndim == 0 else label
