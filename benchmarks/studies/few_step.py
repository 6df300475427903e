"""Few-step samplers on an exact-score composition: does sampling at 1-16 steps keep the composed product?

The geometry and composition of ``correctors.py``: four modes at (±0.5, ±0.5), σ = 0.1, exact scores, a prior
uniform over the modes and three recovery experts each keeping 2.5 % on its failed mode, composed as CCDP does
(w = 1). The exact product puts 13/16 on the remaining mode; what a sampler of the composed ε reaches is its
own figure (plain 100-step DDPM does not reach the product either: the sum of the experts' ε is not the
product's ε at the noisier levels). For DDPM (100 steps), and at 1, 2, 4, 8, 16 and 100 steps DDIM (η = 0 and
η = 1), DPM-Solver++(2M) and its stochastic variant (SDE), this prints the remaining-mode share with its standard error, its difference from 100-step
DDPM's, and the ε evaluations per sample. One run, one seed; the shares of different samplers come from
different noise.

    python benchmarks/studies/few_step.py [--scenes 4000] [--steps 1,2,4,8,16,100]
"""

from __future__ import annotations

import argparse
import math

import torch
from tensordict import TensorDict

from ccdp.diffusion import DDIMSampler, DDPMSampler, DPMSolverSampler, NoiseSchedule
from correctors import ccdp_composition, remaining_share


def share(sampler, schedule: NoiseSchedule, scenes: int, seed: int) -> tuple[float, int]:
    module = ccdp_composition(schedule)
    x = sampler.sample(module, TensorDict({}, batch_size=[scenes]), (2,), generator=torch.Generator().manual_seed(seed))
    return remaining_share(x), sampler.last_evaluations


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenes", type=int, default=4000, help="samples per sampler")
    parser.add_argument("--steps", default="1,2,4,8,16,100", help="sampling steps to sweep (comma-separated)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    schedule = NoiseSchedule.cosine(100)
    se = lambda p: math.sqrt(p * (1 - p) / args.scenes)  # noqa: E731
    reference, _ = share(DDPMSampler(schedule), schedule, args.scenes, args.seed)
    print(f"exact product 0.8125; DDPM 100 steps {reference:.3f} ± {se(reference):.3f}; {args.scenes} samples each")
    print(f"{'sampler':<26}{'ε calls':>8}{'share':>8}{'± SE':>7}{'− DDPM':>8}")
    for steps in [int(s) for s in args.steps.split(",")]:
        order = min(2, steps)
        rows = [(f"DDIM η=0 {steps}", DDIMSampler(schedule, steps=steps)),
                (f"DPM-Solver++(2M) {steps}", DPMSolverSampler(schedule, steps=steps, order=order)),
                (f"DDIM η=1 {steps}", DDIMSampler(schedule, steps=steps, eta=1.0)),
                (f"SDE-DPM-Solver++(2M) {steps}", DPMSolverSampler(schedule, steps=steps, order=order, sde=True))]
        for name, sampler in rows:
            value, calls = share(sampler, schedule, args.scenes, args.seed)
            print(f"{name:<26}{calls:>8}{value:>8.3f}{se(value):>7.3f}{value - reference:>+8.3f}")


if __name__ == "__main__":
    main()
