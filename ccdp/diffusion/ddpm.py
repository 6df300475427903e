"""Ancestral DDPM (Ho et al. 2020): its per-step coefficients and update.

The loop, the guards and the coefficient table are :class:`ccdp.diffusion.sampler_base.Sampler`'s.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch

from ccdp.diffusion.sampler_base import Sampler
from ccdp.diffusion.schedule import NoiseSchedule

if TYPE_CHECKING:
    from ccdp.diffusion.correctors import Corrector


class DDPMSampler(Sampler):
    """Ancestral sampling of Ho et al. 2020 over every training timestep T-1, ..., 0.

    p(x_prev | x_t) = N(μ, σ²) with the posterior mean in x̂0 form,

        μ = sqrt(ᾱ_prev) β_t / (1 - ᾱ_t) · x̂0 + sqrt(α_t) (1 - ᾱ_prev) / (1 - ᾱ_t) · x_t,

    and σ² = β̃_t = (1 - ᾱ_prev) / (1 - ᾱ_t) · β_t (``variance="beta_tilde"``) or
    σ² = β_t (``variance="beta"``); no noise is added on the final step (t_prev < 0).
    α_t := ᾱ_t / ᾱ_prev and β_t := 1 - α_t, which is the schedule's own α_t, β_t when
    t_prev = t - 1 and stays correct when a step skips timesteps.
    """

    variances = ("beta_tilde", "beta")
    update_reads_eps = False

    def __init__(self, schedule: NoiseSchedule, variance: str = "beta_tilde", clip_x0: float | None = 1.0,
                 corrector: "Corrector | None" = None):
        super().__init__(schedule, clip_x0, corrector)
        if variance not in self.variances:
            raise ValueError(f"variance must be one of {self.variances}, got {variance!r}")
        self.variance = variance

    def timesteps(self) -> torch.Tensor:
        return torch.arange(self.schedule.num_steps - 1, -1, -1, device=self.schedule.betas.device)

    def coefficients_key(self) -> tuple:
        return (self.variance,)

    def coefficients(self, t, t_prev):
        alpha_bar, alpha_bar_prev = self.schedule.alpha_bar(t), self.schedule.alpha_bar(t_prev)
        alpha = alpha_bar / alpha_bar_prev
        beta = 1 - alpha
        variance = beta * (1 - alpha_bar_prev) / (1 - alpha_bar) if self.variance == "beta_tilde" else beta
        variance = torch.where(t_prev.to(alpha_bar.device) >= 0, variance, torch.zeros_like(variance))
        return {"x0": alpha_bar_prev.sqrt() * beta / (1 - alpha_bar),
                "x_t": alpha.sqrt() * (1 - alpha_bar_prev) / (1 - alpha_bar),
                "sigma": variance.sqrt()}

    def update(self, x_t, x0, eps, c, noise):
        return self.with_noise(c["x0"] * x0 + c["x_t"] * x_t, c["sigma"], noise)

    def extra_repr(self) -> str:
        return f"variance={self.variance!r}, clip_x0={self.clip_x0}, corrector={self.corrector!r}"
