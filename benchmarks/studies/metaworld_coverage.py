"""How much of a Meta-World task's goal range a trained run covers: chunks sampled from the start pose of
``--scenes`` scenarios (or, with ``--after K``, from where K of the policy's own attempts left the scenes that
are still unsolved), their last waypoints (where the hand ends) against uniform goals.

Prints the share of ``--goals`` uniform goals within the success radius of some sampled end, the same share for
the demonstrations' ends and for as many uniform points as samples, and the ends' spread per axis.

    python benchmarks/studies/metaworld_coverage.py RUN [--scenes 250] [--draws 2] [--split val] [--after K]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run")
    parser.add_argument("--scenes", type=int, default=250)
    parser.add_argument("--draws", type=int, default=2, help="chunks sampled per scene")
    parser.add_argument("--goals", type=int, default=2000)
    parser.add_argument("--split", default="val", choices=["val", "test"])
    parser.add_argument("--after", type=int, default=0, help="sample after this many of the policy's attempts")
    args = parser.parse_args(argv)
    from ccdp.demos.dataset import load_demos
    from ccdp.policy.policy import CCDPPolicy
    from ccdp.runs.loading import load_run
    from ccdp.tasks import make_env, task_class

    task = load_run(args.run).recipe.task
    cls = task_class(task)
    policy = CCDPPolicy.from_run(args.run, device="cpu")
    env = make_env(task, batch_size=args.scenes, seed=0, split=args.split)
    td = env.reset()
    policy.reset()
    open_ = np.ones(args.scenes, dtype=bool)
    with torch.no_grad():
        for _ in range(args.after):  # the policy's own attempts (DP's graph ignores the failures)
            td = env.step(policy(td))["next"]
            open_ &= ~td["done"].view(-1).numpy()
        ends = np.concatenate([policy(td.clone())["action_chunk"][open_, -1, :3].numpy() for _ in range(args.draws)])
    starts = td["observation"][open_, :3].numpy()
    low, high = cls.goal_range()
    rng = np.random.default_rng(1)
    goals = rng.uniform(low, high, (args.goals, 3))
    radius = cls.success_radius

    def covered(points: np.ndarray) -> float:
        return float(((((goals[:, None] - points[None]) ** 2).sum(-1) <= radius ** 2).any(1)).mean())

    demos, _ = load_demos(f"{args.run}/demos")
    uniform = rng.uniform(low, high, (len(ends), 3))
    print(f"{task}: share of {args.goals} uniform goals within {radius} of a sampled end")
    where = "the start pose" if not args.after else f"where {args.after} attempts left {open_.sum()} unsolved scenes"
    print(f"  policy, {len(ends)} chunks from {where}: {covered(ends):.3f}")
    print(f"  the {len(demos)} demonstrations' ends:           {covered(demos['action_chunk'][:, -1, :3].numpy()):.3f}")
    print(f"  {len(ends)} uniform points:                      {covered(uniform):.3f}")
    print(f"  ends' std per axis {ends.std(0).round(3)} (uniform {uniform.std(0).round(3)}), inside the goal range "
          f"{float(((ends >= low) & (ends <= high)).all(1).mean()):.2f}; mean distance from the start "
          f"{float(np.linalg.norm(ends - np.tile(starts, (args.draws, 1)), axis=1).mean()):.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
