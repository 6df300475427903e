"""Experts: conditional denoisers ε_θ(a^k, k, c) as TensorDict modules, and their registry.

An :class:`Expert` wraps any ``nn.Module`` whose
``forward(noisy_action [B, L, D], t [B] long, *conditions)`` returns ε ``[B, L, D]`` (a velocity
expert's net is wrapped so that it does too: :mod:`ccdp.experts.velocity`).
The conditions arrive in the declared order, each flattened to ``[B, d_c]`` and
normalized to [-1, 1] by the expert's own :class:`Normalizer`.

Null conditions (classifier-free-guidance style). A *nullable* expert receives
each condition as ``[c, 1]`` when present and as ``[0 … 0, 0]`` when null, so its
network is built with ``d_c + 1`` inputs per condition. One such network trained
with condition dropout serves several experts at once through
:class:`ExpertView` — e.g. the prior ε_a (every condition null) and the
recovery expert ε_z (only ``failure`` present) — so that the differences
ε_z − ε_a the composer sums carry no between-network error.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import torch
from tensordict.nn import TensorDictModule
from torch import nn

from ccdp import keys
from ccdp.errors import RecipeError
from ccdp.experts.normalizer import Normalizer
from ccdp.experts.spec import (  # noqa: F401  (re-exported: factories import them from here too)
    COMMON_SPEC_KEYS,
    NON_ARCHITECTURE_KEYS,
    _flat_dim,
    check_action_shape,
    check_spec_keys,
    net_condition_dims,
    spec_bool,
    spec_choice,
    spec_condition_dropout,
    spec_condition_names,
    spec_conditions,
    spec_int,
    spec_int_list,
    spec_key_feature,
    spec_nullable,
)


from ccdp.experts.core import ExpertCore  # noqa: E402,F401  (re-exported)


class _ExpertForward(nn.Module):
    """``forward(noisy, t, *conditions)`` of an expert (or a view) as its TensorDictModule calls it."""

    def __init__(self, core: ExpertCore, conditions: Sequence[str]):
        super().__init__()
        self.core = core
        self.conditions = tuple(conditions)
        self.expert_name: str | None = None

    def forward(self, noisy_action, t, *conditions):
        given = dict(zip(self.conditions, conditions))
        return self.core.predict(noisy_action, t, given, expert_name=self.expert_name)


class _ExpertLike(TensorDictModule):
    """Shared surface of :class:`Expert` and :class:`ExpertView`."""

    module: _ExpertForward

    def __init__(self, core: ExpertCore, conditions: Sequence[str], condition_keys: Mapping[str, Any], name):
        conditions = tuple(conditions)
        in_keys = [keys.NOISY_ACTION, keys.TIMESTEP, *[condition_keys[c] for c in conditions]]
        super().__init__(_ExpertForward(core, conditions), in_keys=in_keys, out_keys=[keys.EPS])
        self.condition_keys = {c: condition_keys[c] for c in conditions}
        self.name = name

    @property
    def name(self) -> str | None:
        return self.module.expert_name

    @name.setter
    def name(self, value: str | None) -> None:
        self.module.expert_name = value

    @property
    def conditions(self) -> tuple[str, ...]:
        """Condition names, in the order the net receives them."""
        return self.module.conditions

    @property
    def core(self) -> ExpertCore:
        return self.module.core

    @property
    def net(self) -> nn.Module:
        return self.core.net

    @property
    def normalizers(self) -> nn.ModuleDict:
        return self.core.normalizers

    @property
    def action_normalizer(self) -> Normalizer | None:
        return self.core.action_normalizer

    @property
    def nullable(self) -> bool:
        return self.core.nullable

    @property
    def condition_dims(self) -> dict[str, int]:
        return {c: self.core.condition_dims[c] for c in self.conditions if c in self.core.condition_dims}

    @property
    def action_shape(self) -> tuple[int, ...] | None:
        return self.core.action_shape

    def sample_null_mask(
        self, batch: int, p: float | None = None, generator: torch.Generator | None = None, device=None
    ) -> dict[str, torch.Tensor]:
        """Per-sample condition dropout: each condition independently null with probability ``p``.

        ``p`` defaults to ``condition_dropout``. The result is a ``null_mask`` for :meth:`predict`.
        """
        p = self.condition_dropout if p is None else float(p)
        return {
            c: torch.rand(batch, generator=generator, device=device) < p for c in self.conditions
        }


class Expert(_ExpertLike):
    """A denoiser ε_θ(a^k, k, c_1, …, c_n) as a TensorDictModule.

    Reads ``keys.NOISY_ACTION`` [B, L, D], ``keys.TIMESTEP`` [B] and the key of each
    condition (``keys.CONDITION_KEYS[name]`` unless ``condition_keys`` says otherwise);
    writes ``keys.EPS`` [B, L, D].

    Args:
        net: ``forward(noisy_action [B, L, D], t [B], *conditions)`` -> ε [B, L, D]. Each condition
            arrives as ``[B, d_c]`` (``[B, d_c + 1]`` when ``nullable``), in the declared order.
        conditions: condition names.
        condition_shapes: per-sample shape of each condition; gives it a :class:`Normalizer`
            (conditions without a shape are passed through unnormalized). Required when nullable.
        nullable: whether conditions may be null (see the module docstring).
        name: the expert's name in its recipe, for messages.
        condition_keys: tensordict key of each condition, for names outside ``keys.CONDITION_KEYS``.
        action_shape: ``(L, D)``; gives the expert an ``action_normalizer`` (per action dimension)
            that travels in its state. ``build_expert`` always sets it.
        condition_dropout: probability of nulling each condition during training (stored only).
    """

    def __init__(
        self,
        net: nn.Module,
        conditions: Sequence[str] = (),
        *,
        condition_shapes: Mapping[str, Any] | None = None,
        nullable: bool = False,
        name: str | None = None,
        condition_keys: Mapping[str, Any] | None = None,
        action_shape: Sequence[int] | None = None,
        condition_dropout: float = 0.0,
    ):
        conditions = tuple(conditions)
        all_keys = {**keys.CONDITION_KEYS, **(condition_keys or {})}
        unknown = [c for c in conditions if c not in all_keys]
        if unknown:
            raise RecipeError(
                f"unknown condition {unknown[0]!r} (known: {', '.join(sorted(all_keys))})", key="conditions"
            )
        if len(set(conditions)) != len(conditions):
            raise RecipeError(f"a condition is listed twice in {list(conditions)}", key="conditions")
        core = ExpertCore(net, conditions, condition_shapes, nullable, action_shape)
        super().__init__(core, conditions, all_keys, name)
        self.condition_dropout = float(condition_dropout)

    def predict(
        self,
        noisy_action: torch.Tensor,
        t: torch.Tensor,
        conditions: Mapping[str, torch.Tensor | None] | None = None,
        null_mask: Mapping[str, torch.Tensor | None] | None = None,
    ) -> torch.Tensor:
        """ε for tensors: normalizes the conditions, applies null conditions, calls the net.

        Args:
            noisy_action: a^k, ``[*batch, L, D]``.
            t: the training timestep k, ``[*batch]`` (or a scalar for the whole batch).
            conditions: condition name -> ``[*batch, *shape]`` tensor, or ``None`` (null).
                A condition left out is null.
            null_mask: condition name -> ``[*batch]`` bool, True where that sample's
                condition is null (training-time condition dropout).
        """
        return self.core.predict(noisy_action, t, conditions, null_mask, expert_name=self.name)

    @property
    def parameterization(self) -> str:
        """What the net learns: ``eps``, ``energy`` or ``velocity`` (:meth:`predict` is ε for all three)."""
        return self.core.parameterization

    def predict_velocity(
        self,
        x_s: torch.Tensor,
        s: torch.Tensor,
        conditions: Mapping[str, torch.Tensor | None] | None = None,
        null_mask: Mapping[str, torch.Tensor | None] | None = None,
    ) -> torch.Tensor:
        """A velocity expert's v = ε − x0 at the straight path's x_s = (1 − s) x0 + s ε, s ∈ [0, 1] ``[*batch]``
        (:mod:`ccdp.experts.velocity`); conditions as in :meth:`predict`."""
        return self.core.velocity(x_s, s, conditions, null_mask, expert_name=self.name)

    def __repr__(self) -> str:
        return f"Expert(name={self.name!r}, conditions={list(self.conditions)}, nullable={self.nullable})"


class ExpertView(_ExpertLike):
    """``base`` evaluated with the conditions not in ``conditions`` nulled.

    Shares ``base``'s network, normalizers and parameters (not a copy): training the
    base trains every view. ``base`` must be nullable unless the view keeps all of
    its conditions. A view of a view is a view of the underlying expert.
    """

    def __init__(self, base: "Expert | ExpertView", conditions: Sequence[str] = (), name: str | None = None):
        conditions = tuple(conditions)
        root = base.base if isinstance(base, ExpertView) else base
        if not isinstance(root, Expert):
            raise TypeError(f"ExpertView needs an Expert as base, got {type(base).__name__}")
        extra = [c for c in conditions if c not in base.conditions]
        if extra:
            raise RecipeError(
                f"condition {extra[0]!r} is not one of {base.name or 'the base'!r}'s conditions "
                f"{list(base.conditions)}",
                key="conditions",
            )
        if len(set(conditions)) != len(conditions):
            raise RecipeError(f"a condition is listed twice in {list(conditions)}", key="conditions")
        if set(conditions) != set(root.conditions) and not root.nullable:
            raise RecipeError(
                f"expert {root.name or '<unnamed>'!r} is not nullable, so a view cannot null its "
                "conditions: give it condition_dropout > 0 (or nullable: true)",
                key="from",
            )
        # Declared order follows the base, whatever order the view lists them in.
        ordered = tuple(c for c in root.conditions if c in conditions)
        super().__init__(root.core, ordered, root.condition_keys, name)
        object.__setattr__(self, "_base_expert", root)  # not a submodule: the core is already shared
        self.condition_dropout = 0.0

    @property
    def base(self) -> Expert:
        return self.__dict__["_base_expert"]

    def predict(
        self,
        noisy_action: torch.Tensor,
        t: torch.Tensor,
        conditions: Mapping[str, torch.Tensor | None] | None = None,
        null_mask: Mapping[str, torch.Tensor | None] | None = None,
    ) -> torch.Tensor:
        """As :meth:`Expert.predict`; conditions outside the view are null whatever is given."""
        conditions = conditions or {}
        kept = {c: conditions.get(c) for c in self.conditions}
        mask = {c: m for c, m in (null_mask or {}).items() if c in kept}
        return self.core.predict(noisy_action, t, kept, mask, expert_name=self.name)

    def __repr__(self) -> str:
        return f"ExpertView(name={self.name!r}, base={self.base.name!r}, conditions={list(self.conditions)})"
