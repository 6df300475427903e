"""``parameterization: energy``: ε is the gradient of a learned scalar energy (ccdp/experts/energy.py)."""

from __future__ import annotations

import json
import math

import pytest
import torch

from ccdp.cli.parser import main
from ccdp.diffusion import build_schedule
from ccdp.experts import build_expert
from ccdp.experts.energy import EnergyNet

SPEC = {"type": "mlp", "conditions": ["observation"], "hidden": [16, 16], "parameterization": "energy"}


def energy_expert(**extra):
    return build_expert({**SPEC, **extra}, action_shape=(2, 2), condition_shapes={"observation": (3,)})


def test_energy_expert_eps_is_the_gradient_of_its_energy():
    expert = energy_expert().double()
    net = expert.net
    assert isinstance(net, EnergyNet)
    g = torch.Generator().manual_seed(0)
    a = torch.randn(5, 2, 2, generator=g, dtype=torch.float64)
    c = torch.randn(5, 3, generator=g, dtype=torch.float64)
    t = torch.tensor([0, 3, 10, 50, 99])
    with torch.no_grad():  # as the sampler calls it
        eps = net(a, t, c)
    assert not eps.requires_grad
    # central finite differences of E along every coordinate
    h = 1e-6
    numeric = torch.zeros_like(a)
    for index in range(4):
        step = torch.zeros(4, dtype=torch.float64)
        step[index] = h
        step = step.reshape(1, 2, 2)
        with torch.no_grad():
            numeric.view(5, 4)[:, index] = (net.energy(a + step, t, c) - net.energy(a - step, t, c)) / (2 * h)
    torch.testing.assert_close(eps, numeric, atol=1e-6, rtol=1e-5)


def test_zero_init_energy_expert_starts_at_the_noise_of_pure_noise():
    expert = energy_expert(zero_init=True)
    a = torch.randn(3, 2, 2)
    with torch.no_grad():
        eps = expert.net(a, torch.tensor([1, 2, 3]), torch.zeros(3, 3))
    torch.testing.assert_close(eps, a)  # E = ½‖a‖²: ε = a, the exact ε at ᾱ = 0


def test_training_graph_reaches_the_parameters_through_the_gradient():
    """The denoising loss on ε = ∇_a E needs a double backward: the parameters get gradients."""
    expert = energy_expert()
    a, c = torch.randn(4, 2, 2), torch.randn(4, 3)
    loss = expert.net(a, torch.tensor([5, 6, 7, 8]), c).square().mean()
    loss.backward()
    grads = [p.grad for p in expert.parameters() if p.requires_grad]
    assert all(g is not None for g in grads) and sum(float(g.abs().sum()) for g in grads) > 0


def test_energy_expert_learns_the_score_of_a_gaussian():
    """Trained with the ε-MSE on 1-D data N(0.5, 0.2²), ε_θ matches the exact ε of the noised Gaussian,
    ε*(x, t) = σ_t (x − √ᾱ_t μ) / (ᾱ_t s² + σ_t²), and the energy is the matching quadratic."""
    torch.manual_seed(0)
    schedule = build_schedule({"steps": 100, "schedule": "cosine"})
    expert = build_expert({"type": "mlp", "conditions": [], "hidden": [32, 32], "parameterization": "energy"},
                          action_shape=(1, 1))
    net = expert.net
    mu, s = 0.5, 0.2
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    g = torch.Generator().manual_seed(0)
    for _ in range(1500):
        x0 = mu + s * torch.randn(256, 1, 1, generator=g)
        t = torch.randint(0, 100, (256,), generator=g)
        noise = torch.randn(x0.shape, generator=g)
        loss = torch.nn.functional.mse_loss(net(schedule.add_noise(x0, noise, t), t), noise)
        opt.zero_grad()
        loss.backward()
        opt.step()
    t = torch.full((41,), 60)
    x = torch.linspace(-1.5, 1.5, 41).reshape(41, 1, 1)
    alpha_bar = float(schedule.alpha_bar(torch.tensor(60)))
    sigma = math.sqrt(1 - alpha_bar)
    exact = sigma * (x - math.sqrt(alpha_bar) * mu) / (alpha_bar * s * s + sigma * sigma)
    with torch.no_grad():
        eps = net(x, t)
    assert float((eps - exact).abs().max()) < 0.1, float((eps - exact).abs().max())


def test_energy_recipe_trains_saves_loads_and_evaluates(tmp_path):
    """The README's usage: ``parameterization: energy`` on an expert entry, through ``ccdp run``."""
    recipe = tmp_path / "energy.yaml"
    recipe.write_text(
        "task: reach2d\nseed: 0\nhorizon: {history: 0, predict: 1, execute: 1}\n"
        "experts:\n  state: {type: mlp, conditions: [observation], hidden: [32, 32], parameterization: energy}\n"
        "graph: state\nsampler: {type: ddim, steps: 5}\ntrain: {steps: 30, batch_size: 64}\n"
        "demos: {episodes: 20}\neval: {episodes: 4}\n")
    out = tmp_path / "run"
    assert main(["run", str(recipe), "--out", str(out)]) == 0
    results = json.loads((out / "results.json").read_text())
    assert results["episodes"] == 4
    from ccdp.runs.loading import load_run

    trained = load_run(out)
    assert isinstance(trained.experts["state"].net, EnergyNet)


@pytest.mark.parametrize("bad", ["score", 3])
def test_unknown_parameterization_is_a_recipe_error(bad):
    from ccdp.errors import RecipeError

    with pytest.raises(RecipeError, match="parameterization"):
        energy_expert(parameterization=bad)


def test_residual_energy_expert_starts_at_zero_correction():
    """``residual: BASE`` adds ε to the base's: with zero_init its energy ½‖a − f‖² − ½‖a‖² starts at ε = 0."""
    expert = build_expert({**SPEC, "zero_init": True, "residual": "prior"}, action_shape=(2, 2),
                          condition_shapes={"observation": (3,)})
    with torch.no_grad():
        eps = expert.net(torch.randn(3, 2, 2), torch.tensor([1, 2, 3]), torch.zeros(3, 3))
    torch.testing.assert_close(eps, torch.zeros_like(eps))
