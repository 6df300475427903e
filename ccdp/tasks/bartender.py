"""bartender (BT): fill every cup on the table, the nearest unfilled one first (paper §V-E).

A robot wrist carries a bottle over a bar table with ``NUM_CUPS`` = 4 cups.
The cups' positions change per scenario and are observed; which cups are
already filled is not (that is what the memory is for: here it remembers the
filled cups, so ``memory_records = "subgoal"``). The cups are listed in the
observation nearest-first (by distance from the serving position, where the
bottle waits and is refilled), so cup index = distance rank = the
demonstrator's mode label (DP*'s regions).

Robot (MuJoCo, dt = 4 ms, gravity compensated, contacts off): the hand is two
slide joints x, y at the fixed mouth height ``MOUTH_Z`` under position servos;
the bottle hangs from it on the hinge ``tilt`` through its mouth, driven by a
position servo (real inertia and damping: the tilt lags its command, and the
bottle swings when the hand accelerates). Tilt 0 is upright; a positive tilt
turns the bottle's axis toward +x, so it pours forward.

Action a_t: waypoints (x, y, tilt) of the hand and the bottle, in metres and
radians (bounds ``ACTION_LOW`` / ``ACTION_HIGH``). Each waypoint is the
servos' set point for ``SUBSTEPS`` = 50 physics steps (0.2 s). One attempt is
``ATTEMPT_WAYPOINTS`` = 8 waypoints, i.e. two chunks of p = 4 (Table I: H = 2,
L = 8, p = 4; ``chunks_per_attempt = 2``): the bottle is carried from the
serving position to a pour point, tilted, held and set upright again. After
the 8th waypoint the attempt is over: the outcome is read and the bottle goes
back to the serving position (free space, kinematic) and is refilled with one
``DOSE`` from the tap.

Flow model (geometric, integrated at every physics step of the real joint
motion):

- outflow: liquid reaches the mouth once the tilt exceeds
  ``pour_angle(V)``, which rises linearly from ``THETA_FULL`` (49°, a full
  bottle) to ``THETA_EMPTY`` (109°, the last drops); the outflow rate is
  ``Q_MAX · min(1, (tilt - pour_angle) / THETA_SAT)^1.5`` (a weir law);
- stream: each step's parcel leaves the mouth with the hand's velocity plus
  ``EXIT_SPEED`` along the bottle's axis and falls ballistically to the rim
  plane (``RIM_Z``); it lands in the cup whose opening (``OPENING_RADIUS``)
  contains that point, or on the table (spilled). The parcel's flight time is
  not waited for: it is deposited where it will land.
- cups: a cup holds ``CAPACITY`` = 1.6 doses; what goes in beyond that runs
  over the rim (overflow). A cup is filled once its level reaches
  ``FILL_LEVEL`` = 0.7 dose, so one full pour (1 dose) fills an empty cup and
  a second one into a filled cup overflows by 0.4 dose.

Outcome of an attempt (``env.last_pour[i]`` keeps the record, ``verdict``):

- ``"filled"``: one or more cups reached ``FILL_LEVEL`` and nothing
  overflowed: a sub-goal (``subgoal_reached``); ``success`` when all cups are
  filled (the episode terminates);
- ``"overflow"``: more than ``OVERFLOW_TOL`` ran over a rim (a pour into a
  filled cup): failure, even where the same pour also filled another cup;
- ``"miss"``: liquid came out but no cup got filled (it landed on the table,
  or too little went in): failure;
- ``"dry"``: less than ``POURED_MIN`` came out (no tilt): failure.

Key feature z (``final_state`` [2]): where the pour ended, the volume-weighted
landing point of the attempt's liquid (the mouth's (x, y) at its largest tilt
when nothing came out); mid-attempt, the mouth's current (x, y). Implicit
objective (per episode, ``implicit_scope = "episode"``): every fill chose the
nearest unfilled cup; attempts that filled nothing do not count
(``implicit_ok=None``).

Observation x_t [11]: the hand (x, y, tilt) and the cups' (x, y),
nearest-first; no cup levels, no bottle content. Final state [2] as above.

The scripted demonstrator sees the levels: it pours into the nearest unfilled
cup, aiming the mouth ``pour_offset()`` short of the cup's centre (the
stream's measured forward throw) with a jitter of up to ``DEMO_JITTER``, in 4
evenly spaced carrying waypoints, then tilts to ``DEMO_TILTS`` (each ±
``DEMO_TILT_JITTER``); its mode label is the cup's index.

Budget calibration (``default_budget`` = 6 attempts for 4 cups). Every
attempt starts from the same observation (the bottle at the serving position,
the same cups) as the episode's first one, where every demonstration pours
into the nearest cup; only the H = 2 history (the last two waypoints of the
previous pour and the states they reached, the bottle still over the cup it
poured into) tells where the previous pour went, hence, in the
demonstrations, how far the nearest-first sequence got. Model DP as reading
that progress from its history half of the time (then it pours into the cup
after the one it last poured into, as the demonstrations do) and otherwise
acting as at the initial state (the nearest cup, filled or not). Its first
pour fills the nearest cup; after that it fills the last cup only after 3
history-following attempts in a row (a fallback sends it back to the first
cup and the climb restarts, overflowing the cups it passes again), so it
succeeds within 6 attempts with probability P(a run of 3 in 5 fair trials)
= 1 - 24/32 = 0.25 (paper: 27 %), and every fill it makes is in
nearest-first order (implicit 100 %, as in the paper); a test runs this
model through the physics. The reading rate 1/2 is the model's assumption:
a DP that always reads its history succeeds in 4 attempts, one that never
does pours into the first cup forever. Never pouring into a remembered
(filled) cup, as CCDP and DP* do, needs 4 attempts and has 2 to spare; DP*,
choosing uniformly among the cups not filled, fills them nearest-first with
probability 1/4! ≈ 4 % (paper 12 %).

CPU: one attempt is 400 ``mj_step`` (about 1.6 ms) plus the flow's Python
during the pouring waypoints, about 2.5-4 ms in all on one core.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from ccdp.tasks.base import ASSETS, Demonstration, Outcome, TaskEnv, mujoco
from ccdp.tasks.registry import register_task

NUM_CUPS = 4
SERVE_XY = (0.0, 0.0)  # the serving position (rest pose, refill under the tap)

# Geometry (must agree with assets/bartender.xml; a test checks it).
MOUTH_Z = 0.36  # the mouth (hinge) height above the table
CUP_RADIUS = 0.045  # the glass's outer radius
RIM_Z = 0.10  # the glass's rim height
OPENING_RADIUS = 0.039  # the glass's inner radius: a stream inside it goes in
GLASS_FLOOR = 0.006  # the liquid column starts this high (the glass's base)

# Scenario: where the cups stand.
CUP_AREA_LOW = (0.22, -0.32)
CUP_AREA_HIGH = (0.62, 0.32)
MIN_CUP_GAP = 0.13  # m between cup centres
MIN_RANK_GAP = 0.03  # m between the cups' distances from the serving position (a clear nearest-first order)

# Action: waypoints (x, y, tilt).
ACTION_LOW = (-0.1, -0.45, 0.0)
ACTION_HIGH = (0.75, 0.45, 2.4)
SUBSTEPS = 50  # physics steps per waypoint (0.2 s at the 4 ms timestep)
ATTEMPT_WAYPOINTS = 8  # waypoints per attempt: two chunks of p = 4

# Flow model (volumes in doses: a refilled bottle holds one DOSE).
DOSE = 1.0
THETA_FULL = 0.85  # rad: a full bottle starts to pour
THETA_EMPTY = 1.9  # rad: the last drops need this tilt
THETA_SAT = 0.5  # rad beyond the pour angle at which the outflow saturates
Q_MAX = 5.0  # doses / s at saturation
EXIT_SPEED = 0.25  # m/s of the stream along the bottle's axis at the mouth
SWING_MARGIN = 0.4  # rad: a waypoint whose tilt and set point stay this far below the pour angle cannot pour
GRAVITY = 9.81

# Cups and verdicts.
CAPACITY = 1.6  # doses a cup holds up to its rim
FILL_LEVEL = 0.7  # doses: the cup is filled
OVERFLOW_TOL = 0.05  # doses over the rim that count as an overflow
POURED_MIN = 0.05  # doses: less than this came out, the attempt was dry

# The demonstrator.
DEMO_TILTS = (1.2, 2.1, 2.1, 0.0)  # the pour's 4 waypoints: tilt, pour, hold, upright
DEMO_TILT_JITTER = 0.05  # rad, uniform on each tilting waypoint
DEMO_JITTER = 0.01  # m, the pour point within this distance of its aim (uniform in a disc)


def pour_angle(volume: float) -> float:
    """The tilt (rad) at which the liquid of a bottle holding ``volume`` doses reaches the mouth."""
    fill = min(max(volume / DOSE, 0.0), 1.0)
    return THETA_FULL + (THETA_EMPTY - THETA_FULL) * (1.0 - fill)


def outflow_rate(tilt: float, volume: float) -> float:
    """Doses per second leaving the mouth at ``tilt`` (weir law above the pour angle)."""
    if volume <= 0.0:
        return 0.0
    excess = tilt - pour_angle(volume)
    return 0.0 if excess <= 0.0 else Q_MAX * min(1.0, excess / THETA_SAT) ** 1.5


def landing_point(x: float, y: float, vx: float, vy: float, tilt: float) -> tuple[float, float]:
    """Where a parcel leaving the mouth at (x, y) lands on the rim plane: ballistic from MOUTH_Z to RIM_Z.

    (vx, vy): the hand's (hence the mouth's, on the hinge) velocity; the parcel adds EXIT_SPEED along
    the bottle's axis (sin tilt, 0, cos tilt).
    """
    vx = vx + EXIT_SPEED * math.sin(tilt)
    vz = EXIT_SPEED * math.cos(tilt)
    t = (vz + math.sqrt(vz * vz + 2.0 * GRAVITY * (MOUTH_Z - RIM_Z))) / GRAVITY
    return x + vx * t, y + vy * t


@dataclasses.dataclass
class Pour:
    """What one attempt's pour did (``env.last_pour[i]``)."""

    verdict: str  # "filled", "overflow", "miss" or "dry"
    poured: float  # doses that left the bottle
    delivered: np.ndarray  # [NUM_CUPS] doses that went into each cup (overflow included)
    overflow: float  # doses that ran over a rim
    spilled: float  # doses that landed on the table
    filled: list  # indices of the cups this attempt filled
    landing: np.ndarray  # [2] where the pour ended (the key feature)
    max_tilt: float  # the largest tilt reached (rad)
    levels_before: np.ndarray  # [NUM_CUPS] the cups' levels when the attempt began


@dataclasses.dataclass(frozen=True)
class BarLayout:
    """Indices read once from the MJCF."""

    hand_qpos: np.ndarray  # qpos addresses of hand_x, hand_y, tilt
    hand_dof: np.ndarray  # their dof addresses
    cup_bodies: np.ndarray
    liquid_geoms: np.ndarray
    puddle_geom: int


@functools.cache
def bar_layout() -> BarLayout:
    model = mujoco.MjModel.from_xml_path(str(ASSETS / Bartender.asset))
    joints = [model.joint(name) for name in ("hand_x", "hand_y", "tilt")]
    return BarLayout(
        hand_qpos=np.array([int(j.qposadr[0]) for j in joints]),
        hand_dof=np.array([int(j.dofadr[0]) for j in joints]),
        cup_bodies=np.array([model.body(f"cup{k}").id for k in range(NUM_CUPS)]),
        liquid_geoms=np.array([model.geom(f"liquid{k}").id for k in range(NUM_CUPS)]),
        puddle_geom=model.geom("puddle").id,
    )


@register_task("bartender")
class Bartender(TaskEnv):
    """A bottle over four cups; fill them all, nearest first. Action: waypoints (x, y, tilt). See the module doc."""

    name = "bartender"
    asset = "bartender.xml"
    action_dim = 3
    obs_dim = 3 + 2 * NUM_CUPS
    final_state_dim = 2
    action_low = ACTION_LOW
    action_high = ACTION_HIGH
    default_history = 2
    default_predict = 8
    default_execute = 4
    default_budget = 6
    num_modes = NUM_CUPS
    has_implicit_objective = True
    implicit_scope = "episode"
    num_subgoals = NUM_CUPS
    memory_records = "subgoal"
    chunks_per_attempt = ATTEMPT_WAYPOINTS // default_execute  # 2 env steps per attempt
    substeps = SUBSTEPS

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        if ATTEMPT_WAYPOINTS % self.execute_len:
            raise ValueError(f"bartender: execute (p = {self.execute_len}) must divide the {ATTEMPT_WAYPOINTS} "
                             "waypoints of an attempt")
        self.layout = bar_layout()
        B = self.batch_size[0]
        self.levels = np.zeros((B, NUM_CUPS))  # doses in each cup (hidden)
        self.bottle = np.full(B, DOSE)  # doses in the bottle
        self.last_pour: list[Pour | None] = [None] * B
        self._waypoint = np.zeros(B, dtype=np.int64)  # waypoints executed in the current attempt
        self._ended: list[Pour | None] = [None] * B  # the record of an attempt that ended in the last chunk
        self._plans: list[tuple[np.ndarray, int] | None] = [None] * B  # the demonstrator's current attempt
        # per-attempt accumulators of the pour (doses, and volume-weighted landing points)
        self._poured = np.zeros(B)
        self._delivered = np.zeros((B, NUM_CUPS))
        self._overflow = np.zeros(B)
        self._spilled = np.zeros(B)
        self._landing_sum = np.zeros((B, 2))
        self._spill_sum = np.zeros((B, 2))
        self._max_tilt = np.full(B, -np.inf)
        self._max_tilt_xy = np.zeros((B, 2))
        self._attempt_start = np.zeros((B, NUM_CUPS))  # the levels when the attempt began

    # ----------------------------------------------------------- scenario
    def sample_scenario(self, rng: np.random.Generator) -> dict:
        """Cup centres uniform in the cup area, apart, at clearly different distances; sorted nearest-first."""
        serve = np.asarray(SERVE_XY)
        while True:
            cups = rng.uniform(CUP_AREA_LOW, CUP_AREA_HIGH, size=(NUM_CUPS, 2))
            gaps = np.linalg.norm(cups[:, None] - cups[None], axis=-1)[np.triu_indices(NUM_CUPS, 1)]
            dist = np.sort(np.linalg.norm(cups - serve, axis=1))
            if gaps.min() >= MIN_CUP_GAP and np.diff(dist).min() >= MIN_RANK_GAP:
                break
        order = np.argsort(np.linalg.norm(cups - serve, axis=1))
        return {"cups": cups[order]}

    def apply_scenario(self, i: int, scenario: dict) -> None:
        """Move the cups (body_pos), empty them, and put the full bottle at the serving position."""
        model = self.models[i]
        model.body_pos[self.layout.cup_bodies, :2] = scenario["cups"]
        self.levels[i] = 0.0
        model.geom_size[self.layout.puddle_geom, 0] = 0.001  # no puddle
        self._ended[i] = None
        self._plans[i] = None
        self.last_pour[i] = None
        self.begin_attempt(i)
        self._show_levels(i)

    def begin_attempt(self, i: int) -> None:
        """The bottle back at the serving position, upright, refilled (free space: kinematic). Idempotent."""
        data, layout = self.datas[i], self.layout
        rest = self.rest_action(i)
        data.qpos[layout.hand_qpos] = rest
        data.qvel[layout.hand_dof] = 0.0
        data.ctrl[:] = rest
        mujoco.mj_forward(self.models[i], data)
        self.frame(i)
        self.bottle[i] = DOSE
        self._waypoint[i] = 0
        self._reset_pour(i)

    def rest_action(self, i: int) -> np.ndarray:
        return np.array([SERVE_XY[0], SERVE_XY[1], 0.0])

    # ----------------------------------------------------------- physics
    def observe(self, i: int) -> np.ndarray:
        hand = self.datas[i].qpos[self.layout.hand_qpos]
        cups = self.models[i].body_pos[self.layout.cup_bodies, :2]
        return np.concatenate([hand, cups.reshape(-1)])

    def filled(self, i: int) -> np.ndarray:
        """Which cups of scene ``i`` are filled [NUM_CUPS] (bool)."""
        return self.levels[i] >= FILL_LEVEL

    def nearest_unfilled(self, i: int) -> int | None:
        """The index of the nearest cup that is not filled (cups are nearest-first), None when all are."""
        open_cups = np.flatnonzero(~self.filled(i))
        return int(open_cups[0]) if len(open_cups) else None

    def execute(self, i: int, chunk: np.ndarray) -> np.ndarray:
        """Track the waypoints with the servos, pouring as the physics tilts the bottle; end the attempt at 8."""
        states = []
        for target in chunk:
            self._track(i, target)
            self._waypoint[i] += 1
            states.append(self.observe(i))
            if self._waypoint[i] == ATTEMPT_WAYPOINTS:
                self._ended[i] = self._judge(i)
                self.last_pour[i] = self._ended[i]
                self.begin_attempt(i)  # back to the tap for a refill
        return np.stack(states)

    def _track(self, i: int, target: np.ndarray) -> None:
        """One waypoint: the servos' set point for SUBSTEPS steps; the flow is integrated where it can pour."""
        model, data = self.models[i], self.datas[i]
        (qx, qy, qt), (vx, vy, _) = self.layout.hand_qpos.tolist(), self.layout.hand_dof.tolist()
        qpos, qvel = data.qpos, data.qvel
        data.ctrl[:] = target
        if self.bottle[i] <= 0.0 or max(qpos[qt], target[2]) + SWING_MARGIN < pour_angle(self.bottle[i]):
            self.physics_step(i, SUBSTEPS)  # the bottle cannot pour in this waypoint
            self._note_tilt(i, qpos[qt], qpos[qx], qpos[qy])
            return
        dt = model.opt.timestep
        cups = self.models[i].body_pos[self.layout.cup_bodies, :2].tolist()
        for _ in range(SUBSTEPS):
            self.physics_step(i)
            tilt = float(qpos[qt])
            self._note_tilt(i, tilt, qpos[qx], qpos[qy])
            rate = outflow_rate(tilt, self.bottle[i])
            if rate > 0.0:
                volume = min(self.bottle[i], rate * dt)
                self.bottle[i] -= volume
                self._deposit(i, volume, landing_point(qpos[qx], qpos[qy], qvel[vx], qvel[vy], tilt), cups)
        self._show_levels(i)

    def _note_tilt(self, i: int, tilt: float, x: float, y: float) -> None:
        if tilt > self._max_tilt[i]:
            self._max_tilt[i] = tilt
            self._max_tilt_xy[i] = (x, y)

    def _deposit(self, i: int, volume: float, where: tuple[float, float], cups: list) -> None:
        """A parcel of ``volume`` doses lands at ``where``: into the cup whose opening holds it, else on the table."""
        x, y = where
        self._poured[i] += volume
        self._landing_sum[i] += (volume * x, volume * y)
        for k, (cx, cy) in enumerate(cups):
            if (x - cx) ** 2 + (y - cy) ** 2 <= OPENING_RADIUS ** 2:
                break
        else:
            self._spilled[i] += volume
            self._spill_sum[i] += (volume * x, volume * y)
            return
        self._delivered[i, k] += volume
        self.levels[i, k] += volume
        if self.levels[i, k] > CAPACITY:
            self._overflow[i] += self.levels[i, k] - CAPACITY
            self.levels[i, k] = CAPACITY

    def _judge(self, i: int) -> Pour:
        """Read the attempt's pour from the cups and the table."""
        before = self._attempt_start[i] >= FILL_LEVEL
        newly = np.flatnonzero(self.filled(i) & ~before).tolist()
        poured = float(self._poured[i])
        if self._overflow[i] > OVERFLOW_TOL:
            verdict = "overflow"
        elif newly:
            verdict = "filled"
        elif poured < POURED_MIN:
            verdict = "dry"
        else:
            verdict = "miss"
        landing = self._landing_sum[i] / poured if poured >= POURED_MIN else self._max_tilt_xy[i].copy()
        self._show_levels(i)
        return Pour(verdict=verdict, poured=poured, delivered=self._delivered[i].copy(),
                    overflow=float(self._overflow[i]), spilled=float(self._spilled[i]), filled=newly,
                    landing=np.asarray(landing, dtype=float), max_tilt=float(self._max_tilt[i]),
                    levels_before=self._attempt_start[i].copy())

    def outcome(self, i: int) -> Outcome:
        """Mid-attempt: nothing to judge. At the attempt's end: a fill is a sub-goal, the rest are failures."""
        pour, self._ended[i] = self._ended[i], None
        if pour is None:
            mouth = self.datas[i].qpos[self.layout.hand_qpos[:2]].copy()
            return Outcome(success=False, attempt_over=False, final_state=mouth, implicit_ok=None)
        subgoal = pour.verdict == "filled"
        implicit = None
        if subgoal:
            nearest = int(np.flatnonzero(pour.levels_before < FILL_LEVEL)[0])
            implicit = pour.filled == [nearest]
        return Outcome(success=bool(subgoal and self.filled(i).all()), attempt_over=True,
                       final_state=pour.landing.copy(), implicit_ok=implicit, subgoal_reached=subgoal)

    # ----------------------------------------------------------- bookkeeping
    def _reset_pour(self, i: int) -> None:
        """Clear scene ``i``'s per-attempt pour accumulators."""
        self._poured[i] = self._overflow[i] = self._spilled[i] = 0.0
        self._delivered[i] = 0.0
        self._landing_sum[i] = self._spill_sum[i] = 0.0
        self._max_tilt[i] = -np.inf
        self._max_tilt_xy[i] = self.datas[i].qpos[self.layout.hand_qpos[:2]]
        self._attempt_start[i] = self.levels[i]

    def _show_levels(self, i: int) -> None:
        """Visual only: the liquid columns' heights from the levels, and a puddle where liquid was spilled."""
        model, layout = self.models[i], self.layout
        height = np.maximum(self.levels[i] / CAPACITY * (RIM_Z - GLASS_FLOOR), 2e-4)
        model.geom_size[layout.liquid_geoms, 1] = height / 2.0
        model.geom_pos[layout.liquid_geoms, 2] = GLASS_FLOOR + height / 2.0
        model.geom_rgba[layout.liquid_geoms, 3] = np.where(self.levels[i] > 0.0, 0.95, 0.0)
        if self._spilled[i] > 0.0:
            g = layout.puddle_geom
            model.geom_pos[g, :2] = self._spill_sum[i] / self._spilled[i]
            model.geom_size[g, 0] = max(model.geom_size[g, 0], 0.05 * np.sqrt(self._spilled[i]))

    # ------------------------------------------------------- demonstrator
    def demonstrate(self, i: int, predict: int) -> Demonstration:
        """The attempt's plan from the current waypoint on (padded with its last): pour into the nearest unfilled cup."""
        phase = int(self._waypoint[i])
        if phase == 0 or self._plans[i] is None:
            self._plans[i] = self._plan_attempt(i)
        plan, cup = self._plans[i]
        chunk = plan[phase: phase + predict]
        chunk = np.concatenate([chunk, np.repeat(chunk[-1:], predict - len(chunk), axis=0)])
        return Demonstration(chunk=chunk, mode=cup)

    def _plan_attempt(self, i: int) -> tuple[np.ndarray, int]:
        """8 waypoints: carry the bottle in 4 even steps to the pour point, then tilt, pour, hold, upright."""
        rng = self.rngs[i]
        cup = self.nearest_unfilled(i)
        cup = 0 if cup is None else cup
        radius = DEMO_JITTER * np.sqrt(rng.random())
        angle = rng.uniform(0.0, 2.0 * np.pi)
        centre = self.models[i].body_pos[self.layout.cup_bodies[cup], :2]
        aim = centre - pour_offset() + radius * np.array([np.cos(angle), np.sin(angle)])
        start = self.datas[i].qpos[self.layout.hand_qpos[:2]].copy()
        carry = start + (aim - start) * (np.arange(1, 5)[:, None] / 4.0)
        tilts = np.array(DEMO_TILTS)
        tilts = tilts + rng.uniform(-DEMO_TILT_JITTER, DEMO_TILT_JITTER, size=4) * (tilts > 0)  # not the upright one
        plan = np.concatenate([np.c_[carry, np.zeros(4)], np.c_[np.repeat(aim[None], 4, axis=0), tilts]])
        return np.clip(plan, ACTION_LOW, ACTION_HIGH), cup


@functools.cache
def pour_offset() -> np.ndarray:
    """The stream's forward throw (x, y): where the demonstrator's pour lands relative to its pour point, measured.

    One demonstration pour (no jitter) from the serving position to the pour point (0.4, 0) in a scratch
    scene without cups in the way; the landing centroid minus the pour point.
    """
    env = Bartender(batch_size=1)
    env.levels[0] = 0.0
    env.models[0].body_pos[env.layout.cup_bodies, :2] = 5.0  # out of the way
    aim = np.array([0.4, 0.0])
    carry = np.asarray(SERVE_XY) + (aim - np.asarray(SERVE_XY)) * (np.arange(1, 5)[:, None] / 4.0)
    plan = np.concatenate([np.c_[carry, np.zeros(4)], np.c_[np.repeat(aim[None], 4, axis=0), DEMO_TILTS]])
    env.execute(0, plan)
    return env.last_pour[0].landing - aim
