"""The jobs of a reproduction: one per task × method × training seed, where each one's run lives, and which
finished runs are kept."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import yaml

from ccdp.errors import CCDPError
from ccdp.reproduce.report import METHODS, PAPER_TASKS


def default_recipes_dir() -> Path:
    return Path(__file__).resolve().parents[2] / "recipes"


def available_tasks(recipes: Path) -> list[str]:
    return sorted(p.name for p in recipes.iterdir() if p.is_dir() and (p / "ccdp.yaml").exists())


def default_tasks(recipes: Path) -> list[str]:
    """The paper's five tasks (those the recipes folder has), else every task it has."""
    return [t for t in PAPER_TASKS if (recipes / t / "ccdp.yaml").exists()] or available_tasks(recipes)


@dataclasses.dataclass
class Job:
    """One run of a reproduction: a task × method × training seed, its resolved recipe and its folder."""

    task: str
    method: str
    train_seed: int
    recipe: object  # ccdp.config.schema.Recipe
    run: Path

    @property
    def label(self) -> str:
        return f"{self.task}/{self.method}/seed{self.train_seed}"


def run_dir(out: Path, task: str, method: str, train_seed: int) -> Path:
    return Path(out) / task / method / f"seed{train_seed}"


#: what a reproduction writes at its top (beside OUT/<task>/): the report, the stage times, the figures
REPORT_FILES = ("results.md", "results.csv", "timings.json", "timings.json.lock")


def is_reproduction(path: Path) -> bool:
    """Whether ``path`` is a reproduction tree ccdp wrote: its report files and figures, ``videos/``, and task
    folders holding ``demos/`` and method folders of ``seed<k>`` runs, nothing else."""
    from ccdp.runs.directory import visible_entries

    path = Path(path)
    if not path.is_dir():
        return False
    found = False
    for name in visible_entries(path):
        entry = path / name
        if name in REPORT_FILES or name.endswith(".png") and entry.is_file() or name == "videos" and entry.is_dir():
            found = True
            continue
        if not entry.is_dir():
            return False
        for method in visible_entries(entry):
            runs = entry / method
            if method == "demos" or runs.is_dir() and all(r.startswith("seed") and r[4:].isdigit()
                                                           for r in visible_entries(runs)):
                continue
            return False
        found = True  # a task folder (a reproduction killed early may hold only its demonstrations)
    return found


def demos_dir(out: Path, recipe) -> Path:
    """Where a reproduction keeps the demonstrations a recipe asks for (one folder per distinct request)."""
    h = recipe.horizon
    name = f"{int(recipe.demos['episodes'])}ep-seed{recipe.seed}-H{h.history}L{h.predict}p{h.execute}"
    return Path(out) / recipe.task / "demos" / name


#: the name ending of a compute-matched baseline: a baseline's recipe with CCDP's candidates section
MATCHED_SUFFIX = "_candidates"


def default_methods(recipes: Path, task: str) -> list[str]:
    """The methods of :data:`METHODS` the task has a recipe for: DP, DP* and CCDP, the compute-matched
    ``dp_candidates`` / ``dp_star_candidates`` where its CCDP draws candidate chunks, and ``dp_bid`` where its
    chunks overlap."""
    return [m for m in METHODS if (recipes / task / f"{m}.yaml").is_file()]


def plan_jobs(out: Path, *, tasks, methods, quick: bool, seed: int, recipes: Path, train_seeds) -> list[Job]:
    """Every run, its recipe loaded and validated (before anything is written). ``methods`` None: each task's
    :func:`default_methods`."""
    from ccdp.config.load import load_recipe

    for m in methods or ():  # a method is a recipe file recipes/<task>/<method>.yaml (dp, dp_star, ccdp, ccdp_set, …)
        if m.startswith("_") or not m.replace("_", "").isalnum():  # _NAME.yaml: a base the methods extend
            raise CCDPError(f"--methods: {m!r} is not a recipe name (e.g. {', '.join(METHODS)}, ccdp_paper, ccdp_set)")
    jobs = []
    for t in tasks:
        for m in methods or default_methods(recipes, t):
            path = recipes / t / f"{m}.yaml"
            if not path.is_file():
                raise CCDPError(f"--tasks/--methods: no recipe {path}")
            for k in train_seeds:
                recipe = load_recipe(path, overrides=[f"seed={seed}", f"train.seed={k}"], quick=quick)
                if methods is None and m.endswith(MATCHED_SUFFIX) and recipe.candidates is None:
                    break  # one chunk per attempt at this size, as CCDP's: the baseline's own row is the matched one
                jobs.append(Job(t, m, k, recipe, run_dir(out, t, m, k)))
    return jobs


# ------------------------------------------------------------------ what is finished
def same_recipe(job: Job) -> bool:
    path = job.run / "recipe.yaml"
    return path.is_file() and path.read_text() == job.recipe.to_yaml()


# Sections that change how a trained run composes and samples, never what it trains (the graph's base fills the
# recovery data's defaults, but into the experts section): a run that differs from the recipe asked for only
# there is resumed (every expert kept, its training record unchanged) and evaluated again.
SAMPLING_ONLY_SECTIONS = ("candidates", "graph")


def _trained_part(cfg: dict) -> dict:
    """A resolved recipe without its sampling-only sections (at the top and in its ``quick`` section)."""
    out = {k: v for k, v in cfg.items() if k not in SAMPLING_ONLY_SECTIONS}
    if isinstance(out.get("quick"), dict):
        out["quick"] = _trained_part(out["quick"])
    if not out.get("quick"):  # none, or nothing but sampling-only sections
        out.pop("quick", None)
    return out


def check_resumable(job: Job) -> None:
    """Refuse a run folder that holds a run of another recipe (resuming would replace it), unless the two differ
    only in :data:`SAMPLING_ONLY_SECTIONS`."""
    from ccdp.util.records import first_difference

    path = job.run / "recipe.yaml"
    if not path.is_file() or same_recipe(job):
        return
    try:
        stored = yaml.safe_load(path.read_text())
    except yaml.YAMLError:
        stored = None
    asked = yaml.safe_load(job.recipe.to_yaml())
    if isinstance(stored, dict) and first_difference(_trained_part(stored), _trained_part(asked)) is None:
        return
    diff = first_difference(stored, asked) if isinstance(stored, dict) else "unreadable"
    raise CCDPError(f"{job.run}: holds a run of another recipe ({diff}); pass --overwrite to redo it, or choose "
                    "another --out")


def finished_result(job: Job, seed: int) -> dict | None:
    """The run's results, if the run is finished: trained from this recipe and evaluated as it asks."""
    if not ((job.run / "TRAINED").exists() and same_recipe(job)):
        return None
    from ccdp.evaluate.results import ResultsError, read_results

    try:
        result = read_results(job.run / "results.json")
    except ResultsError:  # missing or damaged: the run is evaluated again
        return None
    expected = {"task": job.task, "method": job.recipe.method, "split": "test", "seed": seed,
                "episodes": int(job.recipe.eval["episodes"])}
    return result if all(result.get(k) == v for k, v in expected.items()) else None
