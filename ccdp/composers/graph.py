"""Expert graphs: parsing, validation and the formula.

Grammar::

    node   := NAME | {expert: NAME} | {base: node, terms: [term, ...]}
    term   := (NAME | {expert: NAME} | {node: node}) with
              weight: weight = 1.0,  op: and | not = and,  foreach: SET (optional),
              reduce: sum | mean = sum
    weight := number | {value: number, after_failure: number} | {schedule: NAME, ...}
              | {adaptive: NAME, weight: weight, ...}

and ε(node) = ε(base) + Σ_terms s·w·(ε(term) − ε(base)), s = +1 (and) or −1 (not).
A ``foreach: failures`` term sums (or averages) the term over the recorded
failures z_i, binding the ``failure`` condition of its experts to z_i.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Union

from ccdp.composers.weights import ConstantWeight, Weight, parse_weight
from ccdp.errors import RecipeError

OPS = {"and": 1.0, "not": -1.0}
REDUCES = ("sum", "mean")
NODE_KEYS = ("base", "terms")
TERM_KEYS = ("expert", "node", "weight", "op", "foreach", "reduce")


@dataclass(frozen=True)
class ExpertNode:
    """A leaf: the ε of one named expert."""

    name: str

    def experts(self) -> Iterator[str]:
        yield self.name

    def terms_iter(self) -> Iterator["Term"]:
        return iter(())

    def formula(self) -> str:
        return f"ε = {self.expression()}"

    def expression(self) -> str:
        return self.name


@dataclass(frozen=True)
class Term:
    """One ``s·w·(ε(node) − ε(base))`` of a composition, possibly summed over a set."""

    node: "Node"
    weight: Weight = ConstantWeight(1.0)
    op: str = "and"
    foreach: str | None = None
    reduce: str = "sum"

    @property
    def sign(self) -> float:
        return OPS[self.op]


@dataclass(frozen=True)
class Composition:
    """ε = ε(base) + Σ s·w·(ε(term) − ε(base))."""

    base: "Node"
    terms: tuple[Term, ...]

    def experts(self) -> Iterator[str]:
        yield from self.base.experts()
        for term in self.terms:
            yield from term.node.experts()

    def terms_iter(self) -> Iterator[Term]:
        """Every term of this node and of the nodes below it."""
        yield from self.base.terms_iter()
        for term in self.terms:
            yield term
            yield from term.node.terms_iter()

    def formula(self) -> str:
        return f"ε = {self.expression(outer=False)}"

    def expression(self, outer: bool = True) -> str:
        base = self.base.expression()
        text = base
        for term in self.terms:
            sign = "−" if term.op == "not" else "+"
            total = ""
            if term.foreach is not None:
                total = f"{'Σ' if term.reduce == 'sum' else 'mean'}_{term.foreach} "
            text += f" {sign} {total}{term.weight.describe()}·({term.node.expression()} − {base})"
        return f"({text})" if outer and self.terms else text


Node = Union[ExpertNode, Composition]


def format_formula(node: Node) -> str:
    """``ε = prior + 1.0·(state − prior) + Σ_failures 2.0·(recovery − prior)``."""
    return node.formula()


def parse_graph(spec: Any, experts: Iterable[str], sets: Iterable[str] = ("failures",)) -> Node:
    """Validates a graph spec and returns its root node.

    Raises :class:`RecipeError` whose ``key`` is the path relative to the graph
    (``terms[1].weight``, ``terms[0].node.terms[2].expert``; ``None`` for the root).
    """
    return _Parser(list(experts), list(sets)).node(spec, None, foreach=None)


class _Parser:
    def __init__(self, experts: Sequence[str], sets: Sequence[str]):
        self.experts = experts
        self.sets = sets
        self.active: set[int] = set()  # ids of the mappings being parsed (cycle check)

    def node(self, spec: Any, key: str | None, foreach: str | None) -> Node:
        if isinstance(spec, str):
            return self.expert(spec, key)
        if not isinstance(spec, Mapping):
            raise RecipeError(f"a node must be an expert name or a mapping, got {spec!r}", key=key)
        if id(spec) in self.active:
            raise RecipeError("the graph refers to itself (a cycle)", key=key)
        self.active.add(id(spec))
        try:
            if "expert" in spec:
                self.known_keys(spec, ("expert",), key, "an expert node")
                return self.expert(spec["expert"], _join(key, "expert"))
            self.known_keys(spec, NODE_KEYS, key, "a node")
            if spec.get("base") in (None, "", {}):
                raise RecipeError("a composition needs a 'base' node", key=_join(key, "base"))
            base = self.node(spec["base"], _join(key, "base"), foreach)
            terms_spec = spec.get("terms")
            if terms_spec is None:
                raise RecipeError("a composition needs a 'terms' list", key=_join(key, "terms"))
            if isinstance(terms_spec, (str, Mapping)) or not isinstance(terms_spec, Sequence):
                raise RecipeError(f"'terms' must be a list, got {terms_spec!r}", key=_join(key, "terms"))
            terms = tuple(
                self.term(t, f"{_join(key, 'terms')}[{i}]", foreach) for i, t in enumerate(terms_spec)
            )
            return Composition(base, terms)
        finally:
            self.active.discard(id(spec))

    def term(self, spec: Any, key: str, foreach: str | None) -> Term:
        if isinstance(spec, str):
            return Term(self.expert(spec, key))
        if not isinstance(spec, Mapping):
            raise RecipeError(f"a term must be an expert name or a mapping, got {spec!r}", key=key)
        if "base" in spec:
            raise RecipeError(
                "a term is an expert name, {expert: NAME} or {node: {base, terms}}; "
                "wrap a composition as 'node: {base: ..., terms: [...]}'",
                key=key,
            )
        self.known_keys(spec, TERM_KEYS, key, "a term")
        targets = [name for name in ("expert", "node") if name in spec]
        if len(targets) != 1:
            raise RecipeError(
                "a term needs exactly one of 'expert: NAME' or 'node: {base, terms}'"
                + (" (got both)" if len(targets) > 1 else ""),
                key=key,
            )
        term_foreach = spec.get("foreach")
        if term_foreach is not None:
            if not isinstance(term_foreach, str) or term_foreach not in self.sets:
                raise RecipeError(
                    f"foreach over unknown set {term_foreach!r} (known: {', '.join(self.sets)})",
                    key=f"{key}.foreach",
                )
            if term_foreach == foreach:
                raise RecipeError(f"foreach {term_foreach!r} inside a foreach over the same set", key=f"{key}.foreach")
        if targets[0] == "expert":
            node: Node = self.expert(spec["expert"], f"{key}.expert")
        else:
            node = self.node(spec["node"], f"{key}.node", term_foreach or foreach)
        op = spec.get("op", "and")
        if op not in OPS:
            raise RecipeError(f"unknown op {op!r} (known: {', '.join(OPS)})", key=f"{key}.op")
        reduce = spec.get("reduce", "sum")
        if reduce not in REDUCES:
            raise RecipeError(f"unknown reduce {reduce!r} (known: {', '.join(REDUCES)})", key=f"{key}.reduce")
        if reduce == "mean" and term_foreach is None:
            raise RecipeError("reduce: mean needs a foreach", key=f"{key}.reduce")
        weight = parse_weight(spec.get("weight", 1.0), f"{key}.weight")
        return Term(node, weight, op, term_foreach, reduce)

    def expert(self, name: Any, key: str | None) -> ExpertNode:
        if not isinstance(name, str) or name not in self.experts:
            known = ", ".join(self.experts) or "none"
            raise RecipeError(f"unknown expert {name!r} (known: {known})", key=key)
        return ExpertNode(name)

    @staticmethod
    def known_keys(spec: Mapping, allowed: Sequence[str], key: str | None, what: str) -> None:
        for name in spec:
            if name not in allowed:
                raise RecipeError(
                    f"unknown key {name!r} in {what} (known: {', '.join(allowed)})", key=_join(key, str(name))
                )


def _join(key: str | None, name: str) -> str:
    return f"{key}.{name}" if key else name
