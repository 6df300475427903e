"""``ccdp reproduce``: the paper's experiments — every task × method, a table beside the paper, figures.

For every task, method and training seed it runs ``recipes/<task>/<method>.yaml`` end to end (demos,
training with ``train.seed`` = that seed, evaluation on the ``test`` split) into
``OUT/<task>/<method>/seed<k>/`` and writes the report (:mod:`ccdp.report`: ``results.csv``,
``results.md``, ``success_rate.png``, ``implicit_objective.png``, ``success_by_attempt.png``) and, with
``videos=True``, ``OUT/videos/<task>_<method>.mp4`` (the first test episode of the first training seed).
The top-level ``seed`` chooses the demonstrations and the test scenarios; it is the same for every
training seed, so the spread over seeds is the training's own. Default tasks: the paper's five.

Work shared inside a reproduction (results identical to running every recipe alone):

- the demonstrations: recorded once per task and (episodes, seed, horizon), in
  ``OUT/<task>/demos/<episodes>ep-seed<S>-H<h>L<l>p<p>/``, and trained on by every method that asks for them;
- the experts: a network whose training record (:func:`ccdp.training_plan.expert_record`: spec, training
  settings, seeds, schedule, normalizers, demonstrations) and whose dependencies' records equal those of a
  network already trained in this reproduction is not trained again: its checkpoint is copied into the
  run, which ``train_run(resume=True)`` then keeps (:class:`ExpertCache`).

Resuming: the same command continues a reproduction that was killed at any point. A run is finished when
its ``TRAINED`` marker, its ``recipe.yaml`` (the very recipe asked for) and a ``results.json`` of that
recipe's test evaluation are there; a trained run without results is only evaluated; an unfinished
training continues (``train_run(resume=True)``: finished experts kept, an interrupted one from its
in-progress checkpoint). Every file is written atomically, so none is ever read half-written. A run folder
that holds a run of another recipe is refused (nothing on disk is lost) unless ``overwrite``, which
removes the selected runs and their demonstrations first; one whose recipe differs only in how it samples
(:data:`SAMPLING_ONLY_SECTIONS`: ``candidates``, ``graph``) keeps its experts and is evaluated again. ``OUT/timings.json`` keeps each stage's wall
and CPU seconds.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
import time
from pathlib import Path

import yaml

from ccdp.errors import CCDPError
from ccdp.experts.checkpoint import atomic_write, write_json
from ccdp.experts.set_recovery import DEFAULT_SET_HIDDEN
from ccdp.report import METHODS, PAPER_TASKS, sort_results, write_report
from ccdp.stage_times import StageTimes

VIDEOS = "videos"


def default_recipes_dir() -> Path:
    return Path(__file__).resolve().parents[1] / "recipes"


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
    recipe: object  # ccdp.recipe.Recipe
    run: Path

    @property
    def label(self) -> str:
        return f"{self.task}/{self.method}/seed{self.train_seed}"


def run_dir(out: Path, task: str, method: str, train_seed: int) -> Path:
    return Path(out) / task / method / f"seed{train_seed}"


def demos_dir(out: Path, recipe) -> Path:
    """Where a reproduction keeps the demonstrations a recipe asks for (one folder per distinct request)."""
    h = recipe.horizon
    name = f"{int(recipe.demos['episodes'])}ep-seed{recipe.seed}-H{h.history}L{h.predict}p{h.execute}"
    return Path(out) / recipe.task / "demos" / name


def plan_jobs(out: Path, *, tasks, methods, quick: bool, seed: int, recipes: Path, train_seeds) -> list[Job]:
    """Every run, its recipe loaded and validated (before anything is written)."""
    from ccdp.recipe import load_recipe

    for m in methods:  # a method is a recipe file recipes/<task>/<method>.yaml (dp, dp_star, ccdp, ccdp_set, …)
        if not m.replace("_", "").isalnum():
            raise CCDPError(f"--methods: {m!r} is not a recipe name (e.g. {', '.join(METHODS)}, ccdp_paper, ccdp_set)")
    jobs = []
    for t in tasks:
        for m in methods:
            path = recipes / t / f"{m}.yaml"
            if not path.is_file():
                raise CCDPError(f"--tasks/--methods: no recipe {path}")
            for k in train_seeds:
                recipe = load_recipe(path, overrides=[f"seed={seed}", f"train.seed={k}"], quick=quick)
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
    from ccdp.experts.checkpoint import first_difference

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
    try:
        result = json.loads((job.run / "results.json").read_text())
    except (OSError, ValueError):
        return None
    expected = {"task": job.task, "method": job.recipe.method, "split": "test", "seed": seed,
                "episodes": int(job.recipe.eval["episodes"])}
    return result if all(result.get(k) == v for k, v in expected.items()) else None


# ------------------------------------------------------------------ shared experts
class ExpertCache:
    """Content-addressed expert checkpoints of one reproduction: the key of a network is the hash of its
    training record and of the keys of the networks its training depends on (recovery synthesis, residual
    base), so two runs whose network would be trained identically share one training."""

    def __init__(self):
        self.index: dict[str, Path] = {}

    @staticmethod
    def keys(recipe, demos) -> dict[str, str]:
        from ccdp.training_plan import _dependencies, plan_training

        records = plan_training(recipe, Path(os.devnull), demos, resume=False).records  # reads nothing
        keys: dict[str, str] = {}

        def key(name: str) -> str:
            if name not in keys:
                deps = [key(d) for d in sorted(_dependencies(recipe, name))]
                payload = json.dumps({"record": records[name], "depends": deps}, sort_keys=True, default=str)
                keys[name] = hashlib.sha256(payload.encode()).hexdigest()
            return keys[name]

        return {name: key(name) for name in records}

    def register(self, job: Job, keys: dict[str, str]) -> None:
        from ccdp.run import expert_path

        for name, key in keys.items():
            if expert_path(job.run, name).is_file():
                self.index.setdefault(key, expert_path(job.run, name))

    def lend(self, job: Job, keys: dict[str, str]) -> list[str]:
        """Copy every already-trained network the job's recipe would train identically into its run."""
        from ccdp.run import expert_path

        lent = []
        for name, key in keys.items():
            donor, target = self.index.get(key), expert_path(job.run, name)
            if donor is None or target.exists() or donor == target:
                continue
            _copy_atomic(donor, target)
            stats = donor.parent.parent / "recovery" / f"{donor.stem}.json"  # its recovery data's statistics
            if stats.is_file():
                _copy_atomic(stats, job.run / "recovery" / f"{name}.json")
            lent.append(f"'{name}' from {donor.parent.parent.relative_to(donor.parents[4]).as_posix()}")
        return lent


def _copy_atomic(source: Path, target: Path) -> None:
    atomic_write(target, lambda tmp: shutil.copyfile(source, tmp))


# ------------------------------------------------------------------ the stages
def task_demos(out: Path, recipe, times: StageTimes, progress: bool):
    """The demonstrations a recipe asks for: loaded if this reproduction recorded them, else recorded."""
    from ccdp.data import load_demos, record_demos, save_demos

    path = demos_dir(out, recipe)
    label = f"{recipe.task}/demos/{path.name}"
    if (path / "meta.json").is_file():
        times.reused(label, "demos")
        return load_demos(path, horizon=recipe.horizon.as_dict(), task=recipe.task)

    def record():
        h = recipe.horizon
        data, meta = record_demos(recipe.task, int(recipe.demos["episodes"]), recipe.seed, history=h.history,
                                  predict=h.predict, execute=h.execute, progress=progress)
        save_demos(data, meta, path)
        return load_demos(path, horizon=recipe.horizon.as_dict(), task=recipe.task)  # exactly what is on disk
    return times.run(label, "demos", record)


def run_job(job: Job, demos, meta, seed: int, cache: ExpertCache, times: StageTimes, *, progress: bool,
            device, workers: int) -> dict:
    from ccdp.devices import device_kwargs
    from ccdp.evaluation import evaluate
    from ccdp.training import train_run

    keys = cache.keys(job.recipe, demos)
    result = finished_result(job, seed)
    if result is not None:
        times.reused(job.label, "train")
        times.reused(job.label, "eval")
        cache.register(job, keys)
        return result
    if (job.run / "TRAINED").exists() and same_recipe(job):
        times.reused(job.label, "train")
    else:
        def train():
            for lent in cache.lend(job, keys):
                print(f"{job.label}: reusing expert {lent} (the same training record)", flush=True)
            train_run(job.recipe, job.run, demos, resume=True, progress=progress, demos_meta=meta,
                      **device_kwargs(device))
        times.run(job.label, "train", train)
    cache.register(job, keys)

    def evaluation():
        result = evaluate(job.run, int(job.recipe.eval["episodes"]), seed, progress=progress, device=device,
                          workers=workers)
        write_json(result, job.run / "results.json")
        return result
    return times.run(job.label, "eval", evaluation)


def job_video(out: Path, job: Job, seed: int, times: StageTimes) -> None:
    """``OUT/videos/<task>_<method>.mp4``: the first test episode, as the evaluation scored it, with its
    middle frame beside it as ``<task>_<method>.png`` (the README's stills)."""
    from ccdp.video import record_episode

    path = Path(out) / VIDEOS / f"{job.task}_{job.method}.mp4"
    if path.is_file():
        times.reused(job.label, "video")
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    times.run(job.label, "video", lambda: record_episode(job.run, path, split="test", seed=seed, episode=0,
                                                                  still=path.with_suffix(".png")))


# ------------------------------------------------------------------ the whole reproduction
def default_jobs() -> int:
    """Task processes at once by default: one per CPU core this process may use."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def reproduce(out: str | Path, *, tasks: list[str] | None = None, methods: list[str] | None = None,
              quick: bool = False, seed: int = 0, recipes: str | Path | None = None,
              progress: bool = True, overwrite: bool = False, train_seeds: list[int] | None = None,
              device=None, workers: int = 1, videos: bool = False, jobs: int = 1) -> list[dict]:
    """Run (or continue) the reproduction into ``out``; returns the results dicts (each with ``train_seed``).

    ``jobs``: tasks run in that many processes at once (a task's runs stay in one process, in order, so its
    demonstrations and shared experts are made once; no more processes than tasks), each with
    ``torch threads // processes`` threads (at least one). Results equal those of ``jobs=1`` at the same
    threads per process: ``jobs=2`` on two cores equals ``OMP_NUM_THREADS=1`` with ``jobs=1``.
    """
    out = Path(out)
    recipes = Path(recipes) if recipes else default_recipes_dir()
    if not recipes.is_dir():
        raise CCDPError(f"{recipes}: no recipes directory; pass --recipes DIR")
    tasks = tasks or default_tasks(recipes)
    train_seeds = [0] if train_seeds is None else list(dict.fromkeys(train_seeds))
    planned = plan_jobs(out, tasks=tasks, methods=list(methods or METHODS), quick=quick, seed=seed,
                        recipes=recipes, train_seeds=train_seeds)
    if int(workers) < 1:
        raise CCDPError(f"--workers: must be >= 1, got {workers}")
    if int(jobs) < 1:
        raise CCDPError(f"--jobs: must be >= 1, got {jobs}")
    if overwrite:
        for path in {j.run for j in planned} | {demos_dir(out, j.recipe) for j in planned}:
            shutil.rmtree(path, ignore_errors=True)
    else:
        for job in planned:
            check_resumable(job)
    groups = [[j for j in planned if j.task == t] for t in dict.fromkeys(j.task for j in planned)]
    processes = 1 if int(jobs) == 1 else min(int(jobs), len(groups))
    started = time.perf_counter()
    options = {"out": out, "seed": seed, "device": device, "workers": int(workers),
               "video_seed": train_seeds[0] if videos else None}
    try:
        if processes == 1:
            done = [run_task_jobs(planned, progress=progress, **options)]
        else:
            done = _run_in_processes(groups, processes, options)
    except KeyboardInterrupt:
        print(f"interrupted: what is finished is kept in {out}; the same command resumes", flush=True)
        raise
    results = [r for group_results, _ in done for r in group_results]
    write_report(sort_results(results), out)
    times = StageTimes(out)
    times.now = [entry for _, now in done for entry in now]
    print(times.table(time.perf_counter() - started, processes))
    return results


def run_task_jobs(jobs: list[Job], *, out: Path, seed: int, device, workers: int, video_seed: int | None,
                  progress: bool = True) -> tuple[list[dict], list]:
    """Run ``jobs`` in order in this process; returns their results and what this process did (stage, status)."""
    from ccdp.evaluation import summary_line

    times, cache, results = StageTimes(out), ExpertCache(), []
    for job in jobs:
        if not progress:  # no bars (task processes side by side): one line as each run starts
            print(f"{job.label}: started", flush=True)
        demos, meta = task_demos(out, job.recipe, times, progress)
        result = run_job(job, demos, meta, seed, cache, times, progress=progress, device=device, workers=workers)
        results.append({**result, "train_seed": job.train_seed})
        print(summary_line(result) + f"  train seed {job.train_seed}", flush=True)
        if video_seed is not None and job.train_seed == video_seed:
            job_video(out, job, seed, times)
    return results, times.now


def training_work(job: Job) -> float:
    """A rough size of a run's training, to start the largest tasks first: Σ over its networks of optimizer
    steps × batch size × Σ_l hidden_l · hidden_{l+1} (the hidden layers' multiply-adds), plus, for a
    ``set_mlp`` expert, its φ's two set_hidden² layers on the (set_size + 1) / 2 slots a synthesized set fills
    on average (quick BP: 3× its trunk). Evaluation and synthesis are left out, so it only orders tasks whose
    trainings differ a lot."""
    recipe, work = job.recipe, 0.0
    for name, spec in recipe.networks().items():
        train = recipe.train_for(name)
        batch = int(train["batch_size"])
        steps = train["steps"] or int(train["epochs"]) * max(int(recipe.demos["episodes"]) // batch, 1)
        hidden = [int(h) for h in spec.get("hidden", [256])]
        width = sum(a * b for a, b in zip(hidden, hidden[1:])) or hidden[0] ** 2
        if spec.get("type") == "set_mlp":
            filled = (int((spec.get("data") or {}).get("set_size", 1)) + 1) / 2
            width += filled * 2 * int(spec.get("set_hidden", DEFAULT_SET_HIDDEN)) ** 2
        work += float(steps) * batch * width
    return work


def _run_in_processes(groups: list[list[Job]], jobs: int, options: dict) -> list:
    """Each task's runs in a process of a pool of ``jobs`` (spawned: no forked torch or MuJoCo state).

    The tasks are submitted largest training first (:func:`training_work`), so that a long task does not
    start last and run alone; the results keep the tasks' order."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    import torch

    threads = max(1, torch.get_num_threads() // jobs)
    print(f"{len(groups)} tasks in {jobs} processes at once, {threads} torch thread(s) each", flush=True)
    with ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn"),
                             initializer=_task_process, initargs=(threads,)) as pool:
        by_size = sorted(range(len(groups)), key=lambda g: -sum(training_work(j) for j in groups[g]))
        futures = {g: pool.submit(run_task_jobs, groups[g], progress=False, **options) for g in by_size}
        return [futures[g].result() for g in range(len(groups))]


def _task_process(threads: int) -> None:
    import torch

    os.environ["OMP_NUM_THREADS"] = str(threads)  # evaluation worker processes (--workers) inherit it
    torch.set_num_threads(threads)
