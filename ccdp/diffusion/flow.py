r"""Euler and Heun on the straight path's ODE, dx_s/ds = v(x_s, s), for any graph of ε or velocity experts.

The sampler works in the schedule's coordinates like every :class:`~ccdp.diffusion.sampler_base.Sampler`
(x_t, long t). At each visited timestep it takes the composed ε, forms the guarded x̂0 (clip, non-finite guard),
and moves on the path of :mod:`ccdp.diffusion.parameterization`: x_s = x_t / (α_t + σ_t), s = s(t),
v = ε − x̂0, and x_t' = (α_t' + σ_t') x_s'. The timesteps are DDIM's, ``linspace(T-1, 0, steps).round()``, with
the last step landing on the clean sample (s = 0).

* **Euler**: x_s' = x_s + (s' − s) v. With x_s = (1 − s) x̂0 + s ε this is (1 − s') x̂0 + s' ε, i.e.
  x_t' = α_t' x̂0 + σ_t' ε: Euler on the straight path at matched signal-to-noise ratio *is* DDIM with η = 0
  (``tests/test_parameterization.py`` checks it to float rounding). One ε evaluation per step.
* **Heun** (second order; Karras et al. 2022, Algorithm 1): an Euler predictor to s', one more evaluation there,
  and the corrector x_s' = x_s + (s' − s)(v + v') / 2. The last step (to s = 0) is Euler, as in EDM, so
  ``steps`` steps cost 2·steps − 1 evaluations. Its visited timesteps list each interior timestep twice (the
  predictor's landing and the corrector's start); :meth:`HeunSampler.timesteps` returns that list, so the
  generic loop, its coefficient table and its evaluation count run unchanged.

Both are deterministic: SMC is refused (as for DDIM with η = 0). A Langevin corrector moves x_t after each
evaluation as for any sampler; after a Heun predictor that only moves the point the corrector evaluates at,
since the corrector restarts from the predictor's x_s. Flow samplers need no conversion from the graph: every
expert answers ε (a velocity expert through the map), and v is formed here from the composed ε.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch

from ccdp.diffusion.ddim import evenly_spaced, timestep_before
from ccdp.diffusion.parameterization import flow_scale, flow_time
from ccdp.diffusion.sampler_base import Sampler
from ccdp.diffusion.schedule import NoiseSchedule

if TYPE_CHECKING:
    from ccdp.diffusion.correctors import Corrector


class FlowSampler(Sampler):
    """Euler (``order`` 1) or Heun (``order`` 2) over ``steps`` timesteps of the schedule (module docstring)."""

    order = 1

    def __init__(self, schedule: NoiseSchedule, steps: int = 10, clip_x0: float | None = 1.0,
                 corrector: "Corrector | None" = None):
        super().__init__(schedule, clip_x0)
        if not self.order <= steps <= schedule.num_steps:
            raise ValueError(f"steps must lie in [{self.order}, {schedule.num_steps}] (the solver's order, the "
                             f"schedule's T), got {steps}")
        self.steps = int(steps)
        self._start: tuple[torch.Tensor, torch.Tensor] | None = None  # Heun: the predictor's (x_s, v)
        self.set_corrector(corrector)

    def stochastic(self) -> bool:
        return False

    def grid(self) -> torch.Tensor:
        """The distinct timesteps, descending (DDIM's)."""
        return evenly_spaced(self.schedule, self.steps)

    def timesteps(self) -> torch.Tensor:
        return self.grid()

    def coefficients_key(self) -> tuple:
        return (self.order,)

    def coefficients(self, t, t_prev):
        t, t_prev = torch.as_tensor(t), torch.as_tensor(t_prev)
        corrector = t == t_prev.to(t.device)
        abar, abar_prev = self.schedule.alpha_bar(t), self.schedule.alpha_bar(t_prev)
        s_now, s_next = flow_time(abar), flow_time(abar_prev)
        if bool(corrector.any()):  # the corrector spans the grid step that ends at t
            s_start = flow_time(self.schedule.alpha_bar(timestep_before(self.grid(), t).clamp(min=-1)))
            ds = torch.where(corrector, s_now - s_start, s_next - s_now)
        else:
            ds = s_next - s_now
        return {"scale": flow_scale(abar), "unscale": 1.0 / flow_scale(abar_prev), "ds": ds,
                "corrector": corrector.to(torch.float64)}

    def update(self, x_t, x0, eps, c, noise):
        v = eps - x0
        flag = c["corrector"]
        if isinstance(flag, torch.Tensor):
            if not bool((flag == flag.reshape(-1)[0]).all()):
                raise ValueError("a Heun step with predictor and corrector rows mixed in one batch")
            flag = float(flag.reshape(-1)[0])
        if flag == 0.0:
            x_s = x_t * c["scale"]
            self._start = (x_s, v)
            return (x_s + c["ds"] * v) * c["unscale"]
        if self._start is None or self._start[0].shape != x_t.shape:
            raise RuntimeError("a Heun corrector step without its predictor (steps must run in order)")
        x_s, v_start = self._start
        self._start = None
        return (x_s + c["ds"] * 0.5 * (v_start + v)) * c["unscale"]

    def extra_repr(self) -> str:
        return f"steps={self.steps}, clip_x0={self.clip_x0}, corrector={self.corrector!r}"


class EulerSampler(FlowSampler):
    """Euler on the straight path's ODE: DDIM with η = 0 in other coordinates (module docstring)."""

    order = 1


class HeunSampler(FlowSampler):
    """Heun on the straight path's ODE: 2·steps − 1 ε evaluations (module docstring)."""

    order = 2

    def timesteps(self) -> torch.Tensor:
        grid = self.grid()
        if grid.numel() == 1:
            return grid
        interior = grid[1:].repeat_interleave(2)  # each: the predictor's landing, then the corrector's start
        return torch.cat([grid[:1], interior])
