"""Fused evaluation of the experts that share one network.

Views of one nullable network (``{from: net, conditions: [...]}`` in a recipe, e.g. the prior =
the network with every condition null, the state expert, the recovery expert) differ only in
their inputs. At batch 1 a step then pays one network call per view, and the network's weights
are read once per call. :class:`SharedNetworks` evaluates every view of one network in ONE call
instead: before a composed-ε evaluation it lists where each view is needed (the root batch, or the
members of a ``foreach``: all recorded failures together), stacks those rows (each view's
conditions present, the others nulled through the null mask, exactly the inputs the view alone
would get) and splits the result back into the scopes' caches. A foreach over N failures and
its prior then cost one call of 1 + N + … rows.

Each row gets the inputs it would get alone; only the matrix products' batch size changes, which
can change the last bits of a row's result (a BLAS picks its kernel by size), not the formula.
Experts outside such groups (separate networks, or a custom ``predict``) are evaluated as before;
``compose(..., fuse=False)`` turns fusing off.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch
from torch import nn

from ccdp.composers.graph import ExpertNode, Node
from ccdp.composers.scope import ACTION, TIMESTEP, Scope, member_scope


class SharedNetworks:
    """The groups of a graph's experts that share one core, and their stacked evaluation.

    Args:
        cores: expert name -> (its ExpertCore, the expert), for the experts whose ``predict`` is the
            plain one (see ``compose._plain_predict``); only cores used by two experts or more form a group.
    """

    def __init__(self, cores: Mapping[str, tuple[nn.Module, nn.Module]]):
        by_core: dict[int, list[str]] = {}
        for name, (core, _) in cores.items():
            by_core.setdefault(id(core), []).append(name)
        self.grouped = {name: names[0] for names in by_core.values() if len(names) > 1 for name in names}
        self.cores = {name: cores[name] for name in self.grouped}

    def __bool__(self) -> bool:
        return bool(self.grouped)

    def prefetch(self, graph: Node, root: Scope, predict_sqnorm) -> None:
        """Evaluate every grouped expert wherever ``graph`` will need it, one call per shared core, into
        the scopes' caches (``scope.cache[name] = (ε, ‖ε‖²)``, as ``_GraphEps.expert_eps`` keeps them)."""
        needed: dict[tuple[str, int], tuple[str, Scope]] = {}
        self._collect(graph, root, needed)
        groups: dict[str, list[tuple[str, Scope]]] = {}
        for name, scope in needed.values():
            groups.setdefault(self.grouped[name], []).append((name, scope))
        for members in groups.values():
            core = self.cores[members[0][0]][0]
            if len(members) < 2 or core.residual_base is not None:
                continue  # nothing to stack, or a residual base (evaluated on its own inputs): the plain path
            self._stacked(core, members, predict_sqnorm)

    def _collect(self, node: Node, scope: Scope, needed: dict) -> None:
        if isinstance(node, ExpertNode):
            if node.name in self.grouped:
                home = scope.home(self.cores[node.name][1].conditions)
                if node.name not in home.cache:
                    needed.setdefault((node.name, id(home)), (node.name, home))
            return
        self._collect(node.base, scope, needed)
        for term in node.terms:
            if term.foreach is None:
                self._collect(term.node, scope, needed)
                continue
            found = member_scope(scope, term.foreach)
            if found is not None:
                self._collect(term.node, found[0], needed)

    def _stacked(self, core: nn.Module, members: list[tuple[str, Scope]], predict_sqnorm) -> None:
        sizes = [scope.rows() for _, scope in members]
        action = torch.cat([scope.get(ACTION) for _, scope in members])
        t = torch.cat([scope.get(TIMESTEP).reshape(n) for (_, scope), n in zip(members, sizes)])
        conditions, null_mask = {}, {}
        for c in core.conditions:
            values = [scope.get(("condition", c)) if c in self.cores[name][1].conditions else None
                      for name, scope in members]
            present = next((v for v in values if v is not None), None)
            if present is None:
                continue  # null in every row (a condition left out is null)
            missing = [v is None for v in values]
            if any(missing) and not core.nullable:
                return  # a view of a non-nullable net lacks a condition: the plain path raises for it
            if any(missing):  # zeros as placeholders, nulled by the mask: the inputs a view alone gets
                width = present.reshape(present.shape[0], -1).shape[1]
                values = [present.new_zeros(n, width) if v is None else v for v, n in zip(values, sizes)]
                null_mask[c] = torch.cat([torch.full((n,), m, dtype=torch.bool, device=action.device)
                                          for m, n in zip(missing, sizes)])
            conditions[c] = torch.cat([v.reshape(n, -1) for v, n in zip(values, sizes)])
        eps = core.predict(action, t, conditions, null_mask or None, self.cores[members[0][0]][1].name)
        sqnorm = predict_sqnorm(eps)
        for (name, scope), part, q in zip(members, eps.split(sizes), sqnorm.split(sizes)):
            scope.cache[name] = (part, q)
