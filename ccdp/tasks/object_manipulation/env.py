"""The object_manipulation TaskEnv: scenarios (the hidden mass), observation, outcome, demonstrator hook.

The physics lives in :mod:`.scene`, the plans in :mod:`.demonstrator`, the primitive classifier in
:mod:`.primitives`; the package docstring describes the task.
"""

from __future__ import annotations

import numpy as np

from ccdp.tasks.base import Demonstration, Outcome, TaskEnv
from ccdp.tasks.object_manipulation import demonstrator, primitives
from ccdp.tasks.object_manipulation.primitives import CHEAPEST_FEASIBLE, MASS_CLASSES, PRIMITIVES
from ccdp.tasks.object_manipulation.scene import (ACTION_HIGH, ACTION_LOW, ASSET, ATTEMPT_WAYPOINTS, HALF, LIFTED,
                                                  MASS_JITTER, MOVED, NOMINAL_MASS, REST_Z, SEGMENT_STEPS, START,
                                                  AttemptReport, GraspScene)
from ccdp.tasks.registry import register_task

DEMO_CLASS_PROBS = (0.7, 0.2, 0.1)  # demo split: with the cheapest primitive, the demos use 70 / 20 / 10 %
TEST_CLASS_PROBS = (0.10, 0.15, 0.75)  # val / test splits (calibration in the package docstring)


@register_task("object_manipulation")
class ObjectManipulation(GraspScene, TaskEnv):
    """Two pinch grippers, a cube of hidden mass; pick it with one or two arms, or push it. See the package docstring."""

    name = "object_manipulation"
    asset = ASSET
    action_dim = 8
    obs_dim = 12
    final_state_dim = 3
    action_low = ACTION_LOW
    action_high = ACTION_HIGH
    default_history = 2
    default_predict = 8
    default_execute = 4
    default_budget = 3
    chunks_per_attempt = ATTEMPT_WAYPOINTS // default_execute  # the most env steps an attempt takes (p ≥ 4)
    num_modes = len(PRIMITIVES)
    num_primitives = len(PRIMITIVES)
    has_implicit_objective = True
    implicit_scope = "episode"
    substeps = SEGMENT_STEPS

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        B = self.batch_size[0]
        self.init_grasp_state(B, self.action_dim)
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
        """The cube back on the start pad, the hands at rest with open grips, the history restarted.

        A helper puts the cube back, so the next attempt starts as an episode does: its history
        h^H is the rest pose (as at reset), not the motion of the failed attempt, which did not lead
        to this state.
        """
        self.reset_scene(i)
        self.frame(i)
        self._plans[i] = None
        if self.history_len:
            self._hist_actions[i] = self.rest_action(i)
            self._hist_states[i] = self.observe(i)

    def rest_action(self, i: int) -> np.ndarray:
        return np.concatenate(demonstrator.REST_WAYPOINT)

    def observe(self, i: int) -> np.ndarray:
        """Both palms' positions, the cube's position, which hands hold it, the attempt's phase [12]."""
        data, lay = self.datas[i], self.layout
        return np.concatenate([data.qpos[lay.hand_qpos[0]], data.qpos[lay.hand_qpos[1]],
                               data.xpos[lay.object_body], self.held(i).astype(float),
                               [self._done[i] / ATTEMPT_WAYPOINTS]])

    # ------------------------------------------------------------ outcome
    def outcome(self, i: int) -> Outcome:
        """Success as soon as the cube rests on the goal pad; otherwise a failure when the attempt's 8 waypoints ran."""
        success = self.resting_on_goal(i)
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

    classify_primitive = staticmethod(primitives.classify_primitive)

    # ------------------------------------------------------------ demos
    def plan(self, i: int, primitive: int) -> np.ndarray:
        """The demonstrator's 8 waypoints [8, 8] of ``primitive`` in scene ``i`` (jitter from ``self.rngs[i]``)."""
        return demonstrator.plan(primitive, self.scenarios[i]["mass"], self.rngs[i])

    def demonstrate(self, i: int, predict: int) -> Demonstration:
        """The cheapest feasible primitive for the true mass; its plan is drawn at the attempt's start."""
        primitive = CHEAPEST_FEASIBLE[self.scenarios[i]["mass_class"]]
        if self._done[i] == 0 or self._plans[i] is None:
            self._plans[i] = self.plan(i, primitive)
        rest = self._plans[i][self._done[i]:]
        chunk = np.concatenate([rest, np.repeat(self._plans[i][-1:], max(predict - len(rest), 0), axis=0)])[:predict]
        return Demonstration(chunk=chunk, mode=primitive)
