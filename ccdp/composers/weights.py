"""Term weights w of the composition ε = ε_base + Σ s·w·(ε_term − ε_base).

A weight is one of:

- a number;
- ``{value: w, after_failure: w_f}``: ``w_f`` for the batch elements that have at
  least one valid failure in ``keys.FAILURE_MASK``, ``w`` for the others (e.g. the
  history weight drops after a failure, paper §IV-B);
- ``{schedule: NAME, ...params}``: a registered function of the denoising
  progress (see :func:`register_weight_schedule`);
- ``{adaptive: NAME, weight: w, ...params}``: a weight set at every denoising step
  from the experts themselves: the registered scheme NAME (see
  :func:`register_adaptive_weight`) multiplies the inner weight ``w`` (any of the
  forms above; 1.0 when left out) by a gain computed per batch element from ε_base
  and w·(ε_term − ε_base). ``norm`` is the built-in scheme. ``value`` and
  ``after_failure`` may stand beside ``adaptive`` instead of under ``weight``, so
  adding ``adaptive: norm`` to a ``{value, after_failure}`` weight makes it adaptive.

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
Gain = Callable[..., torch.Tensor]
_ADAPTIVE: dict[str, tuple[Gain, Callable[[dict, str], None] | None]] = {}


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


def register_adaptive_weight(name: str, check: Callable[[dict, str], None] | None = None) -> Callable[[Gain], Gain]:
    """Registers ``fn(base: Tensor[B, ...], guidance: Tensor[B, ...], **params) -> Tensor[B]`` as the adaptive
    weight scheme ``name``.

    ``base`` is ε_base and ``guidance`` the term's weighted difference w·(ε_term − ε_base) (summed over the
    members of a ``foreach`` term), at the current denoising step; the returned gain multiplies w per batch
    element. ``params`` are the other keys of the recipe's ``{adaptive: NAME, ...}``, all numbers;
    ``check(params, key)``, if given, raises a :class:`RecipeError` for values the scheme cannot take."""

    def decorate(fn: Gain) -> Gain:
        _ADAPTIVE[name] = (fn, check)
        return fn

    return decorate


def registered_adaptive_weights() -> list[str]:
    return sorted(_ADAPTIVE)


def _check_norm(params: dict, key: str) -> None:
    for part in ("ratio", "floor", "cap"):
        if part in params and params[part] < 0:
            raise RecipeError(f"must be >= 0, got {params[part]}", key=f"{key}.{part}")
    defaults = inspect.signature(norm_gain).parameters
    floor, cap = params.get("floor", defaults["floor"].default), params.get("cap", defaults["cap"].default)
    if floor > cap:
        raise RecipeError(f"floor ({floor}) is above cap ({cap})", key=f"{key}.floor")


@register_adaptive_weight("norm", check=_check_norm)
def norm_gain(base: torch.Tensor, guidance: torch.Tensor, ratio: float = 1.0, floor: float = 0.0,
              cap: float = 4.0) -> torch.Tensor:
    """Scales the term so that its guidance is ``ratio`` × ‖ε_base‖ long, the gain kept in [floor, cap].

    Where the experts agree (high noise: ε_term ≈ ε_base) a fixed weight barely steers, and the gain grows up to
    ``cap``; where they disagree strongly (low noise, near a recorded failure) the step is bounded, the
    instability large weights bring (paper §VI-C). ``floor: 1`` never steers less than the fixed weight,
    ``cap: 1`` only ever clips. A guidance of zero (nothing to steer by) keeps the gain at 1."""
    dims = tuple(range(1, base.dim()))
    base_norm = base.square().sum(dims).sqrt()
    guidance_norm = guidance.square().sum(dims).sqrt()
    gain = ratio * base_norm / guidance_norm.clamp(min=torch.finfo(guidance_norm.dtype).tiny)
    return torch.where(guidance_norm > 0, gain.clamp(min=floor, max=cap), torch.ones_like(gain))


@dataclass(frozen=True)
class WeightContext:
    """What a weight may depend on, per batch element."""

    timestep: torch.Tensor  # [B] long, training timestep k
    has_failure: torch.Tensor | None  # [B] bool, or None when the tensordict has no failures
    num_train_steps: int | None
    base: torch.Tensor | None = None  # [B, ...] ε_base, for the weights that need it (needs_eps)
    diff: torch.Tensor | None = None  # [B, ...] ε_term − ε_base (summed over a foreach term's members)


class Weight:
    """Base class: ``value(ctx)`` is a float, or a ``[B]`` tensor when it varies per element."""

    needs_failures = False
    needs_num_train_steps = False
    needs_eps = False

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


@dataclass(frozen=True)
class AdaptiveWeight(Weight):
    """The inner weight w times a registered scheme's gain, from ε_base and w·(ε_term − ε_base) at each step."""

    scheme: str
    inner: Weight
    params: Mapping[str, float] = field(default_factory=dict)
    needs_eps = True

    @property
    def needs_failures(self) -> bool:  # type: ignore[override]
        return self.inner.needs_failures

    @property
    def needs_num_train_steps(self) -> bool:  # type: ignore[override]
        return self.inner.needs_num_train_steps

    def value(self, ctx: WeightContext) -> float | torch.Tensor:
        inner = self.inner.value(ctx)
        if ctx.base is None or ctx.diff is None:
            raise RecipeError(f"the adaptive weight {self.scheme!r} needs ε_base and ε_term; the composer passes them")
        weight = torch.as_tensor(inner, dtype=ctx.diff.dtype, device=ctx.diff.device)
        if weight.dim() == 0:
            weight = weight.expand(ctx.diff.shape[0])
        guidance = ctx.diff * weight.reshape(-1, *(1,) * (ctx.diff.dim() - 1))
        return weight * _ADAPTIVE[self.scheme][0](ctx.base, guidance, **self.params)

    def describe(self) -> str:
        params = ", ".join(f"{k}={_number(v)}" for k, v in self.params.items())
        return f"{self.scheme}[{self.inner.describe()}]({params})"

    def is_zero(self) -> bool:
        return self.inner.is_zero()


def parse_weight(spec: Any, key: str) -> Weight:
    """A weight from its recipe form; ``key`` is the weight's path for error messages."""
    if _is_number(spec):
        return ConstantWeight(_finite(spec, key))
    if not isinstance(spec, Mapping):
        raise RecipeError(
            f"a weight must be a number, {{value, after_failure}}, {{schedule: NAME, ...}} or {{adaptive: NAME, ...}}, "
            f"got {spec!r}", key=key
        )
    if "adaptive" in spec:
        return _parse_adaptive(spec, key)
    if "schedule" in spec:
        return _parse_schedule(spec, key)
    if "value" in spec or "after_failure" in spec:
        for name in spec:
            if name not in ("value", "after_failure"):
                raise RecipeError(f"unknown key {name!r} in a weight (known: value, after_failure; add 'adaptive' "
                                  "for an adaptive one)", key=f"{key}.{name}")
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
    name = _registered(spec, "schedule", _SCHEDULES, "weight schedule", key)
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


def _parse_adaptive(spec: Mapping[str, Any], key: str) -> AdaptiveWeight:
    name = _registered(spec, "adaptive", _ADAPTIVE, "adaptive weight", key)
    siblings = {k: spec[k] for k in ("value", "after_failure") if k in spec}
    if siblings and "weight" in spec:
        raise RecipeError(f"give the inner weight as 'weight' or as {' and '.join(siblings)}, not both",
                          key=f"{key}.weight")
    if siblings:  # {adaptive: norm, value: 0, after_failure: 1, ...}: the failure weight made adaptive
        inner = parse_weight(siblings["value"] if list(siblings) == ["value"] else siblings, key)
    else:
        inner_spec = spec.get("weight", 1.0)
        if isinstance(inner_spec, Mapping) and "adaptive" in inner_spec:
            raise RecipeError("an adaptive weight's inner weight cannot itself be adaptive", key=f"{key}.weight")
        inner = parse_weight(inner_spec, f"{key}.weight")
    params = {k: _number_at(v, f"{key}.{k}") for k, v in spec.items() if k not in ("adaptive", "weight", *siblings)}
    gain, check = _ADAPTIVE[name]
    accepted = list(inspect.signature(gain).parameters)[2:]
    bad = next((k for k in params if k not in accepted), None)
    if bad is not None:
        raise RecipeError(f"adaptive weight {name!r} takes weight, {', '.join(accepted)}; got {bad!r}",
                          key=f"{key}.{bad}")
    if check is not None:
        check(params, key)
    return AdaptiveWeight(name, inner, params)


def _registered(spec: Mapping[str, Any], field: str, registry: Mapping[str, Any], what: str, key: str) -> str:
    """``spec[field]``, which must name an entry of ``registry`` (a :class:`RecipeError` at ``key.field`` if not)."""
    name = spec[field]
    if not isinstance(name, str) or name not in registry:
        raise RecipeError(f"unknown {what} {name!r} (known: {', '.join(sorted(registry))})", key=f"{key}.{field}")
    return name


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
