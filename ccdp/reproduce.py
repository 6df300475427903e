"""``ccdp reproduce``: the paper's experiments — every task × method, a table beside the paper, figures.

For every task, method and training seed it runs ``recipes/<task>/<method>.yaml``
end to end (demos, training with ``train.seed`` = that seed, evaluation on the
``test`` split) into ``OUT/<task>/<method>/seed<k>/`` and collects the results
JSON files into ``OUT/results.csv`` (one row per run), ``OUT/results.md`` (per
task × method: mean ± std over training seeds, and the Wilson 95 % interval of
the pooled test episodes, beside the paper's numbers) and the figures
``OUT/success_rate.png`` / ``OUT/implicit_objective.png``. The top-level ``seed``
chooses the demonstrations and the test scenarios; it is the same for every
training seed, so the spread over seeds is the training's own.
"""

from __future__ import annotations

import csv
import json
import statistics
from pathlib import Path

from ccdp.errors import CCDPError

METHODS = ("dp", "dp_star", "ccdp")
METHOD_LABELS = {"dp": "DP", "dp_star": "DP*", "ccdp": "CCDP"}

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


def default_recipes_dir() -> Path:
    return Path(__file__).resolve().parents[1] / "recipes"


def available_tasks(recipes: Path) -> list[str]:
    return sorted(p.name for p in recipes.iterdir() if p.is_dir() and (p / "ccdp.yaml").exists())


def reproduce(out: str | Path, *, tasks: list[str] | None = None, methods: list[str] | None = None,
              quick: bool = False, seed: int = 0, recipes: str | Path | None = None,
              progress: bool = True, overwrite: bool = False, train_seeds: list[int] | None = None) -> list[dict]:
    from ccdp.evaluation import check_fresh, run_recipe, summary_line
    from ccdp.recipe import load_recipe

    out = Path(out)
    recipes = Path(recipes) if recipes else default_recipes_dir()
    if not recipes.is_dir():
        raise CCDPError(f"{recipes}: no recipes directory; pass --recipes DIR")
    tasks = tasks or available_tasks(recipes)
    methods = methods or list(METHODS)
    for m in methods:
        if m not in METHODS:
            raise CCDPError(f"--methods: unknown method '{m}' (known: {', '.join(METHODS)})")
    paths = {(t, m): recipes / t / f"{m}.yaml" for t in tasks for m in methods}
    for (t, m), path in paths.items():
        if not path.is_file():
            raise CCDPError(f"--tasks/--methods: no recipe {path}")
    train_seeds = [0] if train_seeds is None else list(train_seeds)
    recipes_of = {(t, m, k): load_recipe(path, overrides=[f"seed={seed}", f"train.seed={k}"], quick=quick)
                  for (t, m), path in paths.items() for k in train_seeds}
    if not overwrite:
        for t, m, k in recipes_of:
            check_fresh(run_dir(out, t, m, k))
    results = []
    for (t, m, k), recipe in recipes_of.items():
        result = run_recipe(recipe, run_dir(out, t, m, k), seed=seed, progress=progress, overwrite=overwrite)
        result["train_seed"] = k
        results.append(result)
        print(summary_line(result) + f"  train seed {k}", flush=True)
    write_tables(results, out)
    write_figures(results, out)
    return results


def run_dir(out: Path, task: str, method: str, train_seed: int) -> Path:
    return Path(out) / task / method / f"seed{train_seed}"


def aggregate(results: list[dict]) -> list[dict]:
    """One row per task × method: mean ± std over training seeds, and pooled Wilson intervals."""
    from ccdp.evaluation import wilson_interval

    groups: dict[tuple[str, str], list[dict]] = {}
    for r in results:
        groups.setdefault((r["task"], r["method"]), []).append(r)
    rows = []
    for (task, method), runs in groups.items():
        def spread(key):
            values = [r[key] for r in runs if r.get(key) is not None]
            if not values:
                return None, None
            return statistics.fmean(values), (statistics.stdev(values) if len(values) > 1 else 0.0)

        episodes = sum(r["episodes"] for r in runs)
        successes = sum(round(r["success_rate"] * r["episodes"]) for r in runs)
        row = {"task": task, "method": method, "train_seeds": [r.get("train_seed") for r in runs],
               "episodes": episodes, "split": runs[0].get("split")}
        for key in ("success_rate", "implicit_objective_rate", "mean_attempts", "repeat_failure_rate"):
            row[key], row[key + "_std"] = spread(key)
        row["success_ci95"] = wilson_interval(successes, episodes)
        rows.append(row)
    return rows


def write_tables(results: list[dict], out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    fields = ["task", "method", "train_seed", "split", "episodes", "seed", "success_rate", "paper_success",
              "implicit_objective_rate", "paper_implicit", "mean_attempts", "repeat_failure_rate"]
    with (out / "results.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        for r in results:
            writer.writerow({**{k: r.get(k) for k in fields},
                             "paper_success": _paper(PAPER_SUCCESS, r), "paper_implicit": _paper(PAPER_IMPLICIT, r)})
    lines = ["| task | method | success (ours) | 95 % CI | success (paper) | implicit (ours) | implicit (paper) "
             "| mean attempts | repeat-failure rate |", "|---|---|---|---|---|---|---|---|---|"]

    def pct(mean, std=None):
        if mean is None:
            return "—"
        return f"{100 * mean:.0f}" + ("" if not std else f" ± {100 * std:.0f}")

    rows = aggregate(results)
    for r in rows:
        paper_s, paper_i = _paper(PAPER_SUCCESS, r), _paper(PAPER_IMPLICIT, r)
        lo, hi = r["success_ci95"]
        lines.append(f"| {r['task']} | {METHOD_LABELS.get(r['method'], r['method'])} | "
                     f"{pct(r['success_rate'], r['success_rate_std'])} | {100 * lo:.0f}–{100 * hi:.0f} | "
                     f"{'—' if paper_s is None else paper_s} | "
                     f"{pct(r['implicit_objective_rate'], r['implicit_objective_rate_std'])} | "
                     f"{'—' if paper_i is None else paper_i} | {r['mean_attempts']:.2f} | "
                     f"{r['repeat_failure_rate']:.2f} |")
    seeds = sorted({len(r["train_seeds"]) for r in rows})
    per_run = sorted({r["episodes"] for r in results})
    lines.append("")
    lines.append(f"Success and implicit objective in %: mean ± std over {'/'.join(map(str, seeds))} training "
                 f"seed(s), {'/'.join(map(str, per_run))} {results[0].get('split', 'test')}-split episodes per "
                 "run; the 95 % CI is the Wilson interval of all the row's episodes pooled.")
    (out / "results.md").write_text("\n".join(lines) + "\n")
    print((out / "results.md").read_text())


def _paper(table: dict, r: dict):
    return table.get(r["task"], {}).get(r["method"])


def write_figures(results: list[dict], out: Path) -> None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # the [viz] extra is optional
        print("matplotlib is not installed: no figures (pip install -e '.[viz]')")
        return
    results = aggregate(results)
    for metric, paper, name in (("success_rate", PAPER_SUCCESS, "success_rate.png"),
                                ("implicit_objective_rate", PAPER_IMPLICIT, "implicit_objective.png")):
        rows = [r for r in results if r.get(metric) is not None]
        if not rows:
            continue
        tasks = sorted({r["task"] for r in rows})
        methods = [m for m in METHODS if any(r["method"] == m for r in rows)]
        fig, ax = plt.subplots(figsize=(1.8 + 1.6 * len(tasks), 3.2))
        width = 0.8 / len(methods)
        for j, m in enumerate(methods):
            xs = [i + (j - (len(methods) - 1) / 2) * width for i in range(len(tasks))]
            mine = [next((r for r in rows if r["task"] == t and r["method"] == m), None) for t in tasks]
            ours = [100 * r[metric] if r else float("nan") for r in mine]
            spread = [100 * (r[metric + "_std"] or 0) if r else 0 for r in mine]
            ax.bar(xs, ours, width * 0.9, yerr=spread, capsize=2, label=f"{METHOD_LABELS[m]} (ours)", color=f"C{j}")
            theirs = [paper.get(t, {}).get(m) for t in tasks]
            ax.scatter([x for x, v in zip(xs, theirs) if v is not None], [v for v in theirs if v is not None],
                       marker="_", s=300, color="k", zorder=3, label="paper" if j == 0 else None)
        ax.set_xticks(range(len(tasks)), tasks, rotation=15)
        ax.set_ylim(0, 105)
        ax.set_ylabel(metric.replace("_", " ") + " (%)")
        ax.legend(fontsize=7, ncol=2)
        fig.tight_layout()
        fig.savefig(out / name, dpi=120)
        plt.close(fig)


def load_results(out: str | Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted(Path(out).glob("*/*/seed*/results.json"))]
