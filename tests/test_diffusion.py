"""ccdp.diffusion: schedules and samplers against hand-computed values of the papers' formulas."""

import math

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn

from ccdp import keys
from ccdp.diffusion import DDIMSampler, DDPMSampler, NoiseSchedule, Sampler, build_sampler, build_schedule
from ccdp.errors import RecipeError

T_SMALL = 4


def nichol_dhariwal_alpha_bar(T, s=0.008):
    """ᾱ_t of Nichol & Dhariwal eq. 17 by hand, with β clipped at 0.999: list over t = 0..T-1."""
    f = [math.cos((t / T + s) / (1 + s) * math.pi / 2) ** 2 for t in range(T + 1)]
    betas = [min(1 - f[t + 1] / f[t], 0.999) for t in range(T)]
    return betas, [math.prod(1 - b for b in betas[: t + 1]) for t in range(T)]


HAND_BETAS, HAND_ABAR = nichol_dhariwal_alpha_bar(T_SMALL)


def abar(t):
    return 1.0 if t < 0 else HAND_ABAR[t]


def long(values):
    return torch.tensor(values, dtype=torch.long)


class Linear(nn.Module):
    """ε(x_t, t) = 0.3 x_t + 0.01 t: deterministic, depends on both inputs."""

    def forward(self, noisy_action, timestep):
        return 0.3 * noisy_action + 0.01 * timestep.to(noisy_action.dtype).reshape(-1, 1, 1)


def eps_module(net):
    return TensorDictModule(net, in_keys=[keys.NOISY_ACTION, keys.TIMESTEP], out_keys=[keys.EPS])


class Oracle(nn.Module):
    """The exact ε for data that is a single point x0: ε = (x_t - sqrt(ᾱ_t) x0) / sqrt(1 - ᾱ_t)."""

    def __init__(self, schedule, x0):
        super().__init__()
        self.schedule, self.x0 = schedule, x0

    def forward(self, noisy_action, timestep):
        return self.schedule.predict_eps(noisy_action, self.x0.expand_as(noisy_action), timestep)


# --- schedules ---------------------------------------------------------------------------------


def test_cosine_schedule_matches_nichol_dhariwal():
    schedule = NoiseSchedule.cosine(T_SMALL)
    assert schedule.num_steps == T_SMALL
    assert schedule.betas.dtype == torch.float32
    assert torch.allclose(schedule.betas, torch.tensor(HAND_BETAS, dtype=torch.float32), atol=1e-6)
    assert torch.allclose(schedule.alphas, 1 - torch.tensor(HAND_BETAS, dtype=torch.float32), atol=1e-6)
    assert torch.allclose(schedule.alphas_cumprod, torch.tensor(HAND_ABAR, dtype=torch.float32), atol=1e-6)
    assert schedule.betas[-1].item() == pytest.approx(0.999)  # f(T) = 0: the last beta is clipped
    assert HAND_BETAS[0] == pytest.approx(1 - math.cos((1 / 4 + 0.008) / 1.008 * math.pi / 2) ** 2
                                          / math.cos(0.008 / 1.008 * math.pi / 2) ** 2)

    long_schedule = NoiseSchedule.cosine(100)
    assert float(long_schedule.betas.max()) <= 0.999 + 1e-7
    assert bool(torch.all(long_schedule.alphas_cumprod[1:] < long_schedule.alphas_cumprod[:-1]))
    assert set(dict(long_schedule.state_dict())) == {"betas", "alphas", "alphas_cumprod"}


def test_linear_schedule_endpoints_and_spacing():
    schedule = NoiseSchedule.linear(10, beta_start=1e-4, beta_end=2e-2)
    assert schedule.betas[0].item() == pytest.approx(1e-4, rel=1e-6)
    assert schedule.betas[-1].item() == pytest.approx(2e-2, rel=1e-6)
    assert torch.allclose(schedule.betas.diff(), torch.full((9,), (2e-2 - 1e-4) / 9), atol=1e-8)
    assert schedule.alphas_cumprod[3].item() == pytest.approx(math.prod(1 - b for b in schedule.betas[:4].tolist()))
    with pytest.raises(ValueError):
        NoiseSchedule([0.1, 1.0])


def test_add_noise_per_sample_timesteps_and_inverses():
    schedule = NoiseSchedule.cosine(T_SMALL)
    generator = torch.Generator().manual_seed(1)
    x0, noise = torch.randn(3, 2, 2, generator=generator), torch.randn(3, 2, 2, generator=generator)
    t = long([0, 2, 3])
    noisy = schedule.add_noise(x0, noise, t)
    for row, step in enumerate(t.tolist()):
        expected = math.sqrt(abar(step)) * x0[row] + math.sqrt(1 - abar(step)) * noise[row]
        assert torch.allclose(noisy[row], expected, atol=1e-6)
    assert torch.allclose(schedule.predict_x0(noisy, noise, t), x0, atol=1e-3)  # ᾱ_3 ≈ 2e-4 amplifies rounding
    assert torch.allclose(schedule.predict_eps(noisy, x0, t), noise, atol=1e-5)
    assert torch.equal(schedule.add_noise(x0, noise, long([-1, -1, -1])), x0)  # ᾱ_{-1} = 1


# --- single steps --------------------------------------------------------------------------------

X_T = torch.tensor([[[0.5, -1.0]], [[0.2, 0.4]], [[-0.3, 0.8]], [[1.5, -0.5]]])
EPS = torch.tensor([[[0.1, 0.3]], [[-0.2, 0.5]], [[0.7, -0.4]], [[0.05, 0.2]]])
NOISE = torch.tensor([[[1.0, -0.5]], [[0.3, 0.9]], [[-1.2, 0.4]], [[0.6, 0.6]]])
T_NOW, T_PREV = [3, 2, 0, 3], [2, 1, -1, 0]  # consecutive steps, the final step, a skipping step


def hand_x0(row):
    a = abar(T_NOW[row])
    return (X_T[row] - math.sqrt(1 - a) * EPS[row]) / math.sqrt(a)


@pytest.mark.parametrize("variance", ["beta_tilde", "beta"])
def test_ddpm_step_matches_ho_et_al(variance):
    sampler = DDPMSampler(NoiseSchedule.cosine(T_SMALL), variance=variance, clip_x0=None)
    out = sampler.step(EPS, long(T_NOW), long(T_PREV), X_T, noise=NOISE).prev_sample
    for row, (t, t_prev) in enumerate(zip(T_NOW, T_PREV)):
        a_t, a_prev = abar(t), abar(t_prev)
        alpha = a_t / a_prev
        beta = 1 - alpha
        if t_prev == t - 1:
            assert beta == pytest.approx(HAND_BETAS[t], rel=1e-9)  # general α_t is the schedule's α_t
        mean = (math.sqrt(a_prev) * beta / (1 - a_t)) * hand_x0(row) \
            + (math.sqrt(alpha) * (1 - a_prev) / (1 - a_t)) * X_T[row]
        var = (1 - a_prev) / (1 - a_t) * beta if variance == "beta_tilde" else beta
        if t_prev < 0:
            var = 0.0  # no noise on the final step
        assert torch.allclose(out[row], mean + math.sqrt(var) * NOISE[row], atol=1e-5), (row, variance)
    # the final step returns x̂0 itself
    assert torch.allclose(out[2], hand_x0(2), atol=1e-6)


@pytest.mark.parametrize("eta", [0.0, 0.5])
def test_ddim_step_matches_song_et_al_eq12(eta):
    sampler = DDIMSampler(NoiseSchedule.cosine(T_SMALL), steps=T_SMALL, eta=eta, clip_x0=None)
    out = sampler.step(EPS, long(T_NOW), long(T_PREV), X_T, noise=NOISE).prev_sample
    for row, (t, t_prev) in enumerate(zip(T_NOW, T_PREV)):
        a_t, a_prev = abar(t), abar(t_prev)
        sigma = eta * math.sqrt((1 - a_prev) / (1 - a_t)) * math.sqrt(1 - a_t / a_prev)
        expected = math.sqrt(a_prev) * hand_x0(row) + math.sqrt(1 - a_prev - sigma**2) * EPS[row] + sigma * NOISE[row]
        assert torch.allclose(out[row], expected, atol=1e-5), (row, eta)


def test_ddim_eta0_ignores_noise():
    sampler = DDIMSampler(NoiseSchedule.cosine(T_SMALL), steps=T_SMALL, eta=0.0)
    args = (EPS, long(T_NOW), long(T_PREV), X_T)
    assert torch.equal(sampler.step(*args, noise=NOISE).prev_sample, sampler.step(*args).prev_sample)
    assert torch.equal(sampler.step(*args, noise=100 * NOISE).prev_sample, sampler.step(*args).prev_sample)


def test_clipped_x0_recomputes_eps_for_ddim_direction():
    sampler = DDIMSampler(NoiseSchedule.cosine(T_SMALL), steps=T_SMALL, clip_x0=0.5)
    t, t_prev = long([1]), long([0])
    x_t, eps = torch.tensor([[[0.9, -0.1]]]), torch.tensor([[[-2.0, 0.1]]])
    a_t, a_prev = abar(1), abar(0)
    x0 = ((x_t - math.sqrt(1 - a_t) * eps) / math.sqrt(a_t)).clamp(-0.5, 0.5)
    assert x0[0, 0, 0].item() == 0.5  # the clip is active on the first entry
    eps_clipped = (x_t - math.sqrt(a_t) * x0) / math.sqrt(1 - a_t)
    expected = math.sqrt(a_prev) * x0 + math.sqrt(1 - a_prev) * eps_clipped
    assert torch.allclose(sampler.step(eps, t, t_prev, x_t).prev_sample, expected, atol=1e-6)


# --- the sampling loop ---------------------------------------------------------------------------


def test_sample_writes_noisy_action_and_timestep_and_reads_eps():
    schedule = NoiseSchedule.cosine(20)
    seen = []

    class Recorder(nn.Module):
        def forward(self, noisy_action, timestep):
            seen.append((noisy_action.clone(), timestep.clone()))
            return torch.full_like(noisy_action, 0.25)

    sampler = DDIMSampler(schedule, steps=5, clip_x0=None)
    td = TensorDict({keys.OBSERVATION: torch.zeros(3, 4)}, batch_size=[3])
    out = sampler.sample(eps_module(Recorder()), td, (2, 2), generator=torch.Generator().manual_seed(0))
    assert out.shape == (3, 2, 2)
    assert [step.tolist() for _, step in seen] == [[t] * 3 for t in sampler.timesteps().tolist()]
    assert sampler.timesteps().tolist() == [19, 14, 10, 5, 0]
    assert all(step.dtype == torch.long for _, step in seen)
    assert torch.equal(seen[0][0], torch.randn(3, 2, 2, generator=torch.Generator().manual_seed(0)))
    # replay the chain by hand from the recorded inputs: each x_t fed in is the previous step's output
    chain = [x for x, _ in seen] + [out]
    for (x_t, t), x_next, t_prev in zip(seen, chain[1:], sampler.timesteps().tolist()[1:] + [-1]):
        a_t, a_prev = abar_of(schedule, t[0]), abar_of(schedule, t_prev)
        x0 = (x_t - math.sqrt(1 - a_t) * 0.25) / math.sqrt(a_t)
        assert torch.allclose(x_next, math.sqrt(a_prev) * x0 + math.sqrt(1 - a_prev) * 0.25, atol=1e-4)
    assert torch.equal(td[keys.TIMESTEP], long([0, 0, 0]))
    assert torch.equal(td[keys.EPS], torch.full((3, 2, 2), 0.25))
    assert not sampler.last_nonfinite.any()


def abar_of(schedule, t):
    return 1.0 if t < 0 else schedule.alphas_cumprod_f64[int(t)].item()


def test_ddim_all_steps_equals_hand_chain():
    schedule = NoiseSchedule.cosine(T_SMALL)
    sampler = DDIMSampler(schedule, steps=T_SMALL, clip_x0=None)
    assert sampler.timesteps().tolist() == [3, 2, 1, 0]
    td = TensorDict({}, batch_size=[2])
    out = sampler.sample(eps_module(Linear()), td, (1, 2), generator=torch.Generator().manual_seed(3))

    x = torch.randn(2, 1, 2, generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    for t in range(T_SMALL - 1, -1, -1):
        eps = 0.3 * x + 0.01 * t
        x0 = (x - math.sqrt(1 - abar(t)) * eps) / math.sqrt(abar(t))
        x = math.sqrt(abar(t - 1)) * x0 + math.sqrt(1 - abar(t - 1)) * eps
    assert torch.allclose(out.double(), x, atol=1e-4)
    # determinism: the same initial noise gives the same sample
    again = sampler.sample(eps_module(Linear()), td, (1, 2), generator=torch.Generator().manual_seed(3))
    assert torch.equal(out, again)


@pytest.mark.parametrize("sampler_spec", [{"type": "ddpm"}, {"type": "ddpm", "variance": "beta"},
                                          {"type": "ddim", "steps": 10}, {"type": "ddim", "steps": 7, "eta": 1.0}])
def test_oracle_eps_recovers_the_data_point(sampler_spec):
    schedule = NoiseSchedule.cosine(50)
    x0 = torch.tensor([[0.3, -0.7]])
    sampler = build_sampler(sampler_spec, schedule)
    td = TensorDict({}, batch_size=[4])
    out = sampler.sample(eps_module(Oracle(schedule, x0)), td, (1, 2), generator=torch.Generator().manual_seed(0))
    assert torch.allclose(out, x0.expand(4, 1, 2), atol=1e-4)


def test_multi_dim_batch():
    schedule = NoiseSchedule.cosine(10)
    x0 = torch.tensor([[0.1, 0.2]])

    class FlatOracle(Oracle):
        def forward(self, noisy_action, timestep):
            return super().forward(noisy_action.flatten(0, 1), timestep.flatten()).reshape(noisy_action.shape)

    td = TensorDict({}, batch_size=[2, 3])
    out = DDPMSampler(schedule).sample(eps_module(FlatOracle(schedule, x0)), td, (1, 2),
                                       generator=torch.Generator().manual_seed(0))
    assert out.shape == (2, 3, 1, 2)
    assert td[keys.TIMESTEP].shape == (2, 3)
    assert torch.allclose(out, x0.expand(2, 3, 1, 2), atol=1e-4)


# --- guards --------------------------------------------------------------------------------------


@pytest.mark.parametrize("sampler_class", [DDPMSampler, DDIMSampler])
@pytest.mark.parametrize("clip", [1.0, 0.5])
def test_clip_x0_bounds_outputs_under_huge_eps(sampler_class, clip):
    huge = TensorDictModule(lambda x, t: 1e6 * torch.ones_like(x), in_keys=[keys.NOISY_ACTION, keys.TIMESTEP],
                            out_keys=[keys.EPS])
    sampler = sampler_class(NoiseSchedule.cosine(20), clip_x0=clip)
    out = sampler.sample(huge, TensorDict({}, batch_size=[5]), (3, 2), generator=torch.Generator().manual_seed(0))
    assert out.abs().max().item() <= clip + 1e-6
    assert not sampler.last_nonfinite.any()


@pytest.mark.parametrize("sampler_class", [DDPMSampler, DDIMSampler])
@pytest.mark.parametrize("clip", [1.0, None])
def test_nonfinite_eps_keeps_samples_finite_and_is_flagged(sampler_class, clip):
    def poisoned(x, t):
        eps = 0.1 * x
        eps[1, 0, 0] = float("nan")  # sample 1 diverges
        eps[2, 0, 1] = float("inf") if int(t[0]) == 0 else eps[2, 0, 1]  # sample 2 only on the last step
        return eps

    module = TensorDictModule(poisoned, in_keys=[keys.NOISY_ACTION, keys.TIMESTEP], out_keys=[keys.EPS])
    sampler = sampler_class(NoiseSchedule.cosine(20), clip_x0=clip)
    out = sampler.sample(module, TensorDict({}, batch_size=[4]), (2, 2), generator=torch.Generator().manual_seed(0))
    assert torch.isfinite(out).all()
    assert sampler.last_nonfinite.tolist() == [False, True, True, False]


# --- determinism ---------------------------------------------------------------------------------


@pytest.mark.parametrize("sampler_spec", [{"type": "ddpm"}, {"type": "ddim", "steps": 5, "eta": 0.5}])
def test_generator_determinism(sampler_spec):
    sampler = build_sampler(sampler_spec, NoiseSchedule.cosine(20))
    module = eps_module(Linear())

    def draw(seed):
        td = TensorDict({}, batch_size=[3])
        return sampler.sample(module, td, (4, 2), generator=torch.Generator().manual_seed(seed))

    assert torch.equal(draw(0), draw(0))
    assert (draw(0) - draw(1)).abs().max().item() > 1e-2


# --- factories -----------------------------------------------------------------------------------


def test_build_schedule_and_sampler():
    schedule = build_schedule({"schedule": "cosine", "steps": 30})
    assert isinstance(schedule, NoiseSchedule) and schedule.num_steps == 30
    assert torch.equal(schedule.betas, NoiseSchedule.cosine(30).betas)
    linear = build_schedule({"schedule": "linear", "steps": 8, "beta_end": 0.05})
    assert linear.betas[-1].item() == pytest.approx(0.05)

    ddim = build_sampler({"type": "ddim", "steps": 6, "eta": 0.2, "clip_x0": None}, schedule)
    assert isinstance(ddim, DDIMSampler) and isinstance(ddim, Sampler)
    assert (ddim.steps, ddim.eta, ddim.clip_x0) == (6, 0.2, None)
    ddpm = build_sampler({"type": "ddpm", "clip_x0": False}, schedule)
    assert isinstance(ddpm, DDPMSampler) and ddpm.clip_x0 is None and ddpm.variance == "beta_tilde"
    assert build_sampler({"type": "ddpm"}, schedule).clip_x0 == 1.0


@pytest.mark.parametrize("spec, key", [
    ({"type": "x"}, "sampler.type"),
    ({"type": "ddim", "steps": 0}, "sampler.steps"),
    ({"type": "ddim", "steps": 31}, "sampler.steps"),
    ({"type": "ddim", "steps": 2.5}, "sampler.steps"),
    ({"type": "ddim", "eta": -1.0}, "sampler.eta"),
    ({"type": "ddpm", "variance": "small"}, "sampler.variance"),
    ({"type": "ddpm", "clip_x0": -1}, "sampler.clip_x0"),
    ({"type": "ddpm", "steps": 10}, "sampler.steps"),  # DDPM visits every timestep: no steps option
])
def test_build_sampler_errors_name_the_key(spec, key):
    with pytest.raises(RecipeError) as error:
        build_sampler(spec, NoiseSchedule.cosine(30))
    assert error.value.key == key


def test_build_errors_messages():
    with pytest.raises(RecipeError, match=r"unknown sampler type 'x' \(known: ddpm, ddim, dpm_solver, euler, heun\)"):
        build_sampler({"type": "x"}, NoiseSchedule.cosine(5))
    for spec, key in [({"schedule": "sigmoid"}, "diffusion.schedule"), ({"steps": 0}, "diffusion.steps"),
                      ({"schedule": "linear", "beta_end": 1.5}, "diffusion.beta_end"),
                      ({"schedule": "cosine", "beta_end": 0.1}, "diffusion.beta_end")]:
        with pytest.raises(RecipeError) as error:
            build_schedule(spec)
        assert error.value.key == key


# --- the tabled loop (per-step coefficients computed once) ---------------------------------------


def _poisoned(noisy_action, timestep):
    eps = 0.8 * noisy_action + 0.05 * timestep.to(noisy_action.dtype).reshape(-1, 1, 1) - 0.2
    eps[1, 0, 0] = float("nan")
    return eps


@pytest.mark.parametrize("sampler_spec", [{"type": "ddpm"}, {"type": "ddpm", "variance": "beta", "clip_x0": None},
                                          {"type": "ddim", "steps": 6}, {"type": "ddim", "steps": 6, "eta": 0.5},
                                          {"type": "ddim", "steps": 20, "eta": 1.0, "clip_x0": 0.3}])
def test_sample_equals_its_steps_bit_for_bit(sampler_spec):
    """sample() takes its coefficients from a table; it must give the bits that step() gives at each t."""
    schedule = NoiseSchedule.cosine(20)
    sampler = build_sampler(sampler_spec, schedule)
    module = eps_module(_poisoned)
    out = sampler.sample(module, TensorDict({}, batch_size=[3]), (2, 2), generator=torch.Generator().manual_seed(4))

    generator = torch.Generator().manual_seed(4)
    x = torch.randn(3, 2, 2, generator=generator)
    timesteps = sampler.timesteps().tolist()
    nonfinite, clipped = torch.zeros(3, dtype=torch.bool), torch.zeros(3, dtype=torch.long)
    for t, t_prev in zip(timesteps, timesteps[1:] + [-1]):
        step = sampler.step(_poisoned(x, long([t] * 3)), long([t] * 3), long([t_prev] * 3), x, generator=generator)
        x, nonfinite, clipped = step.prev_sample, nonfinite | step.nonfinite, clipped + step.clipped
    assert torch.equal(out, x)
    assert torch.equal(sampler.last_nonfinite, nonfinite) and nonfinite.tolist() == [False, True, False]
    assert torch.equal(sampler.last_clipped_steps, clipped)
    if sampler.clip_x0 is not None:
        assert clipped.sum() > 0  # the clamp was exercised


def test_coefficient_table_is_cached_and_follows_the_schedule_and_settings():
    schedule = NoiseSchedule.cosine(10)
    sampler = DDIMSampler(schedule, steps=5, eta=0.5)
    table = sampler.coefficient_table(torch.float32, "cpu")
    assert sampler.coefficient_table(torch.float32, "cpu") is table  # computed once
    assert table[0].tolist() == [9, 7, 4, 2, 0, -1]
    sqrt_abar, sqrt_one_minus_abar, c = table[1][0]
    assert sqrt_abar == pytest.approx(math.sqrt(abar_of(schedule, 9)), rel=1e-6)
    assert sqrt_one_minus_abar == pytest.approx(math.sqrt(1 - abar_of(schedule, 9)), rel=1e-6)
    assert c["sigma"] > 0 and table[1][-1][2]["sigma"] == 0.0  # no noise on the final step

    sampler.eta = 1.0
    assert sampler.coefficient_table(torch.float32, "cpu")[1][0][2]["sigma"] > c["sigma"]
    sampler.steps = 3
    assert sampler.coefficient_table(torch.float32, "cpu")[0].tolist() == [9, 4, 0, -1]
    assert sampler.coefficient_table(torch.float64, "cpu") is not sampler.coefficient_table(torch.float32, "cpu")
    before = sampler.coefficient_table(torch.float32, "cpu")[1][0][0]
    with torch.no_grad():  # the schedule changed in place (its version moves): the table follows
        schedule.alphas_cumprod_f64.mul_(0.5)
    assert sampler.coefficient_table(torch.float32, "cpu")[1][0][0] == pytest.approx(before * math.sqrt(0.5), rel=1e-6)

    ddpm = DDPMSampler(NoiseSchedule.cosine(10))
    plain = ddpm.coefficient_table(torch.float32, "cpu")[1][3][2]["sigma"]
    ddpm.variance = "beta"
    assert ddpm.coefficient_table(torch.float32, "cpu")[1][3][2]["sigma"] > plain  # β > β̃
