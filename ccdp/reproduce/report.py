"""The report of a reproduction, from its results JSON files (and, for the evaluation's wall seconds, its
``timings.json``): ``results.csv``, ``results.md`` and figures.

``write_report(results, OUT)`` (``results``: the results dicts of the runs, e.g. :func:`load_results`)
writes, atomically (a temporary file, then a rename):

- ``results.csv``: one row per run (task, method, training seed);
- ``results.md``: per task × method the mean ± std over training seeds and the Wilson 95 % interval of
  all the row's test episodes pooled, beside the paper's numbers (Fig. 5), and what the evaluation cost:
  composed-ε̂ evaluations per attempt (from the rollout) and the evaluation stage's wall seconds (from
  ``OUT/timings.json``, where the reproduction timed it);
- ``success_rate.png`` / ``implicit_objective.png``: the paper's Fig. 4 layout — grouped bars per task,
  every method (DP, the compute-matched rows, DP*, CCDP), the paper's bar (hatched, light) beside ours
  (solid); the error bar of a success bar is the Wilson interval of the pooled episodes, that of an
  implicit-objective bar the run's own Wilson interval (one training seed) or ± std over the seeds (the JSON has the rate and its interval per run,
  not the counts to pool);
- ``success_by_attempt.png``: per task a panel, the cumulative success after k attempts of every method,
  pooled over the runs' episodes (from each run's per-episode ``attempts`` and ``successes``), with the
  ideal search where the task's geometry gives one (button_pressing: :mod:`ccdp.evaluate.ideal_search`).

``ccdp reproduce --report-only --out OUT`` redraws all of it from ``OUT/*/*/seed*/results.json``.
"""

from __future__ import annotations

import csv
import io
import statistics
from pathlib import Path

from ccdp.evaluate.metrics import wilson_interval
from ccdp.util.files import atomic_write

#: the methods of a reproduction, in the tables' order: each baseline, then the same at CCDP's candidate count K
#: (K chunks per attempt, the failure filter, the most likely kept: the compute-matched rows), DP with Bidirectional
#: Decoding's selector (K chunks, no failure memory; where chunks overlap), then CCDP
METHODS = ("dp", "dp_candidates", "dp_bid", "dp_star", "dp_star_candidates", "ccdp")
METHOD_LABELS = {"dp": "DP", "dp_candidates": "DP + K", "dp_bid": "DP + BID", "dp_star": "DP*",
                 "dp_star_candidates": "DP* + K",
                 "ccdp": "CCDP", "ccdp_paper": "CCDP (paper)",
                 "ccdp_set": "CCDP-set", "ccdp_energy": "CCDP-energy"}
#: the paper's tasks, in its order (Fig. 4); reach2d is the repository's toy
PAPER_TASKS = ("door_opening", "button_pressing", "object_manipulation", "object_packing", "bartender")
TASK_LABELS = {"door_opening": "DO", "button_pressing": "BP", "object_manipulation": "OM",
               "object_packing": "OP", "bartender": "BT", "reach2d": "reach2d"}

# Headline numbers of the paper (Fig. 5), in %: success and implicit objective.
PAPER_SUCCESS = {
    "door_opening": {"ccdp": 99, "dp": 76, "dp_star": 100},
    "button_pressing": {"ccdp": 96, "dp": 73, "dp_star": 86},
    "object_manipulation": {"ccdp": 70, "dp": 40, "dp_star": 72},
    "object_packing": {"ccdp": 94, "dp": 10, "dp_star": 100},
    "bartender": {"ccdp": 100, "dp": 27, "dp_star": 100},
}
PAPER_IMPLICIT = {
    "object_manipulation": {"ccdp": 66, "dp": 88, "dp_star": 38},
    "object_packing": {"ccdp": 73, "dp": 62, "dp_star": 48},
    "bartender": {"ccdp": 97, "dp": 100, "dp_star": 12},
}


def task_order(task: str) -> tuple:
    return (PAPER_TASKS.index(task), "") if task in PAPER_TASKS else (len(PAPER_TASKS), task)


def method_order(method: str) -> tuple:
    return (METHODS.index(method), "") if method in METHODS else (len(METHODS), method)


def sort_results(results: list[dict]) -> list[dict]:
    """Runs in the paper's task order, then DP, DP*, CCDP, then training seed: one order however they were found."""
    return sorted(results, key=lambda r: (task_order(r["task"]), method_order(r["method"]), r.get("train_seed") or 0))


def load_results(out: str | Path) -> list[dict]:
    """Every run's results JSON under ``OUT/<task>/<method>/seed<k>/``, with its ``train_seed``; a damaged one is
    refused, naming the file (:func:`ccdp.evaluate.results.read_results`)."""
    from ccdp.evaluate.results import ResultsError, read_results

    results = []
    for path in sorted(Path(out).glob("*/*/seed*/results.json")):
        seed = path.parent.name[len("seed"):]
        if not seed.isdigit():
            continue  # not a run folder of a reproduction
        result = read_results(path)
        if result["task"] != path.parents[2].name:
            raise ResultsError(f"{path}: task: {result['task']!r}, but the file lies under {path.parents[2].name}/")
        result["train_seed"] = int(seed)
        results.append(result)
    return sort_results(results)


# ------------------------------------------------------------------ numbers
def pooled_success_by_attempt(runs: list[dict]) -> list[float]:
    """Share of all the runs' episodes solved within k attempts, k = 1 … budget (from the per-episode lists)."""
    budget = max(int(r["max_attempts"]) for r in runs)
    pairs = [(a, s) for r in runs for a, s in zip(r["attempts"], r["successes"])]
    return [sum(1 for a, s in pairs if s and a <= k) / len(pairs) for k in range(1, budget + 1)]


def aggregate(results: list[dict]) -> list[dict]:
    """One row per task × method: mean ± std over training seeds, and pooled Wilson intervals."""
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in sort_results(results):
        groups.setdefault((r["task"], r["method"]), []).append(r)
    rows = []
    for (task, method), runs in groups.items():
        def spread(key):
            values = [r[key] for r in runs if r.get(key) is not None]
            if not values:
                return None, None
            return statistics.fmean(values), (statistics.stdev(values) if len(values) > 1 else 0.0)

        episodes = sum(r["episodes"] for r in runs)
        successes = sum(sum(bool(s) for s in r["successes"]) for r in runs)
        row = {"task": task, "method": method, "train_seeds": [r.get("train_seed") for r in runs],
               "episodes": episodes, "split": runs[0].get("split"), "runs": runs}
        for key in ("success_rate", "implicit_objective_rate", "mean_attempts", "repeat_failure_rate",
                    "denoiser_evaluations_per_attempt", "eval_wall_s"):
            row[key], row[key + "_std"] = spread(key)
        row["success_ci95"] = wilson_interval(successes, episodes)
        row["implicit_objective_ci95"] = runs[0].get("implicit_objective_ci95") if len(runs) == 1 else None
        rows.append(row)
    return rows


def paper_value(table: dict, row: dict):
    return table.get(row["task"], {}).get(row["method"])


# ------------------------------------------------------------------ files
def _write_text(path: Path, text: str) -> None:
    atomic_write(path, lambda tmp: tmp.write_text(text))


CSV_FIELDS = ["task", "method", "train_seed", "split", "episodes", "seed", "success_rate", "paper_success",
              "implicit_objective_rate", "paper_implicit", "mean_attempts", "repeat_failure_rate",
              "denoiser_evaluations_per_attempt", "eval_wall_s"]


def with_eval_times(results: list[dict], timings: dict) -> list[dict]:
    """Each run's results with ``eval_wall_s``: its evaluation stage's wall seconds in ``timings``
    (:func:`ccdp.reproduce.stage_times.read_timings`), None where the reproduction did not time it."""
    def wall(r):
        entry = timings.get(f"{r['task']}/{r['method']}/seed{r.get('train_seed') or 0}", {}).get("eval")
        return entry["wall_s"] if entry else None
    return [{**r, "eval_wall_s": wall(r)} for r in results]


def results_csv(results: list[dict]) -> str:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=CSV_FIELDS, lineterminator="\n")
    writer.writeheader()
    for r in sort_results(results):
        writer.writerow({**{k: r.get(k) for k in CSV_FIELDS},
                         "paper_success": paper_value(PAPER_SUCCESS, r), "paper_implicit": paper_value(PAPER_IMPLICIT, r)})
    return buffer.getvalue()


def _pct(mean, std=None) -> str:
    if mean is None:
        return "—"
    return f"{100 * mean:.0f}" + ("" if not std else f" ± {100 * std:.0f}")


def _plain(mean, std) -> str:
    return f"{mean:.2f}" + ("" if not std else f" ± {std:.2f}")


def _count(value) -> str:
    return "—" if value is None else f"{value:.0f}"


def _interval(ci) -> str:
    return "—" if ci is None else f"{100 * ci[0]:.0f}–{100 * ci[1]:.0f}"


def results_markdown(results: list[dict]) -> str:
    rows = aggregate(results)
    lines = ["| task | method | success (ours) | 95 % CI | success (paper) | implicit (ours) | implicit (paper) "
             "| mean attempts | repeat-failure rate | ε̂ evals / attempt | eval s |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        paper_s, paper_i = paper_value(PAPER_SUCCESS, r), paper_value(PAPER_IMPLICIT, r)
        lines.append(f"| {r['task']} | {METHOD_LABELS.get(r['method'], r['method'])} | "
                     f"{_pct(r['success_rate'], r['success_rate_std'])} | {_interval(r['success_ci95'])} | "
                     f"{'—' if paper_s is None else paper_s} | "
                     f"{_pct(r['implicit_objective_rate'], r['implicit_objective_rate_std'])} | "
                     f"{'—' if paper_i is None else paper_i} | "
                     f"{_plain(r['mean_attempts'], r['mean_attempts_std'])} | "
                     f"{r['repeat_failure_rate']:.2f} | {_count(r['denoiser_evaluations_per_attempt'])} | "
                     f"{_count(r['eval_wall_s'])} |")
    seeds = sorted({len(r["train_seeds"]) for r in rows})
    per_run = sorted({r["episodes"] for r in results})
    split = results[0].get("split", "test") if results else "test"
    lines += ["", f"Success and implicit objective in %: mean ± std over {'/'.join(map(str, seeds))} training "
              f"seed(s), {'/'.join(map(str, per_run))} {split}-split episodes per run; the 95 % CI is the "
              "Wilson interval of all the row's episodes pooled. Paper: Fig. 5 of the CCDP paper. Cost: composed-ε̂ "
              "evaluations per attempt (each evaluates every expert of the method's graph; the candidates' ranking "
              "included) and the evaluation's wall seconds (mean over seeds; with --jobs > 1 tasks run side by side). "
              "+ K: the baseline with CCDP's candidate chunks (K per attempt, the failure filter, the most likely "
              "kept); a task whose CCDP draws one chunk at this size has no such row."]
    return "\n".join(lines) + "\n"


#: the files write_report writes into OUT
REPORT_OUTPUTS = ("results.csv", "results.md", "success_rate.png", "implicit_objective.png", "success_by_attempt.png")


def write_report(results: list[dict], out: str | Path, *, echo: bool = True) -> None:
    """results.csv, results.md and the figures (when matplotlib is installed) into ``out``."""
    from ccdp.reproduce.stage_times import read_timings

    out = Path(out)
    results = sort_results(with_eval_times(results, read_timings(out / "timings.json")))
    _write_text(out / "results.csv", results_csv(results))
    markdown = results_markdown(results)
    _write_text(out / "results.md", markdown)
    if echo:
        print(markdown)
    write_figures(results, out)


# ------------------------------------------------------------------ figures
def _pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # the [viz] extra is optional
        print("matplotlib is not installed: no figures (pip install -e '.[viz]')")
        return None
    return plt


def _save(fig, path: Path) -> None:
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=130, format="png", metadata={"Software": None}))


def write_figures(results: list[dict], out: Path) -> None:
    plt = _pyplot()
    if plt is None or not results:
        return
    rows = aggregate(results)
    for metric, paper, name in (("success_rate", PAPER_SUCCESS, "success_rate.png"),
                                ("implicit_objective_rate", PAPER_IMPLICIT, "implicit_objective.png")):
        fig = bar_figure(plt, [r for r in rows if r.get(metric) is not None], metric, paper)
        if fig is not None:
            _save(fig, out / name)
            plt.close(fig)
    fig = attempts_figure(plt, rows)
    _save(fig, out / "success_by_attempt.png")
    plt.close(fig)


def _error(row: dict, metric: str) -> tuple[float, float]:
    """(below, above) in %: the pooled Wilson interval, else the run's own interval, else ± std."""
    ci = row.get("success_ci95") if metric == "success_rate" else row.get("implicit_objective_ci95")
    value = 100 * row[metric]
    if ci is not None:
        return max(0.0, value - 100 * ci[0]), max(0.0, 100 * ci[1] - value)
    std = 100 * (row.get(metric + "_std") or 0.0)
    return std, std


def method_colour(method: str) -> str:
    return f"C{method_order(method)[0] if method in METHODS else len(METHODS)}"


def bar_figure(plt, rows: list[dict], metric: str, paper: dict):
    """Fig. 4 layout: per task a group, per method a pair of bars (paper hatched and light, ours solid)."""
    from matplotlib.patches import Patch

    if not rows:
        return None
    tasks = sorted({r["task"] for r in rows}, key=task_order)
    methods = sorted({r["method"] for r in rows}, key=method_order)
    fig, ax = plt.subplots(figsize=(2.0 + 1.9 * len(tasks), 3.4))
    pair = 0.84 / len(methods)
    width = pair / 2
    handles = []
    for j, method in enumerate(methods):
        colour = method_colour(method)
        centres = [i + (j - (len(methods) - 1) / 2) * pair for i in range(len(tasks))]
        mine = [next((r for r in rows if r["task"] == t and r["method"] == method), None) for t in tasks]
        theirs = [(c - width / 2, paper.get(t, {}).get(method)) for c, t in zip(centres, tasks)]
        theirs = [(x, v) for x, v in theirs if v is not None]
        if theirs:
            ax.bar([x for x, _ in theirs], [v for _, v in theirs], width * 0.95, color=colour, alpha=0.3,
                   hatch="///", edgecolor=colour, linewidth=0.5)
        ours = [(c + width / 2, r) for c, r in zip(centres, mine) if r is not None]
        below, above = zip(*[_error(r, metric) for _, r in ours])
        ax.bar([x for x, _ in ours], [100 * r[metric] for _, r in ours], width * 0.95, color=colour,
               yerr=[list(below), list(above)], capsize=2, error_kw={"elinewidth": 0.8})
        handles.append(Patch(color=colour, label=METHOD_LABELS.get(method, method)))
    handles.append(Patch(facecolor="0.85", edgecolor="0.4", hatch="///", label="paper (left bar)"))
    ax.set_xticks(range(len(tasks)), [TASK_LABELS.get(t, t) for t in tasks])
    ax.set_ylim(0, 105)
    what = "success rate" if metric == "success_rate" else "implicit objective"
    ax.set_ylabel(f"{what} (%)")
    bars = "Wilson 95 % interval of the pooled test episodes" if metric == "success_rate" else \
        "Wilson 95 % interval (one seed) or ± std over seeds"
    ax.set_title(f"{what}: ours (solid, {bars}) beside the paper's", fontsize=7)
    ax.legend(handles=handles, fontsize=7, ncol=len(handles), loc="upper center", bbox_to_anchor=(0.5, -0.1),
              frameon=False)
    ax.set_axisbelow(True)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return fig


PANELS_PER_ROW = 3


def attempts_figure(plt, rows: list[dict]):
    """Per task a panel: cumulative success by attempt of every method, and the ideal search where known."""
    from matplotlib.ticker import MaxNLocator

    from ccdp.evaluate.ideal_search import ideal_curves

    tasks = sorted({r["task"] for r in rows}, key=task_order)
    columns = min(len(tasks), PANELS_PER_ROW)
    lines = -(-len(tasks) // columns)
    fig, axes = plt.subplots(lines, columns, figsize=(0.6 + 3.1 * columns, 0.3 + 2.7 * lines), squeeze=False)
    for ax in axes.flat[len(tasks):]:
        ax.set_visible(False)
    for ax, task in zip(axes.flat, tasks):
        budget = 1
        for row in sorted((r for r in rows if r["task"] == task), key=lambda r: method_order(r["method"])):
            curve = pooled_success_by_attempt(row["runs"])
            budget = max(budget, len(curve))
            ax.plot(range(1, len(curve) + 1), [100 * v for v in curve], marker=".", markersize=4,
                    color=method_colour(row["method"]),
                    label=f"{METHOD_LABELS.get(row['method'], row['method'])} ({row['episodes']} ep.)")
        for name, curve in ideal_curves(task, budget).items():
            ax.plot(range(1, len(curve) + 1), [100 * v for v in curve], color="k",
                    linestyle="--" if name.startswith("ideal") else ":", linewidth=1, label=name)
        ax.set_title(TASK_LABELS.get(task, task), fontsize=9)
        ax.set_xlabel("attempt")
        ax.set_xlim(0.5, budget + 0.5)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_ylim(0, 102)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6, loc="lower right")
    for ax in axes[:, 0]:
        ax.set_ylabel("cumulative success (%)")
    fig.tight_layout()
    return fig
