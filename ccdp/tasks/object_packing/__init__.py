"""object_packing (OP): pack twelve cubes into three baskets of capacity 4 (paper §V-D).

Twelve 5 cm cubes wait at random spots on a table; three open baskets stand at increasing
distances from the robot's base (:mod:`.geometry`). The task is solved when every basket holds four
cubes (all twelve packed). Hidden: how full each basket is (the observation shows neither the fill
levels nor how many cubes were packed so far).

Action a_t: an L = 8 waypoint place trajectory [L, 3] of targets (x, y, z) for the carried cube's
centre, in world metres (H = 0, L = p = 8, paper Table I). One env step is one attempt: one
placement, executed physically (:mod:`.scene`: a guarded kinematic carry, a dynamic release and
settling; placing into a full basket fails because a fifth cube has no room below the rim).

After a successful placement the next cube is grasped at its spot (sub-goal reached). After a
failure the cube is taken back to its spot (kinematic) and the episode continues with the same
cube as a new attempt; the robot's observation is then exactly the one of the failed attempt.

Observation x_t [6]: the gripper's position and the current cube's position (equal at decision
time, both at the cube's spot). The spots are uniform in the waiting area with a minimum spacing
and the cubes are taken in a random order (the spots are exchangeable), so the observation carries
no information on how many cubes were packed or on which baskets are full: with H = 0 a policy
cannot infer the fills, only a failure memory (which lasts the whole episode, across its twelve
sub-goals) can tell it a basket is full.

Final state (key-feature source) [2]: where the cube came to rest, (x, y) after settling (for a
failure into a full basket: the basket's centre, the cube lying on its stack above the rim). The
height is left out on purpose: inside a basket it says how full the basket was, not where the cube
went, and after min-max normalization over the demonstrations (whose cubes sit at one to four
layers) it dominated the key-feature distance. With z = (x, y, z) and δ_z = 0.3, measured by
``benchmarks/studies/object_packing_diagnosis.py`` on the previous session's CCDP run: no demonstrated
placement into basket b lay within δ_z of a failure into full basket b (the hole covered 0 % of the
basket), and 25-68 % of the pairs of placements into the *same* basket were farther apart than δ_z,
so the recovery synthesis kept them as "recoveries" and the recovery expert learned to go back into
the failed basket. With (x, y) a hole covers its basket and no same-basket pair is "far".

Predicted final state (``predict_final_state(chunks)``, a model of the task): the chunk's release
point, its last waypoint's (x, y); it lets ``candidates: {reject: true}`` drop a chunk headed for a
basket that already failed (measured against the physics in the tests).

Outcome per attempt: a packed cube is a sub-goal (``subgoal_reached=True, attempt_over=True``;
``success`` only when all cubes are packed, which ends the episode); a failed placement has
``success=False`` (a failure, recorded by the failure memory). ``num_subgoals`` = 12.

Implicit objective (``implicit_scope = "attempt"``): a packed cube respects it when it went into the
nearest basket that was not full before the placement (``implicit_ok=True/False``); failed
placements do not count (``implicit_ok=None``).

Demonstrations (:mod:`.demonstrator`): a privileged demonstrator picks a non-full basket ∝ (0.6,
0.3, 0.1), nearest first. In a 12-cube episode every demonstration ends 4/4/4, so over such
episodes each basket is chosen exactly one third of the time: an uninformed policy would learn no
preference. The demonstrations are therefore recorded with four cubes per episode (``demo_args =
{"objects": 4}``): no basket is ever full before the last placement, so the recorded basket
frequencies are exactly the demonstrator's weights (the paper: "the demonstrations implicitly encode
basket preferences (the closer, the more preferred) through the frequency of occurrence").
"""

from ccdp.tasks.object_packing.demonstrator import (CARRY_Z, DEMO_JITTER, DEMO_PATH, DEMO_RELEASE,  # noqa: F401
                                                    DEMO_WEIGHTS, choose_basket, ignoring_failures_success,
                                                    place_trajectory)
from ccdp.tasks.object_packing.env import ObjectPacking  # noqa: F401  (registers the task)
from ccdp.tasks.object_packing.geometry import (ACTION_HIGH, ACTION_LOW, AREA_HIGH, AREA_LOW,  # noqa: F401
                                                BASKET_DISTANCES, BASKETS, CAPACITY, FLOOR_Z, INTERIOR_HALF,
                                                MIN_SPACING, NUM_BASKETS, NUM_OBJECTS, OBJECT_HALF, OBJECT_NAMES,
                                                PARKED_XY, RIM_Z, ROBOT_BASE, nearest_free, over_shaft,
                                                predicted_rest)
from ccdp.tasks.object_packing.scene import (GUARD_DEPTH, GUARD_STEP, MAX_SETTLE_STEPS, Placement,  # noqa: F401
                                             packing_layout)

# the task argument's range (configure checks it too, when the env is built; recipe validation checks it first)
ObjectPacking.task_options = {"objects": (int, 1, NUM_OBJECTS)}
