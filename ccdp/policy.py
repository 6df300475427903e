"""CCDPPolicy: the sampler over a composed expert graph, as a TorchRL policy.

The policy reads the observation x_t, the history h_t^H and the failure memory
z_{1:N} from the env's tensordict, samples a chunk of L actions with the
recipe's sampler over the composed ε̂ (paper eq. 5), un-normalizes it, and
writes the chunk and its first p waypoints (the action the env executes).

DP is the same policy with a one-expert graph; DP* adds a
:class:`RegionSelector` that writes the region condition before sampling.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase

from ccdp import keys
from ccdp.composers import ComposedEps
from ccdp.diffusion import Sampler
from ccdp.experts import Normalizer
from ccdp.regions import RegionSelector


class CCDPPolicy(TensorDictModuleBase):
    """Sampler + composed graph + action chunking, as a TensorDictModule.

    Args:
        eps: the composed ε̂ module (:func:`ccdp.composers.compose`).
        sampler: a DDPM or DDIM sampler over the experts' noise schedule.
        action_normalizer: maps env actions to the experts' normalized space.
        predict, execute: L (predicted chunk length) and p (executed waypoints).
        action_low, action_high: the env's action bounds (the chunk is clipped to them).
        selector: DP*'s :class:`RegionSelector`, or None.
        seed: seeds the policy's own generator (sampling noise and region picks).
    """

    def __init__(self, eps: ComposedEps, sampler: Sampler, action_normalizer: Normalizer, *, predict: int,
                 execute: int, action_low, action_high, selector: RegionSelector | None = None, seed: int = 0):
        super().__init__()
        self.eps = eps
        self.sampler = sampler
        self.action_normalizer = action_normalizer
        self.predict = int(predict)
        self.execute = int(execute)
        self.selector = selector
        self.register_buffer("action_low", torch.as_tensor(action_low, dtype=torch.float32))
        self.register_buffer("action_high", torch.as_tensor(action_high, dtype=torch.float32))
        self.generator = torch.Generator().manual_seed(int(seed))
        wanted = [k for k in eps.in_keys if k not in (keys.NOISY_ACTION, keys.TIMESTEP, keys.REGION)]
        if selector is not None:
            wanted += [k for k in (keys.FAILURE_FEATURES, keys.FAILURE_MASK) if k not in wanted]
        self.in_keys = wanted
        self.out_keys = [keys.ACTION, keys.ACTION_CHUNK, keys.DIVERGED] + ([keys.REGION] if selector else [])

    @property
    def action_dim(self) -> int:
        return self.action_low.shape[-1]

    def reseed(self, seed: int) -> None:
        self.generator.manual_seed(int(seed))

    @torch.no_grad()
    def forward(self, td: TensorDictBase) -> TensorDictBase:
        batch = td.batch_size
        work = TensorDict({k: td.get(k) for k in self.in_keys if k in td.keys(include_nested=True)},
                          batch_size=batch)
        if self.selector is not None:
            region = self.selector(work, generator=self.generator)
            work[keys.REGION] = region
            td[keys.REGION] = region
        normalized = self.sampler.sample(self.eps, work, (self.predict, self.action_dim), generator=self.generator)
        diverged = self.sampler.last_nonfinite.reshape(*batch, 1)
        chunk = self.action_normalizer.unnormalize(normalized)
        chunk = torch.maximum(torch.minimum(chunk, self.action_high), self.action_low)
        td[keys.ACTION_CHUNK] = chunk
        td[keys.ACTION] = chunk[..., : self.execute, :].clone()
        td[keys.DIVERGED] = diverged
        return td
