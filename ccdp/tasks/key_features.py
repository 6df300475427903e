"""Failure key features z(.) (paper §IV-B, §IV-C-1): what a failed attempt is remembered by.

Two views of one feature:

- of a transition, ``z(step) -> [B, d_z]``: a function of the root tensordict (what the policy wrote) and the
  ``next`` tensordict (what the env reported), used by the failure memory during a rollout. Built in, as in the
  paper: ``action`` (the failed chunk a^f, flattened, env units), ``final_state`` (the state the attempt reached,
  env units), ``primitive`` (the one-hot primitive label the env reports), plus ``region`` (the one-hot region
  DP*'s selector chose; DP* only) and ``learned`` (the run's key encoder's code of the chunk, which the policy
  writes: :mod:`ccdp.experts.key_encoder`; no task code). :func:`register_key_feature` adds one;
- of a chunk alone, :func:`synthetic_key_feature`, used where no rollout exists (the recovery synthesis and the
  candidates' rejection): ``action`` is the chunk itself, ``final_state`` comes from the nearest demonstration or
  the task's model of where a chunk ends, ``primitive`` from the task's classifier, ``learned`` from the run's
  key encoder.

:func:`feature_normalizer` gives the [-1, 1] normalizer of a feature: the units of δ_z.
"""

from __future__ import annotations

from typing import Callable

import torch
from tensordict import TensorDict, TensorDictBase

from ccdp import keys
from ccdp.errors import RecipeError
from ccdp.experts import Normalizer
from ccdp.experts.key_encoder import ENCODER_DEFAULTS, LEARNED, KeyEncoder, scaled_normalizer
from ccdp.tasks import task_class

KeyFeature = Callable[[TensorDictBase, TensorDictBase], torch.Tensor]
_KEY_FEATURES: dict[str, KeyFeature] = {}


def register_key_feature(name: str) -> Callable[[KeyFeature], KeyFeature]:
    """Decorator: ``fn(root_td, next_td) -> Tensor[B, d_z]`` becomes the key feature ``name``."""

    def decorate(fn: KeyFeature) -> KeyFeature:
        _KEY_FEATURES[name] = fn
        return fn

    return decorate


def registered_key_features() -> list[str]:
    return sorted(_KEY_FEATURES)


def key_feature_dim(info, predict: int, failures: dict) -> int:
    """d_z of the recipe's key feature (its ``failures`` section) on a task (``info``, a TaskInfo) for chunks of
    ``predict`` waypoints: the task's own dims, or a learned encoder's ``dim``. DP*'s region memory is measured
    in action space."""
    feature = failures["feature"]
    if feature == LEARNED:
        return int((failures.get("encoder") or {}).get("dim", ENCODER_DEFAULTS["dim"]))
    return info.key_feature_dims(predict)["action" if feature == "region" else feature]


def key_feature(name: str) -> KeyFeature:
    if name not in _KEY_FEATURES:
        raise RecipeError(f"unknown key feature '{name}' (known: {', '.join(registered_key_features())})",
                          key="failures.feature")
    return _KEY_FEATURES[name]


@register_key_feature("action")
def _action_feature(root: TensorDictBase, nxt: TensorDictBase) -> torch.Tensor:
    chunk = root.get(keys.ACTION_CHUNK, None)
    if chunk is None:
        chunk = root[keys.ACTION]
    return chunk.flatten(-2)


@register_key_feature("final_state")
def _final_state_feature(root: TensorDictBase, nxt: TensorDictBase) -> torch.Tensor:
    return nxt[keys.FINAL_STATE]


@register_key_feature("primitive")
def _primitive_feature(root: TensorDictBase, nxt: TensorDictBase) -> torch.Tensor:
    return nxt[keys.PRIMITIVE]


@register_key_feature(LEARNED)
def _learned_feature(root: TensorDictBase, nxt: TensorDictBase) -> torch.Tensor:
    return root[keys.CHUNK_FEATURE]


@register_key_feature("region")
def _region_feature(root: TensorDictBase, nxt: TensorDictBase) -> torch.Tensor:
    return root[keys.REGION]



def synthetic_key_feature(name: str, chunks: torch.Tensor, demos: TensorDict | None,
                          task: str | None = None, encoder: KeyEncoder | None = None) -> torch.Tensor:
    """z(a) [M, d_z] of action chunks ``chunks`` [M, L, d_a] (env units) without executing them.

    ``final_state`` comes from the demonstrations when they are given (the synthesis), else from the task's
    model of where a chunk ends (``TaskEnv.predict_final_state``; the candidates' rejection). ``learned`` is
    the run's key ``encoder``'s code.
    """
    if name == "action":
        return chunks.flatten(1)
    if name == LEARNED:
        if encoder is None:
            raise RecipeError("the learned key feature needs the run's key encoder (fitted with its normalizers)",
                              key="failures.feature")
        return encoder(chunks).to(chunks.dtype)
    if name == "final_state" and demos is not None:
        reference = demos[keys.ACTION_CHUNK].flatten(1)
        nearest = torch.cdist(chunks.flatten(1), reference).argmin(dim=1)
        return demos[keys.FINAL_STATE][nearest]
    if name not in ("primitive", "final_state"):
        raise RecipeError(f"key feature '{name}' cannot be computed for synthesized actions "
                          "(use action, final_state, primitive or learned)", key="failures.feature")
    cls = task_class(task) if task is not None else None
    if cls is None or name not in cls.chunk_features() or (name == "primitive" and not cls.num_primitives):
        model = "a primitive classifier" if name == "primitive" else "a model of the final state"
        raise RecipeError(f"key feature {name!r} of a chunk alone needs a task with {model} "
                          f"(task {task!r} has none)", key="failures.feature")
    if name == "final_state":
        return torch.as_tensor(cls.predict_final_state(chunks.double().numpy()), dtype=chunks.dtype)
    labels = torch.as_tensor([cls.classify_primitive(c) for c in chunks.double().numpy()], dtype=torch.long)
    return torch.nn.functional.one_hot(labels, cls.num_primitives).to(chunks.dtype)


def feature_normalizer(name: str, demos: TensorDict, action_normalizer: Normalizer,
                       task: str | None = None, encoder: KeyEncoder | None = None) -> Normalizer:
    """The [-1, 1] normalizer of key feature ``name`` (the units of δ_z).

    z = action uses the action normalizer's range, once per waypoint; a one-hot primitive is [0, 1] per
    label; a learned code is scaled so that the demonstrations' near / far boundary is 1
    (:func:`ccdp.experts.key_encoder.scaled_normalizer`); other features are fitted on the demos.
    """
    if name == "action":
        return chunk_normalizer(action_normalizer, demos[keys.ACTION_CHUNK].shape[1])
    if name == "primitive":
        P = task_class(task).num_primitives
        return Normalizer(P).fit(torch.stack([torch.zeros(P), torch.ones(P)]))
    z = synthetic_key_feature(name, demos[keys.ACTION_CHUNK], demos, task, encoder)
    if name == LEARNED:
        return scaled_normalizer(z)
    return Normalizer(z.shape[-1]).fit(z)


def chunk_normalizer(action_normalizer: Normalizer, predict: int) -> Normalizer:
    """The [-1, 1] normalizer of a flat chunk of ``predict`` waypoints: the action normalizer's, per waypoint."""
    bounds = torch.stack([action_normalizer.low.repeat(predict), action_normalizer.high.repeat(predict)])
    return Normalizer(bounds.shape[-1]).fit(bounds)


def fit_key_encoder(demos: TensorDict, action_normalizer: Normalizer, observation_normalizer: Normalizer,
                    spec: dict | None = None, seed: int = 0) -> KeyEncoder:
    """The learned key feature's encoder, trained on the demonstrations alone (:mod:`ccdp.experts.key_encoder`)."""
    chunks = demos[keys.ACTION_CHUNK]
    return KeyEncoder.fit(chunks, demos[keys.OBSERVATION], chunk_normalizer(action_normalizer, chunks.shape[1]),
                          observation_normalizer, spec, seed)
