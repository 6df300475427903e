"""bartender (BT): fill every cup on the table, the nearest unfilled one first (paper §V-E).

A robot wrist carries a bottle over a bar table with ``NUM_CUPS`` = 4 cups. Each cup stands within
``SLOT_JITTER`` = 2 cm of one of four slots (a new draw per scenario, observed); which cups are filled is not (that is what the memory is for: here it remembers
the filled cups, ``memory_records = "subgoal"``). The cups are listed in the observation nearest-first (by
distance from the serving position, where the bottle waits and is refilled), so cup index = distance rank =
the demonstrator's mode label (DP*'s regions).

Modules: :mod:`.scene` (the MuJoCo model, geometry, where the cups stand), :mod:`.flow` (the liquid's
geometric flow model and the verdict of a pour), :mod:`.demonstrator` (the scripted pours), :mod:`.env` (the
TorchRL env).

Action: one executed chunk (p = 4) is one pour, 4 waypoints (x, y, tilt) of the hand and the bottle in
metres and radians (``ACTION_LOW`` / ``ACTION_HIGH``). The servos' set point moves to each waypoint along a
smoothstep over ``RAMP_STEPS`` physics steps and holds it for the rest of the waypoint's ``SUBSTEPS`` = 100
(0.4 s): real servo dynamics, so the bottle lags, swings and pours only as far as the tilt joint really
turns. The demonstrator's pour is: carry upright to the pour point, tilt to 2.1 rad, hold, set upright. After
the 4th waypoint the outcome is read and the bottle goes back to the serving position (free space,
kinematic) and is refilled with one dose. The predicted chunk (L = 8) is this pour and the next one.

Outcome of a pour (``env.last_pour[i]``, :class:`~.flow.Pour`): ``"filled"`` (one or more cups reached the
fill level and nothing overflowed: a sub-goal; success when all cups are filled), ``"overflow"`` (a pour into
a filled cup: failure), ``"miss"`` (no cup got filled: landed on the table, or too little went in: failure),
``"dry"`` (nothing came out: no tilt; failure).

Key feature z (``final_state`` [2]): where the pour ended, the volume-weighted landing point of its liquid
(the mouth's (x, y) at its largest tilt when nothing came out). Implicit objective (per episode,
``implicit_scope = "episode"``): every fill chose the nearest unfilled cup; attempts that filled nothing do
not count.

Observation x_t [11]: the hand (x, y, tilt) and the cups' (x, y), nearest-first; no levels, no bottle
content. Every decision is taken with the bottle at the serving position, so x_t is the same at every attempt
of an episode; the history h_t (H = 2: the last pour's hold and upright waypoints and the states they
reached, the bottle still over the cup it poured into) shows where the last pour went, nothing older.

Budget: ``default_budget`` = 6 attempts for 4 cups.

Departures from the first version of this task (measured, ``benchmarks/studies/bartender_diagnosis.py``):

- One executed chunk is one whole pour (it was two chunks of 4 waypoints: carry, then pour). With two
  chunks per attempt the learned policies could not tell from x_t and h_t which half of the pour they were
  in (they tilted while carrying, dry and partial pours: 2 fills in 120 attempts of the learned DP), and
  DP*'s selector drew a new cup for the second half.
- The cups stand at four slots, each within ``SLOT_JITTER`` (they stood anywhere in a 0.4 × 0.5 m area).
  With cups anywhere, the state expert ("one of this scene's four cups", a four-mode density that moves with
  the layout) ignored the layout at our data and step budget: 2.5 / 1.5 / 0.5 / 1.5 % of its samples within
  3 cm of each of a scene's pour points, the rest spread like the prior; the learned DP, whose second pour
  must pick "the cup after the one the history shows" from the layout, filled 4 of 50 second pours. Only
  the region-conditioned DP* (one mode) and the first pour (history at rest: one mode) were precise (1 cm).
- Ideal policies with each method's information (no learning) all succeed: DP reading its history and CCDP
  reading its memory 100 % with implicit 100 %, DP* 100 % with implicit 4 % (1/4!): DP's information is not
  what limits it here, so the paper's DP (27 %) is not an information limit of this env.

CPU: one pour is 400 ``mj_step`` plus the flow's Python during the tilting waypoints, about 3-4 ms.
"""

from ccdp.tasks.bartender.demonstrator import (ATTEMPT_WAYPOINTS, DEMO_JITTER, DEMO_TILT_JITTER, DEMO_TILTS,  # noqa: F401
                                               demo_pour, pour_order, pour_waypoints)
from ccdp.tasks.bartender.env import (ACTION_HIGH, ACTION_LOW, RAMP_STEPS, SUBSTEPS, SWING_MARGIN,  # noqa: F401
                                      Bartender, pour_offset)
from ccdp.tasks.bartender.flow import (CAPACITY, DOSE, FILL_LEVEL, OVERFLOW_TOL, POURED_MIN, Q_MAX,  # noqa: F401
                                       THETA_EMPTY, THETA_FULL, Pour, PourLedger, landing_point, outflow_rate,
                                       pour_angle)
from ccdp.tasks.bartender.scene import (CUP_RADIUS, CUP_SLOTS, GLASS_FLOOR, MIN_CUP_GAP, MIN_RANK_GAP,  # noqa: F401
                                        SLOT_JITTER, MOUTH_Z, NUM_CUPS, OPENING_RADIUS, RIM_Z, SERVE_XY,
                                        bar_layout, sample_cups)
