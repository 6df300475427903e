"""Compiles an expert graph to ONE TensorDictModule writing the composed ε.

    ε̂(a^k, k) = ε_base + Σ_terms s·w·(ε_term − ε_base)        s = +1 (and), −1 (not)

Evaluation, per call (one denoising step):

- Each distinct expert is evaluated once, however often the graph names it.
- A ``foreach: failures`` term is ONE batched call over the valid members
  (the (b, i) with ``failures.mask[b, i]``): the noisy action, timestep and other
  conditions of element b are gathered for each of its members, the expert's
  ``failure`` condition is bound to ``failures.features[b, i]``, and the
  differences are scattered back and summed (or averaged) per element. Masked
  members are never evaluated, so they contribute exactly nothing. Experts of a
  foreach sub-graph that do not read ``failure`` are evaluated once, at the
  outer batch, and gathered.
- Experts that are views of one network (the prior, state and recovery views of a
  shared denoiser) are evaluated in ONE stacked call per step, the foreach members
  included (:mod:`ccdp.composers.fused`; ``fuse=False`` evaluates each alone).
- A lone expert (DP's ``graph: policy``) is called directly, and the module reads
  and writes the TensorDict through :mod:`ccdp.tdio` (per-step cost).
- Non-finite guard (``nonfinite="base"``, the default): where a term's ε is not
  finite for a batch element (or failure member), that element uses the base ε
  for that term, i.e. the term contributes 0 there. ``nonfinite="propagate"``
  turns the guard off.
- A missing ``failures`` entry in the tensordict means no failures.

Beside ε̂ = Σ_i γ_i ε_i (γ_base = 1 − Σ of the other coefficients) the module
writes ``keys.EPS_MIX_SQNORM`` = Σ_i γ_i ‖ε_i‖² per row [B], computed with the
same coefficients, nesting and foreach scatter as ε̂ (no extra network call):
the SMC corrector's Feynman–Kac weights need it (ccdp/diffusion/correctors.py).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from typing import Any, Iterator

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torch import nn

from ccdp import keys, tdio
from ccdp.composers.fused import SharedNetworks
from ccdp.composers.graph import Composition, ExpertNode, Node, Term, parse_graph
from ccdp.composers.scope import ACTION, FOREACH_SETS, TIMESTEP, ForeachSet, Scope, member_scope  # noqa: F401
from ccdp.composers.weights import ConstantWeight, WeightContext
from ccdp.errors import RecipeError
from ccdp.experts.base import Expert, ExpertView

NONFINITE = ("base", "propagate")


_HAS_FAILURE = ("has_failure",)  # a scope-cache entry; expert names are plain strings


class _GraphEps(nn.Module):
    """The composed ε as a function of the tensors at ``in_keys`` (see :class:`ComposedEps`)."""

    def __init__(
        self,
        graph: Node,
        experts: Mapping[str, nn.Module],
        input_names: list,
        num_train_steps: int | None,
        nonfinite: str,
        fuse: bool = True,
    ):
        super().__init__()
        self.graph = graph
        self.names = list(experts)
        self.expert_list = nn.ModuleList(experts.values())  # a list: any expert name is allowed
        self.index = {name: i for i, name in enumerate(self.names)}
        # name -> the ExpertCore its predict calls, where the expert's class keeps Expert's / ExpertView's predict
        # (the composer hands it exactly the expert's conditions, so the view's filtering is a no-op)
        self.cores = {name: (expert.core, expert) for name, expert in experts.items() if _plain_predict(expert)}
        self.shared = SharedNetworks(self.cores) if fuse else None  # views of one net: one stacked call
        self.input_names = input_names
        self.num_train_steps = num_train_steps
        self.nonfinite = nonfinite

    def expert(self, name: str) -> nn.Module:
        return self.expert_list[self.index[name]]

    def predict(self, name: str, noisy_action, t, conditions: dict) -> torch.Tensor:
        """Expert ``name``'s ε for exactly its conditions (straight through its core when its predict is the plain one)."""
        direct = self.cores.get(name)
        if direct is None:
            return self.expert(name).predict(noisy_action, t, conditions)
        core, expert = direct
        return core.predict(noisy_action, t, conditions, None, expert.name)

    def forward(self, *tensors: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
        """-> (ε̂ [B, L, D], Σ_i γ_i ‖ε_i‖² [B])."""
        if isinstance(self.graph, ExpertNode):  # a lone expert (DP): its ε, without the scope machinery
            conditions = {name[1]: value for name, value in zip(self.input_names[2:], tensors[2:])}
            eps = self.predict(self.names[0], tensors[0], tensors[1], conditions)
            return eps, _sqnorm(eps)
        values = dict(zip(self.input_names, tensors))
        root = Scope(values)
        if self.shared:
            self.shared.prefetch(self.graph, root, _sqnorm)
        return self.node_eps(self.graph, root)

    # -- evaluation: every value is a pair (ε [B, ...], Σγ‖ε‖² [B]) ---------------------------------

    def node_eps(self, node: Node, scope: Scope) -> tuple[torch.Tensor, torch.Tensor]:
        if isinstance(node, ExpertNode):
            return self.expert_eps(node.name, scope)
        base, base_q = self.node_eps(node.base, scope)
        out, out_q = base, base_q
        for term in node.terms:
            if term.foreach is None:
                eps, q = self.node_eps(term.node, scope)
                diff, finite = self.guard(eps - base, with_mask=True)
                diff_q = _keep(q - base_q, finite)
            else:
                diff, diff_q = self.foreach_diff(term, scope, base, base_q)
            factor = self.factor(term, scope, base, diff)
            out, out_q = out + _times(diff, factor), out_q + _times(diff_q, factor)
        return out, out_q

    def expert_eps(self, name: str, scope: Scope) -> tuple[torch.Tensor, torch.Tensor]:
        if name in scope.cache:
            return scope.cache[name]
        expert = self.expert(name)
        if scope.parent is not None and not scope.bound.intersection(("condition", c) for c in expert.conditions):
            eps, q = self.expert_eps(name, scope.parent)
            value = eps[scope.index], q[scope.index]
        else:
            conditions = {c: scope.get(("condition", c)) for c in expert.conditions}
            eps = self.predict(name, scope.get(ACTION), scope.get(TIMESTEP), conditions)
            value = eps, _sqnorm(eps)
        scope.cache[name] = value
        return value

    def foreach_diff(self, term: Term, scope: Scope, base: torch.Tensor, base_q: torch.Tensor):
        """Σ_i (ε_term(z_i) − ε_base) over the valid members i, per element: one batched call (and its Σγ‖ε‖²)."""
        found = member_scope(scope, term.foreach)
        if found is None:
            return torch.zeros_like(base), torch.zeros_like(base_q)
        members, rows, batch, _ = found
        member_eps, member_q = self.node_eps(term.node, members)
        diff, finite = self.guard(member_eps - base[rows], with_mask=True)
        total = torch.zeros_like(base).index_add_(0, rows, diff)
        total_q = torch.zeros_like(base_q).index_add_(0, rows, _keep(member_q - base_q[rows], finite))
        if term.reduce == "mean":  # divide by the members that contributed: valid (mask) and finite
            contributed = finite.to(total.dtype) if finite is not None else total.new_ones(rows.shape[0])
            count = total.new_zeros(batch).index_add_(0, rows, contributed).clamp(min=1)
            total, total_q = _times(total, 1.0 / count), total_q / count
        return total, total_q

    def factor(self, term: Term, scope: Scope, base: torch.Tensor, diff: torch.Tensor) -> float | torch.Tensor:
        """s·w: a number, or [B] where the weight varies per batch element (an adaptive weight reads ε_base and
        the term's difference ``diff``)."""
        if isinstance(term.weight, ConstantWeight):
            return term.sign * term.weight.weight
        has_failure = self.has_failure(scope) if term.weight.needs_failures else None
        eps = (base, diff) if term.weight.needs_eps else (None, None)
        weight = term.weight.value(WeightContext(scope.get(TIMESTEP), has_failure, self.num_train_steps, *eps))
        return term.sign * weight

    def has_failure(self, scope: Scope) -> torch.Tensor | None:
        """[B] bool: whether each element of ``scope`` has at least one valid failure."""
        if _HAS_FAILURE not in scope.cache:
            if scope.parent is None:
                mask = scope.get(("set", "failures", "mask"))
                value = None if mask is None else mask.to(torch.bool).any(dim=-1)
            else:
                outer = self.has_failure(scope.parent)
                value = None if outer is None else outer[scope.index]
            scope.cache[_HAS_FAILURE] = value
        return scope.cache[_HAS_FAILURE]

    def guard(self, diff: torch.Tensor, with_mask: bool = False):
        """Zero (= use the base) for the batch elements where ``diff`` is not finite.

        ``with_mask``: also return which elements were kept ([B] bool; None when all were)."""
        if self.nonfinite == "propagate" or (diff.device.type == "cpu" and math.isfinite(diff.sum().item())):
            return (diff, None) if with_mask else diff  # the common case in one reduction (NaN/inf -> non-finite)
        finite = torch.isfinite(diff).flatten(1).all(dim=1)
        out = torch.where(finite.reshape(-1, *(1,) * (diff.ndim - 1)), diff, diff.new_zeros(()))
        return (out, finite) if with_mask else out


def _sqnorm(eps: torch.Tensor) -> torch.Tensor:
    """‖ε‖² per row [B] (two ops; the same bits as ``eps.square().flatten(1).sum(1)``, which takes three)."""
    return (eps * eps).sum(_ROW_DIMS.get(eps.dim()) or tuple(range(1, eps.dim())))


_ROW_DIMS = {2: (1,), 3: (1, 2)}


def _plain_predict(expert: nn.Module) -> bool:
    """Whether ``expert.predict`` is Expert's or ExpertView's own (not a subclass's override)."""
    return (isinstance(expert, Expert) and type(expert).predict is Expert.predict) or (
        isinstance(expert, ExpertView) and type(expert).predict is ExpertView.predict)


def _times(value: torch.Tensor, factor: float | torch.Tensor) -> torch.Tensor:
    """``value`` [B, ...] × ``factor`` (a number or [B])."""
    if not isinstance(factor, torch.Tensor):
        return value if factor == 1.0 else value * factor
    return value * factor.to(value.dtype).reshape(-1, *(1,) * (value.ndim - 1))


def _keep(value: torch.Tensor, finite: torch.Tensor | None) -> torch.Tensor:
    """``value`` [B] zeroed where the guard replaced the term by the base (``finite`` False)."""
    return value if finite is None else torch.where(finite, value, value.new_zeros(()))


class ComposedEps(TensorDictModule):
    """The composed ε̂ of an expert graph, as one TensorDictModule.

    Reads ``keys.NOISY_ACTION``, ``keys.TIMESTEP``, the condition keys its experts
    read (outside ``foreach``), and ``keys.FAILURE_FEATURES`` / ``keys.FAILURE_MASK``
    when a term needs them; writes ``keys.EPS`` and ``keys.EPS_MIX_SQNORM``.

    Attributes:
        graph: the parsed root node.
        experts: name -> expert, for the experts the graph uses.
    """

    module: _GraphEps

    def __init__(self, graph_eps: _GraphEps, in_keys: list):
        super().__init__(graph_eps, in_keys=in_keys, out_keys=[keys.EPS, keys.EPS_MIX_SQNORM])
        # a lone plain expert (DP): (its name in the graph, the condition names, their keys), called straight from td
        lone = isinstance(graph_eps.graph, ExpertNode) and graph_eps.names[0] in graph_eps.cores
        self.lone = (graph_eps.names[0], [name[1] for name in graph_eps.input_names[2:]], in_keys[2:]) if lone else None

    def forward(self, *args, **kwargs) -> TensorDictBase:
        """TensorDictModule's call (a missing input is None), with its per-call dispatch skipped in the
        plain case (one TensorDict in, nothing else): a sampler calls this once per denoising step."""
        if len(args) != 1 or kwargs or not isinstance(args[0], TensorDictBase):
            return super().forward(*args, **kwargs)
        tensordict = args[0]
        if self.lone is not None:
            name, conditions, condition_keys = self.lone
            core, expert = self.module.cores[name]
            eps = core.predict(tdio.get(tensordict, keys.NOISY_ACTION), tdio.get(tensordict, keys.TIMESTEP),
                               {c: tdio.get(tensordict, key) for c, key in zip(conditions, condition_keys)},
                               None, expert.name)
            mix = _sqnorm(eps)
        else:
            eps, mix = self.module.forward(*[tdio.get(tensordict, key) for key in self.in_keys])
        tdio.put(tensordict, keys.EPS, eps)
        return tdio.put(tensordict, keys.EPS_MIX_SQNORM, mix)

    @property
    def graph(self) -> Node:
        return self.module.graph

    @property
    def experts(self) -> dict[str, nn.Module]:
        return {name: self.module.expert(name) for name in self.module.names}

    def formula(self) -> str:
        return self.graph.formula()

    def eps_from(self, td: TensorDictBase) -> torch.Tensor:
        """The composed ε for ``td`` without writing it."""
        return self.module(*[td.get(key, None) for key in self.in_keys])[0]

    def __repr__(self) -> str:
        return f"ComposedEps({self.formula()!r}, in_keys={self.in_keys})"


def compose(
    graph: Any,
    experts: Mapping[str, nn.Module],
    *,
    num_train_steps: int | None = None,
    nonfinite: str = "base",
    fuse: bool = True,
) -> ComposedEps:
    """Compiles ``graph`` (a graph spec or a parsed node) over ``experts``.

    Args:
        graph: ``"policy"``, ``{"base": ..., "terms": [...]}``, or a node from :func:`parse_graph`.
        experts: name -> :class:`~ccdp.experts.Expert` / :class:`~ccdp.experts.ExpertView`.
        num_train_steps: T, the experts' number of training diffusion steps; needed by schedule weights.
        nonfinite: ``"base"`` (guard, default) or ``"propagate"``; see the module docstring.
        fuse: evaluate the experts that share one network (views) in one stacked call per step
            (:mod:`ccdp.composers.fused`); False evaluates each on its own.

    Raises:
        RecipeError: with the key relative to the graph.
    """
    if nonfinite not in NONFINITE:
        raise ValueError(f"nonfinite must be one of {NONFINITE}, got {nonfinite!r}")
    node = graph if isinstance(graph, (ExpertNode, Composition)) else parse_graph(graph, experts, FOREACH_SETS)
    used = list(dict.fromkeys(node.experts()))
    missing = [name for name in used if name not in experts]
    if missing:
        raise RecipeError(f"unknown expert {missing[0]!r} (known: {', '.join(experts)})")
    used_experts = {name: experts[name] for name in used}

    condition_keys: dict[str, Any] = {}
    sets: set[str] = set()
    needs_failure_mask = False
    negated = False
    for path, term, bound in _walk(node):
        if term is None:
            expert = used_experts[path]
            for c in expert.conditions:
                if c not in bound:
                    key = expert.condition_keys[c]
                    if condition_keys.setdefault(c, key) != key:
                        raise ValueError(f"condition {c!r} is read from two keys: {condition_keys[c]!r} and {key!r}")
            continue
        negated |= term.op == "not"
        needs_failure_mask |= term.weight.needs_failures
        if term.weight.needs_num_train_steps and num_train_steps is None:
            raise RecipeError(
                "a schedule weight needs the number of training diffusion steps T: pass "
                "compose(..., num_train_steps=T)",
                key=f"{path}.weight",
            )
        if term.foreach is not None:
            sets.add(term.foreach)
            condition = FOREACH_SETS[term.foreach].condition
            if not any(condition in used_experts[name].conditions for name in term.node.experts()):
                raise RecipeError(
                    f"foreach {term.foreach!r} binds the {condition!r} condition, which no expert of this "
                    "term takes",
                    key=f"{path}.foreach",
                )
    if negated:
        warnings.warn(
            "a NOT term (op: not) is experimental: negative guidance is unstable (Liu et al. 2022); "
            "keep x0 clipping and the finite guard on",
            UserWarning,
            stacklevel=2,
        )
    if needs_failure_mask:
        sets.add("failures")

    in_keys: list = [keys.NOISY_ACTION, keys.TIMESTEP]
    input_names: list = [ACTION, TIMESTEP]
    for c, key in condition_keys.items():
        in_keys.append(key)
        input_names.append(("condition", c))
    for name in sorted(sets):
        members = FOREACH_SETS[name]
        in_keys += [members.features, members.mask]
        input_names += [("set", name, "features"), ("set", name, "mask")]
    return ComposedEps(_GraphEps(node, used_experts, input_names, num_train_steps, nonfinite, fuse), in_keys)


def _walk(node: Node, path: str = "", bound: frozenset = frozenset()) -> Iterator[tuple[str, Term | None, frozenset]]:
    """(path, term, bound conditions) for every term, and (expert name, None, bound) for every leaf."""
    if isinstance(node, ExpertNode):
        yield node.name, None, bound
        return
    yield from _walk(node.base, _join(path, "base"), bound)
    for i, term in enumerate(node.terms):
        term_path = f"{_join(path, 'terms')}[{i}]"
        yield term_path, term, bound
        inner = bound | {FOREACH_SETS[term.foreach].condition} if term.foreach else bound
        child_path = f"{term_path}.node" if isinstance(term.node, Composition) else term_path
        yield from _walk(term.node, child_path, inner)


def _join(path: str, name: str) -> str:
    return f"{path}.{name}" if path else name
