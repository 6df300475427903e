"""Sections whose options belong to their ``type``: a delta (a recipe over its base, or the ``quick`` section over
the recipe) that names another type replaces the section instead of merging into it."""

from __future__ import annotations

from omegaconf import DictConfig, OmegaConf


def retyped_paths(delta: DictConfig):
    """The sections a delta may retype: the sampler and each expert, at the top and in ``quick``."""
    for prefix in ((), ("quick",)):
        section = delta
        for part in prefix:
            section = section.get(part) if isinstance(section, DictConfig) else None
        if not isinstance(section, DictConfig):
            continue
        yield (*prefix, "sampler")
        experts = section.get("experts")
        if isinstance(experts, DictConfig):
            yield from ((*prefix, "experts", name) for name in experts)


def without_retyped(base: DictConfig, delta: DictConfig) -> DictConfig:
    """``base`` less each sampler or expert to which ``delta`` gives another ``type`` (DDPM takes none of
    DPM-Solver's options, so ``sampler: {type: ddpm}`` over ``{type: dpm_solver, steps: 16}`` is DDPM alone; an
    expert retyped from ``mlp`` to ``unet`` keeps none of the MLP's ``hidden``)."""
    plain = None
    for path in retyped_paths(delta):
        mine, theirs = delta, base
        for part in path:
            mine = mine.get(part) if isinstance(mine, DictConfig) else None
            theirs = theirs.get(part) if isinstance(theirs, DictConfig) else None
        if (isinstance(mine, DictConfig) and isinstance(theirs, DictConfig) and "type" in mine
                and mine.get("type") != theirs.get("type")):
            plain = OmegaConf.to_container(base, resolve=False) if plain is None else plain
            holder = plain
            for part in path[:-1]:
                holder = holder[part]
            holder[path[-1]] = {}
    return base if plain is None else OmegaConf.create(plain)
