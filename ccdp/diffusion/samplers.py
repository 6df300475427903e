"""Reverse-process samplers: ancestral DDPM (Ho et al. 2020) and DDIM (Song et al. 2021).

One sampling loop lives in :class:`Sampler`; a subclass only says which
timesteps it visits (:meth:`Sampler.timesteps`) and how one update goes
(:meth:`Sampler.step`). The samplers know nothing of experts: they call an ε
module on a TensorDict and read back its ``"eps"``.

Every step first forms the predicted clean sample
x̂0 = (x_t - sqrt(1 - ᾱ_t) ε) / sqrt(ᾱ_t), then guards it:

* non-finite entries of ε or x̂0 are replaced (x̂0 := 0), so a sample never
  turns NaN, and the sample is flagged in ``last_nonfinite``;
* with ``clip_x0`` set, x̂0 is clamped to [-clip_x0, clip_x0] (actions are
  normalized to [-1, 1]);
* wherever x̂0 changed, ε is recomputed from it, ε = (x_t - sqrt(ᾱ_t) x̂0) / sqrt(1 - ᾱ_t),
  as diffusers does, so DDIM's direction term agrees with the clipped x̂0.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from tensordict import TensorDictBase
from torch import nn

from ccdp import keys
from ccdp.diffusion.schedule import NoiseSchedule, _per_sample


def _coefficient(value: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """A float64 per-sample coefficient, cast to `like`'s dtype and shaped to broadcast over it."""
    return _per_sample(value.to(like.dtype), like)


def _standard_normal(like: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
    return torch.randn(like.shape, generator=generator, dtype=like.dtype, device=like.device)


class Sampler(nn.Module):
    """Base class: the generic reverse-diffusion loop over a :class:`NoiseSchedule`.

    Attributes:
        step_nonfinite: bool [*batch], set by every :meth:`step`: the sample met a
            non-finite ε or x̂0 in that step.
        last_nonfinite: bool [*batch], set by :meth:`sample`: the sample met a
            non-finite ε or x̂0 in any step of the last call (a diverged sample).
    """

    def __init__(self, schedule: NoiseSchedule, clip_x0: float | None = 1.0):
        super().__init__()
        if clip_x0 is False:
            clip_x0 = None
        if clip_x0 is not None and not float(clip_x0) > 0:
            raise ValueError(f"clip_x0 must be positive or None, got {clip_x0}")
        self.schedule = schedule
        self.clip_x0 = None if clip_x0 is None else float(clip_x0)
        self.step_nonfinite: torch.Tensor | None = None
        self.last_nonfinite: torch.Tensor | None = None

    def timesteps(self) -> torch.Tensor:
        """The training timesteps visited, in descending order (long [num_sampling_steps])."""
        raise NotImplementedError

    def step(self, eps: torch.Tensor, t: torch.Tensor, t_prev: torch.Tensor, x_t: torch.Tensor,
             noise: torch.Tensor | None = None, generator: torch.Generator | None = None) -> torch.Tensor:
        """One reverse update x_t -> x_{t_prev}; `t`, `t_prev` are long [*batch], t_prev < 0 is the last step."""
        raise NotImplementedError

    def denoise(self, eps: torch.Tensor, t: torch.Tensor, x_t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The guarded prediction (x̂0, ε) described in the module docstring; sets ``step_nonfinite``."""
        x0 = self.schedule.predict_x0(x_t, eps, t)
        bad = ~(torch.isfinite(eps) & torch.isfinite(x0))
        x0 = torch.where(bad, torch.zeros_like(x0), x0)
        if self.clip_x0 is not None:
            x0 = x0.clamp(-self.clip_x0, self.clip_x0)
            eps = self.schedule.predict_eps(x_t, x0, t)
        else:
            eps = torch.where(bad, self.schedule.predict_eps(x_t, x0, t), eps)
        self.step_nonfinite = bad.reshape(*torch.as_tensor(t).shape, -1).any(-1)
        return x0, eps

    @torch.no_grad()
    def sample(self, eps_module: Callable[[TensorDictBase], TensorDictBase], td: TensorDictBase,
               action_shape: Sequence[int], generator: torch.Generator | None = None) -> torch.Tensor:
        """Draw a^0 [*td.batch_size, *action_shape], starting from a^T ~ N(0, I) drawn with `generator`.

        At each step, writes ``keys.NOISY_ACTION`` (x_t) and ``keys.TIMESTEP`` (t, long
        [*batch]) into `td`, calls ``eps_module(td)`` and reads ``keys.EPS`` from the
        TensorDict it returns. Runs under ``torch.no_grad``: no autograd graph is kept.
        """
        batch = tuple(td.batch_size)
        reference = self.schedule.alphas_cumprod
        x = torch.randn(batch + tuple(action_shape), generator=generator,
                        dtype=reference.dtype, device=reference.device)
        nonfinite = torch.zeros(batch, dtype=torch.bool, device=reference.device)
        timesteps = self.timesteps().tolist()
        for t, t_prev in zip(timesteps, timesteps[1:] + [-1]):
            t_now = torch.full(batch, t, dtype=torch.long, device=reference.device)
            td.set(keys.NOISY_ACTION, x)
            td.set(keys.TIMESTEP, t_now)
            eps = eps_module(td).get(keys.EPS)
            x = self.step(eps, t_now, torch.full_like(t_now, t_prev), x, generator=generator)
            nonfinite |= self.step_nonfinite
        self.last_nonfinite = nonfinite
        return x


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

    def __init__(self, schedule: NoiseSchedule, variance: str = "beta_tilde", clip_x0: float | None = 1.0):
        super().__init__(schedule, clip_x0)
        if variance not in self.variances:
            raise ValueError(f"variance must be one of {self.variances}, got {variance!r}")
        self.variance = variance

    def timesteps(self) -> torch.Tensor:
        return torch.arange(self.schedule.num_steps - 1, -1, -1, device=self.schedule.betas.device)

    def step(self, eps, t, t_prev, x_t, noise=None, generator=None):
        x0, _ = self.denoise(eps, t, x_t)
        t_prev = torch.as_tensor(t_prev, device=x_t.device)
        alpha_bar, alpha_bar_prev = self.schedule.alpha_bar(t), self.schedule.alpha_bar(t_prev)
        alpha = alpha_bar / alpha_bar_prev
        beta = 1 - alpha
        mean = (_coefficient(alpha_bar_prev.sqrt() * beta / (1 - alpha_bar), x_t) * x0
                + _coefficient(alpha.sqrt() * (1 - alpha_bar_prev) / (1 - alpha_bar), x_t) * x_t)
        variance = beta * (1 - alpha_bar_prev) / (1 - alpha_bar) if self.variance == "beta_tilde" else beta
        variance = torch.where(t_prev >= 0, variance, torch.zeros_like(variance))
        if noise is None:
            noise = _standard_normal(x_t, generator)
        return mean + _coefficient(variance.sqrt(), x_t) * noise

    def extra_repr(self) -> str:
        return f"variance={self.variance!r}, clip_x0={self.clip_x0}"


class DDIMSampler(Sampler):
    """DDIM of Song et al. 2021, eq. 12, over `steps` of the T training timesteps.

        x_prev = sqrt(ᾱ_prev) x̂0 + sqrt(1 - ᾱ_prev - σ_t²) ε + σ_t z,
        σ_t(η) = η sqrt((1 - ᾱ_prev) / (1 - ᾱ_t)) sqrt(1 - ᾱ_t / ᾱ_prev).

    η = 0 is deterministic (the `noise` argument is ignored and nothing is drawn);
    η = 1 is DDPM-like. Timesteps: ``linspace(T-1, 0, steps).round()``, so the first
    step starts at the noisiest training timestep, the last lands on t = 0 and then
    on the clean sample, and ``steps = T`` visits every timestep.
    """

    def __init__(self, schedule: NoiseSchedule, steps: int = 10, eta: float = 0.0, clip_x0: float | None = 1.0):
        super().__init__(schedule, clip_x0)
        if not 1 <= steps <= schedule.num_steps:
            raise ValueError(f"steps must lie in [1, {schedule.num_steps}] (the schedule's T), got {steps}")
        if not eta >= 0:
            raise ValueError(f"eta must be >= 0, got {eta}")
        self.steps = int(steps)
        self.eta = float(eta)

    def timesteps(self) -> torch.Tensor:
        last = self.schedule.num_steps - 1
        return torch.linspace(last, 0, self.steps, dtype=torch.float64).round().long().to(self.schedule.betas.device)

    def step(self, eps, t, t_prev, x_t, noise=None, generator=None):
        x0, eps = self.denoise(eps, t, x_t)
        alpha_bar, alpha_bar_prev = self.schedule.alpha_bar(t), self.schedule.alpha_bar(t_prev)
        sigma = (self.eta * ((1 - alpha_bar_prev) / (1 - alpha_bar)).sqrt()
                 * (1 - alpha_bar / alpha_bar_prev).sqrt())
        direction = (1 - alpha_bar_prev - sigma**2).clamp(min=0).sqrt()
        x_prev = _coefficient(alpha_bar_prev.sqrt(), x_t) * x0 + _coefficient(direction, x_t) * eps
        if self.eta > 0:
            if noise is None:
                noise = _standard_normal(x_t, generator)
            x_prev = x_prev + _coefficient(sigma, x_t) * noise
        return x_prev

    def extra_repr(self) -> str:
        return f"steps={self.steps}, eta={self.eta}, clip_x0={self.clip_x0}"
