r"""A set-conditioned recovery expert: one network ε(a | {z_1 … z_N}) for the whole failure memory.

CCDP's paper composition adds one term per recorded failure, Σ_i w_z (ε_z(a | z_i) − ε_prior). Each
term carves one hole, but their sum is not the ε of "avoid all of them": with many failures the
holes leak (button pressing at N = 16: 4–6× the product's mass near old failures,
docs/results/history.md). The set expert is conditioned on the memory itself, so "avoid every z_i" is learned,
not assembled — it composes as one term, ``{expert: recovery, weight: w}`` (with
``{value: 0, after_failure: w}`` so that it stays out until something failed).

Conditions: ``failure_set`` (the memory's key features [N_max, d_z], ``keys.FAILURE_FEATURES``) and
``failure_set_mask`` (which slots are filled, ``keys.FAILURE_MASK``); a recipe lists
``conditions: [failure_set]`` (plus ``observation`` if wanted) and the mask is added here.

Network (DeepSets, Zaheer et al. 2017, with max and mean pooling): each filled slot i is encoded
by φ([z_i, o_i, emb(k)]) with an offset o_i between the noisy chunk and the failure, so that "near z_i" is a
function of one vector, and the pooled code [max_i φ, mean_i φ, N/N_max] joins the MLP denoiser's conditions.
Permutation invariant by construction; empty slots never reach the pooling (tested). ``offset``:

- ``true`` (the default when the key feature is the action chunk): o_i = a^k − z_i in the action-normalized
  space, as the MLP's ``offset_from``;
- ``code`` (``failures.feature: learned``): o_i = E(a^k) − z_i in the learned code's normalized space, E the
  run's key encoder (:mod:`ccdp.experts.key_encoder`; frozen, attached from the run's normalizers with
  :meth:`SetDenoiser.attach_key_encoder`). The learned code is not the action: on button pressing it is the
  action turned and scaled (an affine fit explains 99.97 % of it), so a^k − z_i compares two different
  coordinates;
- ``false``: φ([z_i, emb(k)]).

Normalization: the elements share one per-dimension range (:class:`SetNormalizer`, fitted on every
filled and empty slot of the training rows); the mask is mapped {0, 1} → {−1, 1} by a fixed range.

Training data: ``data: {source: recovery, set_size: K}`` synthesizes sets of 1 … K failures per
state and keeps the actions that are further than δ_z from every member (:mod:`ccdp.train.recovery`).
"""

from __future__ import annotations

import math

import torch
from torch import nn

from ccdp.errors import RecipeError
from ccdp.experts.base import (Expert, check_spec_keys, spec_bool, spec_choice, spec_int, spec_int_list,
                                spec_key_feature)
from ccdp.experts.embeddings import ACTIVATIONS, TimeEmbedding
from ccdp.experts.key_encoder import LEARNED
from ccdp.experts.mlp import MLPDenoiser, set_offset_map
from ccdp.experts.normalizer import Normalizer
from ccdp.experts.registry import register_expert
from ccdp.experts.unet import UNetDenoiser, unet_options

SET, MASK = "failure_set", "failure_set_mask"
CODE = "code"  # offset: code, the offset E(a^k) − z_i in a learned key feature's space
DEFAULT_SET_HIDDEN = 128  # φ's width when a recipe gives no set_hidden


class SetNormalizer(Normalizer):
    """Normalizes a flat set ``[B, N·d]`` element by element with one shared range of width ``d``."""

    def __init__(self, slots: int, element_dim: int):
        super().__init__(element_dim)
        self.slots = int(slots)

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        return super().normalize(x.reshape(*x.shape[:-1], self.slots, self.dim)).reshape(x.shape)

    def unnormalize(self, x: torch.Tensor) -> torch.Tensor:
        return super().unnormalize(x.reshape(*x.shape[:-1], self.slots, self.dim)).reshape(x.shape)


class MaskNormalizer(Normalizer):
    """{0, 1} → {−1, 1}, whatever the data: a fixed range that ``fit`` leaves alone."""

    def __init__(self, dim: int):
        super().__init__(dim)
        self.low.zero_()

    def fit(self, data: torch.Tensor) -> "MaskNormalizer":
        return self


class SetDenoiser(nn.Module):
    """ε(a^k, k, set, mask, *others): see the module docstring.

    Args:
        action_shape: ``(L, D)``; slots: N_max; element_dim: d_z; other_dims: widths of further conditions.
        hidden: the MLP trunk's layers; set_hidden: φ's width; offset: encode a^k − z_i (needs d_z = L·D);
        unet: the options of a temporal UNet trunk (``down_dims``, ``kernel_size``, ``n_groups``) instead of the MLP.
    """

    def __init__(self, action_shape, slots: int, element_dim: int, other_dims=(), hidden=(256, 256, 256),
                 set_hidden: int = DEFAULT_SET_HIDDEN, time_embed: int = 64, activation: str = "mish",
                 offset: bool | str = True, zero_init: bool = False, unet: dict | None = None):
        super().__init__()
        self.action_shape = tuple(action_shape)
        self.slots, self.element_dim = int(slots), int(element_dim)
        width = self.action_shape[0] * self.action_shape[1]
        if not (isinstance(offset, bool) or offset == CODE):
            raise ValueError(f"offset must be true, false or {CODE!r}, got {offset!r}")
        self.offset_kind = "action" if offset is True else ("code" if offset == CODE else None)
        self.use_offset = self.offset_kind is not None
        # ExpertCore.sync_offset_space fills the map into the offset's space: for the action, z_a = scale · z +
        # shift (z's normalized range -> the action normalizer's); for the code, E(a)'s raw values -> z's range
        self.offset_from = 0 if self.use_offset else None
        offset_width = {"action": width, "code": element_dim, None: 0}[self.offset_kind]
        self.register_buffer("offset_scale", torch.ones(offset_width))
        self.register_buffer("offset_shift", torch.zeros(offset_width))
        self._key_encoder: list[nn.Module] = []  # offset: code's E, outside the state dict (the run's normalizers hold it)
        self.time_embedding = TimeEmbedding(time_embed, activation=activation)
        element_in = element_dim + offset_width + time_embed
        act = ACTIVATIONS[activation]
        self.phi = nn.Sequential(nn.Linear(element_in, set_hidden), act(), nn.Linear(set_hidden, set_hidden), act(),
                                 nn.Linear(set_hidden, set_hidden))
        trunk_conditions = [2 * set_hidden + 1, *other_dims]
        if unet is None:
            self.trunk = MLPDenoiser(action_shape, trunk_conditions, hidden=hidden, time_embed=time_embed,
                                     activation=activation, zero_init=zero_init)
        else:  # a temporal UNet over the chunk, the pooled code in its FiLM context
            self.trunk = UNetDenoiser(action_shape, trunk_conditions, time_embed=time_embed, activation=activation,
                                      zero_init=zero_init, **unet)

    def set_offset_space(self, condition_normalizer, action_normalizer) -> None:
        """``offset: true``: map z from the set's element range to the action normalizer's (repeated per
        waypoint). ``offset: code``: map a raw code E(a) into the set's element range."""
        if self.offset_kind == "action":
            set_offset_map(self, condition_normalizer, action_normalizer)
        elif self.offset_kind == "code":
            low, high = condition_normalizer.low, condition_normalizer.high
            with torch.no_grad():  # c = 2 (E(a) − low) / (high − low) − 1
                self.offset_scale.copy_(2 / (high - low))
                self.offset_shift.copy_(-2 * low / (high - low) - 1)

    @property
    def needs_key_encoder(self) -> bool:
        return self.offset_kind == "code"

    def attach_key_encoder(self, encoder: nn.Module) -> None:
        """``offset: code``: the run's key encoder E (frozen; it reads the chunk normalized by the action bounds,
        as the noisy chunk a^k is here). Kept outside this module's state dict: the run's normalizers save it."""
        if encoder.chunk_dim != self.action_shape[0] * self.action_shape[1] or encoder.dim != self.element_dim:
            raise ValueError(f"the key encoder maps {encoder.chunk_dim} values to {encoder.dim}; this expert's "
                             f"chunks have {self.action_shape[0] * self.action_shape[1]} and its set elements "
                             f"{self.element_dim}")
        self._key_encoder[:] = [encoder]

    def code_of(self, noisy_action: torch.Tensor) -> torch.Tensor:
        """E(a^k) [B, d_z] in the set's element range (``offset: code``)."""
        if not self._key_encoder:
            raise RuntimeError("offset: code needs the run's key encoder: attach_key_encoder(normalizers.key_encoder)")
        encoder = self._key_encoder[0]
        if next(encoder.parameters()).device != noisy_action.device:
            encoder.to(noisy_action.device)
        # E's own chunk normalizer is the action bounds' (fit_key_encoder), so a^k is already in its input range
        raw = encoder.net(noisy_action.reshape(noisy_action.shape[0], -1))
        return raw * self.offset_scale + self.offset_shift

    def pooled(self, noisy_action: torch.Tensor, t: torch.Tensor, members: torch.Tensor,
               mask: torch.Tensor) -> torch.Tensor:
        """[max_i φ_i, mean_i φ_i, N/N_max] over the filled slots: ``[B, 2·set_hidden + 1]``.

        φ runs on the filled slots only (a memory of N_max = 30 slots holds 12 on average in BP's training
        sets), and φ's first layer takes the time embedding's share once per row: W [z, a − z, emb] + b =
        W_z [z, a − z] + (W_emb emb + b), the same parameters as one layer over the concatenation.

        Rows are gathered with ``index_select``, whose gradient (``index_add``) sums in a fixed order on the CPU:
        the gradient of ``x[row]`` is an ``index_put_(accumulate=True)``, which PyTorch documents as
        nondeterministic on CPU tensors (its threads add into shared rows in any order; two trainings then
        differ at the last float bit, in the recovery expert's Adam moments and, over steps, its weights).
        """
        batch = noisy_action.shape[0]
        z = members.reshape(batch, self.slots, self.element_dim)
        filled = mask.reshape(batch, self.slots) > 0
        row, slot = filled.nonzero(as_tuple=True)
        element = z[row, slot]  # [M, d_z]: the filled slots, row-major
        if self.offset_kind == "action":
            z_action = element * self.offset_scale + self.offset_shift
            element = torch.cat([element, noisy_action.reshape(batch, -1).index_select(0, row) - z_action], dim=-1)
        elif self.offset_kind == "code":
            element = torch.cat([element, self.code_of(noisy_action).index_select(0, row) - element], dim=-1)
        first, rest = self.phi[0], self.phi[1:]
        width = element.shape[-1]
        time_part = nn.functional.linear(self.time_embedding(t), first.weight[:, width:], first.bias)  # [B, h]
        code = rest(nn.functional.linear(element, first.weight[:, :width]) + time_part.index_select(0, row))  # [M, h]
        count = filled.sum(1, keepdim=True)
        largest = code.new_zeros(batch, code.shape[-1]).scatter_reduce(
            0, row.unsqueeze(1).expand_as(code), code, "amax", include_self=False)  # an empty set's row stays 0
        mean = code.new_zeros(batch, code.shape[-1]).index_add(0, row, code) / count.clamp(min=1)
        return torch.cat([largest, mean, count.to(code.dtype) / self.slots], dim=-1)

    def forward(self, noisy_action, t, members, mask, *others):
        return self.trunk(noisy_action, t, self.pooled(noisy_action, t, members, mask), *others)


@register_expert("set_mlp")
def build_set_mlp(spec: dict, action_shape: tuple, condition_shapes: dict) -> Expert:
    """Recipe keys: ``conditions`` (``failure_set`` first, then e.g. ``observation``), ``hidden``
    ([256, 256, 256]), ``set_hidden`` (128), ``time_embed`` (64), ``activation`` (mish | silu),
    ``offset`` (true | code | false; true when the key feature is the action chunk), ``zero_init`` (false; with
    ``residual``)."""
    check_spec_keys(spec, ("hidden", "set_hidden", "time_embed", "activation", "offset", "zero_init"),
                    kind="expert type 'set_mlp'")
    return _build_set_expert(spec, action_shape, condition_shapes, "set_mlp",
                             hidden=spec_int_list(spec, "hidden", (256, 256, 256)))


@register_expert("set_unet")
def build_set_unet(spec: dict, action_shape: tuple, condition_shapes: dict) -> Expert:
    """``set_mlp``'s set encoder with a temporal UNet trunk (:mod:`ccdp.experts.unet`) instead of the MLP: the
    chunk is a signal over its waypoints, so neighbouring waypoints cannot be set apart, which an MLP trained
    briefly does (object packing's releases between two baskets). Recipe keys: ``conditions``, ``set_hidden``,
    ``time_embed``, ``activation``, ``offset``, ``zero_init`` as ``set_mlp``; ``down_dims`` ([64, 128]),
    ``kernel_size`` (5), ``n_groups`` (8) as ``unet``."""
    check_spec_keys(spec, ("down_dims", "kernel_size", "n_groups", "set_hidden", "time_embed", "activation",
                           "offset", "zero_init"), kind="expert type 'set_unet'")
    return _build_set_expert(spec, action_shape, condition_shapes, "set_unet", unet=unet_options(spec))


def _build_set_expert(spec: dict, action_shape: tuple, condition_shapes: dict, kind: str, **trunk) -> Expert:
    conditions = [str(c) for c in spec.get("conditions") or []]
    if not conditions or conditions[0] != SET or MASK in conditions:
        raise RecipeError(f"a {kind} expert's conditions start with {SET!r} (the failure memory; its mask is "
                          f"added), got {conditions}", key="conditions")
    if spec.get("condition_dropout") or spec.get("nullable"):
        raise RecipeError(f"a {kind} expert takes no null conditions (an empty set is its 'no failure')",
                          key="condition_dropout")
    slots = int(condition_shapes[MASK][0])
    element_dim = math.prod(condition_shapes[SET]) // slots
    width = action_shape[0] * action_shape[1]
    feature = spec_key_feature(spec)
    offset = spec.get("offset", element_dim == width and feature != LEARNED)
    if not (isinstance(offset, bool) or offset == CODE):
        raise RecipeError(f"must be true, code or false, got {offset!r}", key="offset")
    if offset is True and feature == LEARNED:
        raise RecipeError("offset: true subtracts z from the chunk in the action space, and a learned key feature "
                          "is a code, not an action (offset: code compares them in the code's space)", key="offset")
    if offset is True and element_dim != width:
        raise RecipeError(f"offset needs a key feature of L·D = {width} values (the action chunk's), the failure "
                          f"memory holds {element_dim}", key="offset")
    if offset == CODE and feature != LEARNED:
        raise RecipeError(f"offset: code reads the learned key feature's encoder; this expert's recovery data has "
                          f"feature {feature!r} (failures.feature: learned)", key="offset")
    others = conditions[1:]
    net = SetDenoiser(action_shape, slots, element_dim, [math.prod(condition_shapes[c]) for c in others],
                      set_hidden=spec_int(spec, "set_hidden", DEFAULT_SET_HIDDEN),
                      time_embed=spec_int(spec, "time_embed", 64),
                      activation=spec_choice(spec, "activation", "mish", ACTIVATIONS), offset=offset,
                      zero_init=spec_bool(spec, "zero_init", False), **trunk)
    expert = Expert(net, [SET, MASK, *others], condition_shapes=condition_shapes, nullable=False,
                    action_shape=action_shape)
    expert.core.normalizers[SET] = SetNormalizer(slots, element_dim)
    expert.core.normalizers[MASK] = MaskNormalizer(slots)
    return expert
