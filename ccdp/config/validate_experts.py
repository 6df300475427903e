"""Validation of the ``experts`` section: each expert's type, network, conditions, data sources,
views (``from``) and residual bases, and that every network builds at the task's shapes."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from ccdp.config.checks import (MAX_WIDTH, _describe, gib, machine_memory, mapping, name, number, sequence,
                               train_keys_have_effect)
from ccdp.config.schema import (DATA_SOURCES, EXPERT_KEYS, FAILURE, FAILURE_SET_CONDITION, REGION, TRAIN, VIEW_KEYS,
                                TaskDims, check_section, data_sources)
from ccdp.errors import RecipeError


def validate_experts(spec: Any, dims: TaskDims, out: dict) -> dict[str, dict]:
    experts_spec = mapping(spec, "experts")
    if not experts_spec:
        raise RecipeError("must name at least one expert", key="experts")
    from ccdp.experts import registered_experts

    types = registered_experts()
    experts: dict[str, dict] = {}
    for expert, entry in experts_spec.items():
        key = f"experts.{expert}"
        name(expert, key)
        entry = mapping(entry, key)
        if "from" in entry and "type" in entry:
            raise RecipeError("give either 'type' (a network) or 'from' (a view of one), not both", key=key)
        if "from" in entry:
            experts[expert] = _view(entry, key)
        else:
            experts[expert] = _network(entry, key, types, dims, out["selector"])
    for expert in experts:
        if "from" in experts[expert]:
            _check_view(expert, experts)
        elif "residual" in experts[expert]:
            _check_residual(expert, experts)
    return experts


def _check_residual(expert: str, experts: dict[str, dict]) -> None:
    """``residual: BASE``: the expert learns a correction on top of BASE (frozen), ε = ε_BASE + Δ_θ, so that
    the difference ε − ε_BASE the composer sums is Δ_θ alone (zero where the data agree with BASE)."""
    key = f"experts.{expert}.residual"
    base = experts[expert]["residual"]
    if not isinstance(base, str) or base not in experts:
        raise RecipeError(f"no expert {_describe(base)} (experts: {', '.join(experts)})", key=key)
    spec, base_spec = experts[expert], experts[base]
    if base == expert or "from" in base_spec or "residual" in base_spec:
        raise RecipeError(f"{base!r} must be another network of its own (not a view, not itself residual)", key=key)
    if any(s["source"] != "demos" for s in data_sources(base_spec)):
        raise RecipeError(f"{base!r} must be trained on the demonstrations only (it is frozen first)", key=key)
    if any(s["source"] != "recovery" for s in data_sources(spec)):
        raise RecipeError("a residual expert must learn from recovery data only (trained after its base)", key=key)
    extra = [c for c in base_spec.get("conditions", []) if c not in spec.get("conditions", [])]
    if extra:
        raise RecipeError(f"{base!r} needs condition(s) {', '.join(extra)} that {expert!r} lacks", key=key)


def _conditions(value: Any, key: str) -> list[str]:
    conditions = sequence(value, key)
    for i, condition in enumerate(conditions):
        name(condition, f"{key}[{i}]")
        if condition in conditions[:i]:
            raise RecipeError(f"condition {condition!r} is listed twice", key=f"{key}[{i}]")
    return conditions


def _network(entry: dict, key: str, types: Iterable[str], dims: TaskDims, selector: dict | None) -> dict:
    if "type" not in entry:
        raise RecipeError("is required (or 'from' for a view of a shared network)", key=f"{key}.type")
    kind = entry["type"]
    if not isinstance(kind, str) or kind not in types:
        raise RecipeError(f"unknown expert type {_describe(kind)} (registered: {', '.join(types)})",
                          key=f"{key}.type")
    spec = dict(entry)
    _check_widths(entry, key)
    spec["conditions"] = _conditions(entry.get("conditions", []), f"{key}.conditions")
    for i, condition in enumerate(spec["conditions"]):
        if condition not in dims.conditions:
            raise RecipeError(_missing_condition(condition, dims, selector), key=f"{key}.conditions[{i}]")
    spec["condition_dropout"] = number(0, below=1)(entry.get("condition_dropout", 0.0), f"{key}.condition_dropout")
    train_keys_have_effect(entry.get("train"), f"{key}.train")
    spec["train"] = check_section(entry.get("train"), TRAIN, f"{key}.train", fill=False)
    spec["data"] = _data(entry.get("data", {"source": "demos"}), f"{key}.data", spec["conditions"])
    if "residual" in entry:
        spec["residual"] = name(entry["residual"], f"{key}.residual")
    return spec


def _check_widths(entry: dict, key: str) -> None:
    """Every integer of a network's own options (hidden widths, embedding sizes, ...) is <= MAX_WIDTH: larger
    layers cannot be held (the parameter estimate of :func:`check_architectures` then covers their product)."""
    for option, value in entry.items():
        if option in EXPERT_KEYS:
            continue
        items = list(enumerate(value)) if isinstance(value, (list, tuple)) else [(None, value)]
        for i, item in items:
            if isinstance(item, int) and not isinstance(item, bool) and item > MAX_WIDTH:
                where = f"{key}.{option}" + ("" if i is None else f"[{i}]")
                raise RecipeError(f"must be <= {MAX_WIDTH}, got {item}", key=where)


def _largest_option(entry: dict) -> str | None:
    """The network option with the largest integer (the likeliest cause of a too large network), if any."""
    sizes = {option: max((v for v in (value if isinstance(value, (list, tuple)) else [value])
                          if isinstance(v, int) and not isinstance(v, bool)), default=0)
             for option, value in entry.items() if option not in EXPERT_KEYS}
    sizes = {option: size for option, size in sizes.items() if size > 0}
    return max(sizes, key=sizes.get) if sizes else None


def _missing_condition(condition: str, dims: TaskDims, selector: dict | None) -> str:
    from ccdp.keys import CONDITION_KEYS

    if condition == REGION and selector is None:
        return "condition 'region' needs a selector section (DP*)"
    if condition in CONDITION_KEYS:
        return f"condition {condition!r} is not provided by the task for this horizon (provided: " \
               f"{', '.join(dims.conditions)})"
    return f"unknown condition {condition!r} (provided: {', '.join(dims.conditions)})"


def _data(value: Any, key: str, conditions: list[str]) -> dict | list[dict]:
    """DATA := {source: demos} | {source: recovery, ...} | [DATA, ...] (a shared net trained on several)."""
    if isinstance(value, (list, tuple)):
        if not value:
            raise RecipeError("must name at least one data source", key=key)
        return [_data_source(item, f"{key}[{i}]", conditions) for i, item in enumerate(value)]
    return _data_source(value, key, conditions)


def _data_source(value: Any, key: str, conditions: list[str]) -> dict:
    entry = mapping(value, key)
    source = entry.get("source", "demos")
    if source not in DATA_SOURCES:
        raise RecipeError(f"must be one of {', '.join(DATA_SOURCES)}, got {_describe(source)}", key=f"{key}.source")
    if source == "recovery" and FAILURE not in conditions and FAILURE_SET_CONDITION not in conditions:
        raise RecipeError(f"a recovery source needs the expert to have a {FAILURE!r} (or {FAILURE_SET_CONDITION!r}) "
                          "condition", key=f"{key}.source")
    options = check_section({k: v for k, v in entry.items() if k != "source"}, DATA_SOURCES[source], key)
    return {"source": source, **options}


def _view(entry: dict, key: str) -> dict:
    for option in entry:
        if option not in VIEW_KEYS:
            raise RecipeError("a view takes only 'from' and 'conditions'", key=f"{key}.{option}")
    target = name(entry["from"], f"{key}.from")
    view = {"from": target}
    if "conditions" in entry:
        view["conditions"] = _conditions(entry["conditions"], f"{key}.conditions")
    return view


def _check_view(expert: str, experts: dict[str, dict]) -> None:
    """A view names a network (not a view: no chains, no cycles); its conditions ⊆ the network's; the network
    must be nullable (trained with condition dropout) if the view drops a condition."""
    key = f"experts.{expert}"
    chain = [expert]
    while "from" in experts[chain[-1]]:
        target = experts[chain[-1]]["from"]
        if target not in experts:
            raise RecipeError(f"no expert {target!r} to view (experts: {', '.join(experts)})", key=f"{key}.from")
        if target in chain:
            raise RecipeError(f"cycle of views: {' -> '.join(chain + [target])}", key=f"{key}.from")
        chain.append(target)
    if len(chain) > 2:
        raise RecipeError(f"{chain[1]!r} is itself a view; name its network {chain[-1]!r}", key=f"{key}.from")
    network = experts[chain[1]]
    view = experts[expert]
    view.setdefault("conditions", list(network["conditions"]))
    for i, condition in enumerate(view["conditions"]):
        if condition not in network["conditions"]:
            raise RecipeError(f"{condition!r} is not a condition of {chain[1]!r} (its conditions: "
                              f"[{', '.join(network['conditions'])}])", key=f"{key}.conditions[{i}]")
    nullable = network["condition_dropout"] > 0 or network.get("nullable") is True
    if set(view["conditions"]) != set(network["conditions"]) and not nullable:
        raise RecipeError(f"{chain[1]!r} is not nullable: its conditions can be dropped only if it is trained "
                          f"with condition dropout (set experts.{chain[1]}.condition_dropout > 0)", key=f"{key}.from")


def check_architectures(experts: dict[str, dict], dims: TaskDims, horizon: dict) -> None:
    """Build every expert on the meta device (no memory, no time) so that architecture options are checked now.

    Only :class:`RecipeError` counts: a factory that cannot run on the meta device is checked when it is built
    for training.
    """
    import torch

    from ccdp.experts import build_experts

    shapes = {condition: (dim,) for condition, dim in dims.conditions.items()}
    try:
        with torch.device("meta"):
            built = build_experts(experts, action_shape=(horizon["predict"], dims.action_dim), condition_shapes=shapes)
    except RecipeError as error:
        raise error.located(prefix="experts") from None
    except Exception:  # noqa: BLE001 - meta-device limits of a user's factory are not recipe errors
        return
    _check_parameters(built, experts)


#: bytes per parameter while a network trains: float32 weights, gradients, Adam's two moments, the EMA copy
TRAINING_BYTES_PER_PARAMETER = 4 * 5


def _check_parameters(built: dict, experts: dict[str, dict]) -> None:
    """A network whose training state (:data:`TRAINING_BYTES_PER_PARAMETER` per parameter) would take more than
    half of this machine's memory is refused, naming its largest option."""
    budget = machine_memory() // 2
    for network, module in built.items():
        parameters = getattr(module, "parameters", None)
        if network not in experts or "from" in experts[network] or not callable(parameters):
            continue
        count = sum(p.numel() for p in parameters())
        need = count * TRAINING_BYTES_PER_PARAMETER
        if need > budget:
            option = _largest_option(experts[network])
            raise RecipeError(f"too large for this machine: {count} parameters need {gib(need)} to train "
                              f"(weights, gradients, Adam, EMA), more than half its memory ({gib(budget)})",
                              key=f"experts.{network}" + (f".{option}" if option else ""))
