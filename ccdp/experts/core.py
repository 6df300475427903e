"""The tensors-in, tensor-out core of an expert (:class:`ExpertCore`): its net, its condition normalizers,
null conditions, a residual base, and the per-sample condition memo. :mod:`ccdp.experts.base` wraps it as
TensorDict modules."""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from typing import Any

import torch
from torch import nn

from ccdp.experts.memo import TensorMemo, memo_usable
from ccdp.experts.normalizer import Normalizer
from ccdp.experts.spec import _flat_dim



class ExpertCore(nn.Module):
    """The tensors-in, tensor-out part of an expert: normalizers, null conditions, the net.

    Held by :class:`Expert` as its ``module``; :class:`ExpertView` holds the same
    core (shared parameters).
    """

    def __init__(
        self,
        net: nn.Module,
        conditions: Sequence[str],
        condition_shapes: Mapping[str, Any] | None,
        nullable: bool,
        action_shape: Sequence[int] | None,
    ):
        super().__init__()
        self.net = net
        self.conditions = tuple(conditions)
        self.nullable = bool(nullable)
        shapes = dict(condition_shapes or {})
        self.condition_dims = {c: _flat_dim(shapes[c]) for c in self.conditions if c in shapes}
        missing = [c for c in self.conditions if c not in self.condition_dims]
        if self.nullable and missing:
            raise ValueError(f"a nullable expert needs condition_shapes for {missing}")
        self.normalizers = nn.ModuleDict({c: Normalizer(d) for c, d in self.condition_dims.items()})
        self.action_shape = tuple(int(s) for s in action_shape) if action_shape else None
        self.action_normalizer = Normalizer(self.action_shape[-1]) if self.action_shape else None
        self.condition_memo = TensorMemo(size=64)  # see net_condition

    def complete(self, condition_shapes: Mapping[str, Any], action_shape: Sequence[int]) -> None:
        """Fill in what a plain ``Expert(net, conditions=[...])`` (the README's plugin factory) leaves out:
        the width and :class:`Normalizer` of every condition given a shape here, and the action normalizer.
        A normalizer the factory made itself is kept. Always called by :func:`build_expert`, so a checkpoint
        of such an expert has the same state-dict keys on load as on save."""
        for c in self.conditions:
            if c not in self.condition_dims and c in condition_shapes:
                self.condition_dims[c] = _flat_dim(condition_shapes[c])
            if c in self.condition_dims and c not in self.normalizers:
                self.normalizers[c] = Normalizer(self.condition_dims[c])
        if self.action_normalizer is None:
            self.action_shape = tuple(int(s) for s in action_shape)
            self.action_normalizer = Normalizer(self.action_shape[-1])

    def set_action_normalizer(self, normalizer: Normalizer) -> None:
        """Take the run's action normalizer (its low/high) and re-derive what depends on it."""
        if self.action_normalizer is None:
            self.action_normalizer = Normalizer(normalizer.low.shape[-1])
        self.action_normalizer.load_state_dict(normalizer.state_dict())
        self.sync_offset_space()

    def sync_offset_space(self) -> None:
        """A net with an ``offset_from`` condition index (the MLP's ``offset_from``) gets the map from that
        condition's normalized space to the action-normalized one (call after fitting the normalizers)."""
        index = getattr(self.net, "offset_from", None)
        if index is None or not hasattr(self.net, "set_offset_space") or self.action_normalizer is None:
            return
        condition = self.conditions[index]
        if condition in self.normalizers:
            self.net.set_offset_space(self.normalizers[condition], self.action_normalizer)

    def net_condition(self, name: str, value, drop, batch: int, like: torch.Tensor, expert_name: str | None):
        """:meth:`condition_input`, kept while sampling: the conditions are the same tensors at every
        denoising step of a chunk, so under ``torch.no_grad`` the normalized input of a condition
        tensor is computed once and reused while that tensor and its normalizer are unchanged (same
        object, version and storage; :class:`~ccdp.experts.memo.TensorMemo`). A new chunk brings new
        condition tensors (the policy builds them per call), and an in-place write to one is seen."""
        if value is None or drop is not None or not memo_usable(value):
            return self.condition_input(name, value, drop, batch, like, expert_name)
        normalizer = self.normalizers[name] if name in self.normalizers else None
        depends = (value,) if normalizer is None else (value, normalizer.low, normalizer.high)
        key = (name, id(value), batch, like.dtype, like.device)
        out = self.condition_memo.get(key, depends)
        if out is None:
            out = self.condition_input(name, value, drop, batch, like, expert_name)
            self.condition_memo.put(key, depends, out)
        return out

    def condition_input(
        self,
        name: str,
        value: torch.Tensor | None,
        drop: torch.Tensor | None,
        batch: int,
        like: torch.Tensor,
        expert_name: str | None,
    ) -> torch.Tensor:
        """What the net receives for one condition: ``[B, d_c]``, or ``[B, d_c + 1]`` if nullable."""
        if value is None:
            if not self.nullable:
                raise KeyError(
                    f"expert {expert_name or '<unnamed>'!r} needs condition {name!r} and it is "
                    "missing (only a nullable expert, condition_dropout > 0, accepts a null condition)"
                )
            return like.new_zeros(batch, self.condition_dims[name] + 1)
        value = value.reshape(batch, -1).to(like.dtype)
        dim = self.condition_dims.get(name)
        if dim is not None and value.shape[1] != dim:
            raise ValueError(
                f"expert {expert_name or '<unnamed>'!r}: condition {name!r} has {value.shape[1]} "
                f"values per sample, expected {dim}"
            )
        if name in self.normalizers:
            value = self.normalizers[name].normalize(value)
        if not self.nullable:
            return value
        present = value.new_ones(batch, 1)
        if drop is not None:
            keep = ~drop.reshape(batch, 1).to(torch.bool)
            value = torch.where(keep, value, torch.zeros((), dtype=value.dtype, device=value.device))
            present = keep.to(value.dtype)
        return torch.cat([value, present], dim=-1)

    @property
    def residual_base(self) -> "ExpertCore | None":
        """The frozen core this one corrects (``residual:`` in a recipe), or None."""
        return self.__dict__.get("_residual_base")

    def set_residual_base(self, base: "ExpertCore") -> None:
        """ε = ε_base + net(...): ``base`` is held by reference, not as a submodule, so it is neither
        trained nor saved with this expert; its conditions must be among this expert's."""
        missing = [c for c in base.conditions if c not in self.conditions]
        if missing:
            raise ValueError(f"a residual base needs conditions {missing} this expert lacks")
        self.__dict__["_residual_base"] = base

    def _apply(self, fn, recurse: bool = True):
        """``.to(device)`` / ``.double()`` also reach the residual base (outside the module tree): the base and
        the expert that corrects it always share a device. The base is shared, so it moves for its own expert too."""
        super()._apply(fn, recurse)
        base = self.residual_base
        if base is not None:
            base._apply(fn, recurse)
        return self

    def __deepcopy__(self, memo):
        """A deep copy (an EMA copy, a trial load) keeps the frozen residual base by reference, not a copy of it."""
        base = self.residual_base
        if base is not None:
            memo.setdefault(id(base), base)
        copied = self.__class__.__new__(self.__class__)
        memo[id(self)] = copied
        copied.__dict__.update({k: copy.deepcopy(v, memo) for k, v in self.__dict__.items()})
        return copied

    @property
    def parameterization(self) -> str:
        """``velocity`` (a :class:`~ccdp.experts.velocity.VelocityNet`), ``energy`` or ``eps``: what the net
        learns; :meth:`predict` returns ε for all three."""
        from ccdp.experts.energy import is_energy
        from ccdp.experts.velocity import is_velocity

        return "velocity" if is_velocity(self.net) else "energy" if is_energy(self.net) else "eps"

    def _inputs(self, noisy_action, t, conditions, null_mask, expert_name):
        """(the action as [B, L, D], t as [B], the net's condition inputs)."""
        conditions = conditions or {}
        null_mask = null_mask or {}
        batch_shape = noisy_action.shape[:-2]
        batch = batch_shape.numel()
        # (no-op reshapes skipped: at batch 1 a view costs as much as an add)
        action = noisy_action if noisy_action.dim() == 3 else noisy_action.reshape(batch, *noisy_action.shape[-2:])
        if type(t) is not torch.Tensor or t.device != action.device:
            t = torch.as_tensor(t, device=action.device)
        if t.shape == (batch,):
            pass
        elif t.numel() == 1:
            t = t.reshape(1).expand(batch)
        elif t.numel() == batch:
            t = t.reshape(batch)
        else:
            raise ValueError(f"timestep of shape {tuple(t.shape)} for a batch of shape {tuple(batch_shape)}")
        inputs = [
            self.net_condition(c, conditions.get(c), null_mask.get(c), batch, action, expert_name)
            for c in self.conditions
        ]
        return action, t, inputs

    def predict(
        self,
        noisy_action: torch.Tensor,
        t: torch.Tensor,
        conditions: Mapping[str, torch.Tensor | None] | None = None,
        null_mask: Mapping[str, torch.Tensor | None] | None = None,
        expert_name: str | None = None,
    ) -> torch.Tensor:
        action, t, inputs = self._inputs(noisy_action, t, conditions, null_mask, expert_name)
        eps = self.net(action, t, *inputs)
        if eps.shape != action.shape:
            raise ValueError(
                f"expert {expert_name or '<unnamed>'!r}: its net returned shape {tuple(eps.shape)}, "
                f"expected the noisy action's {tuple(action.shape)}"
            )
        base = self.residual_base
        if base is not None:
            with torch.no_grad():  # the base is frozen
                base_eps = base.predict(action, t, {c: (conditions or {}).get(c) for c in base.conditions})
            eps = eps + base_eps
        return eps if action is noisy_action else eps.reshape(noisy_action.shape)

    def velocity(
        self,
        x_s: torch.Tensor,
        s: torch.Tensor,
        conditions: Mapping[str, torch.Tensor | None] | None = None,
        null_mask: Mapping[str, torch.Tensor | None] | None = None,
        expert_name: str | None = None,
    ) -> torch.Tensor:
        """A velocity expert's v at the straight path's x_s and time s ∈ [0, 1] [B] (what its training fits)."""
        if self.parameterization != "velocity":
            raise TypeError(f"expert {expert_name or '<unnamed>'!r} is an {self.parameterization} expert, "
                            "not a velocity one")
        action, s, inputs = self._inputs(x_s, s, conditions, null_mask, expert_name)
        v = self.net.velocity(action, s, *inputs)
        return v if action is x_s else v.reshape(x_s.shape)
