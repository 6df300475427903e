"""The task registry: ``register_task``, ``make_env``, ``task_info``."""

from __future__ import annotations

import dataclasses
import importlib
from typing import Callable

from ccdp.errors import CCDPError

_TASKS: dict[str, type] = {}


def register_task(name: str) -> Callable[[type], type]:
    """Class decorator: make a :class:`~ccdp.tasks.base.TaskEnv` subclass available by ``name``."""

    def decorate(cls: type) -> type:
        _TASKS[name] = cls
        return cls

    return decorate


def registered_tasks() -> list[str]:
    return sorted(_TASKS)


# Tasks of an optional extra: name -> (the module that registers it, the extra's install hint)
OPTIONAL_TASKS = {
    name: ("ccdp.tasks.metaworld", "the metaworld extra (README, \"Meta-World\")")
    for name in ("metaworld_reach", "metaworld_push", "metaworld_pick_place")
}


def task_class(name: str) -> type:
    if name not in _TASKS and name in OPTIONAL_TASKS:
        module, extra = OPTIONAL_TASKS[name]
        try:
            importlib.import_module(module)
        except ImportError as err:
            missing = (err.name or str(err)).split(".")[0]
            raise CCDPError(f"task '{name}' needs {extra}: module '{missing}' is not installed") from None
    if name not in _TASKS:
        raise CCDPError(f"unknown task '{name}' (known: {', '.join(registered_tasks())})")
    return _TASKS[name]


def make_env(name: str, batch_size: int = 1, seed: int = 0, **kwargs):
    """Build task ``name`` with B = ``batch_size`` scenes; kwargs: history, predict, execute, max_attempts, task args."""
    return task_class(name)(batch_size=batch_size, seed=seed, **kwargs)


@dataclasses.dataclass(frozen=True)
class TaskInfo:
    """What a task offers a recipe, without building the env."""

    name: str
    cls: type

    @property
    def action_dim(self) -> int:
        return self.cls.action_dim

    @property
    def default_execute(self) -> int:
        return self.cls.default_execute

    @property
    def default_budget(self) -> int:
        return self.cls.default_budget

    @property
    def num_modes(self) -> int:
        return self.cls.num_modes

    @property
    def has_implicit_objective(self) -> bool:
        return self.cls.has_implicit_objective

    @property
    def action_bounds(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        return self.cls.action_low, self.cls.action_high

    def conditions(self, history: int, predict: int) -> dict[str, int]:
        """Flat dims of the conditions the task provides for horizon (H, L)."""
        return self.cls.condition_dims(history, predict)

    def key_feature_dims(self, predict: int) -> dict[str, int]:
        return self.cls.key_feature_dims(predict)

    @property
    def options(self) -> dict[str, tuple[type, object, object]]:
        """The task arguments (a recipe's ``task_args``) the task declares: name -> (type, low, high)."""
        return self.cls.declared_options()

    @property
    def chunk_features(self) -> tuple[str, ...]:
        return self.cls.chunk_features()

    @property
    def key_features(self) -> dict[str, int]:
        return self.cls.key_feature_dims(self.cls.default_predict)


def task_info(name: str) -> TaskInfo:
    return TaskInfo(name, task_class(name))
