"""The ``object_packing`` TaskEnv: scenarios, observation, one placement per env step, outcome, demonstrator."""

from __future__ import annotations

import numpy as np

from ccdp.tasks.base import Demonstration, Outcome, TaskEnv, mujoco
from ccdp.tasks.object_packing.demonstrator import DEMO_JITTER, DEMO_RELEASE, choose_basket, place_trajectory
from ccdp.tasks.object_packing.geometry import (ACTION_HIGH, ACTION_LOW, AREA_HIGH, AREA_LOW, BASKETS, CAPACITY,
                                                MIN_SPACING, NUM_BASKETS, NUM_OBJECTS, OBJECT_HALF, PARKED_XY,
                                                SPOT_TRIES, nearest_free, predicted_rest)
from ccdp.tasks.object_packing.scene import ASSET, Placement, PackingScene, packing_layout
from ccdp.tasks.registry import register_task


@register_task("object_packing")
class ObjectPacking(PackingScene, TaskEnv):
    """Twelve cubes, three baskets of capacity 4 at increasing distances (fills hidden). See the package docstring."""

    name = "object_packing"
    asset = ASSET
    action_dim = 3
    obs_dim = 6
    final_state_dim = 2  # where the cube came to rest, (x, y): see the package docstring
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
    predict_final_state = staticmethod(predicted_rest)  # the release point: candidates can reject a full basket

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

    # ----------------------------------------------------------- one attempt
    def observe(self, i: int) -> np.ndarray:
        gripper = self.datas[i].mocap_pos[self.layout.gripper_mocap]
        k = min(int(self.current[i]), self.num_objects - 1)
        return np.concatenate([gripper, self.object_position(i, k)])

    def execute(self, i: int, chunk: np.ndarray) -> np.ndarray:
        """Place the current cube along ``chunk`` [p, 3]; on success the next cube is grasped, else it goes back."""
        k = int(self.current[i])
        states = []
        if k >= self.num_objects:  # nothing left to pack (the episode is over)
            self.last[i] = None
            return np.stack([self.observe(i)] * len(chunk))
        self.last[i] = self.place(i, k, chunk, on_waypoint=lambda: states.append(self.observe(i)))
        if self.last[i].packed:
            self.current[i] += 1  # sub-goal reached: the next cube is grasped
        self.begin_attempt(i)  # the next cube, or the failed one back at its spot
        return np.stack(states)

    def outcome(self, i: int) -> Outcome:
        last = self.last[i]
        if last is None:
            return Outcome(success=bool(self.current[i] >= self.num_objects), attempt_over=False,
                           final_state=np.zeros(self.final_state_dim), implicit_ok=None)
        where = last.final[:self.final_state_dim].copy()
        if not last.packed:
            return Outcome(success=False, attempt_over=True, final_state=where, implicit_ok=None)
        done = bool(self.fills(i).sum() == self.num_objects)
        return Outcome(success=done, attempt_over=True, final_state=where,
                       implicit_ok=bool(last.basket == nearest_free(last.fills_before)), subgoal_reached=True)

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
