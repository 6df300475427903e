"""Any gymnasium env as a ccdp task: :class:`GymTask`.

A ccdp task (:class:`~ccdp.tasks.base.TaskEnv`) executes one chunk of waypoints per step and says what the
physical state means: success, the end of an attempt, the state the attempt reached. A gymnasium env steps one
low-level action at a time and says none of that. ``GymTask`` joins the two: every scene holds one gymnasium env
inside TorchRL's :class:`~torchrl.envs.GymWrapper` (its specs, seeding and step), and one ccdp step drives that
wrapper through the chunk, waypoint by waypoint, for ``steps_per_waypoint`` env steps each.

A subclass supplies what only the user knows:

- :meth:`make_gym_env` the env (built once per scene);
- :meth:`sample_scenario` the hidden scenario of an episode from its generator (the base class keys the
  generator by (split, seed, episode), so demonstrations, val and test never share one) and
  :meth:`start_scenario` which puts the gymnasium env into it (before the wrapper's ``reset``);
- :meth:`waypoint_action` the controller: the env action that moves toward a waypoint from an observation;
- :meth:`demonstrate` the demonstrator (privileged: it may read the scenario);
- :meth:`is_success` the success signal, read from the env's ``info`` (default ``info["success"]``);
- ``chunks_per_attempt`` where an attempt ends: after that many chunks without success (default 1). The next
  attempt starts where the last one ended: nothing is reset;
- :meth:`final_state` the key feature of an attempt (what a failure is remembered by).

Everything else (scenario streams, specs that pass ``check_env_specs``, batching, failure outcomes, the failure
memory, videos when the env is a MuJoCo env, DP*'s regions from :meth:`demonstrate`'s mode labels) is the
base class's. A subclass also sets the class attributes of ``TaskEnv`` (``name``, ``action_dim``, ``obs_dim``,
``final_state_dim``, ``action_low`` / ``action_high``, ``default_*``, ``num_modes``).
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.data import Binary, Composite
from torchrl.envs import GymWrapper
from torchrl.envs.gym_like import BaseInfoDictReader

from ccdp.tasks.base import FRAME_RATE, Outcome, TaskEnv


class SuccessReader(BaseInfoDictReader):
    """TorchRL info reader: the task's success signal, ``is_success(info)``, as a boolean ``success`` entry."""

    def __init__(self, is_success):
        self.is_success = is_success

    def __call__(self, info_dict: dict, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict.set("success", torch.tensor([bool(self.is_success(info_dict))]))
        return tensordict

    @property
    def info_spec(self) -> Composite:
        return Composite(success=Binary(n=1, shape=(1,), dtype=torch.bool))


class GymTask(TaskEnv):
    """A ccdp task over one gymnasium env per scene (see the module docstring)."""

    steps_per_waypoint: ClassVar[int] = 1
    chunks_per_attempt: ClassVar[int] = 1

    # ------------------------------------------------------------ what a subclass supplies
    def make_gym_env(self):
        """A new gymnasium env for one scene."""
        raise NotImplementedError

    def start_scenario(self, i: int, scenario: Any) -> None:
        """Put scene ``i``'s gymnasium env (``self.gym_env(i)``) into ``scenario``; its ``reset`` follows."""

    def waypoint_action(self, i: int, waypoint: np.ndarray, obs: np.ndarray) -> np.ndarray:
        """The env action that moves scene ``i`` from observation ``obs`` toward ``waypoint`` for one env step."""
        return waypoint

    def is_success(self, info: dict) -> bool:
        """The success signal of one env step."""
        return bool(info.get("success", False))

    def final_state(self, i: int) -> np.ndarray:
        """The key feature of the attempt that just ended in scene ``i`` [final_state_dim]."""
        return self.observe(i)[: self.final_state_dim]

    # ------------------------------------------------------------ scenes
    def _make_scenes(self, batch_size: int) -> tuple[list, list]:
        self.wrappers = []
        for _ in range(batch_size):
            wrapper = GymWrapper(self.make_gym_env(), device="cpu")
            wrapper.set_info_dict_reader(SuccessReader(self.is_success))
            self.wrappers.append(wrapper)
        self._tds: list[TensorDictBase | None] = [None] * batch_size
        self._succeeded = np.zeros(batch_size, dtype=bool)
        self._chunks = np.zeros(batch_size, dtype=np.int64)  # chunks executed in the current attempt
        envs = [self.gym_env(i) for i in range(batch_size)]
        # a MuJoCo env's model and data (videos and pictures render them); None for any other env
        return [getattr(e, "model", None) for e in envs], [getattr(e, "data", None) for e in envs]

    def gym_env(self, i: int):
        """Scene ``i``'s gymnasium env, unwrapped."""
        return self.wrappers[i]._env.unwrapped

    def frame_interval(self, fps: float) -> int:
        """Env steps between two video frames."""
        dt = float(getattr(self.gym_env(0), "dt", 1.0 / FRAME_RATE))
        return max(1, round(1.0 / (float(fps) * dt)))

    def _reset_scene(self, i: int, scenario: Any) -> None:
        self.start_scenario(i, scenario)
        self._tds[i] = self.wrappers[i].reset()
        self._succeeded[i] = False
        self._chunks[i] = 0

    # ------------------------------------------------------------ stepping
    def observe(self, i: int) -> np.ndarray:
        return self._tds[i]["observation"].numpy().astype(np.float64)

    def execute(self, i: int, chunk: np.ndarray) -> np.ndarray:
        """Track each waypoint of ``chunk`` for ``steps_per_waypoint`` env steps (stops at the first success)."""
        states = []
        for waypoint in chunk:
            for _ in range(self.steps_per_waypoint if not self._succeeded[i] else 0):
                action = self.waypoint_action(i, waypoint, self.observe(i))
                self._succeeded[i] |= bool(self.step_scene(i, action)["success"].item())
            states.append(self.observe(i))
        self._chunks[i] += 1
        return np.stack(states)

    def step_scene(self, i: int, action: np.ndarray) -> TensorDictBase:
        """One env step of scene ``i`` through its wrapper (a video frame every ``frame_every`` of them); returns
        the step's ``next`` tensordict, which becomes the scene's current one."""
        wrapper = self.wrappers[i]
        td = self._tds[i].set("action", torch.as_tensor(action, dtype=wrapper.action_spec.dtype))
        self._tds[i] = nxt = wrapper.step(td)["next"]
        self._frame_phase[i] += 1
        if self._frame_phase[i] >= self.frame_every:
            self._frame_phase[i] = 0
            self.frame(i)
        return nxt

    def outcome(self, i: int) -> Outcome:
        success = bool(self._succeeded[i])
        over = success or self._chunks[i] >= self.chunks_per_attempt
        return Outcome(success=success, attempt_over=bool(over), final_state=self.final_state(i))

    def begin_attempt(self, i: int) -> None:
        """The next attempt starts where the last one ended (nothing is reset)."""
        self._chunks[i] = 0
