"""Where each attempt of a trained run went, on door_opening, reach2d and object_packing; and the exact
avoidance target, and other policy-noise streams, on the same scenarios.

``ccdp eval RUN --set KEY=VALUE`` evaluates a trained run under other sampling-side settings; this study
rolls the run out the same way (``ccdp.evaluate.settings.with_sampling_overrides`` for ``--set``,
``make_eval_env`` + ``collect_episodes`` through a TorchRL collector, ``episode_metrics``; scenario and
policy noise per episode, so the figures equal ``ccdp eval``'s for the same recipe) and keeps the whole
rollout to break it down::

    python benchmarks/studies/attempt_breakdown.py runs/do/ccdp/seed0 --split val \
        --set sampler.corrector.type=smc --set sampler.corrector.particles=4

Prints one line: success (Wilson 95 %), mean attempts, repeat-failure rate, the implicit-objective rate
(tasks that have one), wall seconds of the rollout; then the task's breakdown.

door_opening: each executed chunk is given the mechanism of its nearest demonstration chunk (squared
distance in the normalized action space); for N = 0, 1, … distinct mechanisms already failed in the episode
it prints the share of attempts that pick a mechanism not yet failed, and it counts the attempts on the
*true* mechanism that did not open the door, with the travel of their last waypoint along the mechanism's
opening direction (the door opens at 0.15 m of travel). object_packing: the failed placements per episode by
kind (onto a full basket, off every basket) and those whose release point lay within δ_z of an earlier
failure (what ``candidates.reject`` drops). reach2d: per attempt, the share of targets off every goal disc
and of near misses on an open goal. ``--oracle`` rolls out the exact avoidance target
(``ccdp.evaluate.oracle``) in the same env instead of the run's policy; ``--noise-streams K`` rolls the same
scenarios out again under K policy-noise streams.
"""

from __future__ import annotations

import argparse
import collections
import time

import torch

from ccdp import keys
from ccdp.demos.dataset import load_demos
from ccdp.errors import CCDPError
from ccdp.evaluate.metrics import episode_metrics, wilson_interval
from ccdp.evaluate.oracle import oracle_policy, run_demos
from ccdp.evaluate.rollout import collect_episodes, make_eval_env, policy_seed
from ccdp.evaluate.settings import with_sampling_overrides
from ccdp.policy.assembly import build_policy
from ccdp.runs.loading import load_run
from ccdp.runs.normalizers import normalized_feature
from ccdp.tasks import task_info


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


def reach2d_breakdown(batch, metrics, scenario_log) -> list[str]:
    """Per attempt k = 1, 2, 3: the share of live attempts whose target lies off every goal disc, and of
    near misses (nearest goal open, not reached); with N recorded failures the renormalized avoidance target
    weighs the expert's off-goal tail by 1 / (mass left), so this share shows where precision is lost."""
    from ccdp.tasks.reach2d import GOAL_RADIUS, GOALS

    targets = batch[keys.ACTION][..., -1, :2]  # [B, T, 2] the attempt's target point
    B, T = targets.shape[:2]
    distance = torch.cdist(targets.reshape(B * T, 2), torch.as_tensor(GOALS, dtype=targets.dtype)).reshape(B, T, -1)
    nearest, off = distance.argmin(-1), distance.min(-1).values > GOAL_RADIUS
    episodes, row = batch[keys.EPISODE].reshape(B, T).unique(return_inverse=True)  # a row may start a new episode
    lids = torch.tensor([list(map(bool, scenario_log[int(e)]["blocked"])) for e in episodes])  # [episodes, goals]
    blocked = lids[row, nearest]
    reached = batch["next", keys.SUCCESS].reshape(B, T)
    live = torch.arange(T).expand(B, T) < metrics["attempts"].reshape(B, 1)
    lines = []
    for t in range(T):
        n = int(live[:, t].sum())
        if n:
            near_miss = live[:, t] & ~blocked[:, t] & ~reached[:, t]
            lines.append(f"  attempt {t + 1}: {n:4d} live, off every goal disc {int((off[:, t] & live[:, t]).sum()) / n:.3f}, "
                         f"near miss on an open goal {int(near_miss.sum()) / n:.3f}")
    failed = ~metrics["success"].reshape(B).bool()
    missed = (live & ~blocked & ~reached).any(1)
    lines.append(f"  failed episodes {int(failed.sum())}, of which with a near miss {int((failed & missed).sum())}")
    return lines


def packing_breakdown(batch, metrics, delta_z: float, z_norm) -> list[str]:
    """OP's failed placements by kind, for the episodes that packed all twelve and for those that did not:
    onto a full basket (the cube rests over a shaft, above the rim), or off every basket; and how many of them
    the candidates' rejection could have caught (the chunk's release point, ``predict_final_state``, within
    δ_z of a failure recorded before it)."""
    from ccdp.tasks.object_packing import ObjectPacking, over_shaft

    B, T = batch.batch_size
    nxt = batch["next"]
    live = torch.arange(T).expand(B, T) < metrics["attempts"].reshape(B, 1)
    failed = live & nxt[keys.FAILURE].reshape(B, T).bool()
    final = nxt[keys.FINAL_STATE].reshape(B, T, -1)
    on_basket = torch.as_tensor(over_shaft(final.numpy()).any(-1))
    release = torch.as_tensor(ObjectPacking.predict_final_state(batch[keys.ACTION_CHUNK].double().numpy()),
                              dtype=final.dtype).reshape(B, T, -1)
    earlier = torch.tril(torch.ones(T, T, dtype=torch.bool), diagonal=-1) & failed.unsqueeze(1)  # [B, j, i]
    caught = (torch.cdist(z_norm.normalize(release), z_norm.normalize(final)).square() < delta_z) & earlier
    catchable = failed & caught.any(-1)
    lines = []
    for name, rows in (("packed all", metrics["success"].bool()), ("did not", ~metrics["success"].bool())):
        n = int(rows.sum())
        if n:
            per = lambda m: float((m & rows.unsqueeze(1)).sum()) / n  # noqa: E731
            lines.append(f"  {name}: {n:3d} episodes, failures per episode: onto a full basket "
                         f"{per(failed & on_basket):.2f}, off every basket {per(failed & ~on_basket):.2f}; "
                         f"release point within δ_z of an earlier failure {per(catchable):.2f}")
    return lines


def metrics_of(run, batch) -> dict:
    """Per-episode metrics of a rollout, as ``ccdp eval`` measures them (DP*'s repeats: in action space)."""
    recipe = run.recipe
    feature = normalized_feature(recipe)
    z_norm = run.normalizers.key_feature
    if task_info(recipe.task).key_feature_dims(recipe.horizon.predict).get(feature) != z_norm.low.shape[-1]:
        z_norm = None
    return episode_metrics(batch, float(recipe.failures["delta_z"]), z_norm, feature,
                           implicit_scope=task_info(recipe.task).cls.implicit_scope)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", help="a trained run folder")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a sampling-side recipe override, as ccdp eval --set takes it; repeatable")
    parser.add_argument("--split", default="val", choices=["val", "test"])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--oracle", action="store_true",
                        help="roll out the exact avoidance target instead (a demonstrated chunk drawn uniformly, "
                             "rejected within δ_z of a failure; ccdp.evaluate.oracle) in the run's env")
    parser.add_argument("--noise-streams", type=int, default=1, metavar="K",
                        help="also roll the same scenarios out under K policy-noise streams (the protocol's "
                             "and K-1 others) and print the success of each, with mean ± std")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    run = with_sampling_overrides(load_run(args.run), args.set)
    recipe = run.recipe
    max_steps = int(recipe.eval["max_attempts"]) * int(getattr(task_info(recipe.task).cls, "chunks_per_attempt", 1))
    seed = policy_seed(args.seed, args.split)
    policy = oracle_policy(run, seed) if args.oracle else build_policy(run, seed=seed)
    env = make_eval_env(recipe, args.episodes, seed=args.seed, split=args.split)
    policy.reseed(seed)
    start = time.perf_counter()
    batch = collect_episodes(env, policy, max_steps)
    seconds = time.perf_counter() - start
    metrics = metrics_of(run, batch)
    wins, after = int(metrics["success"].sum()), int(metrics["after_failure"].sum())
    lo, hi = wilson_interval(wins, args.episodes)
    counted = int(metrics["implicit_counted"].sum())
    has_implicit = task_info(recipe.task).has_implicit_objective
    implicit = f"  implicit {int(metrics['implicit_ok'].sum()) / max(counted, 1):.2f}" if has_implicit else ""
    print(f"{args.run}{' (oracle)' if args.oracle else ''} {' '.join(args.set)}: success {wins / args.episodes:.2f} "
          f"[{lo:.2f}, {hi:.2f}]  attempts {float(metrics['attempts'].float().mean()):.2f}  "
          f"repeat {int(metrics['repeats'].sum()) / max(after, 1):.2f}{implicit}  "
          f"({args.episodes} {args.split} episodes, {seconds:.1f} s)")
    if recipe.task == "door_opening":
        log = env.base_env.scenario_log
        mechanisms = torch.tensor([int(log[i]["mechanism"]) for i in range(args.episodes)])
        print("\n".join(door_breakdown(run, batch, metrics, mechanisms)))
    if recipe.task == "reach2d":
        print("\n".join(reach2d_breakdown(batch, metrics, env.base_env.scenario_log)))
    if recipe.task == "object_packing":
        print("\n".join(packing_breakdown(batch, metrics, float(recipe.failures["delta_z"]),
                                           run.normalizers.key_feature)))
    env.close()
    if args.noise_streams > 1:
        rates = [wins / args.episodes] + [noise_stream_success(run, policy, args, max_steps, seed + STREAM_STRIDE * k)
                                          for k in range(1, args.noise_streams)]
        spread = torch.tensor(rates)
        print(f"  {args.noise_streams} policy-noise streams on these scenarios: {' '.join(f'{r:.2f}' for r in rates)}"
              f"  mean {float(spread.mean()):.3f} ± {float(spread.std()):.3f} (the first is the protocol's)")


STREAM_STRIDE = 7919  # policy seeds of the extra noise streams: the protocol's + 7919·k


def noise_stream_success(run, policy, args, max_steps: int, stream_seed: int) -> float:
    """Success over the same scenarios with the policy's noise drawn from ``stream_seed``."""
    env = make_eval_env(run.recipe, args.episodes, seed=args.seed, split=args.split)
    policy.reseed(stream_seed)
    batch = collect_episodes(env, policy, max_steps)
    env.close()
    return float(metrics_of(run, batch)["success"].float().mean())


if __name__ == "__main__":
    try:
        main()
    except CCDPError as error:
        raise SystemExit(f"error: {error}") from None
