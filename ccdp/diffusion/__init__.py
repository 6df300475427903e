"""Generic diffusion machinery: noise schedules, the ε / velocity / score map, the samplers (DDPM, DDIM,
DPM-Solver++(2M), Euler and Heun on the straight path) and their correctors (SMC, Langevin).

Knows nothing of experts; imports nothing of ccdp above ``keys`` and ``errors``.
``build_schedule`` and ``build_sampler`` turn a recipe's ``diffusion`` and
``sampler`` sections (with ``sampler.corrector``, :func:`build_corrector`) into objects, raising :class:`ccdp.errors.RecipeError` with
the key path of any problem.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from ccdp.diffusion.correctors import Corrector, LangevinCorrector, SMCCorrector
from ccdp.diffusion.dpm_solver import DPMSolverSampler
from ccdp.diffusion.flow import EulerSampler, HeunSampler
from ccdp.diffusion.samplers import DDIMSampler, DDPMSampler, Sampler, StepOutput, draw_normal
from ccdp.diffusion.schedule import NoiseSchedule
from ccdp.errors import RecipeError

__all__ = ["NoiseSchedule", "Sampler", "StepOutput", "DDPMSampler", "DDIMSampler", "DPMSolverSampler", "EulerSampler", "HeunSampler", "draw_normal", "Corrector",
           "SMCCorrector", "LangevinCorrector", "build_schedule", "build_sampler", "without_corrector", "build_corrector"]

# name -> (constructor, {option: default}) ; options are passed on by keyword.
SCHEDULES = {
    "cosine": (NoiseSchedule.cosine, {"s": 0.008, "max_beta": 0.999}),
    "linear": (NoiseSchedule.linear, {"beta_start": 1e-4, "beta_end": 2e-2}),
}
SAMPLERS = {
    "ddpm": (DDPMSampler, {"variance": "beta_tilde", "clip_x0": 1.0}),
    "ddim": (DDIMSampler, {"steps": 10, "eta": 0.0, "clip_x0": 1.0}),
    "dpm_solver": (DPMSolverSampler, {"steps": 10, "order": 2, "sde": False, "clip_x0": 1.0}),
    "euler": (EulerSampler, {"steps": 10, "clip_x0": 1.0}),
    "heun": (HeunSampler, {"steps": 10, "clip_x0": 1.0}),
}
CORRECTORS = {
    "smc": (SMCCorrector, {"particles": 8, "ess_threshold": 0.5}),
    "langevin": (LangevinCorrector, {"steps": 1, "c": 0.1}),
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


def build_corrector(spec: Mapping | None, section: str = "sampler.corrector") -> Corrector | None:
    """``{type: smc, particles: 8, ess_threshold: 0.5}`` or ``{type: langevin, steps: 1, c: 0.1}`` -> Corrector.

    ``None`` (or a missing section) is no corrector. Errors name the key under `section`.
    """
    if spec is None:
        return None
    if isinstance(spec, Mapping) and "type" not in spec:
        raise RecipeError(f"needs a type (known: {', '.join(CORRECTORS)})", key=f"{section}.type")
    constructor, options = _options(spec, "type", "", CORRECTORS, section, fixed=())
    if constructor is SMCCorrector:
        _number(options["particles"], f"{section}.particles", integer=True, low=1)
        _number(options["ess_threshold"], f"{section}.ess_threshold", low=0, high=1)
    else:
        _number(options["steps"], f"{section}.steps", integer=True, low=1)
        _number(options["c"], f"{section}.c", low=0, open_low=True)
    return constructor(**options)


def build_sampler(spec: Mapping, schedule: NoiseSchedule) -> Sampler:
    """``{type: ddpm, variance: beta_tilde | beta}``, ``{type: ddim, steps: 10, eta: 0.0}`` or
    ``{type: dpm_solver, steps: 10, order: 2, sde: false}`` (DPM-Solver++(2M); steps at least its order; sde:
    its stochastic variant), ``{type: euler | heun, steps: 10}`` (the straight path's ODE,
    :mod:`ccdp.diffusion.flow`; Heun: 2·steps − 1 evaluations, steps >= 2) -> Sampler.

    ``type`` defaults to ddpm; all take ``clip_x0`` (default 1.0; null or false disables)
    and ``corrector`` (see :func:`build_corrector`; SMC needs a stochastic step, so DDIM
    with eta = 0 refuses it). Errors name the key under ``sampler.``.
    """
    constructor, options = _options(spec, "type", "ddpm", SAMPLERS, "sampler", fixed=("corrector",))
    options["clip_x0"] = _clip(options["clip_x0"], "sampler.clip_x0")
    if "variance" in options and options["variance"] not in DDPMSampler.variances:
        raise RecipeError(f"unknown variance {options['variance']!r} (known: {', '.join(DDPMSampler.variances)})",
                          key="sampler.variance")
    if "steps" in options:
        _number(options["steps"], "sampler.steps", integer=True, low=1, high=schedule.num_steps)
    if "eta" in options:
        _number(options["eta"], "sampler.eta", low=0)
    if "order" in options:
        _number(options["order"], "sampler.order", integer=True, low=1, high=2)
        if not isinstance(options["sde"], bool):
            raise RecipeError(f"must be true or false, got {options['sde']!r}", key="sampler.sde")
        if options["steps"] < options["order"]:
            raise RecipeError(f"{options['steps']} steps are fewer than the solver's order ({options['order']}): "
                              f"a second-order step needs the step before it", key="sampler.steps")
    if constructor in (EulerSampler, HeunSampler) and options["steps"] < constructor.order:
        raise RecipeError(f"{options['steps']} step is fewer than Heun's order ({constructor.order}): its "
                          "corrector needs a second timestep; use steps >= 2, or euler", key="sampler.steps")
    corrector = build_corrector(spec.get("corrector"))
    sampler = constructor(schedule, **options)
    if corrector is not None and corrector.needs_stochastic_step() and not sampler.stochastic():
        what = ("DPM-Solver++ without sde is" if constructor is DPMSolverSampler else "DDIM with eta = 0 is"
                if constructor is DDIMSampler else f"{spec['type']} (an ODE solver) is")
        raise RecipeError(f"{spec['corrector']['type']} needs a stochastic step: {what} deterministic, so "
                          "resampled particles would stay copies; use sde: true, ddim with eta > 0, or ddpm",
                          key="sampler.corrector")
    sampler.set_corrector(corrector)
    return sampler


def without_corrector(spec: Mapping) -> dict:
    """A sampler spec without its ``corrector``: recovery synthesis and the hole check sample single
    experts or the prior+state composition, where an SMC corrector would cost K× and correct nothing."""
    return {k: v for k, v in spec.items() if k != "corrector"}
