"""Reverse-process samplers: ancestral DDPM (Ho et al. 2020), DDIM (Song et al. 2021), DPM-Solver++(2M)
(Lu et al. 2022), and Euler / Heun on the straight path (Karras et al. 2022).

The names live in five modules, one concept each, and are gathered here:

* :mod:`ccdp.diffusion.sampler_base`: the generic loop :class:`Sampler` (guarded x̂0, flags,
  the per-schedule coefficient table, correctors' hooks), :class:`StepOutput`, :func:`draw_normal`;
* :mod:`ccdp.diffusion.ddpm`: :class:`DDPMSampler`'s coefficients and update;
* :mod:`ccdp.diffusion.ddim`: :class:`DDIMSampler`'s timesteps, coefficients and update;
* :mod:`ccdp.diffusion.dpm_solver`: :class:`DPMSolverSampler` (DPM-Solver++(2M)), the same for a multistep
  solver;
* :mod:`ccdp.diffusion.flow`: :class:`EulerSampler` and :class:`HeunSampler` on the straight path's ODE.
"""

from __future__ import annotations

from ccdp.diffusion.ddim import DDIMSampler
from ccdp.diffusion.ddpm import DDPMSampler
from ccdp.diffusion.dpm_solver import DPMSolverSampler
from ccdp.diffusion.flow import EulerSampler, HeunSampler
from ccdp.diffusion.sampler_base import Generators, Sampler, StepOutput, draw_normal

__all__ = ["Sampler", "StepOutput", "DDPMSampler", "DDIMSampler", "DPMSolverSampler", "EulerSampler", "HeunSampler", "draw_normal",
           "Generators"]
