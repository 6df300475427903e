"""object_manipulation (OM): move a box of hidden mass from a start pad to a goal pad (paper §V-C).

Two floating pinch grippers (``right_hand``, ``left_hand``: three slide joints
each, position servos limited to 40 N per axis, gravity compensated) stand
over a table. An 8 cm cube rests on the start pad at (-0.12, 0); the goal pad
is at (+0.12, 0). The cube's mass is the hidden parameter, one of three
categories written into the scene's own model copy (``model.body_mass`` and
the cube's inertia m s²/6), each jittered by ±5 %:

========  ======  ==================  =======================================
class     mass    cheapest primitive  why
========  ======  ==================  =======================================
light     0.3 kg  0: one arm          weight 2.9 N < one grip's 8 N
medium    1.0 kg  1: two arms         9.8 N > 8 N, but < two grips' 16 N
heavy     3.0 kg  2: push             29 N > 16 N; a push needs only the
                                      table friction 0.5 · 29 N = 15 N < 40 N
========  ======  ==================  =======================================

The grasp (weld-style). A hand whose grip is commanded (grip > 0.5) and whose
palm is within ``GRASP_REACH`` = 6 mm of the cube (``mj_geomDistance``)
switches its weld equality on (``data.eq_active``), anchored at the current
relative pose, so nothing snaps. A pinch grip holds by friction, so it carries
a bounded load: at every control tick the task reads the welds' constraint
forces (``data.efc_force``: the active welds' rows lead the constraint
arrays, six each, the first three their force in the world frame; a test
checks the layout and that two still hands carry the cube's weight), sums them over the hands
that hold (internal squeeze between two hands cancels in the sum: ideal load
sharing) and low-pass filters the magnitude (τ = ``LOAD_TAU``). When that load
exceeds ``GRIP_LIMIT`` = 8 N per holding hand, the grip slips: every weld
switches off and a hand cannot grasp again until its grip is released. So the
limits, read from the simulation, decide:

- one arm lifts the light cube (load ≈ 2.9 N plus inertia); on the medium one
  the load passes 8 N while the cube still rests on the table: the grip
  slips and the cube does not lift ("not_lifted");
- two arms lift light and medium cubes (≤ 4.9 N per hand); on the heavy cube
  the load passes 16 N first: "not_lifted";
- pushing (no grip: the palm's face against the cube's -x face, 5 cm above
  the table) moves all three; the servo's 40 N exceeds the heavy cube's
  sliding friction (μ = 0.5: 15 N) with room to spare.

Action a_t: a waypoint of both hands [8] = (right x, y, z, grip, left x, y, z,
grip), positions in metres in the world frame (the palm centre; the table top
is z = 0), grip in [0, 1] (closed above 0.5). Bounds: x, y in ±0.35, z in
[0.02, 0.35]. Horizon (paper Table I): H = 2, L = 8, p = 4. One attempt is
``ATTEMPT_WAYPOINTS`` = 8 executed waypoints, so with p = 4 it spans
``chunks_per_attempt`` = 2 env steps: ``outcome`` reports ``attempt_over``
only at the end of the second chunk (or at once on success), and
``implicit_ok`` / ``primitive`` are None mid-attempt. The observation carries
the attempt's phase so the policy knows where it is.

Controller (one waypoint = ``SEGMENT_STEPS`` = 50 physics steps of 8 ms,
0.4 s): the servo targets follow a monotone cubic through the chunk's
waypoints (PCHIP per coordinate: no overshoot, a stop wherever a coordinate
turns or two waypoints coincide, smooth through-motion along a carry or a
push, at rest at the chunk's end), updated every ``CONTROL_EVERY`` = 2 steps,
where the grasp logic (engage, slip, release) runs too. Contact, lifting,
carrying and pushing are dynamic; a waypoint in free space (no hand holds the
cube, the cube is at rest and both palms' paths keep ``FREE_CLEARANCE`` =
1 cm from its bounding box) is kinematic: the hands are placed at its end, as
button_pressing does. The demonstrator's accelerations stay below 0.3 g, so
the load of two hands under the medium cube peaks at ≤ 76 % of their limit
and that of one hand under the light cube at ≤ 61 % (measured over 900
jittered attempts at the ±5 % mass extremes; a test asserts < 80 %). One
attempt simulates at most 350 ``mj_step`` (a pick and place: the pre-grasp
approach is free space; a push 300; a lift that slips 150 to 200, since the
empty hands then move in free space): 2-4 ms of physics and 3-7 ms of CPU
with the Python control loop, measured on this shared 2-core machine. The
integrator is Euler: with implicitfast a pushed heavy cube exploded at this
timestep.

Outcome, read from the physics after each chunk:

- success: the cube rests on the goal pad: centre within ``GOAL_RADIUS`` =
  4 cm of the pad's centre (horizontally), at rest height (± 1 cm), held by
  no hand and slower than 5 cm/s;
- otherwise, at the end of the attempt, a failure with a verdict
  (``env.verdicts[i]``): "not_lifted" (a grip slipped before the cube rose
  ``LIFTED`` = 1 cm), "dropped" (a grip slipped after it rose), "missed" (the
  cube moved less than 1 cm) or "short" (it moved but does not rest on the
  goal pad). ``env.reports[i]`` (:class:`AttemptReport`) keeps the last
  attempt's physics: verdict, hands that held, peak grip load and its limit,
  the cube's highest rise.

After a failure the cube is put back on the start pad (as a helper would)
and the hands return to rest, so attempts are independent. Observation x_t
[12]: both palms' positions, the cube's position, whether each hand holds it
(the weld is on: a hand feels that) and the attempt's phase (executed
waypoints / 8); nothing about the mass. Final state [3]: the cube's position
when the attempt ended.

Primitive (key feature z, ``num_primitives`` = 3, and the demonstrator's mode
label, ``num_modes`` = 3): 0 one-arm pick-and-place, 1 bimanual
pick-and-place, 2 push, in cost order. ``classify_primitive(chunk)`` labels
any chunk from its grip commands: two hands that grip → 1, one → 0, none →
2; the executed primitive of an attempt is that label of its 8 executed
waypoints, and on the demonstrator's (and perturbed) chunks it agrees with
the physics (how many hands held the cube, or, for the push, that no hand
held it and the cube moved; tests check it).

Implicit objective (``implicit_scope`` = "episode"): respect the cost order,
i.e. never use a costlier primitive than the cheapest feasible one for the
mass (light: one arm; medium: two arms; heavy: push). Per attempt
``implicit_ok`` = (primitive <= cheapest feasible primitive).

Demonstrations (the ``demo`` split): the demonstrator knows the mass and uses
its cheapest feasible primitive, and the demo split draws the mass classes
with probabilities 70 / 20 / 10 %, so the demonstrations use one arm, two
arms and pushing 70 / 20 / 10 % of the time, always succeed at the first
attempt and always respect the order. Its plans (``plan``): pick and place,
by one arm from above or two arms from the sides: pre-grasp (free space),
the grasp pose 2 mm from the cube, close, lift 6 cm | carry half-way, over
the goal, lower to 3 mm above the table, release; push: above and behind the
cube (free space), lowered to 5 cm, five strokes along +x ending where the
cube touches the goal's centre, plus the servo's lag under the cube's
friction (the demonstrator knows the mass) | ..., back off 3 cm. The jitter
(3 mm on every target, ±15 % on the lift height) draws from the scene's own
generator; the plan is drawn at the start of the attempt and continued at the
second chunk, whose last four waypoints repeat the final one.

Calibration (``val`` and ``test`` splits, budget). The test draws light /
medium / heavy with probabilities (0.10, 0.15, 0.75) and the budget is
``default_budget`` = 3 attempts (DESIGN.md says 5; see below). A light cube
yields to every primitive, a medium one to two arms or a push (p = 0.3 per
attempt), a heavy one only to a push (p = 0.1). A policy that samples the
primitives 70 / 20 / 10 at every attempt, ignoring its failures (the paper's
DP), succeeds with probability

    0.10 · 1 + 0.15 · (1 - 0.7³) + 0.75 · (1 - 0.9³) = 0.100 + 0.099 + 0.203 = 0.402,

the paper's DP success (40 %). A policy that never repeats a failed
primitive succeeds within 3 attempts always, and trying them in cost order
(one arm, two arms, push) succeeds within 3 and always respects the order,
which is why the budget is 3, the number of primitives: with 5 attempts even
an all-heavy test gives DP 1 - 0.9⁵ = 0.41, and any mixture more, so no mass
distribution would bring DP near 40 %. The same DP respects the order in an
episode with probability 0.10 · 0.7 + 0.15 · (2/3 · (1 - 0.7³) + 0.7³) +
0.75 · 1 = 0.937 (paper: 88 %).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from ccdp.tasks.base import ASSETS, Demonstration, Outcome, TaskEnv, mujoco
from ccdp.tasks.registry import register_task

# Mass categories (the hidden parameter) and their cheapest feasible primitive.
MASS_CLASSES = ("light", "medium", "heavy")
NOMINAL_MASS = (0.3, 1.0, 3.0)  # kg
MASS_JITTER = 0.05  # relative, uniform
DEMO_CLASS_PROBS = (0.7, 0.2, 0.1)  # demo split: with the cheapest primitive, the demos use 70 / 20 / 10 %
TEST_CLASS_PROBS = (0.10, 0.15, 0.75)  # val / test splits (calibration in the module docstring)

# Primitives, in cost order.
PRIMITIVES = ("one_arm", "two_arm", "push")
ONE_ARM, TWO_ARM, PUSH = range(3)
CHEAPEST_FEASIBLE = (ONE_ARM, TWO_ARM, PUSH)  # per mass class

# Geometry (must agree with assets/object_manipulation.xml; a test checks it).
HALF = 0.04  # the cube's half side
PALM_HALF = 0.02  # the palm box's half side
START = np.array([-0.12, 0.0])  # the start pad's centre (x, y)
GOAL = np.array([0.12, 0.0])  # the goal pad's centre
REST_Z = HALF  # the cube's centre height when it rests on the table
RIGHT_REST = np.array([0.0, -0.22, 0.20])  # the hands' rest positions (palm centre)
LEFT_REST = np.array([0.0, 0.22, 0.20])
FRICTION = 0.5  # cube-table sliding friction

# Grasp physics.
GRIP_LIMIT = 8.0  # N of load one pinch grip carries before it slips
GRASP_REACH = 0.006  # m: a commanded grip closes on the cube when the palm is this close
LOAD_TAU = 0.03  # s, time constant of the grip-load filter
GRIP_ON = 0.5  # grip commands above this close the hand

# Controller and timing.
SEGMENT_STEPS = 50  # physics steps per waypoint (0.4 s at the 8 ms timestep)
CONTROL_EVERY = 2  # physics steps per control tick (target update, grasp logic)
ATTEMPT_WAYPOINTS = 8  # executed waypoints per attempt
POSITION_COLUMNS = [0, 1, 2, 4, 5, 6]  # action columns of the hands' positions (right xyz, left xyz)
GRIP_COLUMNS = [3, 7]
FREE_CLEARANCE = 0.01  # m between a palm's path and the cube for a waypoint to count as free space
ACTION_LOW = (-0.35, -0.35, 0.02, 0.0) * 2
ACTION_HIGH = (0.35, 0.35, 0.35, 1.0) * 2

# Outcome thresholds.
GOAL_RADIUS = 0.04  # m, the cube's centre from the goal pad's centre
REST_TOLERANCE = 0.01  # m, the cube's height above its rest height that still counts as resting
REST_SPEED = 0.05  # m/s
LIFTED = 0.01  # m the cube must rise to count as lifted
MOVED = 0.01  # m the cube must move to count as touched

# The demonstrator's plan (palm centre heights and offsets) and jitter.
GAP = 0.002  # m between palm and cube at the grasp pose
TOP_GRASP_Z = 2 * HALF + PALM_HALF + GAP  # one arm: palm above the cube's top face
SIDE_Y = HALF + PALM_HALF + GAP  # two arms: palms beside the cube's ±y faces
SIDE_Z = 0.05  # two arms: palm height at the grasp
PUSH_Z = 0.05  # push: palm height (the upper half of the cube's face: no tipping, μ · 5 cm < 4 cm)
PUSH_BACK = 0.03  # push: the palm starts this far behind the cube's face
PUSH_OVERSHOOT = 0.005  # push: the palm's last target beyond contact at the goal, besides the servo's lag
PUSH_APPROACH = 0.08  # push: the palm comes down from this high above its push height
PUSH_STROKES = (0.2, 0.4, 0.65, 0.9, 1.0)  # push: the strokes' cumulative share of the push (w2 .. w6)
SERVO_KP = 1000.0  # N/m, the position servos' stiffness (the MJCF's kp)
LIFT = 0.06  # m the pick primitives lift the cube (nominal)
PLACE_HOVER = 0.003  # m above the table the pick primitives release the cube
APPROACH = 0.06  # m above / beside the grasp pose where the hands pre-grasp
DEMO_JITTER = 0.003  # m, uniform per target coordinate (horizontal)
DEMO_LIFT_SPREAD = 0.15  # relative spread of the lift height (uniform)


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
    model = mujoco.MjModel.from_xml_path(str(ASSETS / ObjectManipulation.asset))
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


def grips(chunk: np.ndarray) -> np.ndarray:
    """Which hands a chunk [..., L, 8] closes at some waypoint: bool [..., 2] (right, left)."""
    chunk = np.asarray(chunk)
    return np.stack([chunk[..., 3].max(axis=-1) > GRIP_ON, chunk[..., 7].max(axis=-1) > GRIP_ON], axis=-1)


@register_task("object_manipulation")
class ObjectManipulation(TaskEnv):
    """Two pinch grippers, a cube of hidden mass; pick it with one or two arms, or push it. See the module docstring."""

    name = "object_manipulation"
    asset = "object_manipulation.xml"
    action_dim = 8
    obs_dim = 12
    final_state_dim = 3
    action_low = ACTION_LOW
    action_high = ACTION_HIGH
    default_history = 2
    default_predict = 8
    default_execute = 4
    default_budget = 3
    chunks_per_attempt = 2  # ATTEMPT_WAYPOINTS / default_execute
    num_modes = len(PRIMITIVES)
    num_primitives = len(PRIMITIVES)
    has_implicit_objective = True
    implicit_scope = "episode"
    substeps = SEGMENT_STEPS

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.layout = layout()
        B = self.batch_size[0]
        self._done = np.zeros(B, dtype=np.int64)  # waypoints executed in the current attempt
        self._executed = np.zeros((B, ATTEMPT_WAYPOINTS, self.action_dim))  # the attempt's waypoints
        self._target = np.zeros((B, 6))  # the servos' current targets (right xyz, left xyz)
        self._refused = np.zeros((B, 2), dtype=bool)  # a hand slipped: no grasp until it releases
        self._load = np.zeros(B)  # filtered grip load (N)
        self._slipped = np.zeros(B, dtype=bool)  # a grip slipped in this attempt
        self._peak_rise = np.zeros(B)  # the cube's highest rise above rest in this attempt
        self._max_held = np.zeros(B, dtype=np.int64)  # most hands holding the cube at once in this attempt
        self._peak_load = np.zeros((B, 2))  # [filtered load, its limit] at the largest load / limit ratio
        self.reports: list[AttemptReport | None] = [None] * B  # the last finished attempt, per scene
        self._plans: list[np.ndarray | None] = [None] * B  # the demonstrator's plan of the current attempt
        self.verdicts: list[str] = ["none"] * B

    # ------------------------------------------------------------ scenario
    def sample_scenario(self, rng: np.random.Generator) -> dict:
        """The mass class (70 / 20 / 10 % in the demo split, 10 / 15 / 75 % otherwise) and the mass."""
        probs = DEMO_CLASS_PROBS if self.split == "demo" else TEST_CLASS_PROBS
        k = int(rng.choice(len(MASS_CLASSES), p=probs))
        mass = NOMINAL_MASS[k] * rng.uniform(1.0 - MASS_JITTER, 1.0 + MASS_JITTER)
        return {"mass_class": k, "mass": float(mass)}

    def apply_scenario(self, i: int, scenario: dict) -> None:
        """Write the cube's mass (and its inertia m s² / 6) into scene ``i``'s model; put everything at rest."""
        model = self.models[i]
        body = self.layout.object_body
        model.body_mass[body] = scenario["mass"]
        model.body_inertia[body] = scenario["mass"] * (2 * HALF) ** 2 / 6.0
        self.verdicts[i] = "none"
        self.reports[i] = None
        self.begin_attempt(i)

    def begin_attempt(self, i: int) -> None:
        """The cube back on the start pad, the hands at rest with open grips."""
        model, data, lay = self.models[i], self.datas[i], self.layout
        mujoco.mj_resetData(model, data)
        data.eq_active[:] = 0
        data.qpos[lay.object_qpos: lay.object_qpos + 7] = [*START, REST_Z, 1.0, 0.0, 0.0, 0.0]
        data.qpos[lay.hand_qpos[0]] = RIGHT_REST
        data.qpos[lay.hand_qpos[1]] = LEFT_REST
        self._target[i] = np.r_[RIGHT_REST, LEFT_REST]
        data.ctrl[:] = self._target[i]
        mujoco.mj_forward(model, data)
        self.frame(i)
        self._done[i] = 0
        self._executed[i] = self.rest_action(i)
        self._refused[i] = False
        self._load[i] = 0.0
        self._slipped[i] = False
        self._peak_rise[i] = 0.0
        self._max_held[i] = 0
        self._peak_load[i] = 0.0
        self._plans[i] = None

    def rest_action(self, i: int) -> np.ndarray:
        return np.r_[RIGHT_REST, 0.0, LEFT_REST, 0.0]

    # ------------------------------------------------------------ physics
    def object_position(self, i: int) -> np.ndarray:
        return self.datas[i].xpos[self.layout.object_body].copy()

    def held(self, i: int) -> np.ndarray:
        """Which hands hold the cube now (their weld is on): bool [2]."""
        return self.datas[i].eq_active[list(self.layout.welds)].astype(bool)

    def observe(self, i: int) -> np.ndarray:
        data, lay = self.datas[i], self.layout
        return np.concatenate([data.qpos[lay.hand_qpos[0]], data.qpos[lay.hand_qpos[1]],
                               data.xpos[lay.object_body], self.held(i).astype(float),
                               [self._done[i] / ATTEMPT_WAYPOINTS]])

    def execute(self, i: int, chunk: np.ndarray) -> np.ndarray:
        """Track the waypoints of ``chunk`` [p, 8] that fit in the current attempt; the state after each [p, 12].

        The servo targets follow a monotone cubic (PCHIP, per coordinate) through the waypoints,
        starting from the current targets and coming to rest at the chunk's last waypoint, one waypoint
        per SEGMENT_STEPS; a segment that is free space (no grasp, the cube at rest and both palms'
        paths clear of it) is kinematic: the hands are placed at its end.
        """
        n = int(min(len(chunk), ATTEMPT_WAYPOINTS - self._done[i]))
        if self._resting_on_goal(i):
            n = 0  # solved: nothing more to do in this attempt
        states = []
        if n:
            waypoints = np.asarray(chunk[:n], dtype=float)
            targets = pchip_targets(self._target[i], waypoints[:, POSITION_COLUMNS],
                                    SEGMENT_STEPS // CONTROL_EVERY, SEGMENT_STEPS * self.models[i].opt.timestep)
            targets = np.clip(targets, self.models[i].actuator_ctrlrange[:, 0], self.models[i].actuator_ctrlrange[:, 1])
        for k, waypoint in enumerate(chunk):
            if k < n:
                self._executed[i, self._done[i]] = waypoint
                start = self._target[i].copy()
                if self._free_space(i, start, targets[k, -1]):
                    self._place_hands(i, targets[k, -1], waypoint[GRIP_COLUMNS] > GRIP_ON)
                else:
                    self._track(i, targets[k], waypoint[GRIP_COLUMNS] > GRIP_ON)
                self._target[i] = targets[k, -1]
                self._done[i] += 1
            states.append(self.observe(i))
        return np.stack(states)

    def _track(self, i: int, targets: np.ndarray, grip: np.ndarray) -> None:
        """One waypoint: the servo targets [ticks, 6], CONTROL_EVERY physics steps each, the grasp logic every tick."""
        model, data = self.models[i], self.datas[i]
        alpha = 1.0 - np.exp(-CONTROL_EVERY * model.opt.timestep / LOAD_TAU)
        for target in targets:
            data.ctrl[:] = target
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
            data.qpos[lay.hand_qpos[h]] = target[3 * h: 3 * h + 3]
            data.qvel[lay.hand_qvel[h]] = 0.0
            if not grip[h]:
                self._refused[i, h] = False  # an open hand may grasp again
        data.ctrl[:] = target
        mujoco.mj_forward(self.models[i], data)
        self.frame(i)

    def _grasp_logic(self, i: int, grip: np.ndarray, alpha: float) -> None:
        """Release, engage and slip (see the module docstring); runs every control tick, so kept scalar."""
        model, data, lay = self.models[i], self.datas[i], self.layout
        active = data.eq_active
        n = 0
        for h in (0, 1):
            eq = lay.welds[h]
            if not grip[h]:
                active[eq] = 0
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
        load = self._load[i] + alpha * (math.sqrt(fx * fx + fy * fy + fz * fz) - self._load[i])
        self._load[i] = load
        limit = n * GRIP_LIMIT
        peak, peak_limit = self._peak_load[i]
        if load * peak_limit >= peak * limit:
            self._peak_load[i] = (load, limit)
        if load > limit:  # the pinch slips: every hand lets go until its grip is released
            for h in (0, 1):
                if active[lay.welds[h]]:
                    active[lay.welds[h]] = 0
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

    def _resting_on_goal(self, i: int) -> bool:
        data, lay = self.datas[i], self.layout
        pos = data.xpos[lay.object_body]
        speed = np.linalg.norm(data.qvel[lay.object_qvel: lay.object_qvel + 3])
        return bool(np.linalg.norm(pos[:2] - GOAL) <= GOAL_RADIUS and pos[2] - REST_Z <= REST_TOLERANCE
                    and speed <= REST_SPEED and not self.held(i).any())

    def outcome(self, i: int) -> Outcome:
        """Success as soon as the cube rests on the goal pad; otherwise a failure when the attempt's 8 waypoints ran."""
        success = self._resting_on_goal(i)
        over = success or self._done[i] >= ATTEMPT_WAYPOINTS
        final = self.object_position(i)
        if not over:
            return Outcome(success=False, attempt_over=False, final_state=final, implicit_ok=None, primitive=None)
        primitive = int(self.classify_primitive(self._executed[i, : max(self._done[i], 1)]))
        cheapest = CHEAPEST_FEASIBLE[self.scenarios[i]["mass_class"]]
        if success:
            self.verdicts[i] = "placed"
        elif self._slipped[i]:
            self.verdicts[i] = "dropped" if self._peak_rise[i] >= LIFTED else "not_lifted"
        elif np.linalg.norm(final - np.r_[START, REST_Z]) < MOVED:
            self.verdicts[i] = "missed"
        else:
            self.verdicts[i] = "short"
        self.reports[i] = AttemptReport(self.verdicts[i], int(self._max_held[i]), float(self._peak_load[i, 0]),
                                        float(self._peak_load[i, 1]), float(self._peak_rise[i]))
        return Outcome(success=bool(success), attempt_over=True, final_state=final,
                       implicit_ok=bool(primitive <= cheapest), primitive=primitive)

    # ------------------------------------------------------------ primitives
    @staticmethod
    def classify_primitive(chunk: np.ndarray) -> np.ndarray | int:
        """The primitive of a chunk [L, 8] (an int) or of chunks [M, L, 8] (an int array [M]).

        From the grip commands: both hands close at some waypoint → 1 (two arms), one hand → 0 (one
        arm), none → 2 (push).
        """
        g = grips(chunk)
        n = g.sum(axis=-1)
        label = np.where(n == 2, TWO_ARM, np.where(n == 1, ONE_ARM, PUSH))
        return int(label) if label.ndim == 0 else label

    # ------------------------------------------------------------ demos
    def plan(self, i: int, primitive: int) -> np.ndarray:
        """The demonstrator's 8 waypoints [8, 8] of ``primitive`` in scene ``i`` (jitter from ``self.rngs[i]``).

        Pick and place (one arm from above, two arms from the sides): pre-grasp, grasp pose, close, lift |
        carry half-way, over the goal, lower, release. Push: above and behind the cube, lowered, four strokes
        along +x | ..., back off. The first four waypoints are the first chunk (p = 4).
        """
        rng = self.rngs[i]
        j = lambda: float(rng.uniform(-DEMO_JITTER, DEMO_JITTER))  # noqa: E731
        lift = LIFT * rng.uniform(1.0 - DEMO_LIFT_SPREAD, 1.0 + DEMO_LIFT_SPREAD)
        rest_r, rest_l = np.r_[RIGHT_REST, 0.0], np.r_[LEFT_REST, 0.0]
        xs, xg = START[0], GOAL[0]
        if primitive in (ONE_ARM, TWO_ARM):
            x0, x1 = xs + j(), xg + j()
            if primitive == ONE_ARM:
                y0, y1, z0 = j(), j(), TOP_GRASP_Z
                pre = (0.0, 0.0, APPROACH)  # from above
            else:
                y0 = y1 = SIDE_Y + abs(j()) / 3  # a gap of 2 to 3 mm
                z0 = SIDE_Z + j()
                pre = (0.0, APPROACH, 0.0)  # from the side
            def hand(sign: float) -> np.ndarray:
                dy = pre[1] * sign
                return np.array([
                    [x0, sign * y0 + dy, z0 + pre[2], 0],  # pre-grasp
                    [x0, sign * y0, z0, 0],  # the grasp pose, open
                    [x0, sign * y0, z0, 1],  # close
                    [x0, sign * y0, z0 + lift, 1],  # lift
                    [(x0 + x1) / 2, sign * (y0 + y1) / 2, z0 + lift, 1],  # carry half-way
                    [x1, sign * y1, z0 + lift, 1],  # over the goal
                    [x1, sign * y1, z0 + PLACE_HOVER, 1],  # lower, just above the table
                    [x1, sign * y1, z0 + PLACE_HOVER, 0],  # release
                ])
            if primitive == ONE_ARM:
                return np.concatenate([hand(1.0), np.tile(rest_l, (8, 1))], axis=1)
            return np.concatenate([hand(-1.0), hand(1.0)], axis=1)
        # push: the right palm behind the cube's -x face, then along +x to the goal
        y0, z0 = j(), PUSH_Z + j()
        behind = xs - HALF - PALM_HALF - PUSH_BACK
        lag = FRICTION * self.scenarios[i]["mass"] * 9.81 / SERVO_KP  # the servo's lag under the sliding friction
        end = xg - HALF - PALM_HALF + PUSH_OVERSHOOT + lag + j()
        strokes = behind + (end - behind) * np.array(PUSH_STROKES)
        right = np.array([
            [behind, y0, z0 + PUSH_APPROACH, 0],  # above, behind the cube
            [behind, y0, z0, 0],  # lowered behind it
            *[[x, y0, z0, 0] for x in strokes],  # push
            [end - PUSH_BACK, y0, z0, 0],  # back off
        ])
        return np.concatenate([right, np.tile(rest_l, (8, 1))], axis=1)

    def demonstrate(self, i: int, predict: int) -> Demonstration:
        """The cheapest feasible primitive for the true mass; its plan is drawn at the attempt's start."""
        primitive = CHEAPEST_FEASIBLE[self.scenarios[i]["mass_class"]]
        if self._done[i] == 0 or self._plans[i] is None:
            self._plans[i] = self.plan(i, primitive)
        rest = self._plans[i][self._done[i]:]
        chunk = np.concatenate([rest, np.repeat(self._plans[i][-1:], max(predict - len(rest), 0), axis=0)])[:predict]
        return Demonstration(chunk=chunk, mode=primitive)
