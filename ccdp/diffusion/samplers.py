"""Reverse-process samplers: ancestral DDPM (Ho et al. 2020) and DDIM (Song et al. 2021).

One sampling loop lives in :class:`Sampler`; a subclass only says which
timesteps it visits (:meth:`Sampler.timesteps`) and how one update goes
(:meth:`Sampler.step`). The samplers know nothing of experts: they call an ε
module on a TensorDict and read back its ``"eps"``.

Every step first forms the predicted clean sample
x̂0 = (x_t - sqrt(1 - ᾱ_t) ε) / sqrt(ᾱ_t), then guards it:

* non-finite entries of ε or x̂0 are replaced (x̂0 := 0), so a sample never
  turns NaN, and the sample is flagged (``StepOutput.nonfinite``; over a whole
  :meth:`Sampler.sample`, ``last_nonfinite``);
* with ``clip_x0`` set, x̂0 is clamped to [-clip_x0, clip_x0] (actions are
  normalized to [-1, 1]); a step where the clamp changed x̂0 is flagged
  (``StepOutput.clipped``; counted per sample in ``last_clipped_steps``);
* wherever x̂0 changed, ε is recomputed from it, ε = (x_t - sqrt(ᾱ_t) x̂0) / sqrt(1 - ᾱ_t),
  as diffusers does, so DDIM's direction term agrees with the clipped x̂0.

A sampler may carry a corrector (:mod:`ccdp.diffusion.correctors`: SMC particles with
Feynman–Kac weights, or Langevin steps), which hooks into the same loop through
``corrector.start`` / ``run.after_step`` / ``run.select``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import torch
from tensordict import TensorDictBase
from torch import nn

from ccdp import keys
from ccdp.diffusion.schedule import NoiseSchedule, _per_sample

if TYPE_CHECKING:
    from ccdp.diffusion.correctors import Corrector


def _coefficient(value: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """A float64 per-sample coefficient, cast to `like`'s dtype and shaped to broadcast over it."""
    return _per_sample(value.to(like.dtype), like)


def _standard_normal(like: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
    return torch.randn(like.shape, generator=generator, dtype=like.dtype, device=like.device)


Generators = torch.Generator | Sequence[torch.Generator] | None


def draw_normal(shape: Sequence[int], generator: Generators, *, dtype=torch.float32,
                device=None) -> torch.Tensor:
    """N(0, I) of ``shape``; with a sequence of generators, row ``b`` (the first dimension) comes from ``generator[b]``.

    Per-row generators make a row's noise independent of the batch it is sampled in: the
    same scene gets the same draws whether it is evaluated alone or among 100 others.
    """
    if generator is None or isinstance(generator, torch.Generator):
        return torch.randn(tuple(shape), generator=generator, dtype=dtype, device=device)
    if len(generator) != shape[0]:
        raise ValueError(f"{len(generator)} generators for a batch of {shape[0]}")
    rows = [torch.randn(tuple(shape[1:]), generator=g, dtype=dtype, device=g.device) for g in generator]
    return torch.stack(rows).to(device)


@dataclasses.dataclass
class StepOutput:
    """What one reverse step produced (as diffusers' scheduler outputs)."""

    prev_sample: torch.Tensor  # x_{t_prev} [*batch, *action_shape]
    pred_x0: torch.Tensor  # the guarded x̂0 the step used
    nonfinite: torch.Tensor  # bool [*batch]: ε or x̂0 had non-finite entries (replaced)
    clipped: torch.Tensor  # bool [*batch]: the x̂0 clamp changed the prediction


class Sampler(nn.Module):
    """Base class: the generic reverse-diffusion loop over a :class:`NoiseSchedule`.

    Attributes (set by :meth:`sample`, for the last call):
        last_nonfinite: bool [*batch]: the sample met a non-finite ε or x̂0 in
            some step (a diverged sample).
        last_clipped_steps: long [*batch]: in how many steps the x̂0 clamp
            changed the prediction.
    """

    def __init__(self, schedule: NoiseSchedule, clip_x0: float | None = 1.0, corrector: "Corrector | None" = None):
        super().__init__()
        if clip_x0 is False:
            clip_x0 = None
        if clip_x0 is not None and not float(clip_x0) > 0:
            raise ValueError(f"clip_x0 must be positive or None, got {clip_x0}")
        self.schedule = schedule
        self.clip_x0 = None if clip_x0 is None else float(clip_x0)
        self.last_nonfinite: torch.Tensor | None = None
        self.last_clipped_steps: torch.Tensor | None = None
        self.corrector = None
        if corrector is not None:
            self.set_corrector(corrector)

    def set_corrector(self, corrector: "Corrector | None") -> None:
        """Attach (or, with None, detach) a corrector; SMC is refused on a deterministic step (ValueError)."""
        if corrector is not None and corrector.needs_stochastic_step() and not self.stochastic():
            raise ValueError(f"{corrector!r} needs a stochastic step (its resampled copies would never separate); "
                             f"{type(self).__name__} with eta = 0 is deterministic")
        self.corrector = corrector

    def stochastic(self) -> bool:
        """Whether a step adds noise (SMC needs it)."""
        return True

    def timesteps(self) -> torch.Tensor:
        """The training timesteps visited, in descending order (long [num_sampling_steps])."""
        raise NotImplementedError

    def step(self, eps: torch.Tensor, t: torch.Tensor, t_prev: torch.Tensor, x_t: torch.Tensor,
             noise: torch.Tensor | None = None, generator: torch.Generator | None = None) -> StepOutput:
        """One reverse update x_t -> x_{t_prev}; `t`, `t_prev` are long [*batch], t_prev < 0 is the last step."""
        raise NotImplementedError

    def denoise(self, eps: torch.Tensor, t: torch.Tensor, x_t: torch.Tensor):
        """The guarded prediction described in the module docstring -> (x̂0, ε, nonfinite [*batch], clipped [*batch])."""
        x0 = self.schedule.predict_x0(x_t, eps, t)
        bad = ~(torch.isfinite(eps) & torch.isfinite(x0))
        x0 = torch.where(bad, torch.zeros_like(x0), x0)
        batch = torch.as_tensor(t).shape
        clipped = torch.zeros(batch, dtype=torch.bool, device=x_t.device)
        if self.clip_x0 is not None:
            clamped = x0.clamp(-self.clip_x0, self.clip_x0)
            clipped = (clamped != x0).reshape(*batch, -1).any(-1)
            x0 = clamped
            eps = self.schedule.predict_eps(x_t, x0, t)
        else:
            eps = torch.where(bad, self.schedule.predict_eps(x_t, x0, t), eps)
        return x0, eps, bad.reshape(*batch, -1).any(-1), clipped

    @torch.no_grad()
    def sample(self, eps_module: Callable[[TensorDictBase], TensorDictBase], td: TensorDictBase,
               action_shape: Sequence[int], generator: Generators = None) -> torch.Tensor:
        """Draw a^0 [*td.batch_size, *action_shape], starting from a^T ~ N(0, I) drawn with `generator`.

        At each step, writes ``keys.NOISY_ACTION`` (x_t) and ``keys.TIMESTEP`` (t, long
        [*batch]) into `td`, calls ``eps_module(td)`` and reads ``keys.EPS`` from the
        TensorDict it returns. Runs under ``torch.no_grad``: no autograd graph is kept.

        `generator` is one ``torch.Generator`` for the whole batch, or (for a 1-D batch) a
        sequence of one generator per row; then every row's a^T and step noise come from
        its own generator, all drawn up front, so a row's sample does not depend on the batch.

        With a :attr:`corrector` (:mod:`ccdp.diffusion.correctors`), the same loop runs over
        ``corrector.start(...).td``: for K particles, `td` repeated to [B·K] rows (each
        scene's K rows contiguous; `td` itself is then not written), with scene b's
        generator drawing all noise of its K particles; after every step
        ``run.after_step`` may move the rows (Langevin) or reweight and resample them
        (SMC; the flags follow the ancestors), and ``run.select()`` picks each scene's
        returned row, whose flags ``last_nonfinite`` / ``last_clipped_steps`` report.
        """
        scenes = tuple(td.batch_size)
        reference = self.schedule.alphas_cumprod
        timesteps = self.timesteps().tolist()
        per_row = generator is not None and not isinstance(generator, torch.Generator)
        particles = 1 if self.corrector is None else self.corrector.particles
        if per_row:  # [B·K, 1 + steps, *action_shape]: a^T, then one noise per step; scene b's from generator[b]
            draws = draw_normal((scenes[0], particles, 1 + len(timesteps), *action_shape), generator,
                                dtype=reference.dtype, device=reference.device).flatten(0, 1)
        run = None
        if self.corrector is not None:
            run = self.corrector.start(self, td, len(timesteps), action_shape, generator)
            td = run.td
        batch = tuple(td.batch_size)
        if per_row:
            x = draws[:, 0]
        else:
            x = torch.randn(batch + tuple(action_shape), generator=generator, dtype=reference.dtype,
                            device=reference.device)
        nonfinite = torch.zeros(batch, dtype=torch.bool, device=reference.device)
        clipped = torch.zeros(batch, dtype=torch.long, device=reference.device)
        for k, (t, t_prev) in enumerate(zip(timesteps, timesteps[1:] + [-1])):
            t_now = torch.full(batch, t, dtype=torch.long, device=reference.device)
            t_next = torch.full_like(t_now, t_prev)
            td.set(keys.NOISY_ACTION, x)
            td.set(keys.TIMESTEP, t_now)
            returned = eps_module(td)
            out = self.step(returned.get(keys.EPS), t_now, t_next, x,
                            noise=draws[:, 1 + k] if per_row else None, generator=None if per_row else generator)
            nonfinite |= out.nonfinite
            clipped += out.clipped
            if run is None:
                x = out.prev_sample
                continue
            correction = run.after_step(k, t_now, t_next, x, out.prev_sample, returned, eps_module)
            x = correction.prev_sample
            if correction.nonfinite is not None:
                nonfinite |= correction.nonfinite
            if correction.ancestors is not None:
                nonfinite, clipped = nonfinite[correction.ancestors], clipped[correction.ancestors]
        if run is not None and particles > 1:
            chosen = run.select()
            x, nonfinite, clipped = x[chosen], nonfinite[chosen], clipped[chosen]
        self.last_nonfinite = nonfinite
        self.last_clipped_steps = clipped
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

    def __init__(self, schedule: NoiseSchedule, variance: str = "beta_tilde", clip_x0: float | None = 1.0,
                 corrector: "Corrector | None" = None):
        super().__init__(schedule, clip_x0, corrector)
        if variance not in self.variances:
            raise ValueError(f"variance must be one of {self.variances}, got {variance!r}")
        self.variance = variance

    def timesteps(self) -> torch.Tensor:
        return torch.arange(self.schedule.num_steps - 1, -1, -1, device=self.schedule.betas.device)

    def step(self, eps, t, t_prev, x_t, noise=None, generator=None):
        x0, _, nonfinite, clipped = self.denoise(eps, t, x_t)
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
        return StepOutput(mean + _coefficient(variance.sqrt(), x_t) * noise, x0, nonfinite, clipped)

    def extra_repr(self) -> str:
        return f"variance={self.variance!r}, clip_x0={self.clip_x0}, corrector={self.corrector!r}"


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
        last = self.schedule.num_steps - 1
        return torch.linspace(last, 0, self.steps, dtype=torch.float64).round().long().to(self.schedule.betas.device)

    def step(self, eps, t, t_prev, x_t, noise=None, generator=None):
        x0, eps, nonfinite, clipped = self.denoise(eps, t, x_t)
        alpha_bar, alpha_bar_prev = self.schedule.alpha_bar(t), self.schedule.alpha_bar(t_prev)
        sigma = (self.eta * ((1 - alpha_bar_prev) / (1 - alpha_bar)).sqrt()
                 * (1 - alpha_bar / alpha_bar_prev).sqrt())
        direction = (1 - alpha_bar_prev - sigma**2).clamp(min=0).sqrt()
        x_prev = _coefficient(alpha_bar_prev.sqrt(), x_t) * x0 + _coefficient(direction, x_t) * eps
        if self.eta > 0:
            if noise is None:
                noise = _standard_normal(x_t, generator)
            x_prev = x_prev + _coefficient(sigma, x_t) * noise
        return StepOutput(x_prev, x0, nonfinite, clipped)

    def extra_repr(self) -> str:
        return f"steps={self.steps}, eta={self.eta}, clip_x0={self.clip_x0}, corrector={self.corrector!r}"
