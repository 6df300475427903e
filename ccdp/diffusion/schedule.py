"""Noise schedules of the forward diffusion process q(a^k | a^0).

Notation (Ho et al. 2020): β_t is the variance added at training timestep
t ∈ [0, T-1], α_t = 1 - β_t and ᾱ_t = Π_{s≤t} α_s, so that

    a^t = sqrt(ᾱ_t) a^0 + sqrt(1 - ᾱ_t) ε,    ε ~ N(0, I).

A timestep t < 0 stands for "no noise at all": ᾱ_{-1} = 1. Samplers use it for
the step that lands on the clean sample.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn


def _per_sample(coefficient: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """Reshape a per-sample coefficient [*batch] to broadcast over `like` [*batch, *event]."""
    return coefficient.reshape(coefficient.shape + (1,) * (like.dim() - coefficient.dim()))


class NoiseSchedule(nn.Module):
    """A discrete schedule β_0..β_{T-1}.

    Buffers (float32, saved with the module): ``betas`` (β_t), ``alphas`` (α_t)
    and ``alphas_cumprod`` (ᾱ_t). Everything is computed in float64 first and
    then cast; a float64 copy of ᾱ (``alphas_cumprod_f64``, not saved) serves the
    samplers' coefficient arithmetic, where 1 - ᾱ_t / ᾱ_prev would lose digits
    in float32.
    """

    def __init__(self, betas: torch.Tensor | Sequence[float]):
        super().__init__()
        betas = torch.as_tensor(betas, dtype=torch.float64).detach().clone()
        if betas.dim() != 1 or betas.numel() == 0:
            raise ValueError(f"betas must be a non-empty 1-D sequence, got shape {tuple(betas.shape)}")
        if not bool(torch.all((betas > 0) & (betas < 1))):
            raise ValueError("every beta must lie in (0, 1)")
        alphas = 1.0 - betas
        alphas_cumprod = torch.cumprod(alphas, dim=0)
        self.register_buffer("betas", betas.float())
        self.register_buffer("alphas", alphas.float())
        self.register_buffer("alphas_cumprod", alphas_cumprod.float())
        self.register_buffer("alphas_cumprod_f64", alphas_cumprod, persistent=False)

    @classmethod
    def cosine(cls, num_steps: int, s: float = 0.008, max_beta: float = 0.999) -> "NoiseSchedule":
        """Nichol & Dhariwal 2021, eq. 17: ᾱ(t) = f(t)/f(0), f(t) = cos²((t/T + s)/(1 + s) · π/2).

        β_t = min(1 - ᾱ(t+1)/ᾱ(t), max_beta), as in their code (improved-diffusion).
        """
        if num_steps < 1:
            raise ValueError(f"num_steps must be >= 1, got {num_steps}")

        def f(t: int) -> float:
            return math.cos((t / num_steps + s) / (1 + s) * math.pi / 2) ** 2

        betas = [min(1.0 - f(t + 1) / f(t), max_beta) for t in range(num_steps)]
        return cls(betas)

    @classmethod
    def linear(cls, num_steps: int, beta_start: float = 1e-4, beta_end: float = 2e-2) -> "NoiseSchedule":
        """Ho et al. 2020: β_t evenly spaced from beta_start to beta_end (both included)."""
        if num_steps < 1:
            raise ValueError(f"num_steps must be >= 1, got {num_steps}")
        return cls(torch.linspace(beta_start, beta_end, num_steps, dtype=torch.float64))

    @property
    def num_steps(self) -> int:
        """T, the number of training timesteps."""
        return self.betas.shape[0]

    def alpha_bar(self, t: torch.Tensor) -> torch.Tensor:
        """ᾱ_t in float64 for a long tensor `t` of any shape; t < 0 gives 1."""
        t = torch.as_tensor(t, dtype=torch.long, device=self.alphas_cumprod_f64.device)
        gathered = self.alphas_cumprod_f64[t.clamp(min=0)]
        return torch.where(t >= 0, gathered, torch.ones_like(gathered))

    def add_noise(self, x0: torch.Tensor, noise: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """Sample q(a^t | a^0): sqrt(ᾱ_t) x0 + sqrt(1 - ᾱ_t) ε, with per-sample `t` [*batch]."""
        alpha_bar = self.alpha_bar(t)
        return (_per_sample(alpha_bar.sqrt().to(x0.dtype), x0) * x0
                + _per_sample((1 - alpha_bar).sqrt().to(x0.dtype), x0) * noise)

    def predict_x0(self, x_t: torch.Tensor, eps: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """Invert add_noise for the clean sample: x0 = (x_t - sqrt(1 - ᾱ_t) ε) / sqrt(ᾱ_t)."""
        alpha_bar = self.alpha_bar(t)
        return ((x_t - _per_sample((1 - alpha_bar).sqrt().to(x_t.dtype), x_t) * eps)
                / _per_sample(alpha_bar.sqrt().to(x_t.dtype), x_t))

    def predict_eps(self, x_t: torch.Tensor, x0: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """Invert add_noise for the noise: ε = (x_t - sqrt(ᾱ_t) x0) / sqrt(1 - ᾱ_t); needs t ≥ 0."""
        alpha_bar = self.alpha_bar(t)
        return ((x_t - _per_sample(alpha_bar.sqrt().to(x_t.dtype), x_t) * x0)
                / _per_sample((1 - alpha_bar).sqrt().to(x_t.dtype), x_t))

    def extra_repr(self) -> str:
        return f"num_steps={self.num_steps}"
