r"""Meta-World v3 tasks with the goal hidden, as ccdp tasks (the optional ``metaworld`` extra).

Each task is one Meta-World v3 env (``metaworld.env_dict.ALL_V3_ENVIRONMENTS``) run through
:class:`ccdp.tasks.gym_task.GymTask`; Meta-World's XMLs, rewards, success functions and scripted experts are
used as shipped (the one mend for MuJoCo 4 is :mod:`ccdp.tasks.metaworld.compat`).

- **Scenario.** Meta-World's own random vector (object position and goal), drawn uniformly from the env's
  ``_random_reset_space`` under its own constraint (object and goal at least 0.15 apart in the plane), and set
  with ``env.set_task`` as Meta-World's benchmarks do. The goal is hidden: the task is *partially observable*,
  so Meta-World zeroes it in the 39-d observation, as ML1 does.
- **Action.** A chunk of ``L`` end-effector waypoints (x, y, z, gripper). Each is tracked for
  ``steps_per_waypoint`` env steps by Meta-World's own controller: ``metaworld.policies.policy.move`` (gain
  10, as its scripted experts) gives the mocap displacement, the gripper command is the waypoint's fourth entry.
- **Attempt.** One chunk (``L · steps_per_waypoint`` env steps). It succeeds when ``info["success"]`` is
  raised at any env step. Nothing is reset between attempts: a pushed object stays where it went. With
  ``retreat`` (a task argument; its default is the task's ``retreats``) the robot then returns to its rest pose
  as on the paper tasks, through the physics: the hand is lifted to ``RETREAT_HEIGHT``, carried back to
  Meta-World's ``hand_init_pos`` by the same tracker, gripper open (success is not read while it moves).
  Without it the next attempt starts from wherever the hand stopped. Reach retreats (it has no object, so every
  attempt starts from the demonstrated start pose); push and pick-place do not: from the rest pose a puck left
  at the far side of the goal range is out of the scripted expert's reach (after one wrong attempt it recovers
  in 5 of 20 push scenes with a retreat, 11 without: ``benchmarks/studies/metaworld_search.py metaworld_push
  --recovery 1 --closed-loop 400 --retreat on|off``), so their hand stays where the attempt left it.
- **Demonstrations.** Meta-World's scripted expert, given the true goal (privileged), run ahead on the scene's
  own physics (the state is saved and restored): the hand position at the end of each waypoint's
  ``steps_per_waypoint`` steps and the expert's gripper command become the chunk. ``detour`` (a
  demonstration-only task argument): with this probability the episode first runs the expert, unrecorded,
  toward a decoy goal from the goal range, so that the demonstrations also start where a failed attempt
  leaves the robot and the object.
- **Key feature.** ``final_state``: where the attempt ended (the hand for reach, the object otherwise).
  ``predict_final_state``: the chunk's last waypoint (tested against the physics).
- **DP\*.** Mode labels: the cell of a grid over the goal range (``goal_bins``) that holds the true goal.
"""

from __future__ import annotations

import pickle
from typing import Any, ClassVar

import mujoco
import numpy as np
import torch

from ccdp.tasks.base import Demonstration
from ccdp.tasks.gym_task import GymTask
from ccdp.tasks.metaworld import compat
from ccdp.tasks.registry import register_task

compat.apply()

import metaworld  # noqa: E402  (after the mend)
from metaworld import policies  # noqa: E402
from metaworld.env_dict import ALL_V3_ENVIRONMENTS  # noqa: E402
from metaworld.policies.policy import move  # noqa: E402

RETREAT_HEIGHT = 0.25  # the hand rises to this height before it returns to its rest pose (clear of the objects)
RETREAT_STEPS = 80  # env steps at most per leg of the retreat (0.01 m per step at full speed)
GAIN = 30.0  # the waypoint tracker's P gain (Meta-World's experts use 10 toward targets they recompute each step)
MIN_OBJECT_GOAL = 0.15  # Meta-World's reset_model: object and goal at least this far apart in the plane
_STATE = mujoco.mjtState.mjSTATE_INTEGRATION


class MetaWorldTask(GymTask):
    """One Meta-World v3 env with its goal hidden (see the module docstring)."""

    env_name: ClassVar[str]
    expert: ClassVar[str]  # the scripted policy's class in metaworld.policies
    feature_source: ClassVar[str] = "object"  # "hand" or "object": where an attempt's end is read
    success_radius: ClassVar[float]  # Meta-World's success threshold (for the ideal search)
    goal_bins: ClassVar[tuple[int, int, int]]
    goal_dims: ClassVar[tuple[int, ...]] = (0, 1, 2)  # the goal coordinates a scenario varies

    obs_dim = 39
    action_dim = 4
    final_state_dim = 3
    action_low = (-0.5, 0.40, 0.05, -1.0)  # Meta-World's hand space (hand_low / hand_high) and gripper
    action_high = (0.5, 1.0, 0.5, 1.0)
    default_history = 0
    default_predict = 8
    default_execute = 8
    steps_per_waypoint = 10
    default_budget = 10
    demo_args = {"detour": 0.5}
    retreats: ClassVar[bool] = False  # the default of the ``retreat`` task argument
    task_options = {"retreat": (bool, None, None)}

    def configure(self, detour: float = 0.0, retreat: bool | None = None) -> None:
        if not 0.0 <= float(detour) <= 1.0:
            raise ValueError(f"detour must lie in [0, 1], got {detour}")
        self.detour = float(detour)
        self.retreat = self.retreats if retreat is None else bool(retreat)

    # ------------------------------------------------------------ the env and its scenarios
    def make_gym_env(self):
        env = ALL_V3_ENVIRONMENTS[self.env_name]()
        env.max_path_length = 10**9  # attempts follow one another without a reset (Meta-World truncates at 500)
        return env

    @classmethod
    def reset_space(cls) -> tuple[np.ndarray, np.ndarray]:
        """Meta-World's range of the random vector (object position, then goal)."""
        space = _probe(cls.env_name)._random_reset_space
        return np.asarray(space.low, dtype=np.float64), np.asarray(space.high, dtype=np.float64)

    @classmethod
    def goal_range(cls) -> tuple[np.ndarray, np.ndarray]:
        low, high = cls.reset_space()
        return low[3:], high[3:]

    def sample_scenario(self, rng: np.random.Generator) -> dict:
        return self.draw_scenario(rng)

    @classmethod
    def draw_scenario(cls, rng: np.random.Generator) -> dict:
        """Meta-World's random vector, uniform in its range, under its object-goal constraint."""
        low, high = cls.reset_space()
        while True:
            vec = rng.uniform(low, high)
            if np.linalg.norm(vec[:2] - vec[3:5]) >= MIN_OBJECT_GOAL:
                return {"object": vec[:3], "goal": vec[3:]}

    def start_scenario(self, i: int, scenario: dict) -> None:
        env = self.gym_env(i)
        vec = np.r_[scenario["object"], scenario["goal"]]
        env.set_task(metaworld.Task(env_name=self.env_name, data=pickle.dumps(
            {"env_cls": type(env), "rand_vec": vec, "partially_observable": True})))

    def _reset_scene(self, i: int, scenario: dict) -> None:
        super()._reset_scene(i, scenario)
        if self.detour and self.rngs[i].random() < self.detour:
            decoy = self._decoy_goal(self.rngs[i], self.gym_env(i)._target_pos.copy())
            self._drive_expert(i, decoy, self.default_predict * self.steps_per_waypoint)
            if self.retreat:
                self._return_to_rest(i)

    def begin_attempt(self, i: int) -> None:
        super().begin_attempt(i)
        if self.retreat:
            self._return_to_rest(i)

    def _return_to_rest(self, i: int) -> None:
        """Lift the hand, then carry it to its rest pose, gripper open, through the tracker and the physics; the
        objects stay where they are (unless the hand lets go of one). Success is not read on the way."""
        hand = self.observe(i)[:3]
        lift = np.r_[hand[:2], max(hand[2], RETREAT_HEIGHT)]
        for target in (lift, np.asarray(self.gym_env(i).hand_init_pos, dtype=np.float64)):
            for _ in range(RETREAT_STEPS):
                obs = self.observe(i)
                if np.linalg.norm(obs[:3] - target) < 0.005:
                    break
                self.step_scene(i, np.r_[move(obs[:3], to_xyz=target, p=GAIN), -1.0])

    def _decoy_goal(self, rng: np.random.Generator, goal: np.ndarray) -> np.ndarray:
        low, high = self.goal_range()
        while True:  # a goal the attempt toward it does not solve
            decoy = goal.copy()
            decoy[list(self.goal_dims)] = rng.uniform(low, high)[list(self.goal_dims)]
            if np.linalg.norm(decoy - goal) > 2.0 * self.success_radius:
                return decoy

    # ------------------------------------------------------------ control
    def waypoint_action(self, i: int, waypoint: np.ndarray, obs: np.ndarray) -> np.ndarray:
        return np.r_[move(obs[:3], to_xyz=waypoint[:3], p=GAIN), waypoint[3]].astype(np.float32)

    def final_state(self, i: int) -> np.ndarray:
        obs = self.observe(i)
        return obs[:3].copy() if self.feature_source == "hand" else obs[4:7].copy()

    @staticmethod
    def predict_final_state(chunks):
        """Where chunks [..., L, 4] end: their last waypoint's position."""
        return chunks[..., -1, :3]

    def rest_action(self, i: int) -> np.ndarray:
        return np.r_[self.observe(i)[:3], -1.0]

    # ------------------------------------------------------------ the scripted expert
    def expert_observation(self, i: int, goal: np.ndarray | None = None) -> np.ndarray:
        """The observation with the goal written in (what Meta-World's scripted expert reads)."""
        obs = self.observe(i).copy()
        obs[-3:] = self.gym_env(i)._target_pos if goal is None else goal
        return obs

    def _drive_expert(self, i: int, goal: np.ndarray, steps: int) -> None:
        """Run the scripted expert toward ``goal`` for ``steps`` env steps through the wrapper (the scene moves)."""
        policy = getattr(policies, self.expert)()
        for _ in range(steps):
            action = policy.get_action(self.expert_observation(i, goal)).astype(np.float32)
            self._tds[i] = self.wrappers[i].step(self._tds[i].set("action", torch.as_tensor(action)))["next"]

    def _expert_path(self, i: int, goal: np.ndarray, steps: int) -> list[tuple[np.ndarray, np.ndarray]]:
        """The scripted expert's (action, hand position) at each of ``steps`` env steps toward ``goal``, run on
        the raw env with its state saved and restored afterwards (the scene is left as it was)."""
        policy = getattr(policies, self.expert)()
        env = self.gym_env(i)
        saved = _save(env)
        obs = self.expert_observation(i, goal)
        path = []
        try:
            for _ in range(steps):
                action = policy.get_action(obs).astype(np.float32)
                raw = env.step(action)[0]
                obs = raw.copy()
                obs[-3:] = goal
                path.append((action, raw[:3].copy()))
        finally:
            _restore(env, saved)
        return path

    def demonstrate(self, i: int, predict: int) -> Demonstration:
        """The scripted expert's next ``predict`` waypoints toward the true goal (run ahead, then undone)."""
        goal = np.asarray(self.scenarios[i]["goal"], dtype=np.float64)
        chunk = self.expert_chunk(i, self.gym_env(i)._target_pos.copy(), predict)
        return Demonstration(chunk=chunk, mode=self.goal_cell(goal))

    def expert_chunk(self, i: int, goal: np.ndarray, predict: int) -> np.ndarray:
        """The scripted expert's next ``predict`` waypoints [predict, 4] toward ``goal`` (any goal: the searchers
        of ``benchmarks/studies/metaworld_search.py`` send it to goals they guess), run ahead, then undone."""
        S = self.steps_per_waypoint
        path = self._expert_path(i, np.asarray(goal, dtype=np.float64), predict * S)
        ends = [path[(k + 1) * S - 1] for k in range(predict)]  # (action, hand) at each waypoint's last step
        return np.stack([np.r_[hand, action[3]] for action, hand in ends])

    @classmethod
    def decisions_from_env_steps(cls, observations: np.ndarray, actions: np.ndarray, predict: int) -> dict | None:
        """One raw episode of env steps (a Minari dataset recorded on the gymnasium env with its goal visible,
        ``partially_observable=False``: ``observations`` [T + 1, 39], ``actions`` [T, 4]) cut into this task's
        decisions, as :meth:`demonstrate` records them: every ``predict · steps_per_waypoint`` env steps, the
        observation (goal zeroed) and the chunk of the hand positions at each waypoint's last step with that step's
        gripper command, up to the decision during which the hand (reach) or the object comes within the success
        radius of the goal. The scenario is read from the first observation (object, goal). Returns arrays
        ``observation``, ``action_chunk``, ``mode``, ``final_state``, ``scenario/object``, ``scenario/goal``, or
        None for an episode that never succeeds (dropped, as the recorder drops them). ValueError where the goal
        is not in the observations."""
        obs, act = np.asarray(observations, dtype=np.float64), np.asarray(actions, dtype=np.float64)
        if obs.ndim != 2 or obs.shape[1] != cls.obs_dim or act.shape != (len(obs) - 1, cls.action_dim):
            raise ValueError(f"expected observations [T + 1, {cls.obs_dim}] and actions [T, {cls.action_dim}], got "
                             f"{list(obs.shape)} and {list(act.shape)}")
        goal = obs[0, -3:].copy()
        if not np.any(goal):
            raise ValueError("the goal is zeroed in the observations: record with partially_observable=False, "
                             "so that each episode's scenario can be read")
        where = (lambda o: o[..., :3]) if cls.feature_source == "hand" else (lambda o: o[..., 4:7])
        span, S = predict * cls.steps_per_waypoint, cls.steps_per_waypoint
        rows = []
        for t in range(0, len(act) - span + 1, span):
            ends = t + S * np.arange(1, predict + 1)
            observation = obs[t].copy()
            observation[-3:] = 0.0  # hidden, as the task's own observation hides it
            rows.append((observation, np.c_[obs[ends, :3], act[ends - 1, 3]], where(obs[t + span])))
            if (np.linalg.norm(where(obs[t + 1: t + span + 1]) - goal, axis=-1) <= cls.success_radius).any():
                n = len(rows)
                return {"observation": np.stack([r[0] for r in rows]), "action_chunk": np.stack([r[1] for r in rows]),
                        "mode": np.full(n, cls.goal_cell(goal)), "final_state": np.stack([r[2] for r in rows]),
                        "scenario/object": np.tile(obs[0, 4:7], (n, 1)), "scenario/goal": np.tile(goal, (n, 1))}
        return None

    @classmethod
    def goal_cell(cls, goal: np.ndarray) -> int:
        """DP*'s region of a goal: its cell in a grid of ``goal_bins`` over the goal range (row-major)."""
        low, high = cls.goal_range()
        index = 0
        for d, bins in enumerate(cls.goal_bins):
            cell = int(np.clip(np.floor((goal[d] - low[d]) / (high[d] - low[d]) * bins), 0, bins - 1))
            index = index * bins + cell
        return index


def _save(env) -> tuple:
    """Everything a Meta-World env's step reads or writes: the MuJoCo state and its Python-side fields."""
    state = np.empty(mujoco.mj_stateSize(env.model, _STATE))
    mujoco.mj_getState(env.model, env.data, state, _STATE)
    fields = {k: getattr(env, k) for k in ("curr_path_length", "_prev_obs", "_last_stable_obs",
                                           "_did_see_sim_exception")}
    return state, {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in fields.items()}


def _restore(env, saved: tuple) -> None:
    state, fields = saved
    mujoco.mj_setState(env.model, env.data, state, _STATE)
    mujoco.mj_forward(env.model, env.data)
    for k, v in fields.items():
        setattr(env, k, v)


_PROBES: dict[str, Any] = {}


def _probe(env_name: str):
    """One env per Meta-World task name, to read its ranges."""
    if env_name not in _PROBES:
        _PROBES[env_name] = ALL_V3_ENVIRONMENTS[env_name]()
    return _PROBES[env_name]


@register_task("metaworld_reach")
class MetaWorldReach(MetaWorldTask):
    """reach-v3: bring the hand within 0.05 of a hidden goal in a 0.2 x 0.1 x 0.25 box."""

    name = "metaworld_reach"
    env_name = "reach-v3"
    expert = "SawyerReachV3Policy"
    feature_source = "hand"
    retreats = True  # back to the start pose after every failed attempt (see the module docstring)
    success_radius = 0.05
    goal_bins = (2, 1, 3)
    num_modes = 6
    default_budget = 22  # the exact avoidance target reaches 0.90, random search 0.78 (ideal_search.goal_box_curves)


@register_task("metaworld_push")
class MetaWorldPush(MetaWorldTask):
    """push-v3: push the puck within 0.05 of a hidden goal in a 0.2 x 0.1 rectangle on the table."""

    name = "metaworld_push"
    env_name = "push-v3"
    expert = "SawyerPushV3Policy"
    success_radius = 0.05
    goal_bins = (2, 1, 1)
    goal_dims = (0, 1)
    num_modes = 2
    steps_per_waypoint = 12  # at 10 the tracked waypoints cut the expert's corner over the puck (13 of 20)
    default_budget = 6  # the exact avoidance target reaches 0.96 (0.90 at 5), random search 0.82


@register_task("metaworld_pick_place")
class MetaWorldPickPlace(MetaWorldTask):
    """pick-place-v3: carry the puck within 0.07 of a hidden goal in a 0.2 x 0.1 x 0.25 box."""

    name = "metaworld_pick_place"
    env_name = "pick-place-v3"
    expert = "SawyerPickPlaceV3Policy"
    success_radius = 0.07
    goal_bins = (2, 1, 2)
    num_modes = 4
    default_budget = 10  # the exact avoidance target reaches 0.92, random search 0.80
