"""``ccdp reproduce``: the paper's experiments — every task × method, a table beside the paper, figures.

For every task and method it runs ``recipes/<task>/<method>.yaml`` end to end
(demos, training, a seeded evaluation) into ``OUT/<task>/<method>/`` and
collects the results JSON files into ``OUT/results.csv``, ``OUT/results.md``
(measured beside the paper's numbers) and the figures
``OUT/success_rate.png`` / ``OUT/implicit_objective.png``.
"""

from __future__ import annotations

import csv
import json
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
              progress: bool = True, overwrite: bool = False) -> list[dict]:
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
    recipes_of = {key: load_recipe(path, overrides=[f"seed={seed}"], quick=quick) for key, path in paths.items()}
    if not overwrite:
        for t, m in paths:
            check_fresh(out / t / m)
    results = []
    for (t, m), recipe in recipes_of.items():
        result = run_recipe(recipe, out / t / m, seed=seed, progress=progress, overwrite=overwrite)
        results.append(result)
        print(summary_line(result), flush=True)
    write_tables(results, out)
    write_figures(results, out)
    return results


def write_tables(results: list[dict], out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    fields = ["task", "method", "episodes", "seed", "success_rate", "paper_success", "implicit_objective_rate",
              "paper_implicit", "mean_attempts", "repeat_failure_rate"]
    with (out / "results.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        for r in results:
            writer.writerow({**{k: r.get(k) for k in fields},
                             "paper_success": _paper(PAPER_SUCCESS, r), "paper_implicit": _paper(PAPER_IMPLICIT, r)})
    lines = ["| task | method | success (ours) | success (paper) | implicit (ours) | implicit (paper) "
             "| mean attempts | repeat-failure rate |", "|---|---|---|---|---|---|---|---|"]
    pct = lambda v: "—" if v is None else f"{100 * v:.0f}"  # noqa: E731
    for r in results:
        paper_s, paper_i = _paper(PAPER_SUCCESS, r), _paper(PAPER_IMPLICIT, r)
        lines.append(f"| {r['task']} | {METHOD_LABELS.get(r['method'], r['method'])} | {pct(r['success_rate'])} | "
                     f"{'—' if paper_s is None else paper_s} | {pct(r['implicit_objective_rate'])} | "
                     f"{'—' if paper_i is None else paper_i} | {r['mean_attempts']:.2f} | "
                     f"{r['repeat_failure_rate']:.2f} |")
    episodes = sorted({r["episodes"] for r in results})
    lines.append("")
    lines.append(f"Success and implicit objective in %, {'/'.join(map(str, episodes))} seeded episodes per row.")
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
            ours = [100 * next((r[metric] for r in rows if r["task"] == t and r["method"] == m), float("nan"))
                    for t in tasks]
            ax.bar(xs, ours, width * 0.9, label=f"{METHOD_LABELS[m]} (ours)", color=f"C{j}")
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


def cli_reproduce(args) -> int:
    reproduce(args.out, tasks=args.tasks or None, methods=args.methods or None, quick=args.quick, seed=args.seed,
              recipes=args.recipes, overwrite=args.overwrite)
    print(f"-> {Path(args.out) / 'results.md'}")
    return 0


def load_results(out: str | Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted(Path(out).glob("*/*/results.json"))]
