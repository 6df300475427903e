"""object_manipulation (OM): move a box of hidden mass from a start pad to a goal pad (paper §V-C).

Two floating pinch grippers (``right_hand``, ``left_hand``: three slide joints
each, position servos limited to 40 N per axis, gravity compensated) stand
over a table. An 8 cm cube rests on the start pad at (-0.12, 0); the goal pad
is at (+0.12, 0). The cube's mass is the hidden parameter, one of three
categories written into the scene's own model copy (``model.body_mass`` and
the cube's inertia m s²/6), each jittered by ±5 %:

========  ======  ==================  =======================================
class     mass    cheapest primitive  why
========  ======  ==================  =======================================
light     0.3 kg  0: one arm          weight 2.9 N < one grip's 8 N
medium    1.0 kg  1: two arms         9.8 N > 8 N, but < two grips' 16 N
heavy     3.0 kg  2: push             29 N > 16 N; a push needs only the
                                      table friction 0.5 · 29 N = 15 N < 40 N
========  ======  ==================  =======================================

The grasp (weld-style). A hand whose grip is commanded (grip > 0.5) and whose
palm is within ``GRASP_REACH`` = 15 mm of the cube (``mj_geomDistance``; the
drawn fingers reach 3 cm below the palm) switches its weld equality on
(``data.eq_active``), anchored at the current relative pose, so nothing snaps;
the hand's servo re-anchors at the hand's pose (its targets for the rest of
the attempt shift by that offset: a grasp starts unloaded, whatever the
servo's lag), and while it holds, the palm does not collide (the fingers
carry the cube; a palm contact fighting the weld would load the grip with
an internal force). Without these three rules one arm lifted the light cube
in only 55 % of its jittered plans with σ = 5 mm of position noise (the
press of a close waypoint 1 cm below the grasp pose, or the contact-weld
fight, tripped the limit); with them 100 %
(``benchmarks/studies/object_manipulation_diagnosis.py``). A pinch grip holds by friction, so it carries
a bounded load: at every control tick the task reads the welds' constraint
forces (``data.efc_force``: the active welds' rows lead the constraint
arrays, six each, the first three their force in the world frame; a test
checks the layout and that two still hands carry the cube's weight), sums them over the hands
that hold (internal squeeze between two hands cancels in the sum: ideal load
sharing) and low-pass filters the magnitude (τ = ``LOAD_TAU``) of its part that
lifts or drags the cube (pressing the cube down onto the table rests on the
palm, not on the fingers' friction: the downward part does not count). When that load
exceeds ``GRIP_LIMIT`` = 8 N per holding hand, the grip slips: every weld
switches off and a hand cannot grasp again until its grip is released. So the
limits, read from the simulation, decide:

- one arm lifts the light cube (load ≈ 2.9 N plus inertia); on the medium one
  the load passes 8 N while the cube still rests on the table: the grip
  slips and the cube does not lift ("not_lifted");
- two arms lift light and medium cubes (≤ 4.9 N per hand); on the heavy cube
  the load passes 16 N first: "not_lifted";
- pushing (no grip: the palm's face against the cube's -x face, 5 cm above
  the table) moves all three; the servo's 40 N exceeds the heavy cube's
  sliding friction (μ = 0.5: 15 N) with room to spare.

Action a_t: a waypoint of both hands [8] = (right x, y, z, grip, left x, y, z,
grip), positions in metres in the world frame (the palm centre; the table top
is z = 0), grip in [0, 1] (closed above 0.5). Bounds: x, y in ±0.35, z in
[0.02, 0.35]. Horizon: H = 2, L = 8; the env's default p = 4 is Table I's,
the recipes execute p = 8 (docs/results/history.md says why: measured). One attempt is
``ATTEMPT_WAYPOINTS`` = 8 executed waypoints, so with p = 4 it spans
``chunks_per_attempt`` = 2 env steps: ``outcome`` reports ``attempt_over``
only at the end of the second chunk (or at once on success), and
``implicit_ok`` / ``primitive`` are None mid-attempt; with p = 8 an attempt
is one chunk. The observation carries the attempt's phase so the policy
knows where it is.

Controller (one waypoint = ``SEGMENT_STEPS`` = 50 physics steps of 8 ms,
0.4 s): the servo targets follow a monotone cubic through the chunk's
waypoints (PCHIP per coordinate: no overshoot, a stop wherever a coordinate
turns or two waypoints coincide, smooth through-motion along a carry or a
push, at rest at the chunk's end), updated every ``CONTROL_EVERY`` = 2 steps,
where the grasp logic (engage, slip, release) runs too. Contact, lifting,
carrying and pushing are dynamic; a waypoint in free space (no hand holds the
cube, the cube is at rest and both palms' paths keep ``FREE_CLEARANCE`` =
1 cm from its bounding box) is kinematic: the hands are placed at its end, as
button_pressing does. The demonstrator's accelerations stay below 0.3 g, so
the load of two hands under the medium cube peaks at ≤ 76 % of their limit
and that of one hand under the light cube at ≤ 61 % (measured over 900
jittered attempts at the ±5 % mass extremes; a test asserts < 80 %). One
attempt simulates at most 350 ``mj_step`` (a pick and place: the pre-grasp
approach is free space; a push 300; a lift that slips 150 to 200, since the
empty hands then move in free space): 2-4 ms of physics and 3-7 ms of CPU
with the Python control loop, measured on this shared 2-core machine. The
integrator is Euler: with implicitfast a pushed heavy cube exploded at this
timestep.

Outcome, read from the physics after each chunk:

- success: the cube rests on the goal pad: centre within ``GOAL_RADIUS`` =
  5 cm of the pad's centre (the pad's radius is 6 cm) (horizontally), at rest height (± 1 cm), held by
  no hand and slower than 5 cm/s;
- otherwise, at the end of the attempt, a failure with a verdict
  (``env.verdicts[i]``): "not_lifted" (a grip slipped before the cube rose
  ``LIFTED`` = 1 cm), "dropped" (a grip slipped after it rose), "missed" (the
  cube moved less than 1 cm) or "short" (it moved but does not rest on the
  goal pad). ``env.reports[i]`` (:class:`AttemptReport`) keeps the last
  attempt's physics: verdict, hands that held, peak grip load and its limit,
  the cube's highest rise.

After a failure the cube is put back on the start pad (as a helper would)
and the hands return to rest, so attempts are independent; the history h^H
restarts at rest too, as at an episode's start (the failed motion did not
lead to this state). Observation x_t
[12]: both palms' positions, the cube's position, whether each hand holds it
(the weld is on: a hand feels that) and the attempt's phase (executed
waypoints / 8); nothing about the mass. Final state [3]: the cube's position
when the attempt ended.

Primitive (key feature z, ``num_primitives`` = 3, and the demonstrator's mode
label, ``num_modes`` = 3): 0 one-arm pick-and-place, 1 bimanual
pick-and-place, 2 push, in cost order. ``classify_primitive(chunk)`` labels
any chunk from its grip commands: a hand grips when it closes at
``GRIPPING_WAYPOINTS`` = 2 waypoints or more (one stray closed waypoint
carries nothing); two hands that grip → 1, one → 0, none → 2; the executed primitive of an attempt is that label of its 8 executed
waypoints, and on the demonstrator's (and perturbed) chunks it agrees with
the physics (how many hands held the cube, or, for the push, that no hand
held it and the cube moved; tests check it).

Implicit objective (``implicit_scope`` = "episode"): respect the cost order,
i.e. never use a costlier primitive than the cheapest feasible one for the
mass (light: one arm; medium: two arms; heavy: push). Per attempt
``implicit_ok`` = (primitive <= cheapest feasible primitive).

Demonstrations (the ``demo`` split): the demonstrator knows the mass and uses
its cheapest feasible primitive, and the demo split draws the mass classes
with probabilities 70 / 20 / 10 %, so the demonstrations use one arm, two
arms and pushing 70 / 20 / 10 % of the time, always succeed at the first
attempt and always respect the order. Its plans (``plan``): pick and place,
by one arm from above or two arms from the sides: pre-grasp (free space),
the grasp pose 2 mm from the cube, close, lift 6 cm | carry half-way, over
the goal, lower to 3 mm above the table, release; push: above and behind the
cube (free space), lowered to 5 cm, five strokes along +x ending where the
cube touches the goal's centre, plus the servo's lag under the cube's
friction (the demonstrator knows the mass) | ..., back off 3 cm. The jitter
(3 mm on every target, ±15 % on the lift height) draws from the scene's own
generator; the plan is drawn at the start of the attempt and continued at the
second chunk, whose last four waypoints repeat the final one.

Calibration (``val`` and ``test`` splits, budget). The test draws light /
medium / heavy with probabilities (0.10, 0.15, 0.75) and the budget is
``default_budget`` = 3 attempts (5 in the first design; see below). A light cube
yields to every primitive, a medium one to two arms or a push (p = 0.3 per
attempt), a heavy one only to a push (p = 0.1). A policy that samples the
primitives 70 / 20 / 10 at every attempt, ignoring its failures (the paper's
DP), succeeds with probability

    0.10 · 1 + 0.15 · (1 - 0.7³) + 0.75 · (1 - 0.9³) = 0.100 + 0.099 + 0.203 = 0.402,

the paper's DP success (40 %). A policy that never repeats a failed
primitive succeeds within 3 attempts always, and trying them in cost order
(one arm, two arms, push) succeeds within 3 and always respects the order,
which is why the budget is 3, the number of primitives: with 5 attempts even
an all-heavy test gives DP 1 - 0.9⁵ = 0.41, and any mixture more, so no mass
distribution would bring DP near 40 %. The same DP respects the order in an
episode with probability 0.10 · 0.7 + 0.15 · (2/3 · (1 - 0.7³) + 0.7³) +
0.75 · 1 = 0.937 (paper: 88 %).
"""

from ccdp.tasks.object_manipulation.demonstrator import (APPROACH, DEMO_JITTER, DEMO_LIFT_SPREAD, GAP, LIFT,  # noqa: F401
                                                         PLACE_HOVER, PUSH_APPROACH, PUSH_BACK, PUSH_OVERSHOOT,
                                                         PUSH_STROKES, PUSH_Z, SIDE_Y, SIDE_Z, TOP_GRASP_Z)
from ccdp.tasks.object_manipulation.env import DEMO_CLASS_PROBS, TEST_CLASS_PROBS, ObjectManipulation  # noqa: F401
from ccdp.tasks.object_manipulation.primitives import (CHEAPEST_FEASIBLE, GRIP_COLUMNS, GRIP_ON,  # noqa: F401
                                                       GRIPPING_WAYPOINTS, MASS_CLASSES, ONE_ARM, PRIMITIVES, PUSH,
                                                       TWO_ARM, classify_primitive, grips)
from ccdp.tasks.object_manipulation.scene import (ACTION_HIGH, ACTION_LOW, ATTEMPT_WAYPOINTS, CONTROL_EVERY,  # noqa: F401
                                                  FREE_CLEARANCE, FRICTION, GOAL, GOAL_RADIUS, GRASP_REACH,
                                                  GRIP_LIMIT, HALF, LEFT_REST, LIFTED, LOAD_TAU, MASS_JITTER, MOVED,
                                                  NOMINAL_MASS, PALM_HALF, POSITION_COLUMNS, REST_SPEED, REST_TOLERANCE,
                                                  REST_Z, RIGHT_REST, SEGMENT_STEPS, SERVO_KP, START, AttemptReport,
                                                  Layout, layout, pchip_targets)
