"""Searchers with Meta-World's own scripted expert as their hands: what a Meta-World task allows when the
experts are perfect, on the real physics (not the goal geometry of ``ideal_search.goal_box_curves``).

Each attempt picks a goal and hands it to Meta-World's scripted expert (``MetaWorldTask.expert_chunk``: its
waypoints toward that goal), which the task then executes as it executes a policy's chunk, attempt after
attempt with no reset. The goals are drawn from the demonstrated goals (the ``scenario`` of a ccdp dataset of
the task, or, without one, Meta-World's goal range):

- ``random``: uniformly, failures ignored: DP with perfect experts;
- ``exact``: uniformly, redrawn while within ``--radius`` (default: the task's success radius) of where a
  failed attempt ended: the exact avoidance target, CCDP with perfect experts and a perfect recovery term.

Against a trained run's test figure it separates the experts from the task: a policy below ``random`` loses in
its experts. Prints success by attempt and the mean attempts, with Wilson 95 % intervals, for the test split.

    python benchmarks/studies/metaworld_search.py metaworld_reach [--episodes 100] [--demos DIR] [--split test]
    python benchmarks/studies/metaworld_search.py metaworld_push --recovery 3   # the expert after wrong attempts
    python benchmarks/studies/metaworld_search.py metaworld_push --recovery 3 --closed-loop 500   # … run closed loop
    python benchmarks/studies/metaworld_search.py metaworld_push --recovery 1 --closed-loop 400 --retreat on
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch


def search(task: str, searcher: str, goals: np.ndarray, episodes: int, split: str, seed: int, radius: float,
           batch: int = 25) -> tuple[np.ndarray, np.ndarray]:
    """Run ``searcher`` over ``episodes`` scenarios of ``split``; returns (attempts used, success) per episode."""
    from ccdp.tasks import make_env, task_class

    cls = task_class(task)
    rng = np.random.default_rng(seed)
    attempts, success = [], []
    for first in range(0, episodes, batch):
        B = min(batch, episodes - first)
        env = make_env(task, batch_size=B, seed=seed, split=split, first_episode=first)
        td = env.reset()
        failed: list[list[np.ndarray]] = [[] for _ in range(B)]
        done = np.zeros(B, dtype=bool)
        used = np.zeros(B, dtype=np.int64)
        won = np.zeros(B, dtype=bool)
        for _ in range(cls.default_budget):
            chunks = np.zeros((B, cls.default_predict, cls.action_dim), dtype=np.float32)
            for i in range(B):
                pick = goals[rng.integers(len(goals))]
                if searcher == "exact" and failed[i]:
                    draws = goals[rng.integers(len(goals), size=256)]
                    free = (((draws[:, None] - np.asarray(failed[i])[None]) ** 2).sum(-1) > radius ** 2).all(1)
                    pick = draws[int(np.argmax(free))] if free.any() else draws[0]
                chunks[i] = env.expert_chunk(i, pick, cls.default_predict) if not done[i] else chunks[i]
            nxt = env.step(td.set("action", torch.as_tensor(chunks)))["next"]
            for i in range(B):
                if done[i]:
                    continue
                used[i] += 1
                if bool(nxt["success"][i]):
                    won[i] = done[i] = True
                else:
                    failed[i].append(nxt["final_state"][i].numpy().astype(np.float64))
            done |= nxt["done"].view(-1).numpy()
            td = nxt
            if done.all():
                break
        attempts.extend(used.tolist())
        success.extend(won.tolist())
    return np.asarray(attempts), np.asarray(success)


def expert_recovery(task: str, wrong: int, scenes: int = 20, split: str = "test", seed: int = 0,
                    closed_loop: int | None = None, retreat: bool | None = None) -> list[tuple[int, int]]:
    """After 0 … ``wrong`` attempts toward decoy goals (the expert's own chunks), does the expert's chunk toward
    the true goal succeed? With ``closed_loop`` = K, instead: does Meta-World's expert itself, run closed loop
    for K env steps toward the true goal (every step, not one tracked chunk), succeed? Returns (successes, scenes
    still open) for each count of wrong attempts. ``retreat``: the task argument (None: the task's default)."""
    from ccdp.tasks import make_env, task_class

    predict = task_class(task).default_predict
    rng = np.random.default_rng(seed)
    counts = []
    for fails in range(wrong + 1):
        env = make_env(task, batch_size=scenes, seed=seed, split=split,
                       **({} if retreat is None else {"retreat": retreat}))
        td = env.reset()
        for _ in range(fails):
            chunks = np.stack([env.expert_chunk(i, env._decoy_goal(rng, env.gym_env(i)._target_pos.copy()), predict)
                               for i in range(scenes)])
            td = env.step(td.set("action", torch.as_tensor(chunks, dtype=torch.float32)))["next"]
        open_ = ~td["done"].view(-1)
        if closed_loop is not None:
            won = [_expert_closed_loop(env, i, closed_loop) for i in range(scenes)]
            counts.append((int((torch.as_tensor(won) & open_).sum()), int(open_.sum())))
            continue
        chunks = np.stack([env.expert_chunk(i, env.gym_env(i)._target_pos.copy(), predict) for i in range(scenes)])
        nxt = env.step(td.set("action", torch.as_tensor(chunks, dtype=torch.float32)))["next"]
        counts.append((int((nxt["success"].view(-1) & open_).sum()), int(open_.sum())))
    return counts


def _expert_closed_loop(env, i: int, steps: int) -> bool:
    """Meta-World's scripted expert, given the true goal, for ``steps`` env steps on scene ``i``'s raw env."""
    from metaworld import policies

    policy, raw = getattr(policies, env.expert)(), env.gym_env(i)
    obs = env.expert_observation(i)
    for _ in range(steps):
        obs, _, _, _, info = raw.step(policy.get_action(obs))
        obs = obs.copy()
        obs[-3:] = raw._target_pos
        if info["success"]:
            return True
    return False


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("task", help="a Meta-World task, e.g. metaworld_reach")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--split", default="test", choices=["val", "test"])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--demos", help="a ccdp dataset of the task: its scenario goals are the demonstrated goals")
    parser.add_argument("--radius", type=float, help="the exact searcher's hole (default: the success radius)")
    parser.add_argument("--recovery", type=int, metavar="N", help="instead: does the expert reach the true goal "
                        "after 0 … N wrong attempts (20 scenes)?")
    parser.add_argument("--closed-loop", type=int, metavar="K", help="with --recovery: the expert run closed "
                        "loop for K env steps instead of its tracked chunk")
    parser.add_argument("--retreat", choices=["on", "off"], help="with --recovery: the hand returns to its rest "
                        "pose after each wrong attempt, or stays (default: the task's own setting)")
    args = parser.parse_args(argv)
    if args.recovery is not None:
        for fails, (won, open_) in enumerate(expert_recovery(args.task, args.recovery, split=args.split,
                                                                  closed_loop=args.closed_loop,
                                                                  retreat=None if args.retreat is None
                                                                  else args.retreat == "on")):
            how = f"closed loop for {args.closed_loop} steps" if args.closed_loop else "its chunk"
            print(f"{args.task}: after {fails} wrong attempts the expert ({how}) reaches the true goal in "
                  f"{won} / {open_}")
        return 0
    from ccdp.evaluate.metrics import wilson_interval
    from ccdp.tasks import task_class

    cls = task_class(args.task)
    if args.demos:
        from ccdp.demos.dataset import load_demos

        data, _ = load_demos(args.demos, task=args.task)
        goals = data["scenario", "goal"].numpy().astype(np.float64)
    else:
        from ccdp.tasks.metaworld.tasks import MetaWorldTask  # noqa: F401

        low, high = cls.goal_range()
        goals = np.random.default_rng(12345).uniform(low, high, (5000, 3))
    radius = cls.success_radius if args.radius is None else args.radius
    print(f"{args.task}: {args.episodes} {args.split} scenarios, budget {cls.default_budget}, hole radius {radius}")
    for searcher in ("random", "exact"):
        start = time.perf_counter()
        used, won = search(args.task, searcher, goals, args.episodes, args.split, args.seed, radius)
        lo, hi = wilson_interval(int(won.sum()), len(won))
        print(f"  {searcher:7s} success {won.mean():.2f} [{lo:.2f}, {hi:.2f}]  attempts {used.mean():.2f}  "
              f"by attempt {[round(float((won & (used <= k)).mean()), 2) for k in range(1, cls.default_budget + 1)]}"
              f"  ({time.perf_counter() - start:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
