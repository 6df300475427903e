"""Loading a recipe: read YAML (omegaconf), follow ``extends``, merge ``quick`` and ``--set`` overrides, resolve,
validate.

``extends: BASE.yaml`` (or a list of paths, merged in order; each resolved relative to the folder of the file that
names it) makes a recipe a delta: the base is loaded first (it may extend another in turn), then the file is
merged over it as omegaconf merges (mappings key by key, any other value — a list, a string — replaced), its
``quick`` section included, so a delta's ``quick`` keys override its base's. The merged ``quick`` section is applied
once, after every ``extends``, and before the ``--set`` overrides; the ``extends`` key itself never reaches
validation. Only a recipe file can extend: a mapping source has no folder to resolve a path against, so its
``extends`` is an error.

A top-level ``null`` removes a section: ``candidates: null`` in a delta drops the base's ``candidates`` (and the
base's ``quick.candidates``, unless the delta's own ``quick`` gives one), so that the result is the recipe that
never had it. ``method: null`` (no method name) and ``seed: null`` (not a seed) keep their meaning. Inside
``quick`` a ``null`` keeps its meaning too (``quick: {candidates: null}``: no candidates with ``--quick``).

A ``sampler`` that names another ``type`` than its base's replaces the base's sampler instead of merging over it
(its options belong to its type): ``sampler: {type: ddpm}`` over ``{type: dpm_solver, steps: 16}`` is plain DDPM.
The same holds for ``quick.sampler``, over the base's and over the recipe's.

Key order (it shows in the saved resolved recipe, whose text identifies a finished run): the top level of a
merged recipe lists its sections in the schema's order (``TOP_LEVEL_KEYS``); a mapping below it keeps the base's
order, and a key only the delta gives goes right after the key the delta writes before it, or, leading the
delta, right before the first key that the base also has, else at the end (as omegaconf appends it). So a delta
can place a new ``quick`` key where the recipe written out in full would have it: ``quick: {demos: {}, experts:
…}`` puts ``experts`` after the base's ``quick.demos`` (an empty mapping merges nothing).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from ccdp.config.checks import _describe, first_line
from ccdp.config.schema import TOP_LEVEL_KEYS, Recipe
from ccdp.config.validate import validate
from ccdp.config.retype import without_retyped
from ccdp.errors import RecipeError

EXTENDS = "extends"
# top-level keys whose null is not "absent": method (null: no method name) and seed (null is not a seed)
NULL_IS_A_VALUE = ("method", "seed")
REMOVABLE = tuple(k for k in TOP_LEVEL_KEYS if k not in NULL_IS_A_VALUE)


# -------------------------------------------------------------------- loading
def load_recipe(source: str | os.PathLike | Mapping, overrides: Sequence[str] = (), quick: bool = False) -> Recipe:
    """Read, merge, resolve and validate a recipe.

    ``source`` is a YAML file path or a mapping. Its ``extends`` bases are merged under it; ``quick`` merges the
    recipe's ``quick`` section over it; then ``overrides`` (omegaconf dotlist items ``key.path=value``, as given
    to ``--set``) are applied. Every problem raises :class:`RecipeError` naming the file and the key path (a
    problem inside a base names the base).
    """
    where = None if isinstance(source, Mapping) else str(source)
    try:
        cfg = _resolve(source, overrides, quick)
        return validate(cfg, where)
    except RecipeError as error:
        raise error.located(source=error.source or where) from None


def resolve_recipe_dict(source: str | os.PathLike | Mapping, overrides: Sequence[str] = (),
                        quick: bool = False) -> dict:
    """The recipe as merged (``extends``, then ``quick`` if asked, then ``overrides``) and resolved, as a plain
    dict, before validation: no defaults filled, nothing checked but the merge itself. Errors as
    :func:`load_recipe`'s."""
    where = None if isinstance(source, Mapping) else str(source)
    try:
        return _resolve(source, overrides, quick)
    except RecipeError as error:
        raise error.located(source=error.source or where) from None


def _resolve(source: str | os.PathLike | Mapping, overrides: Sequence[str], quick: bool) -> dict:
    if isinstance(source, Mapping):
        raw = _read(source)
        extends = OmegaConf.to_container(raw, resolve=False).get(EXTENDS)
        if extends is not None:
            raise RecipeError("only a recipe file can extend another (a mapping has no folder to resolve "
                              f"{_describe(extends)} against)", key=EXTENDS)
        raw = _without_extends(raw)
        cfg = _remove_nulls(raw, raw)
    else:
        cfg = _load_file(str(source), ())
    return _merge(cfg, overrides, quick)


def _load_file(shown: str, chain: tuple[tuple[Path, str], ...]) -> DictConfig:
    """The file ``shown`` (a path as the user would see it) merged over its ``extends`` bases, ``extends`` removed.

    ``chain``: the files that extend it, outermost first (as (resolved path, shown) pairs), to report cycles."""
    path = Path(shown)
    try:
        raw = _read(path)
    except RecipeError as error:
        raise error.located(source=shown) from None
    bases = _bases(raw, shown)
    here = (path.resolve(), shown)
    merged: DictConfig | None = None
    for key, base in bases:
        base_path = Path(base).resolve()
        if not Path(base).is_file():
            raise RecipeError(f"no such recipe file {base}", key=key, source=shown)
        if base_path in [p for p, _ in (*chain, here)]:
            top = (chain or (here,))[0][1]
            names = [_shown_from(top, s) for _, s in (*chain, here)] + [_shown_from(top, base)]
            raise RecipeError(f"extends cycle: {' -> '.join(names)}", key=EXTENDS, source=top)
        loaded = _load_file(base, (*chain, here))
        merged = loaded if merged is None else _over(merged, loaded, shown, key)
    own = _without_extends(raw)
    if merged is None:
        return _remove_nulls(own, own)
    return _remove_nulls(_over(merged, own, shown, None), own)


def _bases(raw: DictConfig, shown: str) -> list[tuple[str, str]]:
    """(key, path) of each base ``raw`` extends, the path resolved against the folder of ``shown``."""
    if EXTENDS not in raw:
        return []
    if OmegaConf.is_interpolation(raw, EXTENDS):
        raise RecipeError("must be a recipe file path, not an interpolation", key=EXTENDS, source=shown)
    value = OmegaConf.to_container(raw, resolve=False)[EXTENDS]
    if value is None:
        return []
    items = [(EXTENDS, value)] if isinstance(value, str) else (
        [(f"{EXTENDS}[{i}]", v) for i, v in enumerate(value)] if isinstance(value, list) else None)
    if items is None:
        raise RecipeError(f"must be a recipe file path or a list of them, got {_describe(value)}", key=EXTENDS,
                          source=shown)
    folder = Path(shown).parent
    out = []
    for key, item in items:
        if not isinstance(item, str) or not item.strip():
            raise RecipeError(f"must be a recipe file path, got {_describe(item)}", key=key, source=shown)
        out.append((key, os.path.normpath(folder / item)))
    return out


def _shown_from(top: str, shown: str) -> str:
    """``shown`` relative to the folder of the recipe asked for (as a cycle's files are listed)."""
    try:
        return os.path.relpath(shown, Path(top).parent)
    except ValueError:  # another drive
        return shown


def _without_extends(raw: DictConfig) -> DictConfig:
    return OmegaConf.masked_copy(raw, [k for k in raw if k != EXTENDS]) if EXTENDS in raw else raw


def _over(base: DictConfig, delta: DictConfig, shown: str, key: str | None) -> DictConfig:
    """``delta`` merged over ``base`` (omegaconf's merge; keys ordered as the module docstring says)."""
    base = without_retyped(base, delta)
    try:
        merged = OmegaConf.merge(base, delta)
    except (OmegaConfBaseException, TypeError, ValueError) as error:
        where = getattr(error, "full_key", None) or key
        raise RecipeError(f"cannot merge over its base: {first_line(error)}", key=where, source=shown) from None
    plain = OmegaConf.to_container(merged, resolve=False)
    order = _ordered(plain, OmegaConf.to_container(base, resolve=False), OmegaConf.to_container(delta, resolve=False))
    rank = {k: i for i, k in enumerate(TOP_LEVEL_KEYS)}  # the sections in the schema's order, any other after them
    return OmegaConf.create({k: order[k] for k in sorted(order, key=lambda k: rank.get(k, len(rank)))})


def _ordered(merged: Any, base: Any, delta: Any) -> Any:
    if not (isinstance(merged, dict) and isinstance(base, dict) and isinstance(delta, dict)):
        return merged
    keys = [k for k in _key_order(list(base), list(delta)) if k in merged]
    keys += [k for k in merged if k not in keys]  # (none: a merge of two mappings has both's keys)
    return {k: _ordered(merged[k], base[k], delta[k]) if k in base and k in delta else merged[k] for k in keys}


def _key_order(base: list, delta: list) -> list:
    """The base's keys in order, each key only ``delta`` has placed next to its neighbour in ``delta``."""
    keys, leading, previous = list(base), [], None
    for k in delta:
        if k in base:
            if previous is None and leading:  # the delta's new leading keys go before its first shared one
                at = keys.index(k)
                keys[at:at] = leading
                leading = []
            previous = k
        elif previous is None:
            leading.append(k)
        else:
            keys.insert(keys.index(previous) + 1, k)
            previous = k
    return keys + leading


def _remove_nulls(cfg: DictConfig, own: DictConfig) -> DictConfig:
    """Drop each section that ``own`` (the file itself) sets to null at its top level, and the inherited
    ``quick`` part of that section (unless ``own``'s ``quick`` gives it)."""
    mine = OmegaConf.to_container(own, resolve=False)
    gone = [k for k, v in mine.items() if k in REMOVABLE and v is None]
    if not gone:
        return cfg
    plain = OmegaConf.to_container(cfg, resolve=False)
    own_quick = mine.get("quick")
    for k in gone:
        plain.pop(k, None)
        quick = plain.get("quick")
        if isinstance(quick, dict) and not (isinstance(own_quick, dict) and k in own_quick):
            quick.pop(k, None)
    return OmegaConf.create(plain)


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
        base = without_retyped(OmegaConf.masked_copy(cfg, [k for k in cfg if k != "quick"]),
                                partial)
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
    if not value.strip():
        raise RecipeError(f"no value after '='; give one (or {key}=null to remove the key)", key=f"--set {item}")
    try:
        parsed = OmegaConf.from_dotlist([f"value={value}"])["value"]
        OmegaConf.update(cfg, key, parsed, merge=True)
    except (OmegaConfBaseException, yaml.YAMLError, TypeError, ValueError, IndexError) as error:
        raise RecipeError(f"cannot apply override: {first_line(error)}", key=f"--set {item}") from None
