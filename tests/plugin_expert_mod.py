"""A recipe plugin for the tests: registers the expert type ``linear_test``.

A recipe that lists ``plugins: [plugin_expert_mod]`` can use ``type: linear_test``;
without the plugin the type is unknown. ``BUILDS`` counts the calls of its factory.
"""

import torch
from torch import nn

from ccdp.experts import Expert, register_expert

BUILDS = 0


class LinearDenoiser(nn.Module):
    """ε(a^k, k, c) = W [a^k, k / T, c] + b: the smallest denoiser there is."""

    def __init__(self, action_shape: tuple[int, int], condition_dims: list[int], num_steps: int = 100):
        super().__init__()
        self.action_shape = tuple(action_shape)
        self.num_steps = num_steps
        width = self.action_shape[0] * self.action_shape[1]
        self.linear = nn.Linear(width + 1 + sum(condition_dims), width)

    def forward(self, noisy_action: torch.Tensor, t: torch.Tensor, *conditions: torch.Tensor) -> torch.Tensor:
        batch = noisy_action.shape[0]
        time = (t.to(noisy_action.dtype) / self.num_steps).reshape(batch, 1)
        inputs = torch.cat([noisy_action.reshape(batch, -1), time, *conditions], dim=-1)
        return self.linear(inputs).reshape(noisy_action.shape)


@register_expert("linear_test")
def build_linear_test(spec: dict, action_shape: tuple, condition_shapes: dict) -> Expert:
    global BUILDS
    BUILDS += 1
    conditions = list(spec.get("conditions", []))
    dims = [int(torch.Size(condition_shapes[c]).numel()) for c in conditions]
    return Expert(LinearDenoiser(action_shape, dims), conditions, condition_shapes=condition_shapes,
                  action_shape=action_shape)
