"""Fast reads and writes of one TensorDict entry, for the per-step loops (sampler, composer, expert).

At batch 1 a denoising step is a few dozen microseconds, and the public ``td.set`` / ``td.get``
(key checks, unravelling, dispatch) cost about 2.5 µs each, a sixth of a step with its five
accesses. For a plain ``TensorDict`` these helpers go straight to the entry with the same
validation of the value (batch shape, device) that ``set`` does (tensordict is pinned in
``pyproject.toml``); anything else (a lazy stack, a TensorDictParams, a nested key on a
subclass) takes the public API.
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase


def get(td: TensorDictBase, key: Any, default: Any = None) -> Any:
    """``td.get(key, default)``."""
    if type(td) is TensorDict:
        if type(key) is str:
            return td._get_str(key, default)
        if type(key) is tuple:
            return td._get_tuple(key, default)
    return td.get(key, default)


def put(td: TensorDictBase, key: Any, value: torch.Tensor) -> TensorDictBase:
    """``td.set(key, value)`` (not in place), with its validation; returns ``td``."""
    if type(td) is TensorDict and type(key) is str and type(value) is torch.Tensor:
        return td._set_str(key, value, inplace=False, validated=False)
    return td.set(key, value)
