"""Adaptive weights on an exact-score composition whose product is known: how far each sample lands from it.

Four modes at (±0.5, ±0.5), σ = 0.1, exact scores (``ccdp.diffusion.exact.MixtureExpert``). A prior uniform
over the modes and a recovery expert that keeps 2.5 % on the mode nearest its failure, composed by the real
composer as a CCDP recipe does::

    graph: {base: prior, terms: [{expert: recovery, foreach: failures, weight: W}]}

with the three failures recorded at modes 0, 1, 2. The product these weights describe, p_prior ·
Π_i (p_rec_i / p_prior)^w at w = 1, puts 13/16 = 0.8125 on the remaining mode and 1/16 on each failed one,
each mode keeping its N(μ, σ² I) shape. A linear ε-sum is the score of the product of the *noised*
densities, not of the noised product, so a fixed weight under-steers (the corrector study,
``correctors.py``). For each weight W (fixed, or ``{adaptive: norm, ...}``) and sampler this prints the
remaining-mode share (± its standard error), the total-variation distance of the four mode shares from the
exact product's, the within-mode spread relative to σ (1 = the product's), and the ε calls per sample.

    python benchmarks/studies/adaptive_weights.py [--scenes 2000] [--threads 1]
"""

from __future__ import annotations

import argparse
import math

import torch
from tensordict import TensorDict

from ccdp import keys
from ccdp.composers import compose
from ccdp.diffusion import build_sampler
from ccdp.diffusion.exact import MixtureExpert
from ccdp.diffusion.schedule import NoiseSchedule

MEANS = torch.tensor([[0.5, 0.5], [-0.5, 0.5], [-0.5, -0.5], [0.5, -0.5]], dtype=torch.float64)
SIGMA = 0.1
KEEP = 0.025
FAILED = (0, 1, 2)
REMAINING = 3

WEIGHTS = [
    ("fixed 1 (the recipe)", 1.0),
    ("fixed 1.5", 1.5),
    ("fixed 2", 2.0),
    ("fixed 3", 3.0),
    ("norm ratio 0.5 cap 4", {"adaptive": "norm", "ratio": 0.5, "cap": 4.0}),
    ("norm ratio 1 cap 4", {"adaptive": "norm", "ratio": 1.0, "cap": 4.0}),
    ("norm ratio 1 cap 8", {"adaptive": "norm", "ratio": 1.0, "cap": 8.0}),
    ("norm ratio 1 floor 1 cap 4", {"adaptive": "norm", "ratio": 1.0, "floor": 1.0, "cap": 4.0}),
    ("norm ratio 0.5 floor 1 cap 8", {"adaptive": "norm", "ratio": 0.5, "floor": 1.0, "cap": 8.0}),
    ("norm ratio 0.25 cap 1 (clip)", {"adaptive": "norm", "ratio": 0.25, "cap": 1.0}),
]
SAMPLERS = [("DDPM 100", {"type": "ddpm"}), ("DPM-Solver++ SDE 16", {"type": "dpm_solver", "steps": 16, "sde": True}),
            ("DPM-Solver++ ODE 16", {"type": "dpm_solver", "steps": 16})]


def exact_shares(w: float = 1.0) -> torch.Tensor:
    """The mode shares of p_prior · Π_i (p_rec_i / p_prior)^w (modes apart: each keeps its N(μ, σ² I))."""
    prior = torch.full((4,), 0.25, dtype=torch.float64)
    log = prior.log().clone()
    for failed in FAILED:
        rec = torch.full((4,), (1 - KEEP) / 3, dtype=torch.float64)
        rec[failed] = KEEP
        log += w * (rec.log() - prior.log())
    return torch.softmax(log, 0)


def measure(x: torch.Tensor) -> tuple[torch.Tensor, float]:
    """(mode shares [4], within-mode RMS distance / (σ √D)) of samples x [N, ..., 2]."""
    flat = x.reshape(x.shape[0], -1).double()
    nearest = torch.cdist(flat, MEANS).argmin(-1)
    shares = torch.bincount(nearest, minlength=4).double() / flat.shape[0]
    spread = (flat - MEANS[nearest]).square().sum(-1).mean().sqrt() / (SIGMA * math.sqrt(2))
    return shares, float(spread)


def distance(weight, sampler_spec: dict, scenes: int = 2000, train_steps: int = 100, seed: int = 0):
    """(mode shares [4], TV from the exact product's shares, within-mode spread / σ, ε calls per sample) of
    ``scenes`` samples drawn under the recovery term's ``weight`` with the sampler ``sampler_spec``."""
    schedule = NoiseSchedule.cosine(train_steps)
    prior = MixtureExpert(schedule, MEANS, SIGMA, weights=torch.full((4,), 0.25, dtype=torch.float64), name="prior")
    recovery = MixtureExpert(schedule, MEANS, SIGMA, failure_keep=KEEP, name="recovery")
    graph = {"base": "prior", "terms": [{"expert": "recovery", "foreach": "failures", "weight": weight}]}
    module = compose(graph, {"prior": prior, "recovery": recovery}, num_train_steps=train_steps)
    failures = {"features": MEANS[list(FAILED)].float().expand(scenes, -1, -1).clone(),
                "mask": torch.ones(scenes, len(FAILED), dtype=torch.bool)}
    sampler = build_sampler({**sampler_spec, "clip_x0": None}, schedule)
    td = TensorDict({keys.FAILURES: failures}, batch_size=[scenes])
    x = sampler.sample(module, td, (1, 2), generator=torch.Generator().manual_seed(seed))
    shares, spread = measure(x)
    tv = 0.5 * float((shares - exact_shares()).abs().sum())
    return shares, tv, spread, prior.calls + len(FAILED) * recovery.calls


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenes", type=int, default=2000, help="samples per (weight, sampler)")
    parser.add_argument("--train-steps", type=int, default=100, help="T of the cosine schedule")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    exact = exact_shares()
    print(f"exact product (w = 1): remaining-mode share {exact[REMAINING]:.4f}, spread 1.00; {args.scenes} "
          f"scenes, {args.threads} thread(s)")
    print(f"{'sampler':<21}{'weight':<30}{'share':>7}{'± SE':>7}{'TV':>7}{'spread':>8}{'ε/sample':>10}")
    for sampler_name, sampler_spec in SAMPLERS:
        for weight_name, weight in WEIGHTS:
            shares, tv, spread, calls = distance(weight, sampler_spec, args.scenes, args.train_steps, args.seed)
            share = float(shares[REMAINING])
            se = math.sqrt(share * (1 - share) / args.scenes)
            print(f"{sampler_name:<21}{weight_name:<30}{share:>7.3f}{se:>7.3f}{tv:>7.3f}{spread:>8.2f}{calls:>10}")


if __name__ == "__main__":
    main()
