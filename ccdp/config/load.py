"""Loading a recipe: read YAML (omegaconf), merge ``quick`` and ``--set`` overrides, resolve, validate."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import yaml
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from ccdp.config.checks import first_line
from ccdp.errors import RecipeError

from ccdp.config.schema import Recipe
from ccdp.config.validate import validate

# -------------------------------------------------------------------- loading
def load_recipe(source: str | os.PathLike | Mapping, overrides: Sequence[str] = (), quick: bool = False) -> Recipe:
    """Read, merge, resolve and validate a recipe.

    ``source`` is a YAML file path or a mapping. ``quick`` merges the recipe's
    ``quick`` section over it; then ``overrides`` (omegaconf dotlist items
    ``key.path=value``, as given to ``--set``) are applied. Every problem raises
    :class:`RecipeError` naming the file and the key path.
    """
    where = None if isinstance(source, Mapping) else str(source)
    try:
        raw = _read(source)
        cfg = _merge(raw, overrides, quick)
        return validate(cfg, where)
    except RecipeError as error:
        raise error.located(source=where) from None


def _read(source: str | os.PathLike | Mapping) -> DictConfig:
    if isinstance(source, Mapping):
        try:
            return OmegaConf.create(dict(source))
        except (OmegaConfBaseException, ValueError) as error:
            raise RecipeError(f"not a valid recipe mapping: {first_line(error)}") from None
    path = Path(source)
    if not path.is_file():
        raise RecipeError("no such recipe file", source=str(source))
    try:
        loaded = OmegaConf.load(path)
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        problem = getattr(error, "problem", None) or first_line(error)
        where = f"line {mark.line + 1}" if mark is not None else None
        raise RecipeError(f"YAML syntax error: {problem}", key=where) from None
    except (OSError, UnicodeDecodeError, OmegaConfBaseException) as error:
        raise RecipeError(f"cannot read the recipe: {first_line(error)}") from None
    if not isinstance(loaded, DictConfig):
        raise RecipeError(f"a recipe must be a mapping of sections, got a {type(loaded).__name__}")
    return loaded


def _merge(cfg: DictConfig, overrides: Sequence[str], quick: bool) -> dict:
    """Apply ``quick`` then the dotlist ``overrides``; resolve interpolations into a plain dict."""
    if quick and cfg.get("quick") is not None:
        if not isinstance(cfg.quick, DictConfig):
            raise RecipeError("must be a mapping of sections to merge over the recipe", key="quick")
        partial = cfg.quick
        base = OmegaConf.masked_copy(cfg, [k for k in cfg if k != "quick"])
        try:
            cfg = OmegaConf.merge(base, partial)
        except (OmegaConfBaseException, TypeError, ValueError) as error:
            raise RecipeError(f"cannot merge over the recipe: {first_line(error)}", key="quick") from None
    for item in overrides:
        _apply_override(cfg, item)
    try:
        plain = OmegaConf.to_container(cfg, resolve=True, throw_on_missing=True)
    except OmegaConfBaseException as error:
        raise RecipeError(first_line(error), key=getattr(error, "full_key", None) or None) from None
    return plain


def _apply_override(cfg: DictConfig, item: str) -> None:
    key, sep, value = item.partition("=")
    if not sep or not key or any(part == "" for part in key.replace("[", ".[").split(".")):
        raise RecipeError("expected key.path=value", key=f"--set {item}")
    try:
        parsed = OmegaConf.from_dotlist([f"value={value}"])["value"]
        OmegaConf.update(cfg, key, parsed, merge=True)
    except (OmegaConfBaseException, yaml.YAMLError, TypeError, ValueError, IndexError) as error:
        raise RecipeError(f"cannot apply override: {first_line(error)}", key=f"--set {item}") from None




