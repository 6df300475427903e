"""Sampling-time memos: results that stay the same across the denoising steps of one chunk.

During one ``Sampler.sample`` call an expert sees the same condition tensors at every step, and
the same timestep at every row; only the noisy action changes. At batch 1 normalizing a
condition or running the time embedding's MLP costs as much as a hidden layer, so the experts
keep the results here:

* :class:`TensorMemo` maps a key to a result that depends on some tensors (the parameters or
  buffers it was computed from, the input itself); an entry is valid only while every one of
  those tensors is the same object, at the same version (in-place writes: an optimizer step,
  ``load_state_dict``, ``Normalizer.fit``) and the same storage (``.to()``). It holds those
  tensors, so their identities cannot be reused while it lives.
* Memos serve only when autograd is off (sampling runs under ``torch.no_grad``) and never for
  inference-mode tensors (they carry no version). Training recomputes everything.

Results are computed exactly as without the memo (the same ops at the same batch size), so a
memo changes no bit of any sample.
"""

from __future__ import annotations

from collections.abc import Hashable, Iterable
from typing import Any

import torch


def memo_usable(*tensors: torch.Tensor) -> bool:
    """Whether a memo may serve now: autograd off, and none of ``tensors`` an inference tensor."""
    return not torch.is_grad_enabled() and not any(t.is_inference() for t in tensors)


def _stamp(tensors: Iterable[torch.Tensor]) -> tuple:
    """Identity, version and storage of each tensor (``.to()`` to another device or dtype moves the storage)."""
    return tuple([(id(t), t._version, t.data_ptr()) for t in tensors])


class TensorMemo:
    """A bounded dict of results, each valid while the tensors it was computed from are unchanged.

    ``get(key, depends)`` returns the stored result or None; ``put(key, depends, value)`` stores it.
    Past ``size`` entries the memo starts over (the entries of one chunk are few; a loop that
    never repeats a key, such as a foreach gather, only churns it).
    """

    def __init__(self, size: int = 256):
        self.size = size
        self.entries: dict[Hashable, tuple[tuple, tuple, Any]] = {}

    def get(self, key: Hashable, depends: tuple[torch.Tensor, ...]) -> Any:
        entry = self.entries.get(key)
        if entry is None or entry[1] != _stamp(depends):
            return None
        return entry[2]

    def put(self, key: Hashable, depends: tuple[torch.Tensor, ...], value: Any) -> None:
        if len(self.entries) >= self.size:
            self.entries.clear()
        self.entries[key] = (depends, _stamp(depends), value)

    def clear(self) -> None:
        self.entries.clear()

    def __deepcopy__(self, memo) -> "TensorMemo":
        return TensorMemo(self.size)  # a copy (EMA, a trial load) starts empty: its tensors are new ones

    def __getstate__(self):
        return {"size": self.size, "entries": {}}
