"""Two results JSONs of the same scenarios, compared episode by episode (the paired difference): ``ccdp compare``.

Mean attempts are noisy per episode (button pressing: a standard deviation of about 9 presses), so the
difference of two methods' means over 100 episodes is inside ± 1.6 presses by chance; evaluated on the same
scenarios, the per-episode difference has a smaller spread. :func:`compare_results` gives each side's success
(Wilson 95 % interval) and mean attempts (± 1.96 standard errors, and the mean over the successful episodes
alone), then the mean paired difference A − B of the attempts and of the successes with their 95 % normal
intervals. A and B may each be several files (e.g. three training seeds), pooled in order: the i-th file of A
is paired with the i-th of B, which must hold the same scenarios (evaluated with the same ``--episodes``,
``--seed`` and ``--split``). :func:`format_comparison` prints it as ``ccdp compare`` does::

    ccdp eval runs/ccdp_run --episodes 1000 --out a.json
    ccdp eval runs/dp_star_run --episodes 1000 --out b.json
    ccdp compare a.json b.json
    ccdp compare RUNS/ccdp/seed0/results.json,RUNS/ccdp/seed1/results.json \\
        RUNS/dp_star/seed0/results.json,RUNS/dp_star/seed1/results.json
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence

from ccdp.errors import CCDPError
from ccdp.evaluate.metrics import wilson_interval
from ccdp.evaluate.results import read_results

Z = 1.959964
PAIRED = ("attempts", "successes")


def mean_and_half_width(values: Sequence[float]) -> tuple[float, float]:
    """The mean and the half width of its 95 % normal interval (1.96 standard errors)."""
    n = len(values)
    mean = sum(values) / n
    var = sum((v - mean) ** 2 for v in values) / max(n - 1, 1)
    return mean, Z * math.sqrt(var / n)


def compare_results(a: Sequence[str | os.PathLike], b: Sequence[str | os.PathLike]) -> dict:
    """The paired comparison of the results files ``a`` (pooled in order) against ``b`` (as many, the i-th of
    ``a`` on the scenarios of the i-th of ``b``); refuses with a :class:`CCDPError` naming the file.

    Returns ``{"A": side, "B": side, "paired": {"attempts": diff, "successes": diff}}``: a side is
    ``{files, task, method, split, episodes, success_rate, success_ci95, mean_attempts, mean_attempts_ci95,
    mean_attempts_half_width, successful_mean_attempts}`` (the last None when no episode succeeded), a
    difference ``{mean, half_width, ci95}`` (A − B, per episode, 95 % normal interval)."""
    names = {"A": [str(p) for p in a], "B": [str(p) for p in b]}
    if not names["A"] or not names["B"]:
        raise CCDPError("compare: give at least one results JSON on each side")
    if len(names["A"]) != len(names["B"]):
        raise CCDPError(f"{','.join(names['B'])}: {len(names['B'])} file(s), A has {len(names['A'])}: "
                        "pair them one to one")
    runs = {}
    for name in (*names["A"], *names["B"]):
        if name not in runs:
            runs[name] = read_results(name)
    for name_a, name_b in zip(names["A"], names["B"]):
        first, second = runs[name_a], runs[name_b]
        if first["scenarios"] != second["scenarios"] or len(first["attempts"]) != len(second["attempts"]):
            raise CCDPError(f"{name_b}: scenarios: not the scenarios of {name_a} (evaluate both with the same "
                            "--episodes, --seed and --split)")
    pooled = {side: {what: [float(v) for n in files for v in runs[n][what]] for what in PAIRED}
              for side, files in names.items()}
    comparison: dict = {}
    for side, files in names.items():
        first, attempts, successes = runs[files[0]], pooled[side]["attempts"], pooled[side]["successes"]
        mean, half = mean_and_half_width(attempts)
        won = [x for x, s in zip(attempts, successes) if s]
        comparison[side] = {
            "files": files, "task": first["task"], "method": first["method"], "split": first["split"],
            "episodes": len(successes),
            "success_rate": sum(successes) / len(successes),
            "success_ci95": wilson_interval(int(sum(successes)), len(successes)),
            "mean_attempts": mean, "mean_attempts_half_width": half, "mean_attempts_ci95": [mean - half, mean + half],
            "successful_mean_attempts": sum(won) / len(won) if won else None,
        }
    comparison["paired"] = {}
    for what in PAIRED:
        mean, half = mean_and_half_width([x - y for x, y in zip(pooled["A"][what], pooled["B"][what])])
        comparison["paired"][what] = {"mean": mean, "half_width": half, "ci95": [mean - half, mean + half]}
    return comparison


def format_comparison(comparison: Mapping) -> str:
    """The lines ``ccdp compare`` prints: one per side, then one per paired difference."""
    lines = []
    for side in ("A", "B"):
        s = comparison[side]
        low, high = s["success_ci95"]
        won = "—" if s["successful_mean_attempts"] is None else f"{s['successful_mean_attempts']:.2f}"
        lines.append(f"{side}: {s['task']} {s['method']!s:8s} success {s['success_rate']:.3f} [{low:.3f}, "
                     f"{high:.3f}]  attempts {s['mean_attempts']:.2f} ± {s['mean_attempts_half_width']:.2f} "
                     f"(successful episodes {won})  ({s['episodes']} {s['split']} episodes, {len(s['files'])} file(s))")
    for what in PAIRED:
        d = comparison["paired"][what]
        lines.append(f"paired A − B, {what}: {d['mean']:+.3f}, 95 % interval [{d['ci95'][0]:+.3f}, {d['ci95'][1]:+.3f}]")
    return "\n".join(lines)
