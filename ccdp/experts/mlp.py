"""MLP denoiser (the paper's experts: hidden [256, 256, 256] or [256, 512, 1024]).

The action chunk a^k [B, L, D] is flattened to L·D values. The diffusion step k
goes through a sinusoidal embedding and a small MLP. The conditions are either
concatenated to the input (``conditioning: concat``, the default) or modulate
every hidden layer through FiLM (``conditioning: film``).

``offset_from: failure`` (for a recovery expert whose key feature is the action chunk
itself) also feeds the net the offset a^k − z between the noisy chunk and that
condition, both in the action-normalized space (z is mapped there from its own normalizer's
space, see :meth:`MLPDenoiser.set_offset_space`; a zero offset means a^k equals z), so that "stay away from z" is a function of one vector (a hole is a
radial function of the offset) rather than of two the net must learn to subtract.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn

from ccdp.experts.base import (
    Expert,
    check_spec_keys,
    net_condition_dims,
    spec_bool,
    spec_choice,
    spec_conditions,
    spec_int,
    spec_int_list,
    spec_key_feature,
    spec_nullable,
)
from ccdp.errors import RecipeError
from ccdp.experts.registry import register_expert
from ccdp.experts.embeddings import ACTIVATIONS, FiLM, TimeEmbedding
from ccdp.experts.key_encoder import LEARNED

CONDITIONING = ("concat", "film")


def set_offset_map(net: nn.Module, condition_normalizer, action_normalizer) -> None:
    """Fill ``net.offset_scale`` / ``net.offset_shift`` so that z_a = scale · z + shift maps a key feature z from
    its condition normalizer's [-1, 1] to the action normalizer's (repeated per waypoint of ``net.action_shape``)."""
    L = net.action_shape[0]
    lf, hf = condition_normalizer.low, condition_normalizer.high
    la, ha = action_normalizer.low.repeat(L), action_normalizer.high.repeat(L)
    with torch.no_grad():  # z = (c + 1)/2 (hf − lf) + lf;  z_a = 2 (z − la)/(ha − la) − 1
        scale = (hf - lf) / (ha - la)
        net.offset_scale.copy_(scale)
        net.offset_shift.copy_(scale + 2 * (lf - la) / (ha - la) - 1)


class MLPDenoiser(nn.Module):
    """ε_θ(a^k, k, c) with fully connected layers.

    Args:
        action_shape: ``(L, D)``.
        condition_dims: width of each condition input, in order.
        hidden: hidden layer sizes.
        time_embed: width of the time embedding.
        conditioning: ``concat`` (conditions and time embedding joined to the input) or
            ``film`` (they modulate every hidden layer).
        activation: ``mish`` or ``silu``, in the hidden layers and the time embedding (SiLU is one fused op on the
            CPU, Mish three: a 256-wide layer's forward and backward costs 5× less in it).
        zero_init: start the output layer at zero (ε = 0 before training).
        offset_from: index of a condition of width L·D (its first L·D values when nullable): the
            offset ``noisy_action − condition`` joins the context.
    """

    def __init__(
        self,
        action_shape: Sequence[int],
        condition_dims: Sequence[int] = (),
        hidden: Sequence[int] = (256, 256, 256),
        time_embed: int = 64,
        conditioning: str = "concat",
        activation: str = "mish",
        zero_init: bool = False,
        offset_from: int | None = None,
    ):
        super().__init__()
        if conditioning not in CONDITIONING:
            raise ValueError(f"conditioning must be one of {CONDITIONING}, got {conditioning!r}")
        self.action_shape = tuple(action_shape)
        self.conditioning = conditioning
        action_dim = self.action_shape[0] * self.action_shape[1]
        self.offset_from = offset_from
        # z as the net receives it (normalized by the expert's condition normalizer) -> the noisy action's
        # space (normalized by the action normalizer): z_a = offset_scale * z + offset_shift, set by
        # ExpertCore.sync_offset_space once both normalizers are fitted (identity until then)
        self.register_buffer("offset_scale", torch.ones(action_dim if offset_from is not None else 0))
        self.register_buffer("offset_shift", torch.zeros(action_dim if offset_from is not None else 0))
        context_dim = time_embed + sum(condition_dims) + (action_dim if offset_from is not None else 0)
        self.time_embedding = TimeEmbedding(time_embed, activation=activation)
        first = action_dim + (context_dim if conditioning == "concat" else 0)
        widths = [first, *hidden]
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(widths[:-1], widths[1:]))
        self.films = nn.ModuleList(FiLM(context_dim, h) for h in hidden) if conditioning == "film" else None
        self.activation = ACTIVATIONS[activation]()
        self.out = nn.Linear(widths[-1], action_dim)
        if zero_init:
            nn.init.zeros_(self.out.weight)
            nn.init.zeros_(self.out.bias)

    def offset(self, flat_action: torch.Tensor, condition: torch.Tensor) -> torch.Tensor:
        """a^k − z [B, L·D], both in the action-normalized space (``condition``: as the net receives it)."""
        width = flat_action.shape[1]
        return flat_action - (condition[:, :width] * self.offset_scale + self.offset_shift)

    def set_offset_space(self, condition_normalizer, action_normalizer) -> None:
        """Map z from its condition normalizer's [-1, 1] to the action normalizer's (repeated per waypoint)."""
        if self.offset_from is None:
            return
        set_offset_map(self, condition_normalizer, action_normalizer)

    def forward(self, noisy_action: torch.Tensor, t: torch.Tensor, *conditions: torch.Tensor) -> torch.Tensor:
        batch = noisy_action.shape[0]
        h = noisy_action.reshape(batch, -1)
        offsets = [] if self.offset_from is None else [self.offset(h, conditions[self.offset_from])]
        if self.films is None:  # one cat: [a^k, time embedding, conditions, offsets] (the same values as two)
            # the submodules' own forwards, without a module call each (about 3 µs apiece at batch 1)
            h = torch.cat([h, self.time_embedding.forward(t), *conditions, *offsets], dim=-1)
            activation = self.activation.forward
            for layer in self.layers:
                h = activation(layer.forward(h))
        else:
            context = torch.cat([self.time_embedding(t), *conditions, *offsets], dim=-1)
            for layer, film in zip(self.layers, self.films):
                h = self.activation(film(layer(h), context))
        return self.out(h).reshape(noisy_action.shape)


@register_expert("mlp")
def build_mlp(spec: dict, action_shape: tuple, condition_shapes: dict) -> Expert:
    """Recipe keys: ``hidden`` ([256, 256, 256]), ``time_embed`` (64), ``conditioning``
    (concat | film), ``activation`` (mish | silu), ``zero_init`` (false), ``offset_from`` (none)."""
    check_spec_keys(spec, ("hidden", "time_embed", "conditioning", "activation", "zero_init", "offset_from"),
                    kind="expert type 'mlp'")
    conditions = spec_conditions(spec, condition_shapes)
    offset_from = spec.get("offset_from")
    if offset_from is not None:
        width = action_shape[0] * action_shape[1]
        if offset_from not in conditions:
            raise RecipeError(f"names {offset_from!r}, not one of the expert's conditions {conditions}",
                              key="offset_from")
        if math.prod(condition_shapes.get(offset_from, ())) != width:
            raise RecipeError(f"condition {offset_from!r} must have L·D = {width} values (the action chunk's) "
                              f"to be subtracted from it", key="offset_from")
        if spec_key_feature(spec) == LEARNED:
            raise RecipeError("subtracts z from the chunk in the action space, and a learned key feature is a code, "
                              "not an action (a set_mlp recovery expert's offset: code compares them in the code's "
                              "space)", key="offset_from")
        offset_from = conditions.index(offset_from)
    nullable = spec_nullable(spec)
    zero_init = spec_bool(spec, "zero_init", False)
    net = MLPDenoiser(
        action_shape,
        net_condition_dims(conditions, condition_shapes, nullable),
        hidden=spec_int_list(spec, "hidden", (256, 256, 256)),
        time_embed=spec_int(spec, "time_embed", 64),
        conditioning=spec_choice(spec, "conditioning", "concat", CONDITIONING),
        activation=spec_choice(spec, "activation", "mish", ACTIVATIONS),
        zero_init=zero_init,
        offset_from=offset_from,
    )
    return Expert(
        net, conditions, condition_shapes=condition_shapes, nullable=nullable, action_shape=action_shape
    )
