"""The bartender's MuJoCo scene: geometry (must agree with ``assets/bartender.xml``; a test checks it), where the
cups stand in a scenario, and the model indices the task reads once.

The hand is two slide joints x, y at the fixed mouth height ``MOUTH_Z`` under position servos; the bottle
hangs from it on the hinge ``tilt`` through its mouth, driven by a position servo (real inertia and damping:
the tilt lags its command, and the bottle swings when the hand accelerates). Tilt 0 is upright; a positive
tilt turns the bottle's axis toward +x, so it pours forward. Contacts are off and gravity is compensated on
the moving bodies (an arm carrying its load); the liquid is the geometric model of :mod:`.flow`.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from ccdp.tasks.base import ASSETS, mujoco

ASSET = "bartender.xml"
NUM_CUPS = 4
SERVE_XY = (0.0, 0.0)  # the serving position (rest pose, refill under the tap)

MOUTH_Z = 0.36  # the mouth (hinge) height above the table
CUP_RADIUS = 0.045  # the glass's outer radius
RIM_Z = 0.10  # the glass's rim height
OPENING_RADIUS = 0.039  # the glass's inner radius: a stream inside it goes in
GLASS_FLOOR = 0.006  # the liquid column starts this high (the glass's base)

# Scenario: where the cups stand. Four slots along the bar at clearly different distances from the serving
# position; each cup stands within SLOT_JITTER of its slot (uniform in a disc), observed.
CUP_SLOTS = ((0.28, -0.14), (0.36, 0.16), (0.50, -0.12), (0.58, 0.14))
SLOT_JITTER = 0.02  # m
MIN_CUP_GAP = 0.16  # m between cup centres: every two cups' landing points lie more than δ_z = 0.3 apart
MIN_RANK_GAP = 0.03  # m between the cups' distances from the serving position (a clear nearest-first order)


def sample_cups(rng: np.random.Generator) -> np.ndarray:
    """Cup centres [NUM_CUPS, 2]: one per slot with its jitter, sorted nearest-first from the serving position.

    Why slots and not cups anywhere on the table: with uniformly placed cups the learned multimodal experts
    (the state expert: "one of this scene's four cups") ignored the layout at our data and step budget
    (benchmarks/studies/bartender_diagnosis.py, docs/results/history.md)."""
    radius = SLOT_JITTER * np.sqrt(rng.random(NUM_CUPS))
    angle = rng.uniform(0.0, 2.0 * np.pi, NUM_CUPS)
    cups = np.asarray(CUP_SLOTS) + radius[:, None] * np.c_[np.cos(angle), np.sin(angle)]
    return cups[np.argsort(np.linalg.norm(cups - np.asarray(SERVE_XY), axis=1))]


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
    model = mujoco.MjModel.from_xml_path(str(ASSETS / ASSET))
    joints = [model.joint(name) for name in ("hand_x", "hand_y", "tilt")]
    return BarLayout(
        hand_qpos=np.array([int(j.qposadr[0]) for j in joints]),
        hand_dof=np.array([int(j.dofadr[0]) for j in joints]),
        cup_bodies=np.array([model.body(f"cup{k}").id for k in range(NUM_CUPS)]),
        liquid_geoms=np.array([model.geom(f"liquid{k}").id for k in range(NUM_CUPS)]),
        puddle_geom=model.geom("puddle").id,
    )


def show_levels(model, layout: BarLayout, levels: np.ndarray, capacity: float, spilled: float,
                spill_centre: np.ndarray | None) -> None:
    """Visual only: the liquid columns' heights from the levels, and a puddle where liquid was spilled."""
    height = np.maximum(levels / capacity * (RIM_Z - GLASS_FLOOR), 2e-4)
    model.geom_size[layout.liquid_geoms, 1] = height / 2.0
    model.geom_pos[layout.liquid_geoms, 2] = GLASS_FLOOR + height / 2.0
    model.geom_rgba[layout.liquid_geoms, 3] = np.where(levels > 0.0, 0.95, 0.0)
    if spilled > 0.0:  # the puddle grows over the episode (``apply_scenario`` dries the table)
        g = layout.puddle_geom
        model.geom_pos[g, :2] = spill_centre
        model.geom_size[g, 0] = max(model.geom_size[g, 0], 0.05 * np.sqrt(spilled))
