r"""Sampler correctors: steer the reverse process towards the product that a composed ε describes.

A composed noise prediction ε̂ = Σ_i γ_i ε_i is the ε of the *sum of scores*, not the ε of
the diffused product of the experts' data distributions (Du et al. 2023, "Reduce, Reuse,
Recycle", §3): the product of two diffused densities is not the diffusion of their product,
so plain ancestral sampling with ε̂ lands near, but not on, Π_i p_0^i(x)^{γ_i}. A corrector
hooks into the one loop of :meth:`ccdp.diffusion.Sampler.sample`:

* :class:`SMCCorrector`: K particles per scene with Feynman–Kac importance weights
  (Skreta et al. 2025, "Feynman–Kac correctors in diffusion"), resampled within a scene when
  the effective sample size falls below ``ess_threshold · K``; one particle per scene is
  returned, drawn by weight. Costs K times the rows, no extra ε call.
* :class:`LangevinCorrector`: after each reverse step, S unadjusted Langevin steps on
  x_{t_prev} with the composed score at t_prev (Song et al. 2021's predictor–corrector).
  Costs S extra ε calls per step.

Derivation of the SMC weight
============================

Notation of :mod:`ccdp.diffusion.schedule`: forward VP process dx = −½β(s) x ds + √β(s) dW,
ᾱ(s) = exp(−∫_0^s β). Expert i's marginal p^i_s has score s_i = ∇ log p^i_s = −ε_i / √(1−ᾱ_s),
and the composed score is ŝ = Σ_i γ_i s_i = −ε̂ / √(1−ᾱ_s).

Target path: the product of experts q_s(x) ∝ Π_i p^i_s(x)^{γ_i} at every noise level s (its
s = 0 end is what we want). Each p^i solves the forward Fokker–Planck equation,
∂_s p = ½β ∇·(x p) + ½β Δp, i.e.

    ∂_s log p^i = ½β (d + x·s_i + ∇·s_i + ‖s_i‖²),

so the unnormalized log q̃ = Σ_i γ_i log p^i evolves by

    ∂_s log q̃ = ½β ((Σγ) d + x·ŝ + ∇·ŝ + Σ_i γ_i ‖s_i‖²).                          (1)

The sampler runs reverse time τ (s decreasing) along dx = u dτ + λ√β dW with
u = ½β x + ½(1+λ²) β ŝ (λ = 1: the reverse SDE that DDPM discretizes; λ < 1: DDIM with
η < 1; all share the marginals of an FP-consistent path). For an SDE dx = u dτ + σ dW and a
target path π_τ, the Feynman–Kac weights d log w = g dτ with

    g = ∂_τ log π + ∇·u + u·∇ log π − ½σ² (Δ log π + ‖∇ log π‖²)

make the weighted particles represent π_τ (the density of the SDE plus the reweighting
g − E_π[g] reproduces ∂_τ π). With π_τ = q_{s(τ)}, ∂_τ = −∂_s, (1), ∇ log π = ŝ:

    g = −½β((Σγ)d + x·ŝ + ∇·ŝ + Σγ_i‖s_i‖²) + ½βd + ½(1+λ²)β ∇·ŝ + ½β x·ŝ + ½(1+λ²)β ‖ŝ‖²
        − ½λ²β (∇·ŝ + ‖ŝ‖²)
      = ½β (‖ŝ‖² − Σ_i γ_i ‖s_i‖²) + ½β (1 − Σγ) d.

The divergence and drift terms cancel for every λ; the last term does not depend on x and
cancels in the normalized weights. In ε units (‖s‖² = ‖ε‖² / (1−ᾱ)):

    d log w = β(s) / (2 (1 − ᾱ_s)) · (‖ε̂‖² − Σ_i γ_i ‖ε_i‖²) dτ.

One sampler step t → t_prev covers ∫ β ds = log(ᾱ_prev / ᾱ_t) ≈ β_t := 1 − ᾱ_t / ᾱ_prev (the
step's own β, also for DDIM's skipped timesteps). With ε evaluated where the step evaluates
it (x_t, t; left-point rule, so no extra network call), the increment implemented is

    Δ log w = β_t / (2 (1 − ᾱ_t)) · (‖ε̂‖² − Σ_i γ_i ‖ε_i‖²),   β_t = 1 − ᾱ_t / ᾱ_prev,

which is the issue's formula, sign included. Remarks:

* For Σγ = 1 (CCDP: γ_base = 1 − Σ other weights) the bracket is −Σ_i γ_i ‖ε_i − ε̂‖²: with
  γ ≥ 0 the weights penalize disagreement between the experts. tests/test_correctors.py pins
  the sign and factor on a Gaussian product whose variance is known, and the form on
  equal-width Gaussians, where the bracket is the same for every particle.
* Nothing above assumes γ_i ≥ 0 or Σγ = 1; with γ_i < 0 (CCDP's base with 3 failures
  at w = 1 has γ_base = −2) the bracket can be positive. The weights are only meaningful where the target
  q_s is normalizable, which the sampler does not check.
* With Σγ ≠ 1 the start is off as well: q_T ∝ N(0, I)^{Σγ}, not N(0, I), which would need an
  initial weight −½(Σγ − 1)‖x_T‖²; it is not applied (CCDP composes with Σγ = 1).
* γ is taken constant in time. With a weight that varies with the denoising step
  (``{schedule: ...}`` weights) ∂_s log q̃ gains Σ_i (dγ_i/ds) log p^i_s, which needs the
  experts' log densities (energies), not their ε; it is not applied, so SMC then corrects
  towards the product at the current exponents only.
* The increment does not depend on λ, so DDIM with η = 0 has valid weights too, but with a
  deterministic step the copies that resampling makes never separate again; SMC is refused
  there (the recipe error names ``sampler.corrector``).
* The weights assume that the step moved with the composed ε̂: where the x̂0 clamp binds (the
  step is flagged ``clipped``) the proposal is a different one and the weight is approximate.
  A non-finite increment (a diverged particle) gets weight 0; if all K do, the group's weights
  are reset to uniform.

The eps module reports Σ_i γ_i ‖ε_i‖² (float [rows], summed over the action's dimensions)
under ``keys.EPS_MIX_SQNORM`` beside ``keys.EPS``; :class:`SMCCorrector` reads it from the
TensorDict the module returns.

Randomness
==========

With one generator (or None) everything draws from it as the loop goes. With a sequence of
one generator per scene, scene b's generator draws, up front and in this order, all a^T and
step noise of its K particles (the sampler), then the corrector's draws (SMC: one uniform per
step for systematic resampling and one for the final pick; Langevin: all its noise), so a
scene's result does not depend on the batch it is sampled in.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import torch
from tensordict import TensorDictBase

from ccdp import keys

if TYPE_CHECKING:
    from ccdp.diffusion.samplers import Generators, Sampler


def _rows_sum(x: torch.Tensor, batch_dims: int = 1) -> torch.Tensor:
    return x.reshape(*x.shape[:batch_dims], -1).sum(-1)


def _per_row_uniform(generator, count: int, like: torch.Tensor) -> torch.Tensor:
    """[len(generator), count] uniforms, row b from ``generator[b]``."""
    return torch.stack([torch.rand((count,), generator=g, dtype=torch.float64, device=g.device)
                        for g in generator]).to(like.device)


@dataclasses.dataclass
class Correction:
    """What a corrector did after one reverse step."""

    prev_sample: torch.Tensor  # x_{t_prev} [rows, *action_shape], corrected (and resampled)
    ancestors: torch.Tensor | None = None  # long [rows]: row r now continues old row ancestors[r]
    nonfinite: torch.Tensor | None = None  # bool [rows]: met a non-finite ε in the correction (old rows)


class CorrectorRun:
    """One :meth:`Sampler.sample` call's corrector state (see :class:`Corrector`)."""

    def __init__(self, corrector: "Corrector", sampler: "Sampler", td: TensorDictBase, scenes: int,
                 per_row: bool, generator: "Generators", num_steps: int, action_shape: tuple[int, ...]):
        self.corrector, self.sampler, self.td = corrector, sampler, td
        self.scenes, self.particles = scenes, corrector.particles
        self.per_row, self.generator = per_row, generator
        self.num_steps, self.action_shape = num_steps, action_shape

    def after_step(self, k: int, t: torch.Tensor, t_prev: torch.Tensor, x_t: torch.Tensor,
                   x_prev: torch.Tensor, returned: TensorDictBase, eps_module: Callable) -> Correction:
        """Called after step k (x_t at t -> x_prev at t_prev); `returned` is what ``eps_module`` gave at x_t."""
        return Correction(x_prev)

    def select(self) -> torch.Tensor:
        """long [scenes]: the row returned for each scene."""
        return torch.arange(self.scenes, device=self.td.device) * self.particles


class Corrector:
    """A sampler corrector: :meth:`start` makes the per-call state that :meth:`Sampler.sample` drives.

    The loop calls, in order: ``run = corrector.start(...)`` (expands the TensorDict to
    ``scenes · particles`` rows, each scene's rows contiguous, and draws any up-front noise),
    ``run.after_step(...)`` after every reverse step, and ``run.select()`` at the end.
    """

    particles: int = 1
    run_class = CorrectorRun

    def needs_stochastic_step(self) -> bool:
        return False

    def expand(self, td: TensorDictBase) -> TensorDictBase:
        """``td`` [B] -> [B·K]: every leaf (nested ones too) repeated K times along dim 0; ``td`` itself for K = 1."""
        if self.particles == 1:
            return td
        if td.batch_dims != 1:
            raise ValueError(f"a corrector with {self.particles} particles needs a 1-D batch, got {tuple(td.batch_size)}")
        index = torch.arange(td.batch_size[0], device=td.device).repeat_interleave(self.particles)
        return td[index]

    def start(self, sampler: "Sampler", td: TensorDictBase, num_steps: int, action_shape: Sequence[int],
              generator: "Generators") -> CorrectorRun:
        per_row = generator is not None and not isinstance(generator, torch.Generator)
        scenes = td.batch_size[0] if td.batch_dims else 1
        return self.run_class(self, sampler, self.expand(td), scenes, per_row, generator, num_steps,
                              tuple(action_shape))


# --- SMC --------------------------------------------------------------------------------------


def systematic_resample(weights: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """Systematic resampling in each row of ``weights`` [G, K] (normalized) with one uniform ``u`` [G] per row -> long [G, K]."""
    K = weights.shape[-1]
    cdf = weights.cumsum(-1)
    cdf = cdf / cdf[..., -1:]
    positions = (u.unsqueeze(-1) + torch.arange(K, dtype=weights.dtype, device=weights.device)) / K
    return torch.searchsorted(cdf, positions.contiguous()).clamp(max=K - 1)


class SMCRun(CorrectorRun):
    def __init__(self, *args):
        super().__init__(*args)
        reference = self.sampler.schedule.alphas_cumprod_f64
        self.log_w = torch.zeros(self.scenes, self.particles, dtype=torch.float64, device=reference.device)
        self.uniforms = None
        if self.per_row and self.particles > 1:  # one per step (systematic resampling) + one for the final pick
            self.uniforms = _per_row_uniform(self.generator, self.num_steps + 1, reference)
        self.resamples = torch.zeros(self.scenes, dtype=torch.long, device=reference.device)

    def uniform(self, k: int) -> torch.Tensor:
        if self.uniforms is not None:
            return self.uniforms[:, k]
        return torch.rand((self.scenes,), generator=self.generator, dtype=torch.float64, device=self.log_w.device)

    def weights(self) -> torch.Tensor:
        log_w = self.log_w
        dead = torch.isneginf(log_w).all(-1, keepdim=True)
        log_w = torch.where(dead, torch.zeros_like(log_w), log_w)
        return torch.softmax(log_w, dim=-1)

    def after_step(self, k, t, t_prev, x_t, x_prev, returned, eps_module):
        if self.particles == 1:
            return Correction(x_prev)
        if keys.EPS_MIX_SQNORM not in returned.keys():
            raise KeyError(
                f"the SMC corrector needs Σ_i γ_i ‖ε_i‖² under {keys.EPS_MIX_SQNORM!r} beside {keys.EPS!r} "
                "in the TensorDict the eps module returns (ccdp.composers.compose writes it); this eps "
                "module does not report it")
        schedule = self.sampler.schedule
        eps = returned.get(keys.EPS).to(torch.float64)
        mix = returned.get(keys.EPS_MIX_SQNORM).to(torch.float64)
        if mix.numel() != eps.shape[0]:
            raise ValueError(f"{keys.EPS_MIX_SQNORM!r} must hold one value per row (Σ_i γ_i ‖ε_i‖² summed over the "
                             f"action's dimensions), got shape {tuple(mix.shape)} for {eps.shape[0]} rows")
        mix = mix.reshape(-1)
        alpha_bar, alpha_bar_prev = schedule.alpha_bar(t), schedule.alpha_bar(t_prev)
        beta = 1 - alpha_bar / alpha_bar_prev
        increment = beta / (2 * (1 - alpha_bar)) * (_rows_sum(eps.square()) - mix)
        increment = torch.where(torch.isfinite(increment), increment, torch.full_like(increment, -math.inf))
        self.log_w = self.log_w + increment.reshape(self.scenes, self.particles)
        if t_prev.reshape(-1)[0] < 0:
            return Correction(x_prev)  # the final weights go to select()
        weights = self.weights()
        ess = 1.0 / weights.square().sum(-1)
        need = ess < self.corrector.ess_threshold * self.particles * (1 - 1e-6)  # not on rounding noise
        u = self.uniform(k)
        if not bool(need.any()):
            return Correction(x_prev)
        local = systematic_resample(weights, u)
        keep = torch.arange(self.particles, device=local.device).expand_as(local)
        local = torch.where(need.unsqueeze(-1), local, keep)
        ancestors = (local + self.particles * torch.arange(self.scenes, device=local.device).unsqueeze(-1)).reshape(-1)
        self.log_w = torch.where(need.unsqueeze(-1), torch.zeros_like(self.log_w), self.log_w)
        self.resamples += need.long()
        return Correction(x_prev[ancestors], ancestors=ancestors)

    def select(self):
        base = torch.arange(self.scenes, device=self.log_w.device) * self.particles
        if self.particles == 1:
            return base
        cdf = self.weights().cumsum(-1)
        cdf = cdf / cdf[..., -1:]
        u = self.uniform(self.num_steps)
        pick = torch.searchsorted(cdf, u.unsqueeze(-1).contiguous()).squeeze(-1).clamp(max=self.particles - 1)
        self.corrector.last_weights = self.weights()
        self.corrector.last_resamples = self.resamples
        return base + pick


class SMCCorrector(Corrector):
    """Sequential Monte Carlo with the Feynman–Kac weights derived in the module docstring.

    Args:
        particles: K ≥ 1 particles per scene (K = 1 is the plain sampler, bit for bit).
        ess_threshold: resample a scene's particles (systematic resampling) after a step where
            their effective sample size (Σ w)² / Σ w² falls below ``ess_threshold · K``; 0 never
            resamples (plain importance sampling), 1 resamples whenever the weights are uneven.

    Attributes (for the last call): ``last_weights`` float64 [B, K], the final normalized
    weights; ``last_resamples`` long [B], how many steps resampled each scene.
    """

    run_class = SMCRun

    def __init__(self, particles: int = 8, ess_threshold: float = 0.5):
        if isinstance(particles, bool) or not isinstance(particles, int) or particles < 1:
            raise ValueError(f"particles must be an integer >= 1, got {particles!r}")
        if not 0.0 <= float(ess_threshold) <= 1.0:
            raise ValueError(f"ess_threshold must lie in [0, 1], got {ess_threshold!r}")
        self.particles = int(particles)
        self.ess_threshold = float(ess_threshold)
        self.last_weights: torch.Tensor | None = None
        self.last_resamples: torch.Tensor | None = None

    def needs_stochastic_step(self) -> bool:
        return True

    def __repr__(self) -> str:
        return f"SMCCorrector(particles={self.particles}, ess_threshold={self.ess_threshold})"


# --- Langevin ---------------------------------------------------------------------------------


class LangevinRun(CorrectorRun):
    def __init__(self, *args):
        super().__init__(*args)
        self.draws = None
        if self.per_row:  # [B, steps, S, *action_shape]
            from ccdp.diffusion.samplers import draw_normal
            reference = self.sampler.schedule.alphas_cumprod
            self.draws = draw_normal((self.scenes, self.num_steps, self.corrector.steps, *self.action_shape),
                                     self.generator, dtype=reference.dtype, device=reference.device)

    def after_step(self, k, t, t_prev, x_t, x_prev, returned, eps_module):
        if bool((t_prev < 0).any()):
            return Correction(x_prev)  # no score at the clean end
        from ccdp.diffusion.schedule import _per_sample
        variance = 1 - self.sampler.schedule.alpha_bar(t_prev)  # 1 − ᾱ_prev [*batch]
        drift = _per_sample((self.corrector.c * variance.sqrt()).to(x_prev.dtype), x_prev)  # δ / √(1 − ᾱ)
        noise_scale = _per_sample((2 * self.corrector.c * variance).sqrt().to(x_prev.dtype), x_prev)  # √(2δ)
        nonfinite = torch.zeros(t_prev.shape, dtype=torch.bool, device=x_prev.device)
        x = x_prev
        for j in range(self.corrector.steps):
            self.td.set(keys.NOISY_ACTION, x)
            self.td.set(keys.TIMESTEP, t_prev)
            eps = eps_module(self.td).get(keys.EPS)
            _, eps, bad, _ = self.sampler.denoise(eps, t_prev, x)  # the sampler's guard (finite, clamped x̂0)
            nonfinite |= bad
            if self.draws is not None:
                z = self.draws[:, k, j]
            else:
                z = torch.randn(x.shape, generator=self.generator, dtype=x.dtype, device=x.device)
            x = x - drift * eps + noise_scale * z  # x + δ ŝ + √(2δ) z
        return Correction(x, nonfinite=nonfinite)


class LangevinCorrector(Corrector):
    """After each reverse step x_t -> x_{t_prev}, ``steps`` unadjusted Langevin steps on x_{t_prev}

        x <- x + δ ŝ + √(2δ) z,   ŝ = −ε̂(x, t_prev) / √(1 − ᾱ_prev),   δ = c · (1 − ᾱ_prev),

    i.e. x <- x − c √(1−ᾱ_prev) ε̂ + √(2c (1−ᾱ_prev)) z: a step of c times the noise variance
    at t_prev (the SNR rule of Song et al. 2021, δ = 2 (r‖z‖/‖ŝ‖)², gives δ ≈ 2r² (1 − ᾱ) near
    a mode, so c plays the role of 2r², without the batch-wide norms that would couple rows).
    It targets q_{t_prev} ∝ Π_i p^i_{t_prev}^{γ_i}, the same path as SMC, with the bias of an
    unadjusted chain. Costs ``steps`` extra ε calls per reverse step; nothing after the last.
    The ε is guarded as the sampler guards its own (non-finite -> flagged, x̂0 clamp).
    """

    run_class = LangevinRun

    def __init__(self, steps: int = 1, c: float = 0.1):
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
            raise ValueError(f"steps must be an integer >= 1, got {steps!r}")
        if not float(c) > 0:
            raise ValueError(f"c must be positive, got {c!r}")
        self.steps = int(steps)
        self.c = float(c)

    def __repr__(self) -> str:
        return f"LangevinCorrector(steps={self.steps}, c={self.c})"
