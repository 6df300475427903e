"""The expert registry: ``@register_expert("name")`` factories, and building the experts a recipe names."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

from torch import nn

from ccdp.errors import RecipeError
from ccdp.experts.base import Expert, ExpertView
from ccdp.experts.energy import EnergyNet
from ccdp.experts.velocity import VelocityNet
from ccdp.experts.spec import (_as_dict, check_action_shape, check_spec_keys, spec_choice, spec_condition_dropout,
                               spec_condition_names, spec_conditions)

if TYPE_CHECKING:
    from ccdp.diffusion.schedule import NoiseSchedule

PARAMETERIZATIONS = ("eps", "energy", "velocity")


def parameterize(net: nn.Module, parameterization: str, residual: bool = False,
                 schedule: "NoiseSchedule | None" = None) -> nn.Module:
    """The net an expert uses for ``parameterization``: ``eps``: ``net`` itself; ``energy``: ε = ∇_a E
    (:class:`~ccdp.experts.energy.EnergyNet`); ``velocity``: ε from a velocity
    (:class:`~ccdp.experts.velocity.VelocityNet`)."""
    if parameterization == "eps":
        return net
    if parameterization == "energy":
        return EnergyNet(net, residual=residual)
    if parameterization == "velocity":
        return VelocityNet(net, schedule)
    raise ValueError(f"parameterization must be one of {PARAMETERIZATIONS}, got {parameterization!r}")


ExpertFactory = Callable[[dict, tuple, dict], Expert]
_REGISTRY: dict[str, ExpertFactory] = {}


def register_expert(name: str) -> Callable[[ExpertFactory], ExpertFactory]:
    """Registers ``factory(spec: dict, action_shape: tuple, condition_shapes: dict) -> Expert``
    under ``name``, the ``type`` recipes use."""

    def decorate(factory: ExpertFactory) -> ExpertFactory:
        known = _REGISTRY.get(name)
        if known is not None and getattr(known, "__qualname__", None) != getattr(factory, "__qualname__", None):
            raise ValueError(f"expert type {name!r} is already registered by {known!r}")
        _REGISTRY[name] = factory
        return factory

    return decorate


def registered_experts() -> list[str]:
    """Names of the registered expert types, sorted."""
    return sorted(_REGISTRY)


def build_expert(
    spec: Mapping[str, Any],
    *,
    action_shape: Sequence[int],
    condition_shapes: Mapping[str, Any] | None = None,
    name: str | None = None,
    schedule: "NoiseSchedule | None" = None,
) -> Expert:
    """Builds the expert a recipe entry describes, e.g.
    ``{"type": "mlp", "conditions": ["observation"], "hidden": [256, 512, 1024]}``.

    Errors are :class:`RecipeError` with the key relative to the entry (``type``,
    ``conditions``, ``hidden``, …). Nullable when ``condition_dropout > 0`` or ``nullable: true``.
    ``parameterization: energy`` (any type) predicts ε as the gradient of a scalar energy
    (:mod:`ccdp.experts.energy`); ``velocity`` (any type) learns the straight path's velocity and answers ε
    through the map of :mod:`ccdp.diffusion.parameterization` at the timesteps of ``schedule`` (the run's;
    :mod:`ccdp.experts.velocity`); the default ``eps`` uses the factory's net as it is.
    """
    spec = _as_dict(spec)
    action_shape = check_action_shape(action_shape)
    condition_shapes = dict(condition_shapes or {})
    kind = spec.get("type")
    if kind is None:
        raise RecipeError(f"missing 'type' (known: {', '.join(registered_experts())})", key="type")
    if not isinstance(kind, str) or kind not in _REGISTRY:
        raise RecipeError(f"unknown expert type {kind!r} (known: {', '.join(registered_experts())})", key="type")
    spec_conditions(spec, condition_shapes)
    dropout = spec_condition_dropout(spec)
    parameterization = spec_choice(spec, "parameterization", "eps", PARAMETERIZATIONS)
    expert = _REGISTRY[kind](spec, action_shape, condition_shapes)
    if not isinstance(expert, Expert):
        raise TypeError(f"the factory of expert type {kind!r} returned {type(expert).__name__}, not an Expert")
    expert.name = name if name is not None else spec.get("name", expert.name)
    expert.condition_dropout = dropout
    if parameterization == "velocity" and "residual" in spec:
        raise RecipeError("a velocity expert cannot be a residual one: its base's ε and its own velocity are not "
                          "one field to add (give the residual expert parameterization: eps)",
                          key="parameterization")
    expert.core.net = parameterize(expert.core.net, parameterization, residual="residual" in spec,
                                   schedule=schedule)
    expert.core.complete(condition_shapes, action_shape)
    return expert


def build_experts(
    specs: Mapping[str, Mapping[str, Any]],
    *,
    action_shape: Sequence[int],
    condition_shapes: Mapping[str, Any] | None = None,
    schedule: "NoiseSchedule | None" = None,
) -> dict[str, Expert | ExpertView]:
    """Builds a recipe's ``experts:`` section; ``{from: NAME, conditions: [...]}`` entries become
    :class:`ExpertView` s of expert NAME. Error keys are relative to the section (``prior.from``)."""
    built: dict[str, Expert | ExpertView] = {}
    for name, spec in specs.items():
        spec = _as_dict(spec, key=name)
        if "from" in spec:
            continue
        try:
            built[name] = build_expert(spec, action_shape=action_shape, condition_shapes=condition_shapes, name=name,
                                       schedule=schedule)
        except RecipeError as err:
            raise err.located(prefix=name) from None
    for name, spec in specs.items():
        spec = _as_dict(spec, key=name)
        if "from" not in spec:
            continue
        source = spec["from"]
        try:
            check_spec_keys(spec, ("from", "conditions", "name"), kind="expert view")
            if not isinstance(source, str) or source not in built:
                if isinstance(source, str) and source in specs:
                    raise RecipeError(f"{source!r} is itself a view; a view must name a built expert", key="from")
                raise RecipeError(
                    f"unknown expert {source!r} (known: {', '.join(sorted(built))})", key="from"
                )
            conditions = spec_condition_names(spec)
            built[name] = ExpertView(built[source], conditions, name=name)
        except RecipeError as err:
            raise err.located(prefix=name) from None
    return {name: built[name] for name in specs}
