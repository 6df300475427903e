"""Sampler correctors (ccdp.diffusion.correctors) against exact-score experts whose product is known.

Geometry (CCDP-shaped, exact scores): 4 modes at (±0.5, ±0.5), σ = 0.1; a "prior" uniform over
the modes and 3 "recovery" experts, expert i keeping 2.5 % on its failed mode i (32.5 % on each
other), composed as CCDP does, ε̂ = ε_prior + Σ_i w (ε_rec_i − ε_prior) with w = 1
(γ_prior = 1 − 3w = −2, γ_rec = w). The product Π p^{γ} of these well-separated mixtures puts
(1/13)^w on each failed mode relative to the remaining one: share 13/16 = 0.8125 (checked here
numerically too). Plain DDPM with ε̂ reaches ~0.63 (sum of scores ≠ product; Du et al. 2023).
"""

import math

import pytest
import torch
from tensordict import TensorDict

from ccdp import keys
from ccdp.diffusion import (DDIMSampler, DDPMSampler, LangevinCorrector, NoiseSchedule, SMCCorrector,
                            build_sampler)
from ccdp.diffusion import exact
from ccdp.diffusion.correctors import systematic_resample
from ccdp.errors import RecipeError

SCHEDULE = NoiseSchedule.cosine(100)
MEANS = torch.tensor([[0.5, 0.5], [-0.5, 0.5], [-0.5, -0.5], [0.5, -0.5]], dtype=torch.float64)
SIGMA = 0.1
PRIOR = torch.full((4,), 0.25, dtype=torch.float64)
RECOVERY = [torch.tensor([0.025 if m == i else 0.325 for m in range(4)], dtype=torch.float64) for i in range(3)]
REMAINING = 3  # the mode no recovery expert failed on
EXACT_SHARE = 1 / (1 + 3 / 13)


pytestmark = pytest.mark.usefixtures("one_thread")  # tests/conftest.py


def mixture_eps(x, alpha_bar, weights, means=MEANS, sigma=SIGMA):
    return exact.mixture_eps(x, alpha_bar, weights, means, sigma)


def ComposedMixtureEps(experts, schedule=SCHEDULE, report_mix=True):  # noqa: N802  (the library class, this geometry)
    return exact.ComposedMixtureEps(experts, schedule, MEANS, SIGMA, report_mix=report_mix)


def ccdp_experts(w=1.0):
    return [(1 - 3 * w, PRIOR)] + [(w, r) for r in RECOVERY]


def remaining_share(x):
    x = x.reshape(x.shape[0], -1)
    nearest = torch.cdist(x.double(), MEANS).argmin(-1)
    return (nearest == REMAINING).double().mean().item()


def sample(sampler, module, scenes, seed=0, td=None):
    td = TensorDict({}, batch_size=[scenes]) if td is None else td
    return sampler.sample(module, td, (1, 2), generator=torch.Generator().manual_seed(seed))


def test_exact_product_share_numerically():
    """The closed form 13/16 against a grid integral of Π p_i^{γ_i} at t = 0."""
    grid = torch.linspace(-1.2, 1.2, 481, dtype=torch.float64)
    points = torch.cartesian_prod(grid, grid)

    def log_mixture(weights):
        return torch.logsumexp(weights.log() - (points.unsqueeze(1) - MEANS).square().sum(-1) / (2 * SIGMA**2), -1)

    density = torch.softmax(sum(g * log_mixture(w) for g, w in ccdp_experts()), 0)
    share = density[torch.cdist(points, MEANS).argmin(-1) == REMAINING].sum().item()
    assert share == pytest.approx(EXACT_SHARE, abs=1e-4)


def test_plain_ddpm_falls_short_and_smc_approaches_the_product():
    module = ComposedMixtureEps(ccdp_experts())
    plain = remaining_share(sample(DDPMSampler(SCHEDULE, clip_x0=None), module, 2000))
    shares = {K: remaining_share(sample(DDPMSampler(SCHEDULE, clip_x0=None, corrector=SMCCorrector(K, 0.5)),
                                        module, scenes, seed=K))
              for K, scenes in ((8, 1000), (32, 500))}
    assert plain < EXACT_SHARE - 0.12  # measured 0.63 vs 0.8125
    se = math.sqrt(EXACT_SHARE * (1 - EXACT_SHARE) / 500)
    assert shares[8] > plain + 0.1  # measured 0.80
    assert abs(shares[32] - EXACT_SHARE) < 3.5 * se  # measured 0.81


def test_smc_with_one_particle_is_the_plain_sampler_bit_for_bit():
    module = ComposedMixtureEps(ccdp_experts())
    for make in (lambda c: DDPMSampler(SCHEDULE, corrector=c), lambda c: DDIMSampler(SCHEDULE, 10, 1.0, corrector=c)):
        plain = sample(make(None), module, 16, seed=3)
        smc = sample(make(SMCCorrector(1)), module, 16, seed=3)
        assert torch.equal(plain, smc)
    gens = [torch.Generator().manual_seed(10 + b) for b in range(4)]
    plain = DDPMSampler(SCHEDULE).sample(module, TensorDict({}, batch_size=[4]), (1, 2), gens)
    gens = [torch.Generator().manual_seed(10 + b) for b in range(4)]
    smc = DDPMSampler(SCHEDULE, corrector=SMCCorrector(1)).sample(module, TensorDict({}, batch_size=[4]), (1, 2), gens)
    assert torch.equal(plain, smc)


class GaussianProductEps:
    """Experts N(0, σ_i² I) with exponents γ_i: ε_i = √(1−ᾱ) x / (ᾱσ_i² + 1 − ᾱ)."""

    def __init__(self, sigmas, gammas, schedule=SCHEDULE):
        self.sigmas, self.gammas, self.schedule = sigmas, gammas, schedule

    def __call__(self, td):
        x = td.get(keys.NOISY_ACTION).double()
        ab = self.schedule.alpha_bar(td.get(keys.TIMESTEP)).reshape(-1, *(1,) * (x.dim() - 1))
        eps = [(1 - ab).sqrt() * x / (ab * s**2 + 1 - ab) for s in self.sigmas]
        td.set(keys.EPS, sum(g * e for g, e in zip(self.gammas, eps)).float())
        td.set(keys.EPS_MIX_SQNORM, sum(g * e.flatten(1).square().sum(-1) for g, e in zip(self.gammas, eps)).float())
        return td


def test_smc_corrects_the_variance_of_a_gaussian_product():
    """N(0, 0.1²)^½ N(0, 0.8²)^½ = N(0, 2 / (1/0.1² + 1/0.8²)): the sum of scores gives twice that variance."""
    module = GaussianProductEps((0.1, 0.8), (0.5, 0.5))
    target = 2 / (1 / 0.1**2 + 1 / 0.8**2)
    plain = sample(DDPMSampler(SCHEDULE, clip_x0=None), module, 2000).var().item()
    smc = sample(DDPMSampler(SCHEDULE, clip_x0=None, corrector=SMCCorrector(16, 0.5)), module, 1000).var().item()
    assert plain / target > 1.8  # measured 2.0
    assert abs(smc / target - 1) < 0.1  # measured 0.98; SE of the variance ratio ≈ 0.03


def test_equal_width_gaussians_give_equal_weights():
    """For experts N(μ_i, σ²) with Σγ = 1 the product is FP-consistent: ‖ε̂‖² − Σγ‖ε_i‖² is the same for
    every particle, so the weights stay uniform and nothing is resampled (a bracket without the γ_i, or
    with +Σγ‖ε_i‖², would vary with x; the sign and factor are pinned by the variance test above)."""

    class Shifted(GaussianProductEps):
        def __call__(self, td):
            x = td.get(keys.NOISY_ACTION).double()
            ab = self.schedule.alpha_bar(td.get(keys.TIMESTEP)).reshape(-1, 1, 1)
            mus = (torch.tensor([0.5, -0.2]), torch.tensor([-0.3, 0.4]))
            eps = [(1 - ab).sqrt() * (x - ab.sqrt() * m) / (ab * 0.2**2 + 1 - ab) for m in mus]
            td.set(keys.EPS, sum(g * e for g, e in zip(self.gammas, eps)))
            td.set(keys.EPS_MIX_SQNORM, sum(g * e.flatten(1).square().sum(-1) for g, e in zip(self.gammas, eps)))
            return td

    corrector = SMCCorrector(8, 1.0)
    DDPMSampler(SCHEDULE, clip_x0=None, corrector=corrector).sample(
        Shifted(None, (0.3, 0.7)), TensorDict({}, batch_size=[5]), (1, 2), torch.Generator().manual_seed(0))
    assert torch.allclose(corrector.last_weights, torch.full((5, 8), 1 / 8, dtype=torch.float64), atol=1e-6)
    assert corrector.last_resamples.tolist() == [0] * 5


def test_langevin_costs_steps_extra_calls_and_moves_towards_the_product():
    module = ComposedMixtureEps(ccdp_experts())
    plain = remaining_share(sample(DDPMSampler(SCHEDULE, clip_x0=None), module, 2000, seed=5))
    module.calls = 0
    sampler = DDPMSampler(SCHEDULE, clip_x0=None, corrector=LangevinCorrector(steps=2, c=0.1))
    langevin = remaining_share(sample(sampler, module, 2000, seed=5))
    assert module.calls == 100 + 2 * 99  # S extra calls per step, none after the last
    assert sampler.last_evaluations == module.calls  # the sample's cost, as the policy reports it per chunk
    smc = DDIMSampler(SCHEDULE, 10, 1.0, corrector=SMCCorrector(4))
    sample(smc, module, 3)
    assert smc.last_evaluations == 10 * 4  # each returned sample: its 4 particles' 10 steps
    assert plain + 0.02 < langevin < EXACT_SHARE  # measured 0.63 -> 0.68 (S = 2)


def test_per_scene_generators_make_smc_and_langevin_batch_independent():
    """Scene b's generator draws all noise and resampling choices of its K particles; nested td leaves
    (("failures", "features") [B, N, d]) are repeated to the particles."""
    module = ComposedMixtureEps(ccdp_experts())
    features = torch.arange(5 * 3 * 2, dtype=torch.float32).reshape(5, 3, 2)

    def reads_failures(td):
        f = td.get(keys.FAILURE_FEATURES)
        assert f.shape[1:] == (3, 2) and f.shape[0] == td.batch_size[0]
        # every row carries its own scene's features: row r of scene b
        return module(td)

    for corrector in (SMCCorrector(6, 0.9), LangevinCorrector(1, 0.1)):
        sampler = DDPMSampler(SCHEDULE, corrector=corrector)

        def run(rows):
            td = TensorDict({keys.FAILURES: TensorDict({"features": features[rows], "mask": torch.ones(len(rows), 3, dtype=torch.bool)},
                                                       batch_size=[len(rows), 3])}, batch_size=[len(rows)])
            gens = [torch.Generator().manual_seed(100 + r) for r in rows]
            return sampler.sample(reads_failures, td, (1, 2), gens)

        everything = run([0, 1, 2, 3, 4])
        assert everything.shape == (5, 1, 2)
        assert torch.equal(run([3]), everything[3:4])
        assert torch.equal(run([4, 1]), everything[[4, 1]])


def test_expanded_rows_carry_their_scene_conditions():
    """The particles of scene b see scene b's (nested) conditions, contiguously."""
    seen = []

    def spy(td):
        seen.append(td.get(keys.FAILURE_FEATURES)[:, 0, 0].clone())
        td.set(keys.EPS, torch.zeros_like(td.get(keys.NOISY_ACTION)))
        td.set(keys.EPS_MIX_SQNORM, torch.zeros(td.batch_size))
        return td

    features = torch.tensor([10.0, 20.0, 30.0]).reshape(3, 1, 1).expand(3, 2, 4).clone()
    td = TensorDict({keys.FAILURES: TensorDict({"features": features}, batch_size=[3, 2])}, batch_size=[3])
    DDIMSampler(SCHEDULE, 3, 1.0, corrector=SMCCorrector(4)).sample(spy, td, (1, 2), torch.Generator().manual_seed(0))
    assert seen[0].tolist() == [10.0] * 4 + [20.0] * 4 + [30.0] * 4
    assert "noisy_action" not in td.keys()  # the caller's td is not the expanded one


def test_flags_follow_the_returned_particle():
    """Scene 0: every particle meets a NaN ε -> flagged; scene 1: one particle does, dies (weight 0) -> not flagged."""
    module = ComposedMixtureEps(ccdp_experts())

    def nan_rows(td):
        td = module(td)
        if td.get(keys.TIMESTEP)[0] == 50:
            eps = td.get(keys.EPS).clone()
            eps[0:4] = float("nan")  # scene 0, all 4 particles
            eps[4] = float("nan")  # scene 1, particle 0
            td.set(keys.EPS, eps)
        return td

    sampler = DDPMSampler(SCHEDULE, corrector=SMCCorrector(4, 0.0))
    x = sampler.sample(nan_rows, TensorDict({}, batch_size=[3]), (1, 2), torch.Generator().manual_seed(0))
    assert bool(torch.isfinite(x).all())
    assert sampler.last_nonfinite.tolist() == [True, False, False]
    assert sampler.corrector.last_weights[1, 0].item() == 0.0
    assert sampler.last_clipped_steps.shape == (3,)


def test_missing_mix_key_is_a_clear_error():
    sampler = DDPMSampler(SCHEDULE, corrector=SMCCorrector(4))
    with pytest.raises(KeyError, match="eps_mix_sqnorm"):
        sample(sampler, ComposedMixtureEps(ccdp_experts(), report_mix=False), 2)
    sample(DDPMSampler(SCHEDULE, corrector=SMCCorrector(1)), ComposedMixtureEps(ccdp_experts(), report_mix=False), 2)


def test_systematic_resampling():
    weights = torch.tensor([[0.0, 1.0, 0.0, 0.0], [0.25, 0.25, 0.25, 0.25], [0.5, 0.0, 0.0, 0.5]], dtype=torch.float64)
    idx = systematic_resample(weights, torch.tensor([0.3, 0.3, 0.1], dtype=torch.float64))
    assert idx.tolist() == [[1, 1, 1, 1], [0, 1, 2, 3], [0, 0, 3, 3]]


def test_build_sampler_with_correctors():
    sampler = build_sampler({"type": "ddpm", "corrector": {"type": "smc", "particles": 8, "ess_threshold": 0.5}}, SCHEDULE)
    assert isinstance(sampler.corrector, SMCCorrector) and sampler.corrector.particles == 8
    sampler = build_sampler({"type": "ddim", "steps": 25, "eta": 1.0, "corrector": {"type": "smc"}}, SCHEDULE)
    assert sampler.corrector.particles == 8 and sampler.corrector.ess_threshold == 0.5
    sampler = build_sampler({"type": "ddim", "steps": 25, "eta": 0.0,
                             "corrector": {"type": "langevin", "steps": 2, "c": 0.05}}, SCHEDULE)
    assert isinstance(sampler.corrector, LangevinCorrector) and (sampler.corrector.steps, sampler.corrector.c) == (2, 0.05)
    assert build_sampler({"type": "ddpm", "corrector": None}, SCHEDULE).corrector is None
    with pytest.raises(ValueError, match="stochastic"):
        DDIMSampler(SCHEDULE, 10, 0.0, corrector=SMCCorrector(4))


@pytest.mark.parametrize("spec,key", [
    ({"type": "ddim", "steps": 10, "corrector": {"type": "smc"}}, "sampler.corrector"),  # eta defaults to 0
    ({"type": "ddim", "eta": 0.0, "corrector": {"type": "smc", "particles": 4}}, "sampler.corrector"),
    ({"corrector": {"type": "smc", "particles": 0}}, "sampler.corrector.particles"),
    ({"corrector": {"type": "smc", "particles": 2.5}}, "sampler.corrector.particles"),
    ({"corrector": {"type": "smc", "ess_threshold": 1.5}}, "sampler.corrector.ess_threshold"),
    ({"corrector": {"type": "smc", "ess_threshold": -0.1}}, "sampler.corrector.ess_threshold"),
    ({"corrector": {"type": "smc", "particle": 4}}, "sampler.corrector.particle"),
    ({"corrector": {"type": "annealed"}}, "sampler.corrector.type"),
    ({"corrector": {"particles": 4}}, "sampler.corrector.type"),
    ({"corrector": "smc"}, "sampler.corrector"),
    ({"corrector": {"type": "langevin", "steps": 0}}, "sampler.corrector.steps"),
    ({"corrector": {"type": "langevin", "c": 0}}, "sampler.corrector.c"),
    ({"corrector": {"type": "langevin", "particles": 4}}, "sampler.corrector.particles"),
])
def test_corrector_recipe_errors_name_the_key(spec, key):
    with pytest.raises(RecipeError) as info:
        build_sampler(spec, SCHEDULE)
    assert info.value.key == key
