r"""ε, velocity and score of one Gaussian path, and the map between them (written once, here).

The experts' schedule noises a clean chunk x0 as

    x_t = α_t x0 + σ_t ε,       α_t = sqrt(ᾱ_t),  σ_t = sqrt(1 − ᾱ_t)        (variance preserving),

and rectified flow (a straight path) as

    x_s = (1 − s) x0 + s ε,     s ∈ [0, 1],   velocity  v = dx_s/ds = ε − x0.

Both are Gaussian paths; two points with the same signal-to-noise ratio carry the same information. Matching
α_t / σ_t = (1 − s) / s gives

    s(t) = σ_t / (α_t + σ_t),        x_s = x_t / (α_t + σ_t),

because (1 − s) = α_t / (α_t + σ_t): dividing x_t by α_t + σ_t turns α_t x0 + σ_t ε into (1 − s) x0 + s ε.
On the straight path x0 = x_s − s v and ε = x_s + (1 − s) v, so at one (x, t) the three fields are affine in
one another:

    ε = x_s + (1 − s) v                          (velocity -> ε)
    v = ε − x0 = (ε − x_s) / (1 − s)             (ε -> velocity)
    ∇ log p_t(x_t) = −ε / σ_t                    (ε <-> score, Tweedie)

Composition is a product of densities, Π_i p_i^{γ_i}, whose score is the weighted sum of scores Σ_i γ_i ∇ log
p_i: linear in the score, so linear in ε (one σ_t for all terms). Velocity is affine in the score with an x term,
v = a(s) x + b(s) ∇ log p, so a weighted sum of velocities is the velocity of the product only when the weights
sum to 1; CCDP's recovery weights do not. So every expert is brought to ε before the composer sums the terms
(:class:`FlowPath` does it inside a velocity expert, ``ccdp.experts.velocity``), and a flow sampler forms the
composed velocity v = ε − x̂0 from the composed ε and its guarded x̂0 (``ccdp.diffusion.flow``; where nothing is
clipped that is :func:`velocity_from_eps`). ``tests/test_parameterization.py`` checks the map
against the exact fields of a Gaussian mixture (:mod:`ccdp.diffusion.exact`) in both coordinates.
"""

from __future__ import annotations

import torch
from torch import nn

from ccdp.diffusion.schedule import NoiseSchedule, _per_sample


def flow_time(alpha_bar: torch.Tensor) -> torch.Tensor:
    """s(t) = σ_t / (α_t + σ_t): the straight path's time at ᾱ_t's signal-to-noise ratio."""
    alpha, sigma = alpha_bar.sqrt(), (1 - alpha_bar).sqrt()
    return sigma / (alpha + sigma)


def flow_scale(alpha_bar: torch.Tensor) -> torch.Tensor:
    """1 / (α_t + σ_t): x_s = x_t · flow_scale."""
    return 1.0 / (alpha_bar.sqrt() + (1 - alpha_bar).sqrt())


def eps_from_velocity(x_s: torch.Tensor, v: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
    """ε = x_s + (1 − s) v (``s`` per sample, broadcast over the event dims)."""
    return x_s + _per_sample(1 - s, x_s) * v


def velocity_from_eps(x_s: torch.Tensor, eps: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
    """v = (ε − x_s) / (1 − s); needs s < 1 (at s = 1, x_s is pure noise and x0 is unseen)."""
    return (eps - x_s) / _per_sample(1 - s, x_s)


def score_from_eps(eps: torch.Tensor, alpha_bar: torch.Tensor) -> torch.Tensor:
    """∇ log p_t(x_t) = −ε / σ_t."""
    return -eps / _per_sample((1 - alpha_bar).sqrt().to(eps.dtype), eps)


class FlowPath(nn.Module):
    """The straight path at the schedule's training timesteps: per t, s(t), the scale 1 / (α_t + σ_t) and the
    time a velocity network is given, ``time_scale · s`` (the schedule's T, so that a sinusoidal time embedding
    sees the ε network's range [0, T]). Computed in float64 and kept as float32 and float64 rows (a float64 call
    reads the float64 ones); not saved (the schedule is recorded and checked with every checkpoint)."""

    def __init__(self, schedule: NoiseSchedule):
        super().__init__()
        alpha_bar = schedule.alphas_cumprod_f64
        s = flow_time(alpha_bar)
        self.time_scale = float(schedule.num_steps)
        rows = torch.stack([s, flow_scale(alpha_bar), self.time_scale * s])  # [3, T]: s, scale, time
        self.register_buffer("rows", rows.float(), persistent=False)
        self.register_buffer("rows_f64", rows, persistent=False)

    def at(self, t: torch.Tensor, dtype: torch.dtype = torch.float32) -> tuple[torch.Tensor, ...]:
        """(s, scale, network time) at the long timesteps ``t`` [B], in ``dtype``. A stride-0 row of one t (a
        sampler's) gives stride-0 rows back, so a time embedding that memoizes such rows still recognizes them."""
        rows = self.rows_f64 if dtype == torch.float64 else self.rows
        if t.dim() == 1 and t.shape[0] > 1 and t.stride(0) == 0:
            picked = rows[:, t[:1]].expand(3, t.shape[0])
        else:
            picked = rows[:, t]
        if picked.dtype != dtype:
            picked = picked.to(dtype)
        return picked.unbind(0)

    def to_flow(self, x_t: torch.Tensor, t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(x_s, s, network time) for x_t [B, ...] at long t [B]."""
        s, scale, time = self.at(t, x_t.dtype)
        return x_t * _per_sample(scale, x_t), s, time
