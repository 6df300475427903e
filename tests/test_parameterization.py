"""ε, velocity and score (ccdp/diffusion/parameterization.py), velocity experts (ccdp/experts/velocity.py) and the
flow samplers (ccdp/diffusion/flow.py), checked against the exact fields of a Gaussian mixture."""

from __future__ import annotations

import json

import pytest
import torch
import yaml

from ccdp import keys
from ccdp.cli.parser import main
from ccdp.diffusion import DDIMSampler, EulerSampler, HeunSampler, build_sampler, build_schedule
from ccdp.diffusion.exact import ComposedMixtureEps, mixture_eps
from ccdp.diffusion.parameterization import (FlowPath, eps_from_velocity, flow_scale, flow_time, score_from_eps,
                                             velocity_from_eps)
from ccdp.errors import RecipeError
from ccdp.experts import Expert, build_expert
from ccdp.experts.velocity import VelocityNet
from tensordict import TensorDict

MEANS = torch.tensor([[-0.6, 0.3], [0.5, -0.4], [0.1, 0.7]], dtype=torch.float64)
SIGMA = 0.15
SCHEDULE = build_schedule({"schedule": "cosine", "steps": 100})


def exact_velocity(x_s: torch.Tensor, s: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """v*(x_s) = E[ε − x0 | x_s] on the straight path x_s = (1 − s) x0 + s ε, x0 ~ Σ w_m N(μ_m, σ² I),
    written from the path itself (not from ε): per mode x_s ~ N((1 − s) μ, V), V = (1 − s)² σ² + s²."""
    s = s.reshape(-1, 1, 1)
    c = 1 - s
    V = c**2 * SIGMA**2 + s**2
    diff = x_s.unsqueeze(1) - c * MEANS  # [N, M, D]
    log_r = weights.log() - diff.square().sum(-1) / (2 * V[:, :, 0])
    r = torch.softmax(log_r, -1).unsqueeze(-1)
    x0 = MEANS + c * SIGMA**2 / V * diff
    eps = s / V * diff
    return (r * (eps - x0)).sum(1)


def points(n=64, seed=0):
    g = torch.Generator().manual_seed(seed)
    t = torch.randint(0, 99, (n,), generator=g)  # below T − 1, where 1 − s is not ~0
    return torch.randn(n, 2, generator=g, dtype=torch.float64), t


def test_the_map_carries_the_exact_epsilon_to_the_exact_velocity_and_back():
    x_t, t = points()
    abar = SCHEDULE.alpha_bar(t)
    w = torch.tensor([0.2, 0.5, 0.3], dtype=torch.float64)
    eps = mixture_eps(x_t, abar, w, MEANS, SIGMA)
    x_s, s = x_t * flow_scale(abar)[:, None], flow_time(abar)
    v = exact_velocity(x_s, s, w)
    torch.testing.assert_close(velocity_from_eps(x_s, eps, s), v, atol=1e-9, rtol=1e-9)
    torch.testing.assert_close(eps_from_velocity(x_s, v, s), eps, atol=1e-12, rtol=1e-12)
    # the score: −ε / σ_t is the gradient of the noised mixture's log-density
    x = x_t.clone().requires_grad_(True)
    ab = abar[:, None]
    var = ab * SIGMA**2 + 1 - ab
    log_p = torch.logsumexp(w.log() - (x.unsqueeze(1) - ab.sqrt().unsqueeze(1) * MEANS).square().sum(-1)
                            / (2 * var), -1)
    (grad,) = torch.autograd.grad(log_p.sum(), x)
    torch.testing.assert_close(score_from_eps(eps, abar), grad, atol=1e-9, rtol=1e-9)


def test_matched_snr_the_path_point_is_the_scaled_noisy_point():
    """x_t = α x0 + σ ε and x_s = (1 − s) x0 + s ε at s(t): x_s = x_t / (α + σ) for any x0, ε."""
    g = torch.Generator().manual_seed(1)
    x0, noise = torch.randn(50, 2, generator=g, dtype=torch.float64), torch.randn(50, 2, generator=g,
                                                                                 dtype=torch.float64)
    t = torch.randint(0, 100, (50,), generator=g)
    abar = SCHEDULE.alpha_bar(t)
    x_t = abar.sqrt()[:, None] * x0 + (1 - abar).sqrt()[:, None] * noise
    s = flow_time(abar)[:, None]
    torch.testing.assert_close(x_t * flow_scale(abar)[:, None], (1 - s) * x0 + s * noise)


class ExactVelocityNet(torch.nn.Module):
    """A velocity network whose answer is the exact v*: net(x_s [B, 1, 2], τ = T s [B]) -> v [B, 1, 2]."""

    def __init__(self, weights, T):
        super().__init__()
        self.weights, self.T = weights, T

    def forward(self, x_s, time):
        return exact_velocity(x_s.reshape(-1, 2), time / self.T, self.weights).reshape(x_s.shape)


def velocity_expert(weights):
    expert = Expert(ExactVelocityNet(weights, SCHEDULE.num_steps), conditions=[], action_shape=(1, 2))
    expert.core.net = VelocityNet(expert.core.net, SCHEDULE)
    return expert.double()


def test_a_velocity_expert_answers_the_exact_epsilon_and_composes_with_an_epsilon_one():
    """An expert that knows the exact velocity of mixture 1 answers mixture 1's exact ε at every training
    timestep; the weighted sum with an exact ε expert of mixture 2 is the exact composition's ε."""
    w1, w2 = torch.tensor([0.6, 0.2, 0.2], dtype=torch.float64), torch.tensor([0.1, 0.1, 0.8], dtype=torch.float64)
    expert = velocity_expert(w1)
    assert expert.parameterization == "velocity"
    x_t, t = points(seed=2)
    eps_v = expert.predict(x_t.reshape(-1, 1, 2), t).reshape(-1, 2)
    abar = SCHEDULE.alpha_bar(t)
    torch.testing.assert_close(eps_v, mixture_eps(x_t, abar, w1, MEANS, SIGMA), atol=1e-9, rtol=1e-9)
    composed = ComposedMixtureEps([(1.0, w1), (-0.5, w2), (0.5, w2)], SCHEDULE, MEANS, SIGMA)
    td = TensorDict({keys.NOISY_ACTION: x_t.reshape(-1, 1, 2), keys.TIMESTEP: t}, batch_size=[x_t.shape[0]])
    exact = composed(td).get(keys.EPS).reshape(-1, 2)
    mixed = 1.0 * eps_v + (-0.5 + 0.5) * mixture_eps(x_t, abar, w2, MEANS, SIGMA)
    torch.testing.assert_close(mixed, exact, atol=1e-9, rtol=1e-9)


def test_a_sampler_row_of_one_timestep_stays_stride_zero_through_the_path():
    path = FlowPath(SCHEDULE)
    t = torch.tensor([40]).expand(6)
    s, scale, time = path.at(t)
    assert s.stride(0) == 0 and time.stride(0) == 0
    torch.testing.assert_close(time, path.rows[2, torch.full((6,), 40)])


def exact_eps_module(weights):
    return ComposedMixtureEps([(1.0, weights)], SCHEDULE, MEANS, SIGMA, report_mix=False)


def sample(sampler, eps_module, n=256, seed=0):
    td = TensorDict({}, batch_size=[n])
    return sampler.sample(eps_module, td, (1, 2), generator=torch.Generator().manual_seed(seed)).reshape(-1, 2)


def test_euler_on_the_straight_path_is_ddim_with_eta_zero():
    w = torch.tensor([0.3, 0.3, 0.4], dtype=torch.float64)
    for steps in (1, 4, 10):
        euler = sample(EulerSampler(SCHEDULE, steps=steps), exact_eps_module(w))
        ddim = sample(DDIMSampler(SCHEDULE, steps=steps, eta=0.0), exact_eps_module(w))
        torch.testing.assert_close(euler, ddim, atol=2e-5, rtol=1e-5)


def reference_heun(x_T, weights, grid):
    """Heun (EDM Algorithm 1) written directly on the straight path with the exact velocity, no clip."""
    abar = SCHEDULE.alpha_bar(grid)
    s_grid = torch.cat([flow_time(abar), torch.zeros(1, dtype=torch.float64)])
    x = x_T.double() * flow_scale(abar[0])
    for i in range(len(grid)):
        s, s_next = s_grid[i], s_grid[i + 1]
        d = exact_velocity(x, s.expand(x.shape[0]), weights)
        x_euler = x + (s_next - s) * d
        if s_next == 0:
            x = x_euler
        else:
            d2 = exact_velocity(x_euler, s_next.expand(x.shape[0]), weights)
            x = x + (s_next - s) * 0.5 * (d + d2)
    return x


def test_heun_matches_a_direct_heun_on_the_path_and_beats_euler_at_equal_steps():
    w = torch.tensor([0.3, 0.3, 0.4], dtype=torch.float64)
    steps = 6
    heun = HeunSampler(SCHEDULE, steps=steps, clip_x0=None)
    assert heun.timesteps().numel() == 2 * steps - 1
    n = 128
    mine = sample(heun, exact_eps_module(w), n=n).double()
    assert heun.last_evaluations == 2 * steps - 1
    x_T = torch.randn(n, 1, 2, generator=torch.Generator().manual_seed(0), dtype=torch.float32).reshape(-1, 2)
    ref = reference_heun(x_T, w, heun.grid())
    torch.testing.assert_close(mine, ref, atol=1e-4, rtol=1e-4)
    # against a 100-step Heun as the ODE's solution, Heun at 6 steps is closer than Euler at 6 steps
    fine = sample(HeunSampler(SCHEDULE, steps=100, clip_x0=None), exact_eps_module(w), n=n).double()
    euler = sample(EulerSampler(SCHEDULE, steps=steps, clip_x0=None), exact_eps_module(w), n=n).double()
    assert (mine - fine).norm() < 0.5 * (euler - fine).norm()


def test_flow_sampler_recipes_and_their_refusals():
    assert isinstance(build_sampler({"type": "heun", "steps": 4}, SCHEDULE), HeunSampler)
    assert isinstance(build_sampler({"type": "euler", "steps": 1}, SCHEDULE), EulerSampler)
    with pytest.raises(RecipeError, match="order") as err:
        build_sampler({"type": "heun", "steps": 1}, SCHEDULE)
    assert err.value.key == "sampler.steps"
    with pytest.raises(RecipeError, match="stochastic step") as err:
        build_sampler({"type": "euler", "steps": 4, "corrector": {"type": "smc"}}, SCHEDULE)
    assert err.value.key == "sampler.corrector"
    langevin = build_sampler({"type": "heun", "steps": 4, "corrector": {"type": "langevin"}}, SCHEDULE)
    assert isinstance(langevin, HeunSampler) and langevin.corrector is not None


def test_a_velocity_expert_learns_the_path_of_a_two_mode_dataset_as_well_as_its_epsilon_twin():
    """Same net, same data, same optimizer steps: the flow-matching twin's ε (through the map) is as close to the
    exact ε as the ε twin's, and both rank held-out chunks by likelihood alike."""
    from ccdp.train.fit import _Denoiser  # the forward training calls

    means = torch.tensor([[-0.5, 0.5], [0.5, -0.5]], dtype=torch.float64)
    w = torch.tensor([0.5, 0.5], dtype=torch.float64)
    twins = {}
    for kind in ("eps", "velocity"):
        torch.manual_seed(0)
        expert = build_expert({"type": "mlp", "conditions": [], "hidden": [64, 64], "parameterization": kind},
                              action_shape=(1, 2), schedule=SCHEDULE)
        model = _Denoiser(expert)
        opt = torch.optim.Adam(expert.parameters(), lr=2e-3)
        g = torch.Generator().manual_seed(0)
        for _ in range(1200):
            x0 = (means[torch.randint(2, (256,), generator=g)] + SIGMA * torch.randn(256, 2, generator=g,
                                                                                        dtype=torch.float64))
            x0 = x0.float().reshape(-1, 1, 2)
            noise = torch.randn(x0.shape, generator=g)
            if kind == "velocity":
                s = torch.rand(256, generator=g)
                pred, target = model((1 - s[:, None, None]) * x0 + s[:, None, None] * noise, s, {}, None), noise - x0
            else:
                t = torch.randint(0, 100, (256,), generator=g)
                pred, target = model(SCHEDULE.add_noise(x0, noise, t), t, {}, None), noise
            loss = torch.nn.functional.mse_loss(pred, target)
            opt.zero_grad()
            loss.backward()
            opt.step()
        twins[kind] = expert.eval()
    x_t, t = points(256, seed=5)
    abar = SCHEDULE.alpha_bar(t)
    exact = mixture_eps(x_t, abar, w, means, SIGMA).float()
    errors = {}
    with torch.no_grad():
        for kind, expert in twins.items():
            eps = expert.predict(x_t.float().reshape(-1, 1, 2), t).reshape(-1, 2)
            errors[kind] = float((eps - exact).square().mean())
    assert errors["velocity"] < 1.5 * errors["eps"] + 0.01, errors
    # the candidates' ranking: denoising loss of held-out chunks (half near a mode, half between the modes)
    g = torch.Generator().manual_seed(9)
    chunks = torch.cat([means[torch.randint(2, (20,), generator=g)] + 0.05 * torch.randn(20, 2, generator=g,
                                                                                            dtype=torch.float64),
                        0.2 * torch.randn(20, 2, generator=g, dtype=torch.float64)]).float().reshape(-1, 1, 2)
    t = torch.arange(5, 100, 10).repeat_interleave(chunks.shape[0])
    x0 = chunks.repeat(10, 1, 1)
    noise = torch.randn(x0.shape, generator=g)
    a_t = SCHEDULE.add_noise(x0, noise, t)
    scores = {}
    with torch.no_grad():
        for kind, expert in twins.items():
            scores[kind] = (expert.predict(a_t, t) - noise).square().flatten(1).sum(1).reshape(10, -1).mean(0)
    rank = {k: v.argsort().argsort().double() for k, v in scores.items()}
    spearman = torch.corrcoef(torch.stack([rank["eps"], rank["velocity"]]))[0, 1]
    assert spearman > 0.7, float(spearman)


def test_velocity_recipe_trains_saves_loads_and_evaluates_mixed_with_epsilon_experts(tmp_path, capsys):
    """The documented usage: ``parameterization: velocity`` on an expert entry of a graph whose other expert is
    an ε one, sampled with Heun, through ``ccdp run``; then the same run evaluated under another parameterization
    is refused, exit 2."""
    recipe = tmp_path / "velocity.yaml"
    recipe.write_text(
        "task: reach2d\nseed: 0\nhorizon: {history: 0, predict: 1, execute: 1}\n"
        "experts:\n  prior: {type: mlp, conditions: [], hidden: [32, 32]}\n"
        "  state: {type: mlp, conditions: [observation], hidden: [32, 32], parameterization: velocity}\n"
        "graph: {base: prior, terms: [{expert: state, weight: 1.0}]}\n"
        "sampler: {type: heun, steps: 3}\ntrain: {steps: 30, batch_size: 64}\n"
        "demos: {episodes: 20}\neval: {episodes: 4}\n")
    out = tmp_path / "run"
    assert main(["run", str(recipe), "--out", str(out)]) == 0
    results = json.loads((out / "results.json").read_text())
    assert results["episodes"] == 4
    from ccdp.runs.loading import load_run

    trained = load_run(out)
    assert isinstance(trained.experts["state"].net, VelocityNet)
    assert trained.experts["prior"].parameterization == "eps"
    # the run's recipe edited to read the velocity weights as ε: refused, naming the expert and the key
    saved = yaml.safe_load((out / "recipe.yaml").read_text())
    saved["experts"]["state"].pop("parameterization")
    (out / "recipe.yaml").write_text(yaml.safe_dump(saved))
    capsys.readouterr()
    assert main(["eval", str(out), "--out", str(tmp_path / "again.json")]) == 2
    err = capsys.readouterr().err
    assert "state.pt" in err and "experts.state.parameterization" in err and "velocity" in err, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "again.json").exists()


def test_a_velocity_residual_expert_is_refused():
    with pytest.raises(RecipeError, match="residual") as err:
        build_expert({"type": "mlp", "conditions": [], "parameterization": "velocity", "residual": "prior"},
                     action_shape=(1, 2), schedule=SCHEDULE)
    assert err.value.key == "parameterization"


def test_recovery_synthesis_and_candidate_ranking_run_on_velocity_experts(tmp_path):
    """Every network of the reach2d CCDP recipe (prior, state and the set-conditioned recovery expert, whose
    data is synthesized from the other two) as a velocity expert, its candidates ranked by likelihood, sampled
    with DPM-Solver++: it trains, synthesizes, ranks and evaluates through ``ccdp run``."""
    from tiny_runs import tiny_reach2d

    path = tiny_reach2d(tmp_path, "ccdp")
    cfg = yaml.safe_load(path.read_text())
    for spec in cfg["experts"].values():
        if "type" in spec:
            spec["parameterization"] = "velocity"
    cfg["candidates"] = {"count": 4, "keep": "likely", "expert": "graph"}
    cfg["sampler"] = {"type": "dpm_solver", "steps": 4}
    path.write_text(yaml.safe_dump(cfg))
    out = tmp_path / "run"
    assert main(["run", str(path), "--out", str(out)]) == 0
    assert json.loads((out / "results.json").read_text())["episodes"] == 5
    recovery = json.loads(next((out / "recovery").glob("*.json")).read_text())
    source = recovery["sources"][0]
    assert 0 < source["rows"] <= source["candidate_rows"], source  # actions the velocity experts synthesized, kept
    assert 0 <= recovery["check"]["hole_ratio"] < float("inf")


@pytest.mark.parametrize("spec, shapes", [
    ({"type": "mlp", "conditions": ["observation"], "hidden": [16, 16]}, {"observation": (3,)}),
    ({"type": "unet", "conditions": ["observation"], "down_dims": [8, 16], "n_groups": 4}, {"observation": (3,)}),
    ({"type": "set_mlp", "conditions": ["failure_set"], "hidden": [16, 16]},
     {"failure_set": (3 * 8,), "failure_set_mask": (3,)}),
])
def test_every_expert_type_takes_the_velocity_parameterization(spec, shapes):
    """MLP, UNet and the set-conditioned expert: ε at the schedule's timesteps, v on the path, gradients reach
    the weights through the flow-matching loss."""
    expert = build_expert({**spec, "parameterization": "velocity"}, action_shape=(4, 2), condition_shapes=shapes,
                          schedule=SCHEDULE)
    assert isinstance(expert.net, VelocityNet) and expert.parameterization == "velocity"
    g = torch.Generator().manual_seed(0)
    conditions = {c: torch.randn(5, *s, generator=g) for c, s in shapes.items()}
    if "failure_set_mask" in conditions:
        conditions["failure_set_mask"] = torch.ones(5, 3, dtype=torch.bool)
    a = torch.randn(5, 4, 2, generator=g)
    with torch.no_grad():
        eps = expert.predict(a, torch.tensor([0, 10, 50, 90, 99]), conditions)
    assert eps.shape == a.shape and torch.isfinite(eps).all()
    v = expert.predict_velocity(a, torch.rand(5, generator=g), conditions)
    v.square().mean().backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in expert.parameters())
