"""The exact avoidance target: a policy that samples the demonstrations minus the holes around the failures.

:class:`OraclePolicy` draws a demonstrated action chunk uniformly and rejects it while its key feature (the
chunk, min-max normalized to [-1, 1]) lies within δ_z (squared distance) of a recorded failure: rejection
sampling from the demonstrations minus the failed regions, which is what a perfect recovery term would sample
where the key feature is the action. It is a TorchRL policy module like :class:`~ccdp.policy.policy.CCDPPolicy`
(``reseed``, ``device``), so it rolls out in the same env, failure memory and collector
(:func:`ccdp.evaluate.rollout.make_eval_env`, :func:`~ccdp.evaluate.rollout.collect_episodes`) as a reference
for a trained run: :func:`oracle_policy` builds it over a run's demonstrations, normalizers and δ_z.
"""

from __future__ import annotations

from pathlib import Path

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from ccdp import keys
from ccdp.errors import CCDPError


class OraclePolicy(TensorDictModuleBase):
    """The exact avoidance target: a demonstrated chunk drawn uniformly, rejected while within δ_z of a failure.

    Each batch element draws ``candidates`` chunks and keeps the first one whose key feature (the
    normalized chunk) is at squared distance ≥ δ_z from every recorded failure; if none is, the
    first draw is kept (counted in ``fallbacks``).
    """

    def __init__(self, chunks: torch.Tensor, feature_normalizer, delta_z: float, *, execute: int, seed: int,
                 candidates: int = 256):
        super().__init__()
        self.chunks = chunks  # [M, L, d_a] env units
        self.z = feature_normalizer.normalize(chunks.flatten(1))  # [M, d_z]
        self.feature_normalizer = feature_normalizer
        self.delta_z = float(delta_z)
        self.execute = int(execute)
        self.candidates = int(candidates)
        self.seed = int(seed)
        self.generator = torch.Generator().manual_seed(self.seed)
        self.fallbacks = 0
        self.in_keys = [keys.FAILURE_FEATURES, keys.FAILURE_MASK]
        self.out_keys = [keys.ACTION, keys.ACTION_CHUNK, keys.DIVERGED]

    @property
    def device(self) -> torch.device:
        """Where it samples (``collect_episodes`` places the collector by it)."""
        return self.chunks.device

    def reseed(self, seed: int) -> None:
        """Restart the stream (``collect_episodes`` does so before every collection, as for CCDPPolicy)."""
        self.seed = int(seed)
        self.generator.manual_seed(self.seed)

    @torch.no_grad()
    def forward(self, td: TensorDictBase) -> TensorDictBase:
        B = td.batch_size[0]
        pick = torch.randint(self.chunks.shape[0], (B, self.candidates), generator=self.generator)
        z_f = self.feature_normalizer.normalize(td.get(keys.FAILURE_FEATURES))  # [B, N, d_z]
        mask = td.get(keys.FAILURE_MASK)
        dist = torch.cdist(self.z[pick], z_f).square()  # [B, C, N]
        near = ((dist < self.delta_z) & mask.unsqueeze(1)).any(-1)  # [B, C]
        ok = ~near
        first = torch.where(ok.any(1), ok.float().argmax(1), torch.zeros(B, dtype=torch.long))
        self.fallbacks += int((~ok.any(1)).sum())
        chunk = self.chunks[pick[torch.arange(B), first]]
        td[keys.ACTION_CHUNK] = chunk
        td[keys.ACTION] = chunk[:, : self.execute].clone()
        td[keys.DIVERGED] = torch.zeros(B, 1, dtype=torch.bool)
        return td


def run_demos(run_path: str | Path) -> Path:
    """A run's demonstrations: RUN/demos, or in a ``ccdp reproduce`` tree the task's shared OUT/TASK/demos/NAME."""
    run_path = Path(run_path)
    own = run_path / "demos"
    if own.is_dir():
        return own
    folder = run_path.parent.parent / "demos"
    shared = sorted(folder.glob("*")) if folder.is_dir() else []
    if len(shared) != 1:
        raise CCDPError(f"{run_path}: no demos folder here and not one in {folder}")
    return shared[0]


def oracle_policy(run, seed: int, demos: str | Path | None = None, candidates: int = 256) -> OraclePolicy:
    """The exact avoidance target over a trained run's demonstrations (``demos``, default :func:`run_demos`),
    its key-feature normalizer and its recipe's ``failures.delta_z``; a task whose key feature is the action."""
    from ccdp.demos.dataset import load_demos

    recipe = run.recipe
    if recipe.failures["feature"] != "action":
        raise CCDPError(f"{run.path}: the exact avoidance target rejects chunks by their action; the recipe's "
                        f"failures.feature is {recipe.failures['feature']!r}")
    data, _ = load_demos(Path(demos) if demos is not None else run_demos(run.path), task=recipe.task)
    return OraclePolicy(data[keys.ACTION_CHUNK], run.normalizers.key_feature, float(recipe.failures["delta_z"]),
                        execute=recipe.horizon.execute, seed=seed, candidates=candidates)
