"""Samplers against the distributions they must produce, with exact ε for Gaussian data.

Data N(μ, σ²) per dimension: x_t ~ N(√ᾱ μ, v_t), v_t = ᾱσ² + 1 − ᾱ, so the exact noise
prediction is ε*(x_t, t) = √(1−ᾱ)(x_t − √ᾱ μ) / v_t. Then every update of Ho et al. /
Song et al. is affine in x_t plus Gaussian noise, and the law of the sampler's output is a
Gaussian whose mean and variance a moment recursion computes exactly (written here from the
papers' formulas, not from the sampler's code). 20 000 samples must match those moments
within a few standard errors, and, where the steps are fine, the data's own N(μ, σ²).
A sampler that perturbs x̂0, drops a noise term or mixes up a coefficient fails.
"""

import math

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn

from ccdp import keys
from ccdp.diffusion import DDIMSampler, DDPMSampler, NoiseSchedule

N = 20_000
MU = torch.tensor([0.3, -0.2], dtype=torch.float64)
SIGMA = torch.tensor([0.4, 0.15], dtype=torch.float64)
Z = 4.5  # tolerance in standard errors (16 moments per configuration, ~20 configurations)


pytestmark = pytest.mark.usefixtures("one_thread")  # tests/conftest.py


class GaussianEps(nn.Module):
    """ε* for data N(μ, diag σ²) over the last dimension."""

    def __init__(self, schedule, mu, sigma):
        super().__init__()
        self.schedule, self.mu, self.sigma = schedule, mu, sigma

    def forward(self, noisy_action, timestep):
        ab = self.schedule.alpha_bar(timestep).reshape(-1, *(1,) * (noisy_action.dim() - 1))
        v = ab * self.sigma**2 + 1 - ab
        return ((1 - ab).sqrt() * (noisy_action.double() - ab.sqrt() * self.mu) / v).to(noisy_action.dtype)


class MixtureEps(nn.Module):
    """ε* for a 1-D mixture Σ_m w_m N(μ_m, σ²): ε = √(1−ᾱ)/v (x − √ᾱ Σ_m r_m(x) μ_m), r the responsibilities."""

    def __init__(self, schedule, weights, means, sigma):
        super().__init__()
        self.schedule, self.weights, self.means, self.sigma = schedule, weights, means, sigma

    def forward(self, noisy_action, timestep):
        x = noisy_action.double()
        ab = self.schedule.alpha_bar(timestep).reshape(-1, *(1,) * (x.dim() - 1))
        v = ab * self.sigma**2 + 1 - ab
        log_r = self.weights.log() - (x.unsqueeze(-1) - ab.sqrt().unsqueeze(-1) * self.means) ** 2 / (2 * v.unsqueeze(-1))
        mean = (torch.softmax(log_r, -1) * self.means).sum(-1)
        return ((1 - ab).sqrt() / v * (x - ab.sqrt() * mean)).to(noisy_action.dtype)


def module(net):
    return TensorDictModule(net, in_keys=[keys.NOISY_ACTION, keys.TIMESTEP], out_keys=[keys.EPS])


def exact_law(schedule, kind, timesteps, mu, sigma, *, variance="beta_tilde", eta=0.0, steps=None):
    """Mean and variance of the sampler's output, per dimension, by moment recursion from x_T ~ N(0, 1)."""
    abar = schedule.alphas_cumprod_f64.tolist()
    m, V = torch.zeros_like(mu), torch.ones_like(mu)
    for t, t_prev in zip(timesteps, timesteps[1:] + [-1]):
        ab, ab_prev = abar[t], (abar[t_prev] if t_prev >= 0 else 1.0)
        v = ab * sigma**2 + 1 - ab
        # x̂0 = (x − √(1−ᾱ) ε*) / √ᾱ = μ + g (x − √ᾱ μ), g = √ᾱ σ² / v; ε* = e (x − √ᾱ μ), e = √(1−ᾱ) / v
        g, e = math.sqrt(ab) * sigma**2 / v, math.sqrt(1 - ab) / v
        if kind == "ddpm":  # Ho et al. eq. 7: μ̃ = c0 x̂0 + ct x_t
            alpha, beta = ab / ab_prev, 1 - ab / ab_prev
            c0, ct = math.sqrt(ab_prev) * beta / (1 - ab), math.sqrt(alpha) * (1 - ab_prev) / (1 - ab)
            a = c0 * g + ct  # x_prev = a x_t + b + s z
            b = c0 * (mu - g * math.sqrt(ab) * mu)
            s2 = 0.0 if t_prev < 0 else (beta * (1 - ab_prev) / (1 - ab) if variance == "beta_tilde" else beta)
        else:  # Song et al. eq. 12
            s2 = eta**2 * (1 - ab_prev) / (1 - ab) * (1 - ab / ab_prev)
            d = math.sqrt(max(1 - ab_prev - s2, 0.0))
            a = math.sqrt(ab_prev) * g + d * e
            b = math.sqrt(ab_prev) * (mu - g * math.sqrt(ab) * mu) - d * e * math.sqrt(ab) * mu
        m, V = a * m + b, a * a * V + s2
    return m, V


def assert_moments(x, mean, var, what):
    """Sample mean and variance within Z standard errors (SE of the variance of a Gaussian: var √(2/(n−1)))."""
    x = x.reshape(x.shape[0], -1).double()
    n = x.shape[0]
    se_mean, se_var = (var / n).sqrt(), var * math.sqrt(2 / (n - 1))
    got_mean, got_var = x.mean(0), x.var(0)
    assert torch.all((got_mean - mean).abs() < Z * se_mean), f"{what}: mean {got_mean.tolist()} vs {mean.tolist()}"
    assert torch.all((got_var - var).abs() < Z * se_var), f"{what}: variance {got_var.tolist()} vs {var.tolist()}"


SCHEDULE = NoiseSchedule.cosine(100)

CONFIGS = [
    ("ddpm", {"variance": "beta_tilde"}),
    ("ddpm", {"variance": "beta"}),
    *[("ddim", {"steps": n, "eta": eta}) for n in (5, 25, 100) for eta in (0.0, 1.0)],
]


def make(kind, options, schedule=SCHEDULE):
    if kind == "ddpm":
        return DDPMSampler(schedule, options["variance"], clip_x0=None)
    return DDIMSampler(schedule, options["steps"], options["eta"], clip_x0=None)


@pytest.mark.parametrize("kind,options", CONFIGS, ids=[f"{k}-{o}" for k, o in CONFIGS])
def test_gaussian_samples_follow_the_exact_law_of_the_update(kind, options):
    sampler = make(kind, options)
    x = sampler.sample(module(GaussianEps(SCHEDULE, MU, SIGMA)), TensorDict({}, batch_size=[N // 2]), (4, 2),
                       generator=torch.Generator().manual_seed(0))
    assert x.shape == (N // 2, 4, 2)
    x = x.reshape(N, 2, 2)  # rows and chunk positions are independent draws
    mean, var = exact_law(SCHEDULE, kind, sampler.timesteps().tolist(), MU, SIGMA, **options)
    assert_moments(x[:, 0], mean, var, f"{kind} {options}")
    assert_moments(x[:, 1], mean, var, f"{kind} {options}")
    assert not bool(sampler.last_nonfinite.any()) and not bool(sampler.last_clipped_steps.any())


FINE = NoiseSchedule.cosine(1000)
SIGMA_FINE = torch.tensor([0.4, 0.5], dtype=torch.float64)
FINE_CONFIGS = [("ddpm", {"variance": "beta_tilde"}), ("ddpm", {"variance": "beta"}),
                ("ddim", {"steps": 1000, "eta": 1.0}), ("ddim", {"steps": 1000, "eta": 0.0})]


@pytest.mark.parametrize("kind,options", FINE_CONFIGS, ids=[f"{k}-{o}" for k, o in FINE_CONFIGS])
def test_fine_steps_recover_the_data_distribution(kind, options):
    """The data's own N(μ, σ²): with T = 1000 steps and σ ≥ 0.4 the discretization bias of the
    variance is ≤ 1 % (the recursion says so; 1 SE at n = 20 000), under the tolerance. (With
    T = 100 it is −8 % for DDPM β̃ at σ = 0.4: there only the exact law above holds.)"""
    sampler = make(kind, options, FINE)
    mean, var = exact_law(FINE, kind, sampler.timesteps().tolist(), MU, SIGMA_FINE, **options)
    assert torch.allclose(mean, MU, atol=1e-3) and torch.allclose(var, SIGMA_FINE**2, rtol=0.011)
    x = sampler.sample(module(GaussianEps(FINE, MU, SIGMA_FINE)), TensorDict({}, batch_size=[N]), (1, 2),
                       generator=torch.Generator().manual_seed(1))
    assert_moments(x[:, 0], MU, SIGMA_FINE**2, f"{kind} {options}")


def test_moment_recursion_catches_a_sampler_that_perturbs_x0(monkeypatch):
    """The check itself: with 0.05 noise added to x̂0 at every step, DDPM's variance is far outside the tolerance."""
    sampler = make("ddpm", {"variance": "beta_tilde"})
    denoise = DDPMSampler.denoise
    noise = torch.Generator().manual_seed(5)

    def noisy_denoise(self, eps, t, x_t):
        x0, eps, bad, clipped = denoise(self, eps, t, x_t)
        return x0 + 0.05 * torch.randn(x0.shape, generator=noise, dtype=x0.dtype), eps, bad, clipped

    monkeypatch.setattr(DDPMSampler, "denoise", noisy_denoise)
    x = sampler.sample(module(GaussianEps(SCHEDULE, MU, SIGMA)), TensorDict({}, batch_size=[N]), (1, 2),
                       generator=torch.Generator().manual_seed(0))
    mean, var = exact_law(SCHEDULE, "ddpm", sampler.timesteps().tolist(), MU, SIGMA)
    with pytest.raises(AssertionError, match="variance"):
        assert_moments(x[:, 0], mean, var, "perturbed ddpm")


MIX_WEIGHTS = torch.tensor([0.3, 0.7], dtype=torch.float64)
MIX_MEANS = torch.tensor([-0.5, 0.5], dtype=torch.float64)
MIX_CONFIGS = [("ddpm", {"variance": "beta_tilde"}), ("ddpm", {"variance": "beta"}),
               *[("ddim", {"steps": n, "eta": eta}) for n in (50, 100) for eta in (0.0, 1.0)]]


@pytest.mark.parametrize("kind,options", MIX_CONFIGS, ids=[f"{k}-{o}" for k, o in MIX_CONFIGS])
def test_two_mode_mixture_keeps_its_mode_shares(kind, options):
    """0.3 N(−0.5, 0.1²) + 0.7 N(0.5, 0.1²) with the exact score: the share of x > 0 is 0.7 within 4.5 SE."""
    sampler = make(kind, options)
    x = sampler.sample(module(MixtureEps(SCHEDULE, MIX_WEIGHTS, MIX_MEANS, 0.1)), TensorDict({}, batch_size=[N]),
                       (1, 1), generator=torch.Generator().manual_seed(2))
    share = (x > 0).double().mean().item()
    se = math.sqrt(0.3 * 0.7 / N)
    assert abs(share - 0.7) < Z * se, f"{kind} {options}: share {share:.4f}"
    assert (x.abs() - 0.5).abs().lt(0.5).double().mean().item() > 0.99  # nothing between or beyond the modes
