"""object_manipulation's MuJoCo scene: geometry, the grasp physics (weld, grip load, slip) and the controller.

:class:`GraspScene` is the physics half of :class:`~ccdp.tasks.object_manipulation.env.ObjectManipulation`
(a mixin over :class:`~ccdp.tasks.base.TaskEnv`'s per-scene ``models`` / ``datas``); the package
docstring explains the physics.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from ccdp.tasks.base import ASSETS, mujoco
from ccdp.tasks.object_manipulation.primitives import GRIP_COLUMNS, GRIP_ON

ASSET = "object_manipulation.xml"

# Mass categories (the hidden parameter).
NOMINAL_MASS = (0.3, 1.0, 3.0)  # kg: light, medium, heavy
MASS_JITTER = 0.05  # relative, uniform

# Geometry (must agree with assets/object_manipulation.xml; a test checks it).
HALF = 0.04  # the cube's half side
PALM_HALF = 0.02  # the palm box's half side
START = np.array([-0.12, 0.0])  # the start pad's centre (x, y)
GOAL = np.array([0.12, 0.0])  # the goal pad's centre
REST_Z = HALF  # the cube's centre height when it rests on the table
RIGHT_REST = np.array([0.0, -0.22, 0.20])  # the hands' rest positions (palm centre)
LEFT_REST = np.array([0.0, 0.22, 0.20])
FRICTION = 0.5  # cube-table sliding friction
PALM_CONTYPE, PALM_CONAFFINITY = 2, 1  # the palms' collision bits (the MJCF's)
SERVO_KP = 1000.0  # N/m, the position servos' stiffness (the MJCF's kp)

# Grasp physics.
GRIP_LIMIT = 8.0  # N of load one pinch grip carries before it slips
GRASP_REACH = 0.015  # m: a commanded grip closes on the cube when the palm is this close (the fingers' reach)
LOAD_TAU = 0.03  # s, time constant of the grip-load filter

# Controller and timing.
SEGMENT_STEPS = 50  # physics steps per waypoint (0.4 s at the 8 ms timestep)
CONTROL_EVERY = 2  # physics steps per control tick (target update, grasp logic)
ATTEMPT_WAYPOINTS = 8  # executed waypoints per attempt
POSITION_COLUMNS = [0, 1, 2, 4, 5, 6]  # action columns of the hands' positions (right xyz, left xyz)
FREE_CLEARANCE = 0.01  # m between a palm's path and the cube for a waypoint to count as free space
ACTION_LOW = (-0.35, -0.35, 0.02, 0.0) * 2
ACTION_HIGH = (0.35, 0.35, 0.35, 1.0) * 2

# Outcome thresholds.
GOAL_RADIUS = 0.05  # m, the cube's centre from the goal pad's centre (the pad's radius is 6 cm)
REST_TOLERANCE = 0.01  # m, the cube's height above its rest height that still counts as resting
REST_SPEED = 0.05  # m/s
LIFTED = 0.01  # m the cube must rise to count as lifted
MOVED = 0.01  # m the cube must move to count as touched


def pchip_targets(start: np.ndarray, points: np.ndarray, ticks: int, duration: float) -> np.ndarray:
    """Servo targets [n, ticks, d] through ``points`` [n, d] from ``start`` [d], one segment of ``duration`` each.

    A monotone cubic per coordinate (Fritsch-Carlson: the tangent at an interior point is the harmonic
    mean of the neighbouring slopes, zero where they differ in sign or one is zero), at rest at both
    ends: no overshoot, no wiggle between equal waypoints, smooth through-motion along a carry or a push.
    """
    knots = np.vstack([start, points])
    slope = np.diff(knots, axis=0) / duration  # [n, d]
    tangent = np.zeros_like(knots)
    a, b = slope[:-1], slope[1:]
    same = a * b > 0
    tangent[1:-1] = np.where(same, 2.0 * a * b / np.where(same, a + b, 1.0), 0.0)
    s = (np.arange(1, ticks + 1) / ticks)[None, :, None]
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    p0, p1 = knots[:-1, None], knots[1:, None]
    m0, m1 = tangent[:-1, None] * duration, tangent[1:, None] * duration
    return h00 * p0 + h10 * m0 + h01 * p1 + h11 * m1


@dataclasses.dataclass
class AttemptReport:
    """What the physics did in one scene's last finished attempt (diagnostics; ``env.reports[i]``)."""

    verdict: str  # "placed", "not_lifted", "dropped", "missed" or "short"
    hands_held: int  # most hands that held the cube at once
    peak_load: float  # the filtered grip load (N) at its largest share of the limit
    load_limit: float  # that limit (N): GRIP_LIMIT × the hands holding then (0: nothing held)
    peak_rise: float  # the cube's highest rise above its rest height (m)


@dataclasses.dataclass(frozen=True)
class Layout:
    """Indices read once from the MJCF."""

    hand_qpos: np.ndarray  # [2, 3] qpos addresses of (right, left) x, y, z
    hand_qvel: np.ndarray  # [2, 3]
    object_body: int
    object_qpos: int  # the free joint's qpos address (pos 3, quat 4)
    object_qvel: int
    palms: tuple[int, int]  # geom ids
    object_geom: int
    welds: tuple[int, int]  # equality ids (right, left)
    hand_bodies: tuple[int, int]


@functools.cache
def layout() -> Layout:
    model = mujoco.MjModel.from_xml_path(str(ASSETS / ASSET))
    hands = ("right", "left")
    qpos = np.array([[model.joint(f"{h}_{a}").qposadr[0] for a in "xyz"] for h in hands])
    qvel = np.array([[model.joint(f"{h}_{a}").dofadr[0] for a in "xyz"] for h in hands])
    return Layout(
        hand_qpos=qpos, hand_qvel=qvel,
        object_body=model.body("object").id,
        object_qpos=int(model.joint("object").qposadr[0]),
        object_qvel=int(model.joint("object").dofadr[0]),
        palms=tuple(model.geom(f"{h}_palm").id for h in hands),
        object_geom=model.geom("object").id,
        welds=tuple(model.equality(f"{h}_grasp").id for h in hands),
        hand_bodies=tuple(model.body(f"{h}_hand").id for h in hands),
    )


class GraspScene:
    """The per-scene physics of object_manipulation (mixed into the env: uses ``self.models`` / ``self.datas``)."""

    def init_grasp_state(self, batch: int, action_dim: int) -> None:
        self.layout = layout()
        self._done = np.zeros(batch, dtype=np.int64)  # waypoints executed in the current attempt
        self._executed = np.zeros((batch, ATTEMPT_WAYPOINTS, action_dim))  # the attempt's waypoints
        self._target = np.zeros((batch, 6))  # the servos' current targets (right xyz, left xyz)
        self._offset = np.zeros((batch, 6))  # the grasping hands' servo offsets, set when a grip closes
        self._refused = np.zeros((batch, 2), dtype=bool)  # a hand slipped: no grasp until it releases
        self._load = np.zeros(batch)  # filtered grip load (N)
        self._slipped = np.zeros(batch, dtype=bool)  # a grip slipped in this attempt
        self._peak_rise = np.zeros(batch)  # the cube's highest rise above rest in this attempt
        self._max_held = np.zeros(batch, dtype=np.int64)  # most hands holding the cube at once in this attempt
        self._peak_load = np.zeros((batch, 2))  # [filtered load, its limit] at the largest load / limit ratio

    def reset_scene(self, i: int) -> None:
        """The cube back on the start pad, the hands at rest with open grips, the attempt's record cleared."""
        model, data, lay = self.models[i], self.datas[i], self.layout
        mujoco.mj_resetData(model, data)
        data.eq_active[:] = 0
        for h in (0, 1):
            self._palm_contacts(i, h, True)
        data.qpos[lay.object_qpos: lay.object_qpos + 7] = [*START, REST_Z, 1.0, 0.0, 0.0, 0.0]
        data.qpos[lay.hand_qpos[0]] = RIGHT_REST
        data.qpos[lay.hand_qpos[1]] = LEFT_REST
        self._target[i] = np.r_[RIGHT_REST, LEFT_REST]
        self._offset[i] = 0.0
        data.ctrl[:] = self._target[i]
        mujoco.mj_forward(model, data)
        self._done[i] = 0
        self._executed[i] = np.r_[RIGHT_REST, 0.0, LEFT_REST, 0.0]
        self._refused[i] = False
        self._load[i] = 0.0
        self._slipped[i] = False
        self._peak_rise[i] = 0.0
        self._max_held[i] = 0
        self._peak_load[i] = 0.0

    def object_position(self, i: int) -> np.ndarray:
        return self.datas[i].xpos[self.layout.object_body].copy()

    def held(self, i: int) -> np.ndarray:
        """Which hands hold the cube now (their weld is on): bool [2]."""
        return self.datas[i].eq_active[list(self.layout.welds)].astype(bool)

    def execute(self, i: int, chunk: np.ndarray) -> np.ndarray:
        """Track the waypoints of ``chunk`` [p, 8] that fit in the current attempt; the state after each [p, 12].

        The servo targets follow a monotone cubic (PCHIP, per coordinate) through the waypoints,
        starting from the current targets and coming to rest at the chunk's last waypoint, one waypoint
        per SEGMENT_STEPS; a segment that is free space (no grasp, the cube at rest and both palms'
        paths clear of it) is kinematic: the hands are placed at its end. Waypoints past the attempt's
        end (or after the cube came to rest on the goal) are not executed.
        """
        n = int(min(len(chunk), ATTEMPT_WAYPOINTS - self._done[i]))
        if self.resting_on_goal(i):
            n = 0  # solved: nothing more to do in this attempt
        if n:
            waypoints = np.asarray(chunk[:n], dtype=float)
            model = self.models[i]
            targets = pchip_targets(self._target[i], waypoints[:, POSITION_COLUMNS],
                                    SEGMENT_STEPS // CONTROL_EVERY, SEGMENT_STEPS * model.opt.timestep)
            targets = np.clip(targets, model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1])
        states = []
        for k in range(len(chunk)):
            if k < n:
                self._executed[i, self._done[i]] = waypoints[k]
                grip = waypoints[k, GRIP_COLUMNS] > GRIP_ON
                if self._free_space(i, self._target[i], targets[k, -1]):
                    self._place_hands(i, targets[k, -1], grip)
                else:
                    self._track(i, targets[k], grip)
                self._target[i] = targets[k, -1]
                self._done[i] += 1
            states.append(self.observe(i))
        return np.stack(states)

    def _track(self, i: int, targets: np.ndarray, grip: np.ndarray) -> None:
        """One waypoint: the servo targets [ticks, 6], CONTROL_EVERY physics steps each, the grasp logic every tick."""
        data = self.datas[i]
        alpha = 1.0 - np.exp(-CONTROL_EVERY * self.models[i].opt.timestep / LOAD_TAU)
        for target in targets:
            data.ctrl[:] = target + self._offset[i]
            self.physics_step(i, CONTROL_EVERY)
            self._grasp_logic(i, grip, alpha)

    def _free_space(self, i: int, start: np.ndarray, end: np.ndarray) -> bool:
        """No hand holds the cube, the cube is at rest, and both palms' paths keep FREE_CLEARANCE from it.

        The path of a palm lies in the box its endpoints span (the cubic is monotone per coordinate),
        grown by the palm's half side; the cube's box is its world bounding box (rotated corners).
        """
        data, lay = self.datas[i], self.layout
        if data.eq_active[lay.welds[0]] or data.eq_active[lay.welds[1]]:
            return False
        if np.abs(data.qvel[lay.object_qvel: lay.object_qvel + 6]).max() > REST_SPEED:
            return False
        centre = data.xpos[lay.object_body]
        extent = np.abs(data.xmat[lay.object_body].reshape(3, 3)) @ np.full(3, HALF) + PALM_HALF + FREE_CLEARANCE
        for h in range(2):
            a, b = start[3 * h: 3 * h + 3], end[3 * h: 3 * h + 3]
            if (np.minimum(a, b) < centre + extent).all() and (np.maximum(a, b) > centre - extent).all():
                return False
        return True

    def _place_hands(self, i: int, target: np.ndarray, grip: np.ndarray) -> None:
        """A kinematic free-space move: both hands at ``target`` (right xyz, left xyz), at rest."""
        data, lay = self.datas[i], self.layout
        for h in range(2):
            data.qpos[lay.hand_qpos[h]] = target[3 * h: 3 * h + 3] + self._offset[i, 3 * h: 3 * h + 3]
            data.qvel[lay.hand_qvel[h]] = 0.0
            if not grip[h]:
                self._refused[i, h] = False  # an open hand may grasp again
        data.ctrl[:] = target + self._offset[i]
        mujoco.mj_forward(self.models[i], data)
        self.frame(i)

    def _grasp_logic(self, i: int, grip: np.ndarray, alpha: float) -> None:
        """Release, engage and slip (see the package docstring); runs every control tick, so kept scalar."""
        model, data, lay = self.models[i], self.datas[i], self.layout
        active = data.eq_active
        n = 0
        for h in (0, 1):
            eq = lay.welds[h]
            if not grip[h]:
                if active[eq]:
                    self._release(i, h)
                self._refused[i, h] = False
            elif not active[eq] and not self._refused[i, h]:
                distance = mujoco.mj_geomDistance(model, data, lay.palms[h], lay.object_geom, GRASP_REACH, None)
                if distance < GRASP_REACH:
                    self._engage(i, h)
            n += int(active[eq])
        rise = data.xpos[lay.object_body, 2] - REST_Z
        if rise > self._peak_rise[i]:
            self._peak_rise[i] = rise
        if n == 0:
            self._load[i] = 0.0
            return
        self._max_held[i] = max(self._max_held[i], n)
        # the active welds' rows lead the constraint arrays (equality rows first, in equality order), 6 each:
        # rows 0-2 (and 6-8) are their translational forces on the cube in the world frame
        f = data.efc_force
        if data.nefc < 6 * n:  # a weld switched on since the last physics step: its rows exist after the next one
            return
        fx, fy, fz = f[0], f[1], f[2]
        if n == 2:
            fx, fy, fz = fx + f[6], fy + f[7], fz + f[8]
        fz = min(fz, 0.0)  # fz > 0: the hands press the cube down (onto the table): the palm carries that, not the grip
        load = self._load[i] + alpha * (math.sqrt(fx * fx + fy * fy + fz * fz) - self._load[i])
        self._load[i] = load
        limit = n * GRIP_LIMIT
        peak, peak_limit = self._peak_load[i]
        if load * peak_limit >= peak * limit:
            self._peak_load[i] = (load, limit)
        if load > limit:  # the pinch slips: every hand lets go until its grip is released
            for h in (0, 1):
                if active[lay.welds[h]]:
                    self._release(i, h)
                    self._refused[i, h] = True
            self._slipped[i] = True
            self._load[i] = 0.0

    def _engage(self, i: int, h: int) -> None:
        """Switch hand ``h``'s weld on at the current relative pose (relpose = the cube's pose in the hand's frame)."""
        model, data, lay = self.models[i], self.datas[i], self.layout
        hand, body = lay.hand_bodies[h], lay.object_body
        inverse = np.zeros(4)
        mujoco.mju_negQuat(inverse, data.xquat[hand])
        pos = np.zeros(3)
        mujoco.mju_rotVecQuat(pos, data.xpos[body] - data.xpos[hand], inverse)
        quat = np.zeros(4)
        mujoco.mju_mulQuat(quat, inverse, data.xquat[body])
        eq = lay.welds[h]
        model.eq_data[eq, 3:6] = pos
        model.eq_data[eq, 6:10] = quat
        data.eq_active[eq] = 1
        self._palm_contacts(i, h, False)
        # a guarded grasp: the hand's servo re-anchors where the hand is, so the grip starts unloaded (a hand that
        # was still pressing on, or lagging behind, its target does not carry that servo force in the weld); the
        # rest of the attempt's targets of that hand are shifted by the same offset
        joints = lay.hand_qpos[h]
        self._offset[i, 3 * h: 3 * h + 3] += data.qpos[joints] - data.ctrl[3 * h: 3 * h + 3]

    def _release(self, i: int, h: int) -> None:
        self.datas[i].eq_active[self.layout.welds[h]] = 0
        self._palm_contacts(i, h, True)

    def _palm_contacts(self, i: int, h: int, on: bool) -> None:
        """Hand ``h``'s palm collides (open hand) or not (while its grasp holds the cube: the fingers carry it, and
        a palm contact fighting the weld would load the grip with internal force)."""
        model, palm = self.models[i], self.layout.palms[h]
        model.geom_contype[palm] = PALM_CONTYPE if on else 0
        model.geom_conaffinity[palm] = PALM_CONAFFINITY if on else 0

    def resting_on_goal(self, i: int) -> bool:
        data, lay = self.datas[i], self.layout
        pos = data.xpos[lay.object_body]
        speed = np.linalg.norm(data.qvel[lay.object_qvel: lay.object_qvel + 3])
        return bool(np.linalg.norm(pos[:2] - GOAL) <= GOAL_RADIUS and pos[2] - REST_Z <= REST_TOLERANCE
                    and speed <= REST_SPEED and not self.held(i).any())
