"""DDIM (Song et al. 2021): its visited timesteps, per-step coefficients and update.

The loop, the guards and the coefficient table are :class:`ccdp.diffusion.sampler_base.Sampler`'s.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch

from ccdp.diffusion.sampler_base import Sampler
from ccdp.diffusion.schedule import NoiseSchedule


def evenly_spaced(schedule: NoiseSchedule, steps: int) -> torch.Tensor:
    """``steps`` of the T training timesteps, ``linspace(T-1, 0, steps).round()`` (long, descending)."""
    last = schedule.num_steps - 1
    return torch.linspace(last, 0, steps, dtype=torch.float64).round().long().to(schedule.betas.device)


def timestep_before(grid: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """The timestep of the descending ``grid`` visited before (above) each ``t``; −2 where ``t`` is the first."""
    grid = grid.to(t.device)
    index = (grid[:, None] == t.reshape(1, -1)).long().argmax(0)
    return torch.where(index > 0, grid[(index - 1).clamp(min=0)], torch.full_like(index, -2)).reshape(t.shape)

if TYPE_CHECKING:
    from ccdp.diffusion.correctors import Corrector


class DDIMSampler(Sampler):
    """DDIM of Song et al. 2021, eq. 12, over `steps` of the T training timesteps.

        x_prev = sqrt(ᾱ_prev) x̂0 + sqrt(1 - ᾱ_prev - σ_t²) ε + σ_t z,
        σ_t(η) = η sqrt((1 - ᾱ_prev) / (1 - ᾱ_t)) sqrt(1 - ᾱ_t / ᾱ_prev).

    η = 0 is deterministic (the `noise` argument is ignored and nothing is drawn);
    η = 1 is DDPM-like. Timesteps: ``linspace(T-1, 0, steps).round()``, so the first
    step starts at the noisiest training timestep, the last lands on t = 0 and then
    on the clean sample, and ``steps = T`` visits every timestep.
    """

    def __init__(self, schedule: NoiseSchedule, steps: int = 10, eta: float = 0.0, clip_x0: float | None = 1.0,
                 corrector: "Corrector | None" = None):
        super().__init__(schedule, clip_x0)
        if not 1 <= steps <= schedule.num_steps:
            raise ValueError(f"steps must lie in [1, {schedule.num_steps}] (the schedule's T), got {steps}")
        if not eta >= 0:
            raise ValueError(f"eta must be >= 0, got {eta}")
        self.steps = int(steps)
        self.eta = float(eta)
        self.set_corrector(corrector)

    def stochastic(self) -> bool:
        return self.eta > 0

    def timesteps(self) -> torch.Tensor:
        return evenly_spaced(self.schedule, self.steps)

    def coefficients_key(self) -> tuple:
        return (self.eta,)

    def coefficients(self, t, t_prev):
        alpha_bar, alpha_bar_prev = self.schedule.alpha_bar(t), self.schedule.alpha_bar(t_prev)
        sigma = (self.eta * ((1 - alpha_bar_prev) / (1 - alpha_bar)).sqrt()
                 * (1 - alpha_bar / alpha_bar_prev).sqrt())
        return {"x0": alpha_bar_prev.sqrt(), "eps": (1 - alpha_bar_prev - sigma**2).clamp(min=0).sqrt(),
                "sigma": sigma}

    def update(self, x_t, x0, eps, c, noise):
        return self.with_noise(c["x0"] * x0 + c["eps"] * eps, c["sigma"], noise)

    def extra_repr(self) -> str:
        return f"steps={self.steps}, eta={self.eta}, clip_x0={self.clip_x0}, corrector={self.corrector!r}"
