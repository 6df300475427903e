"""Validation of a merged, resolved recipe: every section, expert, view, graph term and cross-reference."""

from __future__ import annotations

import copy
import importlib
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

from ccdp.config.checks import (MAX_SAMPLES, MAX_STEPS, _describe, boolean, first_line, gib, integer,
                               machine_memory, mapping, number, resolve_train, seed, sequence, text,
                               train_keys_have_effect)
from ccdp.errors import CCDPError, RecipeError
from ccdp.config.retype import without_retyped

from ccdp.config.schema import (FAILURE, FAILURE_SET, FAILURE_SET_CONDITION, FAILURE_SET_MASK,
                                GRAPH_EXPERT, KEY_ENCODER, MODULE_PATTERN, REGION, REQUIRED_KEYS, SECTIONS,
                                TOP_LEVEL_KEYS, TRAIN, Recipe, TaskDims, check_section, keyed_sources)

from ccdp.config.validate_experts import check_architectures, validate_experts
from ccdp.config.validate_recovery import check_recovery_samplers, recovery_defaults
from ccdp.tasks.key_features import LEARNED, key_feature_dim

# ----------------------------------------------------------------- validation
def validate(cfg: dict, source: str | None) -> Recipe:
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
    out["task_args"] = _task_args(cfg.get("task_args") or {}, info)
    out["seed"] = seed()(cfg.get("seed", 0), "seed")
    out["horizon"] = _horizon(cfg.get("horizon"), info)
    out["demos"] = check_section(cfg.get("demos"), SECTIONS["demos"], "demos")
    out["failures"] = _failures(cfg.get("failures"))
    out["selector"] = None if cfg.get("selector") is None else check_section(
        cfg["selector"], SECTIONS["selector"], "selector")
    dims = _task_dims(info, out)
    out["experts"] = validate_experts(cfg["experts"], dims, out)
    check_architectures(out["experts"], dims, out["horizon"])
    graph_node = _graph(cfg["graph"], out["experts"])
    out["graph"] = copy.deepcopy(cfg["graph"])
    recovery_defaults(out["experts"], out["graph"], out["failures"])
    _check_selector(out)
    if cfg.get("candidates") is not None:
        out["candidates"] = _candidates(cfg["candidates"], out)
    out["diffusion"], out["sampler"], schedule = _diffusion(cfg.get("diffusion"), cfg.get("sampler"))
    check_recovery_samplers(out["experts"], schedule)
    train_keys_have_effect(cfg.get("train"), "train")
    out["train"] = resolve_train(cfg.get("train"), check_section(cfg.get("train"), TRAIN, "train"), "train")
    out["eval"] = check_section(cfg.get("eval"), SECTIONS["eval"], "eval")
    out["eval"].setdefault("max_attempts", info.default_budget)
    _check_sampling_memory(out, schedule, dims)
    _check_synthesis_memory(out, dims)
    if cfg.get("tune") is not None:
        out["tune"] = _tune_space(cfg["tune"])
    if cfg.get("quick") is not None:
        out["quick"] = _check_quick(cfg, source)
    recipe = Recipe(cfg={k: out[k] for k in TOP_LEVEL_KEYS if k in out}, source=source,
                    graph_node=graph_node, dims=dims, schedule=schedule)
    return recipe


def _tune_space(space: Any) -> dict:
    """``tune:``, the search space of ``ccdp tune`` (:mod:`ccdp.tune.space`): a mapping of override keys to
    distributions. Only its shape is checked here; ``ccdp tune`` checks each key and range against the run."""
    if not isinstance(space, dict) or not space:
        raise RecipeError("must be a mapping of sampling-side override keys to distributions, e.g. "
                          "{failures.delta_z: {float: [0.05, 0.5]}} (ccdp tune)", key="tune")
    for key, entry in space.items():
        if not isinstance(entry, dict):
            raise RecipeError(f"must be a distribution such as {{float: [low, high]}} or {{choice: [...]}}, got "
                              f"{_describe(entry)}", key=f"tune.{key}")
    return copy.deepcopy(space)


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
            raise RecipeError(f"cannot import plugin {module!r}: {type(error).__name__}: {first_line(error)}",
                              key=key) from None
    return plugins


def _task_info(task: str):
    from ccdp.errors import CCDPError
    from ccdp.tasks import registered_tasks, task_info
    from ccdp.tasks.registry import OPTIONAL_TASKS

    if task not in registered_tasks() and task not in OPTIONAL_TASKS:
        raise RecipeError(f"unknown task {task!r} (registered: {', '.join(registered_tasks())})", key="task")
    try:
        return task_info(task)
    except CCDPError as error:  # an optional task whose extra is not installed
        raise RecipeError(str(error), key="task") from None


def _task_args(spec: Any, info) -> dict:
    """``task_args``: the keyword arguments of the task's ``configure``, each of its declared type and range
    (:meth:`ccdp.tasks.base.TaskEnv.declared_options`)."""
    args = mapping(spec, "task_args")
    options = info.options
    for arg, value in args.items():
        key = f"task_args.{arg}"
        if arg not in options:
            known = f"known: {', '.join(options)}" if options else f"{info.name} takes none"
            raise RecipeError(f"unknown task argument for {info.name} ({known})", key=key)
        kind, low, high = options[arg]
        if kind is bool:
            boolean(value, key)
        elif kind is int:
            integer(low, high)(value, key)
        elif kind is float:
            number(low, high)(value, key)
        elif kind is str:
            text(value, key)
        elif kind is not object and not isinstance(value, kind):
            raise RecipeError(f"must be a {kind.__name__}, got {_describe(value)}", key=key)
    return args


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


def _failures(spec: Any) -> dict:
    """The ``failures`` section; ``encoder`` (the learned key feature's settings) only with ``feature: learned``."""
    section = check_section(spec, SECTIONS["failures"], "failures")
    if "encoder" in section:
        if section["feature"] != LEARNED:
            raise RecipeError(f"sets the learned key feature's encoder; failures.feature is {section['feature']!r} "
                              f"(use feature: {LEARNED}, or drop encoder)", key="failures.encoder")
        section["encoder"] = check_section(section["encoder"], KEY_ENCODER, "failures.encoder")
    return section


def _candidates(spec: Any, out: dict) -> dict:
    """The ``candidates`` section: a count, and a rejection whose key feature follows from the chunk alone."""
    section = check_section(spec, SECTIONS["candidates"], "candidates")
    if "count" not in section:
        raise RecipeError("is required (how many chunks a scene draws)", key="candidates.count")
    feature, computable = out["failures"]["feature"], _task_info(out["task"]).chunk_features
    if section["reject"] and feature not in computable:
        raise RecipeError(f"needs a key feature computable from the chunk alone (task {out['task']!r}: "
                          f"{', '.join(computable)}); failures.feature is {feature!r} (set reject: false to only "
                          "rank)", key="candidates.reject")
    if section["keep"] == "farthest" and not section["reject"]:
        raise RecipeError("farthest from the failures needs their distances: set reject: true", key="candidates.keep")
    horizon = out["horizon"]
    if section["keep"] == "coherent" and horizon["predict"] <= horizon["execute"]:
        raise RecipeError(f"backward coherence compares a chunk with the previous chunk's unexecuted waypoints: it "
                          f"needs horizon.predict > horizon.execute (here {horizon['predict']} and "
                          f"{horizon['execute']})", key="candidates.keep")
    if "decay" in section and (section["keep"] != "coherent" or section["decay"] > 1):
        raise RecipeError(f"the weight per overlapping waypoint of keep: coherent, in (0, 1]; got {section['decay']} "
                          f"with keep: {section['keep']}", key="candidates.decay")
    if (section["keep"] == "likely") != ("expert" in section):
        raise RecipeError("keep: likely ranks by one expert, and only it does: give expert with keep: likely",
                          key="candidates.expert")
    if "expert" in section and section["expert"] not in (*out["experts"], GRAPH_EXPERT):
        raise RecipeError(f"no expert {section['expert']!r} (experts: {', '.join(out['experts'])}; or "
                          f"{GRAPH_EXPERT}, the composed graph)", key="candidates.expert")
    if GRAPH_EXPERT in out["experts"] and section.get("expert") == GRAPH_EXPERT:
        raise RecipeError(f"{GRAPH_EXPERT!r} names the composed graph here; rename the expert {GRAPH_EXPERT!r}",
                          key="candidates.expert")
    return section


def _task_dims(info, out: dict) -> TaskDims:
    """The conditions the task provides for this horizon, plus ``failure`` (z) and a grid selector's ``region``."""
    horizon = out["horizon"]
    conditions = dict(info.conditions(history=horizon["history"], predict=horizon["predict"]))
    key_features = dict(info.key_feature_dims(horizon["predict"]))
    key_features[LEARNED] = key_feature_dim(info, horizon["predict"], {**out["failures"], "feature": LEARNED})
    selector = out["selector"]
    if selector is not None and (selector["regions"] == "grid" or info.num_modes):  # a DP* failure: its region
        key_features[REGION] = math.prod(selector["bins"]) if selector["regions"] == "grid" else info.num_modes
    feature = out["failures"]["feature"]
    if feature not in key_features:
        raise RecipeError(f"task {info.name!r} has no key feature {feature!r} (known: {', '.join(key_features)})",
                          key="failures.feature")
    conditions[FAILURE] = key_features[feature]
    slots = int(out["failures"]["max_failures"])  # the whole memory, for a set-conditioned recovery expert
    conditions[FAILURE_SET_CONDITION], conditions[FAILURE_SET_MASK] = slots * key_features[feature], slots
    if selector is not None and selector["regions"] == "grid":
        conditions[REGION] = math.prod(selector["bins"])
    elif selector is None:
        conditions.pop(REGION, None)  # mode labels reach an expert only through a DP* selector
    return TaskDims(action_dim=info.action_dim, conditions=conditions, key_features=key_features)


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
    _at_most(diffusion.get("steps"), MAX_STEPS, "diffusion.steps")  # before the schedule's tables are built
    corrector = sampler.get("corrector")
    if isinstance(corrector, Mapping):
        _at_most(corrector.get("particles"), MAX_SAMPLES, "sampler.corrector.particles")
        _at_most(corrector.get("steps"), MAX_STEPS, "sampler.corrector.steps")
    schedule = build_schedule(diffusion)
    build_sampler(sampler, schedule)
    return diffusion, sampler, schedule


def _at_most(value: Any, bound: int, key: str) -> None:
    """An upper bound checked before a builder sees the value (which checks the rest: type, lower bound)."""
    if isinstance(value, int) and not isinstance(value, bool) and value > bound:
        raise RecipeError(f"must be <= {bound}, got {value}", key=key)


def _check_sampling_memory(out: dict, schedule, dims: TaskDims) -> None:
    """The sampler draws the noise of every step up front: scenes × candidates × particles × (1 + steps) chunks
    of L·d_a floats. Refused when that would take more than half of this machine's memory."""
    from ccdp.diffusion import SAMPLERS

    sampler = out["sampler"]
    defaults = SAMPLERS[sampler["type"]][1]
    own_steps = sampler.get("steps", defaults["steps"]) if "steps" in defaults else None
    steps = schedule.num_steps if own_steps is None else int(own_steps)
    corrector = sampler.get("corrector")
    factors = {"eval.batch_size": out["eval"]["batch_size"],
               "candidates.count": (out.get("candidates") or {}).get("count", 1),
               "sampler.corrector.particles": (corrector.get("particles", 8) if isinstance(corrector, Mapping)
                                               and corrector.get("type") == "smc" else 1)}
    chunk = out["horizon"]["predict"] * dims.action_dim
    need = math.prod(factors.values()) * (1 + steps) * chunk * 4
    budget = machine_memory() // 2
    if need > budget:
        key = max(factors, key=factors.get)
        product = " × ".join(f"{k} {v}" for k, v in factors.items() if v > 1)
        raise RecipeError(f"too large for this machine: {product} × {1 + steps} steps × {chunk} action values "
                          f"need {gib(need)} of noise, more than half its memory ({gib(budget)})", key=key)


def _check_synthesis_memory(out: dict, dims: TaskDims) -> None:
    """A recovery source synthesizes states × actions_per_state (× sets_per_state) rows of one chunk and its
    conditions: refused when they would take more than half of this machine's memory."""
    row = (out["horizon"]["predict"] * dims.action_dim + sum(dims.conditions.values())) * 4
    budget = machine_memory() // 2
    for _, _, source, key in keyed_sources(out["experts"]):
        if source.get("source") != "recovery":
            continue
        rows = source["states"] * source["actions_per_state"] * source.get("sets_per_state", 1)
        if rows * row > budget:
            raise RecipeError(f"too large for this machine: {rows} synthesized rows of {row} bytes need "
                              f"{gib(rows * row)}, more than half its memory ({gib(budget)})", key=f"{key}.states")


def _check_quick(cfg: dict, source: str | None) -> dict:
    """The ``quick`` section (kept unapplied) must itself give a valid recipe when merged; errors name ``quick.*``."""
    partial = mapping(cfg["quick"], "quick")
    for key in partial:
        if key not in TOP_LEVEL_KEYS or key == "quick":
            raise RecipeError(f"unknown section (known: {', '.join(k for k in TOP_LEVEL_KEYS if k != 'quick')})",
                              key=f"quick.{key}")
    base = {k: v for k, v in cfg.items() if k != "quick"}
    merged = OmegaConf.to_container(OmegaConf.merge(without_retyped(OmegaConf.create(base), OmegaConf.create(partial)),
                                                    OmegaConf.create(partial)))
    try:
        validate(merged, source)
    except RecipeError as error:
        raise RecipeError(f"{error.message} (with --quick)",
                          key=f"quick.{error.key}" if error.key else "quick") from None
    return partial
