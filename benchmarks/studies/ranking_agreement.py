"""Do an ε run and its velocity twin rank the same candidate chunks alike?

The candidates' likelihood ranking (``candidates: {keep: likely, expert: graph}``) scores each of a scene's K
chunks by the composed graph's denoising error (``ccdp.policy.candidates.DenoisingRank``). This rolls out run A
(an ε run) on ``--split``; every time A ranks a scene's candidates, the same chunks at the same conditions are also
scored by run B's composed graph (its velocity twin, answering ε through the map). It prints, over the ranked
scenes, the mean Spearman correlation of the two scores within a scene, and how often both keep the same chunk
(top-1 agreement), against the 1/K of two unrelated rankings.

    python benchmarks/studies/ranking_agreement.py runs/quick/door_opening/ccdp/seed0 \\
        runs/vel/door_opening/ccdp_velocity/seed0 [--episodes 50] [--split val]
"""

from __future__ import annotations

import argparse

import torch


def spearman(a: torch.Tensor, b: torch.Tensor) -> float:
    ra, rb = a.argsort().argsort().double(), b.argsort().argsort().double()
    return float(torch.corrcoef(torch.stack([ra, rb]))[0, 1])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run_a", help="the run that is rolled out (its ranking decides)")
    parser.add_argument("run_b", help="the run whose composed graph scores the same candidates")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--split", default="val", choices=["val", "test"])
    args = parser.parse_args(argv)
    from ccdp.evaluate.rollout import evaluate
    from ccdp.policy import candidates
    from ccdp.policy.assembly import build_policy
    from ccdp.runs.loading import load_run

    run_a, run_b = load_run(args.run_a), load_run(args.run_b)
    policy_b = build_policy(run_b)
    if policy_b.candidates is None or policy_b.candidates.rank is None:
        raise SystemExit(f"error: {args.run_b} ranks no candidates (candidates.keep: likely)")
    rank_b = policy_b.candidates.rank
    count = policy_b.candidates.count
    pairs: list[tuple[torch.Tensor, torch.Tensor]] = []
    forward = candidates.DenoisingRank.forward

    def spy(self, td, chunks):
        errors = forward(self, td, chunks)
        if self is not rank_b:
            with torch.no_grad():
                pairs.append((errors, forward(rank_b, td, chunks)))
        return errors

    candidates.DenoisingRank.forward = spy
    try:
        result = evaluate(run_a, args.episodes, seed=0, split=args.split, progress=False)
    finally:
        candidates.DenoisingRank.forward = forward
    a = torch.cat([p[0] for p in pairs]).reshape(-1, count)
    b = torch.cat([p[1] for p in pairs]).reshape(-1, count)
    rho = [spearman(x, y) for x, y in zip(a, b)]
    top1 = (a.argmin(1) == b.argmin(1)).double().mean().item()
    print(f"A {args.run_a} ({run_a.recipe.method}), B {args.run_b} ({run_b.recipe.method}); {args.split} split, "
          f"{args.episodes} episodes, A's success {result['success_rate']:.2f}")
    print(f"{a.shape[0]} ranked scenes of {count} candidates: Spearman within a scene {sum(rho) / len(rho):.2f} "
          f"(median {sorted(rho)[len(rho) // 2]:.2f}); the same chunk kept in {100 * top1:.0f} % "
          f"(unrelated rankings: {100 / count:.0f} %)")
    return 0


if __name__ == "__main__":
    torch.set_num_threads(1)
    raise SystemExit(main())
