"""Term weights w of the composition ε = ε_base + Σ s·w·(ε_term − ε_base).

A weight is one of:

- a number;
- ``{value: w, after_failure: w_f}``: ``w_f`` for the batch elements that have at
  least one valid failure in ``keys.FAILURE_MASK``, ``w`` for the others (e.g. the
  history weight drops after a failure, paper §IV-B);
- ``{schedule: NAME, ...params}``: a registered function of the denoising
  progress (see :func:`register_weight_schedule`).

Denoising progress is ``(T − 1 − k) / (T − 1)`` for training timestep k in
[0, T − 1]: 0 at the first denoising step (pure noise, k = T − 1) and 1 at the
last (k = 0). ``linear {start, end}`` thus starts sampling at ``start`` and ends
it at ``end``. T is the ``num_train_steps`` given to ``compose``.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import torch

from ccdp.errors import RecipeError

Schedule = Callable[..., torch.Tensor]
_SCHEDULES: dict[str, Schedule] = {}


def register_weight_schedule(name: str) -> Callable[[Schedule], Schedule]:
    """Registers ``fn(progress: Tensor[B], **params) -> Tensor[B]`` as weight schedule ``name``.

    ``progress`` is the denoising progress in [0, 1] (see the module docstring);
    ``params`` are the other keys of the recipe's ``{schedule: NAME, ...}``, all numbers.
    """

    def decorate(fn: Schedule) -> Schedule:
        _SCHEDULES[name] = fn
        return fn

    return decorate


def registered_weight_schedules() -> list[str]:
    return sorted(_SCHEDULES)


@register_weight_schedule("constant")
def constant_schedule(progress: torch.Tensor, value: float = 1.0) -> torch.Tensor:
    """``value`` at every step."""
    return torch.full_like(progress, value)


@register_weight_schedule("linear")
def linear_schedule(progress: torch.Tensor, start: float = 1.0, end: float = 0.0) -> torch.Tensor:
    """From ``start`` at the first denoising step to ``end`` at the last."""
    return start + (end - start) * progress


@register_weight_schedule("cosine")
def cosine_schedule(progress: torch.Tensor, start: float = 1.0, end: float = 0.0) -> torch.Tensor:
    """From ``start`` to ``end`` along half a cosine (flat at both ends)."""
    return end + (start - end) * 0.5 * (1 + torch.cos(math.pi * progress))


@dataclass(frozen=True)
class WeightContext:
    """What a weight may depend on, per batch element."""

    timestep: torch.Tensor  # [B] long, training timestep k
    has_failure: torch.Tensor | None  # [B] bool, or None when the tensordict has no failures
    num_train_steps: int | None


class Weight:
    """Base class: ``value(ctx)`` is a float, or a ``[B]`` tensor when it varies per element."""

    needs_failures = False
    needs_num_train_steps = False

    def value(self, ctx: WeightContext) -> float | torch.Tensor:
        raise NotImplementedError

    def describe(self) -> str:
        raise NotImplementedError

    def is_zero(self) -> bool:
        return False


@dataclass(frozen=True)
class ConstantWeight(Weight):
    weight: float

    def value(self, ctx: WeightContext) -> float:
        return self.weight

    def describe(self) -> str:
        return _number(self.weight)

    def is_zero(self) -> bool:
        return self.weight == 0.0


@dataclass(frozen=True)
class FailureWeight(Weight):
    """``weight`` before the element's first recorded failure, ``after_failure`` from then on."""

    weight: float
    after_failure: float
    needs_failures = True

    def value(self, ctx: WeightContext) -> float | torch.Tensor:
        if ctx.has_failure is None:
            return self.weight
        before = torch.full(ctx.has_failure.shape, self.weight, device=ctx.has_failure.device)
        return torch.where(ctx.has_failure, torch.full_like(before, self.after_failure), before)

    def describe(self) -> str:
        return f"w({_number(self.weight)}→{_number(self.after_failure)})"


@dataclass(frozen=True)
class ScheduledWeight(Weight):
    """A registered schedule of the denoising progress."""

    schedule: str
    params: Mapping[str, float] = field(default_factory=dict)
    needs_num_train_steps = True

    def value(self, ctx: WeightContext) -> torch.Tensor:
        if ctx.num_train_steps is None:
            raise RecipeError(
                f"the weight schedule {self.schedule!r} needs the number of training diffusion steps T: "
                "pass compose(..., num_train_steps=T)"
            )
        span = max(ctx.num_train_steps - 1, 1)
        progress = (span - ctx.timestep.to(torch.float32)) / span
        return _SCHEDULES[self.schedule](progress.clamp(0.0, 1.0), **self.params)

    def describe(self) -> str:
        params = ", ".join(f"{k}={_number(v)}" for k, v in self.params.items())
        return f"{self.schedule}({params})"


def parse_weight(spec: Any, key: str) -> Weight:
    """A weight from its recipe form; ``key`` is the weight's path for error messages."""
    if _is_number(spec):
        return ConstantWeight(_finite(spec, key))
    if not isinstance(spec, Mapping):
        raise RecipeError(
            f"a weight must be a number, {{value, after_failure}} or {{schedule: NAME, ...}}, got {spec!r}", key=key
        )
    if "schedule" in spec:
        return _parse_schedule(spec, key)
    if "value" in spec or "after_failure" in spec:
        for name in spec:
            if name not in ("value", "after_failure"):
                raise RecipeError(f"unknown key {name!r} in a weight (known: value, after_failure)", key=f"{key}.{name}")
        for name in ("value", "after_failure"):
            if name not in spec:
                raise RecipeError(f"missing {name!r} (a failure weight needs value and after_failure)", key=key)
        return FailureWeight(
            _number_at(spec["value"], f"{key}.value"), _number_at(spec["after_failure"], f"{key}.after_failure")
        )
    raise RecipeError(
        f"a weight mapping needs 'value' and 'after_failure', or 'schedule' (got keys {sorted(spec)})", key=key
    )


def _parse_schedule(spec: Mapping[str, Any], key: str) -> ScheduledWeight:
    name = spec["schedule"]
    if not isinstance(name, str) or name not in _SCHEDULES:
        raise RecipeError(
            f"unknown weight schedule {name!r} (known: {', '.join(registered_weight_schedules())})",
            key=f"{key}.schedule",
        )
    params = {k: _number_at(v, f"{key}.{k}") for k, v in spec.items() if k != "schedule"}
    signature = inspect.signature(_SCHEDULES[name])
    try:
        signature.bind(torch.zeros(1), **params)
    except TypeError:
        accepted = [p for p in list(signature.parameters)[1:]]
        bad = next((k for k in params if k not in accepted), None)
        raise RecipeError(
            f"schedule {name!r} takes {', '.join(accepted) or 'no parameters'}; got {sorted(params)}",
            key=f"{key}.{bad}" if bad else key,
        ) from None
    return ScheduledWeight(name, params)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _finite(value: Any, key: str) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise RecipeError(f"a weight must be finite, got {value}", key=key)
    return value


def _number_at(value: Any, key: str) -> float:
    if not _is_number(value):
        raise RecipeError(f"expected a number, got {value!r}", key=key)
    return _finite(value, key)


def _number(value: float) -> str:
    return repr(float(value))
