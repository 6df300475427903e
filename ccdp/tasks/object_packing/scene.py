"""OP's physics of one placement (MuJoCo, dt = 2 ms), as a mixin of the task env.

- grasp and carry, kinematic: the current cube is held by the gripper (a mocap body drawn around
  it) and follows straight segments through the waypoints in steps of at most ``GUARD_STEP`` =
  2 cm. It is a guarded move: when the cube would penetrate anything (table, a basket, a packed
  cube) deeper than ``GUARD_DEPTH`` = 1 mm, checked by MuJoCo's collision detection, the step is
  bisected down to 2.5 mm, the motion stops at the last free pose and the cube is released there
  (so a trajectory cannot push a cube into a wall or into a stack: lowering it onto a full
  basket's stack lets it go on top);
- release, dynamic: the cube is let go with zero velocity at the last pose and falls under
  gravity; real contacts stack it on the basket floor or on the cubes already there (or it lands
  on the table, or teeters off a rim). The physics runs until the cube's island falls asleep
  (MuJoCo's sleeping islands: every velocity below ``sleep_tolerance`` for 10 steps), at most
  ``MAX_SETTLE_STEPS``;
- the verdict is read from the settled pose: the cube is packed in basket b when its centre lies
  over b's shaft (``|dx|, |dy| < INTERIOR_HALF``) and it fits below the rim (its highest corner
  below ``RIM_Z``). A fourth cube's top settles at 0.21, 1 cm below the rim; a fifth cube has no
  room: it rests on the stack with its top at 0.26, above the rim, so placing into a full basket
  is a failure for its physical reason ("above_rim"). So is a cube that caught on a rim and hangs
  tilted in a basket's mouth (released more than ~1.5 cm off the shaft's axis). A cube that ends
  anywhere else is a failure too ("off_basket").

Fill levels (``fills(i)``) are counted from the simulation the same way (cubes inside each shaft
below its rim), never from bookkeeping. Cubes that are not in play cost no contacts: a cube
waiting on the table is a non-colliding "ghost" held in place by gravity compensation
(body_gravcomp = 1, collisions off in its model copy); the carried cube and the packed ones
collide and fall. Settled stacks fall asleep (contacts inside a sleeping island are skipped), so
a placement costs ~120-180 ``mj_step`` of the awake island only, whatever the fill.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from ccdp.tasks.base import ASSETS, mujoco
from ccdp.tasks.object_packing.geometry import NUM_BASKETS, OBJECT_HALF, OBJECT_NAMES, RIM_Z, over_shaft

ASSET = "object_packing.xml"
GUARD_STEP = 0.02  # m, largest step of the guarded carry between collision checks (a cube is 5 cm wide)
GUARD_BISECTIONS = 3  # refinements of a blocked step (the cube stops within 2.5 mm of the contact)
GUARD_DEPTH = 0.001  # m, penetration that stops the carry (resting on the table is 0)
MAX_SETTLE_STEPS = 300  # physics steps after the release (0.6 s) at most
MIN_SETTLE_STEPS = 20  # before the island may count as settled


@dataclasses.dataclass
class Placement:
    """What one placement did, read from the settled simulation."""

    basket: int  # the basket the cube is packed in, -1 on failure
    verdict: str  # "packed", "above_rim" (on a full basket's stack, or stuck in its mouth) or "off_basket"
    final: np.ndarray  # the cube's centre (x, y, z) after settling
    fills_before: np.ndarray  # cubes per basket before the placement
    released_at: np.ndarray  # where the cube was let go
    guarded: bool  # the carry was stopped by a contact before the last waypoint
    settle_steps: int  # physics steps until the cube's island slept

    @property
    def packed(self) -> bool:
        return self.basket >= 0


@dataclasses.dataclass(frozen=True)
class PackingLayout:
    """Indices read once from the MJCF."""

    geoms: np.ndarray  # the cubes' geom ids
    bodies: np.ndarray  # their body ids
    trees: np.ndarray  # their kinematic trees
    qpos: np.ndarray  # their free joints' qpos addresses
    dofs: np.ndarray  # their dof addresses
    gripper_mocap: int


@functools.cache
def packing_layout() -> PackingLayout:
    model = mujoco.MjModel.from_xml_path(str(ASSETS / ASSET))
    joints = [model.joint(name).id for name in OBJECT_NAMES]
    bodies = np.array([model.body(name).id for name in OBJECT_NAMES])
    return PackingLayout(
        geoms=np.array([model.geom(name).id for name in OBJECT_NAMES]),
        bodies=bodies,
        trees=model.body_treeid[bodies].copy(),
        qpos=model.jnt_qposadr[joints].copy(),
        dofs=model.jnt_dofadr[joints].copy(),
        gripper_mocap=int(model.body_mocapid[model.body("gripper").id]),
    )


class PackingScene:
    """The cubes' physics in scene ``i`` (mixed into the TaskEnv: ``models``, ``datas``, ``layout``, ``num_objects``)."""

    def object_position(self, i: int, k: int) -> np.ndarray:
        a = self.layout.qpos[k]
        return self.datas[i].qpos[a:a + 3].copy()

    def object_top(self, i: int, k: int) -> float:
        """Height of cube k's highest corner in scene i (from its pose: centre z + the box's vertical half-extent)."""
        a = self.layout.qpos[k]
        rotation = np.empty(9)
        mujoco.mju_quat2Mat(rotation, self.datas[i].qpos[a + 3:a + 7])
        return float(self.datas[i].qpos[a + 2] + OBJECT_HALF * np.abs(rotation[6:9]).sum())

    def basket_of(self, i: int, k: int) -> int:
        """The basket that holds cube k of scene i (its centre over the shaft, its top below the rim), else -1."""
        inside = over_shaft(self.object_position(i, k)) & (self.object_top(i, k) < RIM_Z)
        return int(np.flatnonzero(inside)[0]) if inside.any() else -1

    def fills(self, i: int) -> np.ndarray:
        """Cubes per basket in scene ``i``, counted from the simulated poses [NUM_BASKETS]."""
        counts = np.zeros(NUM_BASKETS, dtype=np.int64)
        for k in range(self.num_objects):
            b = self.basket_of(i, k)
            if b >= 0:
                counts[b] += 1
        return counts

    def place(self, i: int, k: int, waypoints: np.ndarray, on_waypoint) -> Placement:
        """Carry cube k along ``waypoints`` [p, 3] (guarded), release it, let it settle, read the verdict.

        ``on_waypoint()`` is called once per waypoint (after the carry to it, or while the hand waits).
        """
        fills_before = self.fills(i)
        position = self.object_position(i, k)
        guarded = False
        for target in waypoints:
            if not guarded:
                # a contact stops the carry: the cube is let go there and the hand waits
                position, guarded = self._guarded_move(i, k, position, np.asarray(target, dtype=float))
                self.frame(i)  # the kinematic carry to this waypoint
            on_waypoint()
        released_at = position.copy()
        steps = self._settle(i, k)
        final = self.object_position(i, k)
        basket = self.basket_of(i, k)
        verdict = "packed" if basket >= 0 else "above_rim" if over_shaft(final).any() else "off_basket"
        return Placement(basket=basket, verdict=verdict, final=final, fills_before=fills_before,
                         released_at=released_at, guarded=guarded, settle_steps=steps)

    def _guarded_move(self, i: int, k: int, start: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, bool]:
        """Move cube k (held level) from ``start`` to ``target`` in steps <= GUARD_STEP; stop before a contact.

        A step that would make the cube penetrate something is bisected GUARD_BISECTIONS times, so the
        cube stops within GUARD_STEP / 2**GUARD_BISECTIONS of the contact. Returns (position, stopped).
        """
        data = self.datas[i]
        gripper = self.layout.gripper_mocap
        steps = max(1, int(np.ceil(np.linalg.norm(target - start) / GUARD_STEP)))
        free = start
        for s in range(1, steps + 1):
            candidate = start + (target - start) * (s / steps)
            if self._penetrates_at(i, k, candidate):
                for _ in range(GUARD_BISECTIONS):
                    middle = 0.5 * (free + candidate)
                    if self._penetrates_at(i, k, middle):
                        candidate = middle
                    else:
                        free = middle
                self._set_pose(i, k, free)
                data.mocap_pos[gripper] = free
                mujoco.mj_kinematics(self.models[i], data)
                return free, True
            free = candidate
            data.mocap_pos[gripper] = free
        return free, False

    def _penetrates_at(self, i: int, k: int, position: np.ndarray) -> bool:
        """Would cube k at ``position`` penetrate anything deeper than GUARD_DEPTH (MuJoCo's collision detection)?"""
        model, data = self.models[i], self.datas[i]
        self._set_pose(i, k, position)
        mujoco.mj_kinematics(model, data)
        mujoco.mj_collision(model, data)
        if data.ncon == 0:
            return False
        contact = data.contact
        mine = np.any(contact.geom == self.layout.geoms[k], axis=1)
        return bool(np.any(contact.dist[mine] < -GUARD_DEPTH))

    def _settle(self, i: int, k: int) -> int:
        """Release cube k and step the physics until its island sleeps (at most MAX_SETTLE_STEPS); return the steps."""
        data = self.datas[i]
        self._set_active(i, k, True, falling=True)
        d = self.layout.dofs[k]
        data.qvel[d:d + 6] = -0.0  # zero velocity; the bytes of -0.0 also wake its island
        tree = self.layout.trees[k]
        for step in range(1, MAX_SETTLE_STEPS + 1):
            self.physics_step(i)
            if step >= MIN_SETTLE_STEPS and data.tree_asleep[tree] >= 0:
                return step
        return MAX_SETTLE_STEPS

    def _set_pose(self, i: int, k: int, position: np.ndarray) -> None:
        """Cube k at ``position``, level, at rest (kinematic)."""
        a, d = self.layout.qpos[k], self.layout.dofs[k]
        data = self.datas[i]
        data.qpos[a:a + 3] = position
        data.qpos[a + 3:a + 7] = (1.0, 0.0, 0.0, 0.0)
        data.qvel[d:d + 6] = 0.0

    def _set_active(self, i: int, k: int, active: bool, falling: bool = False) -> None:
        """Cube k collides when active; it feels gravity only once released (``falling``)."""
        model = self.models[i]
        geom, body = self.layout.geoms[k], self.layout.bodies[k]
        flag = 1 if active else 0
        model.geom_contype[geom] = model.geom_conaffinity[geom] = flag
        model.body_contype[body] = model.body_conaffinity[body] = flag
        model.body_gravcomp[body] = 0.0 if falling else 1.0
