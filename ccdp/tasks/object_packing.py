"""object_packing (OP): pack twelve cubes into three baskets of capacity 4 (paper §V-D).

Twelve 5 cm cubes wait at random spots on a table; three open baskets stand at
increasing distances from the robot's base (the world origin): 0.345, 0.541
and 0.758 m. Each basket is a square shaft (interior 7 x 7 cm, 1 cm of play
around a cube) whose rim is 0.21 m above its floor: exactly four cubes stack
below the rim. The task is solved when every basket holds four cubes (all
twelve packed). Hidden: how full each basket is (the observation shows
neither the fill levels nor how many cubes were packed so far).

Action a_t: an L = 8 waypoint place trajectory [L, 3] of targets (x, y, z)
for the carried cube's centre, in world metres (H = 0, L = p = 8, paper
Table I). One env step is one attempt: one placement.

Physics of one placement (MuJoCo, dt = 2 ms):

- grasp and carry, kinematic: the current cube is held by the gripper (a mocap
  body drawn around it) and follows straight segments through the waypoints
  in steps of at most ``GUARD_STEP`` = 2 cm. It is a guarded move: when the
  cube would penetrate anything (table, a basket, a packed cube) deeper than
  ``GUARD_DEPTH`` = 1 mm, checked by MuJoCo's collision detection, the step is
  bisected down to 2.5 mm, the motion stops at the last free pose and the cube
  is released there (so a trajectory cannot push a cube into a wall or into a
  stack: lowering it onto a full basket's stack lets it go on top);
- release, dynamic: the cube is let go with zero velocity at the last pose
  and falls under gravity; real contacts stack it on the basket floor or on
  the cubes already there (or it lands on the table, or teeters off a rim).
  The physics runs until the cube's island falls asleep (MuJoCo's sleeping
  islands: every velocity below ``sleep_tolerance`` for 10 steps), at most
  ``MAX_SETTLE_STEPS``;
- the verdict is read from the settled pose: the cube is packed in basket b
  when its centre lies over b's shaft (``|dx|, |dy| < INTERIOR_HALF``) and it
  fits below the rim (its highest corner below ``RIM_Z``). A fourth cube's
  top settles at 0.21, 1 cm below the rim; a fifth cube has no room: it rests
  on the stack with its top at 0.26, above the rim, so placing into a full
  basket is a failure for its physical reason ("above_rim"). So is a cube
  that caught on a rim and hangs tilted in a basket's mouth (released more
  than ~1.5 cm off the shaft's axis). A cube that ends anywhere else is a
  failure too ("off_basket").

Fill levels (``fills(i)``) are counted from the simulation the same way
(cubes inside each shaft below its rim), never from bookkeeping.

Cubes that are not in play cost no contacts: a cube waiting on the table is a
non-colliding "ghost" held in place by gravity compensation (body_gravcomp =
1, collisions off in its model copy); the carried cube and the packed ones
collide and fall. Settled stacks fall asleep (contacts inside a sleeping
island are skipped), so a placement costs ~120-180 ``mj_step`` of the awake
island only, whatever the fill: 2-3 ms of CPU on an idle core with the
guarded carry (~70 collision checks), about 5 ms on the shared 2-core box
under load. Sloppy releases that leave a cube wobbling on a rim run to
``MAX_SETTLE_STEPS``.

After a successful placement the next cube is grasped at its spot (sub-goal
reached). After a failure the cube is taken back to its spot (kinematic) and
the episode continues with the same cube as a new attempt; the robot's
observation is then exactly the one of the failed attempt.

Observation x_t [6]: the gripper's position and the current cube's position
(equal at decision time, both at the cube's spot). The spots are uniform in
the waiting area with a minimum spacing and the cubes are taken in a random
order (the spots are exchangeable), so the observation carries no information on
how many cubes were packed or on which baskets are full: with H = 0 a policy
cannot infer the fills, only a failure memory can tell it a basket is full.
Final state (key-feature source) [3]: where the cube ended, (x, y, z) after
settling (for a failure into a full basket: above that basket's rim).

Outcome per attempt: a packed cube is a sub-goal
(``subgoal_reached=True, attempt_over=True``; ``success`` only when all cubes
are packed, which ends the episode); a failed placement has
``success=False`` (a failure, recorded by the failure memory).
``num_subgoals`` = 12.

Implicit objective (``implicit_scope = "attempt"``): a packed cube respects
it when it went into the nearest basket that was not full before the
placement (``implicit_ok=True/False``); failed placements do not count
(``implicit_ok=None``).

Demonstrator (privileged: it reads the fills from the simulation): it picks a
basket among the non-full ones with probabilities proportional to
``DEMO_WEIGHTS`` = (0.6, 0.3, 0.1) (nearest first; no explicit cost, the
preference is only in the frequencies), then lifts the cube to ``CARRY_Z``,
carries it over the basket (a jitter of up to ``DEMO_JITTER`` on the target)
and lowers it until its bottom is 1-3 cm above the rim, then lets go. Mode label: the
basket index. In a 12-cube episode every demonstration ends 4/4/4, so over
such episodes each basket is chosen exactly one third of the time: an
uninformed policy would learn no preference. The demonstrations are
therefore recorded with four cubes per episode (``demo_args = {"objects":
4}``): with four cubes no basket is ever full before the last placement, so
the recorded basket frequencies are exactly ``DEMO_WEIGHTS`` (the paper:
"the demonstrations implicitly encode basket preferences (the closer, the
more preferred) through the frequency of occurrence").

Budget (``default_budget`` = 20 attempts: 12 placements + 8 failures). A DP
that picks baskets with the demonstrated frequencies at every attempt,
ignoring its failures, packs all twelve within N attempts iff each basket got
at least 4 of its first N picks (picks of a full basket are the failures):
P = P(multinomial(N, DEMO_WEIGHTS) >= 4 in every basket), computed exactly by
``ignoring_failures_success``: 0.108 for N = 20 (0.017 for 14, 0.039 for 16,
0.070 for 18), against the paper's 10 % for DP; the budget was calibrated so.
(A DP trained on 12-cube demonstrations would pick uniformly, and succeed
with 0.82 at N = 20, 0.29 at N = 14: hence the four-cube demonstrations.)
Never picking a basket again after it failed (DP*: uniform among the baskets
not yet failed; CCDP: the prior with failed baskets avoided) needs at most
two failures, so they succeed with probability 1 at any budget >= 14. A quick
Monte Carlo of these idealised policies (a benchmark-like snippet; w are the
pick frequencies, ``avoid`` drops the baskets that failed)::

    def episode(rng, w, avoid, budget=20):
        fills, failed, implicit = np.zeros(3, int), set(), []
        for _ in range(budget):
            p = np.array(w, float)
            if avoid:
                p[list(failed)] = 0.0
            b = rng.choice(3, p=p / p.sum())
            if fills[b] < CAPACITY:
                implicit.append(b == nearest_free(fills)); fills[b] += 1
            else:
                failed.add(b)
            if fills.sum() == 12:
                return True, implicit
        return False, implicit

gives, over 20000 episodes, success 0.11 / implicit objective 0.68 for DP
(``DEMO_WEIGHTS``, avoid=False), 1.00 / 0.74 for the failure-avoiding prior
(``DEMO_WEIGHTS``, avoid=True: an ideal CCDP) and 1.00 / 0.48 for DP*
(uniform, avoid=True); the paper has 10 / 62 %, 94 / 73 % and 100 / 48 %.
The same three pickers driven through this env's physics (160 episodes each,
demonstrator-like trajectories, failed baskets read from the failures' final
states) gave 0.10 / 0.68, 1.00 / 0.74 and 1.00 / 0.49.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math

import numpy as np

from ccdp.tasks.base import ASSETS, Demonstration, Outcome, TaskEnv, mujoco
from ccdp.tasks.registry import register_task

# Geometry (must agree with assets/object_packing.xml; a test checks it).
BASKETS = np.array([[0.10, 0.33], [0.30, 0.45], [0.50, 0.57]])  # basket centres (x, y), nearest first
ROBOT_BASE = np.array([0.0, 0.0])  # the distance reference of "the nearest basket"
BASKET_DISTANCES = np.linalg.norm(BASKETS - ROBOT_BASE, axis=1)  # 0.345, 0.541, 0.758 m
NUM_BASKETS = len(BASKETS)
CAPACITY = 4  # cubes per basket
NUM_OBJECTS = NUM_BASKETS * CAPACITY  # 12
OBJECT_HALF = 0.025  # the cubes' half-size
INTERIOR_HALF = 0.035  # half-width of a basket's shaft (1 cm of play around a cube)
FLOOR_Z = 0.01  # top of a basket's floor
RIM_Z = 0.22  # top of a basket's walls: FLOOR_Z + 4 cubes + 1 cm

# The waiting area on the table (uniform spots, minimum spacing) and where unused cubes are parked.
AREA_LOW = np.array([0.20, -0.50])
AREA_HIGH = np.array([0.60, -0.05])
MIN_SPACING = 0.09  # m between two spots' centres
SPOT_TRIES = 2000  # rejection-sampling draws before a scenario's spots are drawn again
PARKED_XY = np.array([-1.0, 1.5])  # unused cubes (fewer than 12 objects), out of the camera's view

# Action bounds: over the table (x, y) and from resting on it to well above the rims (z).
ACTION_LOW = (-0.10, -0.60, OBJECT_HALF)
ACTION_HIGH = (0.80, 0.70, 0.45)

# One placement.
GUARD_STEP = 0.02  # m, largest step of the guarded carry between collision checks (a cube is 5 cm wide)
GUARD_BISECTIONS = 3  # refinements of a blocked step (the cube stops within 2.5 mm of the contact)
GUARD_DEPTH = 0.001  # m, penetration that stops the carry (resting on the table is 0)
MAX_SETTLE_STEPS = 300  # physics steps after the release (0.6 s) at most
MIN_SETTLE_STEPS = 20  # before the island may count as settled

# Demonstrator.
DEMO_WEIGHTS = np.array([0.6, 0.3, 0.1])  # basket preferences (nearest first), renormalised over the non-full
CARRY_Z = 0.33  # height of the carried cube's centre in free space (its bottom 8.5 cm above the rims)
DEMO_RELEASE = (RIM_Z + OBJECT_HALF + 0.01, RIM_Z + OBJECT_HALF + 0.03)  # release height of the cube's centre
DEMO_JITTER = 0.006  # m, bound of the uniform (x, y) jitter of the release point
DEMO_PATH = (0.0, 1.0 / 8.0, 7.0 / 8.0, 1.0)  # path parameter of: spot, lifted, above the basket, release

OBJECT_NAMES = tuple(f"obj_{k}" for k in range(NUM_OBJECTS))


def choose_basket(fills: np.ndarray, rng: np.random.Generator) -> int:
    """The demonstrator's choice: a non-full basket, with probabilities ∝ DEMO_WEIGHTS."""
    p = DEMO_WEIGHTS * (np.asarray(fills) < CAPACITY)
    if p.sum() == 0:  # every basket full (the episode is over): any basket
        p = DEMO_WEIGHTS
    return int(rng.choice(NUM_BASKETS, p=p / p.sum()))


def over_shaft(position: np.ndarray) -> np.ndarray:
    """Which baskets' shafts a point (x, y, ...) lies over [NUM_BASKETS] (bool)."""
    return np.all(np.abs(BASKETS - np.asarray(position)[:2]) < INTERIOR_HALF, axis=1)


def nearest_free(fills: np.ndarray) -> int:
    """The nearest basket that is not full (-1 if all are full)."""
    free = np.flatnonzero(np.asarray(fills) < CAPACITY)
    return int(free[np.argmin(BASKET_DISTANCES[free])]) if len(free) else -1


def place_trajectory(spot: np.ndarray, drop_xy: np.ndarray, release_z: float, predict: int) -> np.ndarray:
    """A place trajectory [predict, 3]: lift from ``spot`` to CARRY_Z, carry over ``drop_xy``, lower to ``release_z``.

    The waypoints sample the polyline spot -> lifted -> above the drop point -> release at the path
    parameters (1..predict) / predict against DEMO_PATH (for L = 8: one lift, six carry, one lowering).
    """
    keypoints = np.array([
        spot,
        [spot[0], spot[1], CARRY_Z],
        [drop_xy[0], drop_xy[1], CARRY_Z],
        [drop_xy[0], drop_xy[1], release_z],
    ], dtype=float)
    t = np.arange(1, predict + 1) / predict
    return np.stack([np.interp(t, DEMO_PATH, keypoints[:, d]) for d in range(3)], axis=1)


@functools.cache
def ignoring_failures_success(weights: tuple[float, ...] = tuple(DEMO_WEIGHTS), budget: int = 20) -> float:
    """P(all 12 packed within ``budget`` attempts) for a policy picking baskets i.i.d. with ``weights``.

    Picks of a full basket are failed attempts, so the episode succeeds iff every basket got at
    least CAPACITY of the first ``budget`` picks: a sum over the multinomial's counts.
    """
    w = np.asarray(weights, dtype=float)
    total = 0.0
    for counts in itertools.product(range(CAPACITY, budget + 1), repeat=NUM_BASKETS - 1):
        last = budget - sum(counts)
        if last < CAPACITY:
            continue
        n = (*counts, last)
        coef = math.factorial(budget) / math.prod(math.factorial(c) for c in n)
        total += coef * float(np.prod(w ** np.array(n)))
    return total


@dataclasses.dataclass
class Placement:
    """What one placement did, read from the settled simulation."""

    basket: int  # the basket the cube is packed in, -1 on failure
    verdict: str  # "packed", "above_rim" (on a full basket's stack, or stuck in its mouth) or "off_basket"
    final: np.ndarray  # the cube's centre (x, y, z) after settling
    fills_before: np.ndarray  # cubes per basket before the placement
    released_at: np.ndarray  # where the cube was let go
    guarded: bool  # the carry was stopped by a contact before the last waypoint
    settle_steps: int  # physics steps until the cube's island slept

    @property
    def packed(self) -> bool:
        return self.basket >= 0


@dataclasses.dataclass(frozen=True)
class PackingLayout:
    """Indices read once from the MJCF."""

    geoms: np.ndarray  # the cubes' geom ids
    bodies: np.ndarray  # their body ids
    trees: np.ndarray  # their kinematic trees
    qpos: np.ndarray  # their free joints' qpos addresses
    dofs: np.ndarray  # their dof addresses
    gripper_mocap: int


@functools.cache
def packing_layout() -> PackingLayout:
    model = mujoco.MjModel.from_xml_path(str(ASSETS / ObjectPacking.asset))
    joints = [model.joint(name).id for name in OBJECT_NAMES]
    bodies = np.array([model.body(name).id for name in OBJECT_NAMES])
    return PackingLayout(
        geoms=np.array([model.geom(name).id for name in OBJECT_NAMES]),
        bodies=bodies,
        trees=model.body_treeid[bodies].copy(),
        qpos=model.jnt_qposadr[joints].copy(),
        dofs=model.jnt_dofadr[joints].copy(),
        gripper_mocap=int(model.body_mocapid[model.body("gripper").id]),
    )


@register_task("object_packing")
class ObjectPacking(TaskEnv):
    """Twelve cubes, three baskets of capacity 4 at increasing distances (fills hidden). See the module docstring."""

    name = "object_packing"
    asset = "object_packing.xml"
    action_dim = 3
    obs_dim = 6
    final_state_dim = 3
    action_low = ACTION_LOW
    action_high = ACTION_HIGH
    default_history = 0
    default_predict = 8
    default_execute = 8
    default_budget = 20
    num_modes = NUM_BASKETS
    has_implicit_objective = True
    implicit_scope = "attempt"
    num_subgoals = NUM_OBJECTS
    demo_args = {"objects": CAPACITY}  # four cubes: no basket is ever full, the frequencies are DEMO_WEIGHTS

    def configure(self, objects: int = NUM_OBJECTS) -> None:
        """``objects``: how many cubes the episode packs (1..12; the others stay parked)."""
        if not 1 <= int(objects) <= NUM_OBJECTS:
            raise ValueError(f"objects must be in 1..{NUM_OBJECTS}, got {objects}")
        self.num_objects = int(objects)

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.layout = packing_layout()
        B = self.batch_size[0]
        self.current = np.zeros(B, dtype=np.int64)  # the cube in the gripper (== num_objects: all packed)
        self.last: list[Placement | None] = [None] * B

    # ----------------------------------------------------------- scenario
    def sample_scenario(self, rng: np.random.Generator) -> dict:
        """Twelve spots, uniform in the waiting area and at least MIN_SPACING apart, in a random order.

        Rejection sampling (restarted in the unlikely case it gets stuck); the final shuffle makes the
        spots exchangeable, so where the current cube waits says nothing about how many were packed.
        """
        while True:
            spots: list[np.ndarray] = []
            for _ in range(SPOT_TRIES):
                candidate = rng.uniform(AREA_LOW, AREA_HIGH)
                if all(np.linalg.norm(candidate - s) >= MIN_SPACING for s in spots):
                    spots.append(candidate)
                    if len(spots) == NUM_OBJECTS:
                        return {"spots": np.array(spots)[rng.permutation(NUM_OBJECTS)]}

    def apply_scenario(self, i: int, scenario: dict) -> None:
        """Every cube waits as a ghost at its spot (unused ones parked); the first one is grasped."""
        for k in range(NUM_OBJECTS):
            xy = scenario["spots"][k] if k < self.num_objects else PARKED_XY + [-0.1 * k, 0.0]
            self._set_pose(i, k, np.r_[xy, OBJECT_HALF])
            self._set_active(i, k, False)
        self.current[i] = 0
        self.last[i] = None
        self.begin_attempt(i)

    def begin_attempt(self, i: int) -> None:
        """The gripper holds the current cube at its spot (idempotent: the placement already brought it back)."""
        k = int(self.current[i])
        if k < self.num_objects:
            self._set_pose(i, k, np.r_[self.scenarios[i]["spots"][k], OBJECT_HALF])
            self._set_active(i, k, True)
            self.datas[i].mocap_pos[self.layout.gripper_mocap] = self.object_position(i, k)
        mujoco.mj_forward(self.models[i], self.datas[i])
        self.frame(i)

    def rest_action(self, i: int) -> np.ndarray:
        return self.datas[i].mocap_pos[self.layout.gripper_mocap].copy()

    # ----------------------------------------------------------- physics
    def object_position(self, i: int, k: int) -> np.ndarray:
        a = self.layout.qpos[k]
        return self.datas[i].qpos[a:a + 3].copy()

    def object_top(self, i: int, k: int) -> float:
        """Height of cube k's highest corner in scene i (from its pose: centre z + the box's vertical half-extent)."""
        a = self.layout.qpos[k]
        rotation = np.empty(9)
        mujoco.mju_quat2Mat(rotation, self.datas[i].qpos[a + 3:a + 7])
        return float(self.datas[i].qpos[a + 2] + OBJECT_HALF * np.abs(rotation[6:9]).sum())

    def basket_of(self, i: int, k: int) -> int:
        """The basket that holds cube k of scene i (its centre over the shaft, its top below the rim), else -1."""
        inside = over_shaft(self.object_position(i, k)) & (self.object_top(i, k) < RIM_Z)
        return int(np.flatnonzero(inside)[0]) if inside.any() else -1

    def fills(self, i: int) -> np.ndarray:
        """Cubes per basket in scene ``i``, counted from the simulated poses [NUM_BASKETS]."""
        counts = np.zeros(NUM_BASKETS, dtype=np.int64)
        for k in range(self.num_objects):
            b = self.basket_of(i, k)
            if b >= 0:
                counts[b] += 1
        return counts

    def observe(self, i: int) -> np.ndarray:
        gripper = self.datas[i].mocap_pos[self.layout.gripper_mocap]
        k = min(int(self.current[i]), self.num_objects - 1)
        return np.concatenate([gripper, self.object_position(i, k)])

    def execute(self, i: int, chunk: np.ndarray) -> np.ndarray:
        """Carry the current cube along ``chunk`` [p, 3] (guarded), release it, let it settle, read the verdict."""
        k = int(self.current[i])
        if k >= self.num_objects:  # nothing left to pack (the episode is over)
            self.last[i] = None
            return np.stack([self.observe(i)] * len(chunk))
        fills_before = self.fills(i)
        position = self.object_position(i, k)
        guarded = False
        states = []
        for target in chunk:
            if not guarded:
                # a contact stops the carry: the cube is let go there and the hand waits
                position, guarded = self._guarded_move(i, k, position, np.asarray(target, dtype=float))
                self.frame(i)  # the kinematic carry to this waypoint
            states.append(self.observe(i))
        released_at = position.copy()
        steps = self._settle(i, k)
        final = self.object_position(i, k)
        basket = self.basket_of(i, k)
        if basket >= 0:
            verdict = "packed"
        elif over_shaft(final).any():
            verdict = "above_rim"
        else:
            verdict = "off_basket"
        self.last[i] = Placement(basket=basket, verdict=verdict, final=final, fills_before=fills_before,
                                 released_at=released_at, guarded=guarded, settle_steps=steps)
        if basket >= 0:
            self.current[i] += 1  # sub-goal reached: the next cube is grasped
        self.begin_attempt(i)  # the next cube, or the failed one back at its spot
        return np.stack(states)

    def outcome(self, i: int) -> Outcome:
        last = self.last[i]
        if last is None:
            return Outcome(success=bool(self.current[i] >= self.num_objects), attempt_over=False,
                           final_state=np.zeros(self.final_state_dim), implicit_ok=None)
        if not last.packed:
            return Outcome(success=False, attempt_over=True, final_state=last.final.copy(), implicit_ok=None)
        done = bool(self.fills(i).sum() == self.num_objects)
        return Outcome(success=done, attempt_over=True, final_state=last.final.copy(),
                       implicit_ok=bool(last.basket == nearest_free(last.fills_before)), subgoal_reached=True)

    def _guarded_move(self, i: int, k: int, start: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, bool]:
        """Move cube k (held level) from ``start`` to ``target`` in steps <= GUARD_STEP; stop before a contact.

        A step that would make the cube penetrate something is bisected GUARD_BISECTIONS times, so the
        cube stops within GUARD_STEP / 2**GUARD_BISECTIONS of the contact. Returns (position, stopped).
        """
        data = self.datas[i]
        gripper = self.layout.gripper_mocap
        steps = max(1, int(np.ceil(np.linalg.norm(target - start) / GUARD_STEP)))
        free = start
        for s in range(1, steps + 1):
            candidate = start + (target - start) * (s / steps)
            if self._penetrates_at(i, k, candidate):
                for _ in range(GUARD_BISECTIONS):
                    middle = 0.5 * (free + candidate)
                    if self._penetrates_at(i, k, middle):
                        candidate = middle
                    else:
                        free = middle
                self._set_pose(i, k, free)
                data.mocap_pos[gripper] = free
                mujoco.mj_kinematics(self.models[i], data)
                return free, True
            free = candidate
            data.mocap_pos[gripper] = free
        return free, False

    def _penetrates_at(self, i: int, k: int, position: np.ndarray) -> bool:
        """Would cube k at ``position`` penetrate anything deeper than GUARD_DEPTH (MuJoCo's collision detection)?"""
        model, data = self.models[i], self.datas[i]
        self._set_pose(i, k, position)
        mujoco.mj_kinematics(model, data)
        mujoco.mj_collision(model, data)
        if data.ncon == 0:
            return False
        contact = data.contact
        mine = np.any(contact.geom == self.layout.geoms[k], axis=1)
        return bool(np.any(contact.dist[mine] < -GUARD_DEPTH))

    def _settle(self, i: int, k: int) -> int:
        """Release cube k and step the physics until its island sleeps (at most MAX_SETTLE_STEPS); return the steps."""
        data = self.datas[i]
        self._set_active(i, k, True, falling=True)
        d = self.layout.dofs[k]
        data.qvel[d:d + 6] = -0.0  # zero velocity; the bytes of -0.0 also wake its island
        tree = self.layout.trees[k]
        for step in range(1, MAX_SETTLE_STEPS + 1):
            self.physics_step(i)
            if step >= MIN_SETTLE_STEPS and data.tree_asleep[tree] >= 0:
                return step
        return MAX_SETTLE_STEPS

    def _set_pose(self, i: int, k: int, position: np.ndarray) -> None:
        """Cube k at ``position``, level, at rest (kinematic)."""
        a, d = self.layout.qpos[k], self.layout.dofs[k]
        data = self.datas[i]
        data.qpos[a:a + 3] = position
        data.qpos[a + 3:a + 7] = (1.0, 0.0, 0.0, 0.0)
        data.qvel[d:d + 6] = 0.0

    def _set_active(self, i: int, k: int, active: bool, falling: bool = False) -> None:
        """Cube k collides when active; it feels gravity only once released (``falling``)."""
        model = self.models[i]
        geom, body = self.layout.geoms[k], self.layout.bodies[k]
        flag = 1 if active else 0
        model.geom_contype[geom] = model.geom_conaffinity[geom] = flag
        model.body_contype[body] = model.body_conaffinity[body] = flag
        model.body_gravcomp[body] = 0.0 if falling else 1.0

    # ------------------------------------------------------- demonstrator
    def demonstrate(self, i: int, predict: int) -> Demonstration:
        """Choose a non-full basket ∝ DEMO_WEIGHTS; lift, carry over it, lower to 1-3 cm above the rim."""
        k = int(self.current[i])
        rng = self.rngs[i]
        basket = choose_basket(self.fills(i), rng)
        spot = self.object_position(i, min(k, self.num_objects - 1))
        drop_xy = BASKETS[basket] + rng.uniform(-DEMO_JITTER, DEMO_JITTER, size=2)
        chunk = place_trajectory(spot, drop_xy, rng.uniform(*DEMO_RELEASE), predict)
        return Demonstration(chunk=chunk, mode=basket)
