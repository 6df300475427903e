"""Cost of candidate chunks (recipe ``candidates``, ccdp/candidates.py) relative to one plain chunk.

One action chunk per call, end to end (a ``CCDPPolicy``: every denoising step, un-normalizing, clipping,
and with candidates the rejection and the ranking), with door opening's shapes (chunk 8 x 3, observation 6,
history 18, z = the chunk) and the paper's CCDP graph of [256, 512, 1024] MLP experts (as
``benchmarks/composition.py``), N = 2 recorded failures in every scene: plain CCDP, and CCDP drawing K
candidates per scene, keeping the first clear one (``keep: first``) or the most likely under the composed
graph (``keep: likely, expert: graph``). DP (one expert on [observation, history]) for scale. Timed
round-robin in the same repetitions; medians; ratios to plain CCDP.

    python benchmarks/candidates.py [--repeats 10] [--threads 1] [--batches 1 100] [--counts 4 8 16] [--clock wall|cpu]

``--clock cpu`` times this thread's CPU time (for a loaded machine, with --threads 1).
"""

from __future__ import annotations

import argparse

import torch

from ccdp.policy.candidates import CandidateSelector, DenoisingRank
from ccdp.experts import Normalizer

import composition
from composition import CLOCKS, GRAPH, build, make_policy, make_td, measure_round_robin  # noqa: E402 (benchmarks/)

ACTION_SHAPE, OBS_DIM, HISTORY_DIM, FAILURES = (8, 3), 6, 18, 2


def with_candidates(policy, count: int, keep: str, z_dim: int):
    unit = Normalizer(z_dim).fit(torch.stack([-torch.ones(z_dim), torch.ones(z_dim)]))
    rank = DenoisingRank(policy.eps, policy.sampler.schedule.alphas_cumprod) if keep == "likely" else None
    policy.candidates = CandidateSelector(count, 0.3, lambda chunks: chunks.flatten(1), unit, keep=keep, rank=rank)
    return policy


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 100])
    parser.add_argument("--counts", type=int, nargs="+", default=[4, 8, 16])
    parser.add_argument("--clock", choices=sorted(CLOCKS), default="wall")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    composition.clock = CLOCKS[args.clock]
    device = torch.device("cpu")
    experts, z_dim = build(ACTION_SHAPE, OBS_DIM, HISTORY_DIM, device)
    sampler = {"type": "ddpm"}
    policies = {"DP": make_policy("policy", experts, ACTION_SHAPE, sampler, device),
                "CCDP": make_policy(GRAPH, experts, ACTION_SHAPE, sampler, device)}
    for count in args.counts:
        for keep in ("first", "likely"):
            policies[f"CCDP, K={count}, {keep}"] = with_candidates(
                make_policy(GRAPH, experts, ACTION_SHAPE, sampler, device), count, keep, z_dim)
    print(f"one chunk, DDPM 100 steps, MLP experts [256, 512, 1024], N = {FAILURES} failures, "
          f"{args.threads} thread(s), {args.clock} clock; medians of {args.repeats} round-robin repetitions")
    for batch in args.batches:
        td = make_td(batch, FAILURES, ACTION_SHAPE, OBS_DIM, HISTORY_DIM, z_dim, device)
        fns = {name: (lambda p=p: p(td.clone())) for name, p in policies.items()}
        times = measure_round_robin(fns, args.repeats, warmup=1, budget_s=120.0, device=device)
        print(f"\nbatch {batch}: plain CCDP {times['CCDP'] * 1e3:.1f} ms per chunk, DP {times['DP'] * 1e3:.1f} ms")
        for name, seconds in times.items():
            print(f"  {name:<22} {seconds / times['CCDP']:>6.2f}x plain CCDP")


if __name__ == "__main__":
    main()
