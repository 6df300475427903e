"""Helpers for expert factories: reading and checking an expert's recipe entry (its spec).

Errors are :class:`~ccdp.errors.RecipeError` with the key relative to the entry (``hidden``,
``conditions[1]``, ...); the recipe loader prefixes the entry's path.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from ccdp.errors import RecipeError

#: Spec keys every expert type accepts.
COMMON_SPEC_KEYS = ("type", "conditions", "condition_dropout", "nullable", "name", "parameterization")
#: Spec keys that are not about the architecture (data, training, views); factories ignore them.
NON_ARCHITECTURE_KEYS = ("data", "train", "from", "residual")


def check_action_shape(action_shape: Sequence[int]) -> tuple[int, int]:
    """``(L, D)`` as positive ints."""
    shape = tuple(action_shape)
    if len(shape) != 2 or not all(isinstance(s, int) and not isinstance(s, bool) and s > 0 for s in shape):
        raise RecipeError(f"action_shape must be (L, D) with positive ints, got {shape}")
    return shape  # type: ignore[return-value]


def check_spec_keys(spec: Mapping[str, Any], allowed: Iterable[str], kind: str) -> None:
    """Raises on a key outside ``allowed``, ``COMMON_SPEC_KEYS`` and ``NON_ARCHITECTURE_KEYS``."""
    allowed = set(allowed) | set(COMMON_SPEC_KEYS) | set(NON_ARCHITECTURE_KEYS)
    for key in spec:
        if key not in allowed:
            raise RecipeError(f"unknown key {key!r} for {kind} (known: {', '.join(sorted(allowed))})", key=str(key))


def spec_condition_names(spec: Mapping[str, Any]) -> list[str]:
    """The ``conditions`` list of a spec (default empty), checked to be a list of strings."""
    conditions = spec.get("conditions", [])
    if conditions is None:
        return []
    if isinstance(conditions, str) or not isinstance(conditions, Sequence):
        raise RecipeError(f"conditions must be a list of names, got {conditions!r}", key="conditions")
    for i, c in enumerate(conditions):
        if not isinstance(c, str):
            raise RecipeError(f"a condition name must be a string, got {c!r}", key=f"conditions[{i}]")
    return list(conditions)


def spec_conditions(spec: Mapping[str, Any], condition_shapes: Mapping[str, Any]) -> list[str]:
    """``spec_condition_names``, each of which must have a shape in ``condition_shapes``."""
    conditions = spec_condition_names(spec)
    for c in conditions:
        if c not in condition_shapes:
            known = ", ".join(sorted(condition_shapes)) or "none"
            raise RecipeError(f"condition {c!r} is not provided here (provided: {known})", key="conditions")
    return conditions


def spec_condition_dropout(spec: Mapping[str, Any]) -> float:
    value = spec.get("condition_dropout", 0.0)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= float(value) < 1.0:
        raise RecipeError(f"condition_dropout must be a number in [0, 1), got {value!r}", key="condition_dropout")
    return float(value)


def spec_nullable(spec: Mapping[str, Any]) -> bool:
    """Whether the expert takes null conditions: ``condition_dropout > 0`` or ``nullable: true``."""
    return spec_bool(spec, "nullable", False) or spec_condition_dropout(spec) > 0


def spec_int(spec: Mapping[str, Any], key: str, default: int, minimum: int = 1) -> int:
    value = spec.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise RecipeError(f"{key} must be an integer >= {minimum}, got {value!r}", key=key)
    return value


def spec_int_list(spec: Mapping[str, Any], key: str, default: Sequence[int]) -> list[int]:
    value = spec.get(key, default)
    if isinstance(value, str) or not isinstance(value, Sequence) or len(value) == 0:
        raise RecipeError(f"{key} must be a non-empty list of positive integers, got {value!r}", key=key)
    for i, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
            raise RecipeError(f"{key} must hold positive integers, got {v!r}", key=f"{key}[{i}]")
    return list(value)


def spec_bool(spec: Mapping[str, Any], key: str, default: bool) -> bool:
    value = spec.get(key, default)
    if not isinstance(value, bool):
        raise RecipeError(f"{key} must be true or false, got {value!r}", key=key)
    return value


def spec_choice(spec: Mapping[str, Any], key: str, default: str, choices: Iterable[str]) -> str:
    choices = list(choices)
    value = spec.get(key, default)
    if value not in choices:
        raise RecipeError(f"unknown {key} {value!r} (known: {', '.join(choices)})", key=key)
    return value


def spec_key_feature(spec: Mapping[str, Any]) -> str | None:
    """The key feature of the expert's recovery data (``data: {source: recovery, feature: ...}``, one source or a
    list), or None where no such source names one (an expert built outside a recipe)."""
    data = spec.get("data")
    sources = data if isinstance(data, (list, tuple)) else [data]
    features = {s.get("feature") for s in sources if isinstance(s, Mapping) and s.get("source") == "recovery"}
    features.discard(None)
    return features.pop() if len(features) == 1 else None


def net_condition_dims(conditions: Sequence[str], condition_shapes: Mapping[str, Any], nullable: bool) -> list[int]:
    """Width of each condition as the net receives it: ``d_c``, plus 1 (the presence flag) if nullable."""
    return [_flat_dim(condition_shapes[c]) + int(nullable) for c in conditions]


def _flat_dim(shape: Any) -> int:
    dims = (shape,) if isinstance(shape, int) else tuple(shape)
    dim = math.prod(int(d) for d in dims)
    if dim <= 0:
        raise ValueError(f"a condition needs at least one value per sample, got shape {shape!r}")
    return dim


def _as_dict(spec: Any, key: str | None = None) -> dict:
    if not isinstance(spec, Mapping):
        raise RecipeError(f"an expert entry must be a mapping, got {spec!r}", key=key)
    return dict(spec)
