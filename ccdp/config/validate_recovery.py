"""Validation of the recovery sources (``data: {source: recovery, ...}``): their key feature, prior and state
experts, set sizes and samplers, and that no two networks synthesize each other's data."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from ccdp.config.schema import FAILURE_SET_CONDITION, OBSERVATION, keyed_sources
from ccdp.errors import RecipeError


def _base_expert(graph: Any) -> str | None:
    """The expert at the bottom of the graph's ``base`` chain (the default prior ε_a), if any."""
    while isinstance(graph, Mapping):
        graph = graph.get("base", graph.get("expert"))
    return graph if isinstance(graph, str) else None


def recovery_defaults(experts: dict[str, dict], graph: Any, failures: dict) -> None:
    """Fill ``feature``, ``prior`` and ``state`` of every recovery source and check them; reject cycles of
    networks that synthesize each other's data (a shared network may use views of itself)."""
    observation_only = [e for e, spec in experts.items() if spec.get("conditions") == [OBSERVATION]]
    needs: dict[str, set[str]] = {}
    for network, spec, source, key in keyed_sources(experts):
        if source["source"] != "recovery":
            continue
        feature = source.setdefault("feature", failures["feature"])
        if feature != failures["feature"]:
            raise RecipeError(f"must match failures.feature ({failures['feature']!r}): the failure memory "
                              f"records one key feature, got {feature!r}", key=f"{key}.feature")
        defaults = {"prior": _base_expert(graph),
                    "state": observation_only[0] if len(observation_only) == 1 else None}
        for role in ("prior", "state"):
            if role not in source:
                if defaults[role] is None:
                    why = ("the graph's base is not one expert" if role == "prior" else
                           f"{len(observation_only)} experts are conditioned exactly on [observation]")
                    raise RecipeError(f"name the {role} expert ({why})", key=f"{key}.{role}")
                source[role] = defaults[role]
            if source[role] not in experts:
                raise RecipeError(f"no expert {source[role]!r}", key=f"{key}.{role}")
            if source[role] == network:
                raise RecipeError("an expert cannot synthesize its own training data", key=f"{key}.{role}")
            needs.setdefault(network, set()).add(experts[source[role]].get("from", source[role]))
        _check_set_source(network, spec, source, failures, key)
    _check_acyclic(needs)


def _check_set_source(network: str, spec: dict, source: dict, failures: dict, key: str) -> None:
    """A set-conditioned expert (conditions start with ``failure_set``) learns from sets, ``set_size`` ≥ 1,
    no larger than the memory (``failures.max_failures``), whose size the rows are padded to (``slots``), and
    smaller than a state's ``actions_per_state`` (the members are drawn among them, the answers are the rest)."""
    wants_sets = (spec.get("conditions") or [None])[0] == FAILURE_SET_CONDITION
    if "set_size" not in source:
        if wants_sets:
            raise RecipeError("a set-conditioned expert learns from sets of failures: give set_size",
                              key=f"{key}.set_size")
        return
    if not wants_sets:
        raise RecipeError(f"set_size makes rows for an expert conditioned on {FAILURE_SET_CONDITION!r} first",
                          key=f"{key}.set_size")
    if source["set_size"] > failures["max_failures"]:
        raise RecipeError(f"{source['set_size']} is more than the memory holds (failures.max_failures = "
                          f"{failures['max_failures']})", key=f"{key}.set_size")
    if source["set_size"] >= source["actions_per_state"]:
        raise RecipeError(f"{source['set_size']} leaves no action of a state's {source['actions_per_state']} "
                          "(actions_per_state) to answer the set with: give set_size < actions_per_state",
                          key=f"{key}.set_size")
    source.setdefault("sets_per_state", 8)
    source["slots"] = failures["max_failures"]


def _check_acyclic(needs: dict[str, set[str]]) -> None:
    """Reject cycles between distinct networks in 'is trained on data synthesized by'."""
    done: set[str] = set()

    def visit(network: str, path: list[str]) -> None:
        if network in done:
            return
        for other in sorted(needs.get(network, ())):
            if other == network:
                continue  # a shared network trained on data from views of itself: trained in stages
            if other in path:
                cycle = path[path.index(other):] + [network, other]
                raise RecipeError(f"cycle in recovery data: {' -> '.join(cycle)}", key=f"experts.{network}.data")
            visit(other, path + [network])
        done.add(network)

    for network in sorted(needs):
        visit(network, [])


def check_recovery_samplers(experts: dict[str, dict], schedule) -> None:
    """A recovery source's own ``sampler`` (if any) must be one the recipe's noise schedule can drive."""
    from ccdp.diffusion import build_sampler

    for _, _, source, key in keyed_sources(experts):
        if "sampler" in source:
            try:
                build_sampler(source["sampler"], schedule)
            except RecipeError as error:
                raise RecipeError(error.message, key=f"{key}.sampler" + (error.key or "").removeprefix("sampler")) \
                    from None
