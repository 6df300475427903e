"""The ideal search where a task's geometry gives one: the reference curves of ``success_by_attempt.png``.

button_pressing: the button centre is uniform in the search square and a press finds it within the
effective press radius (``ccdp.tasks.button_pressing``: ``AREA_LOW``, ``AREA_HIGH``,
``EFFECTIVE_PRESS_RADIUS``). :func:`ideal_curves` returns, for k = 1 … budget presses,

- ``ideal search``: the share of the square covered by the first k presses of a near-optimal covering
  pattern of ``budget`` presses (a centroidal Voronoi pattern by Lloyd's k-means, then a minimax refinement of
  its covering radius, the presses ordered greedily: each covers the most area not yet covered) — what a
  searcher that never repeats itself and knows only the prior can reach;
- ``random search``: E_b[1 − (1 − A(b))^k], A(b) the share of the square a press finds b from
  (uniform presses that ignore their failures: DP's expected curve).

Meta-World tasks (``metaworld_*``): :func:`goal_box_curves` over the task's goal range and success radius
(the exact avoidance target and a uniform random searcher). Other tasks: no curve (an empty dict). The geometry (:func:`grid_points`, :func:`disc_square_area`,
:func:`lloyd`, :func:`minimax_refine`, :func:`cover_matrix`, :func:`greedy_order`) is numpy only;
``benchmarks/studies/ideal_button_search.py`` tabulates it at other sizes and budgets.
"""

from __future__ import annotations

import functools

import numpy as np


# ------------------------------------------------------------------ geometry of a square searched by discs
def grid_points(low, high, per_side: int) -> np.ndarray:
    """Cell-centred samples of the square [per_side², 2] (a uniform density)."""
    axes = [lo + (np.arange(per_side) + 0.5) * (hi - lo) / per_side for lo, hi in zip(low, high)]
    gx, gy = np.meshgrid(*axes, indexing="ij")
    return np.c_[gx.ravel(), gy.ravel()]


def disc_square_area(centres: np.ndarray, radius: float, low, high, nodes: int = 400) -> np.ndarray:
    """A(b): area of disc(b, radius) ∩ square for each centre [M, 2] (midpoint rule along x, exact chords in y)."""
    dx = (np.arange(nodes) + 0.5) / nodes * 2.0 - 1.0  # x offsets in units of radius, in (-1, 1)
    x = centres[:, :1] + radius * dx[None]  # [M, nodes]
    half_chord = radius * np.sqrt(1.0 - dx**2)[None]
    y_lo = np.maximum(centres[:, 1:2] - half_chord, low[1])
    y_hi = np.minimum(centres[:, 1:2] + half_chord, high[1])
    inside_x = (x > low[0]) & (x < high[0])
    chord = np.where(inside_x, np.clip(y_hi - y_lo, 0.0, None), 0.0)
    return chord.sum(axis=1) * (2.0 * radius / nodes)


def squared_distances(samples: np.ndarray, centres: np.ndarray) -> np.ndarray:
    return np.sum((samples[:, None, :] - centres[None, :, :]) ** 2, axis=-1)


def lloyd(samples: np.ndarray, n: int, iterations: int, rng: np.random.Generator) -> np.ndarray:
    """k-means (Lloyd) with k-means++ seeding over uniform samples: a centroidal Voronoi pattern of n points."""
    centres = [samples[rng.integers(len(samples))]]
    nearest = np.sum((samples - centres[0]) ** 2, axis=1)
    for _ in range(n - 1):
        centres.append(samples[rng.choice(len(samples), p=nearest / nearest.sum())])
        nearest = np.minimum(nearest, np.sum((samples - centres[-1]) ** 2, axis=1))
    centres = np.array(centres)
    for _ in range(iterations):
        label = np.argmin(squared_distances(samples, centres), axis=1)
        counts = np.bincount(label, minlength=n)
        sums = np.stack([np.bincount(label, weights=samples[:, d], minlength=n) for d in range(2)], axis=1)
        centres = np.where(counts[:, None] > 0, sums / np.maximum(counts, 1)[:, None], centres)
    return centres


def minimax_refine(samples: np.ndarray, centres: np.ndarray, iterations: int, inner: int = 25) -> np.ndarray:
    """Shrink the covering radius: move each press to the minimal enclosing circle of its Voronoi cell.

    The circle's centre is approximated by Badoiu-Clarkson steps c <- c + (farthest - c) / (t + 1).
    Keeps the best pattern seen (smallest largest distance from any sample to its nearest press).
    """
    best, best_radius = centres, np.sqrt(squared_distances(samples, centres).min(axis=1).max())
    for _ in range(iterations):
        label = np.argmin(squared_distances(samples, centres), axis=1)
        moved = centres.copy()
        for j in range(len(centres)):
            cell = samples[label == j]
            if len(cell) == 0:
                continue
            c = moved[j]
            for t in range(inner):
                far = cell[np.argmax(np.sum((cell - c) ** 2, axis=1))]
                c = c + (far - c) / (t + 2)
            moved[j] = c
        centres = moved
        radius = np.sqrt(squared_distances(samples, centres).min(axis=1).max())
        if radius < best_radius:
            best, best_radius = centres, radius
    return best


def cover_matrix(samples: np.ndarray, centres: np.ndarray, radius: float, chunk: int = 256) -> np.ndarray:
    """covers[s, j]: sample s lies within ``radius`` of press j [S, n] (chunked over presses)."""
    return np.concatenate([squared_distances(samples, centres[k:k + chunk]) < radius**2
                           for k in range(0, len(centres), chunk)], axis=1)


def greedy_order(covers: np.ndarray) -> np.ndarray:
    """Indices of the presses (columns of covers [S, n]) in the order that each covers the most new samples."""
    covered = np.zeros(covers.shape[0], dtype=bool)
    order, left = [], list(range(covers.shape[1]))
    for _ in range(covers.shape[1]):
        gains = [(covers[:, j] & ~covered).sum() for j in left]
        j = left.pop(int(np.argmax(gains)))
        order.append(j)
        covered |= covers[:, j]
    return np.array(order)


# ------------------------------------------------------------------ the reference curves
@functools.lru_cache(maxsize=8)
def button_pressing_curves(budget: int, samples: int = 120, restarts: int = 2, iterations: int = 60,
                           minimax: int = 20, seed: int = 0) -> dict[str, tuple[float, ...]]:
    from ccdp.tasks.button_pressing import AREA_HIGH, AREA_LOW, EFFECTIVE_PRESS_RADIUS

    low, high, radius = np.asarray(AREA_LOW, float), np.asarray(AREA_HIGH, float), float(EFFECTIVE_PRESS_RADIUS)
    rng = np.random.default_rng(seed)
    points = grid_points(low, high, samples)
    best = None
    for _ in range(restarts):
        centroidal = lloyd(points, budget, iterations, rng)
        for centres in (centroidal, minimax_refine(points, centroidal, minimax)):
            covers = cover_matrix(points, centres, radius)
            ordered = covers[:, greedy_order(covers)]
            curve = tuple(float(x) for x in np.logical_or.accumulate(ordered, axis=1).mean(axis=0))
            if best is None or (curve[-1], sum(curve)) > (best[-1], sum(best)):
                best = curve
    area = float(np.prod(high - low))
    hit = disc_square_area(grid_points(low, high, 200), radius, low, high) / area
    random = tuple(float(np.mean(1.0 - (1.0 - hit) ** k)) for k in range(1, budget + 1))
    return {"ideal search": best, "random search": random}


@functools.lru_cache(maxsize=16)
def goal_box_curves(low: tuple[float, ...], high: tuple[float, ...], radius: float, budget: int,
                    trials: int = 2000, pool: int = 20000, draws: int = 256, seed: int = 0
                    ) -> dict[str, tuple[float, ...]]:
    """A hidden goal uniform in a box, found by an attempt that ends within ``radius`` of it (Meta-World).

    ``exact avoidance``: the exact avoidance target — each attempt goes to a demonstrated goal drawn uniformly
    (``pool`` goals of the same uniform law), redrawn while it lies within ``radius`` of a failed attempt's end
    (where the hidden goal is known not to be; up to ``draws`` draws, then the first); ``random search``:
    demonstrated goals drawn uniformly, failures ignored (DP's ideal). Monte Carlo over ``trials`` hidden goals.
    """
    rng = np.random.default_rng(seed)
    low_, high_ = np.asarray(low, dtype=float), np.asarray(high, dtype=float)
    goals = rng.uniform(low_, high_, (trials, len(low_)))
    demos = rng.uniform(low_, high_, (pool, len(low_)))
    r2 = float(radius) ** 2
    exact = np.zeros(budget)
    random = np.zeros(budget)
    for goal in goals:
        failed: list[np.ndarray] = []
        for k in range(budget):
            candidates = demos[rng.integers(pool, size=draws)]
            if failed:
                free = (squared_distances(candidates, np.asarray(failed)) > r2).all(axis=1)
                pick = candidates[int(np.argmax(free))] if free.any() else candidates[0]
            else:
                pick = candidates[0]
            if np.sum((pick - goal) ** 2) <= r2:
                exact[k:] += 1
                break
            failed.append(pick)
        hits = np.flatnonzero(np.sum((demos[rng.integers(pool, size=budget)] - goal) ** 2, axis=1) <= r2)
        if hits.size:
            random[hits[0]:] += 1
    return {"exact avoidance": tuple(exact / trials), "random search": tuple(random / trials)}


def ideal_curves(task: str, budget: int) -> dict[str, tuple[float, ...]]:
    """Reference cumulative-success curves (k = 1 … budget) of ``task``; empty where none is known."""
    if task == "button_pressing":
        return button_pressing_curves(int(budget))
    if task.startswith("metaworld_"):
        from ccdp.tasks import task_class

        cls = task_class(task)
        low, high = cls.goal_range()
        dims = list(cls.goal_dims)
        return goal_box_curves(tuple(low[dims]), tuple(high[dims]), float(cls.success_radius), int(budget))
    return {}
