"""Sampler correctors on an exact-score composition whose product is known: remaining-mode share and cost.

Four modes at (±0.5, ±0.5), σ = 0.1, exact scores; a prior uniform over the modes and three
recovery experts, expert i keeping 2.5 % on its failed mode i, composed as CCDP does
(ε̂ = ε_prior + Σ_i w (ε_rec_i − ε_prior), w = 1). The exact product puts 13/16 = 0.8125 on the
remaining mode. For plain DDPM, SMC with K = 1, 4, 8, 16, 32 particles and Langevin
(S = 1, 2, 4; c = 0.1) this prints the remaining-mode share (± its standard error) and the wall
time relative to plain DDPM (fastest of ``--repeats``), measured in this one run (same machine,
same thread count). The ε here is cheap and exact; with a network ε the cost of SMC is about
K times that of plain sampling (K times the rows per call), and Langevin's 1 + S calls per step.

    python benchmarks/correctors.py [--scenes 2000] [--steps 100] [--threads 1] [--repeats 3]
"""

from __future__ import annotations

import argparse
import math
import time

import torch
from tensordict import TensorDict

from ccdp import keys
from ccdp.diffusion import DDPMSampler, LangevinCorrector, NoiseSchedule, SMCCorrector

MEANS = torch.tensor([[0.5, 0.5], [-0.5, 0.5], [-0.5, -0.5], [0.5, -0.5]], dtype=torch.float64)
SIGMA = 0.1
REMAINING = 3


def mixture_eps(x, alpha_bar, weights):
    ab = alpha_bar.reshape(-1, 1)
    v = ab * SIGMA**2 + 1 - ab
    log_r = weights.log() - (x.unsqueeze(1) - ab.sqrt().unsqueeze(1) * MEANS).square().sum(-1) / (2 * v)
    return (1 - ab).sqrt() / v * (x - ab.sqrt() * (torch.softmax(log_r, -1) @ MEANS))


class ComposedMixtureEps:
    """ε̂ = Σ γ_i ε_i under keys.EPS and Σ γ_i ‖ε_i‖² under keys.EPS_MIX_SQNORM (what ComposedEps reports)."""

    def __init__(self, schedule, w=1.0):
        prior = torch.full((4,), 0.25, dtype=torch.float64)
        recovery = [torch.tensor([0.025 if m == i else 0.325 for m in range(4)], dtype=torch.float64) for i in range(3)]
        self.experts = [(1 - 3 * w, prior)] + [(w, r) for r in recovery]
        self.schedule = schedule
        self.calls = 0

    def __call__(self, td):
        self.calls += 1
        x = td.get(keys.NOISY_ACTION)
        flat = x.reshape(x.shape[0], -1).double()
        alpha_bar = self.schedule.alpha_bar(td.get(keys.TIMESTEP))
        eps = [(g, mixture_eps(flat, alpha_bar, w)) for g, w in self.experts]
        td.set(keys.EPS, sum(g * e for g, e in eps).reshape(x.shape).to(x.dtype))
        td.set(keys.EPS_MIX_SQNORM, sum(g * e.square().sum(-1) for g, e in eps).to(x.dtype))
        return td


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
        module = ComposedMixtureEps(schedule)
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
