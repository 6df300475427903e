"""Exact-score Gaussian-mixture ε modules: oracle experts whose product of densities is known.

For data Σ_m w_m N(μ_m, σ² I), the noised marginal at ᾱ is Σ_m w_m N(√ᾱ μ_m, v I) with
v = ᾱσ² + 1 − ᾱ, and its exact noise prediction is ε*(x) = √(1−ᾱ)/v · (x − √ᾱ Σ_m r_m(x) μ_m),
r the posterior mode responsibilities. :class:`ComposedMixtureEps` composes such experts as
ε̂ = Σ_i γ_i ε_i and reports Σ_i γ_i ‖ε_i‖² (what :class:`ccdp.composers.ComposedEps` reports),
so samplers and correctors can be measured apart from any learned network (tests, benchmarks).
:class:`MixtureExpert` is one such ε as an expert the composer takes, a recovery expert's included, so a
recipe graph (its weights, adaptive ones too) runs on exact scores.
"""

from __future__ import annotations

import torch

from ccdp import keys
from ccdp.diffusion.schedule import NoiseSchedule


def mixture_eps(x: torch.Tensor, alpha_bar: torch.Tensor, weights: torch.Tensor, means: torch.Tensor,
                sigma: float) -> torch.Tensor:
    """Exact ε of Σ_m w_m N(μ_m, σ² I) at x [N, D] (``alpha_bar`` [N], ``means`` [M, D], ``weights`` [M] or one
    row per sample [N, M])."""
    ab = alpha_bar.reshape(-1, 1)
    v = ab * sigma**2 + 1 - ab
    log_r = weights.log() - (x.unsqueeze(1) - ab.sqrt().unsqueeze(1) * means).square().sum(-1) / (2 * v)
    return (1 - ab).sqrt() / v * (x - ab.sqrt() * (torch.softmax(log_r, -1) @ means))


class ComposedMixtureEps:
    """A TensorDictModule-like ε: ε̂ = Σ_i γ_i ε_i under ``keys.EPS``, Σ_i γ_i ‖ε_i‖² under ``keys.EPS_MIX_SQNORM``.

    ``experts``: a list of (γ_i, mixture weights [M]) over shared ``means`` and ``sigma``;
    ``calls`` counts the calls (cost in ε evaluations).
    """

    def __init__(self, experts, schedule: NoiseSchedule, means: torch.Tensor, sigma: float, report_mix: bool = True):
        self.experts, self.schedule, self.means, self.sigma = experts, schedule, means, sigma
        self.report_mix = report_mix
        self.calls = 0

    def __call__(self, td):
        self.calls += 1
        x = td.get(keys.NOISY_ACTION)
        flat = x.reshape(x.shape[0], -1).double()
        alpha_bar = self.schedule.alpha_bar(td.get(keys.TIMESTEP))
        eps = [(g, mixture_eps(flat, alpha_bar, w, self.means, self.sigma)) for g, w in self.experts]
        td.set(keys.EPS, sum(g * e for g, e in eps).reshape(x.shape).to(x.dtype))
        if self.report_mix:
            td.set(keys.EPS_MIX_SQNORM, sum(g * e.square().sum(-1) for g, e in eps).to(x.dtype))
        return td


class MixtureExpert(torch.nn.Module):
    """An exact-score expert the composer (:func:`ccdp.composers.compose`) takes like a trained one.

    Its data is Σ_m w_m N(μ_m, σ² I) over ``means`` [M, D]: ``weights`` [M] fixed, or, with ``failure_keep``,
    a recovery expert's, conditioned on a failure z: ``failure_keep`` on the mode nearest z and the rest spread
    evenly over the other modes. ``calls`` counts the calls to :meth:`predict`."""

    def __init__(self, schedule: NoiseSchedule, means: torch.Tensor, sigma: float,
                 weights: torch.Tensor | None = None, failure_keep: float | None = None, name: str = "mixture"):
        super().__init__()
        if (weights is None) == (failure_keep is None):
            raise ValueError("give the mixture weights or failure_keep (a recovery expert), not both")
        self.schedule, self.means, self.sigma = schedule, means, sigma
        self.weights, self.failure_keep, self.name = weights, failure_keep, name
        self.conditions = ("failure",) if failure_keep is not None else ()
        self.condition_keys = {"failure": keys.FAILURE_FEATURES} if failure_keep is not None else {}
        self.calls = 0

    def mode_weights(self, failure: torch.Tensor | None, rows: int) -> torch.Tensor:
        """[rows, M] mixture weights (per row: the failure's nearest mode gets ``failure_keep``)."""
        if self.failure_keep is None:
            return self.weights.expand(rows, -1)
        count = self.means.shape[0]
        failed = torch.cdist(failure.reshape(rows, -1).double(), self.means).argmin(-1)
        rest = torch.full((rows, count), (1 - self.failure_keep) / (count - 1), dtype=torch.float64)
        return rest.scatter(1, failed[:, None], self.failure_keep)

    def predict(self, noisy_action: torch.Tensor, timestep: torch.Tensor, conditions: dict) -> torch.Tensor:
        self.calls += 1
        flat = noisy_action.reshape(noisy_action.shape[0], -1).double()
        weights = self.mode_weights(conditions.get("failure"), flat.shape[0])
        eps = mixture_eps(flat, self.schedule.alpha_bar(timestep), weights, self.means, self.sigma)
        return eps.reshape(noisy_action.shape).to(noisy_action.dtype)
