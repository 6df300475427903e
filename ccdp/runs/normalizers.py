"""The run-wide normalizers: actions by the env's bounds, observations and key features by the demonstrations'
range; the units every expert and δ_z agree on."""

from __future__ import annotations

from pathlib import Path

import torch
from tensordict import TensorDict

from ccdp import keys
from ccdp.config.schema import Recipe
from ccdp.errors import CheckpointError
from ccdp.experts import Normalizer
from ccdp.tasks import task_info
from ccdp.tasks.key_features import feature_normalizer
from ccdp.util.files import CHECKPOINT_FORMAT, atomic_save, safe_load
from ccdp.util.records import tensor_crc


class Normalizers(torch.nn.Module):
    """The run-wide normalizers (the units every expert and δ_z agree on)."""

    def __init__(self, action: Normalizer, observation: Normalizer, key_feature: Normalizer):
        super().__init__()
        self.action, self.observation, self.key_feature = action, observation, key_feature

    @classmethod
    def fit(cls, demos: TensorDict, feature: str, action_bounds, task: str | None = None) -> "Normalizers":
        """Actions are normalized by the env's action bounds (a physical range, so that x0 clipping at ±1
        keeps samples inside the workspace); observations and key features by the demonstrations' range."""
        low, high = (torch.as_tensor(b, dtype=torch.float32) for b in action_bounds)
        action = Normalizer(low.shape[-1]).fit(torch.stack([low, high]))
        return cls(action, Normalizer(demos[keys.OBSERVATION].shape[-1]).fit(demos[keys.OBSERVATION]),
                   feature_normalizer(feature, demos, action, task))

    @classmethod
    def empty(cls, action_dim: int, obs_dim: int, feature_dim: int) -> "Normalizers":
        return cls(Normalizer(action_dim), Normalizer(obs_dim), Normalizer(feature_dim))


def demos_fingerprint(demos: TensorDict) -> int:
    """crc32 of the demonstrations' actions and conditions: a resumed run trains on the same data."""
    return tensor_crc(*(demos[k] for k in (keys.ACTION_CHUNK, keys.OBSERVATION, keys.HISTORY) if k in demos.keys()))


def save_normalizers(run: Path, normalizers: Normalizers, demos_crc: int | None = None) -> None:
    atomic_save({"format": CHECKPOINT_FORMAT, "state_dict": normalizers.state_dict(), "demos": demos_crc},
                run / "normalizers.pt")


def normalized_feature(recipe: Recipe) -> str:
    """The key feature whose normalizer a run stores: DP*'s region memory is measured in action space."""
    feature = recipe.failures["feature"]
    return feature if feature != "region" else "action"


def load_normalizers(run: Path, recipe: Recipe, state: dict | None = None) -> Normalizers:
    info = task_info(recipe.task)
    dims = info.key_feature_dims(recipe.horizon.predict)
    feature_dim = dims[normalized_feature(recipe)]
    normalizers = Normalizers.empty(info.action_dim, info.cls.obs_dim, feature_dim)
    state = safe_load(run / "normalizers.pt") if state is None else state
    try:
        normalizers.load_state_dict(state["state_dict"])
    except (RuntimeError, KeyError) as err:
        raise CheckpointError(f"{run / 'normalizers.pt'}: does not match the recipe ({err})") from None
    return normalizers
