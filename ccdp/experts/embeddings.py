"""Building blocks shared by the denoisers: time embedding, FiLM, activations."""

from __future__ import annotations

import math

import torch
from torch import nn

from ccdp.experts.memo import TensorMemo, memo_usable

ACTIVATIONS = {"mish": nn.Mish, "silu": nn.SiLU}


def sinusoidal_frequencies(dim: int, max_period: float = 10000.0) -> torch.Tensor:
    """``ω_j = max_period^(-j / (dim/2 - 1))`` for ``j < dim // 2``."""
    half = dim // 2
    scale = math.log(max_period) / max(half - 1, 1)
    return torch.exp(-scale * torch.arange(half, dtype=torch.float32))


def sinusoidal_embedding(t: torch.Tensor, dim: int, freqs: torch.Tensor | None = None) -> torch.Tensor:
    """Transformer-style sinusoidal embedding of the diffusion step k: ``[B] -> [B, dim]``.

    ``[sin(k ω_j), cos(k ω_j)]`` (see :func:`sinusoidal_frequencies`); an odd ``dim``
    is padded with one zero.
    """
    if freqs is None:
        freqs = sinusoidal_frequencies(dim).to(t.device)
    angles = t.to(freqs.dtype)[:, None] * freqs[None, :]
    emb = torch.cat([angles.sin(), angles.cos()], dim=-1)
    if dim % 2:
        emb = torch.nn.functional.pad(emb, (0, 1))
    return emb


class TimeEmbedding(nn.Module):
    """k -> sinusoidal(k) -> Linear -> Mish (or the expert's ``activation``) -> Linear: ``[B] -> [B, dim]``
    (Chi et al.).

    Sampling looks it up: a sampler's timestep tensor holds one k for every row (a stride-0
    view, see :mod:`ccdp.diffusion.sampler_base`), so under ``torch.no_grad`` the embedding of
    (B, k) is computed once, at that batch size B (a matrix product's rounding depends on B), and
    kept while the MLP's parameters are unchanged (:class:`~ccdp.experts.memo.TensorMemo`): later
    chunks get the very same rows for one lookup instead of eight ops.
    """

    def __init__(self, dim: int, hidden_factor: int = 4, activation: str = "mish"):
        super().__init__()
        self.dim = dim
        self.register_buffer("freqs", sinusoidal_frequencies(dim), persistent=False)
        self.mlp = nn.Sequential(
            nn.Linear(dim, dim * hidden_factor), ACTIVATIONS[activation](), nn.Linear(dim * hidden_factor, dim)
        )
        self.memo = TensorMemo(size=1024)

    def compute(self, t: torch.Tensor) -> torch.Tensor:
        return self.mlp(sinusoidal_embedding(t, self.dim, self.freqs))

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        rows = t.shape[0] if t.dim() == 1 else -1
        if rows < 1 or (rows > 1 and t.stride(0) != 0) or not memo_usable(t):
            return self.compute(t)
        first, _, last = self.mlp
        depends = (self.freqs, first.weight, first.bias, last.weight, last.bias)
        first = t.item() if rows == 1 else t[0].item()  # an int, or a float for a velocity expert's time T·s
        key = (rows, t.dtype, first)
        row = self.memo.get(key, depends)
        if row is None:
            embedding = self.compute(t)
            if not torch.equal(embedding, embedding[:1].expand_as(embedding)):
                return embedding  # rows of one k that differ: never seen, but then nothing is kept
            row = embedding[:1]
            self.memo.put(key, depends, row)
            return embedding
        return row if rows == 1 else row.expand(rows, -1)


class FiLM(nn.Module):
    """Feature-wise linear modulation (Perez et al. 2018): ``x (1 + γ(c)) + β(c)``.

    ``x`` is ``[B, F]`` or ``[B, F, L]`` (features on dim 1); ``c`` is ``[B, cond_dim]``.
    The ``1 +`` keeps an untrained layer close to the identity.
    """

    def __init__(self, cond_dim: int, num_features: int):
        super().__init__()
        self.num_features = num_features
        self.proj = nn.Linear(cond_dim, 2 * num_features)

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        scale, shift = self.proj(cond).chunk(2, dim=-1)
        extra = (1,) * (x.ndim - 2)
        scale = scale.reshape(*scale.shape, *extra)
        shift = shift.reshape(*shift.shape, *extra)
        return x * (1 + scale) + shift
