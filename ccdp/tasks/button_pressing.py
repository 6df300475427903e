"""button_pressing (BP): find a hidden button by pressing target points (paper §V-B).

A finger hangs over a flat panel. One spring-loaded button sits at a hidden
position drawn uniformly in the search square [-0.5, 0.5]^2 (a new one per
scenario). An action a is a target point (x, y) in that square (L = p = 1,
H = 0): the finger moves above it, descends under a force-limited position
actuator, and comes back up. The attempt succeeds when the button's slide
joint travelled past PRESS_THRESHOLD during the press (physics: the finger's
sphere tip must push the cap down; landing on the panel beside it moves
nothing). Budget: 30 presses. The key feature z(a) is the action itself.

Physics of one press (MuJoCo, dt = 2 ms, 90 substeps, about 0.8 ms of CPU):
- free space, kinematic: the finger's carrier body (``finger_mount``) is
  placed over the target and the finger at HOVER_Z, where its tip clears the
  cap's top by 2 cm, so nothing can be hit on the way;
- contact, dynamic: the actuator's set point ramps down to PRESS_Z (below the
  panel) in DESCENT_STEPS, holds for HOLD_STEPS, then returns to HOVER_Z in
  RISE_STEPS. The panel stops the tip; the cap yields on its spring. The
  largest travel seen during descent and hold is the success signal
  (``env.last_press[i]`` keeps it, with the tip's lowest height).

Effective press radius r: the horizontal distance between finger and button
centre up to which a press still moves the button past the threshold. With a
rigid tip resting on the panel, geometry gives
CAP_RADIUS + sqrt(TIP_RADIUS^2 - (TIP_RADIUS - CAP_PROTRUSION + PRESS_THRESHOLD)^2)
= 0.1237; the tip's soft contact sinks ~1.4 mm into the panel and the measured
transition is 0.125 at every bearing (tests check r - 0.01 presses and
r + 0.02 does not). r was chosen so that uniform random presses in the
square (what DP does when it ignores its failures) find the button within 30
presses with probability ≈ 0.73 once the button's disc is cut by the
square's edges (1 - (1 - π r²)^30 = 0.77 without that cut); see
``benchmarks/studies/ideal_button_search.py``.

The observation x_t is the finger's position (x, y, z): it carries no
information about the button (by design; the state expert then equals the
prior). final_state is the finger's (x, y) at the bottom of the press.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ccdp.tasks.base import Demonstration, Outcome, TaskEnv, mujoco
from ccdp.tasks.registry import register_task

# Search area: action bounds and the button's distribution.
AREA_LOW = (-0.5, -0.5)
AREA_HIGH = (0.5, 0.5)

# Geometry (must agree with assets/button_pressing.xml; a test checks it).
CAP_RADIUS = 0.1005  # the button cap's cylinder radius
CAP_PROTRUSION = 0.02  # the cap's top above the panel when released
BUTTON_TRAVEL = 0.015  # the button joint's range (pressed = -BUTTON_TRAVEL)
TIP_RADIUS = 0.03  # the finger's sphere tip
PRESS_THRESHOLD = 0.6 * BUTTON_TRAVEL  # joint travel that counts as a press
EFFECTIVE_PRESS_RADIUS = 0.125  # measured (module docstring); r of the analysis

# The finger's heights (tip centre above the panel) and one press's timing.
REST_XY = (0.0, 0.0)  # rest pose: above the panel centre
REST_Z = 0.25
HOVER_Z = CAP_PROTRUSION + TIP_RADIUS + 0.02  # clears the cap by 2 cm
PRESS_Z = -0.02  # the set point the actuator presses towards (below the panel)
DESCENT_STEPS = 40
HOLD_STEPS = 20
RISE_STEPS = 30

DEMO_JITTER = 0.02  # the demonstrator presses within this distance of the button centre


@dataclasses.dataclass
class Press:
    """What one press did: the button's largest travel, the tip's lowest height, the finger's (x, y)."""

    travel: float
    lowest_z: float
    bottom: np.ndarray


@register_task("button_pressing")
class ButtonPressing(TaskEnv):
    """Finger over a panel, one hidden spring button. Action: target point (x, y). Observation: finger (x, y, z)."""

    name = "button_pressing"
    asset = "button_pressing.xml"
    action_dim = 2
    obs_dim = 3
    final_state_dim = 2
    action_low = AREA_LOW
    action_high = AREA_HIGH
    default_history = 0
    default_predict = 1
    default_execute = 1
    default_budget = 30
    num_modes = 0

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        model = self.models[0]
        self._mount = model.body("finger_mount").id
        self._button_body = model.body("button_base").id
        self._finger_qpos = int(model.joint("finger_z").qposadr[0])
        self._finger_qvel = int(model.joint("finger_z").dofadr[0])
        self._button_qpos = int(model.joint("button").qposadr[0])
        self._press_actuator = model.actuator("press").id
        B = self.batch_size[0]
        self._max_travel = np.zeros(B)  # largest button travel in the last chunk
        self._bottom = np.zeros((B, self.final_state_dim))  # finger (x, y) at the bottom of the last press
        self.last_press: list[Press | None] = [None] * B

    # ------------------------------------------------------------ scenario
    def sample_scenario(self, rng: np.random.Generator) -> dict:
        """The hidden button centre, uniform in the search area."""
        return {"button": rng.uniform(AREA_LOW, AREA_HIGH)}

    def apply_scenario(self, i: int, scenario: dict) -> None:
        self.models[i].body_pos[self._button_body, :2] = scenario["button"]
        self.datas[i].qpos[self._button_qpos] = 0.0
        self.datas[i].qvel[:] = 0.0
        self.begin_attempt(i)

    def begin_attempt(self, i: int) -> None:
        """Finger back to its rest pose above the panel centre (kinematic: free space)."""
        self._place_finger(i, REST_XY, REST_Z)
        mujoco.mj_forward(self.models[i], self.datas[i])
        self.frame(i)
        self._max_travel[i] = 0.0

    def rest_action(self, i: int) -> np.ndarray:
        return np.asarray(REST_XY, dtype=float)

    # ------------------------------------------------------------ physics
    def observe(self, i: int) -> np.ndarray:
        xy = self.models[i].body_pos[self._mount, :2]
        return np.r_[xy, self.datas[i].qpos[self._finger_qpos]]

    def button_travel(self, i: int) -> float:
        """How far the button of scene ``i`` is pressed now (0 released, BUTTON_TRAVEL fully pressed)."""
        return float(-self.datas[i].qpos[self._button_qpos])

    def execute(self, i: int, chunk: np.ndarray) -> np.ndarray:
        """Press each target of ``chunk`` [p, 2] in turn (stops once the button went down)."""
        self._max_travel[i] = 0.0
        states = []
        for target in chunk:
            if self._max_travel[i] <= PRESS_THRESHOLD:
                result = self.press(i, target)
                self.last_press[i] = result
                self._max_travel[i] = max(self._max_travel[i], result.travel)
                self._bottom[i] = result.bottom
            states.append(self.observe(i))
        return np.stack(states)

    def press(self, i: int, target: np.ndarray) -> Press:
        """One press at ``target`` (x, y) in scene ``i``: hover, descend, hold, rise."""
        model, data = self.models[i], self.datas[i]
        self._place_finger(i, target, HOVER_Z)
        self.frame(i)  # the kinematic move over the target
        ctrl = data.ctrl
        largest = 0.0
        lowest = np.inf
        for k in range(DESCENT_STEPS + HOLD_STEPS):
            ctrl[self._press_actuator] = HOVER_Z + (PRESS_Z - HOVER_Z) * min(1.0, (k + 1) / DESCENT_STEPS)
            self.physics_step(i)
            largest = max(largest, -data.qpos[self._button_qpos])
            lowest = min(lowest, data.qpos[self._finger_qpos])
        bottom = model.body_pos[self._mount, :2].copy()
        ctrl[self._press_actuator] = HOVER_Z  # rise: the button only springs back, no need to watch it
        self.physics_step(i, RISE_STEPS)
        return Press(travel=float(largest), lowest_z=float(lowest), bottom=bottom)

    def outcome(self, i: int) -> Outcome:
        pressed = self._max_travel[i] > PRESS_THRESHOLD
        return Outcome(success=bool(pressed), attempt_over=True, final_state=self._bottom[i].copy())

    def _place_finger(self, i: int, xy, z: float) -> None:
        """Move the finger through free space (kinematic) to (x, y, z) and hold it there."""
        self.models[i].body_pos[self._mount, :2] = xy
        data = self.datas[i]
        data.qpos[self._finger_qpos] = z
        data.qvel[self._finger_qvel] = 0.0
        data.ctrl[self._press_actuator] = z

    # ------------------------------------------------------------ demos
    def demonstrate(self, i: int, predict: int) -> Demonstration:
        """Press the button centre plus a jitter uniform in a disc of radius DEMO_JITTER (mode 0)."""
        radius = DEMO_JITTER * np.sqrt(self.rngs[i].random())
        angle = self.rngs[i].uniform(0.0, 2.0 * np.pi)
        target = self.scenarios[i]["button"] + radius * np.array([np.cos(angle), np.sin(angle)])
        target = np.clip(target, AREA_LOW, AREA_HIGH)
        return Demonstration(chunk=np.repeat(target[None], predict, axis=0), mode=0)
