"""Episode metrics of a rollout (success, attempts, repeated failures, the implicit objective) and Wilson
score intervals."""

from __future__ import annotations

import math

import torch
from tensordict import TensorDict

from ccdp import keys
from ccdp.experts import Normalizer
from ccdp.tasks.key_features import key_feature


def wilson_interval(successes: int, trials: int, z: float = 1.959964) -> list[float] | None:
    """The Wilson score interval of a proportion (95 % by default); None without trials."""
    if trials <= 0:
        return None
    p = successes / trials
    denom = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    return [max(0.0, centre - half), min(1.0, centre + half)]


def episode_metrics(batch: TensorDict, delta_z: float, key_feature_normalizer: Normalizer | None,
                    feature: str = "action", implicit_scope: str = "attempt") -> dict[str, torch.Tensor]:
    """Per-episode numbers from the first episode of every env in ``batch`` [B, T] (a collector's output).

    Returns tensors [B]: ``success``, ``attempts``, ``subgoals``, ``after_failure`` (attempts made after
    at least one recorded failure), ``repeats`` (those within ``delta_z`` of a recorded failure, squared
    distance of the key feature ``feature``, normalized by ``key_feature_normalizer`` when given),
    ``implicit_counted`` / ``implicit_ok`` (attempts the implicit objective judges / respected, or for
    ``implicit_scope="episode"`` 0/1 per episode: judged at all / every judged attempt respected),
    ``diverged``, ``clipped_steps`` and ``evaluations`` (the composed-ε̂ evaluations of the episode's chunks:
    :data:`ccdp.keys.EVALUATIONS`, 0 where the policy does not write it).
    """
    B, T = batch.batch_size
    nxt = batch["next"]
    flag = lambda td, key: td[key].reshape(B, T).bool()  # noqa: E731
    done = flag(nxt, "done")
    first_done = torch.where(done.any(1), done.float().argmax(1), torch.full((B,), T - 1))
    in_episode = torch.arange(T).expand(B, T) <= first_done.unsqueeze(1)
    attempt = nxt[keys.ATTEMPT].reshape(B, T)
    previous = torch.cat([torch.zeros(B, 1, dtype=attempt.dtype), attempt[:, :-1]], dim=1)
    is_attempt = in_episode & (attempt > previous)
    diverged = flag(batch, keys.DIVERGED) if keys.DIVERGED in batch.keys() else torch.zeros(B, T, dtype=torch.bool)
    failed = is_attempt & flag(nxt, keys.FAILURE) & ~diverged

    z = key_feature(feature)(batch.reshape(-1), batch["next"].reshape(-1)).reshape(B, T, -1)
    if key_feature_normalizer is not None:
        z = key_feature_normalizer.normalize(z)
    dist = torch.cdist(z, z).square()  # [B, T, T]: attempt j (row) vs earlier failure i (column)
    earlier = torch.tril(torch.ones(T, T, dtype=torch.bool), diagonal=-1)
    recorded = earlier & failed.unsqueeze(1)  # [B, j, i]
    after_failure = is_attempt & recorded.any(-1)
    repeats = after_failure & ((dist < float(delta_z)) & recorded).any(-1)

    counted = in_episode & flag(nxt, keys.IMPLICIT_COUNTS) if keys.IMPLICIT_COUNTS in nxt.keys() else is_attempt
    respected = counted & flag(nxt, keys.IMPLICIT_OK)
    if implicit_scope == "episode":
        implicit_counted = counted.any(1).long()
        implicit_ok = (counted.any(1) & (respected.sum(1) == counted.sum(1))).long()
    else:
        implicit_counted, implicit_ok = counted.sum(1), respected.sum(1)
    rows = torch.arange(B)
    clipped = batch[keys.CLIPPED_STEPS].reshape(B, T) if keys.CLIPPED_STEPS in batch.keys() else torch.zeros(B, T)
    evaluations = (batch[keys.EVALUATIONS].reshape(B, T) if keys.EVALUATIONS in batch.keys()
                   else torch.zeros(B, T, dtype=torch.long))
    subgoals = nxt[keys.SUBGOALS].reshape(B, T)[rows, first_done] if keys.SUBGOALS in nxt.keys() else None
    return {
        "success": flag(nxt, keys.SUCCESS)[rows, first_done],
        "attempts": attempt[rows, first_done],
        "subgoals": subgoals if subgoals is not None else flag(nxt, keys.SUCCESS)[rows, first_done].long(),
        "after_failure": after_failure.sum(1), "repeats": repeats.sum(1),
        "implicit_counted": implicit_counted, "implicit_ok": implicit_ok,
        "diverged": (diverged & in_episode).sum(1), "clipped_steps": (clipped * in_episode).sum(1).long(),
        "evaluations": (evaluations * in_episode).sum(1).long(),
    }


def summary_line(result: dict) -> str:
    implicit = result["implicit_objective_rate"]
    extra = f"  implicit {implicit:.2f}" if implicit is not None else ""
    lo, hi = result["success_ci95"]
    return (f"{result['task']:<20} {result['method']:<8} success {result['success_rate']:.2f} [{lo:.2f}, {hi:.2f}]  "
            f"attempts {result['mean_attempts']:.2f}  repeat {result['repeat_failure_rate']:.2f}{extra}  "
            f"({result['episodes']} {result['split']} episodes, seed {result['seed']})")
