"""reach2d: the paper's Fig. 3 illustration, as a real MuJoCo task.

A planar point robot (two slide joints, position actuators) starts near the
centre and must reach one of K = 4 goals. The demonstrator drives to goal g
with skewed frequencies p_g; at test time some goals carry a lid (a mocap box
the robot collides with), the frequent goals more often. An attempt is one
target point (L = p = 1); it fails when the robot ends away from every open
goal, after which the robot returns to its start. Success: an open goal is
reached within the attempt budget (3).

The scenario distribution is chosen so that sampling that ignores failures
(DP) succeeds in about half the scenarios (analytically 0.55 for a perfect
DP), while never repeating a failed goal succeeds in about 0.86.
"""

from __future__ import annotations

import numpy as np

from ccdp.tasks.base import Demonstration, Outcome, TaskEnv, mujoco
from ccdp.tasks.registry import register_task

GOALS = np.array([[0.65, 0.65], [-0.65, 0.65], [-0.65, -0.65], [0.65, -0.65]])
DEMO_FREQUENCIES = np.array([0.55, 0.25, 0.12, 0.08])  # p_g of the demonstrator
BLOCK_PROBABILITIES = np.array([0.9, 0.7, 0.4, 0.2])  # frequent goals are blocked more often
GOAL_RADIUS = 0.08  # reached: the robot's centre within this distance of the goal
START_HALF_WIDTH = 0.2  # the start is uniform in [-0.2, 0.2]^2
SUBSTEPS = 150  # physics steps per attempt (1.5 s)
PARKED = np.array([3.0, 3.0, 0.05])  # where an unused lid waits


@register_task("reach2d")
class Reach2D(TaskEnv):
    """Point robot, four goals, some blocked. Observation: robot position (x, y)."""

    name = "reach2d"
    asset = "reach2d.xml"
    action_dim = 2
    obs_dim = 2
    final_state_dim = 2
    action_low = (-1.0, -1.0)
    action_high = (1.0, 1.0)
    default_budget = 3
    num_modes = len(GOALS)
    substeps = SUBSTEPS
    demo_args = {"blocking": False}  # demonstrations show the nominal goal preferences

    def configure(self, blocking: bool = True) -> None:
        self.blocking = bool(blocking)

    def sample_scenario(self, rng: np.random.Generator) -> dict:
        start = rng.uniform(-START_HALF_WIDTH, START_HALF_WIDTH, size=2)
        while True:
            blocked = (rng.random(len(GOALS)) < BLOCK_PROBABILITIES) & self.blocking
            if not blocked.all():
                break
        return {"start": start, "blocked": blocked}

    def apply_scenario(self, i: int, scenario: dict) -> None:
        model, data = self.models[i], self.datas[i]
        for g, is_blocked in enumerate(scenario["blocked"]):
            data.mocap_pos[g] = np.r_[GOALS[g], 0.05] if is_blocked else PARKED
        self.begin_attempt(i)

    def begin_attempt(self, i: int) -> None:
        data = self.datas[i]
        data.qpos[:] = self.scenarios[i]["start"]
        data.qvel[:] = 0.0
        data.ctrl[:] = self.scenarios[i]["start"]
        mujoco.mj_forward(self.models[i], data)
        self.frame(i)

    def observe(self, i: int) -> np.ndarray:
        return self.datas[i].qpos[:2].copy()

    def rest_action(self, i: int) -> np.ndarray:
        return self.observe(i)

    def outcome(self, i: int) -> Outcome:
        position = self.observe(i)
        distance = np.linalg.norm(GOALS - position, axis=1)
        reached = (distance < GOAL_RADIUS) & ~self.scenarios[i]["blocked"]
        return Outcome(success=bool(reached.any()), attempt_over=True, final_state=position)

    def demonstrate(self, i: int, predict: int) -> Demonstration:
        """Drive to an open goal chosen with the demonstrator's frequencies (a small jitter on the target)."""
        open_goals = ~self.scenarios[i]["blocked"]
        p = DEMO_FREQUENCIES * open_goals
        goal = int(self.rngs[i].choice(len(GOALS), p=p / p.sum()))
        target = GOALS[goal] + self.rngs[i].uniform(-0.03, 0.03, size=2)
        return Demonstration(chunk=np.repeat(target[None], predict, axis=0), mode=goal)
