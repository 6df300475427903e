"""Where a run's time and memory go: wall time and peak memory per stage, and evaluation throughput.

For a recipe (default: the quick button_pressing CCDP recipe) every stage runs in its own subprocess,
so that its peak resident memory (``resource.getrusage(RUSAGE_SELF).ru_maxrss``) is its own:

- ``demos``: the scripted demonstrations (``ccdp.demos.dataset.record_demos``), saved to a scratch folder;
- ``train``: ``ccdp.train.loop.train_run`` on them (as ``ccdp run`` trains), with every expert's fit, every
  recovery synthesis, every hole check and the held-out demonstrations of the validation loss timed on
  their own (the real functions, wrapped by a timer); the peak RSS of a training row is the process's
  peak up to the end of that piece;
- ``eval``: ``ccdp.evaluate.rollout.evaluate`` of the trained run, exactly as ``ccdp run`` evaluates it
  (the recipe's episodes and batch size, test split);
- ``throughput B``: B scenes rolled out at once through the TorchRL collector, for B = 1, 16 and 100:
  env steps/s (decisions of the B scenes, counted from the collected frames) and denoiser calls/s
  (calls of the composed ε module, each on a batch of B rows).

Wall and CPU seconds are both shown: on a machine shared with other work the CPU time (this process,
all its threads) is what a stage costs, the wall time what it took.

Usage::

    python benchmarks/stages.py                                   # quick BP CCDP
    python benchmarks/stages.py --recipe recipes/door_opening/dp.yaml --full
    python benchmarks/stages.py --tasks button_pressing,door_opening --methods dp,ccdp --no-throughput

Prints one table per recipe (and ``--json FILE`` writes every row). Torch threads: ``OMP_NUM_THREADS``
as set by the caller (the numbers below the table say which).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_RECIPE = ROOT / "recipes" / "button_pressing" / "ccdp.yaml"
BATCHES = (1, 16, 100)


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: kilobytes


class Clock:
    """Wall and CPU seconds (this process, all threads) since it was made: on a shared machine the CPU time
    is what the stage costs, the wall time what it took."""

    def __init__(self):
        self.wall, self.cpu = time.perf_counter(), time.process_time()

    def row(self, stage: str, what: str, **extra) -> dict:
        return {"stage": stage, "what": what, "seconds": time.perf_counter() - self.wall,
                "cpu_seconds": time.process_time() - self.cpu, "peak_rss_mb": peak_rss_mb(), **extra}


def _recipe(args):
    """The recipe (its quick section unless --full); with --train-fraction F every training's steps × F."""
    from ccdp.config.load import load_recipe

    recipe = load_recipe(args.recipe, quick=not args.full)
    if args.train_fraction == 1.0:
        return recipe
    overrides = [f"train.steps={_fraction(recipe.train['steps'], args.train_fraction)}"]
    for name, spec in recipe.experts.items():
        if "steps" in (spec.get("train") or {}):
            overrides.append(f"experts.{name}.train.steps={_fraction(spec['train']['steps'], args.train_fraction)}")
    return load_recipe(args.recipe, quick=not args.full, overrides=overrides)


def _fraction(steps, fraction: float) -> int:
    if not steps:
        raise SystemExit("--train-fraction: the recipe trains by epochs, not steps")
    return max(1, round(int(steps) * fraction))


# ------------------------------------------------------------------ the stages (each in a subprocess)
def stage_demos(args) -> list[dict]:
    from ccdp.demos.dataset import record_demos, save_demos

    recipe = _recipe(args)
    h = recipe.horizon
    clock = Clock()
    demos, meta = record_demos(recipe.task, int(recipe.demos["episodes"]), recipe.seed, history=h.history,
                               predict=h.predict, execute=h.execute, progress=False)
    save_demos(demos, meta, Path(args.work) / "demos")
    return [clock.row("demos", f"{meta['episodes']} episodes, {meta['rows']} rows")]


def stage_train(args) -> list[dict]:
    import ccdp.train.loop as training
    from ccdp.demos.dataset import load_demos
    from ccdp.train.data import TrainingData

    recipe = _recipe(args)
    demos, meta = load_demos(Path(args.work) / "demos")
    rows: list[dict] = []

    def timed(owner, attribute: str, label):
        function = getattr(owner, attribute)

        def wrapper(*a, **kw):
            clock = Clock()
            try:
                return function(*a, **kw)
            finally:
                rows.append(clock.row("train", label(*a, **kw)))
        setattr(owner, attribute, wrapper)

    # the real functions, each wrapped by a timer (train_run looks them up when it calls them)
    timed(training, "fit_expert", lambda expert, data, present, train, *a, desc="", phase="", **kw:
          f"fit {desc} {phase} ({train['steps']} steps x {min(int(train['batch_size']), data.batch_size[0])}, "
          f"{data.batch_size[0]} rows)".replace("  ", " "))
    timed(training, "record_heldout", lambda *a, **kw: "held-out demos (validation loss)")
    timed(TrainingData, "synthesize", lambda self, experts, source, **kw:
          f"recovery synthesis ({source['states']} x {source['actions_per_state']})")
    timed(TrainingData, "hole_check", lambda self, name, *a, **kw: f"hole check {name}")
    clock = Clock()
    training.train_run(recipe, Path(args.work) / "run", demos, progress=False, demos_meta=meta)
    rows.append(clock.row("train", "train total"))
    return rows


def stage_eval(args) -> list[dict]:
    from ccdp.evaluate.rollout import evaluate

    recipe = _recipe(args)
    episodes = int(recipe.eval["episodes"])
    clock = Clock()
    result = evaluate(Path(args.work) / "run", episodes, recipe.seed, progress=False)
    return [clock.row("eval", f"{episodes} test episodes, B = {min(int(recipe.eval['batch_size']), episodes)}"
                              f" (success {result['success_rate']:.2f})")]


def stage_throughput(args) -> list[dict]:
    """B scenes at once through the collector: env steps/s and denoiser calls/s (counted by forward hooks)."""
    from ccdp.evaluate.rollout import collect_episodes, make_eval_env, policy_seed
    from ccdp.policy.assembly import build_policy
    from ccdp.runs.loading import load_run
    from ccdp.tasks import task_info

    run = load_run(Path(args.work) / "run")
    recipe = run.recipe
    info = task_info(recipe.task)
    max_steps = int(recipe.eval["max_attempts"]) * int(getattr(info.cls, "chunks_per_attempt", 1))
    policy = build_policy(run, seed=policy_seed(recipe.seed, "test"))
    calls = [0]
    policy.eps.register_forward_hook(lambda module, inputs, output: calls.__setitem__(0, calls[0] + 1))
    rows = []
    for B in args.batches:
        env = make_eval_env(recipe, B, seed=recipe.seed, split="test")
        calls[0] = 0
        clock = Clock()
        batch = collect_episodes(env, policy, max_steps)
        seconds = time.perf_counter() - clock.wall
        env.close()
        steps = batch.batch_size.numel()
        rows.append(clock.row(f"throughput B={B}", f"{steps} env steps, {calls[0]} ε calls",
                              env_steps_per_s=steps / seconds, denoiser_calls_per_s=calls[0] / seconds,
                              denoised_rows_per_s=calls[0] * B / seconds))
    return rows


STAGES = {"demos": stage_demos, "train": stage_train, "eval": stage_eval, "throughput": stage_throughput}


# ------------------------------------------------------------------ the driver
def run_stage(stage: str, recipe: Path, work: Path, args) -> list[dict]:
    command = [sys.executable, __file__, "--stage", stage, "--recipe", str(recipe), "--work", str(work),
               "--batches", ",".join(map(str, args.batches)), "--train-fraction", str(args.train_fraction)]
    command += ["--full"] if args.full else []
    done = subprocess.run(command, capture_output=True, text=True, cwd=Path.cwd())
    if done.returncode != 0:
        sys.stderr.write(done.stdout + done.stderr)
        raise SystemExit(f"stage {stage} of {recipe} failed (exit {done.returncode})")
    return json.loads(done.stdout.strip().splitlines()[-1])


def profile(recipe: Path, args) -> list[dict]:
    rows = []
    with tempfile.TemporaryDirectory(prefix="ccdp_stages_") as work:
        stages = [s for s in args.stages if s != "throughput" or not args.no_throughput]
        for stage in stages:
            rows += run_stage(stage, recipe, Path(work), args)
    for row in rows:
        row["recipe"] = str(recipe)
    return rows


def print_table(recipe: Path, rows: list[dict], quick: bool, fraction: float = 1.0) -> None:
    print(f"\n{recipe}{' (quick)' if quick else ''}" + ("" if fraction == 1.0 else f", train steps x {fraction}"))
    scaled = fraction != 1.0
    print(f"  {'stage':<18} {'wall s':>8} {'CPU s':>8}" + (f" {'est. CPU s':>10}" if scaled else "")
          + f" {'peak RSS MB':>12}  what")
    fits = sum(r["cpu_seconds"] for r in rows if r["what"].startswith("fit "))
    for r in rows:
        estimate = r["cpu_seconds"] / fraction if r["what"].startswith("fit ") else r["cpu_seconds"]
        if r["what"] == "train total":
            estimate = r["cpu_seconds"] - fits + fits / fraction
        print(f"  {r['stage']:<18} {r['seconds']:>8.1f} {r['cpu_seconds']:>8.1f}"
              + (f" {estimate:>10.1f}" if scaled else "") + f" {r['peak_rss_mb']:>12.0f}  {r['what']}")
    rates = [r for r in rows if "env_steps_per_s" in r]
    if rates:
        print(f"  per wall s (per CPU s)\n  {'B':>5} {'env steps/s':>20} {'ε calls/s':>20} {'denoised rows/s':>22}")
        for r in rates:
            cpu = r["seconds"] / r["cpu_seconds"]  # wall s per CPU s: the share of a core the stage had
            print(f"  {r['stage'].split('=')[1]:>5} "
                  + " ".join(f"{r[k]:>11.1f} ({r[k] * cpu:>7.1f})" for k in
                             ("env_steps_per_s", "denoiser_calls_per_s", "denoised_rows_per_s")))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--recipe", action="append", help="recipe file(s) (default: quick BP CCDP); repeatable")
    parser.add_argument("--tasks", help="instead of --recipe: recipes/<task>/<method>.yaml for these tasks "
                                        "(method by method, every task of a method in turn)")
    parser.add_argument("--methods", default="ccdp,dp,dp_star", help="with --tasks (default ccdp,dp,dp_star)")
    parser.add_argument("--full", action="store_true", help="the full recipe, not its quick section")
    parser.add_argument("--batches", default=",".join(map(str, BATCHES)), help="throughput batch sizes B")
    parser.add_argument("--no-throughput", action="store_true", help="skip the throughput stage")
    parser.add_argument("--stages", default="demos,train,eval,throughput",
                        help="stages to run, in order (demos and train are needed by the others)")
    parser.add_argument("--train-fraction", type=float, default=1.0,
                        help="train every network for this fraction of its steps (a cheaper measurement of the "
                             "cost per step; the fit rows then estimate the full cost, 'est. CPU s')")
    parser.add_argument("--json", help="also write every row to this JSON file")
    parser.add_argument("--stage", choices=sorted(STAGES), help=argparse.SUPPRESS)
    parser.add_argument("--work", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    args.batches = [int(b) for b in str(args.batches).split(",") if b]
    args.stages = [s for s in str(args.stages).split(",") if s]
    unknown = sorted(set(args.stages) - set(STAGES))
    if unknown:
        parser.error(f"--stages: unknown {', '.join(unknown)} (known: {', '.join(STAGES)})")
    if args.stage:  # a child: one stage, its rows as the last stdout line
        args.recipe = args.recipe[0]
        rows = STAGES[args.stage](args)
        print(json.dumps(rows))
        return 0
    if args.tasks:
        recipes = [ROOT / "recipes" / t / f"{m}.yaml" for m in args.methods.split(",") for t in args.tasks.split(",")]
    else:
        recipes = [Path(r) for r in (args.recipe or [DEFAULT_RECIPE])]
    print(f"torch threads: OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}, cores {os.cpu_count()}")
    everything = []
    for recipe in recipes:
        rows = profile(recipe, args)
        print_table(recipe, rows, not args.full, args.train_fraction)
        everything += rows
        sys.stdout.flush()
        if args.json:  # after every recipe: a long sweep that is stopped keeps what it measured
            Path(args.json).write_text(json.dumps(everything, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
