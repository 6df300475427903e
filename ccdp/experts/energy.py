r"""Energy parameterization of an expert (Du et al. 2023, "Reduce, Reuse, Recycle", §4).

``parameterization: energy`` on any expert entry wraps the expert's network f_θ(a, t, c) — built by
its own factory (``mlp``, ``unet`` or a plugin) — into a scalar energy

    E_θ(a, t, c) = ½ ‖a − f_θ(a, t, c)‖²        (summed over the chunk's L·D values)

(a residual expert, ``residual: BASE``, whose ε is added to its base's, uses
E_θ = ½‖a − f_θ‖² − ½‖a‖², so that it too starts at ε = 0 with ``zero_init``)

and predicts ε as its gradient, ε_θ = ∇_a E_θ. So the score is s_θ = −ε_θ / √(1−ᾱ_t) =
−∇_a E_θ / √(1−ᾱ_t), and the unnormalized log-density the expert learned at step t is

    log p̃_t(a | c) = −E_θ(a, t, c) / √(1−ᾱ_t).

Compared with the issue's ``ε = √(1−ᾱ_t) ∇_a E``, the factor √(1−ᾱ_t) is absorbed into E (E here is
√(1−ᾱ_t) times that E), so the network needs no schedule; both describe the same family of
conservative fields. With f_θ = 0 (``zero_init``) the expert starts at ε = a, the exact ε of
pure noise.

Why: a weighted sum of *learned* ε's is the score of no density in general; a sum of energy
gradients is the gradient of Σ_i γ_i E_i, so the composed model is a product of densities
Π_i p̃_i,t^{γ_i} at every t and corrections that need densities (SMC weights, Metropolis) are
consistent with what was learned.

Cost: every ε evaluation is a forward and a backward pass of the net (also while sampling, where
the gradient w.r.t. the action is taken locally under :func:`torch.enable_grad`); training takes a
double backward (``create_graph`` while gradients are on). ``benchmarks/energy_cost.py`` measures
both against the ε-parameterized net of the same size.
"""

from __future__ import annotations

import torch
from torch import nn

class EnergyNet(nn.Module):
    """ε = ∇_a E with E = ½‖a − f(a, t, c)‖² (− ½‖a‖² if ``residual``); ``f`` is any denoiser net
    ``(a [B, L, D], t [B], *c) -> [B, L, D]``."""

    def __init__(self, net: nn.Module, residual: bool = False):
        super().__init__()
        self.inner = net
        self.residual = bool(residual)

    def __getattr__(self, name: str):  # offset_from / set_offset_space etc. of the wrapped net
        try:
            return super().__getattr__(name)
        except AttributeError:
            return getattr(super().__getattr__("inner"), name)

    def energy(self, noisy_action: torch.Tensor, t: torch.Tensor, *conditions: torch.Tensor) -> torch.Tensor:
        """E_θ(a, t, c): one value per row, ``[B]``."""
        energy = 0.5 * (noisy_action - self.inner(noisy_action, t, *conditions)).square().flatten(1).sum(-1)
        if self.residual:
            energy = energy - 0.5 * noisy_action.square().flatten(1).sum(-1)
        return energy

    def energy_and_eps(self, noisy_action: torch.Tensor, t: torch.Tensor, *conditions: torch.Tensor):
        """(E [B], ε = ∇_a E [B, L, D]). Keeps the graph (for the double backward of training) only
        where gradients are enabled by the caller; otherwise both come back detached."""
        training_graph = torch.is_grad_enabled()
        with torch.enable_grad():
            action = noisy_action if noisy_action.requires_grad else noisy_action.detach().requires_grad_(True)
            energy = self.energy(action, t, *conditions)
            (eps,) = torch.autograd.grad(energy.sum(), action, create_graph=training_graph)
        if not training_graph:
            energy, eps = energy.detach(), eps.detach()
        return energy, eps

    def forward(self, noisy_action: torch.Tensor, t: torch.Tensor, *conditions: torch.Tensor) -> torch.Tensor:
        return self.energy_and_eps(noisy_action, t, *conditions)[1]


def is_energy(net: nn.Module) -> bool:
    return isinstance(net, EnergyNet)
