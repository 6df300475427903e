r"""Velocity (flow-matching) parameterization of an expert: ``parameterization: velocity`` on any expert type.

The expert's network f_θ(x, τ, c), built by its own factory (``mlp``, ``unet``, ``set_recovery`` or a plugin),
predicts the straight path's velocity v = ε − x0 at x_s = (1 − s) x0 + s ε, given the time τ = T · s. It is
trained by conditional flow matching on that path (rectified flow: s ~ U(0, 1), loss ‖f_θ − (ε − x0)‖²;
:func:`ccdp.train.fit.fit_expert`).

To every caller above it (the composer, the samplers, the recovery synthesis, the candidates' ranking) it is an
ε expert: :class:`VelocityNet` maps the schedule's (x_t, t) to the path's (x_s, s), calls f_θ and returns
ε = x_s + (1 − s) v (:mod:`ccdp.diffusion.parameterization`, where the map is derived). So a graph may mix ε
and velocity experts, and each term reaches the composer in the one field its sum is a product of densities in.
"""

from __future__ import annotations

import torch
from torch import nn

from ccdp.diffusion.parameterization import FlowPath, eps_from_velocity
from ccdp.diffusion.schedule import NoiseSchedule


class VelocityNet(nn.Module):
    """ε(x_t, t, c) from a velocity network ``inner(x_s, τ, *c) -> v``; :meth:`velocity` calls it on the path."""

    def __init__(self, net: nn.Module, schedule: NoiseSchedule | None = None):
        super().__init__()
        self.inner = net
        self.path: FlowPath | None = None
        if schedule is not None:
            self.set_schedule(schedule)

    def __getattr__(self, name: str):  # offset_from / set_offset_space etc. of the wrapped net
        try:
            return super().__getattr__(name)
        except AttributeError:
            return getattr(super().__getattr__("inner"), name)

    def set_schedule(self, schedule: NoiseSchedule) -> None:
        """The noise schedule whose timesteps callers pass (the run's ``diffusion``)."""
        self.path = FlowPath(schedule).to(next(self.inner.parameters(), schedule.betas).device)

    @property
    def time_scale(self) -> float:
        return self._path().time_scale

    def _path(self) -> FlowPath:
        if self.path is None:
            raise RuntimeError("a velocity expert needs the run's noise schedule to map its timesteps onto the "
                               "straight path: build it with build_expert(..., schedule=...)")
        return self.path

    def velocity(self, x_s: torch.Tensor, s: torch.Tensor, *conditions: torch.Tensor) -> torch.Tensor:
        """v at x_s [B, L, D] and path time s [B] in [0, 1] (what training fits)."""
        return self.inner(x_s, s * self.time_scale, *conditions)

    def forward(self, noisy_action: torch.Tensor, t: torch.Tensor, *conditions: torch.Tensor) -> torch.Tensor:
        x_s, s, time = self._path().to_flow(noisy_action, t)
        return eps_from_velocity(x_s, self.inner(x_s, time, *conditions), s)


def is_velocity(net: nn.Module) -> bool:
    return isinstance(net, VelocityNet)
