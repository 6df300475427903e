"""The recipe schema: every section's options, defaults and checks, and the validated :class:`Recipe`."""

from __future__ import annotations

import copy
import dataclasses
import functools
import os
import re
from collections.abc import Mapping
from typing import Any

from omegaconf import OmegaConf

from ccdp.config.checks import (MAX_ATTEMPTS, MAX_BATCH, MAX_EPISODES, MAX_OPTIMIZER_STEPS, MAX_SAMPLES, MAX_STEPS,
                                Check, boolean, choice, integer, integer_list, mapping, name, number, seed)
from ccdp.errors import RecipeError
from ccdp.experts.key_encoder import ENCODER_DEFAULTS


FAILURE = "failure"  # the condition bound to each recorded failure's key feature z_i
REGION = "region"  # the DP* region / mode label condition
OBSERVATION = "observation"
FAILURE_SET = "failures"  # the set a ``foreach`` term ranges over
FAILURE_SET_CONDITION = "failure_set"  # the condition bound to the whole failure memory (set experts)
FAILURE_SET_MASK = "failure_set_mask"  # ... and to which of its slots are filled
NAME_PATTERN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
MODULE_PATTERN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*")
ABSENT = object()  # an option without a default: checked only when given
GRAPH_EXPERT = "graph"  # candidates.expert naming the composed graph rather than one expert

# ------------------------------------------------------------------ the schema
# section -> {option: (default or ABSENT, check)}. Unknown options are errors. Every count has an upper bound
# (ccdp/config/checks.py: generous fixed caps here; validate.py adds the memory estimates of what they multiply).
TRAIN = {
    "epochs": (100, integer(1, MAX_OPTIMIZER_STEPS, nullable=True)),  # null when steps are given
    "steps": (None, integer(1, MAX_OPTIMIZER_STEPS, nullable=True)),  # optimizer steps; when given, it replaces epochs
    "batch_size": (1024, integer(1, MAX_BATCH)),
    "lr": (1.0e-4, number(above=0)),
    "weight_decay": (1.0e-6, number(0)),
    "ema": (0.995, number(0, below=1)),
    "seed": (None, seed(nullable=True)),
}
SECTIONS: dict[str, dict[str, tuple[Any, Check]]] = {
    "horizon": {"history": (ABSENT, integer(0, MAX_STEPS)), "predict": (ABSENT, integer(1, MAX_STEPS)),
                "execute": (ABSENT, integer(1, MAX_STEPS))},
    "demos": {"episodes": (200, integer(1, MAX_EPISODES))},
    # delta_z here: the squared distance within which a new attempt counts as repeating a recorded failure
    "failures": {"feature": ("action", name), "max_failures": (32, integer(1, MAX_SAMPLES)), "delta_z": (0.3, number(above=0)),
                 "encoder": (ABSENT, mapping)},  # feature: learned's key encoder (ccdp/experts/key_encoder.py)
    # K chunks per scene, those repeating a failure dropped, one kept (ccdp/candidates.py)
    "candidates": {"count": (ABSENT, integer(1, MAX_SAMPLES)), "reject": (True, boolean),
                   "keep": ("first", choice("first", "likely", "farthest", "coherent")), "expert": (ABSENT, name),
                   "decay": (ABSENT, number(above=0)),  # keep: coherent's weight per overlapping waypoint (BID)
                   "noise_levels": (5, integer(1, MAX_STEPS)), "when": ("after_failure", choice("after_failure", "always")),
                   "delta_z": (ABSENT, number(above=0))},  # the rejection's radius; default: failures.delta_z
    "train": TRAIN,
    "eval": {"episodes": (100, integer(1, MAX_EPISODES)), "max_attempts": (ABSENT, integer(1, MAX_ATTEMPTS)),
             "batch_size": (100, integer(1, MAX_BATCH))},
    "selector": {"type": ("region", choice("region")), "regions": ("labels", choice("labels", "grid")),
                 "bins": ([4, 4], integer_list(1, MAX_SAMPLES)), "mode": ("uniform", choice("uniform", "frequency"))},
}
KEY_ENCODER = {  # failures.encoder: feature: learned's key encoder (ccdp/experts/key_encoder.py, its defaults)
    "dim": (ENCODER_DEFAULTS["dim"], integer(1, 64)),
    "hidden": (ENCODER_DEFAULTS["hidden"], integer(1, 4096)),
    "steps": (ENCODER_DEFAULTS["steps"], integer(1, MAX_OPTIMIZER_STEPS)),
    "batch_size": (ENCODER_DEFAULTS["batch_size"], integer(1, MAX_BATCH)),
    "lr": (ENCODER_DEFAULTS["lr"], number(above=0)),
    "noise": (ENCODER_DEFAULTS["noise"], number(0)),
    "code_penalty": (ENCODER_DEFAULTS["code_penalty"], number(0)),
}
RECOVERY = {
    "feature": (ABSENT, name),  # default: failures.feature
    "delta_z": (0.3, number(above=0)),
    "delta_x": (0.05, number(above=0)),
    "states": (1000, integer(1, MAX_EPISODES)),
    "actions_per_state": (20, integer(1, MAX_SAMPLES)),
    "w_s": (0.8, number(0, 1)),
    "state_noise": (0.01, number(0)),
    "mode": ("far", choice("far", "near")),  # near: close pairs, for an experimental `op: not` expert
    "prior": (ABSENT, name),  # default: the graph's base expert
    "state": (ABSENT, name),  # default: the expert conditioned exactly on [observation]
    "sampler": (ABSENT, mapping),  # sampler drawing the candidate actions; default: the recipe's sampler
    "set_size": (ABSENT, integer(1, MAX_SAMPLES)),  # sets of 1 … set_size failures per row (a set-conditioned expert)
    "sets_per_state": (ABSENT, integer(1, MAX_SAMPLES)),  # sets drawn per state group (default 8)
    "slots": (ABSENT, integer(1, MAX_SAMPLES)),  # rows padded to this many set slots (filled in: failures.max_failures)
}
DATA_SOURCES = {"demos": {}, "recovery": RECOVERY}
TOP_LEVEL_KEYS = ("task", "method", "task_args", "seed", "plugins", "horizon", "demos", "experts", "graph", "failures",
                  "candidates", "selector", "diffusion", "sampler", "train", "eval", "tune", "quick")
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
    schedule: Any = dataclasses.field(default=None, repr=False, compare=False)  # built once, by validation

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
    def candidates(self) -> dict | None:
        """The ``candidates`` section (ccdp/candidates.py), or None when the recipe draws one chunk per scene."""
        return self.cfg.get("candidates")

    @property
    def selector(self) -> dict | None:
        return self.cfg["selector"]

    # experts
    @functools.cached_property
    def plan(self):
        """The recipe compiled (:func:`ccdp.config.plan.compile_recipe`), once: what every stage reads."""
        from ccdp.config.plan import compile_recipe

        return compile_recipe(self)

    def __getstate__(self) -> dict:  # a copy or a pickled recipe (a task process) compiles its own plan
        return {k: v for k, v in self.__dict__.items() if k != "plan"}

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
        """Write the resolved recipe atomically, mode 0644, as every ccdp file (:func:`ccdp.util.files.atomic_write`)."""
        from ccdp.util.files import atomic_write

        text = self.to_yaml()
        atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def data_sources(spec: dict) -> list[dict]:
    """The data sources of one expert entry, as a list (a network with no ``data`` learns from the demos)."""
    data = spec.get("data") or {"source": "demos"}
    return list(data) if isinstance(data, list) else [data]


def keyed_sources(experts: dict[str, dict]):
    """Every ``data`` source the experts give, as (network, its spec, the source, the source's recipe key:
    ``experts.NET.data`` or ``experts.NET.data[i]`` for a list); an expert without ``data`` gives none."""
    for network, spec in experts.items():
        sources = spec.get("data")
        listed = isinstance(sources, list)
        for i, source in enumerate(sources if listed else [sources] if sources else []):
            yield network, spec, source, f"experts.{network}.data" + (f"[{i}]" if listed else "")

