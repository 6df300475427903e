"""The bartender task env: one executed chunk is one pour (see the package docstring)."""

from __future__ import annotations

import functools

import numpy as np

from ccdp.tasks.base import Demonstration, Outcome, TaskEnv, mujoco
from ccdp.tasks.bartender import flow
from ccdp.tasks.bartender.demonstrator import ATTEMPT_WAYPOINTS, demo_pour, pour_order, pour_waypoints
from ccdp.tasks.bartender.scene import (ASSET, MOUTH_Z, NUM_CUPS, OPENING_RADIUS, RIM_Z, SERVE_XY, bar_layout,
                                        sample_cups, show_levels)
from ccdp.tasks.registry import register_task

# Action: waypoints (x, y, tilt), metres and radians.
ACTION_LOW = (0.1, -0.3, 0.0)
ACTION_HIGH = (0.7, 0.3, 2.4)
SUBSTEPS = 100  # physics steps per waypoint (0.4 s at the 4 ms timestep)
RAMP_STEPS = 60  # the servos' set point moves to the waypoint along a smoothstep over these substeps, then holds
SWING_MARGIN = 0.4  # rad: a waypoint whose tilt and set point stay this far below the pour angle cannot pour


@register_task("bartender")
class Bartender(TaskEnv):
    """A bottle over four cups; fill them all, nearest first. Action: 4 pour waypoints (x, y, tilt)."""

    name = "bartender"
    asset = ASSET
    action_dim = 3
    obs_dim = 3 + 2 * NUM_CUPS
    final_state_dim = 2
    action_low = ACTION_LOW
    action_high = ACTION_HIGH
    default_history = 2
    default_predict = 8
    default_execute = ATTEMPT_WAYPOINTS
    default_budget = 6
    num_modes = NUM_CUPS
    has_implicit_objective = True
    implicit_scope = "episode"
    num_subgoals = NUM_CUPS
    memory_records = "subgoal"
    chunks_per_attempt = 1
    substeps = SUBSTEPS

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        if self.execute_len != ATTEMPT_WAYPOINTS:
            raise ValueError(f"bartender: one executed chunk is one pour of {ATTEMPT_WAYPOINTS} waypoints, "
                             f"so execute (p) must be {ATTEMPT_WAYPOINTS}, got {self.execute_len}")
        self.layout = bar_layout()
        B = self.batch_size[0]
        self.levels = np.zeros((B, NUM_CUPS))  # doses in each cup (hidden)
        self.bottle = np.full(B, flow.DOSE)  # doses in the bottle
        self.last_pour: list[flow.Pour | None] = [None] * B
        self._spilled = np.zeros(B)  # over the episode (the puddle)
        self._spill_sum = np.zeros((B, 2))

    # ----------------------------------------------------------- scenario
    def sample_scenario(self, rng: np.random.Generator) -> dict:
        return {"cups": sample_cups(rng)}

    def apply_scenario(self, i: int, scenario: dict) -> None:
        """Move the cups (body_pos), empty them, dry the table, and put the full bottle at the serving position."""
        model = self.models[i]
        model.body_pos[self.layout.cup_bodies, :2] = scenario["cups"]
        self.levels[i] = 0.0
        self._spilled[i] = 0.0
        self._spill_sum[i] = 0.0
        model.geom_size[self.layout.puddle_geom, 0] = 0.001
        self.last_pour[i] = None
        self.begin_attempt(i)
        self._show(i)

    def begin_attempt(self, i: int) -> None:
        """The bottle back at the serving position, upright, refilled (free space: kinematic). Idempotent."""
        data, layout = self.datas[i], self.layout
        rest = self.rest_action(i)
        data.qpos[layout.hand_qpos] = rest
        data.qvel[layout.hand_dof] = 0.0
        data.ctrl[:] = rest
        mujoco.mj_forward(self.models[i], data)
        self.frame(i)
        self.bottle[i] = flow.DOSE

    def rest_action(self, i: int) -> np.ndarray:
        return np.array([SERVE_XY[0], SERVE_XY[1], 0.0])

    # ----------------------------------------------------------- physics
    def cups(self, i: int) -> np.ndarray:
        """The cup centres of scene ``i`` [NUM_CUPS, 2], nearest-first."""
        return self.models[i].body_pos[self.layout.cup_bodies, :2]

    def observe(self, i: int) -> np.ndarray:
        return np.concatenate([self.datas[i].qpos[self.layout.hand_qpos], self.cups(i).reshape(-1)])

    def filled(self, i: int) -> np.ndarray:
        """Which cups of scene ``i`` are filled [NUM_CUPS] (bool)."""
        return self.levels[i] >= flow.FILL_LEVEL

    def execute(self, i: int, chunk: np.ndarray) -> np.ndarray:
        """One pour: track the 4 waypoints with the servos, the liquid flowing as the physics tilts the bottle."""
        ledger = flow.PourLedger(self.levels[i], OPENING_RADIUS)
        states = []
        start = self.datas[i].ctrl.copy()
        for target in chunk:
            self._track(i, start, target, ledger)
            start = target
            states.append(self.observe(i))
        self.last_pour[i] = ledger.judge(self.levels[i])
        self._spilled[i] += ledger.spilled
        self._spill_sum[i] += ledger.spill_sum
        self._show(i)
        return np.stack(states)

    def _track(self, i: int, start: np.ndarray, target: np.ndarray, ledger: flow.PourLedger) -> None:
        """One waypoint: the set point moves from ``start`` to ``target`` (smoothstep over RAMP_STEPS), then holds;
        the outflow is integrated at every physics step where the bottle can pour."""
        data = self.datas[i]
        (qx, qy, qt), (vx, vy, _) = self.layout.hand_qpos.tolist(), self.layout.hand_dof.tolist()
        qpos, qvel = data.qpos, data.qvel
        dt = self.models[i].opt.timestep
        cups = self.cups(i).tolist()
        can_pour = self.bottle[i] > 0.0 and (max(qpos[qt], start[2], target[2]) + SWING_MARGIN
                                              >= flow.pour_angle(self.bottle[i]))
        for k in range(SUBSTEPS):
            s = min(1.0, (k + 1) / RAMP_STEPS)
            data.ctrl[:] = start + (target - start) * (s * s * (3.0 - 2.0 * s))
            if not can_pour and s >= 1.0:
                self.physics_step(i, SUBSTEPS - k)  # the rest of the waypoint holds still: no pour possible
                ledger.note_tilt(float(qpos[qt]), qpos[qx], qpos[qy])
                return
            self.physics_step(i)
            tilt = float(qpos[qt])
            ledger.note_tilt(tilt, qpos[qx], qpos[qy])
            rate = flow.outflow_rate(tilt, self.bottle[i]) if can_pour else 0.0
            if rate > 0.0:
                volume = min(self.bottle[i], rate * dt)
                self.bottle[i] -= volume
                where = flow.landing_point(qpos[qx], qpos[qy], qvel[vx], qvel[vy], tilt, MOUTH_Z - RIM_Z)
                ledger.deposit(self.levels[i], volume, where, cups)

    def _show(self, i: int) -> None:
        centre = self._spill_sum[i] / self._spilled[i] if self._spilled[i] > 0.0 else None
        show_levels(self.models[i], self.layout, self.levels[i], flow.CAPACITY, self._spilled[i], centre)

    def outcome(self, i: int) -> Outcome:
        """A fill is a sub-goal (success once every cup is filled); an overflow, a miss or a dry pour fails.

        Implicit objective: a fill respects it iff it filled exactly the nearest cup still unfilled; attempts
        that filled nothing do not count (None)."""
        pour = self.last_pour[i]
        subgoal = pour.verdict == "filled"
        implicit = None
        if subgoal:
            nearest = int(np.flatnonzero(pour.levels_before < flow.FILL_LEVEL)[0])
            implicit = pour.filled == [nearest]
        return Outcome(success=bool(subgoal and self.filled(i).all()), attempt_over=True,
                       final_state=pour.landing.copy(), implicit_ok=implicit, subgoal_reached=subgoal)

    # ------------------------------------------------------- demonstrator
    def demonstrate(self, i: int, predict: int) -> Demonstration:
        """This pour into the nearest unfilled cup, then the next pour (the nearest one after it), L waypoints."""
        pours = -(-predict // ATTEMPT_WAYPOINTS)
        order = pour_order(self.filled(i), pours)
        cups, offset = self.cups(i), pour_offset()
        chunk = np.concatenate([demo_pour(self.rngs[i], cups[c], offset) for c in order])[:predict]
        return Demonstration(chunk=np.clip(chunk, ACTION_LOW, ACTION_HIGH), mode=order[0])


@functools.cache
def pour_offset() -> np.ndarray:
    """The stream's forward throw (x, y): where a demonstration pour lands relative to its pour point, measured.

    One demonstration pour (no jitter) from the serving position at the pour point (0.4, 0) in a scratch
    scene with the cups out of the way; the landing centroid minus the pour point.
    """
    env = Bartender(batch_size=1)
    env.models[0].body_pos[env.layout.cup_bodies, :2] = 5.0
    point = np.array([0.4, 0.0])
    env.execute(0, pour_waypoints(point))
    return env.last_pour[0].landing - point
