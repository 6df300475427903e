r"""DPM-Solver++(2M) (Lu et al. 2022, Algorithm 2): a second-order multistep solver of the probability-flow ODE
in data (x̂0) form, for ε experts, over a few of the T training timesteps.

With α_t = sqrt(ᾱ_t), σ_t = sqrt(1 − ᾱ_t), λ_t = log(α_t / σ_t) and h = λ_prev − λ_t, one step is

    x_prev = (σ_prev / σ_t) x_t + α_prev (1 − e^{−h}) D,
    D = x̂0_t                                         (first order: DDIM with η = 0),
    D = (1 + 1 / (2r)) x̂0_t − 1 / (2r) x̂0_last,    r = h_last / h   (second order),

where x̂0_last is the guarded x̂0 of the step before and h_last its h. The first step has no x̂0_last, so it is
first order; so is the last (t_prev < 0: σ_prev = 0, h = ∞), which returns x̂0, as diffusers does with
``final_sigmas_type="zero"``. e^{−h} is computed as (σ_prev α_t) / (α_prev σ_t), which stays finite there.

With ``sde`` the solver is the stochastic SDE-DPM-Solver++(2M) (diffusers' ``sde-dpmsolver++``, midpoint):

    x_prev = (σ_prev / σ_t) e^{−h} x_t + α_prev (1 − e^{−2h}) D + σ_prev sqrt(1 − e^{−2h}) z,

whose first-order step is DDPM's posterior draw (DDIM with η = 1). On a composition of experts the two do not
sample the same distribution: the weighted sum of ε is not the ε of any density, so the probability-flow ODE
and the reverse SDE part ways (``benchmarks/studies/few_step.py``: on the exact-score composition the ODE
solvers settle 0.045 below 100-step DDPM's remaining-mode share at every step count, the stochastic ones
within 0.015 from 8 steps on).

The one piece of state is x̂0_last, kept by :meth:`DPMSolverSampler.update` between two calls. Every sample's
first step has weight 0 on it, so a new sample (of any batch size) never reads a stale one. The solver is
deterministic: SMC is refused, as for DDIM with η = 0; Langevin moves keep working (they move x_t; x̂0_last is
the last step's prediction either way); with ``sde`` it is stochastic and SMC runs too. Checked against diffusers' ``DPMSolverMultistepScheduler`` in
``tests/test_dpm_solver.py``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch

from ccdp.diffusion.ddim import evenly_spaced, timestep_before
from ccdp.diffusion.sampler_base import Sampler
from ccdp.diffusion.schedule import NoiseSchedule

if TYPE_CHECKING:
    from ccdp.diffusion.correctors import Corrector


class DPMSolverSampler(Sampler):
    """DPM-Solver++(2M) over ``steps`` timesteps ``linspace(T-1, 0, steps).round()``, as DDIM's (module docstring).

    ``order`` 1 is DDIM with η = 0 (η = 1 with ``sde``); 2 (default) is the multistep second-order solver.
    ``steps`` must be at least the order. ``sde``: the stochastic variant (module docstring).
    """

    order_range = (1, 2)

    def __init__(self, schedule: NoiseSchedule, steps: int = 10, order: int = 2, sde: bool = False, clip_x0: float | None = 1.0, corrector: "Corrector | None" = None):
        super().__init__(schedule, clip_x0)
        if order not in self.order_range:
            raise ValueError(f"order must be 1 or 2, got {order}")
        if not order <= steps <= schedule.num_steps:
            raise ValueError(f"steps must lie in [{order}, {schedule.num_steps}] (the solver's order, the "
                             f"schedule's T), got {steps}")
        self.steps, self.order, self.sde = int(steps), int(order), bool(sde)
        self._last_x0: torch.Tensor | None = None
        self.set_corrector(corrector)

    def stochastic(self) -> bool:
        return self.sde

    def timesteps(self) -> torch.Tensor:
        return evenly_spaced(self.schedule, self.steps)

    def coefficients_key(self) -> tuple:
        return (self.order, self.sde)

    def _lambda(self, t: torch.Tensor) -> torch.Tensor:
        abar = self.schedule.alpha_bar(t)
        return 0.5 * (abar.log() - (1 - abar).log())

    def coefficients(self, t, t_prev):
        t, t_prev = torch.as_tensor(t), torch.as_tensor(t_prev)
        abar, abar_prev = self.schedule.alpha_bar(t), self.schedule.alpha_bar(t_prev)
        alpha, sigma = abar.sqrt(), (1 - abar).sqrt()
        alpha_prev, sigma_prev = abar_prev.sqrt(), (1 - abar_prev).sqrt()
        exp_minus_h = (sigma_prev * alpha) / (alpha_prev * sigma)
        if self.sde:
            coefficient_x_t = sigma_prev / sigma * exp_minus_h
            coefficient_x0 = alpha_prev * (1 - exp_minus_h**2)
            noise = sigma_prev * (1 - exp_minus_h**2).clamp(min=0).sqrt()
        else:
            coefficient_x_t, coefficient_x0, noise = sigma_prev / sigma, alpha_prev * (1 - exp_minus_h), None
        before = timestep_before(self.timesteps(), t)
        second = (before > -2) & (t_prev.to(before.device) >= 0) & (self.order == 2)
        last_w = torch.zeros_like(abar)
        if bool(second.any()):
            h = self._lambda(t_prev.clamp(min=0)) - self._lambda(t)
            h_last = self._lambda(t) - self._lambda(before.clamp(min=0))
            last_w = torch.where(second, -1.0 / (2.0 * (h_last / h)), last_w)
        out = {"x_t": coefficient_x_t, "x0_now": coefficient_x0 * (1 - last_w), "x0_last": coefficient_x0 * last_w}
        return out if noise is None else {**out, "sigma": noise}

    update_reads_eps = False

    def update(self, x_t, x0, eps, c, noise):
        out = c["x_t"] * x_t + c["x0_now"] * x0
        last, self._last_x0 = self._last_x0, x0
        weight = c["x0_last"]
        first_order = (isinstance(weight, float) and weight == 0.0) or (
            isinstance(weight, torch.Tensor) and not bool((weight != 0).any()))
        if not first_order:
            if last is None or last.shape != x0.shape:
                raise RuntimeError("DPM-Solver++(2M) step without the previous step's x̂0 (steps must run in order)")
            out = out + weight * last
        return self.with_noise(out, c["sigma"], noise) if self.sde else out

    def extra_repr(self) -> str:
        return (f"steps={self.steps}, order={self.order}, sde={self.sde}, clip_x0={self.clip_x0}, corrector={self.corrector!r}")
