"""OP's privileged demonstrator and the budget's calibration.

The demonstrator reads the fills from the simulation and picks a basket among the non-full ones
with probabilities proportional to ``DEMO_WEIGHTS`` = (0.6, 0.3, 0.1) (nearest first; no explicit
cost, the preference is only in the frequencies). It carries the cube in one rising straight line to
``CARRY_Z`` over the basket (a jitter of up to ``DEMO_JITTER`` on the target) and lowers it until its
bottom is 1-3 cm above the rim, then lets go. Mode label: the basket index.

Budget (``default_budget`` = 20 attempts: 12 placements + 8 failures). A DP that picks baskets with
the demonstrated frequencies at every attempt, ignoring its failures, packs all twelve within N
attempts iff each basket got at least 4 of its first N picks (picks of a full basket are the
failures): P = P(multinomial(N, DEMO_WEIGHTS) >= 4 in every basket), computed exactly by
:func:`ignoring_failures_success`: 0.108 for N = 20 (0.017 for 14, 0.039 for 16, 0.070 for 18),
against the paper's 10 % for DP; the budget was calibrated so. (A DP trained on 12-cube
demonstrations would pick uniformly, and succeed with 0.82 at N = 20, 0.29 at N = 14: hence the
four-cube demonstrations, see the package docstring.) Never picking a basket again after it
failed (DP*: uniform among the baskets not yet failed; CCDP: the prior with failed baskets
avoided) needs at most two failures, so they succeed with probability 1 at any budget >= 14. A
Monte Carlo of these idealised pickers (w = pick frequencies, ``avoid`` drops the failed baskets)::

    def episode(rng, w, avoid, budget=20):
        fills, failed, implicit = np.zeros(3, int), set(), []
        for _ in range(budget):
            p = np.array(w, float)
            if avoid:
                p[list(failed)] = 0.0
            b = rng.choice(3, p=p / p.sum())
            if fills[b] < CAPACITY:
                implicit.append(b == nearest_free(fills)); fills[b] += 1
            else:
                failed.add(b)
            if fills.sum() == 12:
                return True, implicit
        return False, implicit

gives, over 20000 episodes, success 0.11 / implicit objective 0.68 for DP (``DEMO_WEIGHTS``,
avoid=False), 1.00 / 0.74 for the failure-avoiding prior (an ideal CCDP) and 1.00 / 0.48 for DP*
(uniform, avoid=True); the paper has 10 / 62 %, 94 / 73 % and 100 / 48 %. The same three pickers
driven through this env's physics (160 episodes each, demonstrator-like trajectories, failed
baskets read from the failures' final states) gave 0.10 / 0.68, 1.00 / 0.74 and 1.00 / 0.49.
"""

from __future__ import annotations

import functools
import itertools
import math

import numpy as np

from ccdp.tasks.object_packing.geometry import CAPACITY, NUM_BASKETS, OBJECT_HALF, RIM_Z

DEMO_WEIGHTS = np.array([0.6, 0.3, 0.1])  # basket preferences (nearest first), renormalised over the non-full
CARRY_Z = 0.33  # height of the carried cube's centre in free space (its bottom 8.5 cm above the rims)
DEMO_RELEASE = (RIM_Z + OBJECT_HALF + 0.01, RIM_Z + OBJECT_HALF + 0.03)  # release height of the cube's centre
DEMO_JITTER = 0.006  # m, bound of the uniform (x, y) jitter of the release point
# Path parameter of: the spot, above the basket, the release. Every waypoint lies over the drop point (one
# rising straight carry from the spot to CARRY_Z over the basket, then seven lowering steps), so the basket
# is the whole chunk's signal. Measured on a quick DP (share of 300 val chunks released over no basket,
# benchmarks/studies/object_packing_diagnosis.py): lift, six carry waypoints, lowering (0, 1/8, 7/8, 1) 0.55;
# lift, one carry, six lowering 0.47 (this layout); this path 0.33.
DEMO_PATH = (0.0, 1.0 / 8.0, 1.0)


def choose_basket(fills: np.ndarray, rng: np.random.Generator) -> int:
    """The demonstrator's choice: a non-full basket, with probabilities ∝ DEMO_WEIGHTS."""
    p = DEMO_WEIGHTS * (np.asarray(fills) < CAPACITY)
    if p.sum() == 0:  # every basket full (the episode is over): any basket
        p = DEMO_WEIGHTS
    return int(rng.choice(NUM_BASKETS, p=p / p.sum()))


def place_trajectory(spot: np.ndarray, drop_xy: np.ndarray, release_z: float, predict: int) -> np.ndarray:
    """A place trajectory [predict, 3]: from ``spot`` straight up to CARRY_Z over ``drop_xy``, lower to ``release_z``.

    The waypoints sample the polyline spot -> above the drop point -> release at the path parameters
    (1..predict) / predict against DEMO_PATH. (The carry is guarded: a contact on the way stops it.)
    """
    keypoints = np.array([
        spot,
        [drop_xy[0], drop_xy[1], CARRY_Z],
        [drop_xy[0], drop_xy[1], release_z],
    ], dtype=float)
    t = np.arange(1, predict + 1) / predict
    return np.stack([np.interp(t, DEMO_PATH, keypoints[:, d]) for d in range(3)], axis=1)


@functools.cache
def ignoring_failures_success(weights: tuple[float, ...] = tuple(DEMO_WEIGHTS), budget: int = 20) -> float:
    """P(all 12 packed within ``budget`` attempts) for a policy picking baskets i.i.d. with ``weights``.

    Picks of a full basket are failed attempts, so the episode succeeds iff every basket got at
    least CAPACITY of the first ``budget`` picks: a sum over the multinomial's counts.
    """
    w = np.asarray(weights, dtype=float)
    total = 0.0
    for counts in itertools.product(range(CAPACITY, budget + 1), repeat=NUM_BASKETS - 1):
        last = budget - sum(counts)
        if last < CAPACITY:
            continue
        n = (*counts, last)
        coef = math.factorial(budget) / math.prod(math.factorial(c) for c in n)
        total += coef * float(np.prod(w ** np.array(n)))
    return total
