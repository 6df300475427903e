"""door_opening (DO): open a door whose opening mechanism is hidden (paper §V-A).

A floating hand (three slide joints x, y, z with position servos) holds the
door's handle through a ``connect`` equality (the grasp: a ball-joint
constraint, so the handle may turn with a swinging door). The door carries four
mechanism joints that all exist in the model, on nested carriages:

====  =============  ==========================================  ===================
mode  mechanism      joint                                        the hand opens it by
====  =============  ==========================================  ===================
0     lift           slide +z                                     moving up (+z)
1     pull           hinge at the door's +y edge, swings to -x   pulling toward itself (-x)
2     slide_left     slide -y                                     moving left (-y)
3     slide_right    slide +y                                     moving right (+y)
====  =============  ==========================================  ===================

The mechanism is drawn uniformly per scenario. In the scene's own model copy
the true joint keeps its natural range (0.3 m for the slides, 80° for the
hinge) with its damping and dry friction; the three others get the range
[0, 0], so their stiff joint limits hold them shut.

Action a_t: an L = 8 waypoint trajectory of hand targets [L, 3], in metres
relative to the handle's rest position (the hand's joint values, since the
hand body sits at the handle's rest), bounded by ±0.35 m. History H = 2,
predict L = 8, execute p = 8.

One executed chunk is one attempt: the servos track each waypoint for
``SUBSTEPS`` physics steps (0.1 s), so an attempt is 200 ``mj_step`` of real
constrained dynamics (about 1.5 ms of CPU). The outcome is read from the
physics after the chunk:

- success: the door opened, i.e. its travel measured at the handle (slide
  travel, or hinge angle × the 0.6 m handle radius) is at least
  ``OPENED_TRAVEL`` = 0.15 m (14.3° for the hinge);
- otherwise the attempt failed. ``verdict`` tells the two failures apart: the
  handle did not move beyond ``MOVED_DISPLACEMENT`` = 3 cm ("stuck": the wrong
  mechanism, or no motion) or moved but not far enough ("partial"); both are
  failures, since the door is not open.

After a failure the hand returns to the handle and re-grasps, and the door,
which moved less than the opening threshold, falls shut (the scene is reset
to its closed pose, as a return spring would). Observation x_t [6]: the
hand's position and the handle's displacement, both relative to the handle's
rest position; nothing about the mechanism. Final state (key-feature source)
[3]: the handle's displacement when the attempt ended.

The demonstrator moves the hand in a straight line, in 8 evenly spaced
waypoints, to 0.22 m ± 10 % in the true mechanism's opening direction (the
hinge's handle follows its arc through the compliant grasp), with a lateral
drift of up to 1 cm; its mode label is the mechanism index.

A policy that picks a mechanism uniformly at random at every attempt (the
paper's DP, which ignores its failures) succeeds within 5 attempts with
probability 1 - (3/4)^5 ≈ 0.76; never repeating a failed mechanism succeeds
within 4.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from ccdp.tasks.base import ASSETS, Demonstration, Outcome, TaskEnv, mujoco
from ccdp.tasks.registry import register_task

MECHANISMS = ("lift", "pull", "slide_left", "slide_right")  # mode labels 0..3, joint names in the MJCF
OPEN_DIRECTIONS = np.array([  # the hand motion that opens each mechanism (world frame)
    [0.0, 0.0, 1.0],  # lift: up
    [-1.0, 0.0, 0.0],  # pull: toward the robot
    [0.0, -1.0, 0.0],  # slide_left
    [0.0, 1.0, 0.0],  # slide_right
])
HAND_JOINTS = ("hand_x", "hand_y", "hand_z")
HANDLE_SITE = "handle"
HINGE = "pull"

SUBSTEPS = 25  # physics steps per waypoint (0.1 s at the 4 ms timestep)
OPENED_TRAVEL = 0.15  # m of door travel at the handle: the door is open
MOVED_DISPLACEMENT = 0.03  # m of handle displacement below which the handle did not move at all
ACTION_BOUND = 0.35  # m, hand targets relative to the handle's rest position

DEMO_TRAVEL = 0.22  # m, the demonstrator's final hand displacement along the opening direction
DEMO_SPREAD = 0.10  # relative spread of that displacement (uniform)
DEMO_DRIFT = 0.01  # m, bound of the lateral drift (uniform per axis, perpendicular part kept)


@dataclasses.dataclass(frozen=True)
class DoorLayout:
    """Indices and rest geometry read once from the MJCF (before any scene changes its model)."""

    mechanism_joints: np.ndarray  # joint ids, in MECHANISMS order
    mechanism_qpos: np.ndarray  # their qpos addresses
    natural_ranges: np.ndarray  # [4, 2] their ranges in the MJCF (m, or rad for the hinge)
    lever: np.ndarray  # [4] door travel at the handle per unit of joint value (1, or the hinge radius)
    hand_qpos: np.ndarray  # qpos addresses of the hand's x, y, z joints
    handle_site: int
    handle_rest: np.ndarray  # [3] world position of the handle with the door shut


@functools.cache
def door_layout() -> DoorLayout:
    model = mujoco.MjModel.from_xml_path(str(ASSETS / DoorOpening.asset))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    joints = np.array([model.joint(name).id for name in MECHANISMS])
    handle_site = model.site(HANDLE_SITE).id
    handle_rest = data.site_xpos[handle_site].copy()
    hinge = model.joint(HINGE).id
    radius = float(np.linalg.norm((handle_rest - data.xanchor[hinge])[:2]))
    lever = np.array([radius if name == HINGE else 1.0 for name in MECHANISMS])
    return DoorLayout(
        mechanism_joints=joints,
        mechanism_qpos=model.jnt_qposadr[joints].copy(),
        natural_ranges=model.jnt_range[joints].copy(),
        lever=lever,
        hand_qpos=np.array([model.jnt_qposadr[model.joint(name).id] for name in HAND_JOINTS]),
        handle_site=handle_site,
        handle_rest=handle_rest,
    )


@register_task("door_opening")
class DoorOpening(TaskEnv):
    """A hand holds a door handle; the door lifts, swings or slides (hidden). See the module docstring."""

    name = "door_opening"
    asset = "door_opening.xml"
    action_dim = 3
    obs_dim = 6
    final_state_dim = 3
    action_low = (-ACTION_BOUND,) * 3
    action_high = (ACTION_BOUND,) * 3
    default_history = 2
    default_predict = 8
    default_execute = 8
    default_budget = 5
    num_modes = len(MECHANISMS)
    substeps = SUBSTEPS

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.layout = door_layout()
        # the verdict on each scene's last attempt: "opened", "partial", "stuck" ("none" before one)
        self.verdicts: list[str] = ["none"] * self.batch_size[0]

    # ----------------------------------------------------------- scenario
    def sample_scenario(self, rng: np.random.Generator) -> dict:
        return {"mechanism": int(rng.integers(len(MECHANISMS)))}

    def apply_scenario(self, i: int, scenario: dict) -> None:
        """Free the true mechanism's joint (natural range) and lock the three others (range [0, 0])."""
        layout = self.layout
        free = np.arange(len(MECHANISMS)) == scenario["mechanism"]
        self.models[i].jnt_range[layout.mechanism_joints] = np.where(free[:, None], layout.natural_ranges, 0.0)
        self.verdicts[i] = "none"
        self.begin_attempt(i)

    def begin_attempt(self, i: int) -> None:
        """The door falls shut, the hand returns to the handle and the grasp is (re)activated."""
        model, data = self.models[i], self.datas[i]
        mujoco.mj_resetData(model, data)  # qpos 0: door shut, hand at the handle; eq_active from the model
        data.eq_active[:] = 1
        mujoco.mj_forward(model, data)
        self.frame(i)

    # ----------------------------------------------------------- physics
    def handle_displacement(self, i: int) -> np.ndarray:
        """The handle's displacement from its rest position [3] (m)."""
        return self.datas[i].site_xpos[self.layout.handle_site] - self.layout.handle_rest

    def door_travel(self, i: int) -> float:
        """How far the door opened, measured at the handle (m): Σ_j |q_j| · lever_j over the mechanism joints."""
        q = self.datas[i].qpos[self.layout.mechanism_qpos]
        return float(np.abs(q) @ self.layout.lever)

    def observe(self, i: int) -> np.ndarray:
        hand = self.datas[i].qpos[self.layout.hand_qpos]
        return np.concatenate([hand, self.handle_displacement(i)])

    def rest_action(self, i: int) -> np.ndarray:
        return self.datas[i].ctrl.copy()  # the hand's current target: zeros at rest

    def outcome(self, i: int) -> Outcome:
        """Every chunk is one attempt: success when the door opened ≥ OPENED_TRAVEL, failure otherwise."""
        displacement = self.handle_displacement(i)
        opened = self.door_travel(i) >= OPENED_TRAVEL
        moved = np.linalg.norm(displacement) >= MOVED_DISPLACEMENT
        self.verdicts[i] = "opened" if opened else "partial" if moved else "stuck"
        return Outcome(success=bool(opened), attempt_over=True, final_state=displacement.copy())

    # ------------------------------------------------------- demonstrator
    def demonstrate(self, i: int, predict: int) -> Demonstration:
        """Straight to 0.22 m ± 10 % along the true mechanism's opening direction, with a small lateral drift."""
        mechanism = self.scenarios[i]["mechanism"]
        direction = OPEN_DIRECTIONS[mechanism]
        travel = DEMO_TRAVEL * self.rngs[i].uniform(1.0 - DEMO_SPREAD, 1.0 + DEMO_SPREAD)
        drift = self.rngs[i].uniform(-DEMO_DRIFT, DEMO_DRIFT, size=3)
        drift -= direction * (drift @ direction)  # lateral only
        progress = np.arange(1, predict + 1)[:, None] / predict
        return Demonstration(chunk=progress * (travel * direction + drift), mode=mechanism)
