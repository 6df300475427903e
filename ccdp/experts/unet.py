"""1-D temporal convolution UNet denoiser for action chunks (Chi et al. 2023, Diffusion Policy).

The chunk a^k [B, L, D] is a D-channel signal over the L waypoints. Residual
blocks of Conv1d + GroupNorm + Mish (or SiLU, ``activation``) are modulated by FiLM from the context
``[time embedding, conditions]``; the down path halves L at every level but the
last, the up path restores it with skip connections.

Any L works: the chunk is zero-padded on the right to a multiple of
``2^(len(down_dims) - 1)`` and the output cropped back (L = 1 included; for
single-waypoint actions the MLP is the natural choice).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn
from torch.nn import functional as F

from ccdp.errors import RecipeError
from ccdp.experts.base import (
    Expert,
    check_spec_keys,
    net_condition_dims,
    spec_choice,
    spec_conditions,
    spec_int,
    spec_int_list,
    spec_nullable,
)
from ccdp.experts.registry import register_expert
from ccdp.experts.embeddings import ACTIVATIONS, FiLM, TimeEmbedding


class ConvBlock(nn.Module):
    """Conv1d -> GroupNorm -> Mish (or SiLU), length-preserving."""

    def __init__(self, channels_in: int, channels_out: int, kernel_size: int, n_groups: int, activation: str = "mish"):
        super().__init__()
        self.block = nn.Sequential(
            nn.Conv1d(channels_in, channels_out, kernel_size, padding=kernel_size // 2),
            nn.GroupNorm(n_groups, channels_out),
            ACTIVATIONS[activation](),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.block(x)


class ResidualBlock(nn.Module):
    """Two conv blocks, FiLM between them, and a (1×1-conv) residual path."""

    def __init__(self, channels_in: int, channels_out: int, context_dim: int, kernel_size: int, n_groups: int,
                 activation: str = "mish"):
        super().__init__()
        self.first = ConvBlock(channels_in, channels_out, kernel_size, n_groups, activation)
        self.film = FiLM(context_dim, channels_out)
        self.second = ConvBlock(channels_out, channels_out, kernel_size, n_groups, activation)
        self.residual = nn.Conv1d(channels_in, channels_out, 1) if channels_in != channels_out else nn.Identity()

    def forward(self, x: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        h = self.second(self.film(self.first(x), context))
        return h + self.residual(x)


class UNetDenoiser(nn.Module):
    """ε_θ(a^k, k, c) as a conditional 1-D UNet over the chunk's L axis.

    Args:
        action_shape: ``(L, D)``.
        condition_dims: width of each condition input, in order.
        down_dims: channels per level ([64, 128]); L halves between levels.
        kernel_size: odd conv kernel size (5).
        n_groups: GroupNorm groups (8); must divide every entry of ``down_dims``.
        time_embed: width of the time embedding (64).
        activation: ``mish`` (Chi et al.) or ``silu``, in every conv block and the time embedding.
        zero_init: start the output convolution at zero (ε = 0 before training).
    """

    def __init__(
        self,
        action_shape: Sequence[int],
        condition_dims: Sequence[int] = (),
        down_dims: Sequence[int] = (64, 128),
        kernel_size: int = 5,
        n_groups: int = 8,
        time_embed: int = 64,
        activation: str = "mish",
        zero_init: bool = False,
    ):
        super().__init__()
        self.action_shape = tuple(action_shape)
        action_dim = self.action_shape[1]
        context_dim = time_embed + sum(condition_dims)
        self.length_multiple = 2 ** (len(down_dims) - 1)
        self.time_embedding = TimeEmbedding(time_embed, activation=activation)

        def block(c_in: int, c_out: int) -> ResidualBlock:
            return ResidualBlock(c_in, c_out, context_dim, kernel_size, n_groups, activation)

        widths = [action_dim, *down_dims]
        levels = list(zip(widths[:-1], widths[1:]))
        self.down = nn.ModuleList(nn.ModuleList([block(a, b), block(b, b)]) for a, b in levels)
        self.downsample = nn.ModuleList(nn.Conv1d(b, b, 3, stride=2, padding=1) for _, b in levels[:-1])
        mid = down_dims[-1]
        self.mid = nn.ModuleList([block(mid, mid), block(mid, mid)])
        # Up path, deepest level first: [x, skip] (2b channels) -> a channels, then upsample.
        self.up = nn.ModuleList(nn.ModuleList([block(2 * b, a), block(a, a)]) for a, b in reversed(levels[1:]))
        self.upsample = nn.ModuleList(nn.ConvTranspose1d(a, a, 4, stride=2, padding=1) for a, _ in reversed(levels[1:]))
        first = down_dims[0]
        self.final = nn.Sequential(ConvBlock(first, first, kernel_size, n_groups, activation),
                                   nn.Conv1d(first, action_dim, 1))
        if zero_init:  # ε = 0 before training (a residual expert starts as its frozen base)
            nn.init.zeros_(self.final[-1].weight)
            nn.init.zeros_(self.final[-1].bias)

    def forward(self, noisy_action: torch.Tensor, t: torch.Tensor, *conditions: torch.Tensor) -> torch.Tensor:
        length = noisy_action.shape[1]
        padded = -length % self.length_multiple
        x = F.pad(noisy_action.transpose(1, 2), (0, padded))  # [B, D, L']
        context = torch.cat([self.time_embedding(t), *conditions], dim=-1)
        skips = []
        for level, (first, second) in enumerate(self.down):
            x = second(first(x, context), context)
            skips.append(x)
            if level < len(self.downsample):
                x = self.downsample[level](x)
        for block in self.mid:
            x = block(x, context)
        # As in Chi et al., the up path joins the skips of every level but the first.
        for (first, second), upsample in zip(self.up, self.upsample):
            x = second(first(torch.cat([x, skips.pop()], dim=1), context), context)
            x = upsample(x)
        x = self.final(x)
        return x[..., :length].transpose(1, 2).contiguous()


def unet_options(spec: dict) -> dict:
    """The UNet's own recipe keys, checked: ``down_dims`` ([64, 128]), ``kernel_size`` (5, odd), ``n_groups``
    (8, dividing every level's channels)."""
    down_dims = spec_int_list(spec, "down_dims", (64, 128))
    kernel_size = spec_int(spec, "kernel_size", 5)
    if kernel_size % 2 == 0:
        raise RecipeError(f"kernel_size must be odd (length-preserving convolutions), got {kernel_size}", key="kernel_size")
    n_groups = spec_int(spec, "n_groups", 8)
    for i, channels in enumerate(down_dims):
        if channels % n_groups:
            raise RecipeError(
                f"n_groups {n_groups} does not divide down_dims[{i}] = {channels} (GroupNorm)", key="n_groups"
            )
    return {"down_dims": down_dims, "kernel_size": kernel_size, "n_groups": n_groups}


@register_expert("unet")
def build_unet(spec: dict, action_shape: tuple, condition_shapes: dict) -> Expert:
    """Recipe keys: ``down_dims`` ([64, 128]), ``kernel_size`` (5, odd), ``n_groups`` (8), ``time_embed`` (64),
    ``activation`` (mish | silu)."""
    check_spec_keys(spec, ("down_dims", "kernel_size", "n_groups", "time_embed", "activation"),
                    kind="expert type 'unet'")
    conditions = spec_conditions(spec, condition_shapes)
    nullable = spec_nullable(spec)
    net = UNetDenoiser(
        action_shape,
        net_condition_dims(conditions, condition_shapes, nullable),
        time_embed=spec_int(spec, "time_embed", 64),
        activation=spec_choice(spec, "activation", "mish", ACTIVATIONS),
        **unet_options(spec),
    )
    return Expert(
        net, conditions, condition_shapes=condition_shapes, nullable=nullable, action_shape=action_shape
    )
