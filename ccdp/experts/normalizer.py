"""Per-dimension min-max normalization to [-1, 1].

Experts see their conditions (and the policy its actions) in a normalized
space. A :class:`Normalizer` keeps the per-dimension ``low`` and ``high`` of the
data it was fitted on as buffers, so they travel in the expert's
``state_dict`` and checkpoint.
"""

from __future__ import annotations

import torch
from torch import nn

from ccdp.errors import DataError

#: A dimension whose range is below this is "constant": it is centred on its
#: value with half-width 1, so that it maps to 0 and round-trips exactly.
MIN_RANGE = 1e-6


class Normalizer(nn.Module):
    """Maps each of ``dim`` dimensions from ``[low, high]`` to ``[-1, 1]``.

    Until :meth:`fit` is called, ``low = -1`` and ``high = 1``: the identity.
    """

    low: torch.Tensor
    high: torch.Tensor

    def __init__(self, dim: int):
        super().__init__()
        if int(dim) <= 0:
            raise ValueError(f"Normalizer dim must be positive, got {dim}")
        self.dim = int(dim)
        self.register_buffer("low", -torch.ones(self.dim))
        self.register_buffer("high", torch.ones(self.dim))

    @torch.no_grad()
    def fit(self, data: torch.Tensor) -> "Normalizer":
        """Sets ``low``/``high`` to the per-dimension min/max of ``data[..., dim]``.

        Reduces over every leading dimension. Constant dimensions get the range
        ``[value - 1, value + 1]`` (see :data:`MIN_RANGE`).
        """
        data = torch.as_tensor(data)
        if data.ndim == 0 or data.shape[-1] != self.dim:
            raise DataError(
                f"cannot fit a normalizer of dim {self.dim} on data of shape {tuple(data.shape)}"
            )
        flat = data.detach().reshape(-1, self.dim).to(self.low.dtype)
        if flat.shape[0] == 0:
            raise DataError("cannot fit a normalizer on empty data")
        if not torch.isfinite(flat).all():
            raise DataError("cannot fit a normalizer on data with NaN or infinite values")
        low = flat.min(dim=0).values
        high = flat.max(dim=0).values
        constant = (high - low) < MIN_RANGE
        centre = (high + low) / 2
        low = torch.where(constant, centre - 1, low)
        high = torch.where(constant, centre + 1, high)
        self.low.copy_(low.to(self.low.device))
        self.high.copy_(high.to(self.high.device))
        return self

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        """``2 (x - low) / (high - low) - 1``, per last dimension."""
        return 2 * (x - self.low) / (self.high - self.low) - 1

    def unnormalize(self, x: torch.Tensor) -> torch.Tensor:
        """Inverse of :meth:`normalize`."""
        return (x + 1) / 2 * (self.high - self.low) + self.low

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.normalize(x)

    def extra_repr(self) -> str:
        return f"dim={self.dim}"
