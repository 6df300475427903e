"""Seeded evaluation of a trained run with TorchRL collectors, and ``ccdp run``.

B scenarios are rolled out at once: the task env (B scenes) wrapped in the
:class:`~ccdp.failures.FailureMemory` transform, driven by the run's
:class:`~ccdp.policy.CCDPPolicy` through a :class:`torchrl.collectors.Collector`
that collects ``B × max_steps`` frames. The collector resets an env when its
episode ends; every metric below is read from the first episode of each env,
i.e. from the actual rollout.

Metrics (the results JSON of DESIGN.md §4):

- ``success_rate``: episodes solved within the attempt budget;
- ``mean_attempts``: attempts made per episode (the budget when unsolved);
- ``repeat_failure_rate``: among the attempts made after at least one
  recorded failure, the share whose key feature lies within δ_z (squared,
  normalized units, as in the recovery data) of a failure already recorded
  in the same episode;
- ``implicit_objective_rate``: the share of attempts that respected the task's
  implicit objective (null where the task has none);
- ``success_by_attempt``: the cumulative success rate after k attempts.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.envs import TransformedEnv
from tqdm.auto import tqdm

from ccdp import keys
from ccdp.composers import compose
from ccdp.diffusion import build_sampler, build_schedule
from ccdp.errors import CCDPError, CheckpointError
from ccdp.experts import Expert
from ccdp.failures import FailureMemory, key_feature
from ccdp.policy import CCDPPolicy
from ccdp.recipe import Recipe, load_recipe
from ccdp.regions import RegionSelector, num_regions
from ccdp.tasks import make_env, task_info
from ccdp.training import (Normalizers, build_networks, load_expert_weights, load_normalizers, normalized_feature,
                           typed_experts, write_json)


@dataclasses.dataclass
class TrainedRun:
    """A run directory, loaded: the resolved recipe, its experts (weights loaded) and normalizers."""

    path: Path
    recipe: Recipe
    experts: dict[str, Expert]
    normalizers: Normalizers


def load_run(path: str | Path) -> TrainedRun:
    path = Path(path)
    if not (path / "recipe.yaml").is_file():
        raise CheckpointError(f"{path}: not a ccdp run directory (no recipe.yaml); train one with `ccdp train`")
    recipe = load_recipe(path / "recipe.yaml")
    if not (path / "TRAINED").exists():
        raise CheckpointError(f"{path}: training did not finish; continue it with `ccdp train ... --resume`")
    experts = build_networks(recipe)
    for name in typed_experts(recipe):
        load_expert_weights(path, name, experts[name])
    return TrainedRun(path, recipe, experts, load_normalizers(path, recipe))


def failure_feature_dim(recipe: Recipe) -> int:
    info = task_info(recipe.task)
    if recipe.failures["feature"] == "region":
        return num_regions(recipe.selector, info.num_modes)
    return info.key_feature_dims(recipe.horizon.predict)[recipe.failures["feature"]]


def build_policy(run: TrainedRun, seed: int = 0) -> CCDPPolicy:
    recipe = run.recipe
    info = task_info(recipe.task)
    schedule = build_schedule(recipe.diffusion)
    eps = compose(recipe.graph, run.experts, num_train_steps=schedule.num_steps)
    selector = None
    if recipe.selector:
        selector = RegionSelector(num_regions(recipe.selector, info.num_modes), mode=recipe.selector["mode"],
                                  frequencies=_region_frequencies(run))
    low, high = info.action_bounds
    return CCDPPolicy(eps, build_sampler(recipe.sampler, schedule), run.normalizers.action,
                      predict=recipe.horizon.predict, execute=recipe.horizon.execute,
                      action_low=low, action_high=high, selector=selector, seed=seed)


def _region_frequencies(run: TrainedRun) -> torch.Tensor | None:
    """The demonstrated region shares written by training (``RUN/regions.json``); needed by ``mode: frequency``."""
    path = run.path / "regions.json"
    if not path.exists():
        if run.recipe.selector["mode"] == "frequency":
            raise CheckpointError(f"{path}: missing; selector.mode 'frequency' needs the region shares that "
                                  "training writes (retrain the run)")
        return None
    try:
        return torch.tensor(json.loads(path.read_text())["frequencies"])
    except (ValueError, KeyError, TypeError) as e:
        raise CheckpointError(f"{path}: unreadable region shares ({e}); retrain the run") from None


def make_eval_env(recipe: Recipe, batch_size: int, seed: int) -> TransformedEnv:
    h = recipe.horizon
    env = make_env(recipe.task, batch_size=batch_size, seed=seed, history=h.history, predict=h.predict,
                   execute=h.execute, max_attempts=recipe.eval["max_attempts"], **recipe.task_args)
    return TransformedEnv(env, FailureMemory(recipe.failures["feature"], failure_feature_dim(recipe),
                                             recipe.failures["max_failures"]))


def collect_episodes(env: TransformedEnv, policy: CCDPPolicy, max_steps: int) -> TensorDict:
    """``B × max_steps`` frames from a real TorchRL collector -> [B, max_steps]."""
    B = env.batch_size[0]
    collector = Collector(env, policy, frames_per_batch=B * max_steps, total_frames=B * max_steps)
    try:
        batch = next(iter(collector))
    finally:
        collector.shutdown()
    return batch


def episode_metrics(batch: TensorDict, recipe: Recipe, normalizers: Normalizers, demos_feature: str = "action"):
    """Per-episode numbers from the first episode of every env in ``batch`` [B, T]."""
    B, T = batch.batch_size
    nxt = batch["next"]
    done = nxt["done"].reshape(B, T)
    first_done = torch.where(done.any(1), done.float().argmax(1), torch.full((B,), T - 1))
    steps = torch.arange(T).expand(B, T)
    in_episode = steps <= first_done.unsqueeze(1)
    attempt = nxt[keys.ATTEMPT].reshape(B, T)
    previous = torch.cat([torch.zeros(B, 1, dtype=attempt.dtype), attempt[:, :-1]], dim=1)
    is_attempt = in_episode & (attempt > previous)
    failed = is_attempt & nxt[keys.FAILURE].reshape(B, T)
    if keys.DIVERGED in batch.keys():
        failed &= ~batch[keys.DIVERGED].reshape(B, T)

    flat = batch.reshape(-1)
    z = key_feature(demos_feature)(flat, flat["next"]).reshape(B, T, -1)
    z = normalizers.key_feature.normalize(z) if z.shape[-1] == normalizers.key_feature.low.shape[-1] else z
    dist = torch.cdist(z, z).square()  # [B, T, T]: attempt j (row) vs earlier failure i (column)
    earlier = torch.tril(torch.ones(T, T, dtype=torch.bool), diagonal=-1)
    recorded = earlier & failed.unsqueeze(1)  # [B, j, i]
    after_failure = is_attempt & recorded.any(-1)
    repeats = after_failure & ((dist < float(recipe.failures["delta_z"])) & recorded).any(-1)

    rows = torch.arange(B)
    success = nxt[keys.SUCCESS].reshape(B, T)[rows, first_done]
    attempts = attempt[rows, first_done]
    implicit = nxt[keys.IMPLICIT_OK].reshape(B, T)
    return {
        "success": success, "attempts": attempts, "attempt_steps": is_attempt.sum(),
        "after_failure": after_failure.sum(), "repeats": repeats.sum(),
        "implicit_ok": (implicit & is_attempt).sum(),
        "diverged": (batch[keys.DIVERGED].reshape(B, T) & in_episode).sum() if keys.DIVERGED in batch.keys() else 0,
    }


def evaluate(run: TrainedRun | str | Path, episodes: int, seed: int = 0, batch_size: int | None = None,
             progress: bool = True) -> dict:
    """Roll out ``episodes`` seeded scenarios (in batches) and return the results dict of DESIGN.md §4."""
    run = run if isinstance(run, TrainedRun) else load_run(run)
    recipe = run.recipe
    info = task_info(recipe.task)
    B = min(int(batch_size or recipe.eval["batch_size"]), episodes)
    max_steps = int(recipe.eval["max_attempts"]) * int(getattr(info.cls, "chunks_per_attempt", 1))
    parts = []
    bar = tqdm(total=episodes, desc=f"eval {recipe.task}", unit="ep", disable=None if progress else True)
    for c, start in enumerate(range(0, episodes, B)):
        n = min(B, episodes - start)
        env = make_eval_env(recipe, n, seed=seed * 7919 + c)
        policy = build_policy(run, seed=seed * 7919 + c)
        batch = collect_episodes(env, policy, max_steps)
        parts.append(episode_metrics(batch, recipe, run.normalizers, normalized_feature(recipe)))
        env.close()
        bar.update(n)
    bar.close()
    success = torch.cat([p["success"] for p in parts])
    attempts = torch.cat([p["attempts"] for p in parts])
    total = lambda k: int(sum(int(p[k]) for p in parts))  # noqa: E731
    budget = int(recipe.eval["max_attempts"])
    by_attempt = [float(((attempts <= k) & success).float().mean()) for k in range(1, budget + 1)]
    return {
        "task": recipe.task,
        "method": recipe.method,
        "episodes": episodes,
        "seed": seed,
        "success_rate": float(success.float().mean()),
        "implicit_objective_rate": (total("implicit_ok") / max(total("attempt_steps"), 1)
                                    if info.has_implicit_objective else None),
        "mean_attempts": float(attempts.float().mean()),
        "repeat_failure_rate": total("repeats") / max(total("after_failure"), 1),
        "attempts": attempts.tolist(),
        "successes": success.tolist(),
        "success_by_attempt": by_attempt,
        "diverged_samples": total("diverged"),
        "repeat_feature": normalized_feature(recipe),
        "delta_z": float(recipe.failures["delta_z"]),
        "max_attempts": budget,
        "recipe": recipe_origin(run),
    }


def recipe_origin(run: TrainedRun) -> str:
    """The recipe file the run was trained from (recorded at training time), else its resolved copy."""
    source = run.path / "source.txt"
    return source.read_text().strip() if source.exists() else str(run.path / "recipe.yaml")


def summary_line(result: dict) -> str:
    implicit = result["implicit_objective_rate"]
    extra = f"  implicit {implicit:.2f}" if implicit is not None else ""
    return (f"{result['task']:<20} {result['method']:<8} success {result['success_rate']:.2f}  "
            f"attempts {result['mean_attempts']:.2f}  repeat {result['repeat_failure_rate']:.2f}{extra}  "
            f"({result['episodes']} episodes, seed {result['seed']})")


def cli_eval(args) -> int:
    run = load_run(args.run)
    result = evaluate(run, args.episodes or run.recipe.eval["episodes"], args.seed, batch_size=args.batch_size)
    write_json(result, args.out)
    print(summary_line(result))
    print(f"-> {args.out}")
    return 0


def check_fresh(out: Path) -> None:
    """Refuse to train over a finished run (nothing already on disk is lost without --overwrite)."""
    if (Path(out) / "TRAINED").exists():
        raise CCDPError(f"{out}: already holds a trained run; pass --overwrite or choose another --out")


def run_recipe(recipe: Recipe, out: str | Path, *, seed: int | None = None, progress: bool = True,
               overwrite: bool = False) -> dict:
    """demos + train + eval in one go; writes RUN/demos, the trained run and RUN/results.json."""
    from ccdp.data import record_demos, save_demos
    from ccdp.training import train_run

    out = Path(out)
    if not overwrite:
        check_fresh(out)
    seed = recipe.seed if seed is None else seed
    h = recipe.horizon
    demos, meta = record_demos(recipe.task, int(recipe.demos["episodes"]), seed, history=h.history,
                               predict=h.predict, execute=h.execute, progress=progress)
    save_demos(demos, meta, out / "demos")
    train_run(recipe, out, demos, progress=progress)
    result = evaluate(out, int(recipe.eval["episodes"]), seed, progress=progress)
    write_json(result, out / "results.json")
    return result


def cli_run(args) -> int:
    overrides = list(args.set or [])
    if args.seed is not None:
        overrides.append(f"seed={args.seed}")
    recipe = load_recipe(args.recipe, overrides=overrides, quick=args.quick)
    result = run_recipe(recipe, args.out, overwrite=args.overwrite)
    print(summary_line(result))
    print(f"-> {Path(args.out) / 'results.json'}")
    return 0
