"""DPM-Solver++(2M): checked step by step against diffusers' DPMSolverMultistepScheduler, on exact-score experts,
and refused by the recipe check where it cannot run."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from ccdp import keys
from ccdp.diffusion import DDPMSampler, DPMSolverSampler, NoiseSchedule, build_sampler
from ccdp.diffusion.exact import ComposedMixtureEps, mixture_eps
from ccdp.errors import RecipeError

SCHEDULE = NoiseSchedule.cosine(100)
SCHEDULE64 = NoiseSchedule.cosine(100).to(torch.float64)
MEANS = torch.tensor([[0.5, 0.5], [-0.5, 0.5], [-0.5, -0.5], [0.5, -0.5]], dtype=torch.float64)


def _eps(x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """The exact ε of a four-mode mixture (σ = 0.3: smooth) in each pair of x's entries (samples stay bounded)."""
    flat = x.reshape(-1, 2).double()
    alpha_bar = SCHEDULE.alpha_bar(t.reshape(-1, 1).expand(-1, x[0].numel() // 2).reshape(-1))
    weights = torch.tensor([0.1, 0.2, 0.3, 0.4], dtype=torch.float64)
    return mixture_eps(flat, alpha_bar, weights, MEANS, 0.3).reshape(x.shape).to(x.dtype)


def _diffusers(sampler, algorithm: str):
    """diffusers' DPMSolverMultistepScheduler on the sampler's schedule and timesteps, its σ in float64 (diffusers
    keeps them in float32, which moves σ_99 = 2029.198 to 2029.21), so the two are compared as algorithms."""
    diffusers = pytest.importorskip("diffusers")
    theirs = diffusers.DPMSolverMultistepScheduler(
        num_train_timesteps=100, trained_betas=SCHEDULE.betas.double().numpy(), solver_order=2,
        algorithm_type=algorithm, solver_type="midpoint", final_sigmas_type="zero", lower_order_final=True)
    theirs.set_timesteps(timesteps=sampler.timesteps().tolist())
    assert theirs.timesteps.tolist() == sampler.timesteps().tolist()
    abar = SCHEDULE64.alpha_bar(sampler.timesteps())
    theirs.sigmas = torch.cat([((1 - abar) / abar).sqrt(), torch.zeros(1, dtype=torch.float64)])
    return theirs


def _module(td):
    return td.set(keys.EPS, _eps(td.get(keys.NOISY_ACTION), td.get(keys.TIMESTEP)))


@pytest.mark.parametrize("steps", [2, 3, 5, 10, 25])
@pytest.mark.parametrize("sde", [False, True])
def test_matches_diffusers_dpm_solver_pp_2m(steps, sde):
    """Step by step against diffusers (dpmsolver++ and sde-dpmsolver++, midpoint), the same noise, float64."""
    ours = DPMSolverSampler(SCHEDULE64, steps=steps, sde=sde, clip_x0=None)
    theirs = _diffusers(ours, "sde-dpmsolver++" if sde else "dpmsolver++")
    generator = torch.Generator().manual_seed(1)
    x = x_ref = torch.randn(64, 16, 4, generator=generator, dtype=torch.float64)
    visited = ours.timesteps().tolist() + [-1]
    for k, t in enumerate(theirs.timesteps):
        z = torch.randn(64, 16, 4, generator=generator, dtype=torch.float64)
        x_ref = theirs.step(_eps(x_ref, t.expand(64)), t, x_ref, variance_noise=z if sde else None).prev_sample
        row = torch.full((64,), visited[k])
        x = ours.step(_eps(x, row), row, torch.full((64,), visited[k + 1]), x, noise=z).prev_sample
    assert (x - x_ref).abs().max() < 1e-5, (x - x_ref).abs().max()  # diffusers keeps its β in float32
    assert ours.stochastic() == sde
    if steps > 2 and not sde:  # the first-order solver (DDIM) lands far from it: the second-order term is checked
        first = DPMSolverSampler(SCHEDULE64, steps=steps, order=1, clip_x0=None).sample(
            _module, TensorDict({}, batch_size=[64]), (16, 4), generator=torch.Generator().manual_seed(1))
        assert (first - x_ref).abs().max() > 1e-2


def test_the_loop_draws_what_the_steps_draw():
    """sample() (the tabled loop, float32) equals its own steps run one by one, and counts its ε calls."""
    sampler = DPMSolverSampler(SCHEDULE, steps=7, sde=True, clip_x0=None)
    looped = sampler.sample(_module, TensorDict({}, batch_size=[16]), (8, 4), generator=torch.Generator().manual_seed(2))
    assert sampler.last_evaluations == 7
    generator = torch.Generator().manual_seed(2)
    x = torch.randn(16, 8, 4, generator=generator)
    visited = sampler.timesteps().tolist() + [-1]
    for t, t_prev in zip(visited[:-1], visited[1:]):
        row = torch.full((16,), t)
        x = sampler.step(_eps(x, row), row, torch.full((16,), t_prev), x, generator=generator).prev_sample
    assert torch.allclose(looped, x, atol=1e-5)


def test_step_by_step_equals_the_loop_and_order_one_is_ddim():
    sampler = DPMSolverSampler(SCHEDULE, steps=6, clip_x0=1.0)
    generator = torch.Generator().manual_seed(3)
    looped = sampler.sample(_module, TensorDict({}, batch_size=[8]), (5, 2), generator=generator)
    x = torch.randn(8, 5, 2, generator=torch.Generator().manual_seed(3))
    visited = sampler.timesteps().tolist() + [-1]
    for t, t_prev in zip(visited[:-1], visited[1:]):
        t_row = torch.full((8,), t)
        x = sampler.step(_eps(x, t_row), t_row, torch.full((8,), t_prev), x).prev_sample
    assert torch.allclose(looped, x, atol=1e-6)
    from ccdp.diffusion import DDIMSampler

    first = DPMSolverSampler(SCHEDULE, steps=6, order=1).sample(
        _module, TensorDict({}, batch_size=[8]), (5, 2), generator=torch.Generator().manual_seed(3))
    ddim = DDIMSampler(SCHEDULE, steps=6).sample(
        _module, TensorDict({}, batch_size=[8]), (5, 2), generator=torch.Generator().manual_seed(3))
    assert torch.allclose(first, ddim, atol=1e-5)
    first = DPMSolverSampler(SCHEDULE, steps=6, order=1, sde=True).sample(
        _module, TensorDict({}, batch_size=[8]), (5, 2), generator=torch.Generator().manual_seed(3))
    ddim = DDIMSampler(SCHEDULE, steps=6, eta=1.0).sample(
        _module, TensorDict({}, batch_size=[8]), (5, 2), generator=torch.Generator().manual_seed(3))
    assert torch.allclose(first, ddim, atol=1e-5)


def _remaining_share(sampler, scenes=3000) -> float:
    """The exact-score composition of benchmarks/studies/correctors.py: three failed modes, the product puts
    13/16 on the fourth."""
    prior = torch.full((4,), 0.25, dtype=torch.float64)
    recovery = [torch.tensor([0.025 if m == i else 0.325 for m in range(4)], dtype=torch.float64) for i in range(3)]
    module = ComposedMixtureEps([(-2.0, prior)] + [(1.0, r) for r in recovery], SCHEDULE, MEANS, 0.1)
    x = sampler.sample(module, TensorDict({}, batch_size=[scenes]), (2,), generator=torch.Generator().manual_seed(0))
    return float((torch.cdist(x.double(), MEANS).argmin(-1) == 3).double().mean())


def test_ten_stochastic_steps_keep_what_ddpm_samples_of_the_composed_product():
    """The remaining mode's share at 10 SDE-DPM-Solver++ steps is within 0.03 of 100-step DDPM's; the ODE solver
    (its deterministic twin) settles lower, because a sum of experts' ε is no density's ε."""
    ddpm = _remaining_share(DDPMSampler(SCHEDULE))
    sde = _remaining_share(DPMSolverSampler(SCHEDULE, steps=10, sde=True))
    ode = _remaining_share(DPMSolverSampler(SCHEDULE, steps=10))
    assert abs(sde - ddpm) < 0.03, (sde, ddpm)
    assert ode < ddpm - 0.02, (ode, ddpm)


def test_recipe_refuses_what_the_solver_cannot_run():
    with pytest.raises(RecipeError) as error:
        build_sampler({"type": "dpm_solver", "steps": 1, "order": 2}, SCHEDULE)
    assert error.value.key == "sampler.steps" and "order" in str(error.value)
    with pytest.raises(RecipeError) as error:
        build_sampler({"type": "dpm_solver", "steps": 4, "corrector": {"type": "smc"}}, SCHEDULE)
    assert error.value.key == "sampler.corrector" and "deterministic" in str(error.value)
    assert build_sampler({"type": "dpm_solver", "steps": 4, "sde": True, "corrector": {"type": "smc"}},
                         SCHEDULE).stochastic()
    with pytest.raises(RecipeError) as error:
        build_sampler({"type": "dpm_solver", "order": 3}, SCHEDULE)
    assert error.value.key == "sampler.order"
    sampler = build_sampler({"type": "dpm_solver", "steps": 1, "order": 1, "corrector": {"type": "langevin"}},
                            SCHEDULE)
    assert isinstance(sampler, DPMSolverSampler) and sampler.corrector is not None
    last = sampler.coefficients(torch.tensor([99]), torch.tensor([-1]))  # one step from pure noise to the clean sample
    assert last["x0_now"].item() == 1.0 and last["x_t"].item() == 0.0 and last["x0_last"].item() == 0.0
