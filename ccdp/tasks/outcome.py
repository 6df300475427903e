"""What a task reports about one executed chunk (:class:`Outcome`) and what its demonstrator returns
(:class:`Demonstration`)."""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass
class Outcome:
    """What the physics says about the chunk that was just executed in one scene."""

    success: bool  # the task is solved
    attempt_over: bool  # this chunk ended an attempt (success or failure)
    final_state: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))  # the state the attempt
    #   reached [d_f] (a task with final_state_dim 0 reports none: its key feature is the action or learned)
    implicit_ok: bool | None = True  # the attempt respected the implicit objective (None: does not count)
    primitive: int | None = None  # the primitive label executed (tasks that have one)
    subgoal_reached: bool = False  # this chunk completed one sub-goal (multi-goal tasks)

    @property
    def failure(self) -> bool:
        """The attempt ended without solving the task or reaching a sub-goal."""
        return self.attempt_over and not self.success and not self.subgoal_reached


@dataclasses.dataclass
class Demonstration:
    """One chunk of the scripted demonstrator: L waypoints and its mode label."""

    chunk: np.ndarray  # [L, d_a], env units
    mode: int = 0
