"""The run-wide normalizers: actions by the env's bounds, observations and key features by the demonstrations'
range; the units every expert and δ_z agree on. A run whose key feature is ``learned`` keeps its key encoder
here too (``key_encoder``): it is fitted on the demonstrations with the normalizers, before any expert."""

from __future__ import annotations

from pathlib import Path

import torch
from tensordict import TensorDict

from ccdp import keys
from ccdp.config.schema import Recipe
from ccdp.errors import CheckpointError
from ccdp.experts import Normalizer
from ccdp.tasks import task_info
from ccdp.config.seeds import derive
from ccdp.experts.key_encoder import ENCODER_DEFAULTS, KeyEncoder
from ccdp.tasks.key_features import LEARNED, feature_normalizer, fit_key_encoder, key_feature_dim
from ccdp.util.files import CHECKPOINT_FORMAT, atomic_save, safe_load
from ccdp.util.records import tensor_crc


KEY_ENCODER_STREAM = "key_encoder"  # the seed stream of a learned key encoder (ccdp/config/seeds.py's scheme)


class Normalizers(torch.nn.Module):
    """The run-wide normalizers (the units every expert and δ_z agree on), and a learned key feature's encoder."""

    def __init__(self, action: Normalizer, observation: Normalizer, key_feature: Normalizer,
                 key_encoder: KeyEncoder | None = None):
        super().__init__()
        self.action, self.observation, self.key_feature = action, observation, key_feature
        self.key_encoder = key_encoder

    def attach_to(self, experts: dict) -> None:
        """Give the key encoder to every expert that compares chunks in the learned code's space (a set expert
        with ``offset: code``); it stays here, in normalizers.pt, and out of the experts' checkpoints."""
        for name, expert in experts.items():
            net = getattr(getattr(expert, "core", None), "net", None)
            if not getattr(net, "needs_key_encoder", False):
                continue
            if self.key_encoder is None:
                raise CheckpointError(f"expert {name!r} compares chunks in a learned key feature's space "
                                      "(offset: code), and the run has no key encoder (failures.feature: learned)")
            net.attach_key_encoder(self.key_encoder)

    @classmethod
    def fit(cls, demos: TensorDict, feature: str, action_bounds, task: str | None = None,
            encoder: dict | None = None, seed: int = 0) -> "Normalizers":
        """Actions are normalized by the env's action bounds (a physical range, so that x0 clipping at ±1
        keeps samples inside the workspace); observations and key features by the demonstrations' range.
        ``feature: learned`` first trains the key encoder (settings ``encoder``, seed ``seed``)."""
        low, high = (torch.as_tensor(b, dtype=torch.float32) for b in action_bounds)
        action = Normalizer(low.shape[-1]).fit(torch.stack([low, high]))
        observation = Normalizer(demos[keys.OBSERVATION].shape[-1]).fit(demos[keys.OBSERVATION])
        key_encoder = fit_key_encoder(demos, action, observation, encoder, seed) if feature == LEARNED else None
        return cls(action, observation, feature_normalizer(feature, demos, action, task, key_encoder), key_encoder)

    @classmethod
    def empty(cls, action_dim: int, obs_dim: int, feature_dim: int,
              chunk_dim: int | None = None, encoder: dict | None = None) -> "Normalizers":
        """Normalizers to load a state into; ``chunk_dim``: with a key encoder reading chunks of that size."""
        key_encoder = None
        if chunk_dim is not None:
            spec = {**ENCODER_DEFAULTS, **(encoder or {})}
            key_encoder = KeyEncoder(chunk_dim, spec["dim"], spec["hidden"]).requires_grad_(False)
        return cls(Normalizer(action_dim), Normalizer(obs_dim), Normalizer(feature_dim), key_encoder)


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


def fit_run_normalizers(recipe: Recipe, demos: TensorDict, action_bounds) -> Normalizers:
    """A recipe's normalizers on ``demos``; a learned key encoder is seeded from ``train.seed``."""
    return Normalizers.fit(demos, normalized_feature(recipe), action_bounds, task=recipe.task,
                           encoder=recipe.failures.get("encoder"),
                           seed=derive(recipe.plan.train_seed, KEY_ENCODER_STREAM))


def load_normalizers(run: Path, recipe: Recipe, state: dict | None = None) -> Normalizers:
    info = task_info(recipe.task)
    feature = normalized_feature(recipe)
    feature_dim = key_feature_dim(info, recipe.horizon.predict, recipe.failures)
    chunk_dim = recipe.horizon.predict * info.action_dim if feature == LEARNED else None
    normalizers = Normalizers.empty(info.action_dim, info.cls.obs_dim, feature_dim, chunk_dim,
                                    recipe.failures.get("encoder"))
    state = safe_load(run / "normalizers.pt") if state is None else state
    try:
        normalizers.load_state_dict(state["state_dict"])
    except (RuntimeError, KeyError) as err:
        raise CheckpointError(f"{run / 'normalizers.pt'}: does not match the recipe ({err})") from None
    return normalizers
