"""A key-feature encoder learned from the demonstrations alone (``failures.feature: learned``).

The hand-given key features (``final_state``, ``primitive``) need task code: a state the env reports, a
primitive classifier. The learned one needs none. It maps an action chunk a [L, d_a] (env units) to
z = E(a) ∈ R^k, and is trained on the demonstrations' chunks as the encoder of an autoencoder whose decoder
also sees the observation x the chunk was chosen at:

    min_E,D  E_(a, x) ‖ D(E(a) + σ ξ, x) − a ‖²  + λ ‖E(a)‖²,   ξ ~ N(0, I).

What x already explains (where the robot and the objects are) the decoder reads from x, so the k numbers of z
are left for what x does not explain: the demonstrator's choice among its modes (which basket, which
mechanism, which primitive). The noise σ keeps that code coarse and λ keeps its scale fixed. The encoder
reads the chunk alone, so z is computable wherever a chunk is: the failure memory (the policy writes z of its
chunk), the recovery synthesis and the candidates' rejection.

Units (δ_z). The learned space has no natural range, so its normalizer is set from the data: it centres z and
scales it isotropically so that a squared distance of 1 is the boundary between the demonstrations' near and
far pairs: Otsu's threshold on the log squared distances between the demonstrations' codes (the split of
their histogram with the largest between-class variance). ``delta_z: 1.0`` means that boundary.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from ccdp.errors import DataError
from ccdp.experts.normalizer import Normalizer

LEARNED = "learned"  # the key feature's name in recipes (failures.feature)
#: ``failures.encoder``'s keys and their defaults.
ENCODER_DEFAULTS = {"dim": 2, "hidden": 128, "steps": 2000, "batch_size": 256, "lr": 1e-3, "noise": 0.1,
                    "code_penalty": 1e-3}


def _mlp(inputs: int, outputs: int, hidden: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(inputs, hidden), nn.SiLU(), nn.Linear(hidden, hidden), nn.SiLU(),
                         nn.Linear(hidden, outputs))


class KeyEncoder(nn.Module):
    """z = E(a): an action chunk [..., L, d_a] (env units) -> its learned key feature [..., dim].

    ``chunk_normalizer`` maps the flat chunk to [-1, 1] (the action bounds, once per waypoint); it travels in
    the state dict with the weights.
    """

    def __init__(self, chunk_dim: int, dim: int = ENCODER_DEFAULTS["dim"], hidden: int = ENCODER_DEFAULTS["hidden"]):
        super().__init__()
        self.chunk_dim, self.dim = int(chunk_dim), int(dim)
        self.chunk_normalizer = Normalizer(self.chunk_dim)
        self.net = _mlp(self.chunk_dim, self.dim, int(hidden))

    def forward(self, chunks: torch.Tensor) -> torch.Tensor:
        flat = chunks.reshape(*chunks.shape[:-2], -1).to(self.chunk_normalizer.low.dtype)
        if flat.shape[-1] != self.chunk_dim:
            raise DataError(f"the key encoder reads chunks of {self.chunk_dim} values, got {tuple(chunks.shape)}")
        return self.net(self.chunk_normalizer.normalize(flat))

    @classmethod
    def fit(cls, chunks: torch.Tensor, observations: torch.Tensor, chunk_normalizer: Normalizer,
            observation_normalizer: Normalizer, spec: dict | None = None, seed: int = 0) -> "KeyEncoder":
        """Train the encoder on the demonstrations' chunks [M, L, d_a] and observations [M, d_x] (env units)."""
        spec = {**ENCODER_DEFAULTS, **(spec or {})}
        generator = torch.Generator().manual_seed(int(seed))
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(seed))
            encoder = cls(chunk_normalizer.dim, spec["dim"], spec["hidden"])
            decoder = _mlp(int(spec["dim"]) + observation_normalizer.dim, chunk_normalizer.dim, int(spec["hidden"]))
        encoder.chunk_normalizer.load_state_dict(chunk_normalizer.state_dict())
        a = encoder.chunk_normalizer.normalize(chunks.reshape(chunks.shape[0], -1).float())
        x = observation_normalizer.normalize(observations.float())
        optimizer = torch.optim.Adam([*encoder.net.parameters(), *decoder.parameters()], lr=float(spec["lr"]))
        batch = min(int(spec["batch_size"]), a.shape[0])
        for _ in range(int(spec["steps"])):
            rows = torch.randint(a.shape[0], (batch,), generator=generator)
            z = encoder.net(a[rows])
            noisy = z + float(spec["noise"]) * torch.randn(z.shape, generator=generator)
            loss = (decoder(torch.cat([noisy, x[rows]], -1)) - a[rows]).square().mean()
            loss = loss + float(spec["code_penalty"]) * z.square().mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        encoder.eval().requires_grad_(False)
        return encoder


def boundary(z: torch.Tensor, max_points: int = 2000, seed: int = 0) -> float:
    """The squared distance that splits the pairwise squared distances of ``z`` [M, d] into near and far pairs:
    Otsu's threshold on their logarithm (the cut with the largest between-class variance)."""
    if z.shape[0] > max_points:
        z = z[torch.randperm(z.shape[0], generator=torch.Generator().manual_seed(seed))[:max_points]]
    d = (z.unsqueeze(0) - z.unsqueeze(1)).square().sum(-1)
    d = d[~torch.eye(z.shape[0], dtype=torch.bool)]
    d = d[d > 0]
    if d.numel() < 2:
        raise DataError("the learned key feature puts every demonstration at one point: no distance to scale by")
    v = torch.sort(d.double().log()).values
    n = v.numel()
    prefix = torch.cumsum(v, 0)[:-1]
    count = torch.arange(1, n, dtype=v.dtype)
    mean_low, mean_high = prefix / count, (v.sum() - prefix) / (n - count)
    spread = count * (n - count) * (mean_low - mean_high).square()
    cut = int(spread.argmax())
    return float(math.exp(float((v[cut] + v[cut + 1]) / 2)))


def scaled_normalizer(z: torch.Tensor) -> Normalizer:
    """The normalizer of learned codes ``z`` [M, d]: centred on their mean and scaled by one factor for every
    dimension, so that the data's near / far boundary (:func:`boundary`) is a squared distance of 1."""
    z = z.detach().double()
    centre, scale = z.mean(0), math.sqrt(boundary(z))
    norm = Normalizer(z.shape[-1])
    with torch.no_grad():
        norm.low.copy_((centre - scale).float())
        norm.high.copy_((centre + scale).float())
    return norm
