"""Recipes: YAML (read with omegaconf) -> a validated :class:`Recipe`.

A recipe names a task, the horizon (H, L, p of the paper), the experts (the
denoisers ε_a, ε_s, ε_h, ε_z, or views of one shared network), the graph that
composes them (DESIGN.md §5) and the diffusion, sampler, training and
evaluation settings. :func:`load_recipe` reads it, merges the ``quick``
section (``--quick``) and then the ``--set`` dotlist overrides, resolves
interpolations, imports the recipe's ``plugins`` (the only import a recipe can
trigger) and validates everything, so that a bad recipe fails at once with one
:class:`~ccdp.errors.RecipeError` naming the file and the key path, e.g.
``recipes/x.yaml: graph.terms[1].weight: weight must be a finite number, got 'abc'``.

Seeds: the top-level ``seed`` chooses the demonstrations and the evaluation scenarios (``ccdp demos
--recipe``, ``ccdp run``, ``ccdp eval``); ``train.seed`` (default: ``seed``) seeds every expert's
initialization (each expert under its own seed derived from it and the expert's name,
:func:`ccdp.training.expert_seed`), its data order and the recovery-data synthesis — so two training
seeds on the same demonstrations and scenarios differ in their networks only.

Keys mean what they say: ``train.steps`` replaces ``train.epochs``, so giving both (in one ``train``
mapping, after ``--quick`` and ``--set``) is an error naming ``train.epochs``.

Units: ``delta_z`` and ``delta_x`` of a recovery data source are thresholds on
*squared* Euclidean distances, ‖z(a) − z(a^f)‖² > δ_z and ‖x − x^f‖² < δ_x,
measured in the experts' normalized space (paper §IV-C, DESIGN.md §1).
"""

from __future__ import annotations

import copy
import dataclasses
import importlib
import math
import os
import re
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from ccdp.config.checks import (  # one vocabulary of value checks (re-exported here)
    Check, _describe, choice, integer, integer_list, mapping, name, number, sequence, text, resolve_train,
    train_keys_have_effect,
)
from ccdp.errors import CCDPError, RecipeError

__all__ = ["Horizon", "Recipe", "load_recipe", "SECTIONS", "TOP_LEVEL_KEYS"]

FAILURE = "failure"  # the condition bound to each recorded failure's key feature z_i
REGION = "region"  # the DP* region / mode label condition
OBSERVATION = "observation"
FAILURE_SET = "failures"  # the set a ``foreach`` term ranges over
NAME_PATTERN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
MODULE_PATTERN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*")
ABSENT = object()  # an option without a default: checked only when given

# ------------------------------------------------------------------ the schema
# section -> {option: (default or ABSENT, check)}. Unknown options are errors.
TRAIN = {
    "epochs": (100, integer(1, nullable=True)),  # null when steps are given
    "steps": (None, integer(1, nullable=True)),  # optimizer steps; when given, it replaces epochs
    "batch_size": (1024, integer(1)),
    "lr": (1.0e-4, number(above=0)),
    "weight_decay": (1.0e-6, number(0)),
    "ema": (0.995, number(0, below=1)),
    "seed": (None, integer(0, nullable=True)),
}
SECTIONS: dict[str, dict[str, tuple[Any, Check]]] = {
    "horizon": {"history": (ABSENT, integer(0)), "predict": (ABSENT, integer(1)), "execute": (ABSENT, integer(1))},
    "demos": {"episodes": (200, integer(1))},
    # delta_z here: the squared distance within which a new attempt counts as repeating a recorded failure
    "failures": {"feature": ("action", name), "max_failures": (32, integer(1)), "delta_z": (0.3, number(above=0))},
    "train": TRAIN,
    "eval": {"episodes": (100, integer(1)), "max_attempts": (ABSENT, integer(1)), "batch_size": (100, integer(1))},
    "selector": {"type": ("region", choice("region")), "regions": ("labels", choice("labels", "grid")),
                 "bins": ([4, 4], integer_list(1)), "mode": ("uniform", choice("uniform", "frequency"))},
}
RECOVERY = {
    "feature": (ABSENT, name),  # default: failures.feature
    "delta_z": (0.3, number(above=0)),
    "delta_x": (0.05, number(above=0)),
    "states": (1000, integer(1)),
    "actions_per_state": (20, integer(1)),
    "w_s": (0.8, number(0, 1)),
    "state_noise": (0.01, number(0)),
    "mode": ("far", choice("far", "near")),  # near: close pairs, for an experimental `op: not` expert
    "prior": (ABSENT, name),  # default: the graph's base expert
    "state": (ABSENT, name),  # default: the expert conditioned exactly on [observation]
    "sampler": (ABSENT, mapping),  # sampler drawing the candidate actions; default: the recipe's sampler
}
DATA_SOURCES = {"demos": {}, "recovery": RECOVERY}
TOP_LEVEL_KEYS = ("task", "method", "task_args", "seed", "plugins", "horizon", "demos", "experts", "graph", "failures",
                  "selector", "diffusion", "sampler", "train", "eval", "quick")
REQUIRED_KEYS = ("task", "experts", "graph")
EXPERT_KEYS = ("type", "conditions", "condition_dropout", "data", "train", "residual")  # plus the type's own options
VIEW_KEYS = ("from", "conditions")


def check_section(spec: Any, schema: Mapping[str, tuple[Any, Check]], key: str, fill: bool = True) -> dict:
    """Check a mapping against ``schema``; fill defaults (unless ``fill`` is false)."""
    spec = {} if spec is None else mapping(spec, key)
    for option in spec:
        if option not in schema:
            raise RecipeError(f"unknown option (known: {', '.join(schema)})", key=f"{key}.{option}")
    out = {}
    for option, (default, check) in schema.items():
        if option in spec:
            out[option] = check(spec[option], f"{key}.{option}")
        elif fill and default is not ABSENT:
            out[option] = copy.deepcopy(default)
    return out


# -------------------------------------------------------------------- results
@dataclasses.dataclass(frozen=True)
class Horizon:
    """H (history steps kept), L (predicted chunk length), p (executed steps), with 1 <= p <= L."""

    history: int
    predict: int
    execute: int

    def as_dict(self) -> dict[str, int]:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class TaskDims:
    """What the recipe needs from the task for its horizon."""

    action_dim: int
    conditions: dict[str, int]  # condition name -> flat dim (failure included)
    key_features: dict[str, int]


@dataclasses.dataclass
class Recipe:
    """A validated recipe. ``cfg`` is the plain, fully defaulted and resolved nested dict."""

    cfg: dict
    source: str | None
    graph_node: Any  # the parsed graph (a ccdp.composers Node)
    dims: TaskDims = dataclasses.field(repr=False)

    def __repr__(self) -> str:
        return f"Recipe(source={self.source!r}, task={self.task!r}, experts={list(self.experts)})"

    # sections
    @property
    def task(self) -> str:
        return self.cfg["task"]

    @property
    def method(self) -> str | None:
        """The method's name in results (``dp``, ``dp_star``, ``ccdp``); default: the recipe file's stem."""
        return self.cfg["method"]

    @property
    def task_args(self) -> dict:
        return self.cfg["task_args"]

    @property
    def seed(self) -> int:
        return self.cfg["seed"]

    @property
    def horizon(self) -> Horizon:
        return Horizon(**self.cfg["horizon"])

    @property
    def experts(self) -> dict[str, dict]:
        return self.cfg["experts"]

    @property
    def graph(self) -> Any:
        return self.cfg["graph"]

    @property
    def demos(self) -> dict:
        return self.cfg["demos"]

    @property
    def train(self) -> dict:
        return self.cfg["train"]

    @property
    def eval(self) -> dict:
        return self.cfg["eval"]

    @property
    def sampler(self) -> dict:
        return self.cfg["sampler"]

    @property
    def diffusion(self) -> dict:
        return self.cfg["diffusion"]

    @property
    def failures(self) -> dict:
        return self.cfg["failures"]

    @property
    def selector(self) -> dict | None:
        return self.cfg["selector"]

    # experts
    def is_view(self, expert: str) -> bool:
        return "from" in self.experts[expert]

    def networks(self) -> dict[str, dict]:
        """The experts that are networks of their own (a ``type``), not views."""
        return {n: spec for n, spec in self.experts.items() if "from" not in spec}

    def network_of(self, expert: str) -> str:
        """The network an expert evaluates: itself, or the target of its view."""
        return self.experts[expert].get("from", expert)

    def expert_data(self, network: str) -> list[dict]:
        """The datasets a network trains on, as a list (defaults filled)."""
        return data_sources(self.experts[network])

    def expert_train(self, network: str) -> dict:
        """The training settings of one network: the recipe's ``train`` with its own ``train`` over it.

        An expert that gives ``epochs`` (and no ``steps``) trains by epochs even where the recipe's ``train``
        gives ``steps``: its own key means what it says."""
        own = self.experts[network]["train"]
        merged = {**self.train, **own}
        if own.get("epochs") is not None and "steps" not in own:
            merged["steps"] = None
        return merged

    train_for = expert_train

    # shapes
    @property
    def action_shape(self) -> tuple[int, int]:
        """(L, d_a): the predicted action chunk."""
        return (self.horizon.predict, self.dims.action_dim)

    def condition_shapes(self) -> dict[str, tuple[int, ...]]:
        """Flat shape of every condition this recipe can provide (``failure``: the key feature z)."""
        return {condition: (dim,) for condition, dim in self.dims.conditions.items()}

    # text
    def formula(self) -> str:
        return self.graph_node.formula()

    def to_yaml(self) -> str:
        return OmegaConf.to_yaml(OmegaConf.create(self.cfg))

    def save(self, path: str | os.PathLike) -> None:
        """Write the resolved recipe atomically (a temporary file in the same folder, then a rename)."""
        path = Path(path)
        handle, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        try:
            with os.fdopen(handle, "w", encoding="utf-8") as f:
                f.write(self.to_yaml())
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise


# -------------------------------------------------------------------- loading
def load_recipe(source: str | os.PathLike | Mapping, overrides: Sequence[str] = (), quick: bool = False) -> Recipe:
    """Read, merge, resolve and validate a recipe.

    ``source`` is a YAML file path or a mapping. ``quick`` merges the recipe's
    ``quick`` section over it; then ``overrides`` (omegaconf dotlist items
    ``key.path=value``, as given to ``--set``) are applied. Every problem raises
    :class:`RecipeError` naming the file and the key path.
    """
    where = None if isinstance(source, Mapping) else str(source)
    try:
        raw = _read(source)
        cfg = _merge(raw, overrides, quick)
        return _validate(cfg, where)
    except RecipeError as error:
        raise error.located(source=where) from None


def _read(source: str | os.PathLike | Mapping) -> DictConfig:
    if isinstance(source, Mapping):
        try:
            return OmegaConf.create(dict(source))
        except (OmegaConfBaseException, ValueError) as error:
            raise RecipeError(f"not a valid recipe mapping: {_first_line(error)}") from None
    path = Path(source)
    if not path.is_file():
        raise RecipeError("no such recipe file", source=str(source))
    try:
        loaded = OmegaConf.load(path)
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        problem = getattr(error, "problem", None) or _first_line(error)
        where = f"line {mark.line + 1}" if mark is not None else None
        raise RecipeError(f"YAML syntax error: {problem}", key=where) from None
    except (OSError, UnicodeDecodeError, OmegaConfBaseException) as error:
        raise RecipeError(f"cannot read the recipe: {_first_line(error)}") from None
    if not isinstance(loaded, DictConfig):
        raise RecipeError(f"a recipe must be a mapping of sections, got a {type(loaded).__name__}")
    return loaded


def _merge(cfg: DictConfig, overrides: Sequence[str], quick: bool) -> dict:
    """Apply ``quick`` then the dotlist ``overrides``; resolve interpolations into a plain dict."""
    if quick and cfg.get("quick") is not None:
        if not isinstance(cfg.quick, DictConfig):
            raise RecipeError("must be a mapping of sections to merge over the recipe", key="quick")
        partial = cfg.quick
        base = OmegaConf.masked_copy(cfg, [k for k in cfg if k != "quick"])
        try:
            cfg = OmegaConf.merge(base, partial)
        except (OmegaConfBaseException, TypeError, ValueError) as error:
            raise RecipeError(f"cannot merge over the recipe: {_first_line(error)}", key="quick") from None
    for item in overrides:
        _apply_override(cfg, item)
    try:
        plain = OmegaConf.to_container(cfg, resolve=True, throw_on_missing=True)
    except OmegaConfBaseException as error:
        raise RecipeError(_first_line(error), key=getattr(error, "full_key", None) or None) from None
    return plain


def _apply_override(cfg: DictConfig, item: str) -> None:
    key, sep, value = item.partition("=")
    if not sep or not key or any(part == "" for part in key.replace("[", ".[").split(".")):
        raise RecipeError("expected key.path=value", key=f"--set {item}")
    try:
        parsed = OmegaConf.from_dotlist([f"value={value}"])["value"]
        OmegaConf.update(cfg, key, parsed, merge=True)
    except (OmegaConfBaseException, yaml.YAMLError, TypeError, ValueError, IndexError) as error:
        raise RecipeError(f"cannot apply override: {_first_line(error)}", key=f"--set {item}") from None


def _first_line(error: BaseException) -> str:
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    return " ".join(lines[:1]) if lines else type(error).__name__


# ----------------------------------------------------------------- validation
def _validate(cfg: dict, source: str | None) -> Recipe:
    """Check every section of the merged, resolved ``cfg`` and fill the defaults."""
    for key in cfg:
        if key not in TOP_LEVEL_KEYS:
            raise RecipeError(f"unknown section (known: {', '.join(TOP_LEVEL_KEYS)})", key=str(key))
    for key in REQUIRED_KEYS:
        if cfg.get(key) is None:
            raise RecipeError("is required", key=key)

    out: dict[str, Any] = {}
    out["plugins"] = _import_plugins(cfg.get("plugins"))
    out["task"] = text(cfg["task"], "task")
    if "method" not in cfg:  # the method's name in results; default: the file's stem (null: none)
        out["method"] = Path(source).stem if source else None
    else:
        out["method"] = None if cfg["method"] is None else text(cfg["method"], "method")
    info = _task_info(out["task"])
    out["task_args"] = mapping(cfg.get("task_args") or {}, "task_args")
    out["seed"] = integer(0)(cfg.get("seed", 0), "seed")
    out["horizon"] = _horizon(cfg.get("horizon"), info)
    out["demos"] = check_section(cfg.get("demos"), SECTIONS["demos"], "demos")
    out["failures"] = check_section(cfg.get("failures"), SECTIONS["failures"], "failures")
    out["selector"] = None if cfg.get("selector") is None else check_section(
        cfg["selector"], SECTIONS["selector"], "selector")
    dims = _task_dims(info, out)
    out["experts"] = _experts(cfg["experts"], dims, out)
    _check_architectures(out["experts"], dims, out["horizon"])
    graph_node = _graph(cfg["graph"], out["experts"])
    out["graph"] = copy.deepcopy(cfg["graph"])
    _recovery_defaults(out["experts"], out["graph"], out["failures"])
    _check_selector(out)
    out["diffusion"], out["sampler"], schedule = _diffusion(cfg.get("diffusion"), cfg.get("sampler"))
    _check_recovery_samplers(out["experts"], schedule)
    train_keys_have_effect(cfg.get("train"), "train")
    out["train"] = resolve_train(cfg.get("train"), check_section(cfg.get("train"), TRAIN, "train"), "train")
    out["eval"] = check_section(cfg.get("eval"), SECTIONS["eval"], "eval")
    out["eval"].setdefault("max_attempts", info.default_budget)
    if cfg.get("quick") is not None:
        out["quick"] = _check_quick(cfg, source)
    recipe = Recipe(cfg={k: out[k] for k in TOP_LEVEL_KEYS if k in out}, source=source,
                    graph_node=graph_node, dims=dims)
    return recipe


def _import_plugins(plugins: Any) -> list[str]:
    """Import each plugin module (it registers experts, tasks or key features). The only import a recipe triggers."""
    plugins = sequence(plugins or [], "plugins")
    for i, module in enumerate(plugins):
        key = f"plugins[{i}]"
        if not isinstance(module, str) or not MODULE_PATTERN.fullmatch(module):
            raise RecipeError(f"must be a module name such as my_package.experts, got {_describe(module)}", key=key)
        try:
            importlib.import_module(module)
        except CCDPError:
            raise
        except Exception as error:  # a user's module: any failure is bad input, reported in one line
            raise RecipeError(f"cannot import plugin {module!r}: {type(error).__name__}: {_first_line(error)}",
                              key=key) from None
    return plugins


def _task_info(task: str):
    from ccdp.tasks import registered_tasks, task_info

    if task not in registered_tasks():
        raise RecipeError(f"unknown task {task!r} (registered: {', '.join(registered_tasks())})", key="task")
    return task_info(task)


def _horizon(spec: Any, info) -> dict:
    """H, L, p with the task's defaults; 0 <= H, 1 <= p <= L."""
    horizon = check_section(spec, SECTIONS["horizon"], "horizon")
    cls = getattr(info, "cls", None)
    horizon.setdefault("history", getattr(cls, "default_history", 0))
    horizon.setdefault("predict", getattr(cls, "default_predict", 1))
    if "execute" not in horizon:
        horizon["execute"] = min(info.default_execute, horizon["predict"])
    if horizon["execute"] > horizon["predict"]:
        raise RecipeError(f"must be <= horizon.predict ({horizon['predict']}), got {horizon['execute']}",
                          key="horizon.execute")
    return {k: horizon[k] for k in ("history", "predict", "execute")}


def _task_dims(info, out: dict) -> TaskDims:
    """The conditions the task provides for this horizon, plus ``failure`` (z) and a grid selector's ``region``."""
    horizon = out["horizon"]
    conditions = dict(info.conditions(history=horizon["history"], predict=horizon["predict"]))
    key_features = dict(info.key_feature_dims(horizon["predict"]))
    selector = out["selector"]
    if selector is not None and (selector["regions"] == "grid" or info.num_modes):  # a DP* failure: its region
        key_features[REGION] = math.prod(selector["bins"]) if selector["regions"] == "grid" else info.num_modes
    feature = out["failures"]["feature"]
    if feature not in key_features:
        raise RecipeError(f"task {info.name!r} has no key feature {feature!r} (known: {', '.join(key_features)})",
                          key="failures.feature")
    conditions[FAILURE] = key_features[feature]
    if selector is not None and selector["regions"] == "grid":
        conditions[REGION] = math.prod(selector["bins"])
    elif selector is None:
        conditions.pop(REGION, None)  # mode labels reach an expert only through a DP* selector
    return TaskDims(action_dim=info.action_dim, conditions=conditions, key_features=key_features)


def _experts(spec: Any, dims: TaskDims, out: dict) -> dict[str, dict]:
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


def data_sources(spec: dict) -> list[dict]:
    """The data sources of one expert entry, as a list (a network with no ``data`` learns from the demos)."""
    data = spec.get("data") or {"source": "demos"}
    return list(data) if isinstance(data, list) else [data]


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
    if source == "recovery" and FAILURE not in conditions:
        raise RecipeError("a recovery source needs the expert to have a 'failure' condition", key=f"{key}.source")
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


def _check_architectures(experts: dict[str, dict], dims: TaskDims, horizon: dict) -> None:
    """Build every expert on the meta device (no memory, no time) so that architecture options are checked now.

    Only :class:`RecipeError` counts: a factory that cannot run on the meta device is checked when it is built
    for training.
    """
    import torch

    from ccdp.experts import build_experts

    shapes = {condition: (dim,) for condition, dim in dims.conditions.items()}
    try:
        with torch.device("meta"):
            build_experts(experts, action_shape=(horizon["predict"], dims.action_dim), condition_shapes=shapes)
    except RecipeError as error:
        raise error.located(prefix="experts") from None
    except Exception:  # noqa: BLE001 - meta-device limits of a user's factory are not recipe errors
        pass


def _graph(spec: Any, experts: dict[str, dict]):
    from ccdp.composers import parse_graph

    try:
        node = parse_graph(spec, experts=list(experts), sets=(FAILURE_SET,))
    except RecipeError as error:
        raise error.located(prefix="graph") from None
    _check_foreach(spec, experts, "graph")
    return node


def _node_experts(spec: Any) -> list[str]:
    """The experts a (parsed, valid) node spec refers to."""
    if isinstance(spec, str):
        return [spec]
    if "expert" in spec:
        return [spec["expert"]]
    return _node_experts(spec["base"]) + [e for term in spec["terms"] for e in _node_experts(_term_node(term))]


def _term_node(term: Any) -> Any:
    return term if isinstance(term, str) else term.get("node", term.get("expert"))


def _check_foreach(spec: Any, experts: dict[str, dict], key: str) -> None:
    """A ``foreach: failures`` term binds each z_i to the ``failure`` condition: one of its experts must have it."""
    if not isinstance(spec, Mapping) or "terms" not in spec:
        return
    _check_foreach(spec["base"], experts, f"{key}.base")
    for i, term in enumerate(spec["terms"]):
        term_key = f"{key}.terms[{i}]"
        node = _term_node(term)
        if isinstance(term, Mapping) and term.get("foreach") == FAILURE_SET:
            names = _node_experts(node)
            if not any(FAILURE in experts[e].get("conditions", []) for e in names):
                raise RecipeError(f"foreach failures needs an expert with a 'failure' condition; "
                                  f"{', '.join(repr(e) for e in names)} has none", key=f"{term_key}.foreach")
        _check_foreach(node, experts, f"{term_key}.node")


def _base_expert(graph: Any) -> str | None:
    """The expert at the bottom of the graph's ``base`` chain (the default prior ε_a), if any."""
    while isinstance(graph, Mapping):
        graph = graph.get("base", graph.get("expert"))
    return graph if isinstance(graph, str) else None


def _recovery_defaults(experts: dict[str, dict], graph: Any, failures: dict) -> None:
    """Fill ``feature``, ``prior`` and ``state`` of every recovery source and check them; reject cycles of
    networks that synthesize each other's data (a shared network may use views of itself)."""
    observation_only = [e for e, spec in experts.items() if spec.get("conditions") == [OBSERVATION]]
    needs: dict[str, set[str]] = {}
    for network, spec in experts.items():
        sources = spec.get("data")
        if sources is None:
            continue
        listed = isinstance(sources, list)
        for i, source in enumerate(sources if listed else [sources]):
            if source["source"] != "recovery":
                continue
            key = f"experts.{network}.data" + (f"[{i}]" if listed else "")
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
    _check_acyclic(needs)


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


def _check_selector(out: dict) -> None:
    """The DP* selector picks a region label; it needs an expert conditioned on it, and mode labels if it uses them."""
    selector = out["selector"]
    if selector is None:
        return
    if not any(REGION in spec.get("conditions", []) for spec in out["experts"].values()):
        raise RecipeError("a selector needs an expert conditioned on 'region'", key="selector")
    if selector["regions"] == "labels":
        from ccdp.tasks import task_info

        info = task_info(out["task"])
        if REGION not in info.conditions(history=out["horizon"]["history"], predict=out["horizon"]["predict"]):
            raise RecipeError(f"task {out['task']!r} has no mode labels; use regions: grid", key="selector.regions")


def _diffusion(diffusion: Any, sampler: Any):
    """Validated by ccdp.diffusion's builders (their errors name ``diffusion.*`` / ``sampler.*``)."""
    from ccdp.diffusion import build_sampler, build_schedule

    diffusion = {"schedule": "cosine", "steps": 100, **mapping(diffusion or {}, "diffusion")}
    sampler = {"type": "ddpm", "clip_x0": 1.0, **mapping(sampler or {}, "sampler")}
    schedule = build_schedule(diffusion)
    build_sampler(sampler, schedule)
    return diffusion, sampler, schedule


def _check_recovery_samplers(experts: dict[str, dict], schedule) -> None:
    """A recovery source's own ``sampler`` (if any) must be one the recipe's noise schedule can drive."""
    from ccdp.diffusion import build_sampler

    for network, spec in experts.items():
        sources = spec.get("data")
        listed = isinstance(sources, list)
        for i, source in enumerate(sources if listed else [sources] if sources else []):
            if "sampler" in source:
                key = f"experts.{network}.data" + (f"[{i}]" if listed else "") + ".sampler"
                try:
                    build_sampler(source["sampler"], schedule)
                except RecipeError as error:
                    raise RecipeError(error.message, key=key + (error.key or "").removeprefix("sampler")) from None


def _check_quick(cfg: dict, source: str | None) -> dict:
    """The ``quick`` section (kept unapplied) must itself give a valid recipe when merged; errors name ``quick.*``."""
    partial = mapping(cfg["quick"], "quick")
    for key in partial:
        if key not in TOP_LEVEL_KEYS or key == "quick":
            raise RecipeError(f"unknown section (known: {', '.join(k for k in TOP_LEVEL_KEYS if k != 'quick')})",
                              key=f"quick.{key}")
    base = {k: v for k, v in cfg.items() if k != "quick"}
    merged = OmegaConf.to_container(OmegaConf.merge(OmegaConf.create(base), OmegaConf.create(partial)))
    try:
        _validate(merged, source)
    except RecipeError as error:
        raise RecipeError(f"{error.message} (with --quick)",
                          key=f"quick.{error.key}" if error.key else "quick") from None
    return partial
