"""The inputs of one composed-ε evaluation, at the root batch or at the members of a ``foreach``.

A :class:`Scope` holds the tensors of one batch size by name (``ACTION``, ``TIMESTEP``,
``("condition", c)``, ``("set", s, "features" | "mask")``) and a cache of what was evaluated
there. :func:`member_scope` builds the scope of a ``foreach`` set's valid members (the (b, i)
with ``mask[b, i]``): its bound condition is ``features[b, i]``, every other input is gathered
from the parent row b on first use.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch

from ccdp import keys


@dataclass(frozen=True)
class ForeachSet:
    """A set a ``foreach`` term ranges over: its tensordict entries and the condition it binds."""

    condition: str
    features: tuple
    mask: tuple


FOREACH_SETS = {
    "failures": ForeachSet(condition="failure", features=keys.FAILURE_FEATURES, mask=keys.FAILURE_MASK),
}

ACTION = "action"
TIMESTEP = "timestep"


class Scope:
    """The inputs at one batch size: the root batch, or the members of a ``foreach``.

    A member scope gathers its parent's tensors by ``index`` (member -> parent row)
    on first use, except the ``bound`` ones (the foreach's condition).
    """

    def __init__(self, values: dict, parent: "Scope | None" = None, index: torch.Tensor | None = None):
        self.values = values
        self.parent = parent
        self.index = index
        self.bound = frozenset(values) if parent is not None else frozenset()
        self.cache: dict[Any, Any] = {}

    def get(self, name: Any) -> torch.Tensor | None:
        if name not in self.values:
            value = self.parent.get(name) if self.parent is not None else None
            self.values[name] = value[self.index] if value is not None else None
        return self.values[name]

    def home(self, conditions) -> "Scope":
        """The scope where an expert reading ``conditions`` is evaluated: the nearest one that binds one
        of them (a member scope), else the root; below it, its ε is gathered row by row."""
        scope = self
        while scope.parent is not None and not scope.bound.intersection(("condition", c) for c in conditions):
            scope = scope.parent
        return scope

    def rows(self) -> int:
        return self.get(ACTION).shape[0]


def member_scope(scope: Scope, foreach: str) -> tuple[Scope, torch.Tensor, int, int] | None:
    """(the members' scope, rows [M] (member -> row of ``scope``), batch B, set size N), or None without members.

    Cached in ``scope.cache``: every term over the same set shares one member scope (and so one
    evaluation of each of its experts)."""
    key = ("members", foreach)
    if key in scope.cache:
        return scope.cache[key]
    members = FOREACH_SETS[foreach]
    features = scope.get(("set", foreach, "features"))
    result = None
    if features is not None and features.shape[1] > 0:
        batch, size = features.shape[:2]
        mask = scope.get(("set", foreach, "mask"))
        if mask is None:
            mask = torch.ones(batch, size, dtype=torch.bool, device=features.device)
        valid = mask.to(torch.bool).reshape(-1).nonzero().squeeze(1)
        if valid.numel() > 0:
            rows = torch.div(valid, size, rounding_mode="floor")
            bound = {("condition", members.condition): features.flatten(0, 1)[valid]}
            result = (Scope(bound, parent=scope, index=rows), rows, batch, size)
    scope.cache[key] = result
    return result
