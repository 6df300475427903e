"""DP*'s regions: labels for the demonstrations and the selector that picks one at test time.

DP* (the paper's enhanced baseline) partitions the solution space into
regions, conditions one expert on the region, and after a failure picks a
region that has not failed yet. Regions come either from the demonstrator's
mode labels (``regions: labels``) or from a grid over the first waypoint of
the action chunk (``regions: grid``, ``bins: [nx, ny, ...]``, one count per
action dimension). Only DP* uses labels.
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from torch import nn

from ccdp import keys


def num_regions(selector: dict, num_modes: int) -> int:
    if selector["regions"] == "labels":
        return num_modes
    return math.prod(selector["bins"])


def region_index(actions: torch.Tensor, bins: list[int], low, high) -> torch.Tensor:
    """Grid cell of the first waypoint of each chunk ``actions`` [M, L, d_a] -> [M] (row-major)."""
    first = actions[:, 0, : len(bins)]
    low = torch.as_tensor(low[: len(bins)], dtype=first.dtype, device=first.device)
    high = torch.as_tensor(high[: len(bins)], dtype=first.dtype, device=first.device)
    counts = torch.as_tensor(bins, device=first.device)
    cell = ((first - low) / (high - low) * counts).floor().long()
    cell = torch.minimum(cell.clamp(min=0), counts - 1)
    index = torch.zeros(first.shape[0], dtype=torch.long, device=first.device)
    for d in range(len(bins)):
        index = index * bins[d] + cell[:, d]
    return index


def region_labels(data, selector: dict, num_modes: int, low, high) -> torch.Tensor:
    """One-hot region of every demonstration row [M, R]."""
    R = num_regions(selector, num_modes)
    if selector["regions"] == "labels":
        index = data[keys.MODE].long()
    else:
        index = region_index(data[keys.ACTION_CHUNK], selector["bins"], low, high)
    return nn.functional.one_hot(index, R).float()


class RegionSelector(nn.Module):
    """DP*'s positive forcing: pick a region that has not failed yet, write it as a one-hot ``region``.

    The failure memory of a DP* run records the region one-hot of every failed
    attempt (key feature ``region``), so the regions still open are those
    that no recorded failure names. ``mode='uniform'`` picks among them
    uniformly (the paper: "region selection is performed randomly");
    ``mode='frequency'`` weighs them by their share in the demonstrations
    (rejection sampling from the demonstrated region distribution). When every
    region has failed, the selector starts over from all of them.
    """

    def __init__(self, num_regions: int, frequencies: torch.Tensor | None = None, mode: str = "uniform"):
        super().__init__()
        weights = torch.ones(num_regions) if mode == "uniform" or frequencies is None else frequencies.float()
        self.register_buffer("weights", weights / weights.sum())
        self.num_regions = num_regions
        self.mode = mode

    def forward(self, td: TensorDictBase, generator=None) -> torch.Tensor:
        """One-hot regions [B, R]; ``generator``: one for the batch, or a sequence of one per row."""
        B = td.batch_size[0]
        failed = torch.zeros(B, self.num_regions, dtype=torch.bool, device=self.weights.device)
        features = td.get(keys.FAILURE_FEATURES, None)
        if features is not None:
            mask = td[keys.FAILURE_MASK]
            failed = ((features > 0.5) & mask.unsqueeze(-1)).any(dim=1)
        weights = self.weights.expand(B, -1) * ~failed
        exhausted = weights.sum(dim=1) <= 0
        weights = torch.where(exhausted.unsqueeze(-1), self.weights.expand(B, -1), weights)
        if generator is None or isinstance(generator, torch.Generator):
            region = torch.multinomial(weights, 1, generator=generator).squeeze(-1)
        else:
            region = torch.cat([torch.multinomial(w, 1, generator=g) for w, g in zip(weights, generator)])
        return nn.functional.one_hot(region, self.num_regions).float()
