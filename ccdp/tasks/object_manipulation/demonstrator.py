"""object_manipulation's privileged demonstrator: the 8 waypoints of each primitive's plan.

Pick and place, by one arm from above or two arms from the sides: pre-grasp (free space), the grasp
pose 2 mm from the cube, close, lift 6 cm | carry half-way, over the goal, lower to 3 mm above the
table, release. Push: above and behind the cube (free space), lowered to 5 cm, five strokes along +x
ending where the cube touches the goal's centre, plus the servo's lag under the cube's friction (the
demonstrator knows the mass), back off 3 cm. Jitter: 3 mm on every target, ±15 % on the lift height.
"""

from __future__ import annotations

import numpy as np

from ccdp.tasks.object_manipulation.primitives import ONE_ARM, TWO_ARM
from ccdp.tasks.object_manipulation.scene import (ATTEMPT_WAYPOINTS, FRICTION, GOAL, HALF, LEFT_REST, PALM_HALF,
                                                  RIGHT_REST, SERVO_KP, START)

GAP = 0.002  # m between palm and cube at the grasp pose
TOP_GRASP_Z = 2 * HALF + PALM_HALF + GAP  # one arm: palm above the cube's top face
SIDE_Y = HALF + PALM_HALF + GAP  # two arms: palms beside the cube's ±y faces
SIDE_Z = 0.05  # two arms: palm height at the grasp
PUSH_Z = 0.05  # push: palm height (the upper half of the cube's face: no tipping, μ · 5 cm < 4 cm)
PUSH_BACK = 0.03  # push: the palm starts this far behind the cube's face
PUSH_OVERSHOOT = 0.005  # push: the palm's last target beyond contact at the goal, besides the servo's lag
PUSH_APPROACH = 0.08  # push: the palm comes down from this high above its push height
PUSH_STROKES = (0.2, 0.4, 0.65, 0.9, 1.0)  # push: the strokes' cumulative share of the push (w2 .. w6)
LIFT = 0.06  # m the pick primitives lift the cube (nominal)
PLACE_HOVER = 0.003  # m above the table the pick primitives release the cube
APPROACH = 0.06  # m above / beside the grasp pose where the hands pre-grasp
DEMO_JITTER = 0.003  # m, uniform per target coordinate (horizontal)
DEMO_LIFT_SPREAD = 0.15  # relative spread of the lift height (uniform)
REST_WAYPOINT = (np.r_[RIGHT_REST, 0.0], np.r_[LEFT_REST, 0.0])  # (right, left) hands at rest, open


def _pick_hand(sign: float, x: tuple[float, float], y: tuple[float, float], z: float, lift: float,
               pre: tuple[float, float, float]) -> np.ndarray:
    """One hand's 8 waypoints [8, 4] of a pick and place: grasp at (x0, sign·y0, z), place at (x1, sign·y1)."""
    (x0, x1), (y0, y1) = x, y
    dy = pre[1] * sign
    return np.array([
        [x0, sign * y0 + dy, z + pre[2], 0],  # pre-grasp
        [x0, sign * y0, z, 0],  # the grasp pose, open
        [x0, sign * y0, z, 1],  # close
        [x0, sign * y0, z + lift, 1],  # lift
        [(x0 + x1) / 2, sign * (y0 + y1) / 2, z + lift, 1],  # carry half-way
        [x1, sign * y1, z + lift, 1],  # over the goal
        [x1, sign * y1, z + PLACE_HOVER, 1],  # lower, just above the table
        [x1, sign * y1, z + PLACE_HOVER, 0],  # release
    ])


def plan(primitive: int, mass: float, rng: np.random.Generator) -> np.ndarray:
    """The demonstrator's 8 waypoints [8, 8] of ``primitive`` for a cube of ``mass`` (jitter drawn from ``rng``)."""
    j = lambda: float(rng.uniform(-DEMO_JITTER, DEMO_JITTER))  # noqa: E731
    lift = LIFT * rng.uniform(1.0 - DEMO_LIFT_SPREAD, 1.0 + DEMO_LIFT_SPREAD)
    rest_left = np.tile(REST_WAYPOINT[1], (ATTEMPT_WAYPOINTS, 1))
    xs, xg = START[0], GOAL[0]
    if primitive == ONE_ARM:  # from above
        x, y = (xs + j(), xg + j()), (j(), j())
        return np.concatenate([_pick_hand(1.0, x, y, TOP_GRASP_Z, lift, (0.0, 0.0, APPROACH)), rest_left], axis=1)
    if primitive == TWO_ARM:  # from the sides, a gap of 2 to 3 mm
        x = (xs + j(), xg + j())
        side = SIDE_Y + abs(j()) / 3
        z = SIDE_Z + j()
        hands = [_pick_hand(sign, x, (side, side), z, lift, (0.0, APPROACH, 0.0)) for sign in (-1.0, 1.0)]
        return np.concatenate(hands, axis=1)
    # push: the right palm behind the cube's -x face, then along +x to the goal
    y0, z0 = j(), PUSH_Z + j()
    behind = xs - HALF - PALM_HALF - PUSH_BACK
    lag = FRICTION * mass * 9.81 / SERVO_KP  # the servo's lag under the sliding friction
    end = xg - HALF - PALM_HALF + PUSH_OVERSHOOT + lag + j()
    strokes = behind + (end - behind) * np.array(PUSH_STROKES)
    right = np.array([
        [behind, y0, z0 + PUSH_APPROACH, 0],  # above, behind the cube
        [behind, y0, z0, 0],  # lowered behind it
        *[[x, y0, z0, 0] for x in strokes],  # push
        [end - PUSH_BACK, y0, z0, 0],  # back off
    ])
    return np.concatenate([right, rest_left], axis=1)
