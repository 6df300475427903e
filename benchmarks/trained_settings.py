"""A trained run under other sampling-side settings (issue 10): success, repeats, attempts, time, and on
door_opening where each attempt went.

The run's experts stay as trained; ``--set`` overrides the recipe's sampling side only (``sampler``, a
corrector, graph weights), e.g.::

    python benchmarks/trained_settings.py runs/i8_a/door_opening/ccdp/seed0 --split val \\
        --set sampler.corrector.type=smc sampler.corrector.particles=4 sampler.corrector.ess_threshold=0.5

The episodes are rolled out as ``ccdp eval`` does (``make_eval_env`` + ``collect_episodes`` through a
TorchRL collector, ``episode_metrics``; scenario and policy noise per episode, so the figures equal
``ccdp eval``'s for the same recipe). Prints one line: success (Wilson 95 %), mean attempts, repeat-failure
rate, the implicit-objective rate (tasks that have one), wall seconds of the rollout.

door_opening also gets a per-attempt breakdown. Each executed chunk is given the mechanism of its nearest
demonstration chunk (squared distance in the normalized action space); for N = 0, 1, … distinct
mechanisms already failed in the episode it prints the share of attempts that pick a mechanism not yet
failed, and it counts the attempts on the *true* mechanism that did not open the door, with the travel of
their last waypoint along the mechanism's opening direction (the door opens at 0.15 m of travel).
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import time

import torch

from ccdp import keys
from ccdp.data import load_demos
from ccdp.evaluation import collect_episodes, episode_metrics, make_eval_env, policy_seed, wilson_interval
from ccdp.recipe import load_recipe
from ccdp.run import build_policy, load_run, normalized_feature
from ccdp.tasks import task_info


def run_demos(run_path):
    """A run's demonstrations: RUN/demos, or in a ``ccdp reproduce`` tree the task's shared OUT/TASK/demos/NAME."""
    own = run_path / "demos"
    if own.is_dir():
        return own
    shared = sorted((run_path.parent.parent / "demos").glob("*"))
    if len(shared) != 1:
        raise SystemExit(f"{run_path}: no demos folder here and not one in {run_path.parent.parent / 'demos'}")
    return shared[0]


def door_breakdown(run, batch, metrics, mechanisms: torch.Tensor) -> list[str]:
    """The per-attempt lines of the module docstring."""
    from ccdp.tasks.door_opening import OPEN_DIRECTIONS

    demos, _ = load_demos(run_demos(run.path), task=run.recipe.task)
    normalize = run.normalizers.action.normalize
    reference = normalize(demos[keys.ACTION_CHUNK]).flatten(1)
    reference_mode = demos["mode"].long().flatten()
    chunks = batch[keys.ACTION_CHUNK]  # [B, T, L, d_a] env units
    B, T = chunks.shape[:2]
    nearest = torch.cdist(normalize(chunks).flatten(2).reshape(B * T, -1), reference).argmin(-1)
    picked = reference_mode[nearest].reshape(B, T)
    directions = torch.as_tensor(OPEN_DIRECTIONS, dtype=chunks.dtype)
    counts, failed_travel, opened_travel = collections.Counter(), [], []
    for i in range(B):
        failed: set[int] = set()
        attempts = int(metrics["attempts"][i])
        for t in range(attempts):
            mode, n = int(picked[i, t]), len(failed)
            counts[n, "attempts"] += 1
            counts[n, "new"] += mode not in failed
            if mode == int(mechanisms[i]):
                opened = bool(metrics["success"][i]) and t == attempts - 1
                travel = float(chunks[i, t, -1] @ directions[mode])
                (opened_travel if opened else failed_travel).append(travel)
            failed.add(mode)
    lines = []
    for n in sorted({n for n, _ in counts}):
        total = counts[n, "attempts"]
        lines.append(f"  after {n} failed mechanism(s): {total:3d} attempts, picks a not-yet-failed one "
                     f"{counts[n, 'new'] / total:.2f}")
    quantiles = lambda v: " ".join(f"{q:.2f}" for q in torch.tensor(v).quantile(torch.tensor([0.0, 0.5, 1.0])))  # noqa: E731
    if failed_travel:
        lines.append(f"  true mechanism, did not open: {len(failed_travel)} of "
                     f"{len(failed_travel) + len(opened_travel)} attempts; last-waypoint travel min/median/max "
                     f"{quantiles(failed_travel)} m (those that opened: {quantiles(opened_travel)} m)")
    return lines


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", help="a trained run folder")
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="sampling-side recipe overrides")
    parser.add_argument("--split", default="val", choices=["val", "test"])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    run = load_run(args.run)
    if args.set:
        run = dataclasses.replace(run, recipe=load_recipe(run.path / "recipe.yaml", args.set))
    recipe = run.recipe
    max_steps = int(recipe.eval["max_attempts"]) * int(getattr(task_info(recipe.task).cls, "chunks_per_attempt", 1))
    policy = build_policy(run, seed=policy_seed(args.seed, args.split))
    env = make_eval_env(recipe, args.episodes, seed=args.seed, split=args.split)
    policy.reseed(policy_seed(args.seed, args.split))
    start = time.perf_counter()
    batch = collect_episodes(env, policy, max_steps)
    seconds = time.perf_counter() - start
    feature = normalized_feature(recipe)  # as ccdp eval measures repeats (DP*: in action space)
    z_norm = run.normalizers.key_feature
    if task_info(recipe.task).key_feature_dims(recipe.horizon.predict).get(feature) != z_norm.low.shape[-1]:
        z_norm = None
    metrics = episode_metrics(batch, float(recipe.failures["delta_z"]), z_norm, feature,
                              implicit_scope=task_info(recipe.task).cls.implicit_scope)
    wins, after = int(metrics["success"].sum()), int(metrics["after_failure"].sum())
    lo, hi = wilson_interval(wins, args.episodes)
    counted = int(metrics["implicit_counted"].sum())
    has_implicit = task_info(recipe.task).has_implicit_objective
    implicit = f"  implicit {int(metrics['implicit_ok'].sum()) / max(counted, 1):.2f}" if has_implicit else ""
    print(f"{args.run} {' '.join(args.set)}: success {wins / args.episodes:.2f} [{lo:.2f}, {hi:.2f}]  attempts "
          f"{float(metrics['attempts'].float().mean()):.2f}  repeat {int(metrics['repeats'].sum()) / max(after, 1):.2f}"
          f"{implicit}  ({args.episodes} {args.split} episodes, {seconds:.1f} s)")
    if recipe.task == "door_opening":
        log = env.base_env.scenario_log
        mechanisms = torch.tensor([int(log[i]["mechanism"]) for i in range(args.episodes)])
        print("\n".join(door_breakdown(run, batch, metrics, mechanisms)))
    env.close()


if __name__ == "__main__":
    main()
