"""The ideal search where a task's geometry gives one: the reference curves of ``success_by_attempt.png``.

button_pressing: the button centre is uniform in the search square and a press finds it within the
effective press radius (``ccdp.tasks.button_pressing``: ``AREA_LOW``, ``AREA_HIGH``,
``EFFECTIVE_PRESS_RADIUS``). :func:`ideal_curves` returns, for k = 1 … budget presses,

- ``ideal search``: the share of the square covered by the first k presses of a near-optimal covering
  pattern of ``budget`` presses (Lloyd + minimax, greedily ordered; ``benchmarks/ideal_button_search.py``)
  — what a searcher that never repeats itself and knows only the prior can reach;
- ``random search``: E_b[1 − (1 − A(b))^k], A(b) the share of the square a press finds b from
  (uniform presses that ignore their failures: DP's expected curve).

Other tasks: no curve (an empty dict). The computation is the benchmark's, imported from the source tree
(``benchmarks/`` is not installed with the package: without it there is no curve and a note says so).
"""

from __future__ import annotations

import functools
import importlib.util
from pathlib import Path

BENCHMARK = Path(__file__).resolve().parents[1] / "benchmarks" / "ideal_button_search.py"


@functools.lru_cache(maxsize=1)
def _benchmark():
    if not BENCHMARK.is_file():
        print(f"{BENCHMARK}: not found (an installed package without the source tree): no ideal-search curve")
        return None
    spec = importlib.util.spec_from_file_location("ccdp_ideal_button_search", BENCHMARK)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@functools.lru_cache(maxsize=8)
def button_pressing_curves(budget: int, samples: int = 120, restarts: int = 2, iterations: int = 60,
                           minimax: int = 20, seed: int = 0) -> dict[str, tuple[float, ...]]:
    import numpy as np

    from ccdp.tasks.button_pressing import AREA_HIGH, AREA_LOW, EFFECTIVE_PRESS_RADIUS

    bench = _benchmark()
    if bench is None:
        return {}
    low, high, radius = np.asarray(AREA_LOW, float), np.asarray(AREA_HIGH, float), float(EFFECTIVE_PRESS_RADIUS)
    rng = np.random.default_rng(seed)
    points = bench.grid_points(low, high, samples)
    best = None
    for _ in range(restarts):
        centroidal = bench.lloyd(points, budget, iterations, rng)
        for centres in (centroidal, bench.minimax_refine(points, centroidal, minimax)):
            covers = bench.cover_matrix(points, centres, radius)
            ordered = covers[:, bench.greedy_order(covers)]
            curve = tuple(float(x) for x in np.logical_or.accumulate(ordered, axis=1).mean(axis=0))
            if best is None or (curve[-1], sum(curve)) > (best[-1], sum(best)):
                best = curve
    area = float(np.prod(high - low))
    hit = bench.disc_square_area(bench.grid_points(low, high, 200), radius, low, high) / area
    random = tuple(float(np.mean(1.0 - (1.0 - hit) ** k)) for k in range(1, budget + 1))
    return {"ideal search": best, "random search": random}


def ideal_curves(task: str, budget: int) -> dict[str, tuple[float, ...]]:
    """Reference cumulative-success curves (k = 1 … budget) of ``task``; empty where none is known."""
    if task == "button_pressing":
        return button_pressing_curves(int(budget))
    return {}
