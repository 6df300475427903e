"""Generic diffusion machinery: noise schedules and DDPM / DDIM samplers.

Knows nothing of experts; imports nothing of ccdp above ``keys`` and ``errors``.
``build_schedule`` and ``build_sampler`` turn a recipe's ``diffusion`` and
``sampler`` sections into objects, raising :class:`ccdp.errors.RecipeError` with
the key path of any problem.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from ccdp.diffusion.samplers import DDIMSampler, DDPMSampler, Sampler
from ccdp.diffusion.schedule import NoiseSchedule
from ccdp.errors import RecipeError

__all__ = ["NoiseSchedule", "Sampler", "DDPMSampler", "DDIMSampler", "build_schedule", "build_sampler"]

# name -> (constructor, {option: default}) ; options are passed on by keyword.
SCHEDULES = {
    "cosine": (NoiseSchedule.cosine, {"s": 0.008, "max_beta": 0.999}),
    "linear": (NoiseSchedule.linear, {"beta_start": 1e-4, "beta_end": 2e-2}),
}
SAMPLERS = {
    "ddpm": (DDPMSampler, {"variance": "beta_tilde", "clip_x0": 1.0}),
    "ddim": (DDIMSampler, {"steps": 10, "eta": 0.0, "clip_x0": 1.0}),
}


def _options(spec: Mapping, kind_key: str, default_kind: str, table: dict, section: str,
             fixed: tuple[str, ...]) -> tuple[Any, dict]:
    """Look up the constructor named by ``spec[kind_key]`` and collect its options with defaults."""
    if not isinstance(spec, Mapping):
        raise RecipeError(f"must be a mapping, got {type(spec).__name__}", key=section)
    kind = spec.get(kind_key, default_kind)
    if not isinstance(kind, str) or kind not in table:
        known = ", ".join(table)
        raise RecipeError(f"unknown {section} {kind_key} {kind!r} (known: {known})", key=f"{section}.{kind_key}")
    constructor, defaults = table[kind]
    allowed = (kind_key, *fixed, *defaults)
    for name in spec:
        if name not in allowed:
            raise RecipeError(f"unknown option {name!r} for {kind!r} (known: {', '.join(allowed)})",
                              key=f"{section}.{name}")
    return constructor, {name: spec.get(name, default) for name, default in defaults.items()}


def _number(value: Any, key: str, *, integer: bool = False, low: float = -math.inf, high: float = math.inf,
            open_low: bool = False, open_high: bool = False) -> Any:
    """Check that `value` is a finite (integer) number in the given interval."""
    kind = int if integer else (int, float)
    inside = (isinstance(value, kind) and not isinstance(value, bool) and math.isfinite(value)
              and (value > low if open_low else value >= low) and (value < high if open_high else value <= high))
    if not inside:
        interval = f"{'(' if open_low else '['}{low:g}, {high:g}{')' if open_high else ']'}"
        raise RecipeError(f"must be {'an integer' if integer else 'a number'} in {interval}, got {value!r}", key=key)
    return value


def _clip(value: Any, key: str) -> float | None:
    """clip_x0: a positive number, or None / false to disable clipping."""
    if value is None or value is False:
        return None
    return float(_number(value, key, low=0, open_low=True))


def build_schedule(spec: Mapping) -> NoiseSchedule:
    """``{schedule: cosine | linear (default cosine), steps: T (default 100), ...}`` -> NoiseSchedule.

    Extra options: ``s``, ``max_beta`` (cosine); ``beta_start``, ``beta_end`` (linear).
    Errors name the key under ``diffusion.``.
    """
    constructor, options = _options(spec, "schedule", "cosine", SCHEDULES, "diffusion", fixed=("steps",))
    steps = _number(spec.get("steps", 100), "diffusion.steps", integer=True, low=1)
    for name, value in options.items():
        bounds = {"low": 0.0} if name == "s" else {"low": 0.0, "high": 1.0, "open_low": True, "open_high": True}
        _number(value, f"diffusion.{name}", **bounds)
    return constructor(steps, **options)


def build_sampler(spec: Mapping, schedule: NoiseSchedule) -> Sampler:
    """``{type: ddpm, variance: beta_tilde | beta}`` or ``{type: ddim, steps: 10, eta: 0.0}`` -> Sampler.

    ``type`` defaults to ddpm; both take ``clip_x0`` (default 1.0; null or false disables).
    Errors name the key under ``sampler.``.
    """
    constructor, options = _options(spec, "type", "ddpm", SAMPLERS, "sampler", fixed=())
    options["clip_x0"] = _clip(options["clip_x0"], "sampler.clip_x0")
    if "variance" in options and options["variance"] not in DDPMSampler.variances:
        raise RecipeError(f"unknown variance {options['variance']!r} (known: {', '.join(DDPMSampler.variances)})",
                          key="sampler.variance")
    if "steps" in options:
        _number(options["steps"], "sampler.steps", integer=True, low=1, high=schedule.num_steps)
    if "eta" in options:
        _number(options["eta"], "sampler.eta", low=0)
    return constructor(schedule, **options)
