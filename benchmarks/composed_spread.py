"""Does the composed sampler of a trained run avoid N recorded failures, or collapse?

For a run whose key feature is the action chunk (button_pressing, reach2d, door_opening),
this samples the run's own policy (``ccdp.evaluation.build_policy``: the recipe's graph and
sampler) at the scenes' first observations with N failures drawn uniformly in the action
bounds, for N in ``--failures``, and prints

- near: the share of sampled chunks whose first waypoint lies within ``--radius`` (raw action
  units) of one of the N failures, beside the same share for uniform samples (what a sampler
  that ignores the failures, over a uniform demonstration distribution, would give);
- spread: the standard deviation of the sampled first waypoints per action dimension (uniform
  over [-0.5, 0.5] gives 0.29): a spread that shrinks with N means the failure terms pull the
  samples together instead of carving holes.

    python benchmarks/composed_spread.py RUN [--radius 0.2] [--samples 256]
"""

from __future__ import annotations

import argparse

import torch
from tensordict import TensorDict

from ccdp import keys
from ccdp.run import build_policy, load_run
from ccdp.tasks import make_env, task_info


def near_share(points: torch.Tensor, failures: torch.Tensor, radius: float) -> float:
    """Share of ``points`` [M, d] within ``radius`` of any of ``failures`` [M, N, d]."""
    return float(((points.unsqueeze(1) - failures).norm(dim=-1).min(1).values < radius).float().mean())


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", help="a trained run folder (ccdp train / run)")
    parser.add_argument("--radius", type=float, default=0.2, help="near: within this distance, raw action units")
    parser.add_argument("--samples", type=int, default=256, help="chunks sampled per N")
    parser.add_argument("--failures", type=int, nargs="+", default=[0, 1, 2, 4, 8, 16, 30])
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)

    run = load_run(args.run)
    if run.recipe.failures["feature"] != "action":
        parser.error(f"{args.run}: key feature {run.recipe.failures['feature']!r}; this probe needs 'action'")
    policy = build_policy(run, seed=0)
    low, high = (torch.as_tensor(b, dtype=torch.float32) for b in task_info(run.recipe.task).action_bounds)
    L, M = run.recipe.horizon.predict, args.samples
    first = make_env(run.recipe.task, batch_size=M, seed=args.seed, split="val").reset()
    g = torch.Generator().manual_seed(args.seed)
    print(f"{args.run}: {policy.eps.formula()}")
    print(f"{'N':>3} | {'near':>6} {'uniform':>8} | spread per action dimension")
    for n in args.failures:
        width = max(n, 1)
        failed = low + (high - low) * torch.rand(M, width, L, low.numel(), generator=g)  # raw chunks
        mask = torch.zeros(M, width, dtype=torch.bool)
        mask[:, :n] = True
        # as FailureMemory records them: raw key features (env units); each expert normalizes its own conditions
        features = failed.reshape(M, width, -1)
        td = TensorDict({keys.FAILURE_FEATURES: features, keys.FAILURE_MASK: mask}, batch_size=[M])
        for key in policy.in_keys:
            if key not in (keys.FAILURE_FEATURES, keys.FAILURE_MASK):
                td[key] = first[key]
        chunk = policy(td)[keys.ACTION_CHUNK]
        points, uniform = chunk[:, 0], low + (high - low) * torch.rand(M, low.numel(), generator=g)
        if n:
            near = f"{near_share(points, failed[:, :n, 0], args.radius):>6.3f} " \
                   f"{near_share(uniform, failed[:, :n, 0], args.radius):>8.3f}"
        else:
            near = f"{'—':>6} {'—':>8}"
        spread = " ".join(f"{s:.3f}" for s in points.std(0).tolist())
        print(f"{n:>3} | {near} | {spread}")


if __name__ == "__main__":
    main()
