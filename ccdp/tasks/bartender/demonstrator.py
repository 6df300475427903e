"""The bartender's scripted demonstrator: pour into the nearest unfilled cup (it sees the levels).

One pour is ``ATTEMPT_WAYPOINTS`` = 4 waypoints (x, y, tilt) at one pour point: carry upright, tilt to pour,
hold, set upright (the servos execute them, :meth:`Bartender.execute`). The pour point is ``pour_offset``
short of the cup's centre (the stream's measured forward throw) with a jitter of up to ``DEMO_JITTER``, and
each tilt of the pour is ``DEMO_TILTS`` ± ``DEMO_TILT_JITTER`` (the upright ones too: a demonstration dimension
that is constant up to physical noise would be normalized by that noise's range, so that a policy's
0.02 rad maps to hundreds of units: the learned DP's second pours diverged to the action bounds). A predicted chunk of L = 8 waypoints is this
pour and the next one (into the nearest cup still unfilled after this one; the last pour repeats itself).
"""

from __future__ import annotations

import numpy as np

ATTEMPT_WAYPOINTS = 4  # waypoints per attempt (one executed chunk, p = 4)
DEMO_TILTS = (0.05, 2.1, 2.1, 0.05)  # carry, pour, hold, upright (within 0.1 rad of it)
DEMO_TILT_JITTER = 0.05  # rad, uniform on every waypoint
DEMO_JITTER = 0.01  # m, the pour point within this distance of its aim (uniform in a disc)


def pour_waypoints(point, tilts=DEMO_TILTS) -> np.ndarray:
    """The 4 waypoints [4, 3] of one pour at the pour point ``point`` (x, y) with the tilts ``tilts``."""
    return np.c_[np.repeat(np.asarray(point, dtype=float)[None], ATTEMPT_WAYPOINTS, axis=0), tilts]


def demo_pour(rng: np.random.Generator, cup_centre: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """One demonstrated pour [4, 3] into the cup at ``cup_centre``, with the demonstrator's jitter."""
    radius = DEMO_JITTER * np.sqrt(rng.random())
    angle = rng.uniform(0.0, 2.0 * np.pi)
    point = cup_centre - offset + radius * np.array([np.cos(angle), np.sin(angle)])
    tilts = np.array(DEMO_TILTS)
    tilts = tilts + rng.uniform(-DEMO_TILT_JITTER, DEMO_TILT_JITTER, size=ATTEMPT_WAYPOINTS)
    return pour_waypoints(point, tilts)


def pour_order(filled: np.ndarray, count: int) -> list[int]:
    """The next ``count`` cups the demonstrator pours into: the unfilled ones nearest-first (cups are listed
    nearest-first), the last one repeated when fewer are left; cup 0 when all are filled."""
    open_cups = np.flatnonzero(~filled).tolist() or [0]
    return [open_cups[min(k, len(open_cups) - 1)] for k in range(count)]
