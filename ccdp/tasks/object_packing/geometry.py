"""The OP scene's geometry (must agree with ``assets/object_packing.xml``; a test checks it) and its rules.

Three open baskets stand at increasing distances from the robot's base (the world origin): 0.400,
0.660 and 1.029 m. Each is a square shaft (interior 7 x 7 cm, 1 cm of play around a 5 cm cube)
whose rim is 0.21 m above its floor: exactly four cubes stack below the rim.
"""

from __future__ import annotations

import numpy as np

BASKETS = np.array([[0.00, 0.40], [0.40, 0.52], [0.80, 0.64]])  # basket centres (x, y), nearest first
ROBOT_BASE = np.array([0.0, 0.0])  # the distance reference of "the nearest basket"
BASKET_DISTANCES = np.linalg.norm(BASKETS - ROBOT_BASE, axis=1)  # 0.400, 0.660, 1.029 m
NUM_BASKETS = len(BASKETS)
CAPACITY = 4  # cubes per basket
NUM_OBJECTS = NUM_BASKETS * CAPACITY  # 12
OBJECT_HALF = 0.025  # the cubes' half-size
INTERIOR_HALF = 0.035  # half-width of a basket's shaft (1 cm of play around a cube)
FLOOR_Z = 0.01  # top of a basket's floor
RIM_Z = 0.22  # top of a basket's walls: FLOOR_Z + 4 cubes + 1 cm

# The waiting area on the table (uniform spots, minimum spacing) and where unused cubes are parked.
AREA_LOW = np.array([0.10, -0.15])
AREA_HIGH = np.array([0.75, 0.15])
MIN_SPACING = 0.09  # m between two spots' centres
SPOT_TRIES = 2000  # rejection-sampling draws before a scenario's spots are drawn again
PARKED_XY = np.array([-1.0, 1.5])  # unused cubes (fewer than 12 objects), out of the camera's view

# Action bounds (the policy's workspace): the box around the waiting area and the baskets (x, y), and from
# just inside a basket's mouth (centre 2 cm below the rim) to well above the rims (z). Why so tight: the
# policy's actions are normalized by these bounds, and the learned policies that do not know the basket
# (DP, CCDP's prior and state expert) resolve the three baskets better the farther apart they lie in that
# normalized space. Measured on DP (benchmarks/studies/object_packing_diagnosis.py, share of 300 val chunks
# released over no basket): the first layout (baskets 0.23 m apart, bounds 0.9 x 1.3 x 0.43 m) 0.55;
# the same with bounds 0.6 x 1.17 x 0.2 m 0.38. The baskets do not stand in one row: the key feature's
# normalization (min-max over the demonstrations' final states) would then stretch the jitter across a row
# to [-1, 1] (tests/test_task_object_packing.py checks that a failure's z names its basket only).
ACTION_LOW = (-0.05, -0.20, 0.20)
ACTION_HIGH = (0.85, 0.70, 0.40)

OBJECT_NAMES = tuple(f"obj_{k}" for k in range(NUM_OBJECTS))


def over_shaft(position: np.ndarray) -> np.ndarray:
    """Which baskets' shafts points (..., x, y, ...) lie over [..., NUM_BASKETS] (bool)."""
    return np.all(np.abs(BASKETS - np.asarray(position)[..., None, :2]) < INTERIOR_HALF, axis=-1)


def predicted_rest(chunks: np.ndarray) -> np.ndarray:
    """Where place chunks [..., L, 3] leave their cube, (x, y) [..., 2], from the chunks alone: the release point.

    The cube is let go at the last waypoint and drops straight down: into a shaft (1 cm of play), onto a full
    basket's stack, or onto the table. A model of the physics, not the physics: a carry stopped early by a
    contact, or a cube that topples off a rim, ends elsewhere (tests/test_task_object_packing.py measures it).
    """
    return np.asarray(chunks)[..., -1, :2]


def nearest_free(fills: np.ndarray) -> int:
    """The nearest basket that is not full (-1 if all are full): the implicit objective's choice."""
    free = np.flatnonzero(np.asarray(fills) < CAPACITY)
    return int(free[np.argmin(BASKET_DISTANCES[free])]) if len(free) else -1
