"""The search space of ``ccdp tune``: which sampling-side recipe keys a trial sets, and over what values.

A space is a mapping from an override key (as ``ccdp eval --set`` takes it: ``graph.terms[1].weight``,
``failures.delta_z``, ``candidates.count``, ``sampler.steps``, ...) to one distribution:

.. code-block:: yaml

    graph.terms[1].weight.after_failure: {float: [0.25, 4.0], log: true}
    failures.delta_z: {float: [0.04, 0.64], log: true}
    candidates.count: {int: [2, 16], log: true}
    candidates.keep: {choice: [likely, first]}
    sampler.steps: {choice: [8, 16, 32]}

``float`` and ``int`` take ``[low, high]`` (both included) and an optional ``log``; ``choice`` takes a list of
values (numbers, strings, booleans, mappings: ``sampler: {choice: [{type: ddpm}, {type: dpm_solver, steps:
16}]}``). Only the sampling side can be searched: a key the experts were trained under is refused, as
``ccdp eval --set`` refuses it, so a trial never needs a retraining.

It comes from, in order: ``--space FILE`` (a YAML file holding such a mapping, or one under a ``tune:`` key);
the recipe's own ``tune:`` section; else :func:`default_space`, built from the run's CCDP graph.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from ccdp.experts.key_encoder import LEARNED
from ccdp.errors import CCDPError, RecipeError
from ccdp.evaluate.settings import check_sampling_override

KINDS = ("float", "int", "choice")
DEFAULT_SPREAD = 4.0  # the default space spans [v / 4, 4 v] around each hand-set weight and δ_z, log-uniform
DEFAULT_CANDIDATES = [2, 4, 8, 16]
DEFAULT_STEPS = [8, 16, 32]


@dataclasses.dataclass(frozen=True)
class Param:
    """One searched key: ``kind`` float | int (over [low, high], log-uniform if ``log``) | choice (``choices``)."""

    key: str
    kind: str
    low: float | None = None
    high: float | None = None
    log: bool = False
    choices: tuple = ()

    def suggest(self, trial) -> Any:
        """This parameter's value in an Optuna trial (choices are suggested by index: any YAML value works)."""
        if self.kind == "float":  # to 3 significant digits: the override is readable and is what was evaluated
            value = float(f"{trial.suggest_float(self.key, self.low, self.high, log=self.log):.3g}")
            return min(max(value, self.low), self.high)
        if self.kind == "int":
            return trial.suggest_int(self.key, int(self.low), int(self.high), log=self.log)
        index = trial.suggest_categorical(self.key, list(range(len(self.choices))))
        return self.choices[index]

    def optuna_value(self, value: Any) -> Any:
        """``value`` as Optuna stores it (a choice's index), or None when the space does not hold it."""
        if self.kind == "choice":
            return next((i for i, c in enumerate(self.choices) if c == value), None)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return None
        if not self.low <= value <= self.high or (self.kind == "int" and value != int(value)):
            return None
        return int(value) if self.kind == "int" else float(value)

    def describe(self) -> str:
        if self.kind == "choice":
            return f"{self.key}: one of {list(self.choices)}"
        return f"{self.key}: {self.kind} in [{self.low:g}, {self.high:g}]{' (log)' if self.log else ''}"


def override(key: str, value: Any) -> str:
    """``key=value`` as ``ccdp eval --set`` takes it (flow-style YAML for mappings and lists)."""
    if isinstance(value, (dict, list)):
        text = yaml.safe_dump(value, default_flow_style=True, sort_keys=False).strip()
    elif isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, float):
        text = repr(value)
    else:
        text = str(value)
    return f"{key}={text}"


def parse_space(space: Any, source: str | None = None) -> list[Param]:
    """A space mapping (module docstring) -> its parameters, each key checked as a sampling-side override.

    Bad input raises :class:`RecipeError` naming ``source`` and the key."""
    if not isinstance(space, Mapping) or not space:
        raise RecipeError("must be a non-empty mapping of override keys to distributions, e.g. "
                          "{failures.delta_z: {float: [0.05, 0.5]}}", key="tune", source=source)
    params = []
    for key, entry in space.items():
        where = f"tune.{key}"
        if not isinstance(key, str):
            raise RecipeError(f"must be an override key such as graph.terms[1].weight, got {key!r}", key="tune",
                              source=source)
        try:
            check_sampling_override(f"{key}=0")
        except CCDPError as error:
            reason = str(error).split(": ", 1)[-1]
            raise RecipeError(f"cannot be searched: {reason}", key=where, source=source) from None
        params.append(_param(key, entry, where, source))
    return params


def _param(key: str, entry: Any, where: str, source: str | None) -> Param:
    if not isinstance(entry, Mapping):
        raise RecipeError(f"must be one of {{float: [low, high]}}, {{int: [low, high]}}, {{choice: [...]}}, got "
                          f"{entry!r}", key=where, source=source)
    kinds = [k for k in KINDS if k in entry]
    unknown = [k for k in entry if k not in (*KINDS, "log")]
    if len(kinds) != 1 or unknown:
        raise RecipeError(f"must give exactly one of {', '.join(KINDS)} (and, for float or int, log), got keys "
                          f"{list(entry)}", key=where, source=source)
    kind = kinds[0]
    log = entry.get("log", False)
    if not isinstance(log, bool):
        raise RecipeError(f"log must be true or false, got {log!r}", key=f"{where}.log", source=source)
    value = entry[kind]
    if kind == "choice":
        if log:
            raise RecipeError("log applies to float and int ranges, not to a choice", key=f"{where}.log",
                              source=source)
        if not isinstance(value, list) or not value:
            raise RecipeError(f"must be a non-empty list of values, got {value!r}", key=f"{where}.choice",
                              source=source)
        return Param(key, kind, choices=tuple(value))
    if (not isinstance(value, list) or len(value) != 2
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
        raise RecipeError(f"must be [low, high] (two numbers), got {value!r}", key=f"{where}.{kind}", source=source)
    low, high = value
    if not (math.isfinite(low) and math.isfinite(high)) or low > high:
        raise RecipeError(f"needs low <= high, both finite, got [{low}, {high}]", key=f"{where}.{kind}",
                          source=source)
    if kind == "int" and (int(low) != low or int(high) != high):
        raise RecipeError(f"an int range needs whole numbers, got [{low}, {high}]", key=f"{where}.int",
                          source=source)
    if log and low <= 0:
        raise RecipeError(f"a log range needs low > 0, got {low}", key=f"{where}.{kind}", source=source)
    return Param(key, kind, low=low, high=high, log=log)


def read_space_file(path: str | Path) -> list[Param]:
    """``--space FILE``: a YAML mapping of the space, or one under a top-level ``tune:`` key."""
    path = Path(path)
    if not path.is_file():
        raise CCDPError(f"--space: no such file {path}")
    try:
        loaded = yaml.safe_load(path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError, OSError) as error:
        problem = getattr(error, "problem", None) or str(error).splitlines()[0]
        raise RecipeError(f"not a YAML search space: {problem}", source=str(path)) from None
    if isinstance(loaded, Mapping) and set(loaded) == {"tune"}:
        loaded = loaded["tune"]
    return parse_space(loaded, source=str(path))


def default_space(cfg: Mapping) -> list[Param]:
    """The space searched when neither ``--space`` nor the recipe gives one, from a CCDP graph's recipe ``cfg``:

    - each term's weight (a number, or the ``value`` / ``after_failure`` of a ``{value, after_failure}`` weight,
      and the ``ratio`` / ``cap`` of an adaptive one) that is set above 0, over [w / 4, 4 w], log-uniform;
    - ``failures.delta_z`` (``candidates.delta_z`` where that section sets its own), over [δ_z / 4, 4 δ_z]
      (capped at 4, the largest squared distance in [-1, 1]², except for a learned key feature, whose units have
      no range), when the candidates reject: elsewhere δ_z changes no sample, only the repeat-failure metric;
    - ``candidates.count`` over {2, 4, 8, 16}, when the recipe draws candidates;
    - ``sampler.steps`` over {8, 16, 32}, when its sampler takes a step count (DPM-Solver++, DDIM, Euler, Heun);

    each choice with the recipe's own value added, so that the hand-set recipe is in the space (trial 0).

    Refused (a :class:`CCDPError`) when the graph has no weighted term: a plain policy has nothing to combine.
    """
    params: list[Param] = []
    graph = cfg.get("graph")
    terms = graph.get("terms") if isinstance(graph, Mapping) else None
    for i, term in enumerate(terms or []):
        if not isinstance(term, Mapping):
            continue
        weight = term.get("weight", 1.0)
        if isinstance(weight, (int, float)) and not isinstance(weight, bool) and weight > 0:
            params.append(_around(f"graph.terms[{i}].weight", float(weight)))
        elif isinstance(weight, Mapping):
            parts = ("value", "after_failure", "ratio", "cap") if "adaptive" in weight else ("value", "after_failure")
            for part in parts:
                w = weight.get(part)
                if isinstance(w, (int, float)) and not isinstance(w, bool) and w > 0:
                    params.append(_around(f"graph.terms[{i}].weight.{part}", float(w)))
    if not params:
        raise CCDPError("the run's graph has no weighted term to tune (a single expert's policy); give a space with "
                        "--space FILE or a recipe 'tune:' section")
    failures = cfg.get("failures") or {}
    candidates = cfg.get("candidates") or {}
    # δ_z acts on sampling only through the candidates' rejection; elsewhere it is the repeat-failure metric's
    # radius, which a search must not move. The rejection's own radius, where the section gives one, is that key.
    key = "candidates.delta_z" if "delta_z" in candidates else "failures.delta_z"
    delta_z = candidates.get("delta_z", failures.get("delta_z"))
    if candidates and candidates.get("reject", True) and isinstance(delta_z, (int, float)) and delta_z > 0:
        low, high = delta_z / DEFAULT_SPREAD, delta_z * DEFAULT_SPREAD
        if failures.get("feature") != LEARNED:
            high = min(high, 4.0)
        params.append(Param(key, "float", low=low, high=max(high, low), log=True))
    if candidates:
        params.append(Param("candidates.count", "choice", choices=_with(DEFAULT_CANDIDATES, candidates.get("count"))))
    sampler = cfg.get("sampler") or {}
    if sampler.get("type") in ("dpm_solver", "ddim", "euler", "heun") and "steps" in sampler:
        params.append(Param("sampler.steps", "choice", choices=_with(DEFAULT_STEPS, sampler["steps"])))
    return params


def _with(defaults: list[int], hand_set: Any) -> tuple:
    """The default choices and the recipe's own value among them, so that the hand-set recipe is a point of the
    space (a study's trial 0)."""
    if isinstance(hand_set, int) and not isinstance(hand_set, bool) and hand_set > 0:
        return tuple(sorted({*defaults, hand_set}))
    return tuple(defaults)


def _around(key: str, value: float) -> Param:
    return Param(key, "float", low=value / DEFAULT_SPREAD, high=value * DEFAULT_SPREAD, log=True)


def current_value(cfg: Mapping, key: str) -> Any:
    """The value a resolved recipe ``cfg`` holds at an override ``key`` (``graph.terms[1].weight.value``), or
    None where it holds none."""
    node: Any = cfg
    for part in key.replace("[", ".[").split("."):
        if not part:
            continue
        if part.startswith("["):
            index = int(part[1:-1])
            if not isinstance(node, list) or index >= len(node):
                return None
            node = node[index]
        else:
            if not isinstance(node, Mapping) or part not in node:
                return None
            node = node[part]
    return node
