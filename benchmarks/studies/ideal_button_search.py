"""What button_pressing's search area and press radius allow: random search versus an ideal searcher.

The button centre b is uniform in the search square and a press at a finds it
when ||a - b|| < r (r = EFFECTIVE_PRESS_RADIUS, measured from the physics in
tests/test_task_button_pressing.py). Within a budget of N presses:

(a) uniform random search (DP when it ignores its failures, with demonstrated
    targets spread uniformly over the area): success probability
    - "no edges":  1 - (1 - π r²)^N, the figure that ignores that a button near
      the border has part of its disc outside the square;
    - "exact":     E_b[1 - (1 - A(b))^N], A(b) = area(disc(b, r) ∩ square), by
      quadrature on a grid of b;
    - Monte Carlo episodes, with the mean attempts.
(b) ideal search (knows only that b is uniform, never repeats itself): the
    fraction of the square n presses cover is its success probability. A
    centroidal Voronoi pattern (Lloyd / k-means over dense samples, several
    seeded restarts) gives a near-optimal n-point covering; the presses are
    then ordered greedily (each covers the most area not yet covered), which
    gives the mean attempts. A greedy max-coverage sequence is shown beside it.
(c) the exact avoidance target of CCDP for a given δ_z: uniform targets, each
    rejected while it lies within δ_z of a press already failed (rejection
    sampling from the demonstrations minus the failed holes; uniform again once
    the holes cover everything). δ_z is squared distance in the normalized
    action space [-1, 1]², so the hole radius is sqrt(δ_z)/2 of the side.

Numpy only; the covering geometry is ``ccdp.evaluate.ideal_search``'s (the ideal-search curve of
``ccdp reproduce``'s figure). Run: python benchmarks/studies/ideal_button_search.py [--help]
"""

from __future__ import annotations

import argparse

import numpy as np

from ccdp.evaluate.ideal_search import (cover_matrix, disc_square_area, greedy_order, grid_points, lloyd,
                                        minimax_refine, squared_distances)
from ccdp.tasks.button_pressing import AREA_HIGH, AREA_LOW, EFFECTIVE_PRESS_RADIUS


def random_search(radius, low, high, budget, episodes, rng) -> dict:
    """Uniform random presses: analytic (with and without the square's edges) and Monte Carlo."""
    area = float(np.prod(np.subtract(high, low)))
    p_disc = np.pi * radius**2 / area
    buttons = grid_points(low, high, 200)
    p_hit = disc_square_area(buttons, radius, low, high) / area
    exact = float(np.mean(1.0 - (1.0 - p_hit) ** budget))
    b = rng.uniform(low, high, size=(episodes, 2))
    presses = rng.uniform(low, high, size=(episodes, budget, 2))
    hit = np.sum((presses - b[:, None]) ** 2, axis=-1) < radius**2
    found = hit.any(axis=1)
    first = np.where(found, hit.argmax(axis=1) + 1, budget)
    return {
        "no_edges": 1.0 - (1.0 - p_disc) ** budget,
        "exact": exact,
        "monte_carlo": float(found.mean()),
        "monte_carlo_se": float(found.std() / np.sqrt(episodes)),
        "mean_attempts": float(first.mean()),
        "mean_attempts_success": float(first[found].mean()),
    }


def search_figures(covers: np.ndarray, budget: int) -> dict:
    """Coverage and mean attempts of pressing the columns of covers [S, n] in order (a miss costs the budget)."""
    covered = np.zeros(covers.shape[0], dtype=bool)
    first = np.full(covers.shape[0], budget, dtype=float)
    for k in range(covers.shape[1]):
        new = covers[:, k] & ~covered
        first[new] = k + 1
        covered |= new
    return {
        "coverage": float(covered.mean()),
        "mean_attempts": float(first.mean()),
        "mean_attempts_success": float(first[covered].mean()) if covered.any() else float("nan"),
    }


def ideal_pattern(samples, n, radius, budget, restarts, iterations, minimax, rng) -> dict:
    """The best of ``restarts`` Lloyd + minimax patterns of n presses (most coverage, then fewest mean attempts), greedily ordered."""
    best = None
    for _ in range(restarts):
        centroidal = lloyd(samples, n, iterations, rng)
        for centres in (centroidal, minimax_refine(samples, centroidal, minimax)):
            covers = cover_matrix(samples, centres, radius)
            figures = search_figures(covers[:, greedy_order(covers)], budget)
            figures["covering_radius"] = float(np.sqrt(squared_distances(samples, centres).min(axis=1).max()))
            key = (figures["coverage"], -figures["mean_attempts"])
            if best is None or key > best[0]:
                best = (key, figures)
    return best[1]


def greedy_sequence(samples, candidates, n, radius, budget) -> dict:
    """Each press at the candidate point that covers the most area not yet covered (myopic ideal)."""
    covers = cover_matrix(samples, candidates, radius)
    covered = np.zeros(len(samples), dtype=bool)
    chosen = []
    for _ in range(n):
        j = int(np.argmax((covers & ~covered[:, None]).sum(axis=0)))
        chosen.append(j)
        covered |= covers[:, j]
    return search_figures(covers[:, chosen], budget)


def avoidance_target(radius, low, high, budget, hole, episodes, rng, candidates: int = 512) -> dict:
    """Monte Carlo of (c): success rate and mean attempts with holes of radius ``hole`` around failures."""
    low, high = np.asarray(low), np.asarray(high)
    successes, attempts = 0, 0
    for _ in range(episodes):
        button = rng.uniform(low, high)
        failed = np.empty((0, 2))
        for k in range(1, budget + 1):
            draws = rng.uniform(low, high, size=(candidates, 2))
            if len(failed):
                free = ((draws[:, None, :] - failed[None]) ** 2).sum(-1).min(1) > hole**2
                draws = draws[free] if free.any() else draws
            press = draws[0]
            if ((press - button) ** 2).sum() < radius**2:
                successes, attempts = successes + 1, attempts + k
                break
            failed = np.vstack([failed, press])
        else:
            attempts += budget
    return {"success": successes / episodes, "mean_attempts": attempts / episodes}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--radius", type=float, default=EFFECTIVE_PRESS_RADIUS, help="press radius r (default: the task's)")
    parser.add_argument("--budget", type=int, default=30, help="presses per episode N")
    parser.add_argument("--episodes", type=int, default=100_000, help="Monte Carlo episodes of random search")
    parser.add_argument("--samples", type=int, default=120, help="samples per side of the square for coverage")
    parser.add_argument("--restarts", type=int, default=4, help="seeded Lloyd restarts per pattern size")
    parser.add_argument("--iterations", type=int, default=60, help="Lloyd iterations")
    parser.add_argument("--minimax", type=int, default=20, help="minimax (covering radius) refinement iterations after Lloyd")
    parser.add_argument("--sizes", default="", help="pattern sizes n to tabulate, e.g. 16,20,24,30 (default: a few up to the budget)")
    parser.add_argument("--delta-z", type=float, nargs="+", default=[0.09, 0.16, 0.3],
                        help="δ_z values for (c), squared distance in normalized units")
    parser.add_argument("--avoidance-episodes", type=int, default=3000, help="Monte Carlo episodes of (c)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    rng = np.random.default_rng(args.seed)
    low, high, r, N = AREA_LOW, AREA_HIGH, args.radius, args.budget
    print(f"search area {low} .. {high}, press radius r = {r:.4f}, budget N = {N}")

    rs = random_search(r, low, high, N, args.episodes, rng)
    print("\n(a) uniform random search")
    print(f"  1 - (1 - pi r^2)^N (no edges)      {rs['no_edges']:.3f}")
    print(f"  E_b[1 - (1 - A(b))^N] (exact)       {rs['exact']:.3f}")
    print(f"  Monte Carlo ({args.episodes} episodes)     {rs['monte_carlo']:.3f} ± {rs['monte_carlo_se']:.3f}")
    print(f"  mean attempts (a miss counts N)     {rs['mean_attempts']:.2f}   (successes only: {rs['mean_attempts_success']:.2f})")

    samples = grid_points(low, high, args.samples)
    sizes = [int(s) for s in args.sizes.split(",") if s] or sorted({max(1, N // 2), (2 * N) // 3, (5 * N) // 6, N})
    print("\n(b) ideal search: Lloyd (+ minimax) pattern of n presses, greedy order")
    print(f"  {'n':>3}  {'coverage':>8}  {'cover. radius':>13}  {'mean att.':>9}  {'(succ.)':>8}")
    patterns = {}
    for n in sizes:
        patterns[n] = ideal_pattern(samples, n, r, N, args.restarts, args.iterations, args.minimax, rng)
        f = patterns[n]
        print(f"  {n:>3}  {f['coverage']:>8.4f}  {f['covering_radius']:>13.4f}  {f['mean_attempts']:>9.2f}  {f['mean_attempts_success']:>8.2f}")
    greedy = greedy_sequence(samples, grid_points(low, high, 41), N, r, N)
    print(f"  greedy max-coverage sequence of {N}: coverage {greedy['coverage']:.4f}, "
          f"mean attempts {greedy['mean_attempts']:.2f} (successes {greedy['mean_attempts_success']:.2f})")

    best_coverage = max(f["coverage"] for f in patterns.values())
    full = {n: f for n, f in patterns.items() if f["coverage"] >= best_coverage - 1e-9}
    n_best = min(full, key=lambda n: full[n]["mean_attempts"])
    print(f"\nideal search within {N} presses: coverage (= success rate) {best_coverage:.4f}, "
          f"mean attempts {full[n_best]['mean_attempts']:.2f} (pattern of {n_best} presses)")
    print(f"uniform random search: success {rs['monte_carlo']:.3f}, mean attempts {rs['mean_attempts']:.2f}")

    side = float(np.asarray(high)[0] - np.asarray(low)[0])
    print(f"\n(c) exact avoidance target (uniform targets minus holes around failed presses), "
          f"{args.avoidance_episodes} episodes")
    for delta_z in args.delta_z:
        hole = np.sqrt(delta_z) / 2 * side
        t = avoidance_target(r, low, high, N, hole, args.avoidance_episodes, rng)
        print(f"  delta_z {delta_z:.3f} (hole radius {hole:.3f}): success {t['success']:.3f}, "
              f"mean attempts {t['mean_attempts']:.2f}")


if __name__ == "__main__":
    main()
