"""``ccdp reproduce``: the paper's experiments — every task × method, a table beside the paper, figures.

For every task, method and training seed it runs ``recipes/<task>/<method>.yaml`` end to end (demos,
training with ``train.seed`` = that seed, evaluation on the ``test`` split) into
``OUT/<task>/<method>/seed<k>/`` and writes the report (:mod:`ccdp.reproduce.report`: ``results.csv``,
``results.md``, ``success_rate.png``, ``implicit_objective.png``, ``success_by_attempt.png``) and, with
``videos=True``, ``OUT/videos/<task>_<method>.mp4`` (the first test episode of the first training seed).
The top-level ``seed`` chooses the demonstrations and the test scenarios; it is the same for every
training seed, so the spread over seeds is the training's own. Default tasks: the paper's five.

Work shared inside a reproduction (results identical to running every recipe alone):

- the demonstrations: recorded once per task and (episodes, seed, horizon), in
  ``OUT/<task>/demos/<episodes>ep-seed<S>-H<h>L<l>p<p>/``, and trained on by every method that asks for them;
- the experts: a network whose training record (:func:`ccdp.train.plan.expert_record`: spec, training
  settings, seeds, schedule, normalizers, demonstrations) and whose dependencies' records equal those of a
  network already trained in this reproduction is not trained again: its checkpoint is copied into the
  run, which ``train_run(resume=True)`` then keeps (:class:`ExpertCache`).

Resuming: the same command continues a reproduction that was killed at any point. A run is finished when
its ``TRAINED`` marker, its ``recipe.yaml`` (the very recipe asked for) and a ``results.json`` of that
recipe's test evaluation are there; a trained run without results is only evaluated; an unfinished
training continues (``train_run(resume=True)``: finished experts kept, an interrupted one from its
in-progress checkpoint). Every file is written atomically, so none is ever read half-written. A run folder
that holds a run of another recipe is refused (nothing on disk is lost) unless ``overwrite``, which
redoes the selected runs and their demonstrations, each built beside the old one and swapped in whole when complete; one whose recipe differs only in how it samples
(:data:`SAMPLING_ONLY_SECTIONS`: ``candidates``, ``graph``) keeps its experts and is evaluated again. ``OUT/timings.json`` keeps each stage's wall
and CPU seconds.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from pathlib import Path

from ccdp.errors import CCDPError
from ccdp.reproduce.cache import ExpertCache
from ccdp.reproduce.jobs import (
    Job,
    check_resumable,
    default_recipes_dir,
    default_tasks,
    demos_dir,
    finished_result,
    plan_jobs,
    same_recipe,
)
from ccdp.reproduce.report import sort_results, write_report
from ccdp.reproduce.scheduler import chain_work, chains, run_in_processes, torch_threads
from ccdp.reproduce.stage_times import StageTimes
from ccdp.util.files import write_json

VIDEOS = "videos"


# ------------------------------------------------------------------ the stages
def task_demos(out: Path, recipe, times: StageTimes, progress: bool, fresh: set[Path] | None = None):
    """The demonstrations a recipe asks for: loaded if this reproduction recorded them, else recorded. A folder in
    ``fresh`` is recorded again (once: it leaves the set), replacing the old dataset whole when the new one is
    complete."""
    from ccdp.demos.dataset import load_demos, record_requested, save_demos

    path = demos_dir(out, recipe)
    label = f"{recipe.task}/demos/{path.name}"
    again = fresh is not None and path in fresh
    if again:
        fresh.discard(path)
    if (path / "meta.json").is_file() and not again:
        times.reused(label, "demos")
        return load_demos(path, horizon=recipe.horizon.as_dict(), task=recipe.task)

    def record():
        data, meta = record_requested(recipe.plan.demos, progress=progress)
        save_demos(data, meta, path)
        return load_demos(path, horizon=recipe.horizon.as_dict(), task=recipe.task)  # exactly what is on disk
    return times.run(label, "demos", record)


def run_job(job: Job, demos, meta, seed: int, cache: ExpertCache, times: StageTimes, *, progress: bool,
            device, workers: int, fresh: bool = False) -> dict:
    """Train (or continue) and evaluate one run. ``fresh``: redo it from scratch, built beside the old run and
    swapped in whole when complete (an interrupt leaves the old run as it was)."""
    from ccdp.runs.directory import replace_whole

    keys = cache.keys(job.recipe, demos)
    result = None if fresh else finished_result(job, seed)
    if result is not None:
        times.reused(job.label, "train")
        times.reused(job.label, "eval")
    elif fresh and job.run.exists():
        result = replace_whole(job.run, lambda tmp: _train_and_evaluate(
            dataclasses.replace(job, run=tmp), demos, meta, seed, cache, keys, times, progress=progress,
            device=device, workers=workers))
    else:
        result = _train_and_evaluate(job, demos, meta, seed, cache, keys, times, progress=progress, device=device,
                                     workers=workers)
    cache.register(job, keys)
    return result


def _train_and_evaluate(job: Job, demos, meta, seed: int, cache: ExpertCache, keys: dict, times: StageTimes, *,
                        progress: bool, device, workers: int) -> dict:
    from ccdp.evaluate.rollout import evaluate
    from ccdp.train.loop import train_run
    from ccdp.util.devices import device_kwargs

    if (job.run / "TRAINED").exists() and same_recipe(job):
        times.reused(job.label, "train")
    else:
        def train():
            for lent in cache.lend(job, keys):
                print(f"{job.label}: reusing expert {lent} (the same training record)", flush=True)
            train_run(job.recipe, job.run, demos, resume=True, progress=progress, demos_meta=meta,
                      **device_kwargs(device))
        times.run(job.label, "train", train)

    def evaluation():
        result = evaluate(job.run, int(job.recipe.eval["episodes"]), seed, progress=progress, device=device,
                          workers=workers)
        write_json(result, job.run / "results.json")
        return result
    return times.run(job.label, "eval", evaluation)


def job_video(out: Path, job: Job, seed: int, times: StageTimes) -> None:
    """``OUT/videos/<task>_<method>.mp4``: the first test episode, as the evaluation scored it, with its
    middle frame beside it as ``<task>_<method>.png`` (the README's stills)."""
    from ccdp.evaluate.video import record_episode

    path = Path(out) / VIDEOS / f"{job.task}_{job.method}.mp4"
    if path.is_file():
        times.reused(job.label, "video")
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    times.run(job.label, "video", lambda: record_episode(job.run, path, split="test", seed=seed, episode=0,
                                                                  still=path.with_suffix(".png")))


def check_replaceable(planned: list[Job], out: Path) -> None:
    """Refuse an ``overwrite`` that would replace something ccdp did not write: every selected run folder must be a
    run (or absent), every demonstrations folder a dataset."""
    from ccdp.demos.dataset import is_dataset
    from ccdp.errors import OutputError
    from ccdp.runs.directory import contents, is_run

    for job in planned:
        for path, test, what in ((job.run, is_run, "a run"), (demos_dir(out, job.recipe), is_dataset, "a dataset")):
            if path.exists() and not test(path):
                raise OutputError(f"{path}: is {contents(path)}, where --overwrite would write {what}; move it "
                                  "away or choose another --out")


def reproduce(out: str | Path, *, tasks: list[str] | None = None, methods: list[str] | None = None,
              quick: bool = False, seed: int = 0, recipes: str | Path | None = None,
              progress: bool = True, overwrite: bool = False, train_seeds: list[int] | None = None,
              device=None, workers: int = 1, videos: bool = False, jobs: int = 1) -> list[dict]:
    """Run (or continue) the reproduction into ``out``; returns the results dicts (each with ``train_seed``).

    ``jobs``: runs in that many processes at once. The demonstrations are recorded first; then the runs go in
    chains that share no training (:func:`ccdp.reproduce.scheduler.chains`: a chain's runs stay in one process,
    in order, so a network two of them share is trained once), largest training first, each process with
    ``torch threads // processes`` threads (at least one). Results equal those of ``jobs=1`` at the same
    threads per process: ``jobs=2`` on two cores equals ``OMP_NUM_THREADS=1`` with ``jobs=1``.
    """
    out = Path(out)
    recipes = Path(recipes) if recipes else default_recipes_dir()
    if not recipes.is_dir():
        raise CCDPError(f"{recipes}: no recipes directory; pass --recipes DIR")
    tasks = tasks or default_tasks(recipes)
    train_seeds = [0] if train_seeds is None else list(dict.fromkeys(train_seeds))
    planned = plan_jobs(out, tasks=tasks, methods=list(methods) if methods else None, quick=quick, seed=seed,
                        recipes=recipes, train_seeds=train_seeds)
    if int(workers) < 1:
        raise CCDPError(f"--workers: must be >= 1, got {workers}")
    if int(jobs) < 1:
        raise CCDPError(f"--jobs: must be >= 1, got {jobs}")
    StageTimes(out)  # a damaged OUT/timings.json is refused here, before anything is written
    if overwrite:
        check_replaceable(planned, out)
    else:
        for job in planned:
            check_resumable(job)
    groups = chains(planned)
    processes = 1 if int(jobs) == 1 else min(int(jobs), len(groups))
    started = time.perf_counter()
    options = {"out": out, "seed": seed, "device": device, "workers": int(workers),
               "video_seed": train_seeds[0] if videos else None, "overwrite": bool(overwrite)}
    try:
        if processes == 1:
            done = [run_task_jobs(planned, progress=progress, **options)]
        else:  # the demonstrations first, so that chains of one task wait for none; then the chains
            print(f"{len(groups)} chains of runs in {processes} processes at once, "
                  f"{max(1, torch_threads() // processes)} torch thread(s) each", flush=True)
            firsts = list({demos_dir(out, j.recipe): j for j in planned}.values())
            recorded, done = run_in_processes(
                [(record_demos, [[j] for j in firsts], [float(j.recipe.plan.demos.episodes) for j in firsts]),
                 (functools.partial(run_task_jobs, record_fresh=False), groups, [chain_work(g) for g in groups])],
                processes, options)
            done = [([], now) for now in recorded] + done
    except KeyboardInterrupt:
        print(f"interrupted: what is finished is kept in {out}; the same command resumes", flush=True)
        raise
    results = [r for group_results, _ in done for r in group_results]
    write_report(sort_results(results), out)
    times = StageTimes(out)
    times.now = [entry for _, now in done for entry in now]
    print(times.table(time.perf_counter() - started, processes))
    return results


def record_demos(jobs: list[Job], *, out: Path, overwrite: bool = False, progress: bool = True, **_) -> list:
    """The demonstrations ``jobs`` ask for, recorded unless this reproduction has them (``overwrite``: recorded
    again); returns what this process did (stage, status)."""
    times = StageTimes(out)
    fresh = {demos_dir(out, job.recipe) for job in jobs} if overwrite else None
    for job in jobs:
        task_demos(out, job.recipe, times, progress, fresh)
    return times.now


def run_task_jobs(jobs: list[Job], *, out: Path, seed: int, device, workers: int, video_seed: int | None,
                  progress: bool = True, overwrite: bool = False, record_fresh: bool = True) -> tuple[list[dict], list]:
    """Run ``jobs`` in order in this process; returns their results and what this process did (stage, status).
    ``overwrite``: every job's run and demonstrations are redone, each replaced whole when complete (the
    demonstrations not again where ``record_fresh`` is False: :func:`record_demos` redid them)."""
    from ccdp.evaluate.metrics import summary_line

    times, cache, results = StageTimes(out), ExpertCache(), []
    fresh_demos = {demos_dir(out, job.recipe) for job in jobs} if overwrite and record_fresh else None
    for job in jobs:
        if not progress:  # no bars (task processes side by side): one line as each run starts
            print(f"{job.label}: started", flush=True)
        demos, meta = task_demos(out, job.recipe, times, progress, fresh_demos)
        result = run_job(job, demos, meta, seed, cache, times, progress=progress, device=device, workers=workers,
                         fresh=overwrite)
        results.append({**result, "train_seed": job.train_seed})
        print(summary_line(result) + f"  train seed {job.train_seed}", flush=True)
        if video_seed is not None and job.train_seed == video_seed:
            job_video(out, job, seed, times)
    return results, times.now
