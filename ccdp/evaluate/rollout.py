"""Seeded evaluation of a trained run with TorchRL collectors, and ``ccdp run``.

B scenarios are rolled out at once: the task env (B scenes) wrapped in the
:class:`~ccdp.policy.memory.FailureMemory` transform, driven by the run's
:class:`~ccdp.policy.policy.CCDPPolicy` through a :class:`torchrl.collectors.Collector`
that collects ``B × max_steps`` frames. The collector resets an env when its
episode ends; every metric below is read from the first episode of each env,
i.e. from the actual rollout.

Metrics (the results JSON; docs/design.md):

- ``success_rate``: episodes solved within the attempt budget;
- ``mean_attempts``: attempts made per episode (the budget when unsolved);
- ``repeat_failure_rate``: among the attempts made after at least one
  recorded failure, the share whose key feature lies within δ_z (squared,
  normalized units, as in the recovery data) of a failure already recorded
  in the same episode;
- ``implicit_objective_rate``: the share of attempts that respected the task's
  implicit objective (null where the task has none);
- ``success_by_attempt``: the cumulative success rate after k attempts.

Devices and workers. The policy samples on ``device`` (``cpu``, ``cuda``, ``cuda:N``); the MuJoCo scenes
always step on the CPU and the collector moves each step's tensordict between them. With ``workers=W > 1``
the B scenes of a batch are split over W processes by TorchRL's :class:`~torchrl.collectors.MultiSyncCollector`:
worker w rolls out episodes ``first_w … first_w + B_w - 1`` of the scenario stream with its own env and
its own copy of the policy (each builds it from the run), and the W batches are concatenated in episode
order. Since scenario *i* and the policy noise of episode *i* depend on *i* alone, W workers give the
results of one process, byte for byte (at the same per-process thread count).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.envs import TransformedEnv
from tqdm.auto import tqdm

from ccdp.config.schema import Recipe
from ccdp.errors import CCDPError
from ccdp.evaluate.metrics import episode_metrics, wilson_interval
from ccdp.policy.assembly import build_policy, failure_feature_dim
from ccdp.policy.memory import FailureMemory
from ccdp.policy.policy import CCDPPolicy
from ccdp.runs.loading import TrainedRun, load_run
from ccdp.runs.normalizers import normalized_feature
from ccdp.tasks import make_env, task_info
from ccdp.tasks.base import SPLITS
from ccdp.tasks.key_features import key_feature_dim
from ccdp.util.devices import resolve_device


def make_eval_env(recipe: Recipe, batch_size: int, seed: int, split: str = "test",
                  first_episode: int = 0) -> TransformedEnv:
    """The task env (episodes ``first_episode`` … of the ``split`` stream) under the recipe's failure memory.

    Each scene plays one episode, then idles (``episodes_per_scene=1``): the metrics read each scene's first
    episode, and a collector steps every scene until it has ``B × max_steps`` frames, so without it a scene
    solved at attempt k would run the physics of another ``max_steps − k`` steps for nothing."""
    h = recipe.horizon
    env = make_env(recipe.task, batch_size=batch_size, seed=seed, split=split, first_episode=first_episode,
                   history=h.history, predict=h.predict, execute=h.execute,
                   max_attempts=recipe.eval["max_attempts"], episodes_per_scene=1, **recipe.task_args)
    return TransformedEnv(env, FailureMemory(recipe.failures["feature"], failure_feature_dim(recipe),
                                             recipe.failures["max_failures"], records=env.memory_records))


# Both collectors: the task env starts its episodes itself and the policy keeps no state across frames that an
# InitTracker's ``is_init`` would reset, so no transform is appended (torchrl 0.15 warns otherwise, for every
# module policy, that 0.16 will append an InitTracker).
COLLECTOR_OPTIONS = {"auto_register_policy_transforms": False}


def _devices(policy_device: torch.device) -> dict:
    """A collector's devices when the policy is not on the CPU: the env steps there, frames are stored there."""
    if policy_device.type == "cpu":
        return {}
    return {"policy_device": policy_device, "env_device": torch.device("cpu"), "storing_device": torch.device("cpu")}


def collect_episodes(env: TransformedEnv, policy: CCDPPolicy, max_steps: int) -> TensorDict:
    """``B × max_steps`` frames from a real TorchRL collector -> [B, max_steps] (on the CPU)."""
    B = env.batch_size[0]
    collector = Collector(env, policy, frames_per_batch=B * max_steps, total_frames=B * max_steps,
                          **COLLECTOR_OPTIONS, **_devices(policy.device))
    # building the collector runs the policy once on a reset tensordict (to learn its outputs); restart the
    # noise streams so every episode's noise is that of a plain env.rollout
    policy.reseed(policy.seed)
    try:
        batch = next(iter(collector))
    finally:
        collector.shutdown()
    return batch


def _worker_policy(run: TrainedRun, seed: int, device: torch.device) -> CCDPPolicy:
    """A worker's own copy of the run's policy (module level: the collector pickles it into the worker)."""
    return build_policy(run, seed=seed).to(device)


def collect_in_workers(run: TrainedRun, sizes: list[int], start: int, seed: int, split: str, max_steps: int,
                       device: torch.device) -> TensorDict:
    """Episodes ``start`` … ``start + sum(sizes) - 1`` over ``len(sizes)`` processes (worker w: ``sizes[w]``
    consecutive scenes) by a :class:`~torchrl.collectors.MultiSyncCollector` -> [sum(sizes), max_steps]."""
    firsts = [start + sum(sizes[:w]) for w in range(len(sizes))]
    envs = [functools.partial(make_eval_env, run.recipe, n, seed=seed, split=split, first_episode=first)
            for n, first in zip(sizes, firsts)]
    threads = torch.get_num_threads()  # the collector sets the parent's thread count; given back below
    collector = MultiSyncCollector(envs, policy_factory=functools.partial(_worker_policy, run, policy_seed(seed, split),
                                                                          device),
                                   frames_per_batch=[n * max_steps for n in sizes],
                                   total_frames=sum(sizes) * max_steps, cat_results=0, use_buffers=True,
                                   **COLLECTOR_OPTIONS, **_devices(device))
    try:
        batch = next(iter(collector))
    finally:
        collector.shutdown()
        torch.set_num_threads(threads)
    return batch.reshape(sum(sizes), max_steps).clone()


def split_evenly(n: int, parts: int) -> list[int]:
    """``n`` scenes over at most ``parts`` workers, the first ones one larger (no empty worker)."""
    parts = min(parts, n)
    return [n // parts + (w < n % parts) for w in range(parts)]


def policy_seed(seed: int, split: str) -> int:
    """The policy's noise seed for a split: val and test episodes of one index draw different noise."""
    return int(np.random.SeedSequence([int(seed), SPLITS.index(split)]).generate_state(1)[0])


def evaluate(run: TrainedRun | str | Path, episodes: int, seed: int = 0, batch_size: int | None = None,
             progress: bool = True, split: str = "test", device: str | torch.device | None = None,
             workers: int = 1, after_batch: Callable[[int, int], None] | None = None) -> dict:
    """Roll out episodes 0 … ``episodes``-1 of the ``split`` scenario stream; the results dict (docs/design.md).

    Scenario *i* is (task, split, seed, i) and each episode draws its policy noise from its own
    generator, so the results do not depend on ``batch_size`` (scenes rolled out at once, split over
    ``workers`` processes when more than one) nor on ``workers``. The policy samples on ``device``.

    ``after_batch(episodes_done, successes_done)`` is called after each batch of scenes (``ccdp tune`` prunes a
    trial on its partial success there; an exception it raises ends the evaluation).
    """
    if split not in SPLITS or split == "demo":
        raise CCDPError(f"--split: must be 'test' or 'val', got {split!r}")
    if int(workers) < 1:
        raise CCDPError(f"--workers: must be >= 1, got {workers}")
    device = resolve_device(device)
    run = run if isinstance(run, TrainedRun) else load_run(run)
    recipe = run.recipe
    info = task_info(recipe.task)
    B = min(int(batch_size or recipe.eval["batch_size"]), episodes)
    max_steps = recipe.plan.evaluation.max_steps
    feature = normalized_feature(recipe)
    z_normalizer = run.normalizers.key_feature
    if key_feature_dim(info, recipe.horizon.predict, {**recipe.failures, "feature": feature}) != z_normalizer.low.shape[-1]:
        z_normalizer = None
    policy = build_policy(run, seed=policy_seed(seed, split)).to(device) if workers == 1 else None
    parts, scenarios = [], []
    bar = tqdm(total=episodes, desc=f"eval {recipe.task} ({split})", unit="ep", disable=None if progress else True)
    for start in range(0, episodes, B):
        n = min(B, episodes - start)
        env = make_eval_env(recipe, n, seed=seed, split=split, first_episode=start)
        if policy is not None:
            policy.reseed(policy_seed(seed, split))
            batch = collect_episodes(env, policy, max_steps)
        else:
            batch = collect_in_workers(run, split_evenly(n, workers), start, seed, split, max_steps, device)
            env.reset()  # the scenarios of this block, for the results' record (the workers' envs hold theirs)
        parts.append(episode_metrics(batch, float(recipe.failures["delta_z"]), z_normalizer, feature,
                                     implicit_scope=info.cls.implicit_scope))
        log = env.base_env.scenario_log
        scenarios += [{k: v.tolist() for k, v in env.base_env.scenario_record(log[start + i]).items()}
                      for i in range(n)]
        env.close()
        bar.update(n)
        if after_batch is not None:
            after_batch(start + n, int(sum(int(p["success"].sum()) for p in parts)))
    bar.close()
    m = {k: torch.cat([p[k] for p in parts]) for k in parts[0]}
    total = lambda k: int(m[k].sum())  # noqa: E731
    success, attempts = m["success"], m["attempts"]
    budget = int(recipe.eval["max_attempts"])
    has_implicit = info.has_implicit_objective
    num_subgoals = int(info.cls.num_subgoals)
    return {
        "task": recipe.task,
        "method": recipe.method,
        "split": split,
        "episodes": episodes,
        "seed": seed,
        "success_rate": float(success.float().mean()),
        "success_ci95": wilson_interval(int(success.sum()), episodes),
        "implicit_objective_rate": (total("implicit_ok") / max(total("implicit_counted"), 1) if has_implicit
                                    else None),
        "implicit_objective_ci95": (wilson_interval(total("implicit_ok"), total("implicit_counted"))
                                    if has_implicit else None),
        "implicit_scope": info.cls.implicit_scope if has_implicit else None,
        "mean_attempts": float(attempts.float().mean()),
        "repeat_failure_rate": total("repeats") / max(total("after_failure"), 1),
        "repeat_failure_ci95": wilson_interval(total("repeats"), total("after_failure")),
        "attempts": attempts.tolist(),
        "successes": success.tolist(),
        "success_by_attempt": [float(((attempts <= k) & success).float().mean()) for k in range(1, budget + 1)],
        "success_by_subgoal": ([float((m["subgoals"] >= k).float().mean()) for k in range(1, num_subgoals + 1)]
                               if num_subgoals > 1 else None),
        "scenarios": scenarios,
        "diverged_samples": total("diverged"),
        # the evaluation's cost: composed-ε̂ evaluations (sampling steps × particles × candidates, ranking included)
        "denoiser_evaluations": total("evaluations"),
        "denoiser_evaluations_per_attempt": total("evaluations") / max(int(attempts.sum()), 1),
        "clipped_steps": total("clipped_steps"),
        "repeat_feature": feature,
        "delta_z": float(recipe.failures["delta_z"]),
        "max_attempts": budget,
        "recipe": recipe_origin(run),
    }


def recipe_origin(run: TrainedRun) -> str:
    """The recipe file the run was trained from (recorded at training time), else its resolved copy."""
    source = run.path / "source.txt"
    return source.read_text().strip() if source.exists() else str(run.path / "recipe.yaml")
