"""Sampler correctors on an exact-score composition whose product is known: remaining-mode share and cost.

Four modes at (±0.5, ±0.5), σ = 0.1, exact scores; a prior uniform over the modes and three
recovery experts, expert i keeping 2.5 % on its failed mode i, composed as CCDP does
(ε̂ = ε_prior + Σ_i w (ε_rec_i − ε_prior), w = 1). The exact product puts 13/16 = 0.8125 on the
remaining mode. For plain DDPM, SMC with K = 1, 4, 8, 16, 32 particles and Langevin
(S = 1, 2, 4; c = 0.1) this prints the remaining-mode share (± its standard error) and the wall
time relative to plain DDPM (fastest of ``--repeats``), measured in this one run (same machine,
same thread count). The ε here is cheap and exact; with a network ε the cost of SMC is about
K times that of plain sampling (K times the rows per call), and Langevin's 1 + S calls per step.

    python benchmarks/studies/correctors.py [--scenes 2000] [--steps 100] [--threads 1] [--repeats 3]
"""

from __future__ import annotations

import argparse
import math
import time

import torch
from tensordict import TensorDict

from ccdp.diffusion import DDPMSampler, LangevinCorrector, NoiseSchedule, SMCCorrector
from ccdp.diffusion.exact import ComposedMixtureEps

MEANS = torch.tensor([[0.5, 0.5], [-0.5, 0.5], [-0.5, -0.5], [0.5, -0.5]], dtype=torch.float64)
SIGMA = 0.1
REMAINING = 3


def ccdp_composition(schedule: NoiseSchedule, w: float = 1.0) -> ComposedMixtureEps:
    """The prior (uniform over the modes) and three recovery experts, composed as CCDP does."""
    prior = torch.full((4,), 0.25, dtype=torch.float64)
    recovery = [torch.tensor([0.025 if m == i else 0.325 for m in range(4)], dtype=torch.float64) for i in range(3)]
    return ComposedMixtureEps([(1 - 3 * w, prior)] + [(w, r) for r in recovery], schedule, MEANS, SIGMA)


def remaining_share(x: torch.Tensor) -> float:
    nearest = torch.cdist(x.reshape(x.shape[0], -1).double(), MEANS).argmin(-1)
    return float((nearest == REMAINING).double().mean())


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenes", type=int, default=2000, help="scenes (one returned sample each) per sampler")
    parser.add_argument("--steps", type=int, default=100, help="T of the cosine schedule (DDPM visits all)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=3, help="timings: the fastest of this many runs")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    schedule = NoiseSchedule.cosine(args.steps)
    exact = 1 / (1 + 3 / 13)
    samplers = [("plain DDPM", None)]
    samplers += [(f"SMC K={K}", SMCCorrector(K, 0.5)) for K in (1, 4, 8, 16, 32)]
    samplers += [(f"Langevin S={S} c=0.1", LangevinCorrector(S, 0.1)) for S in (1, 2, 4)]
    print(f"exact product: remaining-mode share {exact:.4f}; {args.scenes} scenes, DDPM T={args.steps}, "
          f"{args.threads} thread(s)")
    print(f"{'sampler':<22}{'share':>8}{'± SE':>8}{'ε calls':>9}{'rows':>8}{'seconds':>9}{'× plain':>9}")
    plain_time = None
    for name, corrector in samplers:
        module = ccdp_composition(schedule)
        sampler = DDPMSampler(schedule, clip_x0=None, corrector=corrector)
        seconds = math.inf
        for _ in range(max(1, args.repeats)):
            module.calls = 0
            start = time.perf_counter()
            x = sampler.sample(module, TensorDict({}, batch_size=[args.scenes]), (1, 2),
                               generator=torch.Generator().manual_seed(args.seed))
            seconds = min(seconds, time.perf_counter() - start)
        plain_time = plain_time or seconds
        share = remaining_share(x)
        se = math.sqrt(share * (1 - share) / args.scenes)
        rows = args.scenes * (corrector.particles if corrector is not None else 1)
        print(f"{name:<22}{share:>8.3f}{se:>8.3f}{module.calls:>9}{rows:>8}{seconds:>9.2f}{seconds / plain_time:>9.1f}")


if __name__ == "__main__":
    main()
